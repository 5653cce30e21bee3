"""The one entry point of the analyser: :func:`analyse` a rod table.

>>> from xraypack.analyse import analyse          # doctest: +SKIP
>>> a = analyse(read_rod_table("rods.csv"))       # doctest: +SKIP
>>> a.summary()["phi"], a.write("out")            # doctest: +SKIP
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..outputs import atomic_dir
from ..rodtable import RodTable
from .boundary import Layer, boundary_layer, bulk_phi
from .checks import check_frame, phi_warnings
from .geometry import DEFAULT_N_ETA, RodSlicer, WeightedSlicer, check_accuracy
from .profiles import (LAYERS, Profile, S_r, S_wall, S_z, default_bin, default_r_max, default_z_range,
                       nematic, phi_r, phi_wall, phi_z, standard_error)
from .uncertainty import DEFAULT_N_BOOT, DEFAULT_SEED, bootstrap, check_n_boot, standard_errors
from .window import Window, WindowSlicer, table_window

__all__ = ["Analysis", "analyse"]

#: Why a table whose container wall was not seen has no side or nearest-wall layer.
NO_SIDE_WALL = ("container wall not seen (the scan's field of view lies inside it): no side-wall or "
                "nearest-wall boundary layer")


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
    phi_err, S_err : float or None
        Their standard errors (1 sigma), exact for independent rods and
        without resampling: ``phi_err = sqrt(N var(v)) / V`` from the rod
        volumes ``v`` (what the bootstrap over rods converges to; 0 when all
        rods have one volume, since the number of rods is fixed), ``S_err`` the
        rods' standard deviation of ``(3 cos^2 theta - 1)/2`` over ``sqrt(N)``.
        See :mod:`xraypack.analyse.uncertainty`.
    profiles : dict of str to Profile
        ``phi_z``, ``phi_r``, ``S_z``, ``S_r``, ``S_wall`` (empty for a periodic box);
        each ``Profile.err`` holds the standard error of every bin.
    layers : dict of str to Layer
        ``side``, ``bottom``, ``top`` and ``nearest`` (phi/phi_inf against distance),
        with the standard errors of their values in ``Layer.errors``.
    phi_inf, phi_inf_err, bulk_margin : float
        Bulk packing fraction, its standard error and the wall margin of the
        bulk region. The error is the slab estimate where there are three slabs
        or more (it keeps the packing's correlations: on jammed packings it
        matches the scatter between packings, where the bootstrap over rods is
        about 5x too large), else the bootstrap over rods; ``None`` if unknown.
    phi_inf_err_slabs : float or None
        The scatter of phi over slabs of height L in the bulk over the square
        root of their number (``None`` with fewer than three slabs).
    phi_inf_err_bootstrap : float or None
        The bootstrap over rods (``None`` without resamples).
    n_boot, seed : int
        Bootstrap resamples (0: none) and their seed.
    options : dict
        The region restrictions and accuracy knobs used.
    warnings : list of str
        What makes the numbers doubtful: rod centres outside the container,
        overlapping rods, phi above 1 (:mod:`xraypack.analyse.checks`).
    grey : GreyPhi or None
        The grey-value phi of the scan on the same bins, when given
        (:func:`xraypack.analyse.greyphi.grey_for_analysis`).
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
    phi_err: float | None = None
    S_err: float | None = None
    phi_inf_err_slabs: float | None = None
    phi_inf_err_bootstrap: float | None = None
    n_boot: int = 0
    seed: int = DEFAULT_SEED
    warnings: list = field(default_factory=list)
    grey: object | None = None
    window: Window | None = None
    walls: dict | None = None

    @property
    def has_walls(self) -> bool:
        """False for a periodic box: then only phi and S are defined."""
        return not self.table.is_periodic

    @property
    def has_side_wall(self) -> bool:
        """False when the table says its container wall was not seen (metadata ``container: not seen``).

        A scan of part of a packing (its field of view inside the container)
        has a radius but no wall: the side and nearest-wall layers are not measured.
        """
        if self.walls is not None:
            return self.walls["side"]
        return self.has_walls and str(self.table.meta.get("container", "")).strip() != "not seen"

    def summary(self) -> dict:
        """Scalars: rod count, phi, S, phi_inf, boundary-layer values and fit parameters.

        Every value with an uncertainty has its standard error (1 sigma) under
        the same name with ``_err`` (see :mod:`xraypack.analyse.uncertainty`);
        ``bootstrap_resamples`` and ``bootstrap_seed`` say how it was made.
        """
        t = self.table
        out = {
            "n_rods": t.n, "shape": t.shape, "units": t.units, "L": self.L, "bin": self.bin,
            "geometry": "periodic_box" if t.is_periodic else "cylinder",
            "container_radius": t.container_radius, "container_height": t.container_height,
            "phi": self.phi, "S": self.S, "phi_err": self.phi_err, "S_err": self.S_err,
            "bootstrap_resamples": self.n_boot, "bootstrap_seed": self.seed,
        }
        if not self.has_walls:
            out["note"] = "periodic box: no walls, so no profiles or boundary layers"
            return out
        if self.window is not None:
            out["region"] = self.window.text()
            out["region_walls"] = ",".join(k for k, v in self.walls.items() if v) or "none"
            missing = [k for k, v in self.walls.items() if not v]
            if missing:
                out["note"] = (f"the region analysed ({self.window.text()}) is not bounded by a seen wall at its "
                               f"{', '.join(missing)}: no {', '.join(missing)} boundary layer"
                               + ("" if all(self.walls.values()) else ", no nearest-wall layer"))
        elif not self.has_side_wall:
            out["note"] = NO_SIDE_WALL
        out.update({"phi_inf": self.phi_inf, "phi_inf_err": self.phi_inf_err, "bulk_margin": self.bulk_margin,
                    "phi_inf_err_slabs": self.phi_inf_err_slabs,
                    "phi_inf_err_bootstrap": self.phi_inf_err_bootstrap})
        out.update({k: v for k, v in self.options.items()})
        for name, layer in self.layers.items():
            for k, v in layer.summary(self.L).items():
                out[f"{name}_{k}"] = v
        if self.grey is not None:
            out.update(self.grey.summary())
        if self.warnings:
            out["warnings"] = "; ".join(self.warnings)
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
                    if self.grey is not None:
                        from ..figures.greyphi import plot_grey

                        plot_grey(self, tmp)
        return folder

    def _write_csvs(self, tmp: Path) -> None:
        L = self.L
        p = self.profiles
        # The standard errors go in extra *_err columns after the others (nan where unknown).
        for name, coord, value in (("phi_z", "z", "phi"), ("phi_r", "r", "phi")):
            pr = p[name]
            cols = {coord: pr.centers, value: pr.value, f"{coord}_over_L": pr.centers / L,
                    f"{coord}_lo": pr.edges[:-1], f"{coord}_hi": pr.edges[1:], "phi_err": _err(pr)}
            if self.grey is not None:
                gp = self.grey.profiles[name]
                cols.update({"phi_grey": gp.value, "phi_grey_err": _err(gp)})
            _write_columns(tmp / f"{name}.csv", cols)
        for name, coord in (("S_z", "z"), ("S_r", "r"), ("S_wall", "d")):
            pr = p[name]
            _write_columns(tmp / f"{name}.csv", {coord: pr.centers, "S": pr.value, "n": pr.n,
                                                f"{coord}_over_L": pr.centers / L, "S_err": _err(pr)})
        for name, layer in self.layers.items():
            pr = layer.profile
            cols = {"d": pr.centers, "phi_over_phi_inf": pr.value, "d_over_L": pr.centers / L}
            if layer.fit is not None:
                cols["fit"] = layer.fit(pr.centers)
            cols["phi_over_phi_inf_err"] = _err(pr)
            _write_columns(tmp / f"phi_wall_{name}.csv", cols)
        fit_keys = ("fit_A", "fit_A_err", "fit_lambda", "fit_lambda_err", "fit_beta", "fit_beta_err")
        err_keys = ("delta_L_err", "delta_L_over_L_err", "delta_phi_over_phi_inf_err", "C_err", "C_excess_err")
        rows = []
        for name, layer in self.layers.items():
            s = layer.summary(L)
            rows.append([name, s["delta_L"], s["delta_L_over_L"], s["delta_L_from"], s["delta_phi_over_phi_inf"],
                         s["C"], s["C_excess"]] + [s.get(k, "") for k in fit_keys]
                        + [s.get(k, math.nan) for k in err_keys])
        head = ",".join(("layer,delta_L,delta_L_over_L,delta_L_from,delta_phi_over_phi_inf,C,C_excess",)
                        + fit_keys + err_keys)
        lines = [f"# phi_inf: {self.phi_inf!r}", f"# L: {L!r}", f"# phi_inf_err: {self.phi_inf_err!r}", head]
        lines += [",".join(_fmt(v) for v in row) for row in rows]
        (tmp / "boundary_layers.csv").write_text("\n".join(lines) + "\n")


def _err(profile: Profile) -> np.ndarray:
    """The profile's standard errors, or nan in every bin when they were not computed."""
    return profile.err if profile.err is not None else np.full(len(profile.value), np.nan)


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


