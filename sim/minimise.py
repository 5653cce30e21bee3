"""Energy minimisers: conjugate gradient (Polak-Ribiere+) and FIRE.

Degrees of freedom are the 3N centres and, for rods, 2N rotational
coordinates: the displacement, tangent to each unit axis, of the point at the
lever arm ``l = max(h, a)`` from the centre (``u -> normalise(u + q / l)``;
:func:`sim.energy.lever_arm`). For ``alpha >= 2`` that point is the axis end,
so one step length means the same for translations and rotations; for
nearly spherical rods the radius keeps a step from turning a vanishing
segment by many radians, and their rotations (whose torques vanish with
``h``) from stalling the minimisers.

A minimisation stops (:class:`Tolerances`, status in :class:`MinResult`) when

- ``'zero'``: the energy per rod is below ``e_stop`` (an unjammed state has
  reached zero, or the jamming test ``E/N < 1e-16`` is already passed);
- ``'converged'``: the energy changed by less than ``e_rel`` of itself in one
  iteration *and* the largest force and the largest torque (gradients times
  the diameter) are below ``f_rel * sqrt(2 E / N)`` (a small fraction of the
  mean contact force) or ``f_abs``; or the decrease has become geometric and
  its Aitken extrapolation leaves less than ``e_limit`` of the energy (with
  ``jam_test``, only after 1000 iterations: a creep that slows down looks
  geometric for a while);
- ``'stalled'``: no decrease beyond rounding over a window of iterations (a
  minimum on a kink of the energy, where the gradient need not vanish);
- ``'jammed'`` (only with ``jam_test``): after a long creep (5000
  iterations) the extrapolated limit stays a thousand times above ``e_stop``;
- ``'max_iter'``: after ``max_iter`` iterations (reported, never silent);
  with ``extend`` (:func:`minimise`), only once the energy has stopped
  halving every ``max_iter / 4`` iterations.

The energy of two nearly parallel rods has a kink (their distance switches
from one end to the other as they turn through parallel); the line search
bisects across kinks and compares energies only to their rounding level.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable

import numpy as np

from .loops import STATUS, cg_loop, fire_loop

if TYPE_CHECKING:
    from .scene import Scene

__all__ = ["Tolerances", "MinResult", "minimise", "cg", "cg_py", "fire", "fire_py"]


@dataclass
class Tolerances:
    """Stopping rules of a minimisation (see the module docstring)."""

    e_stop: float = 1e-16
    e_rel: float = 1e-10
    f_rel: float = 1e-5
    f_abs: float = 1e-15
    e_limit: float = 1e-6
    max_iter: int = 20000
    jam_test: bool = True


@dataclass
class MinResult:
    """Final state of a minimisation."""

    x: np.ndarray
    u: np.ndarray
    energy: float
    iterations: int
    evaluations: int
    status: str  # 'zero' (E/N < e_stop), 'converged', 'stalled', 'jammed', 'max_iter'

    @property
    def e_per_n(self) -> float:
        return self.energy / len(self.x)


def _retract(u, pq, step, lever):
    """Axes after moving the rotational coordinates by ``step * pq`` (tangent), renormalised."""
    v = u + (step / lever) * pq
    v /= np.linalg.norm(v, axis=1)[:, None]
    return v


def _tangent(p, u):
    return p - np.einsum("ij,ij->i", p, u)[:, None] * u


def _forces_small(scene, e, gx, gq, tol):
    n = scene.n
    ftol = max(tol.f_abs, tol.f_rel * math.sqrt(2.0 * max(e, 0.0) / n))
    fmax = scene.sigma * math.sqrt(np.max(np.einsum("ij,ij->i", gx, gx)))
    if gq is not None:
        fmax = max(fmax, scene.sigma * math.sqrt(np.max(np.einsum("ij,ij->i", gq, gq))))
    return fmax < ftol


def _stalled(history, tol, noise, n, window=50):
    """Stop on the energy history alone; returns a status or None.

    - 'stalled': no progress beyond rounding over a window of iterations (a
      minimum on a kink, where the gradient need not vanish);
    - 'converged': the decrease is geometric and the Aitken extrapolation of
      what is left is below ``e_limit`` of the energy (slow soft modes);
    - 'jammed' (only when ``e_stop > 0``): even that extrapolated limit stays
      ten times above ``e_stop`` per rod.
    """
    if len(history) <= 2 * window:
        return None
    e = history[-1]
    d1 = history[-2 * window - 1] - history[-window - 1]
    d2 = history[-window - 1] - e
    if d2 <= max(window * tol.e_rel * e, 10.0 * noise):
        return "stalled"
    if d1 > d2 > 0:
        rest = d2 * d2 / (d1 - d2)
        # A creep that merely slows down looks geometric for a while: with the
        # jamming test on, trust the extrapolation only after a long history.
        if rest <= tol.e_limit * e and (not tol.jam_test or len(history) >= 20 * window):
            return "converged"
        # Jammed only after a long creep that cannot reach e_stop: an
        # unjammed state may creep for a while and then lose its last overlaps.
        if (tol.jam_test and tol.e_stop > 0 and len(history) >= 100 * window and d2 < 1e-3 * e
                and e - rest > 1e3 * tol.e_stop * n):
            return "jammed"
    return None


class _Line:
    """E along x + a px, u retracted along pq, with its exact derivative."""

    def __init__(self, scene, x, u, px, pq):
        self.scene, self.x, self.u, self.px, self.pq = scene, x, u, px, pq

    def at(self, a):
        s = self.scene
        x = self.x + a * self.px
        if self.pq is None:
            u = self.u
            e, gx, gq = s.energy(x, u)
            d = float(np.vdot(gx, self.px))
        else:
            v = self.u + (a / s.lever) * self.pq
            norm = np.linalg.norm(v, axis=1)
            u = v / norm[:, None]
            e, gx, gq = s.energy(x, u)
            d = float(np.vdot(gx, self.px)) + float(np.sum(np.einsum("ij,ij->i", gq, self.pq) / norm))
        return e, d, x, u, gx, gq


def _line_search(line, e0, d0, a1, a_max, noise, c1=1e-4, c2=0.1, max_eval=40):
    """Step satisfying the strong Wolfe conditions (Nocedal & Wright, alg. 3.5).

    Made for this energy: it is only once differentiable (contacts switch on
    and off, and the distance of two rods has a kink where they turn through
    parallel), and near jamming its changes fall below the rounding of the
    positions. So the bracket is narrowed by a safeguarded secant on the
    derivative, which stays accurate when energy differences do not, with a
    bisection whenever a kink stops the secant from halving the bracket; and
    energies are compared only up to `noise`. Returns ``(e, a, state)``, or
    ``None`` when no lower energy can be found.
    """
    best = [None]

    def probe(a):
        e, d, *state = line.at(a)
        if e <= e0 + noise and (best[0] is None or e < best[0][0]):
            best[0] = (e, a, state)
        return e, d, state

    def zoom(lo, e_lo, d_lo, hi, e_hi, d_hi, budget):
        widths = [abs(hi - lo)] * 2
        for _ in range(budget):
            width = hi - lo
            if abs(width) <= 1e-14 * max(abs(lo), abs(hi)):
                break
            if abs(width) > 0.5 * widths[-2]:
                a = lo + 0.5 * width  # a kink: the secant stalls, bisect
            else:
                a = lo - d_lo * width / (d_hi - d_lo) if d_hi != d_lo else lo + 0.5 * width
                a0, a1_ = sorted((lo + 0.1 * width, hi - 0.1 * width))
                a = min(max(a, a0), a1_)
            e, d, state = probe(a)
            if e > e0 + c1 * a * d0 + noise or e > e_lo + noise:
                hi, e_hi, d_hi = a, e, d
            else:
                if _wolfe(d, d0, c2):
                    return e, a, state
                if d * (hi - lo) >= 0:
                    hi, e_hi, d_hi = lo, e_lo, d_lo
                lo, e_lo, d_lo = a, e, d
            widths.append(abs(hi - lo))
        return None

    a_prev, e_prev, d_prev = 0.0, e0, d0
    a = min(a1, a_max)
    res = None
    for i in range(max_eval):
        e, d, state = probe(a)
        if e > e0 + c1 * a * d0 + noise or (i > 0 and e > e_prev + noise):
            res = zoom(a_prev, e_prev, d_prev, a, e, d, max_eval - i)
            break
        if _wolfe(d, d0, c2):
            return e, a, state
        if d >= 0:
            res = zoom(a, e, d, a_prev, e_prev, d_prev, max_eval - i)
            break
        if a >= a_max:
            return e, a, state
        # Still descending: extrapolate the derivative to zero (2x to 100x).
        grow = a / (a - a_prev) * d_prev / (d_prev - d) if d > d_prev else 100.0
        a_prev, e_prev, d_prev = a, e, d
        a = min(a * min(max(grow, 2.0), 100.0), a_max)
    if res is not None:
        return res
    if best[0] is not None and best[0][1] > 0:
        return best[0]
    return None


def _noise(scene, x, gx, gq):
    """Rounding level of the energy: one ulp of every coordinate times its gradient."""
    eps = np.finfo(np.float64).eps
    scale = max(float(np.max(np.abs(x))), scene.length)
    n = float(np.abs(gx).sum()) * scale
    if gq is not None:
        n += float(np.abs(gq).sum()) * scene.lever
    return 4.0 * eps * n


def cg(scene: Scene, x: np.ndarray, u: np.ndarray, tol: Tolerances | None = None, *,
       max_step: float | None = None, callback: Callable[[int, float], None] | None = None,
       extend: int = 0) -> MinResult:
    """Minimise with Polak-Ribiere+ conjugate gradients (compiled).

    The same algorithm as :func:`cg_py`, a Python loop (run when a
    `callback` is given); :func:`sim.loops.cg_loop` runs it compiled, with
    the neighbour list checked inside.

    Parameters
    ----------
    scene : sim.scene.Scene
        The container and the rod size (its neighbour list is updated).
    x, u : (N, 3) ndarray
        Start centres and unit axes (not modified).
    tol : Tolerances, optional
        Stopping rules (default ``Tolerances()``).
    max_step : float, optional
        Largest move of any rod tip in one line-search trial (default: the radius).
    callback : callable, optional
        ``callback(iteration, energy)`` after every iteration; runs :func:`cg_py`.
    extend : int, optional
        Up to ``extend * max_iter`` more iterations while the energy still
        halves every ``max_iter / 4`` iterations (:func:`minimise`).

    Returns
    -------
    MinResult
        Final centres and axes, energy, iteration and evaluation counts, status.

    Raises
    ------
    ValueError
        If both `callback` and `extend` are given.
    """
    if callback is not None:
        if extend:
            raise ValueError("cg: extend runs only in the compiled loop (no callback)")
        return cg_py(scene, x, u, tol, max_step=max_step, callback=callback)
    tol = tol or Tolerances()
    max_step = scene.a if max_step is None else max_step
    return _compiled(scene, cg_loop, x, u, tol, float(max_step), int(extend))


def _compiled(scene, loop, x, u, tol, *tail) -> MinResult:
    """Run a compiled loop of :mod:`sim.loops` on copies of (`x`, `u`) with the scene's list."""
    x = np.array(x, dtype=np.float64)
    u = np.array(u, dtype=np.float64)
    h = 0.0 if scene.sphere_kernel else scene.h
    nl = scene.neighbours
    nl.update(x, u, h, scene.sigma)
    x0, u0, h0, s0 = nl.reference()
    status, it, ev, e, builds, pi, pj, sh, m, h0, s0 = loop(
        x, u, h, scene.sigma, scene.length, scene.sphere_kernel, scene.rotations, not scene.periodic,
        scene.radius, scene.height, nl.periodic, nl.lo, nl.ext, nl.skin_fraction,
        nl.pi, nl.pj, nl.shift, nl.npairs, x0, u0, h0, s0,
        tol.e_stop, tol.e_rel, tol.f_rel, tol.f_abs, tol.e_limit, int(tol.max_iter), tol.jam_test, *tail)
    nl.adopt(pi, pj, sh, m, x0, u0, h0, s0, builds)
    scene.evaluations += ev
    return MinResult(x, u, e, it, ev, STATUS[status])


