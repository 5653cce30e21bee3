"""Plots of an :class:`~xraypack.analyse.Analysis`: profiles and boundary layers (PNG, Agg)."""

from __future__ import annotations

import os
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

__all__ = ["plot_analysis"]

_COLORS = {"side": "tab:blue", "bottom": "tab:red", "top": "tab:purple", "nearest": "k"}


def _shade(ax, lo, hi, color, label):
    ax.axvspan(lo, hi, color=color, alpha=0.15, lw=0, label=label)


def _band(ax, p, L, scale: float = 1.0) -> None:
    """Shade one standard error either side of a step profile (when it has errors)."""
    if p.err is None:
        return
    lo = np.append(p.value - p.err, p.value[-1] - p.err[-1]) * scale
    hi = np.append(p.value + p.err, p.value[-1] + p.err[-1]) * scale
    ax.fill_between(p.edges / L, lo, hi, step="post", color="0.6", alpha=0.35, lw=0, label="± 1 standard error")


def _save(fig, path: Path) -> None:
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_analysis(a: object, folder: str | os.PathLike) -> list[Path]:
    """Write ``phi_z.png``, ``phi_r.png``, ``S_z.png``, ``S_r.png``, ``S_wall.png``, ``phi_wall.png``.

    Parameters
    ----------
    a : Analysis
        With walls (not a periodic box).
    folder : path-like
        Existing folder to write into.

    Returns
    -------
    list of Path
        The files written.
    """
    folder = Path(folder)
    L, H, R = a.L, a.table.container_height, a.table.container_radius
    out = []
    # phi(z) with the bottom and top layers shaded
    fig, ax = plt.subplots(figsize=(6, 4))
    p = a.profiles["phi_z"]
    _band(ax, p, L)
    ax.step(p.edges / L, np.append(p.value, p.value[-1]), where="post", color="k", lw=1)
    ax.axhline(a.phi_inf, color="0.5", ls="--", lw=1, label=r"$\phi_\infty$")
    if "bottom" in a.layers:  # none when a region of interest does not reach the floor
        _shade(ax, 0, a.layers["bottom"].delta_L / L, _COLORS["bottom"], "bottom layer")
    if "top" in a.layers:
        _shade(ax, (H - a.layers["top"].delta_L) / L, H / L, _COLORS["top"], "top layer")
    ax.set(xlabel="z / L", ylabel=r"$\phi(z)$", title=f"r < {a.options['r_max'] / L:.2f} L")
    ax.legend(fontsize=8)
    out.append(folder / "phi_z.png")
    _save(fig, out[-1])
    # phi(r) with the side layer
    fig, ax = plt.subplots(figsize=(6, 4))
    p = a.profiles["phi_r"]
    _band(ax, p, L)
    ax.step(p.edges / L, np.append(p.value, p.value[-1]), where="post", color="k", lw=1)
    ax.axhline(a.phi_inf, color="0.5", ls="--", lw=1, label=r"$\phi_\infty$")
    if "side" in a.layers:  # none when the wall was not seen
        _shade(ax, (R - a.layers["side"].delta_L) / L, R / L, _COLORS["side"], "side layer")
    ax.set(xlabel="r / L", ylabel=r"$\phi(r)$",
           title=f"{a.options['z_min'] / L:.2f} L < z < {a.options['z_max'] / L:.2f} L")
    ax.legend(fontsize=8)
    out.append(folder / "phi_r.png")
    _save(fig, out[-1])
    for name, xlabel in (("S_z", "z / L"), ("S_r", "r / L"), ("S_wall", "distance to the nearest wall / L")):
        fig, ax = plt.subplots(figsize=(6, 4))
        p = a.profiles[name]
        ok = p.n > 0
        ax.plot(p.centers[ok] / L, p.value[ok], "o-", ms=3, color="k")
        if p.err is not None:
            ax.errorbar(p.centers[ok] / L, p.value[ok], yerr=np.nan_to_num(p.err[ok]), fmt="none", ecolor="0.4",
                        lw=0.8, capsize=2)
        ax.axhline(0, color="0.5", lw=0.8)
        ax.set(xlabel=xlabel, ylabel="S" if name != "S_wall" else r"S against the wall normal", ylim=(-0.55, 1.05))
        out.append(folder / f"{name}.png")
        _save(fig, out[-1])
    # phi/phi_inf against wall distance, with the stretched-exponential fits
    fig, ax = plt.subplots(figsize=(6, 4))
    for name, layer in a.layers.items():
        p = layer.profile
        d = p.centers / L
        ax.plot(d, p.value, "o", ms=3, color=_COLORS[name], label=name)
        if p.err is not None:
            ax.errorbar(d, p.value, yerr=p.err, fmt="none", ecolor=_COLORS[name], lw=0.6, alpha=0.6)
        if layer.fit is not None:
            dd = np.linspace(0, p.edges[-1], 200)
            ax.plot(dd / L, layer.fit(dd), "-", color=_COLORS[name], lw=1)
    ax.axhline(1, color="0.5", ls="--", lw=1)
    ax.set(xlabel="distance to the wall d / L", ylabel=r"$\phi / \phi_\infty$", ylim=(0, 1.6),
           xlim=(0, min(2.0, max((l.profile.edges[-1] for l in a.layers.values()), default=2.0 * L) / L)))
    if a.layers:  # none when no wall bounds a region of interest
        ax.legend(fontsize=8)
    out.append(folder / "phi_wall.png")
    _save(fig, out[-1])
    return out
