"""Shared fixtures and named data files for the tests."""

from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: The bundled sample volumes and true rod tables (package data; named in xraypack.samples).
SAMPLE_VOLUMES = ROOT / "xraypack" / "data"
def _shared_real_data() -> Path:
    """``shared/data/real`` beside the checkout (CI), or beside any folder above it."""
    for folder in ROOT.parents:
        candidate = folder / "shared" / "data" / "real"
        if candidate.is_dir():
            return candidate
    return ROOT.parent / "shared" / "data" / "real"


#: Real CT volumes from public repositories (no ground truth), see ../shared/data/README.md.
SHARED_DATA = _shared_real_data()
PCL_FIBRES = SHARED_DATA / "pcl-fibre-scaffold-128.tif"
NERVE_TUBES = SHARED_DATA / "nerve-tubes-128.tif"


@pytest.fixture
def rng():
    import numpy as np

    return np.random.default_rng(12345)
