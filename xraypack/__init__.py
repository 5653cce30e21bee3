"""xraypack: X-ray tomography of granular rod packings, with a jamming simulator.

Stages, each a sub-package or module named after it:

- :mod:`xraypack.rodtable` - the rod table, the one format every stage writes;
- :mod:`xraypack.volume` - CT volumes (TIFF) in and out, with their voxel size;
- :mod:`xraypack.segment` - scan -> rods (binarise, distance transform, watershed, PCA, top cut);
- :mod:`xraypack.analyse` - phi(z), phi(r), S(z), S(r), boundary layers, model fits;
- :mod:`xraypack.synth` - rod table -> CT-like volume (test fixtures, round trips);
- :mod:`xraypack.compare` - matching two rod tables (round-trip accuracy);
- :mod:`xraypack.render` and :mod:`xraypack.figures` - pictures;
- :mod:`sim` (a separate package) - the jamming simulator.
"""

__version__ = "0.1.0"

from .errors import InputError  # noqa: E402
from .rodtable import RodTable, read_rod_table  # noqa: E402

__all__ = ["InputError", "RodTable", "read_rod_table", "__version__"]
