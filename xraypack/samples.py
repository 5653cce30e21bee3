"""The bundled sample volumes: small CT-like scans with their true rod tables.

Named constants in the MDAnalysis style, for tests, examples and ``xraypack
demo``. Each sample has a volume (uint8 ImageJ TIFF, zlib, with its voxel size
in mm), the ground-truth labels (uint16: rod row i of the table is i + 1) and
the rod table the volume was rendered from. They are made by
``sample_volumes/make_samples.py`` (see ``sample_volumes/README.md``) and ship
as package data, so an installed xraypack finds them.

The volume's grid is the renderer's default (:func:`xraypack.synth.default_grid`):
the container axis at the x-y centre of the volume; the table's metadata gives
``voxel_size``, ``volume_shape`` and ``volume_origin`` (``z0,y0,x0`` mm, the
outer corner of voxel (0, 0, 0)), so voxel ``(k, j, i)`` has its centre at
``(x0 + (i + 0.5) dx, y0 + (j + 0.5) dy, z0 + (k + 0.5) dz)`` in the table's frame.

Examples
--------
>>> from xraypack.samples import SAMPLE_ALPHA8_NARROW, SAMPLE_ALPHA8_NARROW_RODS
>>> SAMPLE_ALPHA8_NARROW.name
'alpha8_narrow.tif'
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

__all__ = [
    "DATA", "Sample", "SAMPLES", "DEMO", "sample",
    "SAMPLE_ALPHA8_NARROW", "SAMPLE_ALPHA8_NARROW_RODS", "SAMPLE_ALPHA8_NARROW_LABELS",
    "SAMPLE_ALPHA4", "SAMPLE_ALPHA4_RODS", "SAMPLE_ALPHA4_LABELS",
    "SAMPLE_ALPHA16_LONG", "SAMPLE_ALPHA16_LONG_RODS", "SAMPLE_ALPHA16_LONG_LABELS",
    "SAMPLE_SPHERES", "SAMPLE_SPHERES_RODS", "SAMPLE_SPHERES_LABELS",
]

#: Folder of the sample files (package data).
DATA = Path(__file__).resolve().parent / "data"


@dataclass(frozen=True)
class Sample:
    """One bundled sample: its volume, true rod table and label volume."""

    name: str
    volume: Path
    rods: Path
    labels: Path
    description: str


def _sample(name: str, description: str) -> Sample:
    return Sample(name, DATA / f"{name}.tif", DATA / f"{name}.csv", DATA / f"{name}_labels.tif",
                  description)


#: All samples by name.
SAMPLES = {
    s.name: s
    for s in (
        _sample("alpha8_narrow", "alpha = 8 rods in the paper's narrow container (2R = 1.8 L, H = 3.0 L), "
                                 "wall and floor, realistic noise (CNR 5), rings, cupping, drift"),
        _sample("alpha4", "alpha = 4 rods, R = 1.5 L, H = 2.9 L, no wall, mild noise (CNR 8)"),
        _sample("alpha16_long", "long alpha = 16 rods at 8 voxels per diameter in a narrow container "
                                "(2R = 1.3 L, H = 1.3 L), wall, CNR 6"),
        _sample("spheres", "glass spheres (alpha = 1) in an acrylic container, R = 4 D, H = 8 D, CNR 6"),
    )
}

SAMPLE_ALPHA8_NARROW = SAMPLES["alpha8_narrow"].volume
SAMPLE_ALPHA8_NARROW_RODS = SAMPLES["alpha8_narrow"].rods
SAMPLE_ALPHA8_NARROW_LABELS = SAMPLES["alpha8_narrow"].labels
SAMPLE_ALPHA4 = SAMPLES["alpha4"].volume
SAMPLE_ALPHA4_RODS = SAMPLES["alpha4"].rods
SAMPLE_ALPHA4_LABELS = SAMPLES["alpha4"].labels
SAMPLE_ALPHA16_LONG = SAMPLES["alpha16_long"].volume
SAMPLE_ALPHA16_LONG_RODS = SAMPLES["alpha16_long"].rods
SAMPLE_ALPHA16_LONG_LABELS = SAMPLES["alpha16_long"].labels
SAMPLE_SPHERES = SAMPLES["spheres"].volume
SAMPLE_SPHERES_RODS = SAMPLES["spheres"].rods
SAMPLE_SPHERES_LABELS = SAMPLES["spheres"].labels

#: The sample ``xraypack demo`` runs on.
DEMO = SAMPLES["alpha8_narrow"]


def sample(name: str) -> Sample:
    """The sample called `name`; InputError naming the choices if there is none.

    Parameters
    ----------
    name : str
        A key of :data:`SAMPLES`.

    Returns
    -------
    Sample
        Paths of its volume, true rod table and label volume, and its description.

    Raises
    ------
    InputError
        If there is no sample of that name.
    """
    from .errors import InputError

    try:
        return SAMPLES[name]
    except KeyError:
        raise InputError(f"sample {name!r}: no such sample (choose from {', '.join(SAMPLES)})") from None
