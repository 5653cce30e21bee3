"""Generate the bundled sample volumes and their true rod tables.

Run from the repository root::

    python sample_volumes/make_samples.py            # all samples
    python sample_volumes/make_samples.py --only alpha4 --placement deposit
    python sample_volumes/make_samples.py --placement table   # re-render, same rods

Each sample is a rod table (``NAME.csv``, the truth), the CT-like volume
rendered from it (``NAME.tif``) and the ground-truth labels (``NAME_labels.tif``),
written to ``xraypack/data/`` (package data, so an installed xraypack finds
them; :mod:`xraypack.samples` names them). The packings come from the jamming
simulator (``sim.jam``) when it is importable and ``--placement`` is ``auto``
or ``jam``; otherwise from :func:`xraypack.synth.deposit`, a random deposition
under gravity. A jammed packing is scaled so that its rods have the sample's
diameter. Everything is seeded: the same code gives the same files.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from xraypack.rodtable import RodTable  # noqa: E402
from xraypack.synth import default_grid, deposit, render_ct  # noqa: E402
from xraypack.volume import write_volume  # noqa: E402

DATA = ROOT / "xraypack" / "data"

#: name -> placement (rods and container, mm) and rendering (CT options).
SPECS = {
    "alpha8_narrow": dict(
        what="alpha = 8 acrylic rods (D = 3.2 mm, L = 25.6 mm) in the paper's narrow container "
             "(R = 22.5 mm, H = 74 mm before scaling to D), acrylic wall and floor 3 mm, "
             "realistic scan: blur, CNR 5, rings, cupping, drift, air above zero; 8 voxels per diameter",
        alpha=8, diameter=3.2, radius=22.5, height=74.0, shape="cylinder", phi_guess=0.44, seed=8,
        render=dict(voxel_size=0.4, wall=3.0, blur=0.8, cnr=5.0, air=0.12, rings=0.04, cupping=0.15,
                    drift=0.06, dtype="uint8"),
    ),
    "alpha4": dict(
        what="alpha = 4 acrylic rods (D = 3.2 mm, L = 12.8 mm) in a container R = 19.2 mm = 1.5 L, "
             "H = 37 mm = 2.9 L, no wall, mild blur and noise (CNR 8); 8 voxels per diameter",
        alpha=4, diameter=3.2, radius=19.2, height=37.0, shape="cylinder", phi_guess=0.55, seed=4,
        render=dict(voxel_size=0.4, blur=0.7, cnr=8.0, air=0.1, dtype="uint8"),
    ),
    "alpha16_long": dict(
        what="long alpha = 16 rods (D = 1.6 mm, L = 25.6 mm) in a narrow container R = 15.4 mm = 0.6 L, "
             "H = 30.7 mm = 1.2 L, acrylic wall 1.5 mm, blur, CNR 6; 8 voxels per diameter",
        alpha=16, diameter=1.6, radius=15.4, height=30.7, shape="cylinder", phi_guess=0.25, seed=16,
        render=dict(voxel_size=0.2, wall=1.5, blur=0.8, cnr=6.0, air=0.1, cupping=0.1, dtype="uint8"),
    ),
    "spheres": dict(
        what="glass spheres (alpha = 1, D = 3.2 mm) in an acrylic container R = 12.8 mm = 4 D, "
             "H = 25.6 mm = 8 D, wall 1.5 mm darker than the glass, blur, CNR 6; 12.8 voxels per diameter",
        alpha=1, diameter=3.2, radius=12.8, height=25.6, shape="spherocylinder", phi_guess=0.6, seed=1,
        render=dict(voxel_size=0.25, wall=1.5, wall_level=0.45, blur=0.8, cnr=6.0, air=0.1,
                    dtype="uint8"),
    ),
}


def jammed(spec) -> RodTable | None:
    """A jammed packing from the simulator, scaled to the spec's rod diameter; None if no simulator."""
    try:
        import sim
    except ImportError:
        return None
    if not hasattr(sim, "jam"):
        return None
    flat = spec["shape"] == "cylinder"
    # The simulator's rods are spherocylinders. For flat-ended cylinders of aspect
    # ratio alpha, jam spherocylinders of alpha + 1 and keep their core: the
    # cylinder of length L - D lies inside the spherocylinder, so the rods still
    # never overlap (they touch side to side; their flat ends keep a gap of up to
    # a from whatever the cap touched).
    alpha_jam = spec["alpha"] + 1 if flat else spec["alpha"]
    a = spec["diameter"] / 2
    length = alpha_jam * spec["diameter"]
    v_rod = math.pi * a * a * (length - 2 * a) + 4 / 3 * math.pi * a**3
    # rods grow until they jam: choose n so that they jam near the spec's size
    n = int(spec["phi_guess"] * math.pi * spec["radius"] ** 2 * spec["height"] / v_rod)
    result = sim.jam(alpha_jam, n, radius=spec["radius"], height=spec["height"], seed=spec["seed"])
    t = result.table
    s = spec["diameter"] / float(np.median(t.diameters))
    lengths = (t.lengths - t.diameters) * s if flat else t.lengths * s
    meta = {k: v for k, v in t.meta.items() if k not in ("phi", "alpha")}
    return RodTable(centers=t.centers * s, axes=t.axes, lengths=lengths, diameters=t.diameters * s,
                    shape=spec["shape"], container_radius=t.container_radius * s,
                    container_height=t.container_height * s, source=t.source, units="mm",
                    meta={**meta, "alpha": float(spec["alpha"]), "placement": "sim.jam", "scaled_by": s,
                          "jammed_shape": f"{t.shape} alpha {alpha_jam:g}, phi_J {t.packing_fraction():.4f}"})


