"""Benchmark figures as data: one CSV file per area in ``benchmarks/results/``.

Every benchmark script appends the rows of the table it prints to
``benchmarks/results/<area>.csv`` through :func:`record`. The columns are

    date, commit, machine, scene, options, <the area's figures...>, load, notes

- ``date``: ISO 8601, UTC (``2026-12-17T06:30Z``; rows converted from older
  records may carry the day only);
- ``commit``: ``git rev-parse --short HEAD``, with ``+dirty`` when the working
  tree has changes to tracked files (``git status --porcelain --untracked-files=no``);
- ``machine``: CPU model and core count (``AMD EPYC, 2 cores``);
- ``scene``: what was measured; ``options``: the script's command-line options
  (or the options that matter for the row);
- the area's figures, in the order the script declares them;
- ``load``: the 1-minute load average when the row was written (wall times on a
  shared machine depend on it); ``notes``: free text, usually empty.

A file is created with its header when new. A row whose columns differ from
the header of an existing file is refused (:class:`ColumnsMismatch`), so that
a file never mixes two layouts; ``record(..., extend=True)`` instead rewrites a
file whose columns are a subset of the new ones (old rows left blank there).
Set ``XRAYPACK_RESULTS_DIR`` to write somewhere else (e.g. for a trial run).

The runs files of the simulator benchmarks (``phi_alpha_runs_v*.csv``,
``anneal_runs.csv``, ``verdicts_runs.csv``: one row per packing, read back by
the scripts) are kept by ``bench_sim_common.append_run``, not here.

    python benchmarks/results_csv.py          # prints this machine, commit and date
"""

from __future__ import annotations

import csv
import math
import os
import platform
import shlex
import subprocess
import sys
import time
from pathlib import Path
from typing import Iterable, Mapping, Sequence

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"

BASE = ["date", "commit", "machine", "scene", "options"]
TAIL = ["load", "notes"]


class ColumnsMismatch(ValueError):
    """A row's columns differ from the header of the area's existing file."""


def results_dir() -> Path:
    """Where the area files are: ``benchmarks/results`` or ``$XRAYPACK_RESULTS_DIR``."""
    return Path(os.environ.get("XRAYPACK_RESULTS_DIR") or RESULTS)


def area_path(area: str) -> Path:
    return results_dir() / f"{area}.csv"


def now() -> str:
    """The current UTC time, ISO 8601 to the minute."""
    return time.strftime("%Y-%m-%dT%H:%MZ", time.gmtime())


def commit() -> str:
    """The short hash of HEAD, with ``+dirty`` when the tree has changes (``unknown`` outside git)."""
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True,
                              text=True, check=True, timeout=30).stdout.strip()
        status = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=ROOT,
                                capture_output=True, text=True, check=True, timeout=60).stdout
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return head + ("+dirty" if status.strip() else "")


def cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.lower().startswith("model name"):
                    return " ".join(line.split(":", 1)[1].split())
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown CPU"


def machine() -> str:
    """CPU model and core count, e.g. ``AMD EPYC, 2 cores``."""
    return f"{cpu_model()}, {os.cpu_count()} cores"


def load() -> str:
    try:
        return f"{os.getloadavg()[0]:.1f}"
    except OSError:
        return ""


def cli_options(argv: Sequence[str] | None = None) -> str:
    """The script's command-line options as one string (``sys.argv[1:]``)."""
    return shlex.join(sys.argv[1:] if argv is None else argv)


def columns(figures: Sequence[str]) -> list[str]:
    """The header of an area whose figures are `figures`."""
    dup = [c for c in figures if c in BASE or c in TAIL]
    if dup:
        raise ValueError(f"figure names {dup} are reserved columns")
    return [*BASE, *figures, *TAIL]


def _text(v) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return "nan" if math.isnan(v) else format(v, ".7g")
    if hasattr(v, "item") and not isinstance(v, (str, bytes)):  # numpy scalars
        return _text(v.item())
    return str(v)


def read_header(path: Path) -> list[str]:
    with path.open(newline="") as f:
        return next(csv.reader(f), [])


def widen(path: Path, cols: Sequence[str]) -> None:
    """Rewrite the CSV file `path` with the columns `cols` (a superset of its own), old rows blank in the new ones."""
    old = load_rows(path)
    tmp = path.with_suffix(".tmp")
    with tmp.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(cols), restval="")
        w.writeheader()
        w.writerows(old)
    tmp.replace(path)


def load_rows(area_or_path) -> list[dict]:
    """The rows of an area file (an area name or a path), as dicts of strings; none if it does not exist."""
    path = Path(area_or_path) if str(area_or_path).endswith(".csv") else area_path(str(area_or_path))
    if not path.exists():
        return []
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def record(area: str, figures: Sequence[str], rows: Iterable[Mapping], *, scene: str | None = None,
           options: str | None = None, extend: bool = False, quiet: bool = False) -> Path:
    """Append `rows` to ``results/<area>.csv`` with the columns ``BASE + figures + TAIL``.

    Each row maps column names to values; ``scene`` and ``options`` default to
    the arguments of the same names (``options`` to the script's command line),
    ``date``, ``commit``, ``machine`` and ``load`` to this run's. A key that is
    not a column is an error (a misspelt figure would be lost); a figure left
    out is written blank.
    """
    rows = list(rows)
    path = area_path(area)
    cols = columns(figures)
    if path.exists():
        head = read_header(path)
        if head != cols:
            if extend and set(head) <= set(cols):
                widen(path, cols)
            else:
                missing = [c for c in head if c not in cols]
                extra = [c for c in cols if c not in head]
                raise ColumnsMismatch(
                    f"{path} has the columns {head};\nthis row has {cols}"
                    + (f";\nnot in the row: {missing}" if missing else "")
                    + (f";\nnew in the row: {extra}" if extra else "")
                    + ("" if missing or extra else " (same names, another order)")
                    + ".\nRefusing to mix two layouts in one file: move the old file aside, or rewrite it "
                    "with record(..., extend=True) when the new columns only add to the old ones.")
    if not rows:
        return path
    defaults = {"date": now(), "commit": commit(), "machine": machine(), "load": load(),
                "scene": scene if scene is not None else "",
                "options": options if options is not None else cli_options(), "notes": ""}
    out = []
    for r in rows:
        unknown = [k for k in r if k not in cols]
        if unknown:
            raise ColumnsMismatch(f"{area}: {unknown} are not columns of {path.name} ({cols})")
        full = {c: _text(r[c]) if c in r else defaults.get(c, "") for c in cols}
        out.append(full)
    path.parent.mkdir(parents=True, exist_ok=True)
    new = not path.exists()
    with path.open("a", newline="") as f:
        w = csv.DictWriter(f, fieldnames=cols)
        if new:
            w.writeheader()
        w.writerows(out)
    if not quiet:
        print(f"results: {len(out)} row(s) appended to {path}", file=sys.stderr)
    return path


if __name__ == "__main__":
    print(f"date {now()}\ncommit {commit()}\nmachine {machine()}\nload {load()}\nresults {results_dir()}")