def cg_py(scene: Scene, x: np.ndarray, u: np.ndarray, tol: Tolerances | None = None, *,
          max_step: float | None = None, callback: Callable[[int, float], None] | None = None) -> MinResult:
    """Minimise with Polak-Ribiere+ conjugate gradients (Python loop; the reference of :func:`cg`).

    Parameters
    ----------
    scene : sim.scene.Scene
        The container and the rod size.
    x, u : (N, 3) ndarray
        Start centres and unit axes (not modified).
    tol : Tolerances, optional
        Stopping rules (default ``Tolerances()``).
    max_step : float, optional
        Largest move of any rod tip in one line-search trial (default: the radius).
    callback : callable, optional
        ``callback(iteration, energy)`` after every accepted step.

    Returns
    -------
    MinResult
        Final centres and axes, energy, iteration and evaluation counts, status.
    """
    tol = tol or Tolerances()
    n = scene.n
    x = x.copy()
    u = u.copy()
    ev0 = scene.evaluations
    max_step = scene.a if max_step is None else max_step
    e, gx, gq = scene.energy(x, u)
    rot = gq is not None
    px, pq = -gx, (-gq if rot else None)
    g2 = float(np.vdot(gx, gx) + (np.vdot(gq, gq) if rot else 0.0))
    a_prev, d_prev = None, None
    status, it = "max_iter", 0
    fails = 0
    history = []
    for it in range(1, tol.max_iter + 1):
        if e / n < tol.e_stop or e == 0.0:
            status = "zero"
            break
        d0 = float(np.vdot(gx, px) + (np.vdot(gq, pq) if rot else 0.0))
        if d0 >= 0.0:  # not a descent direction: restart
            px, pq = -gx, (-gq if rot else None)
            d0 = -g2
        pmax = math.sqrt(np.max(np.einsum("ij,ij->i", px, px)))
        if rot:
            pmax = max(pmax, math.sqrt(np.max(np.einsum("ij,ij->i", pq, pq))))
        if pmax == 0.0:
            status = "converged"
            break
        a_max = max_step / pmax
        if a_prev is None:
            a1 = min(a_max, 0.1 * scene.sigma / pmax)
        else:
            a1 = min(a_max, a_prev * d_prev / d0) if d0 != 0 else a_max
        noise = _noise(scene, x, gx, gq) + 1e-14 * e
        res = _line_search(_Line(scene, x, u, px, pq), e, d0, a1, a_max, noise)
        if res is None:
            fails += 1
            if fails >= 2:
                status = "stalled"
                break
            px, pq = -gx, (-gq if rot else None)
            a_prev = None
            continue
        fails = 0
        e_new, a, (x, u, gx_new, gq_new) = res
        de = e - e_new
        a_prev, d_prev = a, d0
        # Polak-Ribiere+ with the old gradient carried to the new tangent planes.
        if rot:
            gq_old = _tangent(gq, u)
            pq = _tangent(pq, u)
            y = float(np.vdot(gx_new, gx_new - gx) + np.vdot(gq_new, gq_new - gq_old))
            g2_new = float(np.vdot(gx_new, gx_new) + np.vdot(gq_new, gq_new))
        else:
            y = float(np.vdot(gx_new, gx_new - gx))
            g2_new = float(np.vdot(gx_new, gx_new))
        beta = max(0.0, y / g2) if g2 > 0 else 0.0
        if it % (5 * n + 50) == 0:
            beta = 0.0
        px = -gx_new + beta * px
        if rot:
            pq = -gq_new + beta * pq
        e, gx, gq, g2 = e_new, gx_new, gq_new, g2_new
        if callback is not None:
            callback(it, e)
        if e / n < tol.e_stop or e == 0.0:
            status = "zero"
            break
        if de <= tol.e_rel * e and _forces_small(scene, e, gx, gq, tol):
            status = "converged"
            break
        history.append(e)
        stop = _stalled(history, tol, noise, n)
        if stop:
            status = stop
            break
    return MinResult(x, u, e, it, scene.evaluations - ev0, status)


