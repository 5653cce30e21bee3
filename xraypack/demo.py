"""The main job, end to end, on the bundled sample volume: ``xraypack demo``.

Stages, each timed and reported:

1. ``sample``: the bundled sample volume and its true rod table;
2. ``segment``: volume -> rod table (``rods.csv``) and labels;
3. ``profiles``: phi(z), phi(r), S(z), S(r), boundary layers and their plots (``profiles/``);
4. ``render``: 3D pictures of the rods (``render.png``, ``render_cutaway.png``) and
   the label surfaces of a region (``labels_region.png``);
5. ``segcheck``: the segmentation check figure (``segcheck.png``);
6. ``accuracy``: the found rods matched against the truth (``accuracy.csv``);
7. ``report``: ``report.html``, one page with all of it and the command lines
   that reproduce each output.

A stage that cannot run here (a bundled sample file missing from the
installation, no working off-screen OpenGL, rendering turned off) or that
fails is reported (stages that need its output are skipped); the report says
so at the top and :func:`run_demo` raises :class:`DemoIncomplete` after
writing it. A machine without working off-screen OpenGL gets no 3D pictures
(the render stage says why) but everything else.
"""

from __future__ import annotations

import shlex
import shutil
import sys
import time
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from .outputs import WriteError, atomic_dir
from .report import Section, Table, write_report

if TYPE_CHECKING:
    import os
    from collections.abc import Callable

__all__ = ["run_demo", "DemoResult", "DemoIncomplete", "StageUnavailable", "STAGES"]

STAGES = ("sample", "segment", "profiles", "render", "segcheck", "accuracy")
#: What each stage needs from earlier ones.
NEEDS = {"segment": ("sample",), "profiles": ("segment",), "render": ("segment",),
         "segcheck": ("segment",), "accuracy": ("segment",)}


#: Captions of the analyser's plots, in the order the report shows them.
CAPTIONS = {
    "phi_z": "phi(z) near the axis, with the bottom and top boundary layers shaded",
    "phi_r": "phi(r) away from floor and top, with the side layer shaded",
    "phi_wall": "phi / phi_inf against the distance to each wall, with the stretched-exponential fits",
    "S_z": "nematic order S(z)", "S_r": "nematic order S(r)",
    "S_wall": "order against the nearest wall's normal, by distance to it",
}


class StageUnavailable(RuntimeError):
    """A stage cannot run here: a bundled file is missing, off-screen OpenGL does
    not work, or the stage was turned off (the message says which)."""


class DemoIncomplete(RuntimeError):
    """Some stages of the demo did not run; the report says which and why.

    Attributes
    ----------
    failed : dict
        Stage name -> reason.
    report : Path or None
        The report written anyway.
    result : DemoResult or None
        What did run.
    """

    def __init__(self, failed: dict, report, result=None):
        self.failed = dict(failed)
        self.report = report
        self.result = result
        first = next(iter(self.failed.items()))
        more = f" (and {len(self.failed) - 1} more: {', '.join(list(self.failed)[1:])})" if len(self.failed) > 1 else ""
        super().__init__(f"demo incomplete: {first[1]}{more}; see {report}")


@dataclass
class StageRecord(Section):
    """What one stage did: its report section, plus its name and status."""

    name: str = ""
    status: str = "ok"  # ok | unavailable | failed | skipped
    message: str = ""


@dataclass
class DemoResult:
    """The outcome of :func:`run_demo`.

    Attributes
    ----------
    out_dir : Path
    report : Path
        ``out_dir / 'report.html'``.
    stages : dict of str to StageRecord
    seconds : float
        Wall time of the whole run.
    data : dict
        What the stages made, in memory: ``volume``, ``truth``, ``table`` (the
        rods found), ``labels``, ``voxel_size``, ``origin_mm`` (the corner of
        voxel (0, 0, 0) in the table's frame, ``(z0, y0, x0)``), ``summary``
        (the analyser's numbers), ``match``.
    """

    out_dir: Path
    report: Path
    stages: dict
    seconds: float
    data: dict

    @property
    def failed(self) -> dict:
        return {k: s.message for k, s in self.stages.items() if s.status != "ok"}


