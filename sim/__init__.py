"""sim: jamming simulator of frictionless spherocylinders (Numba).

N spherocylinders of aspect ratio ``alpha = (l + 2a) / 2a`` are grown in a
cylinder (side wall, floor and lid) or a periodic cube, relaxed with harmonic
contacts after each step, and bracketed to the jamming fraction phi_J
(:func:`jam`). The result is a :class:`xraypack.rodtable.RodTable`.

Only :mod:`xraypack.rodtable` and :mod:`xraypack.errors` are used from xraypack.
"""

from .geometry import point_segment_distance, segment_distance, segment_distances
from .protocol import JamResult, Options, fit_power_law, jam, phi_estimate
from .scene import Scene

__all__ = ["jam", "JamResult", "Options", "Scene", "segment_distance", "segment_distances",
           "point_segment_distance", "fit_power_law", "phi_estimate"]
