"""Regenerate the summary tables of ``benchmarks/README.md`` from ``benchmarks/results/*.csv``.

    python benchmarks/summarise.py            # rewrite the README between the summary markers
    python benchmarks/summarise.py --check    # exit 1 if the README is not up to date
    python benchmarks/summarise.py --print    # print the summary instead

Everything between ``<!-- summary:begin -->`` and ``<!-- summary:end -->`` is
generated; the rest of the README is written by hand. Each area file
(``results_csv.py``: ``date, commit, machine, scene, options, <figures>, load,
notes``) gives one or two tables: for every combination of the area's key
columns (the scene, its options, the machine and the parameters), the latest
row (by ``date``, then file order). Where a key has several rows, timing
columns show the latest value and, in brackets, the range over all of them.
An area file without a layout here (a new benchmark) gets a generic table of
its latest rows. The runs files of the simulator (``*_runs*.csv``: one row per
packing) are not summarised here; their scripts print their tables.
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
README = HERE / "README.md"
BEGIN, END = "<!-- summary:begin -->", "<!-- summary:end -->"
sys.path.insert(0, str(HERE))

from results_csv import BASE, results_dir  # noqa: E402


def short_machine(m: str) -> str:
    return m.split(" (")[0]


def num(v):
    try:
        return float(v)
    except (TypeError, ValueError):
        return None


def fmt(v: str, f: str | None) -> str:
    if v is None or v == "":
        return "-"
    x = num(v)
    if f is None or x is None:
        return v
    if math.isnan(x):
        return "-"
    if math.isinf(x):
        return "inf"
    if f == "~":  # a time: whole seconds above 100, one decimal above 10, else 3 digits
        return f"{x:.0f}" if abs(x) >= 100 else f"{x:.1f}" if abs(x) >= 10 else f"{x:.3g}"
    return format(x, f)


MAX_CELL = 90  # longer text (scenes, options, notes) is cut in the tables; the CSV has it whole


class Col:
    """A column of a summary table: a CSV column, its header and number format; `spread` adds the range."""

    def __init__(self, name, header=None, f=None, spread=False):
        self.name, self.header, self.f, self.spread = name, header or name, f, spread


C = Col


def norm(v: str) -> str:
    """A key value: numbers compared as numbers ("16" = "16.0")."""
    x = num(v)
    return v if x is None else repr(x)


def latest(rows, key):
    """The latest row of every key (by date, then file order), in the order of first appearance, with all rows."""
    order, groups = [], {}
    for i, r in enumerate(rows):
        k = tuple(norm(r.get(c, "")) for c in key)
        if k not in groups:
            order.append(k)
            groups[k] = []
        groups[k].append((r.get("date", ""), i, r))
    out = []
    for k in order:
        g = sorted(groups[k], key=lambda t: (t[0], t[1]))
        out.append((g[-1][2], [t[2] for t in g]))
    return out


def cell(col: Col, row, group) -> str:
    text = fmt(row.get(col.name, ""), col.f)
    if col.spread and len(group) > 1:
        vals = [row2.get(col.name, "") for row2 in group if row2.get(col.name, "") != ""]
        xs = [num(v) for v in vals]
        if len(vals) > 1 and all(x is not None for x in xs) and min(xs) != max(xs):
            text += f" ({fmt(str(min(xs)), col.f)}-{fmt(str(max(xs)), col.f)}, {len(vals)} runs)"
    if len(text) > MAX_CELL:
        text = text[:MAX_CELL - 3].rstrip() + "..."
    return text.replace("|", "/")


def md_table(cols, pairs) -> str:
    lines = ["| " + " | ".join(c.header for c in cols) + " |", "|" + " --- |" * len(cols)]
    for row, group in pairs:
        lines.append("| " + " | ".join(cell(c, row, group) for c in cols) + " |")
    return "\n".join(lines)


def pivot(rows, index, column, value, f, index_headers, column_header) -> str:
    """One row per `index` tuple, one column per value of `column` (latest rows only)."""
    pairs = latest(rows, [*index, column])
    cols = []
    for r, _ in pairs:
        if r[column] not in cols:
            cols.append(r[column])
    cols.sort(key=lambda v: (num(v) is None, num(v) if num(v) is not None else v))
    table = {}
    order = []
    for r, _ in pairs:
        k = tuple(r[c] for c in index)
        if k not in table:
            table[k] = {}
            order.append(k)
        table[k][r[column]] = fmt(r.get(value, ""), f)
    head = [*index_headers, *(f"{column_header} {c}" for c in cols)]
    lines = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    for k in order:
        lines.append("| " + " | ".join([*k, *(table[k].get(c, "-") for c in cols)]) + " |")
    return "\n".join(lines)


WHEN = [C("day", "date"), C("machine_short", "machine")]


def when_of(r):
    r = dict(r)
    r["day"] = r.get("date", "")[:10]
    r["machine_short"] = short_machine(r.get("machine", ""))
    return r


def simple(key, cols, where=None):
    def make(rows):
        sel = [when_of(r) for r in rows if where is None or where(r)]
        return md_table(cols + WHEN, latest(sel, key))
    return make


def analyse_summary(rows):
    acc = [r for r in rows if r.get("max_abs_error")]
    whole = [when_of(r) for r in rows if not r.get("max_abs_error")]
    out = ["max |phi - phi_ref| in a bin (L/10 unless the case says; the default n_eta is 16):", "",
           pivot(acc, ["scene", "shape", "rods", "max_phi"], "n_eta", "max_abs_error", ".1e",
                 ["case", "shape", "rods", "max phi"], "n_eta"),
           "", "Run time of one whole profile per rod (us):", "",
           pivot(acc, ["scene", "shape"], "n_eta", "us_per_rod", ".0f", ["case", "shape"], "n_eta")]
    if whole:
        out += ["", md_table([C("scene"), C("shape"), C("rods"), C("seconds", spread=True), C("notes")] + WHEN,
                             latest(whole, ["scene", "shape", "rods", "machine"]))]
    return "\n".join(out)


def synth_accuracy_summary(rows):
    vol = [r for r in rows if r.get("test") == "rod_volume"]
    vox = [r for r in rows if r.get("test") == "voxel_fraction"]
    out = []
    if vol:
        out += ["A rod's rendered volume: max |error| relative to the exact volume (40 orientations):", "",
                pivot(vol, ["shape", "vox_per_D"], "subvoxels", "max_abs_error", ".1e",
                      ["shape", "voxels per D"], "sub-voxels")]
    if vox:
        out += ["", "The fraction of a surface voxel: max |error| (rms) against 40^3 points:", "",
                md_table([C("shape"), C("vox_per_D", "voxels per D"), C("subvoxels", "sub-voxels"),
                          C("max_abs_error", "max error", ".4f"), C("rms_error", "rms", ".4f")] + WHEN,
                         latest([when_of(r) for r in vox], ["shape", "vox_per_D", "subvoxels", "machine"]))]
    return "\n".join(out)


def phi_accuracy_summary(rows):
    """Per scene, the range of each figure over its noise draws (the latest row of each draw, latest machine)."""
    out = ["Each figure is the range over the scene's noise draws (`noise_seed`; rows without one are draw 1); "
           "phi_z, phi_r: the largest bin error of any draw; wall, floor: the largest |error| (voxels).", "",
           "| scene | draws | found | dphi_inf | nominal | grey | phi_z | phi_r | D % | blur (rods) | wall | floor "
           "| s | date | machine |", "|" + " --- |" * 15]
    for scene in dict.fromkeys(r["scene"] for r in rows):
        mine = [r for r in rows if r["scene"] == scene]
        machine = max(mine, key=lambda r: r.get("date", ""))["machine"]
        draws = [r for r, _ in latest([{**r, "noise_seed": r.get("noise_seed") or "1"} for r in mine
                                       if r["machine"] == machine], ["noise_seed"])]

        def rng(col, f, how="span"):
            xs = [num(r.get(col)) for r in draws]
            xs = [x for x in xs if x is not None and not math.isnan(x)]
            if not xs:
                return "-"
            if how == "max":
                return fmt(str(max(xs)), f)
            if how == "absmax":
                return fmt(str(max(abs(x) for x in xs)), f)
            lo, hi = fmt(str(min(xs)), f), fmt(str(max(xs)), f)
            return lo if lo == hi else f"{lo} to {hi}"

        last = max(draws, key=lambda r: r.get("date", ""))
        out.append("| " + " | ".join([
            scene, str(len(draws)), f"{rng('found', '.0f')} of {_g(last, 'rods')}", rng("dphi_inf", "+.4f"),
            rng("dphi_inf_nominal", "+.4f"), rng("dphi_inf_grey", "+.4f"), rng("phi_z_max", ".3f", "max"),
            rng("phi_r_max", ".3f", "max"), rng("diam_med_pct", "+.2f"), rng("blur_rods", ".2f"),
            rng("wall_vox", ".2f", "absmax"), rng("floor_vox", ".2f", "absmax"), rng("seconds", ".0f", "max"),
            last.get("date", "")[:10], short_machine(machine)]) + " |")
    return "\n".join(out)


SPECS = {
    "segment": ("Segmentation (`bench_segment.py`)", simple(
        ["scene", "options", "vox_per_D", "machine"],
        [C("scene", "case"), C("shape"), C("vox_per_D", "vox/D", ".1f"), C("blur"), C("cnr"), C("rods"),
         C("recall", None, ".3f"), C("precision", None, ".3f"), C("centre_med_vox", "centre med (vox)", ".3f"),
         C("centre_p95_vox", "centre p95", ".2f"), C("axis_med_deg", "axis med (deg)", ".3f"),
         C("length_med_pct", "length med %", ".2f"), C("diam_bias_pct", "diam. bias %", "+.1f"),
         C("seconds", "s", ".2f", spread=True), C("cpu_s", "CPU s", ".1f", spread=True),
         C("peak_GiB", "peak GiB", ".2f"), C("options")])),
    "segment_real_rods": ("Segmentation of spread and bent rods, and at low resolution (`bench_segment_real_rods.py`)",
                          simple(["scene", "vox_per_D", "options", "machine"],
                                 [C("scene"), C("vox_per_D", "vox/D", ".0f"), C("rods"), C("bent"), C("found"),
                                  C("recall", None, ".3f"), C("precision", None, ".3f"),
                                  C("centre_med_vox", "centre med (vox)", ".3f"),
                                  C("axis_med_deg", "axis med (deg)", ".3f"), C("axis_p95_deg", "axis p95", ".2f"),
                                  C("length_med_pct", "length med %", ".2f"), C("diam_med_pct", "diam. med %", ".2f"),
                                  C("dphi_inf", "dphi_inf", "+.4f"), C("dphi_inf_rods", "dphi_inf (true container)", "+.4f"),
                                  C("length_bias_bent_pct", "length bias of the bent %", "+.2f"),
                                  C("bent_found", "found bent"), C("straight_bent", "straight found bent"),
                                  C("bend_err_med_vox", "sagitta err. med (vox)", ".3f"),
                                  C("bend_err_p95_vox", "sagitta err. p95", ".2f"),
                                  C("seconds", "s", ".1f", spread=True), C("notes")])),
    "chunked": ("Chunked segmentation (`bench_segment_chunked.py`)", simple(
        ["scene", "method", "options", "machine"],
        [C("scene"), C("method"), C("shape"), C("mvoxels", "Mvox", ".1f"), C("seconds", "s", ".1f", spread=True),
         C("traced_MiB", "traced MiB", ".0f"), C("peak_rss_MiB", "peak RSS MiB", ".0f"), C("rods"),
         C("slabs"), C("same_rods", "same rods"), C("max_center_diff_vox", "max centre diff (vox)")])),
    "analyse": ("Analyser: rod volume in a region (`bench_analyse_accuracy.py`)", analyse_summary),
    "phi_accuracy": ("phi from a scan against the truth (`bench_phi_accuracy.py`)", phi_accuracy_summary),
    "phi_bound": ("What the voxels allow: the Cramer-Rao bound of the contrast and phi_inf (`bench_phi_bound.py`)",
                  simple(
        ["scene", "machine"],
        [C("vox_per_D", "vox/D", ".0f"), C("blur"), C("cnr"), C("sd_contrast_pct", "sd contrast %", ".3f"),
         C("sd_diameter_pct", "sd D %", ".3f"), C("sd_sigma_vox", "sd width (vox)", ".4f"),
         C("sd_phi_inf", "sd phi_inf", ".4f"), C("sd_contrast_sigma_known_pct", "sd contrast, width known %", ".3f")])),
    "synth_accuracy": ("Synthetic volumes: accuracy (`bench_synth.py`)", synth_accuracy_summary),
    "synth_speed": ("Synthetic volumes: `render_ct` time and memory (`bench_synth.py`)", simple(
        ["scene", "options", "rods", "voxel_mm", "machine"],
        [C("rods"), C("voxel_mm", "voxel mm"), C("volume_shape", "shape"), C("mvoxels", "Mvox", ".1f"),
         C("subvoxels", "sub-voxels"), C("wall_s", "wall s", ".1f", spread=True), C("cpu_s", "CPU s", ".1f"),
         C("cpu_ms_per_rod", "CPU ms/rod", ".2f"), C("peak_MB", "peak MB", ".0f"), C("output_MB", "output MB", ".0f"),
         C("peak_over_output", "peak/output", ".2f"), C("notes")])),
    "render": ("3D rendering (`bench_render.py`)", simple(
        ["rods", "shape", "points_around", "msaa", "one_actor_per_rod", "options", "machine"],
        [C("rods"), C("shape"), C("points_around", "points around"), C("msaa", "MSAA"),
         C("one_actor_per_rod", "actor per rod"), C("cells"), C("mesh_s", "mesh s", ".3f"),
         C("build_s", "build s", ".3f", spread=True), C("first_frame_s", "first frame s", ".2f", spread=True),
         C("next_frame_s", "next frame s", ".2f"), C("peak_MB", "peak MB", ".0f")])),
    "sim_targets": ("Simulator: the bulk targets (`bench_sim_phi_alpha.py`)", simple(
        ["target", "protocol", "scene", "options"],
        [C("target"), C("protocol"), C("measured"), C("met")])),
    "sim_phi_alpha": ("Simulator: bulk phi_J against alpha, periodic box (`bench_sim_phi_alpha.py`)", simple(
        ["protocol", "alpha", "n", "scene", "options"],
        [C("protocol"), C("alpha"), C("n", "N"), C("seeds"), C("phi_j", "phi_J", ".4f"), C("stderr", "+-", ".4f"),
         C("phi_j_alpha_minus_1", "phi_J (alpha-1)", ".3f"), C("z", None, ".2f"), C("fits_ok", "fits ok"),
         C("median_delta", "delta", ".2f"), C("s_per_run", "s/run", ".0f")])),
    "sim_anneal": ("Simulator: annealed against quenched, the same starts (`bench_sim_anneal.py`)", simple(
        ["alpha", "n", "anneal", "scene", "options"],
        [C("alpha"), C("n", "N"), C("seeds"), C("phi_j_quench", "phi_J quench", ".4f"),
         C("phi_j_anneal", "phi_J annealed", ".4f"), C("gain_pct", "gain %", "+.2f"), C("gain_err_pct", "+-", ".2f"),
         C("order_S", "S", ".3f"), C("z_quench", "z q", ".2f"), C("z_anneal", "z a", ".2f"),
         C("rigid_core_pct", "rigid core %", ".0f"), C("s_per_run_quench", "s/run q", ".0f"),
         C("s_per_run_anneal", "s/run a", ".0f")])),
    "sim_verdicts": ("Simulator: quick against strict verdicts (`bench_sim_verdicts.py`)", simple(
        ["alpha", "n", "scene", "options"],
        [C("alpha"), C("n", "N"), C("seeds"), C("phi_j_quick", "phi_J quick", ".4f"),
         C("phi_j_strict", "phi_J strict", ".4f"), C("diff_pct", "strict - quick %", "+.2f"),
         C("diff_err_pct", "+-", ".2f"), C("fits_quick", "fits q"), C("fits_strict", "fits s"),
         C("undecided_strict", "undecided", ".1f"), C("s_per_run_quick", "s/run q", ".0f"),
         C("s_per_run_strict", "s/run s", ".0f")])),
    "sim_scenes": ("Simulator: single scenes (`bench_sim_paper.py`; exact checks; the reference scene)", simple(
        ["scene", "options", "machine", "n", "alpha", "seed", "verdicts", "anneal", "threads", "container"],
        [C("scene"), C("options"), C("n", "N"), C("verdicts"), C("anneal"), C("threads"),
         C("phi_j", "phi_J", ".6f"), C("phi_j_reference", "reference"), C("fit_status", "fit"),
         C("delta", None, ".2f"), C("z", None, ".2f"), C("rigid_core_pct", "rigid core %", ".1f"),
         C("seconds", "s", "~", spread=True), C("notes")])),
    "sim_stiff": ("Simulator: near spheres, narrow and tall cylinders (`bench_sim_stiff.py`)", simple(
        ["scene", "alpha", "n", "radius", "height", "minimiser", "options"],
        [C("scene"), C("alpha"), C("n", "N"), C("radius", "R"), C("height", "H"), C("minimiser"),
         C("phi_j", "phi_J", ".4f"), C("fit_status", "fit"), C("z", None, ".2f"),
         C("rigid_core_pct", "rigid core %", ".0f"), C("z_core", "z core", ".2f"),
         C("force_balance", "force balance", ".3g"), C("jam_status", "jam status"), C("seconds", "s", ".0f")])),
    "sim_containers": ("Simulator: containers, phi against L/R + L/H (`bench_sim_containers.py`)", simple(
        ["scene", "alpha", "n", "anneal", "options"],
        [C("scene"), C("alpha"), C("anneal"), C("n", "N"), C("L_over_R_plus_L_over_H", "L/R + L/H", ".3f"),
         C("phi", None, ".4f"), C("phi_inf", "phi_inf", ".3f"), C("phi_inf_err", "+-", ".3f"),
         C("C", None, "+.3f"), C("C_err", "+-", ".3f"), C("seconds", "s", ".0f")])),
    "sim_layers": ("Simulator: boundary layers against the bin (`bench_sim_layers.py`)", simple(
        ["scene", "alpha", "anneal", "bin", "options"],
        [C("alpha"), C("anneal"), C("bin"), C("packings"), C("fits"), C("delta_L_over_L", "delta_L/L", ".3f"),
         C("delta_L_over_d", "delta_L/d", ".2f"), C("dphi_over_phi_inf", "dphi/phi_inf", "+.3f"),
         C("C", None, "+.3f"), C("C_excess", None, "+.3f")])),
    "sim_creep": ("Simulator: creep of a quick 'jammed' state (`bench_sim_creep.py`)", simple(
        ["scene", "alpha", "n", "seed", "compression", "phi", "options"],
        [C("scene"), C("phi_j_quick", "phi_J quick", ".6f"), C("compression"), C("phi", None, ".6f"),
         C("iterations"), C("e_per_n", "E/N", ".2e"), C("status"), C("seconds", "s", ".0f"), C("notes")],
        where=lambda r: r.get("status") != "max_iter")),
    "sim_cost": ("Simulator: error against run time (`bench_sim_cost.py`)", simple(
        ["part", "scene", "minimiser", "phi_tol", "growth", "n", "alpha", "threads", "options", "machine"],
        [C("part"), C("scene"), C("minimiser"), C("phi_tol"), C("growth"), C("threads"), C("phi_j", "phi_J", ".6f"),
         C("error", None, ".1e"), C("delta", None, ".3f"), C("seconds", "s", ".1f", spread=True),
         C("force_evaluations", "force evaluations", ".0f"), C("ms_per_evaluation", "ms/evaluation"),
         C("us_per_rod", "us/rod"), C("ms_per_rebuild", "ms/rebuild")])),
    "opencv": ("OpenCV against the code's own operations (`bench_opencv.py`)", simple(
        ["scene", "options", "operation", "library", "machine"],
        [C("operation"), C("library"), C("seconds", "s", ".4f", spread=True), C("max_abs_error", "max abs error")])),
    "fibres": ("Fibres longer than the view (`bench_fibres.py`)", simple(
        ["scene", "denoise", "cnr", "machine"],
        [C("scene"), C("denoise"), C("cnr"), C("fibres"), C("objects"), C("matched"),
         C("median_aspect", "median aspect"), C("median_length_by_material", "median length by material (vox)"),
         C("seconds", "s", "~", spread=True), C("notes")])),
}
ORDER = ["segment", "segment_real_rods", "chunked", "analyse", "synth_accuracy", "synth_speed", "render", "opencv", "sim_targets",
         "sim_phi_alpha", "sim_anneal", "sim_verdicts", "sim_scenes", "sim_stiff", "sim_containers", "sim_layers", "sim_creep",
         "sim_cost"]


def pick(rows, **eq):
    """The latest row (by date, then file order) whose columns equal `eq` (numbers compared as numbers)."""
    sel = [(r.get("date", ""), i, r) for i, r in enumerate(rows)
           if all(norm(r.get(k, "")) == norm(str(v)) for k, v in eq.items())]
    return max(sel, key=lambda t: (t[0], t[1]))[2] if sel else None


def span(rows, col, f, **eq):
    """The range of `col` over the rows matching `eq`: ``a-b`` (or one value)."""
    xs = [num(r.get(col)) for r in rows if all(norm(r.get(k, "")) == norm(str(v)) for k, v in eq.items())]
    xs = [x for x in xs if x is not None]
    if not xs:
        return "-"
    lo, hi = fmt(str(min(xs)), f), fmt(str(max(xs)), f)
    return lo if lo == hi else f"{lo}-{hi}"


def _g(r, col, f=None):
    return fmt(r.get(col, "") if r else "", f)


def head_segment(rows):
    sp, lg, j8 = pick(rows, scene="speed_172", recall=1), pick(rows, scene="large_container", recall=1), \
        pick(rows, scene="jammed_ds2")
    return (f"speed case ({_g(sp, 'shape')}, {_g(sp, 'rods')} rods, 16 voxels/D, blur 1.5, CNR 4): recall "
            f"{_g(sp, 'recall', '.3f')}, precision {_g(sp, 'precision', '.3f')}, centre error "
            f"{_g(sp, 'centre_med_vox', '.2f')} voxel, {span(rows, 'seconds', '.2f', scene='speed_172', options=sp['options'] if sp else '')} s "
            f"({span(rows, 'cpu_s', '.1f', scene='speed_172')} s CPU); large container ({_g(lg, 'shape')}, "
            f"{_g(lg, 'rods')} rods): recall {_g(lg, 'recall', '.3f')} in "
            f"{span(rows, 'seconds', '.0f', scene='large_container', options=lg['options'] if lg else '')} s, "
            f"peak {_g(lg, 'peak_GiB', '.1f')} GiB; jammed at 8 voxels/D: recall {_g(j8, 'recall', '.3f')}, "
            f"precision {_g(j8, 'precision', '.3f')}")


def head_chunked(rows):
    sizes = sorted({num(r["mvoxels"]) for r in rows if num(r.get("mvoxels"))})
    if not sizes:
        return "-"
    big = sizes[-1]
    a = pick(rows, mvoxels=big, method="in-memory")
    b = pick(rows, mvoxels=big, method="chunked")
    ratios = []
    for m in sizes:
        x, y = pick(rows, mvoxels=m, method="in-memory"), pick(rows, mvoxels=m, method="chunked")
        if x and y and num(x["seconds"]) and num(y["seconds"]):
            ratios.append(num(y["seconds"]) / num(x["seconds"]))
    return (f"at {big:g} M voxels peak RSS {_g(b, 'peak_rss_MiB', '.0f')} MiB chunked against "
            f"{_g(a, 'peak_rss_MiB', '.0f')} MiB in memory, the same rods (centres within "
            f"{_g(b, 'max_center_diff_vox')} voxel); {min(ratios):.1f}-{max(ratios):.1f}x the in-memory time")


def head_analyse(rows):
    d = [r for r in rows if r.get("max_abs_error") and norm(r.get("n_eta", "")) == norm("16")]
    worst = max((num(r["max_abs_error"]) for r in d), default=None)
    return (f"max error of phi in a bin at the default n_eta = 16: {fmt(str(worst), '.1e')} (target 1e-3), "
            f"{span(d, 'us_per_rod', '.0f')} us per rod and profile; whole analyse() of 2000 / 10000 cylinders "
            f"{_g(pick(rows, shape='cylinder', rods=2000, n_eta=16, max_abs_error=''), 'seconds')} / "
            f"{_g(pick(rows, shape='cylinder', rods=10000, n_eta=16, max_abs_error=''), 'seconds')} s")


def head_synth(rows_acc, rows_speed):
    c = pick(rows_acc, test="rod_volume", shape="cylinder", vox_per_D=6, subvoxels=4)
    s = pick(rows_acc, test="rod_volume", shape="spherocylinder", vox_per_D=6, subvoxels=4)
    big = pick(rows_speed, voxel_mm=0.2)
    return (f"a rod's volume within {_g(c, 'max_abs_error', '.0e')} (cylinder) / {_g(s, 'max_abs_error', '.0e')} "
            f"(spherocylinder) at 6 voxels per D; the paper's large container at 0.2 mm ({_g(big, 'volume_shape')}, "
            f"{_g(big, 'rods')} rods) in {_g(big, 'cpu_s', '.0f')} s CPU, {_g(big, 'wall_s', '.0f')} s wall, peak "
            f"{_g(big, 'peak_MB', '.0f')} MB = {_g(big, 'peak_over_output', '.1f')}x the output")


def head_render(rows):
    g = pick(rows, rods=5000, shape="cylinder", msaa=0, one_actor_per_rod="no")
    a = pick(rows, rods=5000, shape="cylinder", msaa=0, one_actor_per_rod="yes")
    m = pick(rows, rods=5000, shape="cylinder", msaa=8)
    big = pick(rows, rods=50000, shape="cylinder", points_around=8)
    return (f"5000 rods: one glyph mesh builds in {_g(g, 'build_s', '.2f')} s against {_g(a, 'build_s', '.1f')} s "
            f"with an actor per rod; 8x MSAA first frame {_g(m, 'first_frame_s', '.2f')} s against "
            f"{_g(g, 'first_frame_s', '.2f')} s; 50 000 rods first frame {_g(big, 'first_frame_s', '.1f')} s")


def head_targets(rows):
    out = []
    for t in dict.fromkeys(r["target"] for r in rows):
        q, a = pick(rows, target=t, protocol="quench"), pick(rows, target=t, protocol="annealed K = 3")
        out.append(f"{t}: quench {_g(q, 'measured').split(' (')[0]} ({_g(q, 'met')}), annealed "
                   f"{_g(a, 'measured').split(' (')[0]} ({_g(a, 'met')})")
    return "; ".join(out)


def head_scenes(rows):
    out = []
    for name, label in (("reference scene (alpha 8, H = 2R)", "reference scene"),
                        ("paper scene (alpha 9, H = 3R)", "paper scene")):
        for m in dict.fromkeys(r["machine"] for r in rows if r["scene"] == name and r.get("verdicts") == "quick"
                               and r.get("anneal") == "0" and r.get("seconds") and r.get("options", "") == ""):
            times = [f"{_g(pick(rows, scene=name, machine=m, threads=t, options='', verdicts='quick', anneal=0), 'seconds', '~')} s "
                     f"({t} thread{'s' if t > 1 else ''})" for t in (1, 2)
                     if pick(rows, scene=name, machine=m, threads=t, options='', verdicts='quick', anneal=0)]
            r = pick(rows, scene=name, machine=m, options="", verdicts="quick", anneal=0)
            out.append(f"{label} phi_J {_g(r, 'phi_j', '.6f')} in {', '.join(times)} on {short_machine(m)}")
    return "; ".join(out)


HEADLINES = [("segmentation", ["segment"], head_segment), ("chunked segmentation", ["chunked"], head_chunked),
             ("analyser", ["analyse"], head_analyse), ("synthetic volumes", ["synth_accuracy", "synth_speed"], head_synth),
             ("3D rendering", ["render"], head_render), ("simulator: bulk targets", ["sim_targets"], head_targets),
             ("simulator: scenes", ["sim_scenes"], head_scenes)]


def headlines(files) -> str:
    lines = ["| area | headline figures (latest rows; ranges over the runs) | files |", "| --- | --- | --- |"]
    for name, areas, make in HEADLINES:
        if not all(a in files for a in areas):
            continue
        try:
            text = make(*(read(files[a])[1] for a in areas))
        except (KeyError, TypeError, ValueError) as err:  # a layout changed: say so, keep the rest
            text = f"(not summarised: {type(err).__name__} {err})"
        links = ", ".join(f"[{a}.csv](results/{a}.csv)" for a in areas)
        lines.append(f"| {name} | {text.replace('|', '/')} | {links} |")
    return "\n".join(lines)


def read(path: Path) -> tuple[list[str], list[dict]]:
    with path.open(newline="") as f:
        r = csv.DictReader(f)
        return list(r.fieldnames or []), list(r)


def generic(head, rows):
    key = [c for c in head if c in ("scene", "options", "machine")]
    shown = [c for c in head if c not in ("date", "commit", "machine", "options", "load", "notes")]
    return md_table([C(c) for c in shown] + WHEN, latest([when_of(r) for r in rows], key))


def area_files() -> dict[str, Path]:
    """The area CSVs of the results folder (the header starts with the base columns)."""
    out = {}
    for p in sorted(results_dir().glob("*.csv")):
        try:
            head = read(p)[0]
        except (OSError, csv.Error, UnicodeDecodeError):
            continue
        if head[:len(BASE)] == BASE:
            out[p.stem] = p
    return out


def summary() -> str:
    files = area_files()
    names = [a for a in ORDER if a in files] + [a for a in files if a not in ORDER]
    parts = ["<!-- generated by benchmarks/summarise.py from benchmarks/results/*.csv: do not edit by hand -->", "",
             headlines(files), ""]
    for area in names:
        head, rows = read(files[area])
        if not rows:
            continue
        title, make = SPECS.get(area, (f"`{area}.csv`", None))
        body = make(rows) if make else generic(head, rows)
        dates = sorted(r.get("date", "")[:10] for r in rows if r.get("date"))
        machines = sorted({short_machine(r.get("machine", "")) for r in rows})
        parts += [f"### {title}", "",
                  f"[`results/{area}.csv`](results/{area}.csv): {len(rows)} rows, "
                  f"{dates[0]} to {dates[-1]}; machines: {', '.join(machines)}.", "", body, ""]
    return "\n".join(parts).rstrip() + "\n"


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="exit 1 if the README's summary is out of date")
    ap.add_argument("--print", action="store_true", help="print the summary, leave the README")
    args = ap.parse_args()
    text = summary()
    if args.print:
        print(text)
        return 0
    readme = README.read_text()
    if BEGIN not in readme or END not in readme:
        raise SystemExit(f"{README}: no {BEGIN} ... {END} markers")
    a, rest = readme.split(BEGIN, 1)
    _, b = rest.split(END, 1)
    new = f"{a}{BEGIN}\n{text}{END}{b}"
    if args.check:
        if new != readme:
            print("benchmarks/README.md: the summary is out of date (run python benchmarks/summarise.py)")
            return 1
        return 0
    if new != readme:
        README.write_text(new)
        print(f"rewrote the summary of {README}")
    else:
        print(f"{README}: summary up to date")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
