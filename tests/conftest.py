"""Shared fixtures and named data files for the tests."""

from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: The bundled sample volumes and true rod tables (package data; named in xraypack.samples).
SAMPLE_VOLUMES = ROOT / "xraypack" / "data"
#: Crops of real CT volumes from public repositories (no ground truth): tests/data/real/README.md.
REAL_DATA = ROOT / "tests" / "data" / "real"
PCL_FIBRES = REAL_DATA / "quanfima-pcl-fibres-96.tif"
NERVE_TUBES = REAL_DATA / "qim3d-nerve-tubes-64.tif"
FIBRE_COMPOSITE = REAL_DATA / "qim3d-fibres-64.tif"


@pytest.fixture
def rng():
    import numpy as np

    return np.random.default_rng(12345)