def _phi_chain(table: RodTable, slicer, *, bin: float, r_max: float, z_range, margin: float,
               fit_range: float | None, walls: dict | None = None, window: Window | None = None) -> dict:
    """phi(z), phi(r), phi_inf and the four layers of `table`, from `slicer`'s rod volumes.

    The point estimate runs it on the table's :class:`RodSlicer` (a
    :class:`WindowSlicer` when the table's window cuts the container); each
    bootstrap resample on a :class:`WeightedSlicer` of it. Without material in
    the bulk region it stops after ``phi_inf`` (no ``layers``). `walls` (a
    window's): which of ``side``, ``bottom``, ``top`` bound the region; only
    their layers are measured (``nearest`` when all three do), and the bulk
    keeps its margin only at them.
    """
    out = {"phi_z": phi_z(table, bin=bin, r_max=r_max, slicer=slicer),
           "phi_r": phi_r(table, bin=bin, z_range=z_range, slicer=slicer)}
    if walls is None:
        out["phi_inf"], out["phi_inf_err_slabs"], out["bulk_margin"] = bulk_phi(table, slicer, margin)
        names = LAYERS + ("nearest",)
    else:
        out["phi_inf"], out["phi_inf_err_slabs"], out["bulk_margin"] = _window_bulk(table, slicer, margin, walls, window)
        names = tuple(k for k in LAYERS if walls[k]) + (("nearest",) if all(walls.values()) else ())
    if not out["phi_inf"] > 0:
        return out
    out["layers"] = {}
    for layer in names:
        prof = (out["phi_z"] if layer == "bottom" else
                phi_wall(table, layer, bin=bin, r_max=r_max, z_range=z_range, slicer=slicer))
        prof = Profile(f"phi_{layer}", "d", prof.edges, prof.value, volume=prof.volume)
        lay = boundary_layer(table, prof, out["phi_inf"], slicer, fit_range=fit_range, r_max=r_max, z_range=z_range)
        if walls is not None:
            lay = _window_layer(table, lay, slicer, out["phi_inf"], r_max=r_max, z_range=z_range)
        out["layers"][layer] = lay
    return out