def _stderr_progress(message: str) -> None:
    sys.stderr.write(f"demo: {message}\n")
    sys.stderr.flush()


def _q(path) -> str:
    return shlex.quote(str(path))


class _Demo:
    def __init__(self, work: Path, final: Path, progress, render: bool):
        self.work, self.final, self.progress, self.do_render = work, final, progress, render
        self.t0 = time.perf_counter()
        self.ctx: dict = {}

    def say(self, msg: str) -> None:
        if self.progress is not None:
            self.progress(f"[{time.perf_counter() - self.t0:6.1f} s] {msg}")

    # ---------------------------------------------------------------- stages
    def sample(self, rec: StageRecord) -> None:
        from .samples import DEMO as sample

        missing = [p for p in (sample.volume, sample.rods) if not Path(p).is_file()]
        if missing:
            raise StageUnavailable(f"stage sample not available: the bundled sample file {missing[0]} is not "
                                   "in this installation (make it with python sample_volumes/make_samples.py)")
        from .rodtable import read_rod_table
        from .volume import read_volume

        volume = read_volume(sample.volume)
        truth = read_rod_table(sample.rods)
        shutil.copyfile(sample.rods, self.work / "truth.csv")
        self.ctx.update(volume=volume, volume_path=sample.volume, truth=truth, volume_data=volume.data,
                        voxel_size=volume.voxel_size)
        rec.text = f"{sample.name}: {sample.description}."
        rec.numbers.update({"volume (z, y, x) voxels": " x ".join(str(n) for n in volume.shape),
                            "voxel size (dz, dy, dx) mm": ", ".join(f"{v:g}" for v in volume.voxel_size),
                            "true rods": truth.n, "true phi": truth.packing_fraction(),
                            "container radius (mm)": truth.container_radius,
                            "container height (mm)": truth.container_height})
        rec.files.append(("truth.csv", "the true rod table of the sample (a copy)"))

    def segment(self, rec: StageRecord) -> None:
        from .segment import segment_volume

        volume = self.ctx["volume"]
        hints = self.ctx.get("segment_hints", {})
        result = segment_volume(volume, **hints, grey_check=True,
                                progress=lambda stage, dt: self.say(f"  segment {stage} {dt:.2f} s"))
        table = result.table
        table.write(self.work / "rods.csv")
        cont = result.report.get("container", {})
        # Table frame = volume corner frame shifted by the container axis and floor the segmentation found.
        keys = ("floor", "center_y", "center_x")
        origin = tuple(-float(cont[k]) for k in keys) if all(k in cont for k in keys) else None
        self.ctx.update(table=table, labels=result.labels, seg=result, origin_mm=origin)
        rec.numbers.update({"rods found": table.n, "phi (rod volume / container volume)": table.packing_fraction(),
                            "container radius (mm)": table.container_radius,
                            "container height (mm)": table.container_height})
        grey = result.report.get("grey_check", {})
        if "phi_grey" in grey:
            rec.numbers["phi from the grey values alone (no segmentation)"] = (
                f"{grey['phi_grey']:.4f} ± {grey['phi_grey_err']:.4f} ({'agrees' if grey['agree'] else 'DISAGREES'})")
        if table.n:
            import numpy as np

            rec.numbers["median rod length (mm)"] = float(np.median(table.lengths))
            rec.numbers["median rod diameter (mm)"] = float(np.median(table.diameters))
        if result.timings:
            rec.tables.append(Table(["segmentation step", "seconds"],
                                    [[k, round(float(v), 3)] for k, v in result.timings.items()],
                                    caption="time per segmentation step"))
        rec.files.append(("rods.csv", "the rod table found in the scan"))
        opts = " ".join(f"--{k.replace('_', '-')} {v}" for k, v in hints.items())
        rec.commands.append(f"xraypack segment {_q(self.ctx['volume_path'])} -o {_q(self.final / 'rods.csv')}"
                            + (f" {opts}" if opts else ""))

    def profiles(self, rec: StageRecord) -> None:
        from .analyse import analyse

        analysis = analyse(self.ctx["table"])
        analysis.write(self.work / "profiles")
        summary = analysis.summary()
        self.ctx["summary"] = summary
        units = summary.get("units", "mm")

        def pm(key):
            """The value, or (value, standard error) when the error is known."""
            err = summary.get(f"{key}_err")
            return summary[key] if err is None or err != err else (summary[key], err)

        rec.text = ("Values are given as value ± one standard error (1 sigma): phi(z), phi(r), phi_inf and the "
                    f"layer values from {summary['bootstrap_resamples']} bootstrap resamples of the rods (seed "
                    f"{summary['bootstrap_seed']}), S from the rods' scatter. The rods are taken as independent: in a "
                    "jammed packing the phi errors are several times the scatter between packings "
                    "(docs/rod-table.md, standard errors); segmentation biases are in none of them. "
                    "profiles/*.csv have the error of every bin (*_err).")
        rec.numbers.update({"rods": summary["n_rods"], "L, median rod length (%s)" % units: summary["L"],
                            "bin (%s)" % units: summary["bin"], "phi, global": pm("phi"),
                            "S, nematic order": pm("S")})
        if summary.get("phi_inf") is not None:
            rec.numbers["phi_inf, bulk"] = pm("phi_inf")
            if summary.get("phi_inf_err_slabs") is not None:
                rec.numbers["phi_inf error from the scatter over slabs of height L"] = summary["phi_inf_err_slabs"]
        layers = [k[: -len("_delta_L_over_L")] for k in summary if k.endswith("_delta_L_over_L")]
        if layers:
            cols = ("delta_L_over_L", "delta_phi_over_phi_inf", "C")
            rows = [[name] + [pm(f"{name}_{c}") for c in cols] + [summary.get(f"{name}_delta_L_from", "")]
                    + [pm(f"{name}_{c}") if f"{name}_{c}" in summary else float("nan") for c in ("fit_lambda", "fit_beta")]
                    for name in layers]
            rec.tables.append(Table(["layer", "deltaL / L", "delta phi / phi_inf", "C = (deltaL/L)(delta phi/phi_inf)",
                                     "deltaL from", "fit lambda", "fit beta"], rows,
                                    caption="boundary layers (value ± standard error; the fit's own errors for "
                                            "lambda and beta)"))
        out = self.work / "profiles"
        order = {k: i for i, k in enumerate(CAPTIONS)}
        for p in sorted(out.glob("*.png"), key=lambda p: (order.get(p.stem, len(order)), p.stem)):
            rec.figures.append((f"profiles/{p.name}", CAPTIONS.get(p.stem, p.stem.replace("_", " "))))
        for p in sorted(out.glob("*.csv")) + sorted(out.glob("*.json")):
            rec.files.append((f"profiles/{p.name}", "profile data" if p.suffix == ".csv" else "all summary numbers"))
        rec.commands.append(f"xraypack profiles {_q(self.final / 'rods.csv')} -o {_q(self.final / 'profiles')}")

    def render(self, rec: StageRecord) -> None:
        from . import render

        if not self.do_render:
            raise StageUnavailable("stage render skipped: rendering was turned off (--no-render)")
        ok, why = render.probe_rendering()
        if not ok:
            raise StageUnavailable(f"stage render not available: off-screen OpenGL does not work here: {why}")
        table, rods = self.ctx["table"], self.final / "rods.csv"
        render.render_png(table, self.work / "render.png", color_by="uz", camera="oblique")
        rec.figures.append(("render.png", "the rods found, coloured by |u_z| (0 horizontal, 1 vertical)"))
        rec.commands.append(f"xraypack render {_q(rods)} -o {_q(self.final / 'render.png')} --color-by uz")
        render.render_png(table, self.work / "render_cutaway.png", color_by="height", camera="side", cutaway=True)
        rec.figures.append(("render_cutaway.png", "cut-away (rods with y < 0 hidden), coloured by height"))
        rec.commands.append(f"xraypack render {_q(rods)} -o {_q(self.final / 'render_cutaway.png')} "
                            "--color-by height --camera side --cutaway")
        region = self._label_region()
        if region is not None and self.ctx["origin_mm"] is not None:
            render.render_labels_png(self.ctx["labels"], self.ctx["voxel_size"], self.work / "labels_region.png",
                                     origin_mm=self.ctx["origin_mm"], region_mm=region)
            rec.figures.append(("labels_region.png", "segmented labels as surfaces, central region "
                                + " x ".join(f"{lo:.1f}..{hi:.1f}" for lo, hi in region) + " mm (z, y, x)"))

    def _label_region(self):
        """A central box one rod length a side, in (z, y, x) mm, or None without labels."""
        labels = self.ctx.get("labels")
        if labels is None or self.ctx["table"].n == 0:
            return None
        import numpy as np

        table = self.ctx["table"]
        side = 0.5 * float(np.median(table.lengths))
        zc = 0.5 * table.container_height
        return ((zc - side, zc + side), (-side, side), (-side, side))

    def _origin(self):
        if self.ctx["origin_mm"] is None:
            raise StageUnavailable("stage segcheck not available: the segmentation result does not report its "
                                   "container floor and axis "
                                   "(report['container'] floor, center_y, center_x), so the volume cannot be "
                                   "placed in the rod table's frame")
        return self.ctx["origin_mm"]

    def segcheck(self, rec: StageRecord) -> None:
        from .figures.segcheck import segmentation_check_figure

        self._origin()

        rec.numbers["corner of voxel (0, 0, 0), (z0, y0, x0) mm"] = ", ".join(f"{v:.4g}" for v in self.ctx["origin_mm"])
        segmentation_check_figure(self.ctx["volume_data"], self.ctx["labels"], self.ctx["table"],
                                  voxel_size=self.ctx["voxel_size"], origin_mm=self.ctx["origin_mm"],
                                  path=self.work / "segcheck.png")
        rec.figures.append(("segcheck.png", "slices of the scan with the label boundaries (yellow) and the axis "
                            "of every rod found (red) where the slice cuts it"))
        rec.commands.append(f"xraypack demo -o {_q(self.final)}  # the segmentation check figure")

    def accuracy(self, rec: StageRecord) -> None:
        from .compare import match_rods

        truth, found = self.ctx["truth"], self.ctx["table"]
        match = match_rods(truth, found)
        self.ctx["match"] = match
        vs = self.ctx["voxel_size"]
        summary = match.summary(voxel_size=float(min(vs)))
        names = {"n_truth": "true rods", "n_found": "rods found", "n_matched": "matched one to one",
                 "recall": "recall (matched / true)", "precision": "precision (matched / found)",
                 "gate": "match gate, centre distance (mm)",
                 "center_median": "centre error, median (mm)", "center_p95": "centre error, 95th percentile (mm)",
                 "center_median_vox": "centre error, median (voxels)",
                 "center_p95_vox": "centre error, 95th percentile (voxels)",
                 "axis_median_deg": "axis error, median (degrees)", "axis_p95_deg": "axis error, 95th percentile (degrees)",
                 "length_median_rel": "length error, median |found/true - 1|", "length_bias_rel": "length bias, median (found/true - 1)",
                 "diameter_median_rel": "diameter error, median |found/true - 1|",
                 "diameter_bias_rel": "diameter bias, median (found/true - 1)"}
        rows = [[names.get(k, k), v] for k, v in summary.items()]
        if match.n_matched:
            import numpy as np

            # A frame error (container axis or floor misplaced) moves every rod alike: show it apart.
            d = found.centers[match.found_index] - truth.centers[match.truth_index]
            offset = d.mean(axis=0)
            rest = np.linalg.norm(d - offset, axis=1)
            summary.update(offset_x=float(offset[0]), offset_y=float(offset[1]), offset_z=float(offset[2]),
                           center_median_after_offset=float(np.median(rest)))
            rows += [["mean offset found - true (x, y, z) (mm)", ", ".join(f"{v:.3g}" for v in offset)],
                     ["centre error after removing the mean offset, median (mm)", float(np.median(rest))]]
        rec.tables.append(Table(["quantity", "value"], rows, caption="found rods against the sample's true rods"))
        lines = ["quantity,value"] + [f"{k},{v!r}" for k, v in summary.items()]
        (self.work / "accuracy.csv").write_text("\n".join(lines) + "\n")
        rec.files.append(("accuracy.csv", "the accuracy numbers"))
        rec.commands.append(f"xraypack roundtrip {_q(self.final / 'truth.csv')} {_q(self.final / 'rods.csv')}")

    # ------------------------------------------------------------------ run
    def run(self) -> dict:
        titles = {"sample": "Sample volume", "segment": "Segmentation: scan to rods",
                  "profiles": "Profiles and boundary layers", "render": "3D rendering",
                  "segcheck": "Segmentation check", "accuracy": "Accuracy against the truth"}
        records = {}
        for name in STAGES:
            rec = StageRecord(titles[name], name=name)
            records[name] = rec
            missing = [n for n in NEEDS.get(name, ()) if records[n].status != "ok"]
            if missing:
                rec.status, rec.message = "skipped", f"stage {name} skipped: needs stage {missing[0]}"
                rec.error = rec.message
                self.say(rec.message)
                continue
            self.say(f"{name} ...")
            t = time.perf_counter()
            try:
                getattr(self, name)(rec)
            except StageUnavailable as err:
                rec.status, rec.message = "unavailable", str(err)
            except WriteError:  # a full disk: no report could be written either
                raise
            except Exception as err:  # noqa: BLE001 - reported, and raised at the end
                last = traceback.extract_tb(err.__traceback__)[-1]
                rec.status = "failed"
                rec.message = (f"stage {name} failed: {type(err).__name__}: {err} "
                               f"(at {Path(last.filename).name}:{last.lineno})")
            rec.seconds = time.perf_counter() - t
            rec.error = rec.message or None
            self.say(f"{name} {rec.status} in {rec.seconds:.1f} s" + (f": {rec.message}" if rec.message else ""))
        return records

    def write_report(self, records: dict) -> Path:
        failed = {k: r.message for k, r in records.items() if r.status != "ok"}
        intro = ("xraypack demo: the bundled sample volume segmented into a rod table, analysed, "
                 "drawn and checked against its true rods. All lengths in mm.")
        if failed:
            intro += " INCOMPLETE: " + "; ".join(failed.values()) + "."
        return write_report(self.work, title="xraypack demo report", sections=list(records.values()), intro=intro)


