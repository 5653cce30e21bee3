"""A segmentation as napari layers: the grey values, the labels and the rod axes.

:func:`napari_layers` returns the layer-data tuples ``(data, kwargs,
layer_type)`` that napari readers return, so that nothing here imports napari::

    import napari
    viewer = napari.Viewer()
    for data, kwargs, kind in xraypack.napari_layers(result, volume):
        getattr(viewer, f"add_{kind}")(data, **kwargs)

Every layer is indexed in the volume's voxel frame, ``(z, y, x)``, with
``scale`` the voxel size: napari's world coordinates are then mm from the
centre of voxel (0, 0, 0); ``container_frame=True`` shifts them (``translate``)
to the rod table's container frame.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .errors import InputError
from .frame import voxel_grid
from .rodtable import RodTable
from .volume import Volume

if TYPE_CHECKING:
    from .segment.pipeline import SegmentResult
    from .synth.grid import Grid

__all__ = ["napari_layers", "rod_vectors"]


def rod_vectors(table: RodTable, grid: Grid) -> np.ndarray:
    """Every rod's axis, end to end, as napari vectors in voxel indices.

    Parameters
    ----------
    table : RodTable
        In the container frame of `grid`, mm.
    grid : Grid
        From :func:`~xraypack.frame.voxel_grid`.

    Returns
    -------
    (N, 2, 3) ndarray of float64
        ``[:, 0]``: the start ``(k, j, i)`` (one end of the rod's axis, as
        long as the rod); ``[:, 1]``: the projection to the other end, in
        voxels along ``(z, y, x)``.
    """
    table = table.in_mm()
    half = 0.5 * table.lengths[:, None] * table.axes
    start = grid.to_index(table.centers - half)
    step = grid.to_index(table.centers + half) - start   # the grid may be turned against the frame
    return np.stack([start, step], axis=1).reshape(-1, 2, 3)


def napari_layers(result: SegmentResult | RodTable, volume: Volume | np.ndarray | None = None, *,
                  container_frame: bool = False) -> list[tuple]:
    """napari layer-data tuples of a segmentation: image, labels and rod axes.

    Parameters
    ----------
    result : SegmentResult or RodTable
        What :func:`~xraypack.segment.segment_volume` returned (its labels
        become a labels layer when it has them); or a rod table with
        ``volume_shape``, ``volume_origin`` and ``voxel_size`` metadata (a
        table written by ``xraypack segment``, a bundled sample's).
    volume : Volume or (nz, ny, nx) array, optional
        The grey values that were segmented (an image layer); its shape must
        be the segmented volume's.
    container_frame : bool
        Translate every layer so that napari's world coordinates are the rod
        table's ``(z, y, x)`` in mm (default: mm from the centre of voxel 0).

    Returns
    -------
    list of (data, kwargs, layer_type)
        ``'image'`` (the grey values, when given), ``'labels'`` (rod row ``i``
        of the table is label ``table.columns['label'][i]``) and ``'vectors'``
        (each rod's axis from end to end, with the features ``id``,
        ``length``, ``diameter`` and, for a scan, ``quality``); each with
        ``scale`` the voxel size ``(dz, dy, dx)``. The arrays are those of
        the result and the volume, not copies.

    Raises
    ------
    InputError
        A volume whose shape is not the segmented one, or a table without a
        voxel grid.
    """
    grid = voxel_grid(result)
    table = result if isinstance(result, RodTable) else result.table
    labels = None if isinstance(result, RodTable) else result.labels
    vs = tuple(float(v) for v in grid.voxel_size)
    common = {"scale": vs}
    if container_frame and getattr(grid, "rotated", False):
        raise InputError("container_frame: the container is tilted in the scan, and napari's translate cannot turn "
                         "the layers into its frame; show them in the scan's voxels (container_frame=False)")
    if container_frame:
        common["translate"] = tuple(float(o + 0.5 * d) for o, d in zip(grid.origin, vs))
    layers = []
    if volume is not None:
        data = volume.data if isinstance(volume, Volume) else volume
        if tuple(data.shape) != grid.shape:
            raise InputError(f"volume: shape {tuple(data.shape)} is not that of the segmented volume {grid.shape}")
        layers.append((data, {"name": "volume", "colormap": "gray", **common}, "image"))
    if labels is not None:
        layers.append((labels, {"name": "rod labels", **common}, "labels"))
    features = {"id": table.ids, "length": table.lengths, "diameter": table.diameters}
    if "quality" in table.columns:
        features["quality"] = table.columns["quality"]
    width = float(np.median(table.diameters)) / max(vs) / 4 if table.n else 1.0
    layers.append((rod_vectors(table, grid), {"name": "rod axes", "features": features, "edge_width": width,
                                              "edge_color": "yellow", "vector_style": "line", "length": 1.0,
                                              **common}, "vectors"))
    return layers