def fire(scene: Scene, x: np.ndarray, u: np.ndarray, tol: Tolerances | None = None, *,
         dt0: float | None = None, dt_max: float | None = None,
         callback: Callable[[int, float], None] | None = None, extend: int = 0) -> MinResult:
    """Minimise with FIRE (Bitzek et al. 2006, with the FIRE 2.0 half-step back).

    Unit masses for the centres and the tip displacements; time in units of
    the diameter over the square root of the contact stiffness. The loop runs
    compiled (:func:`sim.loops.fire_loop`); with a `callback` it runs in
    Python (:func:`fire_py`, the same algorithm).

    Parameters
    ----------
    scene : sim.scene.Scene
        The container and the rod size (its neighbour list is updated).
    x, u : (N, 3) ndarray
        Start centres and unit axes (not modified).
    tol : Tolerances, optional
        Stopping rules (default ``Tolerances()``).
    dt0, dt_max : float, optional
        First and largest time step (default 0.05 and 0.25 times the diameter).
    callback : callable, optional
        ``callback(iteration, energy)`` after every step; runs :func:`fire_py`.
    extend : int, optional
        Up to ``extend * max_iter`` more iterations while the energy still
        halves every ``max_iter / 4`` iterations (:func:`minimise`).

    Returns
    -------
    MinResult
        Final centres and axes, energy, iteration and evaluation counts, status.

    Raises
    ------
    ValueError
        If both `callback` and `extend` are given.
    """
    if callback is not None:
        if extend:
            raise ValueError("fire: extend runs only in the compiled loop (no callback)")
        return fire_py(scene, x, u, tol, dt0=dt0, dt_max=dt_max, callback=callback)
    tol = tol or Tolerances()
    dt = 0.05 * scene.sigma if dt0 is None else dt0
    dt_max = 0.25 * scene.sigma if dt_max is None else dt_max
    return _compiled(scene, fire_loop, x, u, tol, dt, dt_max, int(extend))


