"""The jamming protocol: growth, bisection, over-compression and the fit.

1. N rods of zero size at uniform random positions (``r = R sqrt(U)`` in a
   cylinder) with axes uniform on the sphere are grown at fixed aspect ratio
   to ``phi_start`` and relaxed; then grown in steps of ``growth`` (relative)
   with a relaxation after each, until a state cannot be relaxed below
   ``E/N = e_jam`` (O'Hern et al. 2003: 1e-16).
2. Coarse bisection between the last unjammed and the first jammed state,
   each trial relaxed from the unjammed one, to a bracket of relative width
   ``coarse_tol``; the jammed end is then re-made by compressing the
   unjammed end to the top of the bracket (growing on by ``coarse_tol`` until
   jammed), so that it is a gentle compression, not a deep jump.
3. From that jammed state, a series of over-compressed states at
   ``phi (1 + eps)``: if one comes unjammed, the jammed end was a slowly
   relaxing unjammed state, and growth resumes from there (steps 2-3 again,
   up to ``attempts`` times in all with step 5).
4. Unloading: bisection between the jammed state and a decompressed
   unjammed one, each trial relaxing the latest jammed state at a smaller
   phi, to ``phi_tol``. This follows one packing down to its own jamming
   point; every step before it is the same for every ``phi_tol <=
   coarse_tol``, so a tighter ``phi_tol`` refines the same packing.
5. A second over-compressed series from the final jammed end is fitted with
   ``E/N = A (phi - phi_J)^delta`` to give ``phi_J`` (kept in the bracket)
   and ``delta`` (2 for harmonic contacts); if the fit fails or is refused,
   ``phi_J`` is the middle of the bracket (``fit_status`` says which).

Every relaxation that runs out of iterations while its energy still halves
goes on (``extend``): next to jamming an unjammed state of long rods can take
10^5 iterations to lose its last overlaps, and a verdict "jammed" for want of
time puts phi_J low (by 2 % at alpha = 16).

With ``strict``, the bisection and the unloading call a state jammed only
when its forces balance: at alpha = 32 a state judged jammed by the quick
rules (its decrease levelling off) was seen to creep for 10^5 iterations and
then lose all its overlaps, even compressed by 1 %. Relaxations that run
out of iterations unbalanced are taken as jammed and counted (``undecided``).

With ``anneal = K > 0``, the jammed end of every coarse bracket (step 2) is
shaken: every rod's centre and both tips are displaced by Gaussian noise of
``anneal_amplitude`` diameters and the state is relaxed again (force-balance
verdicts), up to K times. If one shaken state loses its overlaps, it is
compressed by ``anneal_step`` and shaken again until a jammed state survives
K shakes, and step 2 brackets again between the last unjammed state and
that one; steps 3-5 follow once a coarse jammed end survives its shakes.
This is annealed jamming (a tapped packing), not the jamming point of the
quench: it is denser, by an amount measured in ``bench_sim_anneal.py``.

The state returned is the jammed end of the bracket: overlaps of order
``sqrt(e_jam)`` of the diameter. A copy of it is relaxed once more, by
conjugate gradients to force balance (``recheck``): a state that loses its
energy there was not jammed, and ``jam_status`` says so.
"""

from __future__ import annotations

import functools
import math
import os
import sys
import time
import warnings
from dataclasses import dataclass, field, fields, replace
from typing import TYPE_CHECKING, Callable

import numba
import numpy as np
from scipy.optimize import least_squares

from xraypack.errors import InputError
from xraypack.rodtable import RodTable

from .contacts import balanced_core
from .energy import pair_distances
from .minimise import MinResult, Tolerances, minimise
from .scene import Scene

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

__all__ = ["jam", "JamResult", "Options", "phi_estimate", "PROTOCOL"]
# Version of the protocol, written to the table (``protocol``): 3 carries
# relaxations on past max_iter while their energy still halves (``extend``)
# and brackets again up to ``attempts`` times; 4 also brackets again when
# the final jammed end comes unjammed in its own over-compressed series.
PROTOCOL = 4
_DEBUG = bool(os.environ.get("SIM_DEBUG"))
# relative distance outside the bracket within which the fitted phi_J is
# still taken (the fit's own accuracy, measured ~1e-5)
_FIT_SLACK = 1e-4
#: share of the rods in the rigid core below which a "jammed" state is doubtful
CORE_JAMMED = 0.5

# Rough phi_J(alpha) for spherocylinders (literature.md), used only to check
# up front that the rods will fit and to pick a start size.
_EST_ALPHA = np.array([1.0, 1.45, 2.0, 4.0, 8.0, 16.0])
_EST_PHI = np.array([0.64, 0.70, 0.68, 0.60, 0.50, 0.33])


def phi_estimate(alpha: float) -> float:
    """A rough jamming fraction for aspect ratio `alpha` (about 10 % accurate).

    Parameters
    ----------
    alpha : float
        Aspect ratio ``(l + 2a) / 2a`` (1 for spheres).

    Returns
    -------
    phi : float
        Interpolated literature phi_J, or ``5 / (alpha - 1)`` from ``alpha = 16`` on.
    """
    if alpha >= 16.0:
        return 5.0 / (alpha - 1.0)
    return float(np.interp(math.log(alpha), np.log(_EST_ALPHA), _EST_PHI))


