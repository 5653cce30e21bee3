"""The boundary-layer model phi(R, H) fitted to packing fractions of many containers.

Two fits of the paper (Freeman et al. 2019):

- eq. (fitting), by the paper's two steps: at each container height H, a
  weighted straight line ``phi = a_H + b_H L/R``; then the intercepts against
  ``L/H``, ``a_H = p0 + p1 L/H``, weighted by their standard errors. With
  ``phi = phi_inf [1 + 2 C_R L/R + (C_T + C_B) L/H]``: ``phi_inf = p0``,
  ``C_T + C_B = p1 / p0`` and ``C_R = b / (2 p0)``, where ``b`` is the
  inverse-variance weighted mean of the slopes ``b_H`` (the model's slope does
  not depend on H).
- eq. (fittingold), one line against ``x = L/R + L/H``:
  ``phi = p0 + p1 x``, ``phi_inf_iso = p0``, ``C_iso = p1 / (2 p0)``.

Weights are ``1/phi_std**2`` when the input gives ``phi_std`` (or
``phi_err``, the name ``xraypack profiles`` gives a standard error: either is
one standard deviation of the point, 1 sigma), and the errors are then
absolute: the parameters' standard errors follow from them alone, not from
the scatter about the lines (the reduced chi^2 printed beside says whether
the two agree). Without it every point weighs the same and has the same
noise, estimated from the pooled residuals of the lines of the first step
(or of the single line of the iso fit), so there must be more points than
line parameters. Standard errors of the two-step parameters are
propagated to first order through both steps from the noise of every input
point (all estimates are linear in phi before the final ratios).

A file with a single H cannot give the two-step fit: :func:`fit_phi` raises
:class:`InputError` unless ``model='iso'`` asks for the single-variable fit
alone.
"""

from __future__ import annotations

import csv
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..outputs import atomic_dir

__all__ = ["PhiData", "LineFit", "ModelFit", "read_phi_csv", "fit_phi", "fit_phi_file", "write_fits",
           "PARAMETERS", "MODELS"]

PARAMETERS = ("phi_inf", "C_R", "C_T_plus_C_B", "phi_inf_iso", "C_iso")
MODELS = ("both", "two-step", "iso")
_ALIASES = {"R": ("R", "radius"), "H": ("H", "height"), "L": ("L",), "phi": ("phi",),
            "phi_std": ("phi_std", "phi_err"), "alpha": ("alpha",)}


@dataclass(frozen=True)
class PhiData:
    """Packing fractions measured in several containers (one aspect ratio)."""

    L: np.ndarray
    R: np.ndarray
    H: np.ndarray
    phi: np.ndarray
    phi_std: np.ndarray | None = None
    alpha: float | None = None
    source: str = "PHI.csv"

    @property
    def n(self) -> int:
        return len(self.phi)


@dataclass(frozen=True)
class LineFit:
    """A weighted straight line ``y = intercept + slope x``."""

    intercept: float
    slope: float
    cov: np.ndarray  # 2x2 covariance of (intercept, slope)
    x: np.ndarray
    y: np.ndarray
    yerr: np.ndarray | None
    label: str = ""
    key: float | None = None  # H for the first step, mean L/H of the group

    @property
    def intercept_err(self) -> float:
        return float(math.sqrt(self.cov[0, 0]))

    @property
    def slope_err(self) -> float:
        return float(math.sqrt(self.cov[1, 1]))


@dataclass
class ModelFit:
    """Results for one aspect ratio: parameters with standard errors and the lines."""

    data: PhiData
    params: dict[str, tuple[float, float]] = field(default_factory=dict)
    lines: list[LineFit] = field(default_factory=list)  # phi vs L/R, one per H
    step2: LineFit | None = None  # intercepts vs L/H
    iso: LineFit | None = None  # phi vs L/R + L/H
    chi2_red_step2: float | None = None
    chi2_red_iso: float | None = None  # with phi_std only: weighted residuals of the iso line


