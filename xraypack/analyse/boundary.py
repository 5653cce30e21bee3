"""Boundary layers: phi_inf, delta_L, delta_phi/phi_inf, C, and the stretched-exponential fit.

Definitions (documented choices; the paper estimates its layers by eye):

- ``phi_inf``: phi of the bulk region ``{d_min >= m}``, the container without
  a shell of thickness ``m`` at every wall (``m = bulk_margin``, default L/2,
  where the paper's profiles have recovered; reduced to ``min(m, R/2, H/4)``
  in small containers). Its standard error is the scatter of phi over slabs
  of height L in the bulk, over the square root of their number (``None``
  with fewer than three slabs: the scatter of two is no estimate).
- the stretched exponential: ``phi/phi_inf = 1 - A exp(-(d/lam)**beta)``,
  fitted (least squares, bin centres) for ``d < fit_range`` (default 1.5 L);
  ``A`` is the deficit at the wall (negative for a dense layer), bounded to
  ``[-2, 1]``, ``lam`` to ``[0.02 L, 5 L]`` and ``beta`` to ``[0.5, 5]``.
- ``delta_L``: where the fitted deficit has fallen to 5 % of ``A``,
  ``lam * ln(20)**(1/beta)``, capped at half the profile's range; when the fit
  fails, the fixed ``default_delta_L`` (L/2) with ``delta_L_from = 'default'``.
- ``delta_phi/phi_inf``: the mean phi of the layer region (the part within
  ``delta_L`` of that wall, with the profile's region restriction) over
  ``phi_inf``, minus 1; ``C = (delta_L/L) (delta_phi/phi_inf)``.
- ``C_excess``: the integrated excess ``(1/L) sum_k (phi_k/phi_inf - 1) dd_k``
  over the bins with ``d < fit_range``; it does not depend on ``delta_L`` and
  is what eq. (fitting) measures, to first order.

Uncertainties: :class:`Layer` ``errors`` holds one standard error (1 sigma)
of ``delta_L``, ``delta_phi_over_phi_inf``, ``C`` and ``C_excess``, from the
bootstrap over rods of :mod:`xraypack.analyse.uncertainty`: every resample
goes through this whole module again (its own ``phi_inf``, fit, choice of
``delta_L`` and layer region), so the errors carry the fit and that choice.
The ``fit_*_err`` values are the fit's own standard errors (least squares on
the bin values, scaled by the residuals), another thing.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from scipy.optimize import OptimizeWarning, curve_fit

from ..rodtable import RodTable
from .geometry import RodSlicer
from .profiles import Profile, default_r_max, default_z_range

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

__all__ = ["StretchedExp", "Layer", "bulk_phi", "fit_stretched_exp", "boundary_layer", "stretched_exp"]


def stretched_exp(d: ArrayLike, A: float, lam: float, beta: float) -> np.ndarray:
    """``1 - A exp(-(d/lam)**beta)``.

    Parameters
    ----------
    d : array_like of float
        Distance from the wall (mm).
    A : float
        Deficit at the wall (negative for a dense layer).
    lam : float
        Decay length (mm).
    beta : float
        Stretching exponent.

    Returns
    -------
    y : ndarray of float
        ``phi / phi_inf`` at each `d`, shaped like `d`.
    """
    return 1.0 - A * np.exp(-((np.asarray(d) / lam) ** beta))


def _stretched_exp_jac(d, A, lam, beta):
    """Derivatives of :func:`stretched_exp` in ``(A, lam, beta)``, for ``d > 0``."""
    u = (d / lam) ** beta
    e = np.exp(-u)
    return np.column_stack([-e, -A * e * beta * u / lam, A * e * u * np.log(d / lam)])


@dataclass(frozen=True)
class StretchedExp:
    """Fit of ``phi/phi_inf = 1 - A exp(-(d/lam)**beta)`` with standard errors."""

    A: float
    lam: float
    beta: float
    A_err: float
    lam_err: float
    beta_err: float
    n_points: int

    def __call__(self, d):
        return stretched_exp(d, self.A, self.lam, self.beta)

    def length(self, fraction: float = 0.05) -> float:
        """Distance at which the deficit has fallen to `fraction` of ``A``."""
        return self.lam * math.log(1.0 / fraction) ** (1.0 / self.beta)


@dataclass(frozen=True)
class Layer:
    """One boundary layer (side, bottom, top or nearest wall).

    ``errors`` maps ``delta_L``, ``delta_phi_over_phi_inf``, ``C`` and
    ``C_excess`` to one standard error each (bootstrap over rods; empty when
    not computed); ``summary`` writes them as ``*_err`` beside the values.
    """

    name: str
    profile: Profile  # phi/phi_inf against distance d
    delta_L: float
    delta_L_from: str  # 'fit' or 'default'
    delta_phi_rel: float
    C: float
    C_excess: float
    fit: StretchedExp | None = None
    fit_message: str = ""
    extra: dict = field(default_factory=dict)
    errors: dict = field(default_factory=dict)

    def summary(self, L: float) -> dict:
        """Scalars of the layer (lengths also over L), then their standard errors when known."""
        out = {
            "delta_L": self.delta_L, "delta_L_over_L": self.delta_L / L, "delta_L_from": self.delta_L_from,
            "delta_phi_over_phi_inf": self.delta_phi_rel, "C": self.C, "C_excess": self.C_excess,
        }
        if self.errors:
            e = self.errors
            out.update({"delta_L_err": e["delta_L"], "delta_L_over_L_err": e["delta_L"] / L,
                        "delta_phi_over_phi_inf_err": e["delta_phi_over_phi_inf"], "C_err": e["C"],
                        "C_excess_err": e["C_excess"]})
        if self.fit is not None:
            f = self.fit
            out.update({"fit_A": f.A, "fit_A_err": f.A_err, "fit_lambda": f.lam, "fit_lambda_err": f.lam_err,
                        "fit_beta": f.beta, "fit_beta_err": f.beta_err})
        else:
            out["fit_message"] = self.fit_message
        return out


def bulk_phi(table: RodTable, slicer: RodSlicer, margin: float) -> tuple[float, float | None, float]:
    """phi of ``{d_min >= margin}``, its slab standard error and the margin used.

    The slab error is the scatter of phi over slabs of height L in the bulk
    over the square root of their number (``None`` with fewer than three):
    a batch-means estimate that keeps the packing's correlations within a
    slab. `slicer` may be a :class:`~xraypack.analyse.geometry.WeightedSlicer`.

    Parameters
    ----------
    table : RodTable
        The packing, with its container.
    slicer : RodSlicer
        Rod volumes inside cylinders of the container (:mod:`xraypack.analyse.geometry`).
    margin : float
        Wall shell left out (mm); reduced to ``min(margin, R/2, H/4)``.

    Returns
    -------
    phi : float
        Packing fraction of the bulk region.
    err : float or None
        Its standard error over slabs of height L (None with fewer than three slabs).
    margin : float
        The margin used (mm).
    """
    R, H, L = table.container_radius, table.container_height, table.median_length
    m = min(margin, 0.5 * R, 0.25 * H)
    rho, z0, z1 = R - m, m, H - m
    phi = float(slicer.total([rho], [z0], [z1])[0] / (math.pi * rho**2 * (z1 - z0)))
    k = int((z1 - z0) // L)
    err = None
    if k >= 3:
        e = z0 + L * np.arange(k + 1)
        slabs = slicer.total(np.full(k, rho), e[:-1], e[1:]) / (math.pi * rho**2 * L)
        err = float(np.std(slabs, ddof=1) / math.sqrt(k))
    return phi, err, m


def fit_stretched_exp(d: ArrayLike, y: ArrayLike, *, L: float) -> tuple[StretchedExp | None, str]:
    """Least-squares fit of :func:`stretched_exp`; ``(None, reason)`` if it fails.

    Parameters
    ----------
    d : (K,) array_like of float
        Bin centres, distance from the wall (mm).
    y : (K,) array_like of float
        ``phi / phi_inf`` in each bin (non-finite bins are dropped).
    L : float
        Rod length (mm), which scales the start value and the bounds of `lam`.

    Returns
    -------
    fit : StretchedExp or None
        The fitted parameters and their standard errors; None when fewer
        than 4 bins are left, the fit does not converge or its errors are infinite.
    reason : str
        Why the fit failed ('' when it did not).
    """
    d, y = np.asarray(d, float), np.asarray(y, float)
    ok = np.isfinite(y)
    d, y = d[ok], y[ok]
    if len(d) < 4:
        return None, f"only {len(d)} bins to fit 3 parameters"
    p0 = (float(np.clip(1.0 - y[0], -1.9, 0.99)), 0.2 * L, 1.0)
    # phi >= 0 at the wall (A <= 1); a layer at most three times as dense as the
    # bulk (A >= -2); decay lengths the bins can resolve.
    bounds = ([-2.0, 0.02 * L, 0.5], [1.0, 5.0 * L, 5.0])
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", OptimizeWarning)
            p, cov = curve_fit(stretched_exp, d, y, p0=p0, bounds=bounds, maxfev=20000,
                               jac=_stretched_exp_jac if np.all(d > 0) else "2-point")
    except (RuntimeError, ValueError) as err:
        return None, f"fit did not converge ({err})"
    err = np.sqrt(np.diag(cov)) if np.all(np.isfinite(cov)) else np.full(3, np.inf)
    if not np.all(np.isfinite(err)):
        return None, "fit parameters are not determined by the data (infinite errors)"
    return StretchedExp(*map(float, p), *map(float, err), n_points=len(d)), ""


def boundary_layer(table: RodTable, profile: Profile, phi_inf: float, slicer: RodSlicer, *,
                   fit_range: float | None = None, default_delta_L: float | None = None,
                   r_max: float | None = None, z_range: tuple[float, float] | None = None) -> Layer:
    """Boundary-layer values of one phi-against-wall-distance profile (see module notes).

    Parameters
    ----------
    table : RodTable
        The packing, with its container (mm).
    profile : Profile
        phi against distance from the wall; its name ``phi_<layer>`` names the
        wall (``bottom``, ``top``, ``side`` or ``nearest``).
    phi_inf : float
        Bulk packing fraction (:func:`bulk_phi`).
    slicer : RodSlicer
        Rod volumes inside cylinders of the container.
    fit_range : float, optional
        Bins with centres below this distance are fitted (mm; default 1.5 L).
    default_delta_L : float, optional
        Layer thickness when the fit resolves no layer (mm; default L/2).
    r_max : float, optional
        Radius of the bottom and top layer regions (mm; default :func:`default_r_max`).
    z_range : (float, float), optional
        Heights of the side layer region (mm; default :func:`default_z_range`).

    Returns
    -------
    Layer
        ``phi/phi_inf`` profile, ``delta_L`` and its source, ``delta_phi/phi_inf``,
        ``C``, ``C_excess`` and the fit.
    """
    L = table.median_length
    R, H = table.container_radius, table.container_height
    layer = profile.name.removeprefix("phi_")
    fit_range = 1.5 * L if fit_range is None else fit_range
    default_delta_L = 0.5 * L if default_delta_L is None else default_delta_L
    rel = Profile(f"phi_rel_{layer}", "d", profile.edges, profile.value / phi_inf, volume=profile.volume)
    d = rel.centers
    sel = d < fit_range
    fit, msg = fit_stretched_exp(d[sel], rel.value[sel], L=L)
    cap = 0.5 * profile.edges[-1]
    # The fitted length means something only where the fit resolves a layer:
    # an amplitude A at least twice its standard error. Otherwise (no layer, or
    # too few rods) the default thickness is used and the source says so.
    if fit is not None and abs(fit.A) > 2.0 * fit.A_err and fit.length() > 0:
        dL, source = min(fit.length(), cap), "fit"
    else:
        dL, source = min(default_delta_L, cap), "default"
        if fit is not None and not msg:
            msg = f"no layer resolved: A = {fit.A:.3g} +- {fit.A_err:.2g}"
    # Mean phi of the layer region, from rod volumes (exact shapes).
    if layer in ("bottom", "top"):
        rm = default_r_max(table) if r_max is None else r_max
        z0, z1 = (0.0, dL) if layer == "bottom" else (H - dL, H)
        v = slicer.total([rm], [z0], [z1])[0]
        vol = math.pi * rm**2 * dL
    elif layer == "side":
        z0, z1 = default_z_range(table) if z_range is None else z_range
        v = np.diff(slicer.total([R - dL, R], [z0, z0], [z1, z1]))[0]
        vol = math.pi * (R**2 - (R - dL) ** 2) * (z1 - z0)
    else:  # nearest
        v = slicer.total([R], [0.0], [H])[0] - slicer.total([R - dL], [dL], [H - dL])[0]
        vol = math.pi * (R**2 * H - (R - dL) ** 2 * (H - 2 * dL))
    dphi = float(v / vol / phi_inf - 1.0)
    widths = np.diff(profile.edges)
    excess = float(np.sum((rel.value[sel] - 1.0) * widths[sel]) / L)
    return Layer(layer, rel, float(dL), source, dphi, float(dL / L * dphi), excess, fit, msg)
