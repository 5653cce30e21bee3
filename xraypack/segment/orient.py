"""Smoothing along the local axis of long objects (fibres, rods longer than the view).

A Gaussian removes noise by averaging across a fibre as much as along it, so
fibres a few voxels across, packed side by side, blur into one another and
break into short pieces at the threshold. Along a fibre the grey values do not
change: averaging each voxel with its neighbours on the fibre's own axis removes
the noise and keeps the gaps between fibres. The axis is the direction of least
grey-value change, the eigenvector of the smallest eigenvalue of the structure
tensor (gradients at :data:`GRADIENT_SIGMA`, averaged over :data:`WINDOW_SIGMA`).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from scipy import ndimage

if TYPE_CHECKING:
    from collections.abc import Callable

    from numpy.typing import ArrayLike

__all__ = ["smooth_along", "local_axes", "axis_ridges", "along_halo", "along_noise_factor", "GRADIENT_SIGMA",
           "WINDOW_SIGMA", "REACH", "AFTER_SIGMA", "RIDGE_DIRECTIONS", "RIDGE_BELOW"]

#: Gaussian scale (voxels) of the gradients of the structure tensor.
GRADIENT_SIGMA = 1.0
#: Gaussian window (voxels) the gradient products are averaged over.
WINDOW_SIGMA = 3.0
#: Half-length (voxels) of the line each voxel is averaged along.
REACH = 8
#: Gaussian (voxels) after the line average: what noise the line leaves, across the fibre.
AFTER_SIGMA = 0.7
#: Slices the structure tensor's two Gaussians reach (truncated at 4 sigma).
TENSOR_HALO = int(math.ceil(4.0 * (GRADIENT_SIGMA + WINDOW_SIGMA))) + 1
#: z-slices of the axes solved at a time (bounds the eigen-solver's memory).
BLOCK = 8
#: Directions across the local axis (evenly spread over a half turn) along which a voxel of
#: :func:`axis_ridges` is at least as bright as its neighbours on both sides.
RIDGE_DIRECTIONS = 4
#: Core ridge radius (voxels) below which fibres are marked by their axis lines (:func:`axis_ridges`):
#: their cores (distance over 0.6 of it, under 1.2 voxels) are then the whole 3/4-contrast binary,
#: which no distance level can split or shape.
RIDGE_BELOW = 2.0


def along_halo() -> int:
    """Slices a slab needs beyond its own for :func:`smooth_along` to match the whole volume's.

    Returns
    -------
    int
        The reach of the line average plus the Gaussians' radii (truncated at 4 sigma).
    """
    return REACH + TENSOR_HALO


def along_noise_factor() -> float:
    """Factor by which :func:`smooth_along` divides white noise (the line average's samples).

    Returns
    -------
    float
        ``sqrt(2 REACH + 1)``: each output voxel is the mean of that many samples,
        one voxel apart (a lower bound: interpolation averages a little more).
    """
    return math.sqrt(2 * REACH + 1)


def local_axes(data: ArrayLike, *, z0: int = 0, z1: int | None = None, gradient_sigma: float = GRADIENT_SIGMA,
               window_sigma: float = WINDOW_SIGMA) -> np.ndarray:
    """Unit vectors (z, y, x) of least grey-value change, for the slices ``z0:z1``.

    Parameters
    ----------
    data : (nz, ny, nx) array_like
        Grey values.
    z0, z1 : int
        The slices whose axes are returned (default: all).
    gradient_sigma, window_sigma : float
        Scales (voxels) of the structure tensor.

    Returns
    -------
    (z1 - z0, ny, nx, 3) float32 ndarray
        The axes, in voxel index order (z, y, x), sign arbitrary.
    """
    img = np.asarray(data, dtype=np.float32)
    z1 = img.shape[0] if z1 is None else z1
    grads = [ndimage.gaussian_filter(img, gradient_sigma, order=tuple(int(i == k) for i in range(3)))
             for k in range(3)]
    tensor = np.empty((z1 - z0,) + img.shape[1:] + (3, 3), dtype=np.float32)
    for i in range(3):
        for j in range(i, 3):
            t = ndimage.gaussian_filter(grads[i] * grads[j], window_sigma)[z0:z1]
            tensor[..., i, j] = t
            tensor[..., j, i] = t
    del grads
    out = np.empty((z1 - z0,) + img.shape[1:] + (3,), dtype=np.float32)
    for k in range(0, z1 - z0, BLOCK):
        _, vec = np.linalg.eigh(tensor[k:k + BLOCK])
        out[k:k + BLOCK] = vec[..., :, 0]
    return out


def _across(axes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors ``(3, ...)`` perpendicular to `axes` ``(3, ...)`` and to each other."""
    ref = np.zeros_like(axes)
    least = np.argmin(np.abs(axes), axis=0)
    for d in range(3):
        ref[d] = least == d
    e1 = np.cross(axes, ref, axis=0)
    e1 /= np.linalg.norm(e1, axis=0, keepdims=True)
    return e1, np.cross(axes, e1, axis=0)


def axis_ridges(smoothed: ArrayLike, material: ArrayLike, *,
                progress: Callable[[int, int], None] | None = None) -> tuple[np.ndarray, int]:
    """Markers on the objects' own axes: the voxels of `material` brightest across their local axis.

    A voxel is on an axis when it is at least as bright as its neighbours one
    voxel away on both sides in each of :data:`RIDGE_DIRECTIONS` directions
    perpendicular to its local axis (:func:`local_axes` of `smoothed`; linear
    interpolation, the nearest face voxel beyond a face). Along a fibre the
    smoothed grey values change little, so each fibre's axis voxels make one
    line from face to face, even where its contrast is too faint for the core
    level; the dark seam between touching fibres keeps their lines apart.

    Parameters
    ----------
    smoothed : (nz, ny, nx) array_like
        Grey values smoothed along the objects (:func:`smooth_along`), bright objects.
    material : (nz, ny, nx) bool array_like
        The objects' material (the binary at the threshold).
    progress : callable, optional
        Called as ``progress(done, total)`` after each block of slices.

    Returns
    -------
    labels : (nz, ny, nx) int32 ndarray
        The axis lines ``1..n`` (26-connected), 0 elsewhere.
    n : int
        Number of lines.
    """
    img = np.asarray(smoothed, dtype=np.float32)
    ridge = np.array(material, dtype=bool)
    nz = img.shape[0]
    step = max(BLOCK, 32)
    total = -(-nz // step)
    turns = np.arange(RIDGE_DIRECTIONS) * (np.pi / RIDGE_DIRECTIONS)
    for b, z0 in enumerate(range(0, nz, step)):
        z1 = min(z0 + step, nz)
        e0, e1 = max(z0 - TENSOR_HALO, 0), min(z1 + TENSOR_HALO, nz)
        axes = np.moveaxis(local_axes(img[e0:e1], z0=z0 - e0, z1=z1 - e0), -1, 0)
        u, v = _across(axes)
        grid = np.indices((z1 - z0,) + img.shape[1:], dtype=np.float32)
        grid[0] += z0
        here, keep = img[z0:z1], ridge[z0:z1]
        for t in turns:
            d = np.float32(np.cos(t)) * u + np.float32(np.sin(t)) * v
            for sign in (1.0, -1.0):
                keep &= here >= ndimage.map_coordinates(img, grid + np.float32(sign) * d, order=1, mode="nearest")
        if progress is not None:
            progress(b + 1, total)
    labels = np.zeros(img.shape, dtype=np.int32)
    n = ndimage.label(ridge, structure=np.ones((3, 3, 3), dtype=bool), output=labels)
    return labels, int(n)


def smooth_along(data: ArrayLike, *, reach: int = REACH,
                 progress: Callable[[int, int], None] | None = None) -> np.ndarray:
    """Each voxel averaged over ``2 reach + 1`` points, one voxel apart, on its local axis.

    Parameters
    ----------
    data : (nz, ny, nx) array_like
        Grey values (any real dtype).
    reach : int
        Half-length of the line, voxels.
    progress : callable, optional
        Called as ``progress(done, total)`` after each block of slices.

    Returns
    -------
    (nz, ny, nx) float32 ndarray
        The smoothed grey values (linear interpolation, reflected at the faces).
    """
    img = np.asarray(data, dtype=np.float32)
    nz = img.shape[0]
    out = np.empty(img.shape, dtype=np.float32)
    step = max(BLOCK, 32)
    total = -(-nz // step)
    for b, z0 in enumerate(range(0, nz, step)):
        z1 = min(z0 + step, nz)
        # the structure tensor of a block needs the Gaussians' reach around it
        e0, e1 = max(z0 - TENSOR_HALO, 0), min(z1 + TENSOR_HALO, nz)
        axes = np.moveaxis(local_axes(img[e0:e1], z0=z0 - e0, z1=z1 - e0), -1, 0)
        grid = np.indices((z1 - z0,) + img.shape[1:], dtype=np.float32)
        grid[0] += z0
        acc = img[z0:z1].copy()
        for k in range(1, reach + 1):
            for sign in (1.0, -1.0):
                acc += ndimage.map_coordinates(img, grid + (sign * k) * axes, order=1, mode="reflect")
        out[z0:z1] = acc / (2 * reach + 1)
        if progress is not None:
            progress(b + 1, total)
    return out
