"""Shared functions of the simulator benchmarks (tables, output folder, literature)."""

from __future__ import annotations

import csv
import os
import platform
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
OUT = ROOT / "benchmarks" / "out"
OUT.mkdir(parents=True, exist_ok=True)

#: Bulk phi_J of spherocylinders, docs/literature.md and the bulk targets.
LITERATURE = {
    1.0: "0.639 +- 0.001 (O'Hern 2003, recalled); target 0.639 +- 0.006",
    1.25: "",
    1.5: "max 0.695 near alpha 1.4 (Williams & Philipse 2003, recalled); 0.721 at alpha 1.45 (Imaz Gonzalez 2023)",
    2.0: "",
    4.0: "",
    8.0: "target 0.50 +- 0.04",
    16.0: "phi (alpha - 1) ~ 4.9-5.4 (random contact equation)",
    32.0: "phi (alpha - 1) ~ 4.9-5.4; target in [4.3, 5.5]",
}


def machine() -> str:
    return (f"{platform.node()}: {os.cpu_count()} cores (shared), Python {platform.python_version()}, "
            f"{time.strftime('%Y-%m-%d %H:%M')}")


def table(rows, header) -> str:
    """A Markdown table of `rows` (lists) under `header`."""
    def fmt(v):
        if isinstance(v, float):
            return f"{v:.6g}"
        return str(v)
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(fmt(v) for v in r) + " |" for r in rows]
    return "\n".join(lines)


def box_for(n: int, alpha: float) -> float:
    """A box side for n rods (the rods grow to fill it; any size works)."""
    return 10.0


def load_runs(path: Path) -> list[dict]:
    """The runs recorded in the CSV file `path` (none if it does not exist)."""
    if not path.exists():
        return []
    with path.open() as f:
        return list(csv.DictReader(f))


def append_run(path: Path, fields: list[str], row: dict) -> None:
    """Append one run to the CSV file `path` (with a header when new; a file with
    fewer columns is first rewritten with `fields`, its old rows left blank there)."""
    new = not path.exists()
    if not new:
        with path.open() as f:
            head = next(csv.reader(f), [])
        if head != fields and set(head) <= set(fields):
            from results_csv import widen

            widen(path, fields)
    with path.open("a", newline="") as f:
        w = csv.DictWriter(f, fieldnames=fields)
        if new:
            w.writeheader()
        w.writerow(row)


def plot_paired(pairs, path, labels, styles=(("o", "C0"), ("s", "C3"))) -> None:
    """phi_J (alpha - 1) of paired runs ``{alpha: (first, second)}`` against alpha, beside the alpha = 32 target."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 3.6))
    for a, runs in pairs.items():
        for k, (phi, label, (marker, colour)) in enumerate(zip(runs, labels, styles)):
            x = [a * (0.96 if k == 0 else 1.04)] * len(phi)
            ax.plot(x, [p * (a - 1) for p in phi], marker, color=colour, label=label if a == min(pairs) else None)
    ax.axhspan(4.3, 5.5, color="0.9", label="target at alpha 32")
    ax.set_xscale("log")
    ax.set_xlabel("alpha")
    ax.set_ylabel("phi_J (alpha - 1)")
    ax.legend(frameon=False)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def fits(runs) -> str:
    """How many recorded runs' fits held, with their median delta: ``'2/3 (delta 2.15)'``."""
    import numpy as np

    ok = [float(r["delta"]) for r in runs if r["fit_status"].startswith("ok")]
    return f"{len(ok)}/{len(runs)}" + (f" (delta {np.median(ok):.2f})" if ok else "")


def mean(runs, key) -> float:
    """Mean of the field `key` over recorded runs (CSV rows)."""
    return sum(float(r[key]) for r in runs) / len(runs)