#: Metadata keys of the sample tables; any other (the simulator's run record,
#: in its own units before scaling) is kept with a ``jam_`` prefix.
KEEP = {"geometry", "seed", "alpha", "placement", "scaled_by", "jammed_shape", "phi", "voxel_size",
        "volume_origin", "volume_shape", "render", "made_by"}


def tidy_meta(table: RodTable) -> RodTable:
    meta = {(k if k in KEEP or k.startswith("jam_") else f"jam_{k}"): v for k, v in table.meta.items()}
    return RodTable(centers=table.centers, axes=table.axes, lengths=table.lengths,
                    diameters=table.diameters, shape=table.shape, container_radius=table.container_radius,
                    container_height=table.container_height, source=table.source, units=table.units,
                    ids=table.ids, meta=meta, columns=table.columns)


def make(name: str, placement: str = "auto") -> dict:
    spec = SPECS[name]
    t0 = time.perf_counter()
    table = None
    if placement == "table":
        # re-render the bundled truth table (new rendering options, same rods)
        from xraypack.rodtable import read_rod_table

        table = read_rod_table(DATA / f"{name}.csv")
    elif placement in ("auto", "jam"):
        table = jammed(spec)
    if table is None:
        if placement == "jam":
            raise SystemExit("make_samples: --placement jam but sim.jam is not importable")
        table = deposit(alpha=spec["alpha"], diameter=spec["diameter"], radius=spec["radius"],
                        height=spec["height"], shape=spec["shape"], seed=spec["seed"])
    table = tidy_meta(table)
    render = dict(spec["render"])
    seed = spec["seed"]
    vol, labels = render_ct(table, seed=seed, labels=True, **render)
    grid = default_grid(table, render["voxel_size"], wall=render.get("wall", 0.0))
    assert grid.shape == vol.shape
    table = table.with_meta(
        phi=table.packing_fraction(), voxel_size=render["voxel_size"],
        volume_origin=list(grid.origin), volume_shape=list(grid.shape),
        render=" ".join(f"{k}={v}" for k, v in render.items()) + f" seed={seed}",
        made_by="sample_volumes/make_samples.py",
    )
    DATA.mkdir(parents=True, exist_ok=True)
    table.write(DATA / f"{name}.csv")
    write_volume(DATA / f"{name}.tif", vol.data, voxel_size=vol.voxel_size, compress=True)
    write_volume(DATA / f"{name}_labels.tif", labels.astype(np.uint16), voxel_size=vol.voxel_size,
                 compress=True)
    size = sum((DATA / f).stat().st_size for f in (f"{name}.csv", f"{name}.tif", f"{name}_labels.tif"))
    info = dict(name=name, rods=table.n, phi=table.packing_fraction(), shape=vol.shape,
                placement=table.meta.get("placement"), mb=size / 1e6, seconds=time.perf_counter() - t0)
    print(f"{name}: {info['rods']} rods, phi {info['phi']:.3f}, {info['placement']}, volume {vol.shape} "
          f"{vol.data.dtype}, {info['mb']:.2f} MB, {info['seconds']:.1f} s")
    return info


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", choices=sorted(SPECS), action="append", help="make only these samples")
    ap.add_argument("--placement", choices=("auto", "jam", "deposit", "table"), default="auto",
                    help="auto: sim.jam when importable, else deposition; table: re-render the "
                         "bundled truth tables (same rods)")
    args = ap.parse_args()
    total = sum(make(name, args.placement)["mb"] for name in (args.only or SPECS))
    print(f"total {total:.2f} MB in {DATA}")


if __name__ == "__main__":
    main()
