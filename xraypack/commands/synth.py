"""``xraypack synth``: render a rod table into a CT-like volume (the inverse of segment)."""

from __future__ import annotations

import sys
import warnings
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import argparse

HELP = "render a rod table into a CT-like volume (the inverse of segment)"
DESCRIPTION = """\
Render a rod table into a CT-like volume: the partial-volume fraction of rod
material in every voxel, then whatever a scanner adds, each only when asked:
the container wall and floor (--wall), a Gaussian PSF (--blur), noise (--noise
or --cnr), ring artefacts (--rings), beam-hardening cupping (--cupping), an
intensity drift along z (--drift) and an air level (--air). Grey 1.0 is the rod
material; it is written as 30000 in uint16, 150 in uint8 and 1.0 in float32.
The voxel size is written into the TIFF, so `xraypack segment` reads it back.
The memory the volume needs is estimated first; more than --max-memory (or
than the memory available) is refused before anything is allocated. With
--labels both files are written in full before either is renamed into place.

The volume's x-y centre is the container axis and, without a floor, the bottom
face of slice 0 is the container floor z = 0 (voxel (k, j, i) has its centre at
z = z0 + (k + 0.5) dz, y = -ny dy / 2 + (j + 0.5) dy, x = -nx dx / 2 + (i + 0.5) dx;
z0 = 0 without a floor, else -(floor + margin) rounded to whole voxels).

--ct projection simulates the scan instead of drawing the artefacts: line
integrals through the rods (acrylic) and the container (--wall-material) at
--angles angles, an 80 kVp tube spectrum or one energy (--spectrum), Poisson
noise from --photons per detector pixel, detector gain errors (--gain-sigma,
rings), and filtered back-projection (--filter); beam-hardening cupping and
streaks follow from the physics. Air and thin acrylic reconstruct to the
grey levels of --ct image (--air and 1.0). It needs equal x and y voxel sizes
and takes none of --blur, --noise, --cnr, --noise-model, --rings, --cupping,
--drift, --wall-level.
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the arguments of ``xraypack synth`` to `parser`.

    Parameters
    ----------
    parser : argparse.ArgumentParser
        The command's parser.
    """
    parser.add_argument("rods", metavar="RODS.csv", help="rod table")
    parser.add_argument("-o", "--output", metavar="VOLUME.tif", required=True, help="volume to write")
    parser.add_argument("--voxel-size", metavar="MM", required=True,
                        help="voxel size in mm, MM or Z,Y,X (anisotropic)")
    parser.add_argument("--blur", metavar="VOX", type=float, default=0.0,
                        help="Gaussian PSF standard deviation, in smallest voxel edges (default 0)")
    noise = parser.add_mutually_exclusive_group()
    noise.add_argument("--noise", metavar="SIGMA", type=float, default=0.0,
                       help="noise standard deviation in grey units, rod material = 1 (default 0)")
    noise.add_argument("--cnr", metavar="X", type=float, default=None,
                       help="contrast-to-noise ratio (rod - air) / sigma, instead of --noise")
    parser.add_argument("--noise-model", choices=("gaussian", "poisson"), default="gaussian")
    parser.add_argument("--wall", metavar="MM", type=float, default=0.0,
                        help="container wall thickness; also the floor's unless --floor (default: none)")
    parser.add_argument("--floor", metavar="MM", type=float, default=None, help="floor thickness")
    parser.add_argument("--wall-level", metavar="G", type=float, default=None,
                        help="grey value of the container (default: that of the rods, acrylic)")
    parser.add_argument("--air", metavar="G", type=float, default=0.0, help="grey value of air (default 0)")
    parser.add_argument("--rings", metavar="A", type=float, default=0.0,
                        help="largest ring-artefact amplitude, grey units (default 0)")
    parser.add_argument("--cupping", metavar="C", type=float, default=0.0,
                        help="fractional brightening of material at the wall (default 0)")
    parser.add_argument("--drift", metavar="D", type=float, default=0.0,
                        help="fractional intensity change from bottom to top (default 0)")
    parser.add_argument("--dtype", choices=("uint16", "uint8", "float32"), default="uint16")
    parser.add_argument("--margin", metavar="MM", type=float, default=None,
                        help="air around the container (default two voxels)")
    parser.add_argument("--shape", metavar="NZ,NY,NX", default=None,
                        help="volume size in voxels (default: the container and margin)")
    parser.add_argument("--seed", metavar="N", type=int, default=None, help="seed of noise and rings")
    parser.add_argument("--labels", metavar="LABELS.tif", default=None,
                        help="also write the ground-truth labels (uint16; rod row i -> i + 1)")
    parser.add_argument("--compress", action="store_true", help="zlib-compress the TIFFs")
    parser.add_argument("--max-memory", metavar="SIZE", default=None,
                        help="refuse a volume needing more memory than this, e.g. 8G or 500M "
                             "(default: the memory available now)")
    ct = parser.add_argument_group("projection CT (--ct projection)")
    ct.add_argument("--ct", choices=("image", "projection"), default="image",
                    help="image: partial volumes plus drawn artefacts (default); projection: simulated "
                         "projections, polychromatic beam, photon noise, filtered back-projection")
    ct.add_argument("--photons", metavar="N", type=float, default=None,
                    help="unattenuated photons per detector pixel and projection, e.g. 30 (low dose) or 1e4 "
                         "(default: no noise)")
    ct.add_argument("--angles", metavar="N", type=int, default=None,
                    help="projections over 180 degrees (default pi/2 x the volume's width in voxels)")
    ct.add_argument("--gain-sigma", metavar="S", type=float, default=None,
                    help="standard deviation of the detector columns' gains, rings (default 0)")
    ct.add_argument("--spectrum", metavar="tube|KEV", default=None,
                    help="tube: 80 kVp, 1 mm Al, 20-80 keV (default); or one energy in keV, 15-100")
    ct.add_argument("--filter", metavar="NAME", default=None,
                    choices=("ramp", "shepp-logan", "cosine", "hamming", "hann", "none"),
                    help="back-projection filter: ramp (default), shepp-logan, cosine, hamming, hann, none")
    ct.add_argument("--wall-material", choices=("acrylic", "glass"), default=None,
                    help="container material (default acrylic, like the rods)")


