"""The one entry point of the analyser: :func:`analyse` a rod table.

>>> from xraypack.analyse import analyse          # doctest: +SKIP
>>> a = analyse(read_rod_table("rods.csv"))       # doctest: +SKIP
>>> a.summary()["phi"], a.write("out")            # doctest: +SKIP
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..outputs import atomic_dir
from ..rodtable import RodTable
from .boundary import Layer, boundary_layer, bulk_phi
from .geometry import DEFAULT_N_ETA, RodSlicer
from .profiles import (LAYERS, Profile, S_r, S_wall, S_z, default_bin, default_r_max, default_z_range,
                       nematic, phi_r, phi_wall, phi_z)

__all__ = ["Analysis", "analyse"]


@dataclass
class Analysis:
    """Everything the analyser computes for one rod table.

    Attributes
    ----------
    table : RodTable
    L, bin : float
        Median rod length and bin width, in the table's units.
    phi, S : float
        Global packing fraction (``table.packing_fraction()``) and nematic order.
    profiles : dict of str to Profile
        ``phi_z``, ``phi_r``, ``S_z``, ``S_r``, ``S_wall`` (empty for a periodic box).
    layers : dict of str to Layer
        ``side``, ``bottom``, ``top`` and ``nearest`` (phi/phi_inf against distance).
    phi_inf, phi_inf_err, bulk_margin : float
        Bulk packing fraction, its standard error (``None`` if unknown) and the
        wall margin of the bulk region.
    options : dict
        The region restrictions and accuracy knobs used.
    """

    table: RodTable
    L: float
    bin: float
    phi: float
    S: float
    profiles: dict[str, Profile] = field(default_factory=dict)
    layers: dict[str, Layer] = field(default_factory=dict)
    phi_inf: float | None = None
    phi_inf_err: float | None = None
    bulk_margin: float | None = None
    options: dict = field(default_factory=dict)

    @property
    def has_walls(self) -> bool:
        """False for a periodic box: then only phi and S are defined."""
        return not self.table.is_periodic

    def summary(self) -> dict:
        """Scalars: rod count, phi, S, phi_inf, boundary-layer values and fit parameters."""
        t = self.table
        out = {
            "n_rods": t.n, "shape": t.shape, "units": t.units, "L": self.L, "bin": self.bin,
            "geometry": "periodic_box" if t.is_periodic else "cylinder",
            "container_radius": t.container_radius, "container_height": t.container_height,
            "phi": self.phi, "S": self.S,
        }
        if not self.has_walls:
            out["note"] = "periodic box: no walls, so no profiles or boundary layers"
            return out
        out.update({"phi_inf": self.phi_inf, "phi_inf_err": self.phi_inf_err, "bulk_margin": self.bulk_margin})
        out.update({k: v for k, v in self.options.items()})
        for name, layer in self.layers.items():
            for k, v in layer.summary(self.L).items():
                out[f"{name}_{k}"] = v
        return out

    def write(self, folder: str | os.PathLike, *, plots: bool = True) -> Path:
        """Write the profile CSVs, ``boundary_layers.csv``, ``summary.json`` and PNG plots.

        All or nothing: the files appear only if every one was written.
        """
        folder = Path(folder)
        with atomic_dir(folder, what="profiles output folder") as tmp:
            summary = self.summary()
            (tmp / "summary.json").write_text(json.dumps(_jsonable(summary), indent=2) + "\n")
            if self.has_walls:
                self._write_csvs(tmp)
                if plots:
                    from ..figures.profiles import plot_analysis

                    plot_analysis(self, tmp)
        return folder

    def _write_csvs(self, tmp: Path) -> None:
        L = self.L
        p = self.profiles
        for name, coord, value in (("phi_z", "z", "phi"), ("phi_r", "r", "phi")):
            pr = p[name]
            _write_columns(tmp / f"{name}.csv", {coord: pr.centers, value: pr.value,
                                                f"{coord}_over_L": pr.centers / L,
                                                f"{coord}_lo": pr.edges[:-1], f"{coord}_hi": pr.edges[1:]})
        for name, coord in (("S_z", "z"), ("S_r", "r"), ("S_wall", "d")):
            pr = p[name]
            _write_columns(tmp / f"{name}.csv", {coord: pr.centers, "S": pr.value, "n": pr.n,
                                                f"{coord}_over_L": pr.centers / L})
        for name, layer in self.layers.items():
            pr = layer.profile
            cols = {"d": pr.centers, "phi_over_phi_inf": pr.value, "d_over_L": pr.centers / L}
            if layer.fit is not None:
                cols["fit"] = layer.fit(pr.centers)
            _write_columns(tmp / f"phi_wall_{name}.csv", cols)
        rows = []
        for name, layer in self.layers.items():
            s = layer.summary(L)
            rows.append([name, s["delta_L"], s["delta_L_over_L"], s["delta_L_from"], s["delta_phi_over_phi_inf"],
                         s["C"], s["C_excess"]] + [s.get(k, "") for k in (
                             "fit_A", "fit_A_err", "fit_lambda", "fit_lambda_err", "fit_beta", "fit_beta_err")])
        head = ("layer,delta_L,delta_L_over_L,delta_L_from,delta_phi_over_phi_inf,C,C_excess,"
                "fit_A,fit_A_err,fit_lambda,fit_lambda_err,fit_beta,fit_beta_err")
        lines = [f"# phi_inf: {self.phi_inf!r}", f"# L: {L!r}", head]
        lines += [",".join(_fmt(v) for v in row) for row in rows]
        (tmp / "boundary_layers.csv").write_text("\n".join(lines) + "\n")


def _fmt(v) -> str:
    if isinstance(v, (float, np.floating)):
        return f"{float(v):.9g}"
    return str(v)


def _write_columns(path: Path, cols: dict) -> None:
    names = list(cols)
    arrays = [np.asarray(cols[k]) for k in names]
    lines = [",".join(names)]
    for row in zip(*arrays):
        lines.append(",".join(str(int(v)) if np.issubdtype(type(v), np.integer) else f"{float(v):.9g}"
                              for v in row))
    path.write_text("\n".join(lines) + "\n")


def _jsonable(d: dict) -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, (np.floating, float)):
            v = float(v)
            v = v if math.isfinite(v) else None
        elif isinstance(v, np.integer):
            v = int(v)
        out[k] = v
    return out


def analyse(table: RodTable, *, bin: float | None = None, r_max: float | None = None,
            z_range: tuple[float, float] | None = None, bulk_margin: float | None = None,
            fit_range: float | None = None, n_eta: int = DEFAULT_N_ETA, n_xi: int | None = None) -> Analysis:
    """All profiles, boundary layers and scalars of a rod table.

    Parameters
    ----------
    table : RodTable
    bin : float, optional
        Bin width in the table's units (default L/10, L the median rod length).
    r_max : float, optional
        Radial limit of the phi(z), bottom and top regions (default ``R - 0.3 L``).
    z_range : (float, float), optional
        Height limits of the phi(r) and side regions (default ``(L/2, H - L/2)``).
    bulk_margin : float, optional
        Wall margin of the bulk region that defines phi_inf (default L/2).
    fit_range : float, optional
        Distances fitted by the stretched exponential (default 1.5 L).
    n_eta, n_xi : int, optional
        Accuracy knobs of :class:`~xraypack.analyse.geometry.RodSlicer`.

    Returns
    -------
    Analysis
        For a periodic box (metadata ``geometry: periodic_box``) only ``phi``
        and ``S`` are filled: there are no walls to measure profiles against.
    """
    if table.n == 0:
        raise InputError("analyse: the rod table has no rods")
    L = table.median_length
    S = float(np.mean(nematic(table.axes[:, 2])))
    binw = default_bin(table) if bin is None else float(bin)
    if not (math.isfinite(binw) and binw > 0):
        raise InputError(f"bin must be a positive length, got {bin!r}")
    a = Analysis(table=table, L=L, bin=binw, phi=table.packing_fraction(), S=S)
    if table.is_periodic:
        return a
    R, H = table.container_radius, table.container_height
    r_max = default_r_max(table) if r_max is None else float(r_max)
    if not 0 < r_max <= R:
        raise InputError(f"r_max {r_max!r} must be in (0, R = {R!r}] (R - 0.3 L = {R - 0.3 * L:.4g})")
    z_range = default_z_range(table) if z_range is None else tuple(map(float, z_range))
    if not (0 <= z_range[0] < z_range[1] <= H):
        raise InputError(f"z_range {z_range!r} must satisfy 0 <= z0 < z1 <= H = {H!r} (L = {L:.4g})")
    slicer = RodSlicer(table, n_eta=n_eta, n_xi=n_xi)
    a.options = {"r_max": r_max, "z_min": z_range[0], "z_max": z_range[1], "n_eta": slicer.n_eta,
                 "n_xi": slicer.n_xi}
    a.profiles = {
        "phi_z": phi_z(table, bin=binw, r_max=r_max, slicer=slicer),
        "phi_r": phi_r(table, bin=binw, z_range=z_range, slicer=slicer),
        "S_z": S_z(table, bin=binw), "S_r": S_r(table, bin=binw), "S_wall": S_wall(table, bin=binw),
    }
    margin = 0.5 * L if bulk_margin is None else float(bulk_margin)
    a.phi_inf, a.phi_inf_err, a.bulk_margin = bulk_phi(table, slicer, margin)
    if not a.phi_inf > 0:
        raise InputError("analyse: no rod material in the bulk region, so phi_inf is 0 (is the container right?)")
    for layer in LAYERS + ("nearest",):
        prof = (a.profiles["phi_z"] if layer == "bottom" else
                phi_wall(table, layer, bin=binw, r_max=r_max, z_range=z_range, slicer=slicer))
        prof = Profile(f"phi_{layer}", "d", prof.edges, prof.value, volume=prof.volume)
        a.layers[layer] = boundary_layer(table, prof, a.phi_inf, slicer, fit_range=fit_range,
                                         r_max=r_max, z_range=z_range)
    return a
