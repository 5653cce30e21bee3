"""Match two rod tables one to one and measure the differences.

Used by the round-trip tests, the benchmarks and ``xraypack roundtrip``: true
and found rods are paired by :func:`scipy.optimize.linear_sum_assignment` on
centre distance, and a pair counts only when the centres are closer than the
gate (default a quarter of the true median rod length). Axis errors are
sign-invariant (the angle between the two lines, 0 to 90 degrees).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.spatial import cKDTree

from .errors import InputError
from .rodtable import RodTable

__all__ = ["Match", "match_rods", "format_summary"]


@dataclass
class Match:
    """One-to-one matching of a true and a found rod table.

    Attributes
    ----------
    truth_index, found_index : (m,) int
        Matched pairs (rows of the two tables).
    center_error : (m,) float
        Centre distance, table units.
    axis_error_deg : (m,) float
        Angle between the axes, 0..90 degrees.
    length_error, diameter_error : (m,) float
        Relative errors ``found / true - 1``.
    n_truth, n_found : int
        Rods in the two tables.
    gate : float
        Largest centre distance of a pair, table units.
    """

    truth_index: np.ndarray
    found_index: np.ndarray
    center_error: np.ndarray
    axis_error_deg: np.ndarray
    length_error: np.ndarray
    diameter_error: np.ndarray
    n_truth: int
    n_found: int
    gate: float

    @property
    def n_matched(self) -> int:
        """Matched pairs."""
        return int(self.truth_index.size)

    @property
    def recall(self) -> float:
        """Matched true rods over all true rods."""
        return self.n_matched / self.n_truth if self.n_truth else float("nan")

    @property
    def precision(self) -> float:
        """Matched found rods over all found rods."""
        return self.n_matched / self.n_found if self.n_found else float("nan")

    def summary(self, voxel_size: float | None = None) -> dict:
        """Recall, precision and error statistics (median and 95th percentile).

        Parameters
        ----------
        voxel_size : float, optional
            mm; also give the centre errors in voxels (``center_median_vox``,
            ``center_p95_vox``).

        Returns
        -------
        dict
            ``n_truth``, ``n_found``, ``n_matched``, ``recall``, ``precision``,
            ``gate`` and the error statistics (``center_median``, ``axis_p95_deg``,
            ``length_bias_rel``, ...).
        """

        def q(a, p):
            return float(np.percentile(a, p)) if a.size else float("nan")

        out = {
            "n_truth": self.n_truth, "n_found": self.n_found, "n_matched": self.n_matched,
            "recall": self.recall, "precision": self.precision, "gate": self.gate,
            "center_median": q(self.center_error, 50), "center_p95": q(self.center_error, 95),
            "axis_median_deg": q(self.axis_error_deg, 50), "axis_p95_deg": q(self.axis_error_deg, 95),
            "length_median_rel": q(np.abs(self.length_error), 50),
            "length_bias_rel": q(self.length_error, 50),
            "diameter_median_rel": q(np.abs(self.diameter_error), 50),
            "diameter_bias_rel": q(self.diameter_error, 50),
        }
        if voxel_size:
            out["center_median_vox"] = out["center_median"] / voxel_size
            out["center_p95_vox"] = out["center_p95"] / voxel_size
        return out


def _assign(tc: np.ndarray, fc: np.ndarray, gate: float) -> tuple[np.ndarray, np.ndarray]:
    """``(truth rows, found rows)`` of the one-to-one pairs within `gate` of least summed distance.

    Only pairs within the gate can match, so the assignment splits into the
    connected groups of rods linked by such pairs (in a packing most are one
    rod and its match); each group is solved densely with
    :func:`scipy.optimize.linear_sum_assignment`, most pairs first, then the
    least distance. Memory and time grow with the rods, not their square.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    nt, nf = len(tc), len(fc)
    pairs = cKDTree(tc).sparse_distance_matrix(cKDTree(fc), gate, output_type="ndarray")
    if not len(pairs):
        return np.zeros(0, int), np.zeros(0, int)
    i, j, d = pairs["i"].astype(np.int64), pairs["j"].astype(np.int64), pairs["v"]
    graph = coo_matrix((np.ones(len(i)), (i, nt + j)), shape=(nt + nf, nt + nf))
    _, comp = connected_components(graph, directed=False)
    group = comp[i]
    order = np.argsort(group, kind="stable")
    i, j, d, group = i[order], j[order], d[order], group[order]
    starts = np.flatnonzero(np.r_[True, group[1:] != group[:-1]])
    ends = np.r_[starts[1:], len(group)]
    big = 1e6 * gate
    ti, fi = [], []
    for a, b in zip(starts, ends):
        if b - a == 1:   # one candidate pair: it is the match
            ti.append(i[a:b])
            fi.append(j[a:b])
            continue
        rows, ri = np.unique(i[a:b], return_inverse=True)
        cols, ci = np.unique(j[a:b], return_inverse=True)
        cost = np.full((rows.size, cols.size), big)
        cost[ri, ci] = d[a:b]
        r, c = linear_sum_assignment(cost)
        ok = cost[r, c] <= gate
        ti.append(rows[r[ok]])
        fi.append(cols[c[ok]])
    return np.concatenate(ti), np.concatenate(fi)


