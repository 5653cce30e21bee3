"""Sweeps of many packings as Dask tasks.

A sweep spec (TOML, ``CONTRACT.md`` section 3) lists aspect ratios, container
sizes, particle numbers and seeds; every combination is one packing, one task.
Each task writes its own rod table atomically, so a finished packing survives a
killed worker or a killed sweep, and rerunning the sweep skips it. The summary
(``summary.csv``) is rebuilt from the rod tables on disk at the end.

Dask is an optional dependency (``pip install xraypack[dask]``); without it
:func:`run_sweep` raises an :class:`~xraypack.errors.InputError` that says so.
"""

from __future__ import annotations

import csv
import itertools
import math
import time
import tomllib
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from .errors import InputError
from .outputs import atomic_file
from .rodtable import read_rod_table

__all__ = ["Packing", "read_spec", "run_packing", "run_sweep", "SweepResult", "SUMMARY_COLUMNS"]

SUMMARY_COLUMNS = ("alpha", "n", "radius", "height", "seed", "phi", "L", "L_over_R", "L_over_H",
                   "seconds", "path", "phi_j", "delta")
SPEC_KEYS = {"alpha", "n", "radius", "height", "seeds", "minimiser"}


@dataclass(frozen=True)
class Packing:
    """One packing of a sweep: the arguments of :func:`sim.jam`."""

    alpha: float
    n: int
    radius: float
    height: float
    seed: int
    minimiser: str = "cg"

    @property
    def name(self) -> str:
        """File stem, unique within a sweep."""
        return f"alpha{self.alpha:g}_n{self.n}_R{self.radius:g}_H{self.height:g}_seed{self.seed}"


def _as_list(spec: dict, key: str, where: str, kind) -> list:
    if key not in spec:
        raise InputError(f"{where}: missing key {key!r}")
    val = spec[key]
    vals = val if isinstance(val, list) else [val]
    if not vals:
        raise InputError(f"{where}: {key!r} is an empty list")
    out = []
    for v in vals:
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise InputError(f"{where}: {key!r} value {v!r} is not a number")
        if kind is int and float(v) != int(v):
            raise InputError(f"{where}: {key!r} value {v!r} is not a whole number")
        out.append(kind(v))
    return out


def read_spec(path) -> list[Packing]:
    """Read a sweep spec and expand it into packings.

    Parameters
    ----------
    path : path-like
        TOML with lists ``alpha``, ``radius``, ``height``, ``seeds`` and ``n``
        (an integer or a list); optionally ``minimiser`` (``'cg'`` or ``'fire'``).

    Returns
    -------
    list of Packing
        Every combination, in a fixed order.
    """
    path = Path(path)
    where = f"sweep spec {path}"
    if not path.is_file():
        raise InputError(f"{where}: no such file")
    try:
        spec = tomllib.loads(path.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
        raise InputError(f"{where}: not valid TOML ({err})") from None
    unknown = sorted(set(spec) - SPEC_KEYS)
    if unknown:
        raise InputError(f"{where}: unknown key {unknown[0]!r} (known: {', '.join(sorted(SPEC_KEYS))})")
    alphas = _as_list(spec, "alpha", where, float)
    ns = _as_list(spec, "n", where, int)
    radii = _as_list(spec, "radius", where, float)
    heights = _as_list(spec, "height", where, float)
    seeds = _as_list(spec, "seeds", where, int)
    minimiser = spec.get("minimiser", "cg")
    if minimiser not in ("cg", "fire"):
        raise InputError(f"{where}: minimiser {minimiser!r} is not 'cg' or 'fire'")
    for key, vals in (("alpha", alphas), ("radius", radii), ("height", heights)):
        if any(not (math.isfinite(v) and v > 0) for v in vals):
            raise InputError(f"{where}: every {key!r} must be positive")
    if any(a < 1 for a in alphas):
        raise InputError(f"{where}: alpha must be >= 1 (spheres), got {min(alphas)}")
    if any(n < 1 for n in ns):
        raise InputError(f"{where}: n must be >= 1, got {min(ns)}")
    return [Packing(a, n, r, h, s, minimiser)
            for a, n, r, h, s in itertools.product(alphas, ns, radii, heights, seeds)]


def _summary_row(p: Packing, path: Path, out_dir: Path) -> dict:
    table = read_rod_table(path)
    meta = table.meta
    L = float(meta.get("L", table.median_length))
    return {
        "alpha": p.alpha, "n": p.n, "radius": p.radius, "height": p.height, "seed": p.seed,
        "phi": float(meta.get("phi", table.packing_fraction())),
        "L": L, "L_over_R": L / p.radius, "L_over_H": L / p.height,
        "seconds": float(meta.get("seconds", "nan")),
        "path": str(path.relative_to(out_dir)),
        "phi_j": float(meta.get("phi_j", "nan")),
        "delta": float(meta.get("delta", "nan")),
    }


def run_packing(p: Packing, out_dir) -> dict:
    """Jam one packing unless its rod table is already on disk; return its summary row.

    The rod table is written atomically, so a table that exists is complete.
    """
    out_dir = Path(out_dir)
    path = out_dir / "packings" / f"{p.name}.csv"
    if not path.exists():
        import sim

        result = sim.jam(p.alpha, p.n, radius=p.radius, height=p.height, seed=p.seed,
                         minimiser=p.minimiser)
        path.parent.mkdir(parents=True, exist_ok=True)
        result.table.write(path)
    return _summary_row(p, path, out_dir)


@dataclass
class SweepResult:
    """What a sweep produced."""

    rows: list[dict]
    failures: dict[str, str] = field(default_factory=dict)
    skipped: int = 0
    seconds: float = 0.0
    summary_path: Path | None = None
    fit_dir: Path | None = None


def _client(workers: int, scheduler: str | None):
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise InputError("xraypack sweep: needs Dask; install it with pip install 'xraypack[dask]'") from None
    if scheduler:
        try:
            return Client(scheduler, timeout="10s"), None
        except (OSError, TimeoutError) as err:
            raise InputError(f"--scheduler {scheduler}: cannot connect ({err})") from None
    if workers < 1:
        raise InputError(f"--workers must be >= 1, got {workers}")
    # Loopback only; one thread per worker: each packing is single-threaded-heavy Numba.
    import logging

    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                           host="127.0.0.1", dashboard_address="127.0.0.1:0",
                           silence_logs=logging.WARNING)
    return Client(cluster), cluster


