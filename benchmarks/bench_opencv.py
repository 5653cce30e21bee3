"""Does OpenCV beat what xraypack does today? Time and error, operation by operation.

Scene: the bundled rod table ``xraypack/data/alpha16_long.csv`` rendered by
:func:`xraypack.synth.render_ct` at 0.13 mm (float32, PSF blur 1 voxel,
CNR 5, a 1 mm wall), 272 x 280 x 280 voxels; the middle ``--slices`` slices
are used. The rendering is cached (``--cache``) because it takes ~30 s.

Each group compares candidates with the code's own operation (the reference,
listed first); the candidates run interleaved (A, B, C, A, B, C, ...) and the
median of ``--repeats`` runs is reported. ``max_abs_error`` is the largest
absolute difference from the reference (grey values, or mm for distances); for
labellings it is the number of foreground voxels whose label differs once both
labellings are renumbered in raster order of first appearance (0: the same
partition); for the rows marked ``>0.5 [voxels flipped]`` it is the number of
voxels a smoothing puts on the other side of grey 0.5 than the reference does
(the binary the pipeline would see).

Groups:

- ``gaussian3d``: ``scipy.ndimage.gaussian_filter`` in 3-D (what
  :func:`xraypack.segment.binarise.smooth` computes, sigma 0.7-3 voxels;
  0.7 is what the denoising picks on this scene; sigma 0.7, 1 and 2), the
  threaded :func:`smooth` itself, a separable 3-D Gaussian from
  ``cv2.sepFilter2D`` (x-y per slice, then z on the volume seen as an
  ``nz x (ny nx)`` image; scipy's kernel and ``BORDER_REFLECT`` = scipy's
  ``'reflect'``), and ``cv2.GaussianBlur`` per slice (2-D only: not the same
  operation; its error is against the 3-D filter);
- ``gaussian2d``/``box2d``: per-slice 2-D filters as ``segment/container.py``
  uses them (``gaussian_filter(slice, 1.0)``, ``uniform_filter(slice, 3)``);
- ``median2d``: ``scipy.ndimage.median_filter`` per slice against
  ``cv2.medianBlur`` (ksize 3 and 5; no median filter is used in xraypack);
- ``edt3d``/``edt2d``: :func:`xraypack.segment.distance.distance_map` (3-D
  ``edt``) of the binary at grey 0.5 after the sigma-0.7 smoothing, ``edt``
  per slice and ``cv2.distanceTransform`` per slice (exact, and the 5 x 5
  mask approximation), and how far a per-slice 2-D distance is from the 3-D one;
- ``label3d``/``label2d``: the core markers (``distance > 0.6 a``) labelled as
  :func:`xraypack.segment.markers.core_markers` does (``ndimage.label``,
  face connectivity), ``skimage.measure.label``, and ``cv2.connectedComponents``
  per slice, alone and joined across slices (union-find on the overlaps), and
  the 2-D 8-connected labelling of ``_ring_fit``.

Rows are appended to ``benchmarks/results/opencv.csv``. Needs
``opencv-python-headless``, which xraypack itself does not depend on.

    python benchmarks/bench_opencv.py            # 160 slices, 5 repeats (~3 min on 2 cores)
    python benchmarks/bench_opencv.py --quick    # 64 slices, 3 repeats (~1 min, 30 s less once cached)
"""

from __future__ import annotations

import argparse
import csv
import datetime as _dt
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

CSV_COLUMNS = ["date", "commit", "machine", "scene", "options", "operation", "library", "seconds",
               "max_abs_error"]
TABLE = "alpha16_long.csv"
VOXEL = 0.13
RENDER = dict(blur=1.0, cnr=5.0, wall=1.0, dtype="float32", seed=1)


def commit() -> str:
    def git(*a):
        return subprocess.run(["git", *a], cwd=ROOT, capture_output=True, text=True).stdout.strip()

    h = git("rev-parse", "--short", "HEAD") or "unknown"
    return h + ("+dirty" if git("status", "--porcelain") else "")


def machine() -> str:
    model = "unknown CPU"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{model} ({os.cpu_count()} cores)"