# ----------------------------------------------------------------- reading
def read_phi_csv(path: str | os.PathLike) -> list[PhiData]:
    """Read ``PHI.csv``: columns ``L,R,H,phi`` (or ``radius``, ``height``), optional ``phi_std``, ``alpha``.

    ``phi_err`` is read as ``phi_std`` (one standard error of each point)
    when there is no ``phi_std`` column.

    Returns one :class:`PhiData` per distinct ``alpha`` (one in all without
    that column). Unknown columns (a sweep summary's ``seed``, ``path``...)
    are ignored.

    Parameters
    ----------
    path : str or os.PathLike
        The CSV file (``#`` comment lines and blank lines are skipped).

    Returns
    -------
    list of PhiData
        One per distinct ``alpha``, in increasing alpha; lengths as in the file.

    Raises
    ------
    InputError
        If the file is missing or not text, lacks a column, or holds a value
        that is not a finite number, a non-positive length or error, or a phi
        outside (0, 1]; the message names the file and the line.
    """
    path = Path(path)
    where = f"fit input {path}"
    if path.is_dir():
        raise InputError(f"{where}: is a folder, not a file")
    if not path.is_file():
        raise InputError(f"{where}: no such file")
    try:
        text = path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError:
        raise InputError(f"{where}: not a text file") from None
    # (file line number, text) of every data line: comments and blank lines skipped.
    numbered = [(k + 1, ln) for k, ln in enumerate(text.splitlines())
                if ln.strip() and not ln.lstrip().startswith("#")]
    if not numbered:
        raise InputError(f"{where}: empty file")
    rows = list(csv.reader([ln for _, ln in numbered]))
    header = [h.strip() for h in rows[0]]
    cols = {}
    for key, names in _ALIASES.items():
        found = [n for n in names if n in header]
        if found:
            cols[key] = header.index(found[0])
        elif key not in ("phi_std", "alpha"):
            raise InputError(f"{where}: missing column {key!r} (have {', '.join(header)})")
    if len(rows) < 2:
        raise InputError(f"{where}: no data rows")
    data = {k: np.empty(len(rows) - 1) for k in cols}
    for r, row in enumerate(rows[1:]):
        at = f"{where}: line {numbered[r + 1][0]}"
        if len(row) != len(header):
            raise InputError(f"{at}: {len(row)} values for {len(header)} columns")
        for k, j in cols.items():
            try:
                v = float(row[j])
            except ValueError:
                raise InputError(f"{at}: {header[j]} {row[j]!r} is not a number") from None
            if not math.isfinite(v):
                raise InputError(f"{at}: {header[j]} is {row[j]}, not a finite number")
            if k in ("L", "R", "H", "phi_std") and v <= 0:
                raise InputError(f"{at}: {header[j]} {v:g} must be positive")
            if k == "phi" and not 0 < v <= 1:
                raise InputError(f"{at}: phi {v:g} is not a packing fraction (it must be in (0, 1])")
            data[k][r] = v
    out = []
    alphas = np.unique(data["alpha"]) if "alpha" in data else [None]
    for al in alphas:
        m = np.ones(len(rows) - 1, bool) if al is None else data["alpha"] == al
        out.append(PhiData(L=data["L"][m], R=data["R"][m], H=data["H"][m], phi=data["phi"][m],
                           phi_std=data["phi_std"][m] if "phi_std" in data else None,
                           alpha=None if al is None else float(al), source=str(path)))
    return out


# ----------------------------------------------------------------- fitting
def _wls(x, y, sigma, where: str, *, pooled: bool = False):
    """Straight-line weighted least squares.

    Returns ``(beta, cov, A, rss)`` with ``beta = A @ y`` (A is 2 x n). The
    covariance is absolute from `sigma`; without it, it is scaled by the
    residual variance, unless `pooled` (the caller pools the residuals of
    several lines and scales it).
    """
    n = len(y)
    need = 2 if (sigma is not None or pooled) else 3
    if n < need:
        more = "" if need == 2 else " (without phi_std the noise is estimated from the residuals)"
        raise InputError(f"{where}: {n} point(s) for a 2-parameter line; need at least {need}{more}")
    if np.ptp(x) == 0:
        raise InputError(f"{where}: all {n} points have the same abscissa {x[0]:.6g}; the slope is undetermined")
    X = np.column_stack([np.ones(n), x])
    w = np.ones(n) if sigma is None else 1.0 / sigma**2
    XtW = X.T * w
    M = np.linalg.inv(XtW @ X)
    A = M @ XtW
    beta = A @ y
    res = y - X @ beta
    rss = float(res @ res)
    cov = M if (sigma is not None or pooled) else rss / (n - 2) * M
    return beta, cov, A, rss


def _groups(H):
    """Indices of rows sharing one container height (to 9 significant digits)."""
    key = np.array([float(f"{h:.9g}") for h in H])
    return [np.flatnonzero(key == k) for k in np.unique(key)], np.unique(key)


