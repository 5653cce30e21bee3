"""Whether the labelled objects tile shells: the tiles of hollow bodies, not solid rods.

Segmenting a hollow structure (tube walls, a container wall, the wrong
phase) cuts each shell into tiles that together enclose a void. A slice
across a hollow tube shows its lumen as a *hole* of the labelled material (a
background region of the slice, four-connected, that meets no edge of the
slice), round, wide against the objects' thickness, and there again in the
next slices along the tube.

The holes between solid rods are narrow (three touching disks of radius r
leave one of inscribed radius 0.15 r, a ring of six one of r), and the rare
wider one is closed only where the rods of its ring touch, a slice or two:
in the jammed packings of ``benchmarks/bench_segment_shells.py`` (alpha 1
to 16, rods at the wall, 8 and 12.8 voxels per diameter) the widest holes
had inscribed radii up to 2.6 r, and the runs of holes 1.5 r wide through
consecutive slices were at most 0.54 r long. A lumen runs along its tube
(the real nerve-tube crop: 2.4 r wide over 1.23 r, where the crop closes
its ring; whole tubes: over their length).

:func:`shell_voids` keeps, in the slices along each of the three axes, the
holes whose inscribed radius (the largest distance from the material inside
them) is :data:`MIN_VOID_RADIUS` to :data:`MAX_VOID_RADIUS` rod radii (wider:
the space a ring of rods lining a container wall encloses) and whose area
is at most :data:`MAX_VOID_AREA` times the disk of that radius (round: a tube
tilted by up to 54.7 degrees from one of the axes shows an ellipse of axis
ratio at most 1.73 in that axis's slices); the holes of consecutive slices
that overlap are one *void*, kept when it runs through at least two slices
and :data:`MIN_VOID_LENGTH` rod radii plus :data:`BLUR_BRIDGE` PSF widths.
The objects next to a void tile its shell; voids that share an object are
one hollow body.

The blur bridges the narrow gaps between neighbouring rods in the binary,
so a ring of rods closes over a longer run the wider the PSF: at 8 voxels
per diameter and a blur of 1.5 and 2 voxels (``benchmarks/bench_phi_accuracy.py``'s
scenes, three noise draws) the runs reached 0.8 to 1.2 rod radii (1.2 to
1.6 mm), where 0.75 rod radii alone took them for lumens.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from scipy import ndimage

from ..errors import InputError

if TYPE_CHECKING:
    from collections.abc import Sequence

__all__ = ["MIN_VOID_RADIUS", "MAX_VOID_AREA", "MAX_VOID_RADIUS", "MIN_VOID_LENGTH", "BLUR_BRIDGE", "SHELL_VOXELS",
           "shell_voids"]

#: A void's inscribed radius is at least this many rod radii.
MIN_VOID_RADIUS = 1.5
#: ... and at most this many (wider: the space a ring of rods lining a container wall encloses).
MAX_VOID_RADIUS = 4.0
#: A void's area is at most this many times the disk of its inscribed radius (round).
MAX_VOID_AREA = 2.5
#: A void runs through the slices over at least this many rod radii ...
MIN_VOID_LENGTH = 0.75
#: ... plus this many PSF widths (the blur's bridges between neighbouring rods close their rings over longer runs).
BLUR_BRIDGE = 1.5
#: Voxels of the slices looked at along each axis, at most (every k-th slice beyond).
SHELL_VOXELS = 8_000_000
#: Slices read at once from the label volume (a memory map is never read whole).
_CHUNK = 32

_IN_PLANE = np.zeros((3, 3, 3), bool)
_IN_PLANE[1] = ndimage.generate_binary_structure(2, 1)
_RING = ndimage.generate_binary_structure(2, 2)


def _sampled(labels, steps: Sequence[int]) -> tuple[list[np.ndarray], np.ndarray]:
    """The slices ``labels[::steps[0]]``, ``labels[:, ::steps[1]]``, ``labels[:, :, ::steps[2]]`` (slice axis first), and the voxels per label."""
    nz, ny, nx = labels.shape
    zs = np.asarray(labels[:: steps[0]])
    ys = np.empty((len(range(0, ny, steps[1])), nz, nx), zs.dtype)
    xs = np.empty((len(range(0, nx, steps[2])), nz, ny), zs.dtype)
    counts = np.zeros(1, np.int64)
    for z0 in range(0, nz, _CHUNK):
        block = np.asarray(labels[z0:z0 + _CHUNK])
        ys[:, z0:z0 + len(block)] = block[:, :: steps[1]].transpose(1, 0, 2)
        xs[:, z0:z0 + len(block)] = block[:, :, :: steps[2]].transpose(2, 0, 1)
        c = np.bincount(block.ravel())
        if len(c) > len(counts):
            c[: len(counts)] += counts
            counts = c
        else:
            counts[: len(c)] += c
    return [zs, ys, xs], counts


def _holes(lab: np.ndarray, r_min: float, r_max: float, max_area: float) -> list:
    """The round holes of inscribed radius `r_min` to `r_max` (voxels) of the slices ``lab[k]``.

    Each as ``[objects around it, inscribed radius (voxels), slice, void]``:
    the holes of consecutive slices that overlap have one ``void`` number.
    """
    holes, n = ndimage.label(lab == 0, structure=_IN_PLANE)
    if n == 0:
        return []
    edge = np.unique(np.concatenate([holes[:, 0].ravel(), holes[:, -1].ravel(),
                                     holes[:, :, 0].ravel(), holes[:, :, -1].ravel()]))
    area = np.bincount(holes.ravel(), minlength=n + 1)
    area[edge] = 0
    area[0] = 0
    big = np.flatnonzero(area >= math.pi * r_min * r_min)
    if big.size == 0:
        return []
    boxes = ndimage.find_objects(holes)
    kept = np.zeros(holes.shape, bool)
    out = []
    for k in big:
        s, y, x = boxes[k - 1]   # a hole meets no edge: its box grown by one stays in the slice
        y, x = slice(y.start - 1, y.stop + 1), slice(x.start - 1, x.stop + 1)
        box = holes[s.start, y, x] == k
        radius = float(ndimage.distance_transform_edt(box).max())
        if not r_min <= radius <= r_max or area[k] > max_area * math.pi * radius * radius:
            continue
        iy, ix = np.argwhere(box)[0]
        names = np.unique(lab[s.start, y, x][ndimage.binary_dilation(box, _RING) & ~box])
        kept[s.start, y, x] |= box
        out.append([names[names > 0], radius, s.start, (s.start, y.start + iy, x.start + ix)])
    voids, _ = ndimage.label(kept)   # face-connected: the holes of consecutive slices that overlap
    for h in out:
        h[3] = int(voids[h[3]])
    return out


def shell_voids(labels: np.ndarray, *, voxel_size: float | Sequence[float], rod_radius: float,
                min_radius: float = MIN_VOID_RADIUS, max_area: float = MAX_VOID_AREA,
                max_radius: float = MAX_VOID_RADIUS, min_length: float = MIN_VOID_LENGTH,
                blur: float = 0.0, max_voxels: int = SHELL_VOXELS) -> dict:
    """The voids the labelled objects enclose, and the objects that tile their shells.

    Parameters
    ----------
    labels : (nz, ny, nx) int ndarray or memory map
        The objects (0: background); read `_CHUNK` slices at a time.
    voxel_size : float or (dz, dy, dx)
        In mm.
    rod_radius : float
        The objects' radius (mm): the unit of `min_radius` and `min_length`.
    min_radius : float, optional
        A void's inscribed radius, at least, in rod radii.
    max_radius : float, optional
        A void's inscribed radius, at most, in rod radii (wider: the space a
        ring of rods lining a container wall encloses).
    max_area : float, optional
        A void's area in a slice, at most, over the disk of its inscribed radius.
    min_length : float, optional
        The length a void runs through consecutive slices, at least, in rod
        radii, before the blur's allowance.
    blur : float, optional
        The scan's PSF width (standard deviation, mm): a void runs
        ``BLUR_BRIDGE * blur`` further than `min_length` at least.
    max_voxels : int, optional
        Voxels of the slices looked at along each axis, at most (every
        k-th slice beyond: ``steps``).

    Returns
    -------
    dict
        ``voids`` (over the three axes), ``hollow_bodies`` (the voids linked
        by the objects they share), ``objects`` (the objects next to a void),
        ``labels_per_void`` (median), ``material_share`` (the share of the
        labelled voxels in those objects), ``void_radius`` and
        ``void_length`` (medians, mm), ``steps`` (the slice step along z, y,
        x), the unit ``rod_radius`` (mm) and the criteria ``min_radius``,
        ``max_radius``, ``max_area``, ``min_length`` and ``min_length_mm``
        (with the blur's allowance).

    Raises
    ------
    InputError
        `labels` not 3-D, `rod_radius` not a positive number, or `blur`
        negative or not finite.
    """
    if np.ndim(labels) != 3:
        raise InputError(f"labels: must be 3-D, got shape {np.shape(labels)}")
    if not (isinstance(rod_radius, (int, float)) and math.isfinite(rod_radius) and rod_radius > 0):
        raise InputError(f"rod_radius: must be a positive number of mm, got {rod_radius!r}")
    if not (isinstance(blur, (int, float)) and math.isfinite(blur) and blur >= 0):
        raise InputError(f"blur: must be a PSF width of 0 mm or more, got {blur!r}")
    min_mm = min_length * rod_radius + BLUR_BRIDGE * blur
    vs = (float(voxel_size),) * 3 if np.ndim(voxel_size) == 0 else tuple(float(v) for v in voxel_size)
    size = int(np.prod(labels.shape))
    steps = [max(1, math.ceil(size / max(int(max_voxels), 1))) if n > 1 else 1 for n in labels.shape]
    stacks, counts = _sampled(labels, steps)
    voids = []   # (objects around it, inscribed radius mm, length mm)
    for axis, lab in enumerate(stacks):
        plane = max(v for i, v in enumerate(vs) if i != axis)
        chains: dict[int, list] = {}
        r_vox = rod_radius / plane
        for names, radius, k, void in _holes(lab, min_radius * r_vox, max_radius * r_vox, max_area):
            chains.setdefault(void, []).append((names, radius * plane, k))
        for holes in chains.values():
            ks = [h[2] for h in holes]
            length = ((max(ks) - min(ks)) * steps[axis] + 1) * vs[axis]
            if max(ks) > min(ks) and length >= min_mm:
                voids.append((np.unique(np.concatenate([h[0] for h in holes])),
                              float(np.median([h[1] for h in holes])), length))
    parent = list(range(len(voids)))

    def root(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    first: dict[int, int] = {}
    for i, v in enumerate(voids):
        for name in v[0].tolist():
            parent[root(i)] = root(first.setdefault(name, i))
    objects = np.array(sorted(first), dtype=np.int64)
    total = int(counts[1:].sum())
    share = float(counts[objects[objects < len(counts)]].sum() / total) if objects.size and total else 0.0
    return {"voids": len(voids), "hollow_bodies": len({root(i) for i in range(len(voids))}),
            "objects": int(objects.size),
            "labels_per_void": float(np.median([len(v[0]) for v in voids])) if voids else 0.0,
            "material_share": share,
            "void_radius": float(np.median([v[1] for v in voids])) if voids else float("nan"),
            "void_length": float(np.median([v[2] for v in voids])) if voids else float("nan"),
            "steps": steps, "rod_radius": float(rod_radius), "min_radius": float(min_radius), "max_area": float(max_area),
            "min_length": float(min_length), "min_length_mm": float(min_mm), "max_radius": float(max_radius)}