def write_summary(rows: list[dict], path: Path) -> Path:
    """Write ``summary.csv`` (one row per packing, ``SUMMARY_COLUMNS``) atomically."""
    rows = sorted(rows, key=lambda r: (r["alpha"], r["n"], r["radius"], r["height"], r["seed"]))
    with atomic_file(path, what="sweep summary") as tmp:
        with open(tmp, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(SUMMARY_COLUMNS)
            for r in rows:
                w.writerow([repr(r[c]) if isinstance(r[c], float) else r[c] for c in SUMMARY_COLUMNS])
    return path


def run_sweep(spec_path, out_dir, *, workers: int = 2, scheduler: str | None = None,
              fit: bool = True, progress: Callable[[str], None] | None = None) -> SweepResult:
    """Run every packing of a sweep spec on Dask and write ``out_dir/summary.csv``.

    Parameters
    ----------
    spec_path : path-like
        The TOML sweep spec (:func:`read_spec`).
    out_dir : path-like
        Gets ``packings/*.csv`` (one rod table per packing), ``summary.csv``,
        ``failures.csv`` when a task failed, and ``fit/`` (the boundary-layer
        fits of the summary) when the sweep has enough container sizes.
    workers : int
        Local cluster size (ignored with `scheduler`).
    scheduler : str, optional
        Address of an existing Dask scheduler, e.g. ``tcp://10.0.0.5:8786``.
    fit : bool
        Fit the summary at the end.
    progress : callable, optional
        Called with one line of progress text at a time.
    """
    t0 = time.perf_counter()
    say = progress or (lambda s: None)
    packings = read_spec(spec_path)
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise InputError(f"output folder {out_dir}: exists and is not a folder")
    out_dir.mkdir(parents=True, exist_ok=True)
    done = [p for p in packings if (out_dir / "packings" / f"{p.name}.csv").exists()]
    todo = [p for p in packings if p not in done]
    rows = [_summary_row(p, out_dir / "packings" / f"{p.name}.csv", out_dir) for p in done]
    failures: dict[str, str] = {}
    say(f"sweep: {len(packings)} packings, {len(done)} already complete, {len(todo)} to run")
    if todo:
        from distributed import as_completed

        client, cluster = _client(workers, scheduler)
        try:
            futures = {client.submit(run_packing, p, str(out_dir), key=f"xraypack-{p.name}",
                                     pure=False): p for p in todo}
            for k, fut in enumerate(as_completed(futures), start=1):
                p = futures[fut]
                try:
                    rows.append(fut.result())
                    status = "done"
                except Exception as err:  # a failed packing must not lose the others
                    failures[p.name] = "".join(traceback.format_exception_only(type(err), err)).strip()
                    status = f"FAILED ({failures[p.name].splitlines()[-1]})"
                say(f"sweep: [{k}/{len(todo)}] {p.name}: {status}")
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
    summary = write_summary(rows, out_dir / "summary.csv")
    if failures:
        with atomic_file(out_dir / "failures.csv", what="sweep failures") as tmp:
            with open(tmp, "w", newline="") as fh:
                w = csv.writer(fh)
                w.writerow(("packing", "error"))
                w.writerows(sorted(failures.items()))
    elif (out_dir / "failures.csv").exists():
        (out_dir / "failures.csv").unlink()
    result = SweepResult(rows=rows, failures=failures, skipped=len(done),
                         seconds=time.perf_counter() - t0, summary_path=summary)
    if fit and rows:
        result.fit_dir = _fit_summary(summary, out_dir / "fit", say)
    return result


def _fit_summary(summary: Path, fit_dir: Path, say) -> Path | None:
    """Fit the boundary-layer model to the summary, where the sweep allows it."""
    try:
        from .analyse import fits
    except ImportError:
        say("sweep: the fits module is not available; skipping the fit")
        return None
    err = None
    for model in ("both", "iso"):  # the two-step fit needs several heights; iso does not
        try:
            fits.write_fits(fits.fit_phi_file(summary, model=model), fit_dir)
            break
        except InputError as e:
            err = e
    else:
        say(f"sweep: no fit ({err})")
        return None
    say(f"sweep: fit written to {fit_dir}")
    return fit_dir