def fire_py(scene: Scene, x: np.ndarray, u: np.ndarray, tol: Tolerances | None = None, *,
            dt0: float | None = None, dt_max: float | None = None,
            callback: Callable[[int, float], None] | None = None) -> MinResult:
    """FIRE as a Python loop (the reference of :func:`fire`; slower).

    Parameters
    ----------
    scene : sim.scene.Scene
        The container and the rod size.
    x, u : (N, 3) ndarray
        Start centres and unit axes (not modified).
    tol : Tolerances, optional
        Stopping rules (default ``Tolerances()``).
    dt0, dt_max : float, optional
        First and largest time step (default 0.05 and 0.25 times the diameter).
    callback : callable, optional
        ``callback(iteration, energy)`` after every step.

    Returns
    -------
    MinResult
        Final centres and axes, energy, iteration and evaluation counts, status.
    """
    tol = tol or Tolerances()
    n = scene.n
    x = x.copy()
    u = u.copy()
    ev0 = scene.evaluations
    dt = 0.05 * scene.sigma if dt0 is None else dt0
    dt_max = 0.25 * scene.sigma if dt_max is None else dt_max
    n_min, f_inc, f_dec, a_start, f_a = 5, 1.1, 0.5, 0.1, 0.99
    alpha = a_start
    e, gx, gq = scene.energy(x, u)
    rot = gq is not None
    vx = np.zeros_like(x)
    vq = np.zeros_like(x) if rot else None
    n_pos = 0
    status, it = "max_iter", 0
    history = []
    e_old = e
    for it in range(1, tol.max_iter + 1):
        if e / n < tol.e_stop or e == 0.0:
            status = "zero"
            break
        fx = -gx
        fq = -gq if rot else None
        power = float(np.vdot(fx, vx) + (np.vdot(fq, vq) if rot else 0.0))
        if power > 0:
            n_pos += 1
            if n_pos > n_min:
                dt = min(dt * f_inc, dt_max)
                alpha *= f_a
        else:
            n_pos = 0
            dt *= f_dec
            alpha = a_start
            # step half back and stop
            x = x - 0.5 * dt * vx
            if rot:
                u = _retract(u, vq, -0.5 * dt, scene.lever)
                vq[:] = 0.0
            vx[:] = 0.0
        vx += dt * fx
        if rot:
            vq += dt * fq
        vnorm = math.sqrt(float(np.vdot(vx, vx) + (np.vdot(vq, vq) if rot else 0.0)))
        fnorm = math.sqrt(float(np.vdot(fx, fx) + (np.vdot(fq, fq) if rot else 0.0)))
        if fnorm > 0:
            vx = (1 - alpha) * vx + alpha * vnorm / fnorm * fx
            if rot:
                vq = (1 - alpha) * vq + alpha * vnorm / fnorm * fq
        # never move a tip by more than the radius in one step
        vmax = math.sqrt(np.max(np.einsum("ij,ij->i", vx, vx)))
        if rot:
            vmax = max(vmax, math.sqrt(np.max(np.einsum("ij,ij->i", vq, vq))))
        step = dt
        if vmax * dt > scene.a:
            step = scene.a / vmax
        x = x + step * vx
        if rot:
            u = _retract(u, vq, step, scene.lever)
            vq = _tangent(vq, u)
        e, gx, gq = scene.energy(x, u)
        if callback is not None:
            callback(it, e)
        if e / n < tol.e_stop or e == 0.0:
            status = "zero"
            break
        if abs(e_old - e) <= tol.e_rel * e and _forces_small(scene, e, gx, gq, tol):
            status = "converged"
            break
        e_old = e
        history.append(e)
        stop = _stalled(history, tol, _noise(scene, x, gx, gq) + 1e-14 * e, n)
        if stop:
            status = stop
            break
    return MinResult(x, u, e, it, scene.evaluations - ev0, status)


