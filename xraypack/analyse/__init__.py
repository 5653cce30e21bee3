"""The analyser: profiles, boundary layers and model fits of any rod table.

- :func:`analyse` -> :class:`Analysis`: phi(z), phi(r), S(z), S(r), S against
  the nearest wall, phi/phi_inf against wall distance, boundary layers, with
  ``.summary()`` and ``.write(folder)``;
- :mod:`.geometry`: :class:`RodSlicer`, rod volume inside co-axial cylinders;
- :mod:`.profiles`, :mod:`.boundary`: the single profiles and layer values;
- :mod:`.fits`: the boundary-layer model phi(R, H) fitted to many containers.
"""

from .analysis import Analysis, analyse
from .geometry import RodSlicer

__all__ = ["Analysis", "analyse", "RodSlicer"]
