"""Rod table -> CT-like volume: the inverse of :mod:`xraypack.segment`.

- :func:`render_volume` - partial-volume fraction of rod material per voxel
  (and optionally the ground-truth label volume);
- :class:`Grid`, :func:`default_grid` - the voxel grid and its exact mapping to
  the container frame (voxel ``(k, j, i)`` has its centre at
  ``(x0 + (i + .5) dx, y0 + (j + .5) dy, z0 + (k + .5) dz)``).
"""

from .grid import Grid, default_grid, rod_bounds
from .rasterise import render_volume, resolve_grid

__all__ = ["Grid", "default_grid", "rod_bounds", "render_volume", "resolve_grid"]
