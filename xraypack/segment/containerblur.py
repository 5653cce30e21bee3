"""The container's own blurred image, taken out of the grey values before binarising.

The PSF spreads the floor and the wall into the interior: next to them the
grey value is the rods' blurred material plus the container's. A rod lying on
the floor is then binarised down to the floor surface along its whole contact,
its label takes the wedge below it, and its centre comes out low (a third of a
voxel at 8 voxels per diameter, which moves a few per cent of the material
between the first two bins of phi(z)). Blur is linear, so subtracting the
container's blurred image (its fitted surfaces, the fitted PSF width, its
measured grey level) leaves the rods' own blurred material, as it is away
from the container.

The floor is the half-space below the fitted floor plane (normal: the axis),
the wall the outside of the fitted inner cylinder; each is blurred as a
half-space (``0.5 erfc(d / (sqrt(2) sigma))`` of the signed distance ``d``
into the interior), which holds where the radius is many PSF widths. Their
contrasts are the ones the surface fits give the steps at the inner faces
(:func:`.surfaces.refine_container`); :func:`container_level`, the median
deep inside the material, is for a container whose faces were not fitted:
a wall or floor of a few PSF widths has no voxel that deep but near its
outer face, and the level read there fell from 151 at a blur of 0.8 voxel to
127 at 1.5 and 106 at 2 (the wall's inner face: 160).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from scipy import special

from .container import ContainerMask

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

__all__ = ["container_image", "container_level", "MIN_LEVEL_VOXELS"]

#: Fewest voxels deep inside the container material its grey level is measured on.
MIN_LEVEL_VOXELS = 200
#: Share of container material (of the blurred image) above which a voxel is inside it for the level.
DEEP = 0.999


def container_image(mask: ContainerMask, box: tuple, *, sigma: float, wall: bool, floor: bool,
                    wall_weight: float = 1.0) -> np.ndarray:
    """Fraction of container material the PSF puts at each voxel centre of a block.

    Parameters
    ----------
    mask : ContainerMask
        The container's interior (floor, centre, radius, axis; mm, volume corner at 0).
    box : tuple of slice
        The block, ``(slice(k0, k1),)`` or a slice per axis.
    sigma : float
        PSF standard deviation, mm (of the grey values the image is taken from).
    wall, floor : bool
        Which surfaces were seen (the others are left out).
    wall_weight : float
        The wall's contrast over the floor's (cupping makes a wall brighter
        than the floor's middle): the wall's share is weighted by it.

    Returns
    -------
    (nz, ny, nx) float32 ndarray
        Between 0 (interior, far from both) and 1 (inside the floor), and
        `wall_weight` inside the wall.
    """
    t, d = mask.axial(box)                       # height above the floor plane, distance from the axis
    s = 1.0 / (math.sqrt(2.0) * sigma)
    out = np.zeros(t.shape, dtype=np.float64)
    if floor:
        out += 0.5 * special.erfc(t * s)
    if wall and math.isfinite(mask.radius):
        w = 0.5 * special.erfc((mask.radius - d) * s)
        out = out + wall_weight * w * (1.0 - out)
    return out.astype(np.float32)


def container_level(src: ArrayLike, mask: ContainerMask, *, sigma: float, wall: bool, floor: bool, threshold: float,
                    slices: int = 24) -> float:
    """The container material's grey value: the median deep inside its floor and wall.

    Parameters
    ----------
    src : (nz, ny, nx) array_like
        Grey values (or a paged view).
    mask : ContainerMask
        The fitted container.
    sigma : float
        PSF standard deviation, mm.
    wall, floor : bool
        Which surfaces were seen.
    threshold : float
        Grey value between air and material: voxels below it (air outside the
        container) are left out.
    slices : int
        z-slices sampled, evenly spread.

    Returns
    -------
    float
        NaN when fewer than :data:`MIN_LEVEL_VOXELS` voxels lie deep inside
        (a container thinner than the PSF's reach, or none seen).
    """
    if not (wall or floor):
        return math.nan
    nz = mask.shape[0]
    values = []
    for k in np.unique(np.linspace(0, nz - 1, min(slices, nz)).astype(int)):
        c = container_image(mask, (slice(k, k + 1),), sigma=sigma, wall=wall, floor=floor)[0]
        g = np.asarray(src[k], dtype=np.float64)
        deep = (c > DEEP) & (g > threshold)
        values.append(g[deep])
    v = np.concatenate(values) if values else np.zeros(0)
    return float(np.median(v)) if v.size >= MIN_LEVEL_VOXELS else math.nan
