"""``xraypack segment``: CT volume -> rod table."""

from __future__ import annotations

import json
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import argparse

HELP = "reconstruct every rod of a CT volume; write the rod table"
DESCRIPTION = """Reconstruct every rod of a CT volume (TIFF, OME-TIFF, MetaImage, NRRD, .npy,
HDF5, zarr, or a folder of slices) and write the rod table (source: scan) in
the container frame: origin on the container axis at the inner floor, z up,
mm. Rod dimensions and the container radius are hints; without them they are
estimated from the data and the estimate is reported."""


#: segment_volume's keywords and the options that give them (its messages start with the keyword).
OPTIONS = {"container_center": "--container-center", "container_radius": "--container-radius",
           "rod_diameter": "--rod-diameter", "rod_length": "--rod-length", "top_cut": "--top-cut",
           "chunk_size": "--chunk-size", "roi": "--roi", "nominal": "--nominal"}


def _named(err: Exception) -> str:
    """The message of `err`, with the keyword it starts with replaced by its option."""
    text = str(err)
    key, sep, rest = text.partition(":")
    return f"{OPTIONS[key]}:{rest}" if sep and key in OPTIONS else text


def _center(text):
    from ..errors import InputError

    try:
        x, y = (float(v) for v in text.split(","))
    except ValueError:
        raise InputError(f"--container-center: {text!r} is not X,Y in mm") from None
    return x, y


