"""xraypack: X-ray tomography of granular rod packings, with a jamming simulator.

In a notebook::

    import xraypack as xp
    result = xp.segment_volume("scan.tif", progress=True)   # a path, a Volume, or an array and voxel_size
    rods = result.table                                      # RodTable, container frame, mm
    df = rods.to_pandas()
    a = xp.analyse(rods)                                     # phi(z), phi(r), S(z), S(r), boundary layers
    grid = xp.voxel_grid(result)                             # voxel indices <-> container frame

Top-level names (imported on first use, so ``import xraypack`` stays fast):
:func:`read_volume`, :func:`segment_volume`, :func:`analyse`,
:func:`read_rod_table`, :class:`RodTable`, :class:`Volume`,
:class:`SegmentResult`, :func:`voxel_grid`, :func:`napari_layers` and
:class:`InputError`.

Stages, each a sub-package or module named after it:

- :mod:`xraypack.rodtable` - the rod table, the one format every stage writes;
- :mod:`xraypack.volume` and :mod:`xraypack.readers` - CT volumes in (TIFF, OME,
  MetaImage, NRRD, npy, HDF5, zarr, slice folders) and out, with their voxel size;
- :mod:`xraypack.segment` - scan -> rods (binarise, distance transform, watershed, PCA, top cut);
- :mod:`xraypack.analyse` - phi(z), phi(r), S(z), S(r), boundary layers, model fits;
- :mod:`xraypack.synth` - rod table -> CT-like volume (test fixtures, round trips);
- :mod:`xraypack.compare` - matching two rod tables (round-trip accuracy);
- :mod:`xraypack.render`, :mod:`xraypack.figures` and :mod:`xraypack.viewers` - pictures, napari layers;
- :mod:`sim` (a separate package) - the jamming simulator.

The library logs to ``logging.getLogger("xraypack")`` and writes nothing to
stderr unless asked (``logging.basicConfig(level=logging.INFO)``, or
``progress=True``).
"""

from __future__ import annotations

import sys
import types

__version__ = "0.1.0"

#: Top-level name -> the module that defines it (imported on first use).
_LAZY = {
    "InputError": "xraypack.errors",
    "RodTable": "xraypack.rodtable",
    "read_rod_table": "xraypack.rodtable",
    "Volume": "xraypack.volume",
    "read_volume": "xraypack.volume",
    "segment_volume": "xraypack.segment.pipeline",
    "SegmentResult": "xraypack.segment.pipeline",
    "voxel_grid": "xraypack.frame",
    "napari_layers": "xraypack.viewers",
}

__all__ = sorted(_LAZY) + ["analyse", "__version__"]


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    if name == "analyse":
        import importlib

        return importlib.import_module("xraypack.analyse")  # callable, see _Package
    raise AttributeError(f"module 'xraypack' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))


class _CallableAnalyse(types.ModuleType):
    """The :mod:`xraypack.analyse` package, callable as its :func:`~xraypack.analyse.analyse`.

    ``xraypack.analyse`` names both the sub-package and the function; calling
    the package calls the function, so ``xp.analyse(table)`` works whichever
    was imported first.
    """

    def __call__(self, *args, **kwargs):
        return self.analyse(*args, **kwargs)

    @property
    def __signature__(self):
        import inspect

        return inspect.signature(self.analyse)


class _Package(types.ModuleType):
    """This package: binding its sub-package ``analyse`` makes that callable."""

    def __setattr__(self, name, value):
        if name == "analyse" and type(value) is types.ModuleType:
            value.__class__ = _CallableAnalyse
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package