def fit_phi(data: PhiData, *, model: str = "both") -> ModelFit:
    """Fit eq. (fitting) in two steps and/or eq. (fittingold); see the module notes.

    Parameters
    ----------
    data : PhiData
        Packing fractions of several containers of one aspect ratio.
    model : {'both', 'two-step', 'iso'}
        Which fits to make: eq. (fitting) in two steps, eq. (fittingold), or both.

    Returns
    -------
    ModelFit
        Parameters with standard errors and the fitted lines.

    Raises
    ------
    InputError
        If `model` is unknown, or the data cannot determine a fit (one height
        for the two-step fit, too few points, one abscissa).
    """
    if model not in MODELS:
        raise InputError(f"model must be one of {', '.join(MODELS)}; got {model!r}")
    tag = data.source + (f" (alpha = {data.alpha:g})" if data.alpha is not None else "")
    out = ModelFit(data)
    L, R, H, phi, sd = data.L, data.R, data.H, data.phi, data.phi_std
    if model in ("both", "two-step"):
        groups, heights = _groups(H)
        if len(groups) < 2:
            raise InputError(
                f"{tag}: the two-step fit needs packings at two or more container heights, "
                f"got only H = {heights[0]:g} (use --model iso for the single-variable fit alone)")
        n = data.n
        if sd is None and n <= 2 * len(groups):
            raise InputError(f"{tag}: {n} points for {len(groups)} lines of 2 parameters; without phi_std "
                             f"the noise is estimated from the residuals, so at least {2 * len(groups) + 1} are needed")
        J1 = np.zeros((2 * len(groups), n))
        fits1, rss = [], 0.0
        for g, idx in enumerate(groups):
            x = L[idx] / R[idx]
            beta, cov, A, r = _wls(x, phi[idx], None if sd is None else sd[idx],
                                   f"{tag}: H = {heights[g]:g}", pooled=True)
            J1[2 * g, idx], J1[2 * g + 1, idx] = A[0], A[1]
            fits1.append((beta, cov, x, idx))
            rss += r
        # Without phi_std: one noise level for all points, from the pooled residuals.
        s2 = rss / (n - 2 * len(groups)) if sd is None else 1.0
        var_phi = sd**2 if sd is not None else np.full(n, s2)
        for g, (beta, cov, x, idx) in enumerate(fits1):
            out.lines.append(LineFit(float(beta[0]), float(beta[1]), cov * s2, x, phi[idx],
                                     None if sd is None else sd[idx], f"H = {heights[g]:g}",
                                     float(heights[g])))
        var = var_phi
        a = np.array([ln.intercept for ln in out.lines])
        a_err = np.array([ln.intercept_err for ln in out.lines])
        b = np.array([ln.slope for ln in out.lines])
        b_var = np.array([ln.cov[1, 1] for ln in out.lines])
        xh = np.array([np.mean(L[idx] / H[idx]) for idx in groups])
        _, cov2, A2, _ = _wls(xh, a, a_err, f"{tag}: intercepts against L/H")
        p = A2 @ a
        wb = (1.0 / b_var) / np.sum(1.0 / b_var)
        bbar = float(wb @ b)
        J = np.vstack([A2 @ J1[0::2], wb @ J1[1::2]])  # (p0, p1, bbar) as linear maps of phi
        C = (J * var) @ J.T
        p0, p1 = float(p[0]), float(p[1])
        grads = {
            "phi_inf": np.array([1.0, 0.0, 0.0]),
            "C_R": np.array([-bbar / (2 * p0**2), 0.0, 1.0 / (2 * p0)]),
            "C_T_plus_C_B": np.array([-p1 / p0**2, 1.0 / p0, 0.0]),
        }
        vals = {"phi_inf": p0, "C_R": bbar / (2 * p0), "C_T_plus_C_B": p1 / p0}
        for k, g in grads.items():
            out.params[k] = (vals[k], float(math.sqrt(max(g @ C @ g, 0.0))))
        out.step2 = LineFit(p0, p1, cov2, xh, a, a_err, "intercepts")
        res = (a - (p0 + p1 * xh)) / a_err
        out.chi2_red_step2 = float(res @ res / (len(a) - 2)) if len(a) > 2 else None
    if model in ("both", "iso"):
        x = L / R + L / H
        beta, cov, _, _ = _wls(x, phi, sd, f"{tag}: phi against L/R + L/H")
        p0, p1 = float(beta[0]), float(beta[1])
        g_c = np.array([-p1 / (2 * p0**2), 1.0 / (2 * p0)])
        out.params["phi_inf_iso"] = (p0, float(math.sqrt(cov[0, 0])))
        out.params["C_iso"] = (p1 / (2 * p0), float(math.sqrt(max(g_c @ cov @ g_c, 0.0))))
        out.iso = LineFit(p0, p1, cov, x, phi, sd, "iso")
        if sd is not None and data.n > 2:
            r = (phi - (p0 + p1 * x)) / sd
            out.chi2_red_iso = float(r @ r / (data.n - 2))
    return out