@dataclass
class Options:
    """Tolerances and protocol settings of :func:`jam` (all keyword arguments).

    Attributes
    ----------
    e_jam : float
        Energy per rod above which a relaxed state is jammed.
    phi_tol : float
        Relative width of the final jammed/unjammed bracket.
    coarse_tol : float
        Relative width of the first bracket, bisected from the unjammed end;
        below it the jammed end is unloaded to its own jamming point (the same
        path for every ``phi_tol <= coarse_tol``).
    growth : float
        Relative growth of phi per step before the first jammed state.
    phi_start : float or None
        Packing fraction of the first relaxed state (default 0.6 of the estimate).
    compress : tuple of float
        Relative over-compressions ``eps`` of the fitted series.
    e_rel, f_rel, f_abs, max_iter :
        Stopping rules of each minimisation (:class:`sim.minimise.Tolerances`).
    extend : int
        A relaxation that stops on ``max_iter`` while its energy is still
        falling (by more than half over the last ``max_iter / 4``
        iterations) is continued, up to ``extend`` more times ``max_iter``:
        close to jamming an unjammed state can take ~10^5 iterations to lose
        its last overlaps, and must not be judged jammed for want of time.
    attempts : int
        Times the protocol grows on and brackets again when a state of the
        check series comes unjammed (the jammed end was slowly relaxing).
    strict : bool
        Verdicts of the bisection and the unloading by force balance: a
        relaxed state is jammed only when E/N >= ``e_jam`` and the largest
        force and torque are below ``f_jam`` of the mean contact force (or the
        energy has stalled at its rounding on a kink); the extrapolation and
        creep rules of the quick verdicts are not used, and each relaxation
        runs up to ``max_iter (1 + extend)`` iterations in one go. Growth keeps
        the quick verdicts (a false "jammed" there only widens the bracket).
        Measured on the same starts (N = 512, box): phi_J higher by 1.7 % at
        alpha = 32 (its series then fit, delta ~ 2.1), 0.6 % at alpha = 16,
        0 at alpha = 8; 2-7x slower. Next to phi_J many relaxations end
        unbalanced at the budget (``undecided``), so the returned state need
        not be in force balance (meta ``force_balance``).
    f_jam : float
        Force-balance tolerance of the strict verdicts.
    anneal : int
        Shakes per level of the annealing stage (0: none, the quench; see
        the module notes). Its verdicts are the force-balance ones.
    anneal_amplitude : float
        Standard deviation of the shake of every centre and tip, in diameters.
    anneal_step : float
        Relative compression from one annealing level to the next.
    skin : float
        Neighbour-list skin as a fraction of the diameter.
    kernel : {'auto', 'segment'}
        'segment' runs spheres (alpha = 1) through the spherocylinder kernel
        instead of the sphere kernel, to check one against the other.
    threads : int
        Numba threads of the pair loops during the run (capped at
        ``NUMBA_NUM_THREADS``). One by default: the loops are fine-grained,
        and processes that together ask for more threads than there are cores
        slow down many times over (spinning OpenMP threads: the reference
        scene took 263 s instead of 16 s beside three busy processes). The
        packing does not depend on it.
    """

    e_jam: float = 1e-16
    phi_tol: float = 1e-4
    coarse_tol: float = 1e-3
    growth: float = 0.03
    phi_start: float | None = None
    compress: tuple = (2e-5, 6e-5, 2e-4, 6e-4, 2e-3, 6e-3)
    e_rel: float = 1e-10
    f_rel: float = 1e-5
    f_jam: float = 1e-4
    f_abs: float = 1e-15
    max_iter: int = 20000
    extend: int = 9
    strict: bool = False
    anneal: int = 0
    anneal_amplitude: float = 0.2
    anneal_step: float = 0.01
    attempts: int = 8
    skin: float = 0.3
    kernel: str = "auto"
    threads: int = 1

    @classmethod
    def from_kwargs(cls, kw: dict) -> "Options":
        names = {f.name for f in fields(cls)}
        for k in kw:
            if k not in names:
                raise InputError(f"jam: unknown option {k!r} (expected one of {', '.join(sorted(names))})")
        opt = cls(**kw)
        for name in ("e_jam", "phi_tol", "coarse_tol", "growth", "e_rel", "f_rel", "f_jam", "skin",
                     "anneal_amplitude", "anneal_step"):
            v = getattr(opt, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise InputError(f"jam: {name} must be a positive number, got {v!r}")
        if not (isinstance(opt.max_iter, (int, np.integer)) and opt.max_iter >= 1):
            raise InputError(f"jam: max_iter must be a positive integer, got {opt.max_iter!r}")
        if not isinstance(opt.strict, (bool, np.bool_)):
            raise InputError(f"jam: strict must be True or False, got {opt.strict!r}")
        if isinstance(opt.threads, bool) or not (isinstance(opt.threads, (int, np.integer)) and opt.threads >= 1):
            raise InputError(f"jam: threads must be a positive integer, got {opt.threads!r}")
        for name in ("extend", "attempts", "anneal"):
            v = getattr(opt, name)
            if isinstance(v, bool) or not (isinstance(v, (int, np.integer)) and v >= 0):
                raise InputError(f"jam: {name} must be a non-negative integer, got {v!r}")
        if opt.phi_start is not None and not (math.isfinite(opt.phi_start) and opt.phi_start > 0):
            raise InputError(f"jam: phi_start must be a positive number, got {opt.phi_start!r}")
        comp = tuple(float(c) for c in opt.compress)
        if len(comp) < 3 or any(not (math.isfinite(c) and 0 < c < 1) for c in comp):
            raise InputError("jam: compress needs at least 3 relative over-compressions in (0, 1)")
        opt.compress = tuple(sorted(comp))
        if opt.anneal_amplitude > 1.0 or opt.anneal_step >= 1.0:
            raise InputError(f"jam: anneal_amplitude must be at most 1 diameter and anneal_step below 1, "
                             f"got {opt.anneal_amplitude!r} and {opt.anneal_step!r}")
        for name in ("phi_tol", "coarse_tol"):
            if getattr(opt, name) >= 1.0:
                raise InputError(f"jam: {name} is a relative width and must be below 1, got {getattr(opt, name)!r}")
        if opt.kernel not in ("auto", "segment"):
            raise InputError(f"jam: kernel must be 'auto' or 'segment', got {opt.kernel!r}")
        return opt

    def tolerances(self, e_stop: float, jam_test: bool = True, force_balance: bool = False) -> Tolerances:
        """Stopping rules; with ``force_balance`` a state is jammed only on force balance (``f_jam``)."""
        max_iter = self.iterations[0]
        if force_balance:
            return Tolerances(e_stop=e_stop, e_rel=self.e_rel, f_rel=self.f_jam, f_abs=self.f_abs,
                              e_limit=0.0, max_iter=max_iter, jam_test=False)
        return Tolerances(e_stop=e_stop, e_rel=self.e_rel, f_rel=self.f_rel,
                          f_abs=self.f_abs, max_iter=max_iter, jam_test=jam_test)

    @property
    def iterations(self) -> tuple[int, int]:
        """``(max_iter, extend)`` of each relaxation: strict runs the whole ``max_iter (1 + extend)`` in one go."""
        if self.strict:
            return int(self.max_iter) * (1 + int(self.extend)), 0
        return int(self.max_iter), int(self.extend)


@dataclass
class JamResult:
    """Outcome of :func:`jam`.

    Attributes
    ----------
    table : xraypack.rodtable.RodTable
        The jammed packing (``shape='spherocylinder'``, ``source='simulation'``).
    phi_j : float
        Jamming fraction: from the fit of the over-compressed series, or the
        middle of the bisection bracket when the fit fails (table metadata
        ``fit_status`` says which; ``phi_j_fit`` and ``phi_j_bisection`` hold both).
    delta : float
        Fitted exponent of ``E/N = A (phi - phi_J)^delta`` (NaN, with
        ``fit_status`` saying why, when fewer than 3 compressed states stayed jammed).
    seconds : float
        Wall time.
    stages : dict
        Seconds per stage: 'growth', 'anneal' (with annealing), 'bisection', 'compression', 'fit',
        'recheck' (the state written relaxed again, :meth:`_Run.recheck`).
    series : (K, 2) ndarray
        The over-compressed ``(phi, E/N)`` points (the fit uses those whose
        relaxation stopped on a rule, not on ``max_iter``; meta ``fit_points``).
    """

    table: RodTable
    phi_j: float
    delta: float
    seconds: float
    stages: dict = field(default_factory=dict)
    series: np.ndarray | None = None
    phi_j_bisection: float = float("nan")


def _check_number(name, v, *, positive=True):
    try:
        f = float(v)
    except (TypeError, ValueError):
        raise InputError(f"jam: {name} must be a number, got {v!r}") from None
    if not math.isfinite(f) or (positive and f <= 0):
        raise InputError(f"jam: {name} must be a positive finite number, got {v!r}")
    return f


def _validate(alpha, n, radius, height, box, minimiser, allow_spanning, opt):
    alpha = _check_number("alpha", alpha)
    if alpha < 1.0:
        raise InputError(f"jam: alpha must be at least 1 (spheres), got {alpha!r}")
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise InputError(f"jam: n must be a positive integer, got {n!r}")
    if minimiser not in ("cg", "fire"):
        raise InputError(f"jam: minimiser must be 'cg' or 'fire', got {minimiser!r}")
    if box is not None:
        if radius is not None or height is not None:
            raise InputError("jam: give either radius and height (cylinder) or box (periodic cube), not both")
        box = _check_number("box", box)
        if n < 2:
            raise InputError("jam: a single rod in a periodic box never jams; use n >= 2")
    else:
        if radius is None or height is None:
            raise InputError("jam: a cylinder needs both radius and height (or give box for a periodic cube)")
        radius = _check_number("radius", radius)
        height = _check_number("height", height)
    scene = Scene(n, alpha, radius=radius, height=height, box=box, skin=opt.skin,
                  sphere_kernel=False if opt.kernel == "segment" else None)
    phi_est = phi_estimate(alpha)
    length_est = 2.0 * alpha * scene.rod_radius_for(phi_est)
    if box is not None:
        if length_est * (1.0 + opt.skin / alpha) >= box:
            n_min = int(math.ceil(n * (length_est * 1.2 / box) ** 3))
            raise InputError(
                f"jam: rods of alpha {alpha:g} would jam at length ~{length_est:.3g}, not shorter than "
                f"the box {box:g}; use n >= {n_min} (or alpha smaller)")
    elif not allow_spanning and length_est >= min(2.0 * radius, height):
        raise InputError(
            f"jam: {n} rods of alpha {alpha:g} would be ~{length_est:.3g} long at phi ~{phi_est:.2f}, "
            f"not shorter than min(2R, H) = {min(2 * radius, height):.4g}: they cannot fit; "
            f"use more rods or a larger container")
    return scene, phi_est


def _initial_state(scene: Scene, rng: np.random.Generator):
    n = scene.n
    if scene.periodic:
        s = scene.box
        x = rng.uniform(0.0, s, size=(n, 3))
        x[:, :2] -= 0.5 * s
    else:
        r = scene.radius * np.sqrt(rng.uniform(size=n))
        th = rng.uniform(0.0, 2.0 * math.pi, size=n)
        x = np.column_stack([r * np.cos(th), r * np.sin(th), rng.uniform(0.0, scene.height, size=n)])
    u = rng.normal(size=(n, 3))
    u /= np.linalg.norm(u, axis=1)[:, None]
    return x, u


@dataclass
class _State:
    phi: float
    x: np.ndarray
    u: np.ndarray
    e_per_n: float


def fit_power_law(phi: ArrayLike, e_per_n: ArrayLike, phi_guess: float) -> tuple[float, float, float]:
    """Fit ``E/N = A (phi - phi_J)^delta`` in log space.

    Only points with ``E/N > 0`` are fitted; ``delta`` is bounded to
    ``[0.5, 6]`` and ``phi_J`` to below the smallest fitted phi.

    Parameters
    ----------
    phi : (K,) array_like of float
        Packing fractions of the over-compressed states.
    e_per_n : (K,) array_like of float
        Their energies per rod (units of the contact stiffness).
    phi_guess : float
        Start value of phi_J.

    Returns
    -------
    phi_j, delta, A : float
        The fitted parameters; all NaN with fewer than 3 positive energies.
    """
    phi = np.asarray(phi, dtype=float)
    e = np.asarray(e_per_n, dtype=float)
    ok = e > 0
    phi, e = phi[ok], e[ok]
    if len(phi) < 3:
        return float("nan"), float("nan"), float("nan")
    pmin = phi.min()
    span = phi.max() - pmin

    def resid(p):
        return np.log(e) - p[0] - p[1] * np.log(phi - p[2])

    guess = min(phi_guess, pmin - 1e-3 * span)
    lo_bound = pmin - 10.0 * span
    p0 = [math.log(e[-1]) - 2.0 * math.log(phi[-1] - guess), 2.0, guess]
    sol = least_squares(resid, p0, bounds=([-np.inf, 0.5, lo_bound], [np.inf, 6.0, pmin - 1e-9 * span]),
                        x_scale=[1.0, 1.0, span], xtol=1e-15, ftol=1e-15, gtol=1e-15)
    return float(sol.x[2]), float(sol.x[1]), float(math.exp(sol.x[0]))


def _fit(series, relaxed, phi_lo, phi_hi, phi_bis, e_jam):
    """Fit the jammed points of a series; returns ``(phi_J, delta, A, points, status)``."""
    # only jammed states that reached a stopping rule (not max_iter) are fitted
    keep = np.array(relaxed, dtype=bool) & (series[:, 1] >= e_jam) if len(series) else []
    pts = series[keep] if len(series) else np.zeros((0, 2))
    phi_fit, delta, amp = fit_power_law(pts[:, 0], pts[:, 1], phi_bis)
    n_pts = len(pts)
    if not math.isfinite(phi_fit):
        status = f"failed: {n_pts} relaxed jammed over-compressed states (3 needed)"
    elif not (0.55 < delta < 5.9) or not (phi_lo * (1.0 - _FIT_SLACK) <= phi_fit <= phi_hi * (1.0 + _FIT_SLACK)):
        status = "unreliable: delta at its bound or phi_J outside the bisection bracket"
    else:
        status = "ok"
    return phi_fit, delta, amp, n_pts, status


class _Run:
    """One run of the protocol: its scene, options and minimiser, the stopping rules, counters and stage times.

    Parameters
    ----------
    scene : Scene
        The container and rods (its phi is set by every relaxation).
    opt : Options
        Protocol settings.
    minimiser : {'cg', 'fire'}
        Minimiser of every relaxation.
    progress : callable or None
        Called as ``progress(stage, phi, e_per_n)`` after each relaxation.
    """

    def __init__(self, scene: Scene, opt: Options, minimiser: str, progress):
        self.scene, self.opt, self.minimiser, self.progress = scene, opt, minimiser, progress
        self.stages = {"growth": 0.0, **({"anneal": 0.0} if opt.anneal else {}), "bisection": 0.0,
                       "compression": 0.0, "fit": 0.0, "recheck": 0.0}
        self.counts = {"iterations": 0, "minimisations": 0, "undecided": 0, "anneal_levels": 0, "shakes": 0,
                       "iterations_recheck": 0}
        # growth only looks for a jammed state to bracket from: the quick
        # verdicts (an extrapolated or levelled-off decrease) are enough, since a
        # false "jammed" there only makes the bracket too wide; every verdict of
        # the bisection and the unloading needs force balance (``strict``)
        self.quick = opt.tolerances(e_stop=opt.e_jam)
        self.balanced = opt.tolerances(e_stop=opt.e_jam, force_balance=True)  # annealing's, and strict's
        self.classify = self.balanced if opt.strict else self.quick
        # over-compressed states: to convergence, but stop one that is unjamming
        self.full = opt.tolerances(e_stop=1e-3 * opt.e_jam, jam_test=False)
        self.coarse = max(opt.phi_tol, opt.coarse_tol)

    def _check_box(self):
        """Refuse rods grown as long as the periodic box (less the skin)."""
        scene = self.scene
        if scene.periodic and scene.length + self.opt.skin * scene.sigma >= scene.box:
            raise InputError(
                f"jam: the rods grew to length {scene.length:.4g}, not shorter than the box "
                f"{scene.box:g}; use more rods")

    def relax(self, state_x, state_u, phi, tol, stage) -> MinResult:
        """Relax (`state_x`, `state_u`) at `phi` with the stopping rules `tol`; counted and reported as `stage`."""
        scene, opt = self.scene, self.opt
        scene.set_phi(phi)
        self._check_box()
        res = minimise(scene, state_x, state_u, tol, method=self.minimiser, extend=opt.iterations[1])
        self.counts["iterations"] += res.iterations
        self.counts["minimisations"] += 1
        if tol is self.balanced and res.status == "max_iter" and res.e_per_n >= opt.e_jam:
            self.counts["undecided"] += 1  # out of iterations, not force balanced: taken as jammed
        if not math.isfinite(res.energy):
            raise RuntimeError("sim: energy became non-finite")  # never silent
        if self.progress is not None:
            self.progress(stage, phi, res.e_per_n)
        if _DEBUG:
            print(f"    [{stage}] phi={phi:.8f} E/N={res.e_per_n:.3e} {res.status} it={res.iterations} "
                  f"ev={res.evaluations}", file=sys.stderr)
        return res

    def bracket(self, res, lo, hi):
        """Put the relaxed state on the unjammed (lo) or jammed (hi) side; returns the new ``(lo, hi)``."""
        st = _State(self.scene.phi, res.x, res.u, res.e_per_n)
        return (st, hi) if st.e_per_n < self.opt.e_jam else (lo, st)

    def over_compress(self, st):
        """Relax states at ``st.phi (1 + eps)``, each from the last; stop at one that unjams.

        Returns
        -------
        series : (K, 2) ndarray
            ``(phi, E/N)`` of the relaxed states.
        relaxed : list of bool
            Whether each relaxation stopped on a rule (not on ``max_iter``).
        res : MinResult
            The last relaxation.
        """
        t0 = time.perf_counter()
        points, relaxed = [], []
        cx, cu = st.x, st.u
        for eps in self.opt.compress:
            res = self.relax(cx, cu, st.phi * (1.0 + eps), self.full, "compression")
            points.append((self.scene.phi, res.e_per_n))
            relaxed.append(res.status != "max_iter")
            cx, cu = res.x, res.u
            if res.e_per_n < self.opt.e_jam:
                break
        self.stages["compression"] += time.perf_counter() - t0
        return np.array(points), relaxed, res

    def recheck(self, st: _State) -> float:
        """E/N of `st` relaxed again at its phi by CG to force balance (a copy; its time is stage 'recheck').

        FIRE can stall on an unjammed state and the quick verdicts can call
        a slowly relaxing one jammed; relaxed again by CG such a state loses
        its energy (60 rods of alpha 4 in R 3, H 6 jammed by FIRE: E/N
        8.7e-10 to 8.8e-17, below ``e_jam``).
        """
        t0 = time.perf_counter()
        opt, sc = self.opt, self.scene
        # a scene of its own (a new neighbour list): the outcome depends on the state alone (CG near
        # jamming is sensitive to the order of the pair sums), not on the run's history
        fresh = Scene(sc.n, sc.alpha, **(dict(box=sc.box) if sc.periodic else dict(radius=sc.radius, height=sc.height)),
                      skin=opt.skin, sphere_kernel=sc.sphere_kernel)
        fresh.set_phi(st.phi)
        # quick or strict, the budget of a quick relaxation: max_iter, extended while the energy halves
        tol = replace(self.balanced, max_iter=int(opt.max_iter))
        res = minimise(fresh, st.x, st.u, tol, method="cg", extend=int(opt.extend))
        self.counts["iterations_recheck"] += res.iterations
        if not math.isfinite(res.energy):
            raise RuntimeError("sim: energy became non-finite")
        if self.progress is not None:
            self.progress("recheck", st.phi, res.e_per_n)
        if _DEBUG:
            print(f"    [recheck] phi={st.phi:.8f} E/N {st.e_per_n:.3e} -> {res.e_per_n:.3e} {res.status} "
                  f"it={res.iterations}", file=sys.stderr)
        self.stages["recheck"] += time.perf_counter() - t0
        return res.e_per_n

    def grow_on(self, res):
        """From an unjammed state, grow in doubling steps until jammed; the new bracket ``(lo, hi)``."""
        t0 = time.perf_counter()
        lo, hi, step = _State(self.scene.phi, res.x, res.u, res.e_per_n), None, 0.25 * self.coarse
        while hi is None:
            lo, hi = self.bracket(self.relax(lo.x, lo.u, lo.phi * (1.0 + step), self.quick, "growth"), lo, hi)
            step *= 2.0
        self.stages["growth"] += time.perf_counter() - t0
        return lo, hi


def _grow(run: _Run, x, u, phi):
    """Step 1: relax the start at `phi`, then grow by ``growth`` until jammed (or shrink until not).

    Returns
    -------
    lo, hi : _State
        The last unjammed and the first jammed state.
    """
    t0 = time.perf_counter()
    opt = run.opt
    res = run.relax(x, u, phi, run.quick, "growth")
    st = _State(phi, res.x, res.u, res.e_per_n)
    # Grow until jammed, or (over-compressed at the start) shrink until not.
    lo, hi = (st, None) if st.e_per_n < opt.e_jam else (None, st)
    factor = 1.0 + opt.growth if hi is None else 1.0 / (1.0 + opt.growth)
    while lo is None or hi is None:
        st = lo if hi is None else hi
        phi = st.phi * factor
        lo, hi = run.bracket(run.relax(st.x, st.u, phi, run.quick, "growth"), lo, hi)
    run.stages["growth"] = time.perf_counter() - t0
    return lo, hi


def _coarse_bisection(run: _Run, lo: _State, hi: _State):
    """Step 2a: bisect from the unjammed end to ``coarse`` width, then re-jam gently from it.

    Returns
    -------
    lo, hi : _State
        The coarse bracket; `hi` a gentle compression of `lo`.
    """
    t0 = time.perf_counter()
    opt, coarse = run.opt, run.coarse
    while hi.phi - lo.phi > coarse * lo.phi:
        phi = 0.5 * (lo.phi + hi.phi)
        lo, hi = run.bracket(run.relax(lo.x, lo.u, phi, run.classify, "bisection"), lo, hi)
    # The jammed end may be a deep state from a big growth step (every
    # coarse trial unjammed): re-jam from the unjammed end at the top of
    # the bracket, growing on by the coarse width until jammed, so that
    # the jammed end is a gentle compression of the unjammed one.
    step = (hi.phi - lo.phi) / lo.phi
    while True:
        res = run.relax(lo.x, lo.u, lo.phi * (1.0 + step), run.classify, "bisection")
        if res.e_per_n >= opt.e_jam:
            hi = _State(run.scene.phi, res.x, res.u, res.e_per_n)
            break
        lo = _State(run.scene.phi, res.x, res.u, res.e_per_n)
        step = coarse
    run.stages["bisection"] += time.perf_counter() - t0
    return lo, hi


def _unload(run: _Run, lo: _State, hi: _State):
    """Step 4: unload the jammed end `hi` to its own jamming point, to ``phi_tol``.

    Each trial relaxes the latest jammed state at a smaller phi (one branch,
    one packing). Everything before this is the same for every ``phi_tol <=
    coarse_tol``, so a finer ``phi_tol`` refines this packing instead of
    following another path to another one.

    Returns
    -------
    lo, hi : _State
        The final bracket.
    phi_bis : float
        Its middle.
    """
    t0 = time.perf_counter()
    opt = run.opt
    low, step = None, max((hi.phi - lo.phi) / hi.phi, opt.phi_tol)
    while low is None:
        low, hi = run.bracket(run.relax(hi.x, hi.u, hi.phi * (1.0 - step), run.classify, "unloading"), None, hi)
        step *= 2.0
    while hi.phi - low.phi > opt.phi_tol * low.phi:
        low, hi = run.bracket(run.relax(hi.x, hi.u, 0.5 * (low.phi + hi.phi), run.classify, "unloading"), low, hi)
    run.stages["bisection"] += time.perf_counter() - t0
    return low, hi, 0.5 * (low.phi + hi.phi)


def _bracket_jamming(run: _Run, lo: _State, hi: _State, shake_rng: np.random.Generator):
    """Steps 2-5 from the growth bracket: coarse bisection, annealing, check series, unloading, fitted series.

    A check or fitted series in which a state comes unjammed sends the
    protocol back to growth and step 2 (up to ``attempts`` times).

    Returns
    -------
    lo, hi, phi_bis :
        The final bracket and its middle (:func:`_unload`).
    final, check : tuple
        ``(series, relaxed)`` of :meth:`_Run.over_compress` from the final
        and from the coarse jammed end.
    rebrackets : int
        Times the protocol went back to growth.
    """
    opt = run.opt
    attempts_left = opt.attempts
    while True:
        lo, hi = _coarse_bisection(run, lo, hi)
        # -- 2b. annealing: the jammed end must survive the shakes; where one
        # unjams it, climb and bracket again
        if opt.anneal > 0:
            climbed, lo, hi = _anneal(run, lo, hi, shake_rng)
            if climbed:
                continue
        # -- 3. over-compressed series from the coarse jammed end: the check
        # that it is jammed (the same for every phi_tol)
        series, relaxed, res = run.over_compress(hi)
        check = (series, relaxed)
        if not (res.e_per_n < opt.e_jam and attempts_left > 0):
            lo, hi, phi_bis = _unload(run, lo, hi)
            # -- 5. the series that is fitted: from the final jammed end, close to phi_J
            series, relaxed, res = run.over_compress(hi)
            if not (res.e_per_n < opt.e_jam and attempts_left > 0):
                return lo, hi, phi_bis, (series, relaxed), check, opt.attempts - attempts_left
        # A compressed state of either series came unjammed: the jammed end
        # it was compressed from was a slowly relaxing unjammed state. Grow
        # on from there and bracket again.
        attempts_left -= 1
        lo, hi = run.grow_on(res)


def _final_fit(final, check, lo: _State, hi: _State, phi_bis: float, e_jam: float):
    """Step 6: fit ``E/N = A (phi - phi_J)^delta`` to the final series, else to the check series.

    The check series is of the coarse jammed end (the same branch, farther
    from phi_J).

    Returns
    -------
    phi_j : float
        The fitted phi_J kept in the bracket when the fit holds (the jamming
        point of this branch is in it), else `phi_bis` (never NaN).
    fit : tuple
        ``(phi_J, delta, A, points, status)`` of :func:`_fit`.
    series : (K, 2) ndarray
        The series fitted.
    """
    series = final[0]
    fit = _fit(*final, lo.phi, hi.phi, phi_bis, e_jam)
    if fit[4] != "ok" and len(check[0]):
        fit_check = _fit(*check, lo.phi, hi.phi, phi_bis, e_jam)
        if fit_check[4] == "ok":
            fit = fit_check[:4] + ("ok (check series: the final one " + fit[4] + ")",)
            series = check[0]
    phi_fit, fit_status = fit[0], fit[4]
    phi_j = min(max(phi_fit, lo.phi), hi.phi) if fit_status.startswith("ok") else phi_bis
    return phi_j, fit, series


def jam_status(fit_status: str, core_share: float, *, unjams: bool = False) -> str:
    """``'ok'``, or ``'doubtful: '`` and why: the phi_J fit failed, the state unjams, or few rods are balanced.

    Parameters
    ----------
    fit_status : str
        The fit's status (``'ok ...'``, ``'failed: ...'``, ``'unreliable: ...'``).
    core_share : float
        Share of the rods in the rigid core (:func:`sim.contacts.balanced_core`).
    unjams : bool, optional
        Whether the state written, relaxed again by conjugate gradients to
        force balance, fell below ``E/N = e_jam`` (meta ``e_per_n_recheck``).

    Returns
    -------
    status : str
        ``'ok'`` when the fit is ok, the state stays jammed and at least
        :data:`CORE_JAMMED` of the rods are in the core, else ``'doubtful: '``
        and the reasons.
    """
    why = []
    if not fit_status.startswith("ok"):
        verb = "failed" if fit_status.startswith("failed") else "is unreliable"
        why.append(f"the phi_J fit {verb} (phi_j is the middle of the bracket)")
    if unjams:
        why.append("the state written loses its energy when relaxed again (it is not jammed: phi_j may be low; "
                   "try strict verdicts)")
    if not core_share >= CORE_JAMMED:
        share = f"{100 * core_share:.0f} %" if math.isfinite(core_share) else "none"
        why.append(f"only {share} of the rods are held in force balance, where a jammed packing holds most "
                   f"(the state may not be jammed: try strict verdicts, or cg if the minimiser was fire)")
    return "ok" if not why else "doubtful: " + "; ".join(why)


def _metadata(run: _Run, table: RodTable, out: _State, seed, phi_j, phi_bis, fit, rebrackets, seconds,
              e_recheck: float):
    """Metadata of the result table: the run's settings, phi_J and the fit, contacts, counters and times."""
    scene, opt, counts, stages = run.scene, run.opt, run.counts, run.stages
    phi_fit, delta, amp, jammed_points, fit_status = fit
    z_pairs, z_all, core_share, z_core = _contact_numbers(scene, out)
    balance = _force_balance(scene, out)
    meta = dict(table.meta)
    meta.update(
        alpha=float(scene.alpha), n=int(scene.n), seed=seed, minimiser=run.minimiser, protocol=PROTOCOL,
        phi=table.packing_fraction(), phi_j=phi_j, phi_j_bisection=phi_bis, phi_j_fit=phi_fit,
        fit_status=fit_status, fit_points=jammed_points, delta=delta,
        energy_amplitude=amp, e_per_n=out.e_per_n, L=scene.length,
        contact_number=z_all, contact_number_pairs=z_pairs, rigid_core=core_share, contact_number_core=z_core,
        force_balance=balance, e_per_n_recheck=e_recheck, iterations_recheck=counts["iterations_recheck"],
        jam_status=jam_status(fit_status, core_share, unjams=e_recheck < opt.e_jam),
        iterations=counts["iterations"], minimisations=counts["minimisations"], rebrackets=rebrackets,
        verdicts="strict" if opt.strict else "quick", undecided=counts["undecided"],
        anneal=int(opt.anneal), anneal_levels=counts["anneal_levels"], shakes=counts["shakes"],
        force_evaluations=scene.evaluations, neighbour_builds=scene.neighbours.builds,
        seconds=round(seconds, 3),
        seconds_growth=round(stages["growth"], 3), seconds_bisection=round(stages["bisection"], 3),
        seconds_compression=round(stages["compression"], 3), seconds_recheck=round(stages["recheck"], 3),
    )
    if opt.anneal:
        meta.update(anneal_amplitude=float(opt.anneal_amplitude), anneal_step=float(opt.anneal_step),
                    seconds_anneal=round(stages["anneal"], 3))
    if scene.periodic:
        meta.update(L_over_box=scene.length / scene.box)
    else:
        meta.update(L_over_R=scene.length / scene.radius, L_over_H=scene.length / scene.height)
    return meta


def _jam(alpha: float, n: int, *, radius: float | None = None, height: float | None = None,
         box: float | None = None, seed: int = 0, minimiser: str = "cg",
         progress: Callable[[str, float, float], None] | None = None, units: str = "arbitrary",
         allow_spanning: bool = False, **tolerances) -> JamResult:
    """The body of :func:`jam` (run with Numba's thread count set)."""
    t_start = time.perf_counter()
    opt = Options.from_kwargs(tolerances)
    scene, phi_est = _validate(alpha, n, radius, height, box, minimiser, allow_spanning, opt)
    if opt.anneal and not scene.rotations:
        warnings.warn("jam: annealing spheres (alpha = 1) can order them past random close packing "
                      "(0.620 -> 0.656 at N = 64; +0.6 % at N = 1024); the result is not the quench's phi_J",
                      UserWarning, stacklevel=3)  # the caller of jam()
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise InputError(f"jam: seed must be a non-negative integer, got {seed!r}")
    rng = np.random.default_rng(seed)
    x, u = _initial_state(scene, rng)
    run = _Run(scene, opt, minimiser, progress)
    # -- 1. growth
    lo, hi = _grow(run, x, u, opt.phi_start if opt.phi_start is not None else 0.6 * phi_est)
    shake_rng = np.random.default_rng([seed, 1])  # its own stream: the start is the quench's
    # -- 2-5. bracket, check, unload
    lo, hi, phi_bis, final, check, rebrackets = _bracket_jamming(run, lo, hi, shake_rng)
    # -- 6. fit and output
    t0 = time.perf_counter()
    phi_j, fit, series = _final_fit(final, check, lo, hi, phi_bis, opt.e_jam)
    table = _table(scene, hi, opt, units)
    run.stages["fit"] = time.perf_counter() - t0
    e_recheck = run.recheck(hi)
    seconds = time.perf_counter() - t_start
    table = table.with_meta(**_metadata(run, table, hi, seed, phi_j, phi_bis, fit, rebrackets, seconds, e_recheck))
    if table.meta["jam_status"] != "ok":
        warnings.warn(f"jam: the result is {table.meta['jam_status']}", UserWarning, stacklevel=3)
    return JamResult(table=table, phi_j=phi_j, delta=fit[1], seconds=seconds, stages=run.stages,
                     series=series, phi_j_bisection=phi_bis)


@functools.wraps(_jam, assigned=tuple(a for a in functools.WRAPPER_ASSIGNMENTS if a != "__doc__"))
def jam(alpha: float, n: int, **kwargs) -> JamResult:
    """Jam N frictionless spherocylinders and return the packing.

    Parameters
    ----------
    alpha : float
        Aspect ratio ``(l + 2a) / 2a`` (1 for spheres).
    n : int
        Number of rods.
    radius, height : float, optional
        Cylinder radius and height (container frame: axis at x = y = 0, floor at z = 0).
    box : float, optional
        Side of a periodic cube, instead of a cylinder.
    seed : int, optional
        Seed of the random start; a run is deterministic for a given seed.
    minimiser : {'cg', 'fire'}, optional
        Polak-Ribiere+ conjugate gradients (default; the paper's minimiser)
        or FIRE, which can stall near jamming and call an unjammed state
        jammed (``docs/simulator.md``); both run compiled (:mod:`sim.loops`).
    progress : callable, optional
        Called as ``progress(stage, phi, e_per_n)`` after each relaxation.
    units : str, optional
        Length unit written to the table (default 'arbitrary').
    allow_spanning : bool, optional
        Skip the check that the rods are shorter than ``min(2R, H)``.
    **tolerances
        Fields of :class:`Options` (``e_jam``, ``phi_tol``, ``growth``, ...).

    Returns
    -------
    JamResult
        The jammed packing (lengths in the units of `radius`, `height`, `box`), phi_J and the fit.

    Raises
    ------
    InputError
        Impossible options, or rods that cannot fit the container.
    """
    opt = Options.from_kwargs({k: v for k, v in kwargs.items() if k in {f.name for f in fields(Options)}})
    before = numba.get_num_threads()
    numba.set_num_threads(min(int(opt.threads), numba.config.NUMBA_NUM_THREADS))
    try:
        return _jam(alpha, n, **kwargs)
    except SystemError as err:
        # Numba's dispatcher hands Ctrl-C in a compiled loop back as a SystemError
        cause = err
        while cause is not None and not isinstance(cause, KeyboardInterrupt):
            cause = cause.__cause__ or cause.__context__
        if cause is None:
            raise
        raise KeyboardInterrupt from None
    finally:
        numba.set_num_threads(before)


def _shaken(scene: Scene, st: _State, amplitude: float, rng: np.random.Generator):
    """Centres and tips of `st` displaced by Gaussian noise of `amplitude` diameters (axes renormalised)."""
    scene.set_phi(st.phi)
    s = amplitude * scene.sigma
    x = st.x + s * rng.standard_normal(st.x.shape)
    u = st.u.copy()
    if scene.rotations:
        u += (s / scene.h) * rng.standard_normal(u.shape)
        u /= np.linalg.norm(u, axis=1)[:, None]
    if not scene.periodic:  # keep the centres inside the container
        r = np.hypot(x[:, 0], x[:, 1])
        far = r > scene.radius
        x[far, :2] *= (scene.radius / r[far])[:, None]
        x[:, 2] = np.clip(x[:, 2], 0.0, scene.height)
    return x, u


def _anneal(run: _Run, lo: _State, hi: _State, rng: np.random.Generator):
    """Step 2b: shake the jammed end `hi`; while a shake unjams it, compress and shake again.

    Each level is shaken up to ``opt.anneal`` times (:func:`_shaken`); a
    shaken state that unjams is compressed by ``anneal_step`` until it jams,
    and the new level is shaken again. Verdicts are the force-balance ones.

    Returns
    -------
    climbed : bool
        Whether a shake unjammed `hi`.
    lo, hi : _State
        The bracket: the last unjammed state and the jammed state that survived every shake.
    """
    t0 = time.perf_counter()
    scene, opt, counts = run.scene, run.opt, run.counts
    climbed = False
    while True:
        for _ in range(opt.anneal):
            x, u = _shaken(scene, hi, opt.anneal_amplitude, rng)
            counts["shakes"] += 1
            res = run.relax(x, u, hi.phi, run.balanced, "anneal")
            if res.e_per_n < opt.e_jam:
                break
        else:
            run.stages["anneal"] += time.perf_counter() - t0
            return climbed, lo, hi  # jammed against every shake
        climbed = True
        counts["anneal_levels"] += 1
        st = _State(hi.phi, res.x, res.u, res.e_per_n)
        while True:  # compress the unjammed state until it jams
            lo = st
            res = run.relax(st.x, st.u, st.phi * (1.0 + opt.anneal_step), run.balanced, "anneal")
            st = _State(scene.phi, res.x, res.u, res.e_per_n)
            if st.e_per_n >= opt.e_jam:
                hi = st
                break


def _table(scene: Scene, st: _State, opt: Options, units: str) -> RodTable:
    scene.set_phi(st.phi)
    x = st.x.copy()
    meta = {}
    if scene.periodic:
        s = scene.box
        x[:, :2] = np.mod(x[:, :2] + 0.5 * s, s) - 0.5 * s
        x[:, 2] = np.mod(x[:, 2], s)
        meta = {"geometry": "periodic_box", "box_size": s}
    else:
        meta = {"geometry": "cylinder"}
    n = scene.n
    return RodTable(
        centers=x, axes=st.u, lengths=np.full(n, scene.length), diameters=np.full(n, scene.sigma),
        shape="spherocylinder", container_radius=scene.radius, container_height=scene.height,
        source="simulation", units=units, meta=meta,
    )


def _force_balance(scene: Scene, st: _State) -> float:
    """Largest net force or torque on a rod (times the diameter) over the mean contact force ``sqrt(2E/N)``."""
    scene.set_phi(st.phi)
    e, gx, gq = scene.energy(st.x.copy(), st.u)
    if e <= 0.0:
        return 0.0
    f = np.sum(gx**2, axis=1)
    if gq is not None:
        f = f + np.sum(gq**2, axis=1)
    return float(scene.sigma * math.sqrt(f.max()) / math.sqrt(2.0 * e / scene.n))


def _contact_numbers(scene: Scene, st: _State):
    """Mean pair contacts per rod, mean contacts including walls, and the rigid
    core (:func:`sim.contacts.balanced_core`): its share of the rods and its contact number."""
    scene.set_phi(st.phi)
    contacts = scene.contacts(st.x, st.u)
    nl = scene.neighbours
    h = 0.0 if scene.sphere_kernel else scene.h
    d = pair_distances(st.x, st.u, h, nl.pi, nl.pj, nl.shift, nl.npairs)
    touch = d < scene.sigma
    core, z_core = balanced_core(st.x, st.u, h, scene.sigma, (nl.pi, nl.pj, nl.shift, nl.npairs),
                                 walls=None if scene.periodic else (scene.radius, scene.height),
                                 lever=scene.lever if scene.rotations else None)
    z_pairs = 2.0 * float(np.count_nonzero(touch)) / scene.n
    return z_pairs, float(contacts.sum()) / scene.n, float(core.mean()), z_core
