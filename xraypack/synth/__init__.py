"""Rod table -> CT-like volume: the inverse of :mod:`xraypack.segment`.

- :func:`render_volume` - partial-volume fraction of rod material per voxel
  (and optionally the ground-truth label volume);
- :func:`render_ct` - the same with what a scanner adds (wall and floor, blur,
  noise at a given CNR, rings, cupping, drift, air level), as uint16/uint8/float32;
- :func:`deposit` - a quick random deposition of non-overlapping rods (test scenes);
- :class:`Grid`, :func:`default_grid` - the voxel grid and its exact mapping to
  the container frame (voxel ``(k, j, i)`` has its centre at
  ``(x0 + (i + .5) dx, y0 + (j + .5) dy, z0 + (k + .5) dz)``).
"""

from .grid import Grid, default_grid, rod_bounds
from .rasterise import render_volume, resolve_grid
from .ct import render_ct
from .placement import deposit

__all__ = ["Grid", "default_grid", "rod_bounds", "render_volume", "resolve_grid", "render_ct", "deposit"]
