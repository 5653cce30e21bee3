"""The rod model against the rods found: spheres measured as cylinders.

A cylinder's length comes from its material's variance along its axis,
``L^2 / 12``; a sphere's is ``a^2 / 5`` along any axis, which reads as a
cylinder of 0.77 of its diameter (less in noise, down to nothing), and the
diameter that holds the material of so short a cylinder is then too large
(to 200 mm on the bundled spheres sample of 3.2 mm). A packing of cylinders is
at least as long as wide (alpha >= 1), so when most of the rods found are
shorter than they are wide the model is the wrong one: spheres need
``shape='spherocylinder'`` (``--shape spherocylinder``).
"""

from __future__ import annotations

import numpy as np

from ..rodtable import RodTable

__all__ = ["SHORT_ASPECT", "MAX_SHORT_SHARE", "shape_check"]

#: Length over diameter below which a cylinder counts as shorter than wide (alpha = 1 cylinders read
#: within a few per cent of 1; spheres measured as cylinders 0.85 at the median).
SHORT_ASPECT = 0.9
#: Share of the rods (not cut by the volume's faces) shorter than wide above which the model is warned of.
MAX_SHORT_SHARE = 0.5


def shape_check(table: RodTable, shape: str) -> dict:
    """``report['shape_check']``: the rods shorter than wide under the cylinder model, and a warning.

    Parameters
    ----------
    table : RodTable
        The rods found.
    shape : {'cylinder', 'spherocylinder'}
        The rod model they were measured with.

    Returns
    -------
    dict
        ``rods`` (not cut by the volume's faces), ``short`` (of them with
        ``L < SHORT_ASPECT D``), ``median_aspect``, ``largest_diameter`` (mm)
        and ``reason`` (empty unless the cylinder model is wrong for them).
    """
    # as the resolution check picks them: the table's edge column
    whole = (np.asarray(table.columns["edge"]) == 0 if table.n and "edge" in table.columns
             else np.ones(table.n, dtype=bool))
    L, D = table.lengths[whole], table.diameters[whole]
    aspect = L / np.where(D > 0, D, np.nan)
    short = int(np.count_nonzero(aspect < SHORT_ASPECT))
    out = {"rods": int(whole.sum()), "short": short,
           "median_aspect": float(np.nanmedian(aspect)) if aspect.size else float("nan"),
           "largest_diameter": float(D.max()) if D.size else float("nan"), "reason": ""}
    if shape == "cylinder" and out["rods"] and short > MAX_SHORT_SHARE * out["rods"]:
        out["reason"] = (f"{short} of {out['rods']} rods are shorter than they are wide (median length over "
                         f"diameter {out['median_aspect']:.2f}; the widest {out['largest_diameter']:.4g} mm): a "
                         "cylinder's length is read from its material's spread along its axis, which a sphere's "
                         "makes short, and its diameter then holds the material; spheres? give --shape "
                         "spherocylinder (pieces of rods are flagged short in the table's quality)")
    return out
