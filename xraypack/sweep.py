"""Sweeps of many packings, or of many scans, as Dask tasks.

A sweep spec (TOML, ``docs/rod-table.md``, sweeps) lists aspect ratios, container
sizes, particle numbers and seeds; every combination is one packing, one task.
Each task writes its own rod table atomically, so a finished packing survives a
killed worker or a killed sweep, and rerunning the sweep skips it. The summary
(``summary.csv``) is rebuilt from the rod tables on disk at the end.

Dask is an optional dependency (``pip install xraypack[dask]``); without it
:func:`run_sweep` raises an :class:`~xraypack.errors.InputError` that says so.
"""

from __future__ import annotations

import contextlib
import csv
import itertools
import math
import os
import time
import tomllib
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

from .errors import InputError
from .outputs import atomic_files
from .parallel import Executor, require_dask
from .rodtable import read_rod_table

__all__ = ["Packing", "Scan", "read_spec", "read_scan_spec", "run_packing", "run_scan", "run_sweep",
           "SweepResult", "SUMMARY_COLUMNS", "SCAN_SUMMARY_COLUMNS"]

SUMMARY_COLUMNS = ("alpha", "n", "radius", "height", "seed", "phi", "L", "L_over_R", "L_over_H",
                   "seconds", "path", "phi_j", "delta")
SPEC_KEYS = {"alpha", "n", "radius", "height", "seeds", "minimiser", "anneal"}
SCAN_KEYS = {"scans", "segment"}
#: Options of a scan sweep's [segment] table, passed to segment_volume (flip_z to read_volume).
SEGMENT_OPTIONS = {"voxel_size", "rod_diameter", "rod_length", "top_cut", "container_radius",
                   "container_center", "shape", "threshold", "denoise", "flip_z"}
SCAN_SUMMARY_COLUMNS = ("scan", "n_rods", "phi", "container_radius", "container_height",
                        "rod_length", "rod_diameter", "seconds", "path")


@dataclass(frozen=True)
class Packing:
    """One packing of a sweep: the arguments of :func:`sim.jam`."""

    alpha: float
    n: int
    radius: float
    height: float
    seed: int
    minimiser: str = "cg"
    anneal: int = 0

    @property
    def name(self) -> str:
        """File stem, unique within a sweep."""
        tail = f"_anneal{self.anneal}" if self.anneal else ""
        return f"alpha{self.alpha:g}_n{self.n}_R{self.radius:g}_H{self.height:g}_seed{self.seed}{tail}"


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
        if kind is int and not isinstance(v, int):
            # a TOML float (1e30, 20.0) is not an exact integer: 1e30 would become 10^30 + 2^... silently
            raise InputError(f"{where}: {key!r} value {v!r} is not a whole number; write it as an integer, "
                             "without a decimal point or exponent")
        out.append(kind(v))
    return out