def _parse_shape(text):
    from ..errors import InputError

    try:
        vals = [int(v) for v in str(text).split(",")]
    except ValueError:
        raise InputError(f"--shape: {text!r} is not NZ,NY,NX") from None
    if len(vals) != 3 or min(vals) < 1:
        raise InputError(f"--shape: {text!r} is not three positive integers NZ,NY,NX")
    return tuple(vals)


#: Options of --ct projection only, and their names.
PROJECTION_ONLY = {"photons": "--photons", "angles": "--angles", "gain_sigma": "--gain-sigma",
                   "spectrum": "--spectrum", "filter": "--filter", "wall_material": "--wall-material"}
#: Options of --ct image only: their names and defaults, and why projection CT does without them.
IMAGE_ONLY = {"blur": ("--blur", 0.0), "noise": ("--noise", 0.0), "cnr": ("--cnr", None),
              "noise_model": ("--noise-model", "gaussian"), "rings": ("--rings", 0.0),
              "cupping": ("--cupping", 0.0), "drift": ("--drift", 0.0), "wall_level": ("--wall-level", None)}
WHY = {"--noise": "the noise comes from --photons", "--cnr": "the noise comes from --photons",
       "--noise-model": "the noise comes from --photons", "--rings": "rings come from --gain-sigma",
       "--cupping": "cupping comes from the spectrum", "--wall-level": "the wall's grey follows --wall-material",
       "--blur": "the reconstruction has its own resolution", "--drift": "it has no intensity drift"}