def match_rods(truth: RodTable, found: RodTable, *, gate: float | None = None) -> Match:
    """Pair true and found rods one to one by centre distance.

    Parameters
    ----------
    truth, found : RodTable
        In the same frame; tables of different units are both converted to mm.
    gate : float, optional
        Largest centre distance of a pair (table units); default ``L / 4``
        with ``L`` the true median length (1 for an empty true table).

    Returns
    -------
    Match
        Pairs chosen to minimise the summed centre distance
        (:func:`scipy.optimize.linear_sum_assignment`), each within `gate`.

    Raises
    ------
    InputError
        If `gate` is not a positive finite distance.
    """
    if truth.units != found.units:
        # Compare in mm: known length units are converted, a non-length unit
        # (the simulator's 'arbitrary') is taken as mm with a warning.
        truth, found = truth.in_mm(), found.in_mm()
    if gate is None:
        gate = 0.25 * truth.median_length if truth.n else 1.0
    if not (np.isfinite(gate) and gate > 0):
        raise InputError(f"gate: must be a positive distance, got {gate!r}")
    ti, fi = _assign(truth.centers, found.centers, gate) if truth.n and found.n else (np.zeros(0, int),) * 2
    dc = np.linalg.norm(truth.centers[ti] - found.centers[fi], axis=1)
    dot = np.abs(np.sum(truth.axes[ti] * found.axes[fi], axis=1))
    ang = np.degrees(np.arccos(np.clip(dot, 0.0, 1.0)))
    return Match(
        truth_index=ti, found_index=fi, center_error=dc, axis_error_deg=ang,
        length_error=found.lengths[fi] / truth.lengths[ti] - 1.0,
        diameter_error=found.diameters[fi] / truth.diameters[ti] - 1.0,
        n_truth=truth.n, n_found=found.n, gate=float(gate),
    )


def format_summary(s: dict, units: str = "mm") -> str:
    """The summary of :meth:`Match.summary` as a small aligned text table.

    Parameters
    ----------
    s : dict
        From :meth:`Match.summary`.
    units : str
        Of the lengths.

    Returns
    -------
    str
        One line per statistic.
    """
    vox = "center_median_vox" in s
    rows = [
        ("true rods", f"{s['n_truth']}"), ("found rods", f"{s['n_found']}"),
        ("matched", f"{s['n_matched']} (gate {s['gate']:.4g} {units})"),
        ("recall", f"{s['recall']:.4f}"), ("precision", f"{s['precision']:.4f}"),
        ("centre error median", f"{s['center_median']:.4g} {units}"
         + (f" ({s['center_median_vox']:.3f} voxel)" if vox else "")),
        ("centre error p95", f"{s['center_p95']:.4g} {units}" + (f" ({s['center_p95_vox']:.3f} voxel)" if vox else "")),
        ("axis error median", f"{s['axis_median_deg']:.3f} deg"), ("axis error p95", f"{s['axis_p95_deg']:.3f} deg"),
        ("length error median", f"{100 * s['length_median_rel']:.2f} % (bias {100 * s['length_bias_rel']:+.2f} %)"),
        ("diameter error median", f"{100 * s['diameter_median_rel']:.2f} % (bias {100 * s['diameter_bias_rel']:+.2f} %)"),
    ]
    w = max(len(r[0]) for r in rows)
    return "\n".join(f"{k:<{w}}  {v}" for k, v in rows)