def run_demo(out_dir: str | os.PathLike = "demo_out", *, progress: Callable[[str], None] | None = _stderr_progress,
             render: bool = True) -> DemoResult:
    """Run the main job on the bundled sample volume and write ``out_dir/report.html``.

    Parameters
    ----------
    out_dir : path-like, optional
        Output folder (created; files of an earlier run are replaced).
    progress : callable or None, optional
        ``progress(message)`` for each step; default: lines on stderr.
    render : bool, optional
        Make the 3D pictures (needs off-screen OpenGL).

    Returns
    -------
    DemoResult
        The output folder, the report's path, each stage's record and the run time (s).

    Raises
    ------
    DemoIncomplete
        After writing the report, when a stage was not available or failed.
    InputError
        If `out_dir` exists and is not a folder, or cannot be written.
    """
    final = Path(out_dir)
    t0 = time.perf_counter()
    with atomic_dir(final, what="demo output folder") as work:
        demo = _Demo(work, final.resolve(), progress, render)
        records = demo.run()
        demo.say("report ...")
        demo.write_report(records)
    report = final / "report.html"
    demo.say(f"wrote {report}")
    result = DemoResult(out_dir=final, report=report, stages=records, seconds=time.perf_counter() - t0,
                        data=demo.ctx)
    if result.failed:
        raise DemoIncomplete(result.failed, report, result)
    return result
