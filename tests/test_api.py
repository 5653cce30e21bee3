"""The notebook API: lazy top-level names, paths in, the voxel grid, napari layers, the labels' voxel size."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from scipy import ndimage

import xraypack as xp
from conftest import ROOT
from xraypack.errors import InputError
from xraypack.rodtable import RodTable

VS = 0.1
#: The container axis given to the segmentation, mm from the volume corner (x, y): off the
#: volume's middle (3.0, 3.0), so the found frame is the rendered one shifted by (-1.0, +0.5).
CENTER = (2.0, 3.5)


def _run(code: str) -> str:
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    return r.stdout


def test_import_is_lazy_and_names_resolve_in_any_order():
    loaded = _run("import sys, xraypack; print(sorted(m for m in sys.modules if m.split('.')[0] in "
                  "('xraypack', 'numpy', 'logging')))")
    assert loaded.split() == ["['xraypack']"]
    # xp.analyse is the function's behaviour whether the sub-package was imported first or not
    for first in ("", "import xraypack.analyse.fits; "):
        out = _run(first + "import xraypack as xp, inspect; from xraypack.samples import DEMO; "
                   "a = xp.analyse(xp.read_rod_table(DEMO.rods), n_boot=0); "
                   "print(type(a).__name__, list(inspect.signature(xp.analyse).parameters)[0], "
                   "xp.analyse.analyse.__module__)")
        assert out.split() == ["Analysis", "table", "xraypack.analyse.analysis"]
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        xp.nope  # noqa: B018
    assert {"read_volume", "segment_volume", "analyse", "read_rod_table", "RodTable", "voxel_grid",
            "napari_layers"} <= set(dir(xp))


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    """Two rods rendered on a known grid, segmented with an off-centre axis and a label TIFF."""
    from xraypack.synth import render_volume, resolve_grid
    from xraypack.volume import write_volume

    truth = RodTable(centers=[[0, 0, 1.0], [0, 0, 2.5]], axes=[[1, 0, 0.1], [0, 1, 0]], lengths=[4.0, 4.0],
                     diameters=[1.0, 1.0], shape="cylinder", container_radius=3, container_height=4,
                     source="synthetic")
    shape = (40, 60, 60)
    frac = render_volume(truth, voxel_size=VS, shape=shape).data
    grey = (1000 + 2000 * ndimage.gaussian_filter(frac, 1.0)).astype(np.uint16)
    folder = tmp_path_factory.mktemp("scene")
    write_volume(folder / "v.tif", grey, voxel_size=VS)
    res = xp.segment_volume(str(folder / "v.tif"), container_center=CENTER, container_radius=5.0,
                            labels=folder / "labels.tif")
    return truth, resolve_grid(truth, VS, shape, None), grey, res, folder


def test_a_path_is_segmented_as_its_volume(scene):
    truth, _, grey, res, folder = scene
    again = xp.segment_volume(xp.read_volume(folder / "v.tif"), container_center=CENTER, container_radius=5.0)
    np.testing.assert_array_equal(res.table.centers, again.table.centers)
    assert res.report["voxel_size"] == [VS] * 3 and res.table.n == 2
    np.save(folder / "v.npy", grey)  # no voxel size in the file: one line naming it, before any work
    with pytest.raises(InputError, match="v.npy"):
        xp.segment_volume(folder / "v.npy")


def test_voxel_grid_maps_the_found_rods_onto_the_rendered_voxels(scene):
    truth, render_grid, _, res, _ = scene
    grid = xp.voxel_grid(res)
    assert grid.shape == render_grid.shape and grid.voxel_size == (VS,) * 3
    # the found frame is the rendered one moved to the given axis
    shift = np.array([CENTER[0] - 3.0, CENTER[1] - 3.0, 0.0])
    order = np.argsort(res.table.centers[:, 2])
    found = res.table.centers[order]
    np.testing.assert_allclose(found, truth.centers - shift, atol=0.05)
    # the same voxels, through either grid
    np.testing.assert_allclose(grid.to_index(found), render_grid.to_index(truth.centers), atol=0.5)
    # the labels' voxel centroids, mapped to mm, are the rods' centres
    labels = res.table.columns["label"][order]
    kji = np.array(ndimage.center_of_mass(res.labels > 0, res.labels, labels))
    np.testing.assert_allclose(grid.to_mm(kji), found, atol=0.5 * VS)


def test_voxel_grid_of_a_sample_table_matches_its_true_labels():
    import tifffile

    from xraypack.samples import SAMPLE_ALPHA4_LABELS, SAMPLE_ALPHA4_RODS

    t = xp.read_rod_table(SAMPLE_ALPHA4_RODS)
    grid = xp.voxel_grid(t)
    lab = tifffile.imread(SAMPLE_ALPHA4_LABELS)
    assert grid.shape == lab.shape and grid.voxel_size == (0.4,) * 3
    cen = np.array(ndimage.center_of_mass(lab > 0, lab, np.arange(1, t.n + 1)))
    err = np.linalg.norm(grid.to_mm(cen) - t.centers, axis=1)
    assert err.max() < 0.3 * 0.4, err.max()  # half a voxel off would be 0.2 mm or more
    with pytest.raises(InputError, match="no volume_shape metadata"):
        xp.voxel_grid(RodTable(centers=[[0, 0, 1]], axes=[[0, 0, 1]], lengths=[1], diameters=[0.5],
                               shape="cylinder", container_radius=1, container_height=2, source="scan"))


def test_cli_table_records_the_grid_and_the_labels_carry_the_voxel_size(scene, tmp_path):
    import tifffile

    from xraypack.cli import main

    *_, res, folder = scene
    assert main(["segment", str(folder / "v.tif"), "-o", str(tmp_path / "r.csv"), "--container-center",
                 f"{CENTER[0]},{CENTER[1]}", "--container-radius", "5", "--labels", str(tmp_path / "l.tif"),
                 "--chunk-size", "20", "-q"]) == 0
    assert xp.voxel_grid(xp.read_rod_table(tmp_path / "r.csv")) == xp.voxel_grid(res)
    for path in (folder / "labels.tif", tmp_path / "l.tif"):  # one slab, and slab by slab
        with tifffile.TiffFile(path) as tif:
            ij = tif.imagej_metadata
            xres = tif.pages[0].tags["XResolution"].value
            yres = tif.pages[0].tags["YResolution"].value
        assert ij["spacing"] == pytest.approx(VS) and ij["unit"] == "mm"
        assert xres[0] / xres[1] == pytest.approx(1 / VS) and yres[0] / yres[1] == pytest.approx(1 / VS)
        back = xp.read_volume(path)
        assert back.voxel_size == pytest.approx((VS,) * 3) and back.voxel_size_source == "metadata"
        assert int(back.data.max()) == 2


def test_napari_layers_without_napari(scene):
    truth, _, grey, res, _ = scene
    layers = xp.napari_layers(res, grey)
    assert "napari" not in sys.modules
    assert [kind for _, _, kind in layers] == ["image", "labels", "vectors"]
    assert all(kw["scale"] == (VS,) * 3 for _, kw, _ in layers)
    assert layers[0][0] is grey and layers[1][0] is res.labels
    vec, kw, _ = layers[2]
    assert vec.shape == (2, 2, 3)
    np.testing.assert_allclose(np.linalg.norm(vec[:, 1] * VS, axis=1), res.table.lengths, rtol=1e-12)
    # each vector's middle is its rod's label centroid (voxel indices)
    mid = vec[:, 0] + 0.5 * vec[:, 1]
    cen = np.array(ndimage.center_of_mass(res.labels > 0, res.labels, res.table.columns["label"]))
    np.testing.assert_allclose(mid, cen, atol=0.5)
    assert list(kw["features"]["length"]) == list(res.table.lengths)
    # in the container frame, the world coordinates of the middle are the table's (z, y, x)
    _, kw2, _ = xp.napari_layers(res, container_frame=True)[-1]
    world = mid * np.asarray(kw2["scale"]) + np.asarray(kw2["translate"])
    np.testing.assert_allclose(world, res.table.centers[:, ::-1], atol=1e-9)
    with pytest.raises(InputError, match="shape"):
        xp.napari_layers(res, grey[:-1])


def test_docs_example_runs():
    pytest.importorskip("pandas")
    r = subprocess.run([sys.executable, str(ROOT / "docs" / "notebook_example.py")], cwd=ROOT,
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    assert "196 rods found, 196 true" in r.stdout  # the alpha = 4 sample has 196 rods
    assert "segment: table" in r.stderr  # the stage lines, through logging


#: Modules whose public functions carry numpydoc Parameters and Returns (or Yields) sections.
DOCUMENTED_MODULES = (
    "sim/__init__.py", "sim/contacts.py", "sim/energy.py", "sim/geometry.py", "sim/loops.py",
    "sim/minimise.py", "sim/neighbours.py", "sim/protocol.py", "sim/scene.py",
    "xraypack/analyse/boundary.py", "xraypack/analyse/checks.py", "xraypack/analyse/fits.py",
    "xraypack/analyse/greyclip.py", "xraypack/analyse/greylevels.py", "xraypack/analyse/greyphi.py",
    "xraypack/analyse/uncertainty.py", "xraypack/analyse/profiles.py", "xraypack/analyse/geometry.py",
    "xraypack/analyse/window.py",
    "xraypack/commands/demo.py", "xraypack/commands/fit.py", "xraypack/commands/render.py",
    "xraypack/commands/roundtrip.py", "xraypack/commands/simulate.py", "xraypack/commands/sweep.py",
    "xraypack/commands/profiles.py", "xraypack/commands/segment.py",
    "xraypack/cli.py", "xraypack/demo.py", "xraypack/figures/__init__.py", "xraypack/figures/fits.py",
    "xraypack/figures/greyphi.py", "xraypack/figures/profiles.py", "xraypack/figures/segcheck.py",
    "xraypack/memory.py", "xraypack/outputs.py", "xraypack/parallel.py", "xraypack/render.py",
    "xraypack/report.py", "xraypack/samples.py", "xraypack/sweep.py", "xraypack/volume.py",
    "xraypack/viewers.py", "xraypack/frame.py", "xraypack/logs.py", "xraypack/rodtable.py",
    "xraypack/readers/__init__.py", "xraypack/readers/common.py", "xraypack/readers/hdf5.py",
    "xraypack/readers/metaimage.py", "xraypack/readers/npy.py", "xraypack/readers/nrrd.py",
    "xraypack/readers/slices.py", "xraypack/readers/tiff.py", "xraypack/readers/zarrstore.py",
    "xraypack/compare.py", "xraypack/commands/synth.py",
    "xraypack/segment/binarise.py", "xraypack/segment/clock.py", "xraypack/segment/container.py",
    "xraypack/segment/distance.py", "xraypack/segment/edgefit.py", "xraypack/segment/flood.py",
    "xraypack/segment/geometry.py", "xraypack/segment/greycheck.py", "xraypack/segment/labelfile.py",
    "xraypack/segment/material.py", "xraypack/segment/orient.py", "xraypack/segment/phase.py",
    "xraypack/segment/relabel.py", "xraypack/segment/roi.py", "xraypack/segment/source.py",
    "xraypack/segment/surfaces.py", "xraypack/segment/topcut.py",
    "xraypack/segment/markers.py", "xraypack/segment/options.py", "xraypack/segment/repair.py",
    "xraypack/segment/slabs.py", "xraypack/segment/survey.py", "xraypack/segment/table.py",
    "xraypack/segment/hintcheck.py", "xraypack/segment/axisfit.py", "xraypack/segment/containerblur.py",
    "xraypack/synth/__init__.py", "xraypack/synth/ct.py", "xraypack/synth/grid.py", "xraypack/synth/projection.py",
    "xraypack/synth/_kernels.py", "xraypack/synth/rasterise.py",
)


def _own_nodes(func):
    """The nodes of `func`'s body, without those of functions, lambdas and classes defined inside it."""
    import ast

    todo = list(ast.iter_child_nodes(func))
    while todo:
        node = todo.pop()
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda, ast.ClassDef)):
            continue
        yield node
        todo.extend(ast.iter_child_nodes(node))