def fit_phi_file(path: str | os.PathLike, *, model: str = "both") -> list[ModelFit]:
    """Read ``PHI.csv`` and fit every aspect ratio in it.

    Parameters
    ----------
    path : str or os.PathLike
        The CSV file (:func:`read_phi_csv`).
    model : {'both', 'two-step', 'iso'}, optional
        Which fits to make (:func:`fit_phi`).

    Returns
    -------
    list of ModelFit
        One per aspect ratio.
    """
    return [fit_phi(d, model=model) for d in read_phi_csv(path)]


# ----------------------------------------------------------------- output
def fit_rows(fits: list[ModelFit]) -> tuple[list[str], list[list]]:
    """Header and rows of ``fit.csv``.

    Parameters
    ----------
    fits : list of ModelFit
        The fits, one per aspect ratio.

    Returns
    -------
    header : list of str
        ``parameter, value, stderr``, after ``alpha`` when any fit has one.
    rows : list of list
        One row per fitted parameter, in the order of :data:`PARAMETERS`.
    """
    has_alpha = any(f.data.alpha is not None for f in fits)
    head = (["alpha"] if has_alpha else []) + ["parameter", "value", "stderr"]
    rows = []
    for f in fits:
        for name in PARAMETERS:
            if name in f.params:
                v, e = f.params[name]
                rows.append(([f.data.alpha] if has_alpha else []) + [name, v, e])
    return head, rows


def format_table(fits: list[ModelFit]) -> str:
    """A plain-text table of the parameters, for the terminal.

    Parameters
    ----------
    fits : list of ModelFit
        The fits, one per aspect ratio.

    Returns
    -------
    text : str
        The rows of :func:`fit_rows`, then the reduced chi^2 and the weighting of each fit.
    """
    head, rows = fit_rows(fits)
    lines = ["  ".join(f"{h:>14}" for h in head)]
    for r in rows:
        lines.append("  ".join(f"{v:>14.6g}" if isinstance(v, float) else f"{str(v):>14}" for v in r))
    for f in fits:
        tag = "" if f.data.alpha is None else f" (alpha = {f.data.alpha:g})"
        if f.chi2_red_step2 is not None:
            lines.append(f"reduced chi^2 of the intercepts against L/H{tag}: {f.chi2_red_step2:.3g}")
        if f.chi2_red_iso is not None:
            lines.append(f"reduced chi^2 of phi against L/R + L/H, with the given errors{tag}: {f.chi2_red_iso:.3g}")
        weights = "weighted by the given phi errors" if f.data.phi_std is not None else \
            "unweighted, noise from the scatter about the lines"
        lines.append(f"fits{tag}: {weights}; stderr is one standard error (1 sigma)")
    return "\n".join(lines)


def write_fits(fits: list[ModelFit], folder: str | os.PathLike, *, plots: bool = True) -> Path:
    """Write ``fit.csv``, ``fit_lines.csv`` and the plots, all or nothing.

    Parameters
    ----------
    fits : list of ModelFit
        The fits, one per aspect ratio.
    folder : str or os.PathLike
        Output folder (created if needed; files it does not write are kept).
    plots : bool, optional
        Whether the figures of :func:`xraypack.figures.fits.plot_fits` are written.

    Returns
    -------
    folder : Path
        The output folder.

    Raises
    ------
    InputError
        If `folder` exists and is not a folder, or its parent folder is missing or not writable.
    WriteError
        If writing fails (nothing is left half-written).
    """
    folder = Path(folder)
    head, rows = fit_rows(fits)
    with atomic_dir(folder, what="fit output folder") as tmp:
        text = [",".join(head)] + [",".join(f"{v:.9g}" if isinstance(v, float) else str(v) for v in r) for r in rows]
        (tmp / "fit.csv").write_text("\n".join(text) + "\n")
        lines = ["alpha,H,L_over_H,intercept,intercept_stderr,slope,slope_stderr,n"]
        for f in fits:
            for ln, xh in zip(f.lines, f.step2.x if f.step2 is not None else []):
                al = "" if f.data.alpha is None else f"{f.data.alpha:.9g}"
                lines.append(f"{al},{ln.key:.9g},{xh:.9g},{ln.intercept:.9g},{ln.intercept_err:.9g},"
                             f"{ln.slope:.9g},{ln.slope_err:.9g},{len(ln.x)}")
        (tmp / "fit_lines.csv").write_text("\n".join(lines) + "\n")
        if plots:
            from ..figures.fits import plot_fits

            plot_fits(fits, tmp)
    return folder
