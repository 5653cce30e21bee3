"""Plots of the grey-value phi beside the rod-table phi (PNG, Agg)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

if TYPE_CHECKING:
    import os

__all__ = ["plot_grey"]


def _steps(ax, p, L, color, label):
    ax.step(p.edges / L, np.append(p.value, p.value[-1]), where="post", color=color, lw=1, label=label)
    if p.err is not None:
        lo = np.append(p.value - p.err, p.value[-1] - p.err[-1])
        hi = np.append(p.value + p.err, p.value[-1] + p.err[-1])
        ax.fill_between(p.edges / L, lo, hi, step="post", color=color, alpha=0.2, lw=0)


def plot_grey(a: object, folder: str | os.PathLike) -> list[Path]:
    """Write ``phi_z_grey.png`` and ``phi_r_grey.png``: both phi profiles, +- 1 standard error shaded.

    Parameters
    ----------
    a : Analysis
        With ``a.grey`` set.
    folder : path-like
        Existing folder to write into.

    Returns
    -------
    list of Path
        The two files written.
    """
    folder = Path(folder)
    out = []
    for name, coord in (("phi_z", "z"), ("phi_r", "r")):
        fig, ax = plt.subplots(figsize=(6, 4))
        _steps(ax, a.profiles[name], a.L, "k", "rod table")
        _steps(ax, a.grey.profiles[name], a.L, "tab:orange", "grey values")
        ax.axhline(a.phi_inf, color="k", ls="--", lw=0.8, label=r"$\phi_\infty$ (rod table)")
        ax.axhline(a.grey.phi_inf, color="tab:orange", ls="--", lw=0.8, label=r"$\phi_\infty$ (grey values)")
        ax.set(xlabel=f"{coord} / L", ylabel=rf"$\phi({coord})$")
        ax.legend(fontsize=8)
        fig.tight_layout()
        out.append(folder / f"{name}_grey.png")
        fig.savefig(out[-1], dpi=120)
        plt.close(fig)
    return out
