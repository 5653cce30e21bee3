"""Which phase the objects are: brighter or darker than the matrix around them.

The pipeline segments bright objects. A scan of dark objects (pores in a
cement, hollow tubes in a bright matrix) is inverted once, before any other
stage (:func:`apply_phase`), so that every stage after it runs unchanged.

``'auto'`` compares the two phases' thickness: the objects of a scan (rods,
fibres, tubes of one size) have a distance map whose ridges (local maxima,
the half thickness) are nearly all alike, while the matrix between them has
ridges of every height. The phase whose ridge heights spread less (their
interquartile range over their median, on a central box) is the objects';
when neither spreads clearly less, the objects are taken as bright.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from scipy import ndimage

from ..errors import InputError

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

__all__ = ["PHASES", "PHASE_BOX", "PHASE_MARGIN", "InvertedVolume", "invert_grey", "ridge_spread",
           "choose_phase", "apply_phase"]

#: Phases the option takes.
PHASES = ("bright", "dark", "auto")
#: Side (voxels) of the central box ``'auto'`` looks at.
PHASE_BOX = 128
#: ``'auto'`` picks dark when the dark ridges' spread is below this share of the bright ridges'.
PHASE_MARGIN = 0.75


def invert_grey(a: ArrayLike) -> np.ndarray:
    """Grey values reversed in the same dtype, exactly and without overflow.

    Unsigned integers ``max - v``, signed integers ``-1 - v`` (bitwise not),
    floats ``-v``: a one-to-one, order-reversing map of every stored value.

    Parameters
    ----------
    a : array_like
        Grey values, integer or float.

    Returns
    -------
    ndarray
        Same shape and dtype.

    Raises
    ------
    InputError
        For any other dtype (bool, complex, ...).
    """
    a = np.asarray(a)
    if a.dtype.kind == "u":
        return np.iinfo(a.dtype).max - a
    if a.dtype.kind == "i":
        return np.invert(a)
    if a.dtype.kind == "f":
        return np.negative(a)
    raise InputError(f"volume: cannot invert grey values of dtype {a.dtype}")


class InvertedVolume:
    """A read-only array-like view of a volume with its grey values inverted (:func:`invert_grey`).

    Slicing reads the parent's slices and inverts them; nothing is held whole,
    so a memory map or a Dask array stays larger-than-memory.

    Parameters
    ----------
    data : (nz, ny, nx) array_like
        The parent: ndarray, memory map, lazy stack or Dask array (sliced, never copied whole).
    """

    def __init__(self, data: ArrayLike) -> None:
        self.data = data
        self.shape = tuple(data.shape)
        self.dtype = np.dtype(data.dtype)
        self.ndim = len(self.shape)
        self.size = int(np.prod(self.shape))
        self._mmap = getattr(data, "_mmap", None)   # so that the parent's pages can be handed back

    def __getitem__(self, key):
        return invert_grey(np.asarray(self.data[key]))

    def __array__(self, dtype=None, copy=None):
        out = invert_grey(np.asarray(self.data))
        return out if dtype is None else out.astype(dtype)


def ridge_spread(binary: np.ndarray) -> tuple[float, float]:
    """``(median, spread)`` of the distance-map ridge heights (voxels) of `binary`.

    Ridges are the voxels whose distance to the background is a maximum of
    their 3 x 3 x 3 neighbourhood; `spread` is their interquartile range over
    their median (nan without ridges).

    Parameters
    ----------
    binary : (nz, ny, nx) bool ndarray
        One phase (beyond the faces counts as that phase).

    Returns
    -------
    median : float
        Voxels (nan with fewer than 10 ridge voxels).
    spread : float
        Dimensionless (nan likewise).
    """
    import edt

    d = edt.edt(np.ascontiguousarray(binary, dtype=np.uint8), black_border=False).astype(np.float32)
    vals = d[(d > 0) & (d >= ndimage.maximum_filter(d, size=3))]
    if vals.size < 10:
        return float("nan"), float("nan")
    q1, q2, q3 = np.percentile(vals, [25, 50, 75])
    return float(q2), float((q3 - q1) / q2)


def choose_phase(data: ArrayLike, *, box: int = PHASE_BOX) -> tuple[str, str]:
    """``(phase, why)``: the objects' phase of a volume, from a central box (see the module).

    The box is smoothed (Gaussian, one voxel) against noise and split at
    Otsu's threshold; the phase whose distance ridges spread less than
    :data:`PHASE_MARGIN` of the other's is the objects'.

    Parameters
    ----------
    data : (nz, ny, nx) array_like
        Grey values (sliced; only the box is read).
    box : int
        Side of the central box, voxels.

    Returns
    -------
    phase : {'bright', 'dark'}
    why : str
        One line, with the two spreads.
    """
    from .binarise import otsu_threshold

    sl = tuple(slice(max(0, (n - box) // 2), max(0, (n - box) // 2) + min(n, box)) for n in data.shape)
    g = ndimage.gaussian_filter(np.asarray(data[sl], dtype=np.float32), 1.0)
    if not float(g.max()) > float(g.min()):
        return "bright", "auto: the central box has no contrast; bright assumed"
    b = g > otsu_threshold(g.reshape(-1)[::max(1, g.size // 1_000_000)])
    (_, sb), (_, sd) = ridge_spread(b), ridge_spread(~b)
    said = f"distance-ridge spread (IQR/median) bright {sb:.2f}, dark {sd:.2f}"
    if np.isfinite(sd) and (not np.isfinite(sb) or sd < PHASE_MARGIN * sb):
        return "dark", f"auto: the dark phase is of one thickness, the bright one is not ({said})"
    if np.isfinite(sb) and (not np.isfinite(sd) or sb < PHASE_MARGIN * sd):
        return "bright", f"auto: the bright phase is of one thickness, the dark one is not ({said})"
    return "bright", f"auto: neither phase is clearly of one thickness ({said}); bright assumed"


def apply_phase(data: ArrayLike, phase: str, *, in_memory: bool) -> tuple[ArrayLike, str, str]:
    """``(data, phase, phase_from)``: the grey values with the objects bright, and what was decided.

    Parameters
    ----------
    data : ndarray, memory map, lazy stack or Dask array
        Grey values.
    phase : {'bright', 'dark', 'auto'}
        The objects' phase; ``'auto'``: :func:`choose_phase`.
    in_memory : bool
        Invert into a new ndarray (a run in memory); else return an
        :class:`InvertedVolume` read slab by slab.

    Returns
    -------
    data : ndarray, InvertedVolume or the input
        The input itself for bright objects.
    phase : {'bright', 'dark'}
    phase_from : str
        ``'option'``, or the one-line reason of :func:`choose_phase`.

    Raises
    ------
    InputError
        For another `phase`.
    """
    if phase not in PHASES:
        raise InputError(f"phase: {phase!r} is not 'bright', 'dark' or 'auto'")
    phase_from = "option"
    if phase == "auto":
        phase, phase_from = choose_phase(data)
    if phase == "dark":
        data = invert_grey(np.asarray(data)) if in_memory else InvertedVolume(data)
    return data, phase, phase_from
