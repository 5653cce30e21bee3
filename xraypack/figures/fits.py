"""Plots of the boundary-layer model fits (PNG, Agg)."""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

__all__ = ["plot_fits"]


def _label(f):
    return "" if f.data.alpha is None else rf"$\alpha$ = {f.data.alpha:g}"


def _line(ax, fit, x, color, **kw):
    xx = np.linspace(0, max(np.max(x), 1e-12) * 1.05, 50)
    ax.plot(xx, fit.intercept + fit.slope * xx, color=color, lw=1, **kw)


def plot_fits(fits: Sequence, folder: str | os.PathLike) -> list[Path]:
    """Write ``fit_phi_vs_L_over_R.png``, ``fit_intercepts_vs_L_over_H.png`` and ``fit_iso.png``.

    Only the plots of the fits that were made are written.

    Parameters
    ----------
    fits : sequence of ModelFit
        From :func:`xraypack.analyse.fits.fit_phi`, one per aspect ratio.
    folder : path-like
        Existing folder to write into.

    Returns
    -------
    list of Path
        The files written.
    """
    folder = Path(folder)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    markers = "osd^v<>phx"
    out = []
    if any(f.lines for f in fits):
        fig, ax = plt.subplots(figsize=(6, 4.5))
        for i, f in enumerate(fits):
            c = colors[i % len(colors)]
            for j, ln in enumerate(f.lines):
                m = markers[j % len(markers)]
                ax.errorbar(ln.x, ln.y, yerr=ln.yerr, fmt=m, color=c, ms=4, mfc="none",
                            label=f"{_label(f)} {ln.label}".strip())
                _line(ax, ln, ln.x, c, ls=["-", "--", ":", "-."][j % 4])
        ax.set(xlabel="L / R", ylabel=r"$\phi$", title="step 1: $\\phi$ against L/R at each H")
        ax.legend(fontsize=7)
        out.append(folder / "fit_phi_vs_L_over_R.png")
        fig.tight_layout()
        fig.savefig(out[-1], dpi=120)
        plt.close(fig)
        fig, ax = plt.subplots(figsize=(6, 4.5))
        for i, f in enumerate(fits):
            c = colors[i % len(colors)]
            s = f.step2
            ax.errorbar(s.x, s.y, yerr=s.yerr, fmt="o", color=c, ms=4, label=_label(f) or None)
            _line(ax, s, s.x, c)
        ax.set(xlabel="L / H", ylabel=r"intercept $\phi(R \to \infty, H)$",
               title=r"step 2: intercepts against L/H; $\phi_\infty$ at L/H = 0")
        if any(f.data.alpha is not None for f in fits):
            ax.legend(fontsize=7)
        out.append(folder / "fit_intercepts_vs_L_over_H.png")
        fig.tight_layout()
        fig.savefig(out[-1], dpi=120)
        plt.close(fig)
    if any(f.iso is not None for f in fits):
        fig, ax = plt.subplots(figsize=(6, 4.5))
        for i, f in enumerate(fits):
            c = colors[i % len(colors)]
            s = f.iso
            ax.errorbar(s.x, s.y, yerr=s.yerr, fmt="o", color=c, ms=4, mfc="none", label=_label(f) or None)
            _line(ax, s, s.x, c)
        ax.set(xlabel="L / R + L / H", ylabel=r"$\phi$", title=r"$\phi = \phi_\infty [1 + 2C (L/R + L/H)]$")
        if any(f.data.alpha is not None for f in fits):
            ax.legend(fontsize=7)
        out.append(folder / "fit_iso.png")
        fig.tight_layout()
        fig.savefig(out[-1], dpi=120)
        plt.close(fig)
    return out