def _crop(text):
    from ..errors import InputError

    parts = text.split(",")
    if len(parts) > 3:
        raise InputError(f"--crop: {text!r} has more than three ranges (Z,Y,X)")
    out = []
    for part in parts:
        lo, sep, hi = part.partition(":")
        try:
            out.append(slice(int(lo) if lo.strip() else None, int(hi) if hi.strip() else None)
                       if sep else slice(int(lo), int(lo) + 1))
        except ValueError:
            raise InputError(f"--crop: {part!r} is not START:STOP") from None
    return tuple(out)


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Add the arguments of ``xraypack segment`` to `p`.

    Parameters
    ----------
    p : argparse.ArgumentParser
        The command's parser.
    """
    p.add_argument("volume", help="volume: TIFF (ImageJ, OME), MetaImage .mhd/.mha, NRRD, .npy, HDF5/NeXus, "
                   "zarr/OME-Zarr, or a folder of TIFF/PNG/BMP slices")
    p.add_argument("--dataset", metavar="PATH",
                   help="the dataset inside an HDF5/NeXus file or a zarr group (default: the NeXus default "
                   "signal, or the only 3-D dataset)")
    p.add_argument("-o", "--output", required=True, help="rod table to write (CSV)")
    p.add_argument("--voxel-size", help="MM or Z,Y,X in mm (wins over the file's metadata)")
    p.add_argument("--rod-diameter", type=float, help="rod diameter hint, mm")
    p.add_argument("--rod-length", type=float, help="rod length hint, mm")
    p.add_argument("--no-grey-check", action="store_true",
                   help="skip the cross-check of the rods' phi against phi from the grey values alone")
    p.add_argument("--nominal", action="store_true",
                   help="the --rod-diameter/--rod-length given are the manufactured sizes: the table (and phi) "
                        "uses them; the measured sizes go to diameter_measured/length_measured")
    p.add_argument("--top-cut", type=float, help="remove every rod reaching above this height (mm above the floor)")
    p.add_argument("--container-radius", type=float, help="inner container radius, mm")
    p.add_argument("--container-center",
                   help="container axis X,Y in mm from the volume corner (default: found from the wall, or the middle)")
    p.add_argument("--roi", metavar="REGION",
                   help="the region phi refers to, mm in the container frame (origin on the axis at the inner "
                   "floor; with no wall in view, on the vertical through the middle of the volume): "
                   "'box:X0,X1,Y0,Y1,Z0,Z1' or 'cylinder:CX,CY,R,Z0,Z1' (upright); it must lie in the "
                   "scanned volume. Written to the table (roi); profiles measures phi over it")
    p.add_argument("--flip-z", action="store_true", help="slice 0 is the top of the container")
    p.add_argument("--crop", help="Z0:Z1,Y0:Y1,X0:X1 voxel ranges to read (e.g. ':,100:500,100:500'); "
                   "a memory-mapped stack is cropped before it is read")
    p.add_argument("--shape", choices=("cylinder", "spherocylinder"), default="cylinder",
                   help="rod model: flat ends (default) or hemispherical caps")
    p.add_argument("--phase", choices=("bright", "dark", "auto"), default="bright",
                   help="the rods (objects) are brighter than the matrix around them (default), darker (pores, "
                   "hollow tubes: the grey values are inverted first), or 'auto': the phase of one thickness")
    p.add_argument("--threshold", choices=("midpoint", "otsu", "hysteresis"), default="midpoint",
                   help="binarisation (default: half way between the two Otsu classes' grey-value peaks)")
    p.add_argument("--denoise", default="auto",
                   help="'auto' (only when the measured noise needs it: a Gaussian, or for rods longer than the "
                   "view a line average along them), 'along' (that line average, for fibres), 'off', or a "
                   "Gaussian sigma in voxels")
    p.add_argument("--labels", help="also write the label volume (TIFF)")
    p.add_argument("--chunk-size", type=int, help="segment z-slabs of this many slices (plus one rod length "
                   "above and below), for stacks larger than memory")
    p.add_argument("--report", help="also write what was estimated and decided (JSON)")
    p.add_argument("-v", "--verbose", action="store_true", help="time and result of every stage on stderr")
    bars = p.add_mutually_exclusive_group()
    bars.add_argument("--progress", action="store_true",
                      help="progress bars on stderr even when it is not a terminal (default: only on a terminal)")
    bars.add_argument("-q", "--quiet", action="store_true", help="no progress bars")


def _denoise(text):
    from ..errors import InputError

    t = str(text).strip().lower()
    if t in ("auto", "along"):
        return t
    if t in ("off", "no", "none", "0", "false"):
        return False
    try:
        s = float(t)
    except ValueError:
        raise InputError(f"--denoise: {text!r} is not 'auto', 'along', 'off' or a sigma in voxels") from None
    if not s > 0:
        raise InputError(f"--denoise: sigma must be positive, got {text!r}")
    return s


def run(args: argparse.Namespace) -> int:
    """Run ``xraypack segment``: read the volume, segment it, write the rod table and print a summary.

    The outputs and the options are checked before anything is read or
    written; the label volume (``--labels``) and the report (``--report``)
    are written only when asked for.

    Parameters
    ----------
    args : argparse.Namespace
        The arguments of :func:`add_arguments`.

    Returns
    -------
    int
        Exit status 0.

    Raises
    ------
    InputError
        If an output is unusable, an option is malformed (``--container-center``,
        ``--crop``, ``--denoise``, ``--roi``, ``--voxel-size``), the volume
        cannot be read, or the segmentation refuses its input (the message
        names the option).
    """
    import logging

    # tifffile logs its own warning for unreadable files; ours is the one-line error.
    logging.getLogger("tifffile").setLevel(logging.ERROR)
    from ..outputs import check_outputs, check_parent
    from ..segment import segment_volume
    from ..volume import parse_voxel_size, read_volume
    from pathlib import Path

    out = Path(args.output)
    check_outputs({"-o": args.output, "--labels": args.labels, "--report": args.report},
                  {"the input volume": args.volume})
    check_parent(out, "rod table")
    vs = parse_voxel_size(args.voxel_size) if args.voxel_size else None
    center = _center(args.container_center) if args.container_center else None
    denoise = _denoise(args.denoise)
    crop = _crop(args.crop) if args.crop else None
    roi = None
    if args.roi:
        from ..analyse.window import parse_roi

        roi = parse_roi(args.roi, what="--roi")
    from ..frame import grid_meta, voxel_grid
    from ..logs import log_to_stderr
    from ..progress import Bar, Bars

    with log_to_stderr(logging.INFO if args.verbose else logging.WARNING):
        log = logging.getLogger(__name__)
        bars = None if args.quiet else Bars("builtin", enabled=True if args.progress else None)
        with Bar("segment: load      ", 1, enabled=bars is not None and bars.enabled) as bar:
            vol = read_volume(args.volume, voxel_size=vs, flip_z=args.flip_z, crop=crop, progress=bar,
                              dataset=args.dataset)
        log.info(f"segment: volume {vol.path}: {vol.format}, {vol.shape} {vol.data.dtype}, voxel "
                 f"{vol.voxel_size} mm ({vol.voxel_size_source})")
        if vol.dtype_note:
            log.info(f"segment: grey values: {vol.dtype_note}")
        from ..errors import InputError

        try:
            res = segment_volume(
                vol, rod_diameter=args.rod_diameter, rod_length=args.rod_length, top_cut=args.top_cut,
                nominal=args.nominal, grey_check=not args.no_grey_check,
                container_radius=args.container_radius, container_center=center, shape=args.shape,
                threshold=args.threshold, denoise=denoise, phase=args.phase, progress=bars,
                chunk_size=args.chunk_size, labels=args.labels, roi=roi,
            )
        except InputError as err:
            raise InputError(_named(err)) from None
        log.info("segment: total      " + f"{sum(res.timings.values()):7.2f} s")
    table = res.table.with_meta(volume=str(vol.path), voxel_size_from=vol.voxel_size_source,
                                flip_z=bool(args.flip_z), **grid_meta(voxel_grid(res)))
    if args.report:
        from ..outputs import atomic_file

        with atomic_file(args.report, what="report") as tmp:
            tmp.write_text(json.dumps(res.report, indent=2, default=str))
    table.write(out)
    r = res.report
    print(f"{table.n} rods written to {out}")
    if "rod_diameter_found" in r:
        print(f"rod diameter {r['rod_diameter_found']:.4g} mm, length {r['rod_length_found']:.4g} mm (median of "
              f"the rods found; hints: {r['rod_radius_from']}, {r['rod_length_from']})")
    else:
        print("rod diameter and length: no rod found to measure them on")
    b = r.get("blur", {})
    sizes = ("nominal sizes (--nominal)" if args.nominal else
             "diameter from each rod's material volume (calibrated grey values)")
    sigma = b.get("sigma", float("nan"))
    blur = (f"{sigma:.2f} voxels" if sigma == sigma else f"not measured ({b.get('why', 'no fit')})")
    print(f"blur (PSF sigma) {blur}; {sizes}")
    g = r.get("grey_check", {})
    if "phi_grey" in g:
        verdict = "agree" if g["agree"] else "DISAGREE"
        if "rod_level_from_rods" in g:
            verdict += "; rods too thin for the blur: the grey values' rod level is read through the rods' image"
        print(f"phi of the container: {g['phi_table']:.4f} from the rods, {g['phi_grey']:.4f} +- "
              f"{g['phi_grey_err']:.4f} from the grey values ({verdict})")
    elif "skipped" in g:
        print(f"grey-value check skipped: {g['skipped']}")
    c = r["container"]
    print(f"container radius {table.container_radius:.4g} mm ({c['radius_from']}), floor from {c['floor_from']}"
          + (f", wall fit residual {c['wall_fit_residual']:.3g} mm" if c["wall_found"] else ""))
    if roi is not None:
        print(f"region of interest: {roi.text()} (container frame, mm)")
    print(f"phase: {r['phase']} objects ({r['phase_from']})")
    print(f"binarise: {r['binarise']['decision']}")
    if "top_cut_removed" in r:
        print(f"top cut at {args.top_cut:g} mm removed {r['top_cut_removed']} rods")
    if "dominant_axis" in r:
        ux, uy, uz = r["dominant_axis"]
        print(f"dominant rod axis (x, y, z) = ({ux:.3f}, {uy:.3f}, {uz:.3f}), order {r['dominant_order']:.3f}; "
              f"S (vertical) = {r['S_vertical']:.3f}")
    q = r["quality_counts"]
    print("flags: " + ", ".join(f"{k} {v}" for k, v in q.items()))
    return 0