def _numpydoc_problems(source: str) -> list[str]:
    """What the public module-level functions of `source` lack: Parameters, Returns/Yields, a parameter."""
    import ast
    import re

    def section(doc, name):
        m = re.search(rf"^{name}\n-{{{len(name)}}}\n(.*?)(?=^\S[^\n]*\n-{{3,}}\n|\Z)", doc, re.M | re.S)
        return None if m is None else m.group(1)

    problems = []
    for node in ast.parse(source).body:
        if not isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) or node.name.startswith("_"):
            continue
        doc = ast.get_docstring(node) or ""
        a = node.args
        names = [x.arg for x in a.posonlyargs + a.args + a.kwonlyargs if x.arg not in ("self", "cls")]
        star = [x.arg for x in (a.vararg, a.kwarg) if x is not None]
        params = section(doc, "Parameters")
        if (names or star) and params is None:
            problems.append(f"{node.name}: no Parameters section")
        for name in names:
            if params is not None and not re.search(rf"^(\w+, )*{name}(, \w+)*( :|$)", params, re.M):
                problems.append(f"{node.name}: parameter {name} not in Parameters")
        own = list(_own_nodes(node))
        gives = any(isinstance(n, ast.Return) and n.value is not None
                    and not (isinstance(n.value, ast.Constant) and n.value.value is None) for n in own)
        gives |= any(isinstance(n, (ast.Yield, ast.YieldFrom)) for n in own)
        if gives and section(doc, "Returns") is None and section(doc, "Yields") is None:
            problems.append(f"{node.name}: returns a value but has no Returns or Yields section")
    return problems


def test_the_numpydoc_check_finds_what_is_missing():
    bad = ('def f(x, *, y=1):\n    """F.\n\n    Parameters\n    ----------\n    x : int\n        X.\n    """\n'
           '    return x + y\n\n'
           'def g():\n    """G."""\n    yield 1\n\n'
           'def h(z):\n    """H."""\n    def inner():\n        return 1\n\n'
           'def _private(w):\n    return w\n')
    assert _numpydoc_problems(bad) == ["f: parameter y not in Parameters",
                                       "f: returns a value but has no Returns or Yields section",
                                       "g: returns a value but has no Returns or Yields section",
                                       "h: no Parameters section"]


@pytest.mark.parametrize("path", DOCUMENTED_MODULES)
def test_public_functions_have_numpydoc_parameters_and_returns(path):
    assert _numpydoc_problems((ROOT / path).read_text()) == []