def minimise(scene: Scene, x: np.ndarray, u: np.ndarray, tol: Tolerances | None = None, method: str = "cg", *,
             extend: int = 0, **kw) -> MinResult:
    """Minimise with ``method`` 'cg' or 'fire'.

    With ``extend > 0``, a run that reaches ``max_iter`` while its energy is
    still falling goes on, checked every ``max_iter / 4`` iterations, as
    long as the energy more than halves from one check to the next, up to
    ``extend`` times ``max_iter`` more iterations (inside the compiled
    loops, without a restart): an unjammed state next to jamming can take
    10^5 iterations to lose its last overlaps, and must not look jammed for
    want of time, while a jammed one levels off.

    Parameters
    ----------
    scene : sim.scene.Scene
        The container and the rod size.
    x, u : (N, 3) ndarray
        Start centres and unit axes (not modified).
    tol : Tolerances, optional
        Stopping rules (default ``Tolerances()``).
    method : {'cg', 'fire'}
        The minimiser (:func:`cg` or :func:`fire`).
    extend : int, optional
        Most extra iterations, in units of ``max_iter``, of a run still falling.
    **kw
        Passed on to :func:`cg` or :func:`fire`.

    Returns
    -------
    MinResult
        Final centres and axes, energy, iteration and evaluation counts, status.

    Raises
    ------
    ValueError
        If `method` is neither 'cg' nor 'fire'.
    """
    if method == "cg":
        return cg(scene, x, u, tol, extend=extend, **kw)
    if method == "fire":
        return fire(scene, x, u, tol, extend=extend, **kw)
    raise ValueError(f"minimiser: unknown method {method!r} (expected 'cg' or 'fire')")


def _wolfe(d, d0, c2):
    """The weak Wolfe curvature condition (the strong one stalls on kinks; as in :func:`sim.loops.cg_loop`)."""
    return d >= c2 * d0