def _load_toml(path: Path, where: str) -> dict:
    if path.is_dir():
        raise InputError(f"{where}: is a folder, expected a TOML file")
    if not path.is_file():
        raise InputError(f"{where}: no such file")
    try:
        return tomllib.loads(path.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
        raise InputError(f"{where}: not valid TOML ({err})") from None


def _load_spec(path: Path, where: str, keys: set, kind: str) -> dict:
    """The spec's TOML, with an InputError for a key that `kind` does not know."""
    spec = _load_toml(path, where)
    unknown = sorted(set(spec) - keys)
    if unknown:
        raise InputError(f"{where}: unknown key {unknown[0]!r} in a {kind} (known: {', '.join(sorted(keys))})")
    return spec


def is_scan_spec(path: str | os.PathLike) -> bool:
    """True when the spec lists scans to segment rather than packings to jam.

    Parameters
    ----------
    path : path-like
        The TOML sweep spec.

    Returns
    -------
    bool
        Whether the spec has a ``scans`` key.

    Raises
    ------
    InputError
        If `path` is a folder, missing, or not valid TOML.
    """
    path = Path(path)
    return "scans" in _load_toml(path, f"sweep spec {path}")


def read_spec(path: str | os.PathLike) -> list[Packing]:
    """Read a sweep spec and expand it into packings.

    Parameters
    ----------
    path : path-like
        TOML with lists ``alpha``, ``radius``, ``height``, ``seeds`` and ``n``
        (an integer or a list); optionally ``minimiser`` (``'cg'``, the default, or ``'fire'``)
        and ``anneal`` (shakes per level of :func:`sim.jam`'s annealing; 0, the default, is the quench).

    Returns
    -------
    list of Packing
        Every combination, in a fixed order.

    Raises
    ------
    InputError
        If the file is not valid TOML, has an unknown key, or a value of the
        wrong type or out of range (the message names the spec and the key).
    """
    path = Path(path)
    where = f"sweep spec {path}"
    spec = _load_spec(path, where, SPEC_KEYS, "packing sweep")
    alphas = _as_list(spec, "alpha", where, float)
    ns = _as_list(spec, "n", where, int)
    radii = _as_list(spec, "radius", where, float)
    heights = _as_list(spec, "height", where, float)
    seeds = _as_list(spec, "seeds", where, int)
    minimiser = spec.get("minimiser", "cg")
    if minimiser not in ("cg", "fire"):
        raise InputError(f"{where}: minimiser {minimiser!r} is not 'cg' or 'fire'")
    anneal = spec.get("anneal", 0)
    if isinstance(anneal, bool) or not isinstance(anneal, int) or anneal < 0:
        raise InputError(f"{where}: anneal {anneal!r} is not a non-negative integer")
    for key, vals in (("alpha", alphas), ("radius", radii), ("height", heights)):
        if any(not (math.isfinite(v) and v > 0) for v in vals):
            raise InputError(f"{where}: every {key!r} must be positive")
    if any(a < 1 for a in alphas):
        raise InputError(f"{where}: alpha must be >= 1 (spheres), got {min(alphas)}")
    if any(n < 1 for n in ns):
        raise InputError(f"{where}: n must be >= 1, got {min(ns)}")
    if any(s < 0 for s in seeds):
        raise InputError(f"{where}: seeds must be >= 0, got {min(seeds)}")
    return [Packing(a, n, r, h, s, minimiser, anneal)
            for a, n, r, h, s in itertools.product(alphas, ns, radii, heights, seeds)]


@dataclass(frozen=True)
class Scan:
    """One scan of a scan sweep: a volume and the options of ``xraypack segment``."""

    volume: str
    options: tuple = ()

    @property
    def name(self) -> str:
        p = Path(self.volume)
        return p.stem if p.is_file() else p.name


def read_scan_spec(path: str | os.PathLike) -> list[Scan]:
    """Read a scan sweep spec: ``scans`` (paths or globs, relative to the spec) and ``[segment]``.

    Every scan is opened (headers only) and the ``[segment]`` options are
    checked before any task starts.

    Parameters
    ----------
    path : path-like
        The TOML sweep spec.

    Returns
    -------
    list of Scan
        One per distinct matched file or folder, in sorted order within each entry.

    Raises
    ------
    InputError
        An unknown key or segment option, an entry matching nothing, a file
        no reader opens, an option every scan would refuse, or two scans of one name.
    """
    import glob

    path = Path(path)
    where = f"sweep spec {path}"
    spec = _load_spec(path, where, SCAN_KEYS, "scan sweep")
    pats = spec["scans"] if isinstance(spec["scans"], list) else [spec["scans"]]
    options = spec.get("segment", {})
    if not isinstance(options, dict):
        raise InputError(f"{where}: 'segment' must be a table of segment options")
    bad = sorted(set(options) - SEGMENT_OPTIONS)
    if bad:
        raise InputError(f"{where}: unknown segment option {bad[0]!r} (known: {', '.join(sorted(SEGMENT_OPTIONS))})")
    _check_segment_options(options, where)
    found: list[str] = []
    for pat in pats:
        if not isinstance(pat, str):
            raise InputError(f"{where}: scans entry {pat!r} is not a path")
        full = pat if Path(pat).is_absolute() else str(path.parent / pat)
        hits = sorted(glob.glob(full))
        if not hits:
            raise InputError(f"{where}: scans entry {pat!r} matches no file or folder")
        found.extend(hits)
    scans = [Scan(f, tuple(sorted(options.items()))) for f in dict.fromkeys(found)]
    _check_readable([s.volume for s in scans], where)
    names = [s.name for s in scans]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise InputError(f"{where}: two scans share the name {dup[0]!r}; their tables would collide")
    return scans


def _check_readable(paths, where: str) -> None:
    """InputError naming the spec and the file for a scan no reader opens (headers only, before any task)."""
    from .readers import open_source

    for f in paths:
        try:
            src = open_source(f, f"volume {f}")
        except InputError as err:
            raise InputError(f"{where}: {err}") from None
        if src.close is not None:
            src.close()


def _check_segment_options(options: dict, where: str) -> None:
    """InputError naming the spec for a [segment] option that every scan would refuse.

    Checked before any task starts; what depends on the scan (``top_cut``
    above the volume) is still checked by each task.
    """
    from .segment.binarise import METHODS
    from .segment.options import ROD_SHAPES, check_options
    from .volume import check_voxel_size

    try:
        if "voxel_size" in options:
            check_voxel_size(options["voxel_size"], name="voxel_size")
        if not isinstance(options.get("flip_z", False), bool):
            raise InputError(f"flip_z: must be true or false, got {options['flip_z']!r}")
        if options.get("threshold", "midpoint") not in METHODS:
            raise InputError(f"threshold: {options['threshold']!r} is not one of {', '.join(METHODS)}")
        denoise = options.get("denoise", "auto")
        if not (denoise == "auto" or isinstance(denoise, bool)
                or isinstance(denoise, (int, float)) and math.isfinite(denoise) and denoise > 0):
            raise InputError(f"denoise: must be 'auto', true, false or a positive sigma, got {denoise!r}")
        center = options.get("container_center")
        if center is not None and (not isinstance(center, list)
                                   or any(isinstance(c, bool) or not isinstance(c, (int, float)) for c in center)):
            raise InputError(f"container_center: expected two numbers (x, y) in mm, got {center!r}")
        shape = options.get("shape", "cylinder")
        if shape not in ROD_SHAPES:
            raise InputError(f"shape: {shape!r} is not one of {', '.join(ROD_SHAPES)}")
        check_options((math.inf, 1, 1), (1.0, 1.0, 1.0), shape=shape,
                      **{k: options.get(k) for k in ("rod_diameter", "rod_length", "top_cut", "container_radius",
                                                     "container_center")})
    except InputError as err:
        raise InputError(f"{where}: [segment] {err}") from None


def run_scan(scan: Scan, out_dir: str | os.PathLike) -> dict:
    """Segment one scan unless its rod table is already on disk; return its summary row.

    Parameters
    ----------
    scan : Scan
        The volume and its segment options.
    out_dir : path-like
        The sweep's output folder; the table goes to ``scans/<name>.csv``.

    Returns
    -------
    dict
        The row of :data:`SCAN_SUMMARY_COLUMNS`: lengths in mm, time in s.
    """
    import time as _time

    from .segment import segment_volume
    from .volume import read_volume

    out_dir = Path(out_dir)
    path = out_dir / "scans" / f"{scan.name}.csv"
    if not path.exists():
        t0 = _time.perf_counter()
        opts = dict(scan.options)
        vol = read_volume(scan.volume, voxel_size=opts.pop("voxel_size", None),
                          flip_z=bool(opts.pop("flip_z", False)))
        if "container_center" in opts:
            opts["container_center"] = tuple(opts["container_center"])
        res = segment_volume(vol, **opts)
        path.parent.mkdir(parents=True, exist_ok=True)
        res.table.with_meta(volume=str(scan.volume), seconds=round(_time.perf_counter() - t0, 3)).write(path)
    t = read_rod_table(path)
    return {
        "scan": str(scan.volume), "n_rods": t.n, "phi": t.packing_fraction(),
        "container_radius": t.container_radius, "container_height": t.container_height,
        "rod_length": float(t.median_length) if t.n else float("nan"),
        "rod_diameter": float(sorted(t.diameters)[t.n // 2]) if t.n else float("nan"),
        "seconds": float(t.meta.get("seconds", "nan")), "path": str(path.relative_to(out_dir)),
    }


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


def run_packing(p: Packing, out_dir: str | os.PathLike, *, threads: int | None = None) -> dict:
    """Jam one packing unless its rod table is already on disk; return its summary row.

    The rod table is written atomically, so a table that exists is complete.
    `threads` are the Numba threads of the jam (one by default; a local
    cluster gives each of its workers an equal share of the cores).

    Parameters
    ----------
    p : Packing
        The arguments of :func:`sim.jam`.
    out_dir : path-like
        The sweep's output folder; the table goes to ``packings/<name>.csv``.
    threads : int, optional
        Numba threads of the jam (default 1).

    Returns
    -------
    dict
        The row of :data:`SUMMARY_COLUMNS` (lengths in the simulation's units, time in s).
    """
    out_dir = Path(out_dir)
    path = out_dir / "packings" / f"{p.name}.csv"
    if not path.exists():
        import sim

        result = sim.jam(p.alpha, p.n, radius=p.radius, height=p.height, seed=p.seed,
                         minimiser=p.minimiser, anneal=p.anneal, threads=max(1, int(threads or 1)))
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


def write_summary(rows: list[dict], path: Path, columns: Sequence[str] = SUMMARY_COLUMNS,
                  failures: dict | None = None) -> Path:
    """Write ``summary.csv`` (one row per task, `columns`) in a fixed order, and ``failures.csv`` beside it.

    Both files are written in full before either is renamed into place
    (:func:`~xraypack.outputs.atomic_files`): a full disk leaves neither, never
    a summary without the failures. Without `failures`, an old
    ``failures.csv`` is removed.

    Parameters
    ----------
    rows : list of dict
        One row per finished task, keyed by `columns`; sorted by their first five.
    path : Path
        The summary file.
    columns : sequence of str, optional
        The columns, in order (floats are written with ``repr``).
    failures : dict, optional
        Task name -> error text of the failed tasks.

    Returns
    -------
    Path
        `path`.

    Raises
    ------
    InputError
        If either file cannot be written (neither is then replaced).
    """
    rows = sorted(rows, key=lambda r: tuple(str(r[c]) if isinstance(r[c], str) else r[c]
                                            for c in columns[:5]))
    paths = [path] + ([path.parent / "failures.csv"] if failures else [])
    with atomic_files(paths, what=["sweep summary", "sweep failures"][:len(paths)]) as tmps:
        with open(tmps[0], "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(columns)
            for r in rows:
                w.writerow([repr(r[c]) if isinstance(r[c], float) else r[c] for c in columns])
        if failures:
            with open(tmps[1], "w", newline="") as fh:
                w = csv.writer(fh)
                w.writerow(("task", "error"))
                w.writerows(sorted(failures.items()))
    if not failures:
        (path.parent / "failures.csv").unlink(missing_ok=True)
    return path


def _check_scheduler(scheduler: str | None) -> None:
    """InputError for a scheduler address that Dask cannot parse (before anything is started)."""
    if scheduler is None:
        return
    try:
        from distributed.comm import parse_address, parse_host_port

        _, loc = parse_address(scheduler)
        if "://" not in scheduler or scheduler.startswith(("tcp://", "tls://")):
            parse_host_port(loc)
    except (ValueError, TypeError) as err:
        raise InputError(f"--scheduler {scheduler!r}: not a scheduler address like tcp://HOST:8786 ({err})") from None


def run_sweep(spec_path: str | os.PathLike, out_dir: str | os.PathLike, *, workers: int = 2,
              scheduler: str | None = None,
              fit: bool = True, progress: Callable[[str], None] | None = None) -> SweepResult:
    """Run every task of a sweep spec on Dask and write ``out_dir/summary.csv``.

    A spec with ``alpha``, ``radius``, ``height``, ``n`` and ``seeds`` jams
    every combination (:func:`read_spec`); a spec with ``scans`` segments every
    scan (:func:`read_scan_spec`).

    Parameters
    ----------
    spec_path : path-like
        The TOML sweep spec.
    out_dir : path-like
        Gets one rod table per task (``packings/*.csv`` or ``scans/*.csv``),
        ``summary.csv``, ``failures.csv`` when a task failed, and for packings
        ``fit/`` (the boundary-layer fits of the summary) where the sweep has
        enough container sizes.
    workers : int
        Local cluster size (ignored with `scheduler`).
    scheduler : str, optional
        Address of an existing Dask scheduler, e.g. ``tcp://10.0.0.5:8786``.
    fit : bool
        Fit the summary of packings at the end.
    progress : callable, optional
        Called with one line of progress text at a time.

    Returns
    -------
    SweepResult
        The summary rows, the failed tasks and their errors, the tasks already
        done, the run time (s), and the paths of the summary and the fits.

    Raises
    ------
    InputError
        A bad spec, output folder, worker count or scheduler address, or
        Dask missing when tasks remain to run.
    """
    t0 = time.perf_counter()
    say = progress or (lambda s: None)
    scans = is_scan_spec(spec_path)
    if scans:
        tasks, folder, func, columns, what = read_scan_spec(spec_path), "scans", run_scan, SCAN_SUMMARY_COLUMNS, "scans"
    else:
        tasks, folder, func, columns, what = read_spec(spec_path), "packings", run_packing, SUMMARY_COLUMNS, "packings"
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise InputError(f"output folder {out_dir}: exists and is not a folder")
    done = [t for t in tasks if (out_dir / folder / f"{t.name}.csv").exists()]
    todo = [t for t in tasks if t not in done]
    if todo:
        require_dask("a sweep")  # before anything is written
        if scheduler is None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
            raise InputError(f"--workers must be >= 1, got {workers}")
        _check_scheduler(scheduler)
    failures: dict[str, str] = {}
    # Start or reach the cluster before the output folder is made: a scheduler that
    # cannot be reached leaves nothing behind.
    with (Executor(workers, scheduler, what="--scheduler" if scheduler else "--workers", serial_one=False) if todo
          else contextlib.nullcontext()) as ex:
        out_dir.mkdir(parents=True, exist_ok=True)
        rows = []
        for t in done:  # reads the finished tables only
            try:
                rows.append(func(t, out_dir))
            except InputError as err:  # a table cut short by a kill or a full disk, or edited by hand
                raise InputError(f"{err}; delete it to run that {what[:-1]} again") from None
        say(f"sweep: {len(tasks)} {what}, {len(done)} already complete, {len(todo)} to run")
        if todo:
            # Loopback only; one Dask thread per worker (a packing's Numba threads: run_packing).
            share = {} if scans or scheduler else {"threads": max(1, (os.cpu_count() or 1) // workers)}
            calls = [(t, str(out_dir)) for t in todo]
            keys = [f"xraypack-{t.name}" for t in todo]
            for k, (i, outcome) in enumerate(ex.as_completed(func, calls, kwargs=share, keys=keys), start=1):
                t = todo[i]
                try:
                    rows.append(outcome.result())
                    status = "done"
                except Exception as err:  # a failed task must not lose the others
                    failures[t.name] = "".join(traceback.format_exception_only(type(err), err)).strip()
                    status = f"FAILED ({failures[t.name].splitlines()[-1]})"
                say(f"sweep: [{k}/{len(todo)}] {t.name}: {status}")
    summary = write_summary(rows, out_dir / "summary.csv", columns, failures)
    result = SweepResult(rows=rows, failures=failures, skipped=len(done),
                         seconds=time.perf_counter() - t0, summary_path=summary)
    if fit and rows and not scans:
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