def scene(slices: int, cache: Path):
    """The rendered volume (cached as .npy), its middle `slices` slices, and a label."""
    from xraypack.rodtable import read_rod_table
    from xraypack.synth import render_ct

    tag = f"alpha16_long_{VOXEL:g}mm_" + "_".join(f"{k}{v}" for k, v in RENDER.items())
    path = cache / f"{tag}.npy"
    if path.exists():
        vol = np.load(path)
    else:
        print(f"rendering {TABLE} at {VOXEL} mm (cached in {path}) ...", file=sys.stderr)
        table = read_rod_table(ROOT / "xraypack" / "data" / TABLE)
        vol = np.ascontiguousarray(render_ct(table, voxel_size=VOXEL, **RENDER).data, dtype=np.float32)
        cache.mkdir(parents=True, exist_ok=True)
        np.save(path, vol)
    nz = vol.shape[0]
    k0 = max(0, (nz - slices) // 2)
    sub = np.ascontiguousarray(vol[k0:k0 + slices])
    desc = (f"{TABLE[:-4]} {VOXEL:g}mm blur{RENDER['blur']:g} cnr{RENDER['cnr']:g} wall{RENDER['wall']:g}mm "
            f"float32 z{k0}-{k0 + sub.shape[0]} {sub.shape[0]}x{sub.shape[1]}x{sub.shape[2]}")
    return sub, desc


# --- candidates ---------------------------------------------------------------

def scipy_kernel(sigma: float) -> np.ndarray:
    """scipy.ndimage's Gaussian kernel (truncate 4), float64."""
    r = int(4.0 * float(sigma) + 0.5)
    x = np.arange(-r, r + 1, dtype=np.float64)
    k = np.exp(-0.5 * x * x / (sigma * sigma))
    return k / k.sum()


def cv2_gauss3d(vol, sigma):
    import cv2

    k = scipy_kernel(sigma)
    out = np.empty_like(vol)
    for z in range(vol.shape[0]):
        out[z] = cv2.sepFilter2D(vol[z], -1, k, k, borderType=cv2.BORDER_REFLECT)
    nz = vol.shape[0]
    flat = out.reshape(nz, -1)
    return cv2.sepFilter2D(flat, -1, np.ones(1), k, borderType=cv2.BORDER_REFLECT).reshape(vol.shape)


def cv2_gaussblur_slices(vol, sigma):
    import cv2

    ks = 2 * int(4.0 * sigma + 0.5) + 1
    out = np.empty_like(vol)
    for z in range(vol.shape[0]):
        out[z] = cv2.GaussianBlur(vol[z], (ks, ks), sigma, sigmaY=sigma, borderType=cv2.BORDER_REFLECT)
    return out


def one_thread(fn, *a):
    import cv2

    n = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        return fn(*a)
    finally:
        cv2.setNumThreads(n)


def per_slice(fn, vol, dtype=None):
    out = np.empty(vol.shape, dtype=dtype or vol.dtype)
    for z in range(vol.shape[0]):
        out[z] = fn(vol[z])
    return out


def canonical(lab) -> np.ndarray:
    """Labels renumbered 1.. in raster order of first appearance (0 stays 0)."""
    flat = np.asarray(lab).ravel()
    u, first, inv = np.unique(flat, return_index=True, return_inverse=True)
    fg = u != 0
    new = np.zeros(u.size, dtype=np.int64)
    new[np.flatnonzero(fg)[np.argsort(first[fg], kind="stable")]] = np.arange(1, int(fg.sum()) + 1)
    return new[inv].reshape(np.shape(lab))


def cv2_label_slices(mask, connectivity=4):
    """cv2.connectedComponents on every slice, labels offset to be unique; (labels, n)."""
    import cv2

    out = np.zeros(mask.shape, dtype=np.int32)
    n = 0
    m8 = mask.view(np.uint8) if mask.dtype == bool else mask.astype(np.uint8)
    for z in range(mask.shape[0]):
        k, lab = cv2.connectedComponents(m8[z], connectivity=connectivity, ltype=cv2.CV_32S)
        if k > 1:
            np.add(lab, n, out=out[z], where=lab > 0)
            n += k - 1
    return out, n


def cv2_label3d(mask):
    """3-D face-connected labels from per-slice cv2 labels joined where slices overlap."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    lab, n = cv2_label_slices(mask, 4)
    both = mask[1:] & mask[:-1]
    a, b = lab[:-1][both], lab[1:][both]
    g = coo_matrix((np.ones(a.size, np.int8), (a, b)), shape=(n + 1, n + 1)).tocsr()
    _, comp = connected_components(g, directed=False)
    # label 0 (background) is alone in its component: it -> 0, the others 1..
    comp = np.where(comp == comp[0], 0, comp + 1).astype(np.int32)
    return comp[lab]


# --- timing -------------------------------------------------------------------

def run_group(name, cands, repeats, error, results, ref_out=None):
    """Time `cands` [(operation, library, fn)] interleaved; the first is the reference."""
    times = [[] for _ in cands]
    outs = [None] * len(cands)
    for r in range(repeats):
        for i, (_, _, fn) in enumerate(cands):
            t0 = time.perf_counter()
            o = fn()
            times[i].append(time.perf_counter() - t0)
            if r == 0:
                outs[i] = o
            del o
    ref = outs[0] if ref_out is None else ref_out
    for i, (op, lib, _) in enumerate(cands):
        err = error(outs[i], ref)
        results.append(dict(group=name, operation=op, library=lib, seconds=statistics.median(times[i]),
                            ref_seconds=statistics.median(times[0]), max_abs_error=err))
        print(f"  {op:<44} {lib:<40} {statistics.median(times[i]):8.4f} s  err {err:.3g}", file=sys.stderr)
    return outs


def max_abs(a, b):
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    ok = np.isfinite(a) & np.isfinite(b) & (a < 1e18) & (b < 1e18)
    return float(np.abs(a[ok] - b[ok]).max()) if ok.any() else 0.0


def label_diff(a, b):
    return float(np.count_nonzero(canonical(a) != canonical(b)))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="64 slices, 3 repeats, one sigma, one median size")
    ap.add_argument("--slices", type=int, default=None, help="slices of the scene (default 160, quick 64)")
    ap.add_argument("--repeats", type=int, default=None, help="interleaved repeats (default 5, quick 3)")
    ap.add_argument("--threads", type=int, default=None, help="threads for cv2, smooth and edt (default: all)")
    ap.add_argument("--cache", type=Path, default=Path(tempfile.gettempdir()) / "xraypack-bench-cache")
    ap.add_argument("--csv", type=Path, default=ROOT / "benchmarks" / "results" / "opencv.csv")
    ap.add_argument("--no-csv", action="store_true", help="print only")
    args = ap.parse_args(argv)

    import cv2
    import edt
    from scipy import ndimage
    from skimage.measure import label as sk_label

    from xraypack.segment.binarise import smooth
    from xraypack.segment.distance import available_threads, distance_map
    from xraypack.segment.markers import CORE_LEVEL, core_markers, estimate_radius

    slices = args.slices or (64 if args.quick else 160)
    repeats = args.repeats or (3 if args.quick else 5)
    threads = args.threads or available_threads()
    # 0.7: what binarise's denoising picks on this scene (its lower bound); up to 3
    sigmas = (0.7,) if args.quick else (0.7, 1.0, 2.0)
    cv2.setNumThreads(threads)
    vol, desc = scene(slices, args.cache)
    options = f"{'quick ' if args.quick else ''}slices={slices} repeats={repeats} threads={threads} cv2={cv2.__version__}"
    print(f"scene: {desc}\noptions: {options}", file=sys.stderr)
    results = []
    T = f" threads={threads}"

    # (a) Gaussian smoothing, 3-D as the code does it
    for s in sigmas:
        print(f"gaussian3d sigma={s:g}", file=sys.stderr)
        n0 = len(results)
        outs = run_group("gaussian3d", [
            (f"gaussian3d sigma={s:g}", "scipy.ndimage.gaussian_filter", lambda: ndimage.gaussian_filter(vol, s)),
            (f"gaussian3d sigma={s:g}", "xraypack smooth (scipy, z-slabs)" + T,
             lambda: smooth(vol, s, threads=threads)),
            (f"gaussian3d sigma={s:g}", "cv2.sepFilter2D xy+z" + T, lambda: cv2_gauss3d(vol, s)),
            (f"gaussian3d sigma={s:g}", "cv2.sepFilter2D xy+z threads=1", lambda: one_thread(cv2_gauss3d, vol, s)),
            (f"gaussian3d sigma={s:g} [2-D only]", "cv2.GaussianBlur per slice" + T,
             lambda: cv2_gaussblur_slices(vol, s)),
        ], repeats, max_abs, results)
        # what the difference does to a binary at the grey midway between air and rod
        for r, o in zip(results[n0 + 1:], outs[1:]):
            flips = int(np.count_nonzero((o > 0.5) != (outs[0] > 0.5)))
            results.append(dict(r, operation=r["operation"] + " >0.5 [voxels flipped]", max_abs_error=flips))
            print(f"  {r['library']}: {flips} voxels on the other side of 0.5", file=sys.stderr)
        del outs

    # container.py's per-slice smoothing (dark walls and floors)
    print("gaussian2d sigma=1 (per slice)", file=sys.stderr)
    run_group("gaussian2d", [
        ("gaussian2d sigma=1 per slice", "scipy.ndimage.gaussian_filter",
         lambda: per_slice(lambda a: ndimage.gaussian_filter(a, 1.0), vol)),
        ("gaussian2d sigma=1 per slice", "cv2.GaussianBlur" + T, lambda: cv2_gaussblur_slices(vol, 1.0)),
    ], repeats, max_abs, results)

    print("box2d 3x3 (per slice)", file=sys.stderr)
    run_group("box2d", [
        ("box2d 3x3 per slice", "scipy.ndimage.uniform_filter",
         lambda: per_slice(lambda a: ndimage.uniform_filter(a, 3), vol)),
        ("box2d 3x3 per slice", "cv2.blur" + T,
         lambda: per_slice(lambda a: cv2.blur(a, (3, 3), borderType=cv2.BORDER_REFLECT), vol)),
    ], repeats, max_abs, results)

    # (b) median (not used by xraypack; for completeness)
    for k in (3,) if args.quick else (3, 5):
        print(f"median2d {k}x{k} (per slice)", file=sys.stderr)
        run_group("median2d", [
            (f"median2d {k}x{k} per slice", "scipy.ndimage.median_filter",
             lambda: ndimage.median_filter(vol, size=(1, k, k), mode="nearest")),
            (f"median2d {k}x{k} per slice", "cv2.medianBlur" + T, lambda: per_slice(lambda a: cv2.medianBlur(a, k), vol)),
        ], repeats, max_abs, results)

    # (c) distance transform, of the binary at grey 0.5 after the sigma-0.7 smoothing
    binary = smooth(vol, 0.7, threads=threads) > 0.5
    sp = (VOXEL, VOXEL, VOXEL)
    print("edt3d", file=sys.stderr)
    d3 = run_group("edt3d", [
        ("edt3d", "xraypack distance_map (edt)" + T, lambda: distance_map(binary, sp, threads=threads)),
        ("edt3d", "edt.edt" + T, lambda: edt.edt(binary, anisotropy=sp, black_border=False,
                                                 parallel=threads).astype(np.float32)),
    ], repeats, max_abs, results)[0]
    b8 = binary.view(np.uint8)
    print("edt2d (per slice)", file=sys.stderr)
    run_group("edt2d", [
        ("edt2d per slice", "edt.edt" + T,
         lambda: per_slice(lambda a: edt.edt(a, anisotropy=sp[1:], black_border=False, parallel=threads), b8,
                           np.float32)),
        ("edt2d per slice", "cv2.distanceTransform PRECISE" + T,
         lambda: per_slice(lambda a: cv2.distanceTransform(a, cv2.DIST_L2, cv2.DIST_MASK_PRECISE), b8,
                           np.float32) * np.float32(VOXEL)),
        ("edt2d per slice", "cv2.distanceTransform MASK_5" + T,
         lambda: per_slice(lambda a: cv2.distanceTransform(a, cv2.DIST_L2, cv2.DIST_MASK_5), b8,
                           np.float32) * np.float32(VOXEL)),
    ], repeats, max_abs, results)
    # a 2-D per-slice distance as a stand-in for the 3-D one
    d2 = per_slice(lambda a: cv2.distanceTransform(a, cv2.DIST_L2, cv2.DIST_MASK_PRECISE), b8, np.float32)
    d2 *= np.float32(VOXEL)
    e = max_abs(d2, d3)
    results.append(dict(group="edt3d", operation="edt3d [2-D per slice instead]",
                        library="cv2.distanceTransform PRECISE" + T,
                        seconds=next(r["seconds"] for r in results[::-1] if "PRECISE" in r["library"]),
                        ref_seconds=next(r["seconds"] for r in results if r["group"] == "edt3d"),
                        max_abs_error=e))
    print(f"  2-D per-slice distance against the 3-D one: max abs error {e:.3g} mm", file=sys.stderr)
    del d2

    # (d) connected components of the core markers
    radius = estimate_radius(d3)
    level = CORE_LEVEL * radius
    print(f"label3d (cores distance > {level:.3f} mm)", file=sys.stderr)
    run_group("label3d", [
        ("label3d faces (core markers)", "xraypack core_markers (ndimage.label)", lambda: core_markers(d3, radius)[0]),
        ("label3d faces (core markers)", "skimage.measure.label", lambda: sk_label(d3 > level, connectivity=1)),
        ("label3d faces (core markers)", "cv2.connectedComponents per slice + z union" + T,
         lambda: cv2_label3d(d3 > level)),
        ("label3d faces (core markers) [2-D only]", "cv2.connectedComponents per slice" + T,
         lambda: cv2_label_slices(d3 > level, 4)[0]),
    ], repeats, label_diff, results)
    del d3
    print("label2d 8-connected (per slice of the binary)", file=sys.stderr)
    eight = np.ones((3, 3), bool)
    run_group("label2d", [
        ("label2d 8-conn per slice", "scipy.ndimage.label", lambda: label_slices_scipy(binary, eight)),
        ("label2d 8-conn per slice", "cv2.connectedComponents" + T, lambda: cv2_label_slices(binary, 8)[0]),
    ], repeats, label_diff, results)

    # --- output
    date = _dt.datetime.now(_dt.timezone.utc).replace(microsecond=0).isoformat()
    com, mach = commit(), machine()
    print(f"\n{'operation':<50} {'library':<50} {'seconds':>9} {'speed-up':>8} {'max_abs_error':>13}")
    for r in results:
        print(f"{r['operation']:<50} {r['library']:<50} {r['seconds']:9.4f} {r['ref_seconds'] / r['seconds']:8.2f} "
              f"{r['max_abs_error']:13.3g}")
    print("speed-up: the reference's (first row of the group) seconds over the row's")
    print(f"\n{desc}; {options}; {mach}; {com}")
    if not args.no_csv:
        new = not args.csv.exists()
        args.csv.parent.mkdir(parents=True, exist_ok=True)
        with open(args.csv, "a", newline="") as f:
            w = csv.writer(f)
            if new:
                w.writerow(CSV_COLUMNS)
            for r in results:
                w.writerow([date, com, mach, desc, options, r["operation"], r["library"], f"{r['seconds']:.5f}",
                            f"{r['max_abs_error']:.6g}"])
        print(f"appended {len(results)} rows to {args.csv}")
    return 0


def label_slices_scipy(mask, structure):
    from scipy import ndimage

    out = np.zeros(mask.shape, dtype=np.int32)
    n = 0
    for z in range(mask.shape[0]):
        lab, k = ndimage.label(mask[z], structure=structure)
        np.add(lab, n, out=out[z], where=lab > 0)
        n += k
    return out


if __name__ == "__main__":
    raise SystemExit(main())
