"""Scenes for the segmentation tests and benchmarks: rod tables and CT-like volumes.

No tests here; ``tests/test_segment_roundtrip.py`` and ``benchmarks/bench_segment.py`` import it.

``layered`` builds a dense, hard scene by hand (until the simulator's jammed
packings land): layers of horizontal rods, one rod diameter apart, each layer
at a random azimuth; in a layer, parallel lines of rods 1.02 D apart, rods end
to end along each line with small random gaps. Every rod touches (to a few
per cent of D) its side neighbours, crosses the rods of the layers above and
below, and many touch the container wall. ``ct`` turns a partial-volume
rendering into a scan: Gaussian point-spread function and Gaussian noise at a
given contrast-to-noise ratio.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from xraypack.rodtable import RodTable


def layered(*, radius, height, diameter, length, n=None, seed=0, side_gap=0.02, layer_gap=0.02):
    """Layers of horizontal rods in a cylinder; `n` rods kept at random (all if None)."""
    rng = np.random.default_rng(seed)
    a = diameter / 2
    centers, axes = [], []
    z = a * (1 + layer_gap)
    while z + a <= height:
        th = rng.uniform(0, np.pi)
        u = np.array([np.cos(th), np.sin(th), 0.0])
        w = np.array([-np.sin(th), np.cos(th), 0.0])
        pitch = diameter * (1 + side_gap)
        off0 = rng.uniform(0, pitch)
        for off in np.arange(-radius + off0, radius, pitch):
            # chord of the circle of radius R - a (rod ends stay inside the wall) at this offset
            rr = radius - a
            if abs(off) >= rr - a:
                continue
            half = np.sqrt((rr) ** 2 - (abs(off) + a) ** 2)
            s = -half + rng.uniform(0, 0.5) * diameter
            while s + length <= half:
                c = off * w + (s + length / 2) * u
                centers.append([c[0], c[1], z])
                axes.append(u)
                s += length + rng.uniform(0.05, 0.6) * diameter
        z += diameter * (1 + layer_gap)
    centers, axes = np.array(centers), np.array(axes)
    if n is not None and n < len(centers):
        keep = np.sort(rng.choice(len(centers), n, replace=False))
        centers, axes = centers[keep], axes[keep]
    m = len(centers)
    return RodTable(centers=centers, axes=axes, lengths=np.full(m, length), diameters=np.full(m, diameter),
                    shape="cylinder", container_radius=radius, container_height=height, source="synthetic",
                    meta={"placement": "layered", "seed": seed})


def ct(frac, *, blur=1.5, cnr=4.0, seed=0, air=1000.0, rod=3000.0):
    """CT-like uint16 scan of a material fraction: blur (voxels) then noise (contrast / cnr)."""
    img = ndimage.gaussian_filter(np.asarray(frac, np.float32), blur) if blur else np.asarray(frac, np.float32)
    img = air + (rod - air) * img
    if cnr:
        img += np.random.default_rng(seed).normal(0, (rod - air) / cnr, img.shape).astype(np.float32)
    return np.clip(img, 0, 65535).astype(np.uint16)