def _check_ct_options(args) -> None:
    """InputError for an option of the other --ct mode, or a bad projection option."""
    from ..errors import InputError

    if args.ct == "image":
        for key, name in PROJECTION_ONLY.items():
            if getattr(args, key) is not None:
                raise InputError(f"{name}: only with --ct projection")
        return
    for key, (name, default) in IMAGE_ONLY.items():
        if getattr(args, key) != default:
            raise InputError(f"{name}: not with --ct projection ({WHY[name]})")
    if args.photons is not None and not args.photons > 0:
        raise InputError(f"--photons: must be a positive count, got {args.photons:g}")
    if args.angles is not None and args.angles < 2:
        raise InputError(f"--angles: must be at least 2, got {args.angles}")
    if args.gain_sigma is not None and not 0 <= args.gain_sigma < 1:
        raise InputError(f"--gain-sigma: must be from 0 to below 1, got {args.gain_sigma:g}")
    if args.spectrum is not None and args.spectrum.strip().lower() != "tube":
        try:
            float(args.spectrum)
        except ValueError:
            raise InputError(f"--spectrum: {args.spectrum!r} is not 'tube' or an energy in keV") from None


def _render(table, voxel_size, shape, args):
    from ..synth import render_ct

    if args.ct == "projection":
        from ..synth.projection import render_projection_ct

        return render_projection_ct(
            table, voxel_size=voxel_size, shape=shape, margin=args.margin, wall=args.wall, floor=args.floor,
            wall_material=args.wall_material or "acrylic", air=args.air, photons=args.photons,
            angles=args.angles, gain_sigma=args.gain_sigma or 0.0, spectrum=args.spectrum or "tube",
            filter_name=None if args.filter == "none" else (args.filter or "ramp"), dtype=args.dtype,
            seed=args.seed, labels=bool(args.labels), max_memory=args.max_bytes,
        )
    return render_ct(
        table, voxel_size=voxel_size, shape=shape, margin=args.margin, wall=args.wall, floor=args.floor,
        wall_level=args.wall_level, air=args.air, blur=args.blur, noise=args.noise, cnr=args.cnr,
        noise_model=args.noise_model, rings=args.rings, cupping=args.cupping, drift=args.drift,
        dtype=args.dtype, seed=args.seed, labels=bool(args.labels), max_memory=args.max_bytes,
    )


def run(args: argparse.Namespace) -> int:
    """Run ``xraypack synth``: render the rod table and write the volume (and the labels).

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
        An output that cannot be written safely (the rod table itself, a
        folder, a missing or full folder: :func:`~xraypack.outputs.check_outputs`),
        an option of the other ``--ct`` mode or out of range, a bad ``--shape``,
        ``--voxel-size`` or ``--max-memory``, more than 65534 rods with
        ``--labels``, or an unusable rod table or rendering (as
        :func:`~xraypack.synth.render_ct`).
    """
    import numpy as np

    from ..errors import InputError
    from ..outputs import check_outputs
    from ..rodtable import read_rod_table
    from ..memory import parse_memory
    from ..volume import parse_voxel_size, write_volumes

    check_outputs({"-o": args.output, "--labels": args.labels}, {"the input rod table": args.rods})
    for what, path in (("-o", args.output), ("--labels", args.labels)):
        if path is not None and not Path(path).resolve().parent.is_dir():
            raise InputError(f"{what} {path}: folder {Path(path).parent} does not exist")
    _check_ct_options(args)
    voxel_size = parse_voxel_size(args.voxel_size)
    shape = _parse_shape(args.shape) if args.shape else None
    args.max_bytes = None if args.max_memory is None else parse_memory(args.max_memory)
    table = read_rod_table(args.rods)
    if args.labels and table.n >= 65535:
        raise InputError(f"--labels: {table.n} rods do not fit a uint16 label volume (at most 65534)")
    print(f"xraypack synth: rendering {table.n} rods ...", file=sys.stderr)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = _render(table, voxel_size, shape, args)
    for w in caught:
        print(f"xraypack synth: note: {w.message}", file=sys.stderr)
    vol, labels = result if args.labels else (result, None)
    outputs = {args.output: vol.data}
    if labels is not None:
        outputs[args.labels] = labels.astype(np.uint16, copy=False)
    write_volumes(outputs, voxel_size=vol.voxel_size, compress=args.compress,
                  what=["volume", "label volume"][:len(outputs)])
    nz, ny, nx = vol.shape
    print(f"{args.output}: {nz} x {ny} x {nx} voxels (z, y, x) {vol.data.dtype}, "
          f"voxel size {','.join(f'{v:g}' for v in vol.voxel_size)} mm, {table.n} rods")
    if labels is not None:
        print(f"{args.labels}: labels 1..{table.n}")
    return 0