def _window_bulk(table: RodTable, slicer, margin: float, walls: dict,
                 window: Window) -> tuple[float, float | None, float]:
    """phi of the window less a shell of `margin` at each wall that bounds it, its slab error, the margin.

    As :func:`~xraypack.analyse.boundary.bulk_phi` (slabs of height L, at
    least three for an error), with the regions' volumes inside the window.
    """
    R, H, L = table.container_radius, table.container_height, table.median_length
    wz0, wz1 = window.z_range
    m = min(margin, 0.5 * R, 0.25 * H)
    rho = R - m if walls["side"] else R
    z0 = m if walls["bottom"] else max(wz0, 0.0)
    z1 = H - m if walls["top"] else min(wz1, H)
    phi = float(slicer.total([rho], [z0], [z1])[0] / slicer.region_volume([rho], [z0], [z1])[0])
    k = int((z1 - z0) // L)
    err = None
    if k >= 3:
        e = z0 + L * np.arange(k + 1)
        slabs = slicer.total(np.full(k, rho), e[:-1], e[1:]) / slicer.region_volume(np.full(k, rho), e[:-1], e[1:])
        err = float(np.std(slabs, ddof=1) / math.sqrt(k))
    return phi, err, m if any(walls.values()) else 0.0


def _window_layer(table: RodTable, layer, slicer, phi_inf: float, *, r_max: float, z_range) -> object:
    """`layer` with its mean phi (``delta_phi_over_phi_inf``, ``C``) over the layer region's part in the window."""
    R, H, L, dL = table.container_radius, table.container_height, table.median_length, layer.delta_L
    z0, z1 = z_range
    if layer.name == "bottom":
        reg = ([r_max], [0.0], [dL])
    elif layer.name == "top":
        reg = ([r_max], [H - dL], [H])
    elif layer.name == "side":
        reg = ([R - dL, R], [z0, z0], [z1, z1])
    else:
        reg = ([R - dL, R], [dL, 0.0], [H - dL, H])
    v, vol = slicer.total(*reg), slicer.region_volume(*reg)
    if len(v) == 2:
        v, vol = v[1:] - v[:1], vol[1:] - vol[:1]
    dphi = float(v[0] / vol[0] / phi_inf - 1.0) if vol[0] > 0 else math.nan
    return replace(layer, delta_phi_rel=dphi, C=float(dL / L * dphi))


#: The layer values that get bootstrap errors (names as in ``Layer.errors``).
_LAYER_VALUES = {"delta_L": "delta_L", "delta_phi_over_phi_inf": "delta_phi_rel", "C": "C", "C_excess": "C_excess"}


def _bootstrap_errors(a: Analysis, slicer: RodSlicer, chain_args: dict) -> None:
    """Fill `a`'s bootstrap errors of phi(z), phi(r), phi_inf and the layers."""
    table = a.table
    weighted = WeightedSlicer(slicer)

    def statistic(w):
        weighted.weights = w
        c = _phi_chain(table, weighted, **chain_args)
        if "layers" not in c:
            return None  # no material in this resample's bulk: no phi_inf to divide by
        out = {"phi_z": c["phi_z"].value, "phi_r": c["phi_r"].value, "phi_inf": c["phi_inf"]}
        for name, layer in c["layers"].items():
            out[f"{name}:profile"] = layer.profile.value
            out.update({f"{name}:{k}": getattr(layer, attr) for k, attr in _LAYER_VALUES.items()})
        return out

    err = standard_errors(bootstrap(statistic, table.n, a.n_boot, a.seed))
    if not err:
        return
    a.phi_inf_err_bootstrap = err["phi_inf"]
    a.phi_inf_err = a.phi_inf_err_slabs if a.phi_inf_err_slabs is not None else err["phi_inf"]
    for name in ("phi_z", "phi_r"):
        a.profiles[name] = replace(a.profiles[name], err=err[name])
    for name, layer in a.layers.items():
        a.layers[name] = replace(layer, profile=replace(layer.profile, err=err[f"{name}:profile"]),
                                 errors={k: err[f"{name}:{k}"] for k in _LAYER_VALUES})


def analyse(table: RodTable, *, bin: float | None = None, r_max: float | None = None,
            z_range: tuple[float, float] | None = None, bulk_margin: float | None = None,
            fit_range: float | None = None, n_eta: int = DEFAULT_N_ETA, n_xi: int | None = None,
            n_boot: int = DEFAULT_N_BOOT, seed: int = DEFAULT_SEED, where: str = "rod table") -> Analysis:
    """All profiles, boundary layers and scalars of a rod table, with their standard errors.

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
    n_boot : int, optional
        Bootstrap resamples over rods for the standard errors of phi(z),
        phi(r), phi_inf and the layer values (default 200; 0 for none: then
        the phi profiles' ``err`` is
        ``None`` and the layers' ``errors`` are empty). The errors of phi, S
        and the S profiles are exact formulas and come either way. See
        :mod:`xraypack.analyse.uncertainty`.
    seed : int, optional
        Seed of the resamples (default 0): the same seed and table give the
        same errors.
    where : str, optional
        What the table is, for the messages (its file, say). The messages
        about an option start with its keyword (``bin:``,
        ``z_range:``, ``bulk_margin:``).

    Returns
    -------
    Analysis
        For a periodic box (metadata ``geometry: periodic_box``) only ``phi``
        and ``S`` (and their errors) are filled: there are no walls to measure
        profiles against.
    """
    if table.n == 0:
        raise InputError("analyse: the rod table has no rods")
    n_boot = check_n_boot(n_boot)
    L = table.median_length
    s_rod = nematic(table.axes[:, 2])
    binw = default_bin(table) if bin is None else float(bin)
    if not (math.isfinite(binw) and binw > 0):
        raise InputError(f"bin: must be a positive length, got {bin!r}")
    vols = table.volumes()
    # Global phi = sum of the rod volumes over the container's: over draws of N rods its
    # variance is N var(volume) / V^2 exactly (the bootstrap's limit; 0 for equal rods).
    phi_err = math.sqrt(table.n * np.var(vols - vols[0])) / table.container_volume
    a = Analysis(table=table, L=L, bin=binw, phi=table.packing_fraction(), S=float(np.mean(s_rod)),
                 phi_err=phi_err, S_err=standard_error(s_rod), n_boot=n_boot, seed=int(seed))
    if table.is_periodic:
        a.n_boot = 0  # phi and S have exact errors: nothing to resample
        return a
    frame_warning = check_frame(table, where)
    window = table_window(table, where=where)
    if frame_warning and window is None:  # in a window, rods beyond it are expected: only their part inside counts
        a.warnings.append(frame_warning)
    check_accuracy(n_eta, n_xi)
    if window is None:
        r_max, z_range, margin = _regions(table, r_max, z_range, bulk_margin)
        slicer = RodSlicer(table, n_eta=n_eta, n_xi=n_xi)
        walls, s_table = None, table
    else:
        walls = _window_walls(table, window)
        r_max, z_range, margin = _regions(table, r_max, z_range, bulk_margin, window=window, walls=walls)
        slicer = WindowSlicer(table, window, n_eta=n_eta, n_xi=n_xi)
        # phi and its error over the container's part inside the window; S over the rods centred in it
        R, H = table.container_radius, table.container_height
        v_win = float(slicer.region_volume([R], [0.0], [H])[0])
        a.phi = float(slicer.total([R], [0.0], [H])[0] / v_win)
        a.phi_err = math.sqrt(table.n * np.var(slicer.volumes - slicer.volumes[0])) / v_win
        a.window, a.walls = window, walls
        s_table = table.subset(window.contains(*table.centers.T))
        if s_table.n == 0:
            raise InputError(f"analyse: no rod centre lies in the region {window.text()}")
    a.options = {"r_max": r_max, "z_min": z_range[0], "z_max": z_range[1], "n_eta": slicer.n_eta,
                 "n_xi": slicer.n_xi}
    chain_args = dict(bin=binw, r_max=r_max, z_range=z_range, margin=margin, fit_range=fit_range, walls=walls,
                      window=window)
    c = _phi_chain(table, slicer, **chain_args)
    a.profiles = {"phi_z": c["phi_z"], "phi_r": c["phi_r"], "S_z": S_z(s_table, bin=binw),
                  "S_r": S_r(s_table, bin=binw), "S_wall": S_wall(s_table, bin=binw)}
    a.phi_inf, a.phi_inf_err_slabs, a.bulk_margin = c["phi_inf"], c["phi_inf_err_slabs"], c["bulk_margin"]
    a.phi_inf_err = a.phi_inf_err_slabs
    if "layers" not in c:
        raise InputError("analyse: no rod material in the bulk region, so phi_inf is 0 (is the container right?)")
    a.layers = c["layers"]
    if not a.has_side_wall:
        for name in ("side", "nearest"):
            a.layers.pop(name, None)
    if n_boot:
        _bootstrap_errors(a, slicer, chain_args)
    a.warnings += phi_warnings(a)
    return a


def _window_walls(table: RodTable, window: Window) -> dict:
    """Which walls bound the window's part of the container: ``side``, ``bottom``, ``top`` to True or False.

    The side wall when it was seen (not ``container: not seen``) and the window
    reaches it; the floor when the window reaches it and it is not the bottom
    of the volume (``floor_from: volume bottom``); the top (the height phi
    refers to) when the window reaches it.
    """
    R, H = table.container_radius, table.container_height
    tol = 1e-9 * max(R, H)
    wz0, wz1 = window.z_range
    seen = str(table.meta.get("container", "")).strip() != "not seen"
    return {"side": seen and window.farthest() >= R * (1 - 1e-3),
            "bottom": wz0 <= tol and str(table.meta.get("floor_from", "")).strip() != "volume bottom",
            "top": wz1 >= H - tol}


def _regions(table: RodTable, r_max, z_range, bulk_margin, *, window: Window | None = None,
             walls: dict | None = None):
    """The phi(z) radius, the phi(r) heights and the bulk margin, checked (defaults named as such).

    With a `window`, the defaults keep the margins (0.3 L off the side wall,
    L/2 off the floor and the top) only at the `walls` that bound it, and
    the phi(r) heights are those of the window.
    """
    R, H, L = table.container_radius, table.container_height, table.median_length
    if window is not None:
        wz0, wz1 = window.z_range
        if r_max is None:
            r_max = default_r_max(table) if walls["side"] else R
        if z_range is None:
            z_range = (0.5 * L if walls["bottom"] else max(wz0, 0.0), H - 0.5 * L if walls["top"] else min(wz1, H))
            if not z_range[0] < z_range[1]:
                raise InputError(f"the region {window.text()} spans z = {z_range[0]:.4g} to {z_range[1]:.4g} less "
                                 f"its margins at the walls: no heights left for phi(r); give --z-range")
    if r_max is None:
        r_max = default_r_max(table)
        if not r_max > 0:
            raise InputError(f"the container radius R = {R:.4g} is not more than 0.3 L = {0.3 * L:.4g} (L the "
                             "median rod length), so the default phi(z) region r < R - 0.3 L is empty; "
                             "give --r-max")
    r_max = float(r_max)
    if not 0 < r_max <= R:
        raise InputError(f"r_max {r_max:g} must be in (0, R = {R:.6g}]")
    if z_range is None:
        z_range = default_z_range(table)
        if not z_range[0] < z_range[1]:
            raise InputError(f"the container height H = {H:.4g} is not more than the median rod length "
                             f"L = {L:.4g}, so the default phi(r) heights L/2 < z < H - L/2 are empty; "
                             "give --z-range")
    z_range = tuple(float(v) for v in z_range)
    if not (0 <= z_range[0] < z_range[1] <= H):
        raise InputError(f"z_range: ({z_range[0]:g}, {z_range[1]:g}) must satisfy 0 <= z0 < z1 <= H = {H:.6g}")
    margin = 0.5 * L if bulk_margin is None else float(bulk_margin)
    if not (math.isfinite(margin) and margin >= 0):
        raise InputError(f"bulk_margin: {margin:g} is not a length >= 0 (the bulk margin: the shell left out at "
                         "every wall)")
    return r_max, z_range, margin
