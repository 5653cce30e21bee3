"""The PSF width against the rod diameter: a blur too wide for the rods' sizes and phi is warned of."""

import numpy as np
import pytest

from conftest import SAMPLE_VOLUMES
from xraypack.rodtable import read_rod_table
from xraypack.segment import segment_volume
from xraypack.segment.pipeline import MAX_BLUR_PER_DIAMETER
from xraypack.synth.ct import render_ct


@pytest.mark.parametrize("blur, warned", [(0.8, False), (2.5, True)])
def test_a_psf_wide_against_the_rods_is_warned_of(blur, warned):
    # the alpha4 sample's rods (D 3.2 mm) at 8 voxels per diameter
    truth = read_rod_table(SAMPLE_VOLUMES / "alpha4.csv")
    vol = render_ct(truth, voxel_size=0.4, blur=blur, cnr=6.0, air=0.1, dtype="uint8", seed=2)
    res = segment_volume(vol, shape=truth.shape)
    lim = res.report["blur_limit"]
    # against the ratio rendered, blur / 8: within a quarter at 0.8; the fits read a wide blur low (2.0 voxels
    # for 2.5) and its rods wide (8.8 voxels for 8), so 0.31 reads 0.23, still beyond the limit
    if warned:
        assert MAX_BLUR_PER_DIAMETER < lim["blur_per_diameter"] <= blur / 8.0
    else:
        assert lim["blur_per_diameter"] == pytest.approx(blur / 8.0, rel=0.25)
    assert lim["enough"] is (not warned) and (lim["blur_per_diameter"] > MAX_BLUR_PER_DIAMETER) is warned
    assert bool([w for w in res.report["warnings"] if "of the rod diameter" in w and "uncertain" in w]) is warned
