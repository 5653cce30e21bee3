"""3D pictures of rod packings and segmented labels, with PyVista.

Every rod is drawn as a cylinder with flat ends (``shape == 'cylinder'``) or a
capsule (``'spherocylinder'``) of its true length and diameter. All rods are
one mesh (:func:`rods_mesh`): the points of every rod are made at once from a
unit template, so 50000 rods are one actor, not 50000.

Rendering is off screen by default. On Linux the EGL render window is chosen
(``VTK_DEFAULT_OPENGL_WINDOW=vtkEGLRenderWindow``) so that no X server is
tried; it needs the system libraries ``libegl1`` and ``libgl1-mesa-dri``
(without them VTK may kill the process). :func:`probe_rendering` tries a tiny
render in a subprocess, so that callers can find out safely first.

Colours (``color_by``):

- ``'uz'``: ``|u_z|``, 0 for a horizontal rod, 1 for a vertical one (viridis);
- ``'direction'``: the axis as RGB, ``(|u_x|, |u_y|, |u_z|)``: a rod along x is
  red, along y green, along z blue;
- ``'height'``: the height ``z`` of the rod centre (plasma, 0 to H);
- ``'label'``: a categorical colour per rod id (or per value of a ``label``
  column when the table has one);
- any other per-rod column of the table (``table.columns``), as a scalar;
- ``'none'``: one colour.
"""

from __future__ import annotations

import contextlib
import os
import re
import subprocess
import sys
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .errors import InputError
from .outputs import atomic_file

if TYPE_CHECKING:
    from collections.abc import Sequence

    from numpy.typing import ArrayLike

    from .rodtable import RodTable

__all__ = [
    "rods_mesh", "save_rods_mesh", "MESH_SUFFIXES", "plot_rods", "render_png", "labels_mesh", "plot_labels", "render_labels_png",
    "probe_rendering", "require_rendering", "RenderingUnavailable", "CAMERAS", "COLOR_BY",
    "glyph_template", "glyph_size", "mesh_bytes", "auto_resolution", "set_camera",
]

#: Camera presets: direction from the focal point to the camera, and the view-up vector.
CAMERAS = {
    "oblique": ((0.55, -1.0, 0.6), (0.0, 0.0, 1.0)),
    "top": ((0.0, 0.0, 1.0), (0.0, 1.0, 0.0)),
    "side": ((0.0, -1.0, 0.0), (0.0, 0.0, 1.0)),
}
#: Built-in colourings (any per-rod column name of the table is accepted too).
COLOR_BY = ("uz", "direction", "height", "label", "none")
#: Bytes a rod mesh costs per point and per entry of its cell array, the mesh, its VTK copy and the
#: OpenGL buffers together (peak memory of renders of 196 rods at 400 and 1600 points around: 1090 bytes
#: per point around a cylinder, 4 points and 7 entries each).
BYTES_PER_POINT, BYTES_PER_ENTRY = 150, 70
#: Most points around a rod: a rod as wide as the largest window (8192 pixels) shows no more.
MAX_RESOLUTION = 4096
#: Rods whose centre is farther than this many scene diagonals from the scene are not drawn.
FAR = 10.0
_EGL = "vtkEGLRenderWindow"
_INSTALL_HINT = "on Debian/Ubuntu install the system packages libegl1 and libgl1-mesa-dri"


def _has_display() -> bool:
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")) or sys.platform in (
        "darwin", "win32")


# Without a display the only window that can work is EGL: choose it before vtk
# is imported, so that VTK never tries (and warns about) an X server.
if sys.platform.startswith("linux") and not _has_display():
    os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", _EGL)

import pyvista as pv  # noqa: E402


class RenderingUnavailable(RuntimeError):
    """Off-screen OpenGL rendering does not work on this machine (missing system libraries)."""


# ------------------------------------------------------------------ probing
_PROBE = """
import os, sys
if sys.platform.startswith("linux"):
    os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")
import vtkmodules.vtkRenderingOpenGL2
import vtkmodules.vtkRenderingCore as rc
import vtkmodules.vtkFiltersSources as fs
w = rc.vtkRenderWindow(); w.SetOffScreenRendering(1); w.SetSize(16, 16); w.SetMultiSamples(0)
r = rc.vtkRenderer(); w.AddRenderer(r)
s = fs.vtkSphereSource(); m = rc.vtkPolyDataMapper(); m.SetInputConnection(s.GetOutputPort())
a = rc.vtkActor(); a.SetMapper(m); r.AddActor(a)
w.Render()
print("ok", w.GetClassName())
"""
_probe_cache: tuple[bool, str] | None = None


def probe_rendering(*, timeout: float = 60.0, refresh: bool = False, env: dict | None = None) -> tuple[bool, str]:
    """Try a tiny off-screen render in a subprocess.

    A missing OpenGL/EGL library can make VTK kill the process (segmentation
    fault) rather than raise, so the attempt runs in a child process.

    Parameters
    ----------
    timeout : float, optional
        Seconds to wait for the child.
    refresh : bool, optional
        Probe again instead of returning the cached answer of this process.
    env : dict, optional
        Extra environment variables for the child (the answer is then not cached).

    Returns
    -------
    ok : bool
        Whether the child rendered.
    message : str
        The render window class on success, else why it failed and what to install.
    """
    global _probe_cache
    if _probe_cache is not None and not refresh and env is None:
        return _probe_cache
    try:
        proc = subprocess.run([sys.executable, "-c", _PROBE], capture_output=True, text=True,
                              timeout=timeout, env=None if env is None else {**os.environ, **env})
    except subprocess.TimeoutExpired:
        result = (False, f"a 16x16 off-screen render did not finish in {timeout:g} s; {_INSTALL_HINT}")
    else:
        if proc.returncode == 0 and proc.stdout.startswith("ok"):
            result = (True, proc.stdout.split()[-1])
        else:
            how = (f"was killed by signal {-proc.returncode}" if proc.returncode < 0
                   else f"failed with exit status {proc.returncode}")
            lines = [re.sub(r"\x1b\[[0-9;]*m", "", ln).strip() for ln in proc.stderr.splitlines()]
            lines = [ln.split("| ", 1)[-1] for ln in lines if ln]
            # After a crash the last words are VTK's guesses (OSMesa...); after an exception, its message.
            tail = f" ({lines[-1][:200]})" if lines and proc.returncode > 0 else ""
            result = (False, f"a 16x16 off-screen VTK render {how}{tail}; {_INSTALL_HINT}")
    if env is None:
        _probe_cache = result
    return result


def require_rendering() -> None:
    """Raise :class:`RenderingUnavailable` unless :func:`probe_rendering` succeeds."""
    ok, message = probe_rendering()
    if not ok:
        raise RenderingUnavailable(f"off-screen rendering does not work here: {message}")


@contextlib.contextmanager
def _window_env(off_screen: bool):
    """Choose the EGL window for off-screen plotters (VTK reads the variable per window)."""
    if not (off_screen and sys.platform.startswith("linux")) or "VTK_DEFAULT_OPENGL_WINDOW" in os.environ:
        yield
        return
    os.environ["VTK_DEFAULT_OPENGL_WINDOW"] = _EGL
    try:
        yield
    finally:
        os.environ.pop("VTK_DEFAULT_OPENGL_WINDOW", None)


# ------------------------------------------------------------------ glyphs
def glyph_template(shape: str, resolution: int) -> dict:
    """The unit rod of one shape, in its own frame (axis along the third coordinate).

    A template point ``(p1, p2, p3)`` with end sign ``s`` maps to
    ``c + a (p1 e1 + p2 e2 + p3 u) + s h u`` for a rod of centre ``c``, axis
    ``u``, radius ``a`` and half segment length ``h`` (``L/2`` for a cylinder,
    ``L/2 - a`` for a capsule), with ``e1, e2`` perpendicular to ``u``.

    Parameters
    ----------
    shape : {'cylinder', 'spherocylinder'}
        The rod shape.
    resolution : int
        Points around the circumference (>= 3).

    Returns
    -------
    dict
        ``points`` (P, 3), ``sign`` (P,), ``normals`` (P, 3), ``faces`` (flat
        VTK cell array of one glyph), ``n_cells``.
    """
    n = int(resolution)
    glyph_size(shape, n)  # the resolution checked
    t = 2 * np.pi * np.arange(n) / n
    ring = np.column_stack([np.cos(t), np.sin(t), np.zeros(n)])
    nxt = (np.arange(n) + 1) % n
    faces: list[np.ndarray] = []

    def quads(lo, hi):  # quads between two rings of n points starting at lo and hi
        i = np.arange(n)
        return np.column_stack([np.full(n, 4), lo + i, lo + nxt, hi + nxt, hi + i]).ravel()

    if shape == "cylinder":
        # Side rings (smooth normals) and cap rings (flat normals), 4n points.
        points = np.vstack([ring, ring, ring, ring])
        sign = np.repeat([-1.0, 1.0, -1.0, 1.0], n)
        cap_n = np.zeros((n, 3))
        normals = np.vstack([ring, ring, cap_n - [0, 0, 1], cap_n + [0, 0, 1]])
        faces.append(quads(0, n))
        faces.append(np.concatenate([[n], 2 * n + np.arange(n)[::-1]]))  # bottom, facing -u
        faces.append(np.concatenate([[n], 3 * n + np.arange(n)]))  # top, facing +u
    elif shape == "spherocylinder":
        m = max(2, n // 4)  # rings per hemisphere, equator included
        lat = 0.5 * np.pi * np.arange(m) / m
        rings = []
        for side in (-1.0, 1.0):
            r = np.cos(lat)[:, None, None] * ring[None]
            r[..., 2] = side * np.sin(lat)[:, None]
            rings.append(np.vstack([r.reshape(-1, 3), [[0, 0, side]]]))
        per = m * n + 1  # points per hemisphere, pole last
        points = np.vstack(rings)
        sign = np.repeat([-1.0, 1.0], per)
        normals = points.copy()
        faces.append(quads(0, per))  # the cylindrical side, between the two equators
        for h, side in ((0, -1), (per, 1)):
            for k in range(m - 1):
                lo, hi = h + k * n, h + (k + 1) * n
                faces.append(quads(lo, hi) if side > 0 else quads(hi, lo))
            pole, last = h + per - 1, h + (m - 1) * n
            i = np.arange(n)
            tri = [np.full(n, 3), last + i, last + nxt, np.full(n, pole)]
            if side < 0:
                tri = [tri[0], tri[2], tri[1], tri[3]]
            faces.append(np.column_stack(tri).ravel())
    else:
        raise InputError(f"shape: unknown rod shape {shape!r} (expected cylinder or spherocylinder)")
    faces = np.concatenate(faces).astype(np.int64)
    n_cells = int(np.count_nonzero(~_index_mask(faces)))
    return {"points": points, "sign": sign, "normals": normals, "faces": faces, "n_cells": n_cells}


def glyph_size(shape: str, resolution: int) -> tuple[int, int]:
    """Points and cell-array entries of one :func:`glyph_template`, computed without building it.

    Parameters
    ----------
    shape : {'cylinder', 'spherocylinder'}
        The rod shape (anything else counts as a cylinder).
    resolution : int
        Points around the circumference.

    Returns
    -------
    points, entries : int
        Points of the glyph and entries of its flat VTK cell array.

    Raises
    ------
    InputError
        If `resolution` is below 3 or above :data:`MAX_RESOLUTION`.
    """
    n = int(resolution)
    if n < 3:
        raise InputError(f"resolution: must be at least 3 points around a rod, got {resolution!r}")
    if n > MAX_RESOLUTION:
        raise InputError(f"resolution: at most {MAX_RESOLUTION} points around a rod (a rod as wide as the "
                         f"largest picture shows no more), got {resolution!r}")
    if shape == "spherocylinder":
        m = max(2, n // 4)
        return 2 * (m * n + 1), 5 * n + 2 * (5 * n * (m - 1) + 4 * n)
    return 4 * n, 5 * n + 2 * (n + 1)


def mesh_bytes(shape: str, resolution: int, n_rods: int) -> float:
    """Estimated peak memory of drawing `n_rods` rods at `resolution` (:data:`BYTES_PER_POINT`).

    Parameters
    ----------
    shape : {'cylinder', 'spherocylinder'}
        The rod shape.
    resolution : int
        Points around each rod.
    n_rods : int
        Number of rods.

    Returns
    -------
    float
        Bytes: the mesh, its VTK copy and the OpenGL buffers together.

    Raises
    ------
    InputError
        As :func:`glyph_size`.
    """
    points, entries = glyph_size(shape, resolution)
    return float(n_rods) * (points * BYTES_PER_POINT + entries * BYTES_PER_ENTRY)


def _check_finite_points(table) -> None:
    """InputError for a rod whose points would not fit float32 (the mesh's and the GPU's precision)."""
    reach = np.abs(table.centers).max(axis=1) + table.lengths
    bad = np.flatnonzero(~(reach < 0.5 * float(np.finfo(np.float32).max)))
    if bad.size:
        i = int(bad[0])
        c = ", ".join(f"{v:.3g}" for v in table.centers[i])
        raise InputError(f"rod table: {bad.size} rod(s) lie beyond the float32 range of a mesh (first: id "
                         f"{table.ids[i]} at x, y, z = {c} {table.units}); fix or remove them")


def _index_mask(faces: np.ndarray) -> np.ndarray:
    """True where a flat VTK cell array holds a point index (not a cell size)."""
    mask = np.ones(len(faces), dtype=bool)
    i = 0
    while i < len(faces):
        mask[i] = False
        i += int(faces[i]) + 1
    return mask


def _perpendicular_frames(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors perpendicular to each unit vector of `u` and to each other."""
    helper = np.zeros_like(u)
    use_y = np.abs(u[:, 0]) > 0.9
    helper[~use_y, 0] = 1.0
    helper[use_y, 1] = 1.0
    e1 = np.cross(u, helper)
    e1 /= np.linalg.norm(e1, axis=1)[:, None]
    return e1, np.cross(u, e1)


def auto_resolution(n_rods: int) -> int:
    """Points around each rod by default: 16 up to 10000 rods, 8 beyond (a rod is a few pixels wide then).

    Parameters
    ----------
    n_rods : int
        Number of rods drawn.

    Returns
    -------
    int
        16 or 8.
    """
    return 16 if n_rods <= 10000 else 8


def rods_mesh(table: RodTable, *, resolution: int | None = None, color_by: str = "uz",
              max_memory: int | None = None) -> "pv.PolyData":
    """All rods of a table as one surface mesh.

    Parameters
    ----------
    table : RodTable
        The rods (lengths in the table's units).
    resolution : int, optional
        Points around each rod's circumference (default :func:`auto_resolution`).
    max_memory : int, optional
        Bytes the mesh may take (:func:`mesh_bytes`; default: the memory
        available now); more is refused before anything is allocated.
    color_by : str, optional
        What the cell data ``'color'`` holds (see the module docstring): a
        scalar per cell, or RGB bytes (shape (C, 3)) for ``'direction'`` and
        ``'label'``.

    Returns
    -------
    pyvista.PolyData
        ``N * P`` points and ``N * C`` cells for a glyph of ``P`` points and
        ``C`` cells, in float32; point data ``'Normals'``, cell data
        ``'color'`` and ``'rod'`` (the row of the table each cell belongs to).

    Raises
    ------
    InputError
        A resolution below 3, a mesh larger than `max_memory`, or a rod
        beyond the float32 range.
    """
    from .memory import check_fits

    res = auto_resolution(table.n) if resolution is None else resolution
    check_fits(f"mesh of {table.n} rods at {res} points around", mesh_bytes(table.shape, res, table.n),
               max_memory=max_memory, hint="lower --resolution")
    _check_finite_points(table)
    tpl = glyph_template(table.shape, res)
    n, p = table.n, len(tpl["points"])
    u = table.axes
    if n == 0:
        return pv.PolyData()
    a = 0.5 * table.diameters
    h = table.segment_half_lengths()
    e1, e2 = _perpendicular_frames(u)
    basis = np.stack([e1, e2, u], axis=1).astype(np.float32)  # (N, 3 local, 3 world)
    f32 = np.float32
    # p = c + a (t1 e1 + t2 e2 + t3 u) + s h u for template point (t1, t2, t3) of end sign s;
    # broadcast multiply-adds over (N, P, 3) in float32 (the GPU's precision).
    t = tpl["points"].astype(f32)
    sh = tpl["sign"].astype(f32)[None, :, None] * h.astype(f32)[:, None, None]  # (N, P, 1)
    ae = [(a.astype(f32)[:, None] * basis[:, k])[:, None, :] for k in range(3)]  # a e_k, (N, 1, 3)
    pts = t[None, :, 0, None] * ae[0]
    pts += t[None, :, 1, None] * ae[1]
    pts += (t[None, :, 2, None] * ae[2])
    pts += sh * basis[:, None, 2, :]
    pts += table.centers.astype(f32)[:, None, :]
    tn = tpl["normals"].astype(f32)
    nrm = tn[None, :, 0, None] * basis[:, None, 0]
    nrm += tn[None, :, 1, None] * basis[:, None, 1]
    nrm += tn[None, :, 2, None] * basis[:, None, 2]
    faces1 = tpl["faces"]
    mask = _index_mask(faces1)
    faces = (faces1[None, :] + mask[None, :] * (np.arange(n, dtype=np.int64) * p)[:, None]).ravel()
    mesh = pv.PolyData(pts.reshape(-1, 3), faces=faces)
    mesh.point_data["Normals"] = nrm.reshape(-1, 3)
    mesh.point_data.active_normals_name = "Normals"
    mesh.cell_data["rod"] = np.repeat(np.arange(n), tpl["n_cells"])
    mesh.cell_data["color"] = np.repeat(_rod_colors(table, color_by), tpl["n_cells"], axis=0)
    mesh.field_data["cells_per_rod"] = [tpl["n_cells"]]
    return mesh


#: File types :func:`save_rods_mesh` writes (VTK XML PolyData, legacy VTK).
MESH_SUFFIXES = (".vtp", ".vtk")


def save_rods_mesh(table: RodTable, path: str | os.PathLike, *, resolution: int | None = None,
                   max_memory: int | None = None) -> Path:
    """Write all rods as one PolyData (``.vtp`` or ``.vtk``) for ParaView or PyVista.

    Needs no OpenGL. Besides the geometry of :func:`rods_mesh`, every cell
    carries its rod's data: ``id``, ``axis`` (3 components), ``length`` and
    ``diameter`` in the table's units, and every numeric extra column of the
    table (``quality``, ``label``...) under its own name.

    Parameters
    ----------
    table : RodTable
        The rods.
    path : path-like
        Ends in ``.vtp`` or ``.vtk``; written atomically.
    resolution : int, optional
        Points around each rod (default :func:`auto_resolution`).
    max_memory : int, optional
        As in :func:`rods_mesh`.

    Returns
    -------
    Path
        `path`.

    Raises
    ------
    InputError
        If `path` does not end in ``.vtp`` or ``.vtk``, as :func:`rods_mesh`,
        or if the file cannot be written.
    """
    path = Path(path)
    if path.suffix.lower() not in MESH_SUFFIXES:
        raise InputError(f"mesh {path}: expected a .vtp or .vtk file name")
    mesh = rods_mesh(table, resolution=resolution, color_by="none", max_memory=max_memory)
    if table.n:
        rod = np.asarray(mesh.cell_data["rod"])
        per_rod = {"id": table.ids, "axis": table.axes, "length": table.lengths, "diameter": table.diameters}
        per_rod.update({k: v for k, v in table.columns.items() if np.asarray(v).dtype.kind in "iuf"})
        for name, values in per_rod.items():
            mesh.cell_data[name] = np.asarray(values)[rod]
        del mesh.cell_data["color"]
    with atomic_file(path, what="mesh") as tmp:
        named = tmp.with_name(tmp.name + path.suffix.lower())
        try:
            mesh.save(str(named), binary=True)
            os.replace(named, tmp)
        finally:
            named.unlink(missing_ok=True)
    return path


def _label_rgb(values: np.ndarray) -> np.ndarray:
    from matplotlib import colormaps

    values = np.asarray(values)
    if values.dtype.kind not in "iub":
        raise InputError(f"label: expected integer labels, got dtype {values.dtype}")
    rgba = colormaps["tab20"](values.astype(np.int64) % 20)
    return (rgba[:, :3] * 255).round().astype(np.uint8)


def _rod_colors(table, color_by: str) -> np.ndarray:
    """One value (or RGB triple) per rod."""
    if color_by == "uz":
        return np.abs(table.axes[:, 2])
    if color_by == "direction":
        return (np.abs(table.axes) * 255).round().astype(np.uint8)
    if color_by == "height":
        return table.centers[:, 2].copy()
    if color_by == "label":
        return _label_rgb(np.asarray(table.columns.get("label", table.ids)))
    if color_by == "none":
        return np.zeros(table.n)
    if color_by in table.columns:
        col = np.asarray(table.columns[color_by])
        if col.dtype.kind not in "iufb":
            raise InputError(f"color_by: column {color_by!r} is not numeric")
        return col.astype(np.float64)
    choices = ", ".join(COLOR_BY + tuple(c for c in table.columns if c not in COLOR_BY))
    raise InputError(f"color_by: unknown colouring {color_by!r} (choose one of {choices})")


# ---------------------------------------------------------------- plotting
def _check_window_size(window_size) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in window_size)
    except (TypeError, ValueError):
        raise InputError(f"window_size: expected two integers (width, height), got {window_size!r}") from None
    if not (16 <= w <= 8192 and 16 <= h <= 8192):
        raise InputError(f"window_size: {w}x{h} is outside 16..8192 pixels")
    return w, h


def _new_plotter(off_screen: bool, window_size) -> "pv.Plotter":
    if not off_screen and not _has_display():
        raise InputError("show: no display here ($DISPLAY is not set); write a PNG instead")
    size = _check_window_size(window_size)
    with _window_env(off_screen):
        plotter = pv.Plotter(off_screen=off_screen, window_size=list(size))
    if off_screen:
        # Multi-sample anti-aliasing costs ~4x per frame in software GL; batch PNGs go without.
        plotter.ren_win.SetMultiSamples(0)
    plotter.set_background("white")
    return plotter


def _container_mesh(table, cutaway: bool, cut_y: float) -> "pv.PolyData":
    if table.is_periodic:
        box = pv.Box(bounds=_scene_bounds(table))
        return box.clip("-y", origin=(0, cut_y, 0)) if cutaway else box
    r, height = table.container_radius, table.container_height
    tube = pv.Cylinder(center=(0, 0, height / 2), direction=(0, 0, 1), radius=r, height=height,
                       resolution=96, capping=False)
    if cutaway:
        tube = tube.clip("-y", origin=(0, cut_y, 0))  # keep the far half, y >= 0
    return tube


def _scene_bounds(table) -> tuple[float, ...]:
    if table.is_periodic:  # the box [-S/2, S/2]^2 x [0, S]
        s = float(table.meta["box_size"])
        return (-s / 2, s / 2, -s / 2, s / 2, 0.0, s)
    r, height = table.container_radius, table.container_height
    return (-r, r, -r, r, 0.0, height)


def _drop_far(table, bounds):
    """`table` without the rods more than :data:`FAR` scene diagonals from `bounds`, with a warning."""
    import warnings

    b = np.asarray(bounds, dtype=float)
    centre = 0.5 * (b[0::2] + b[1::2])
    size = float(np.linalg.norm(b[1::2] - b[0::2])) or 1.0
    with np.errstate(over="ignore", invalid="ignore"):
        near = np.abs(table.centers - centre).max(axis=1, initial=0.0) <= FAR * size
    if near.all():
        return table
    i = int(np.flatnonzero(~near)[0])
    c = ", ".join(f"{v:.3g}" for v in table.centers[i])
    warnings.warn(f"{int((~near).sum())} of {table.n} rods lie more than {FAR:g} container sizes from the "
                  f"container and are not drawn (first: id {table.ids[i]} at x, y, z = {c} {table.units})",
                  stacklevel=3)
    return table.subset(near)


def set_camera(plotter: "pv.Plotter", bounds: Sequence[float], camera: str = "oblique") -> None:
    """Point the camera at the centre of `bounds` from a preset direction and fit the view.

    Parameters
    ----------
    plotter : pyvista.Plotter
        The plotter whose camera is set.
    bounds : (xmin, xmax, ymin, ymax, zmin, zmax)
        The scene's box (mm, or the table's units).
    camera : {'oblique', 'top', 'side'}
        The preset of :data:`CAMERAS`.

    Raises
    ------
    InputError
        If `camera` is not a preset.
    """
    if camera not in CAMERAS:
        raise InputError(f"camera: unknown preset {camera!r} (choose one of {', '.join(CAMERAS)})")
    direction, up = (np.asarray(v, dtype=float) for v in CAMERAS[camera])
    b = np.asarray(bounds, dtype=float)
    focal = 0.5 * (b[0::2] + b[1::2])
    size = float(np.linalg.norm(b[1::2] - b[0::2])) or 1.0
    plotter.camera_position = [tuple(focal + size * direction / np.linalg.norm(direction)),
                               tuple(focal), tuple(up)]
    plotter.reset_camera(bounds=tuple(b))


def plot_rods(table: RodTable, *, color_by: str = "uz", camera: str = "oblique", cutaway: bool = False,
              container: bool = True, window_size: tuple[int, int] = (800, 800), off_screen: bool = True,
              resolution: int | None = None, scalar_bar: bool = True,
              max_memory: int | None = None) -> "pv.Plotter":
    """A plotter with the rods of a table (one mesh) and the container.

    Parameters
    ----------
    table : RodTable
        The rods and their container.
    color_by : str, optional
        ``'uz'``, ``'direction'``, ``'height'``, ``'label'``, ``'none'`` or a
        per-rod column name (see the module docstring).
    camera : {'oblique', 'top', 'side'}, optional
        Camera preset; ``'side'`` looks along +y, ``'top'`` down along -z.
    cutaway : bool, optional
        Hide rods whose centre has ``y < 0`` and the near half of the
        container, to see inside.
    container : bool, optional
        Draw the container as a translucent tube (a periodic box as a box).
    window_size : (int, int), optional
        Width and height in pixels.
    off_screen : bool, optional
        False opens an interactive window on ``plotter.show()`` (needs a display).
    resolution : int, optional
        Points around each rod (default: 16 up to 10000 rods, 8 beyond).
    scalar_bar : bool, optional
        Show the colour bar for scalar colourings.
    max_memory : int, optional
        Bytes the rods' mesh may take (:func:`rods_mesh`).

    Returns
    -------
    pyvista.Plotter
        The plotter, camera set; not yet shown.

    Raises
    ------
    InputError
        An unknown `color_by` or `camera`, a bad `window_size`, or as :func:`rods_mesh`.

    Notes
    -----
    Rods whose centre lies more than :data:`FAR` scene diagonals from the
    container are left out with a warning: they would be far outside the
    picture, and one rod at 1e300 mm would blank it.
    """
    bounds = _scene_bounds(table)
    table = _drop_far(table, bounds)
    cut_y = 0.5 * (bounds[2] + bounds[3])  # the container axis, y = 0
    if cutaway:
        table = table.subset(table.centers[:, 1] >= cut_y)
    plotter = _new_plotter(off_screen, window_size)
    if table.n:
        mesh = rods_mesh(table, resolution=resolution, color_by=color_by, max_memory=max_memory)
        kw = dict(smooth_shading=True, show_scalar_bar=False)
        if color_by in ("direction", "label"):
            plotter.add_mesh(mesh, scalars="color", rgb=True, **kw)
        elif color_by == "none":
            plotter.add_mesh(mesh, color="#c8a060", **kw)
        else:
            if color_by == "uz":
                clim, cmap, title = (0.0, 1.0), "viridis", "|u_z|"
            elif color_by == "height":
                clim, cmap, title = (0.0, table.container_height), "plasma", f"z ({table.units})"
            else:
                col = mesh.cell_data["color"]
                clim, cmap, title = (float(col.min()), float(col.max()) or 1.0), "viridis", color_by
            plotter.add_mesh(mesh, scalars="color", cmap=cmap, clim=clim, **kw)
            if scalar_bar:
                plotter.add_scalar_bar(title=title + "\n", color="black", vertical=True, position_x=0.86,
                                       position_y=0.3, height=0.4, width=0.08, n_labels=5, fmt="%.3g",
                                       title_font_size=16, label_font_size=14)
    if container:
        plotter.add_mesh(_container_mesh(table, cutaway, cut_y), color="#7fa7d9", opacity=0.15,
                         show_edges=False, lighting=True)
    set_camera(plotter, bounds, camera)
    return plotter


def _save_png(plotter: "pv.Plotter", path) -> Path:
    from PIL import Image

    path = Path(path)
    if path.suffix.lower() != ".png":
        raise InputError(f"image {path}: expected a .png file name")
    with atomic_file(path, what="image") as tmp:
        img = plotter.screenshot(None, return_img=True)
        Image.fromarray(np.ascontiguousarray(img)).save(tmp, format="PNG")
    return path


def render_png(table: RodTable, path: str | os.PathLike, **kwargs) -> Path:
    """Render the rods of a table off screen to a PNG file (written atomically).

    Parameters
    ----------
    table : RodTable
        The rods and their container.
    path : path-like
        A ``.png`` file name.
    **kwargs
        Options of :func:`plot_rods` (``off_screen`` is forced on).

    Returns
    -------
    Path
        `path`.

    Raises
    ------
    RenderingUnavailable
        When a subprocess probe shows that off-screen rendering would crash.
    InputError
        If `path` is not a ``.png`` name, or as :func:`plot_rods`.
    """
    kwargs["off_screen"] = True
    require_rendering()
    plotter = plot_rods(table, **kwargs)
    try:
        return _save_png(plotter, path)
    finally:
        plotter.close()


# ------------------------------------------------------------------ labels
def _label_image(labels, voxel_size, origin_mm, region_mm):
    from .volume import check_voxel_size

    labels = np.asarray(labels)
    if labels.ndim != 3:
        raise InputError(f"labels: expected a 3D label volume (z, y, x), got shape {labels.shape}")
    if labels.dtype.kind not in "iub":
        raise InputError(f"labels: expected integer labels, got dtype {labels.dtype}")
    dz, dy, dx = check_voxel_size(voxel_size)
    origin = np.asarray(origin_mm, dtype=float).reshape(-1)
    if origin.shape != (3,) or not np.all(np.isfinite(origin)):
        raise InputError(f"origin_mm: expected three finite numbers (z0, y0, x0), got {origin_mm!r}")
    spacing = np.array([dz, dy, dx])
    lo = np.zeros(3, dtype=int)
    hi = np.array(labels.shape)
    if region_mm is not None:
        reg = np.asarray(region_mm, dtype=float)
        if reg.shape != (3, 2):
            raise InputError(f"region_mm: expected ((zmin, zmax), (ymin, ymax), (xmin, xmax)), got {region_mm!r}")
        # voxel k has its centre at origin + (k + 0.5) * spacing
        lo = np.clip(np.ceil((reg[:, 0] - origin) / spacing - 0.5), 0, hi).astype(int)
        hi = np.clip(np.floor((reg[:, 1] - origin) / spacing - 0.5) + 1, 0, hi).astype(int)
        if np.any(hi <= lo):
            raise InputError(f"region_mm: {region_mm!r} contains no voxel of the label volume")
    crop = labels[lo[0]:hi[0], lo[1]:hi[1], lo[2]:hi[2]]
    centre0 = origin + (lo + 0.5) * spacing  # (z, y, x) of the first voxel centre
    image = pv.ImageData(dimensions=crop.shape[::-1], spacing=tuple(spacing[::-1]),
                         origin=tuple(centre0[::-1]))
    image.point_data["labels"] = np.ascontiguousarray(crop).ravel(order="C")
    return image


def labels_mesh(labels: ArrayLike, voxel_size: float | tuple[float, float, float], *,
                origin_mm: tuple[float, float, float] = (0.0, 0.0, 0.0),
                region_mm: Sequence[Sequence[float]] | None = None, select: Sequence[int] | None = None,
                smoothing: bool = True) -> "pv.PolyData":
    """Surfaces of the segmented objects of a label volume, in mm.

    Voxel ``(k, j, i)`` has its centre at ``(z0 + (k + 0.5) dz, y0 + (j + 0.5) dy,
    x0 + (i + 0.5) dx)``; the surfaces come from VTK's surface nets
    (:meth:`pyvista.ImageData.contour_labels`), between every pair of labels and
    between labels and background.

    Parameters
    ----------
    labels : (nz, ny, nx) array of int
        0 is background.
    voxel_size : float or (dz, dy, dx)
        In mm.
    origin_mm : (z0, y0, x0), optional
        Corner of voxel (0, 0, 0) in the container frame.
    region_mm : ((zmin, zmax), (ymin, ymax), (xmin, xmax)), optional
        Only voxels whose centre is inside this box.
    select : sequence of int, optional
        Only these labels.
    smoothing : bool, optional
        Smooth the voxel staircase.

    Returns
    -------
    pyvista.PolyData
        Cell data ``'label'``: the label each polygon bounds.

    Raises
    ------
    InputError
        Labels that are not a 3-D integer volume, a bad voxel size, origin
        or region, or a region without labelled voxels.
    """
    image = _label_image(labels, voxel_size, origin_mm, region_mm)
    if not np.any(image.point_data["labels"]):
        raise InputError("labels: the region holds no labelled voxel")
    surf = image.contour_labels("all", select_inputs=None if select is None else list(select),
                                smoothing=smoothing, pad_background=True)
    pairs = np.asarray(surf.cell_data["boundary_labels"]).reshape(-1, 2)
    surf.cell_data["label"] = np.where(pairs[:, 0] > 0, pairs[:, 0], pairs[:, 1])
    return surf


def plot_labels(labels: ArrayLike, voxel_size: float | tuple[float, float, float], *,
                origin_mm: tuple[float, float, float] = (0.0, 0.0, 0.0),
                region_mm: Sequence[Sequence[float]] | None = None, select: Sequence[int] | None = None,
                camera: str = "oblique", window_size: tuple[int, int] = (800, 800),
                off_screen: bool = True) -> "pv.Plotter":
    """A plotter with the label surfaces of :func:`labels_mesh`, one colour per label.

    Parameters
    ----------
    labels : (nz, ny, nx) array of int
        0 is background.
    voxel_size : float or (dz, dy, dx)
        In mm.
    origin_mm, region_mm, select
        As in :func:`labels_mesh`.
    camera : {'oblique', 'top', 'side'}, optional
        Camera preset.
    window_size : (int, int), optional
        Width and height in pixels.
    off_screen : bool, optional
        False opens an interactive window on ``plotter.show()`` (needs a display).

    Returns
    -------
    pyvista.Plotter
        The plotter, camera set on the surfaces; not yet shown.

    Raises
    ------
    InputError
        As :func:`labels_mesh`, or an unknown `camera`.
    """
    surf = labels_mesh(labels, voxel_size, origin_mm=origin_mm, region_mm=region_mm, select=select)
    plotter = _new_plotter(off_screen, window_size)
    surf.cell_data["rgb"] = _label_rgb(surf.cell_data["label"])
    plotter.add_mesh(surf, scalars="rgb", rgb=True, smooth_shading=False)
    set_camera(plotter, surf.bounds, camera)
    return plotter


def render_labels_png(labels: ArrayLike, voxel_size: float | tuple[float, float, float],
                      path: str | os.PathLike, **kwargs) -> Path:
    """Render the label surfaces of :func:`plot_labels` off screen to a PNG file.

    Parameters
    ----------
    labels : (nz, ny, nx) array of int
        0 is background.
    voxel_size : float or (dz, dy, dx)
        In mm.
    path : path-like
        A ``.png`` file name; written atomically.
    **kwargs
        Options of :func:`plot_labels` (``off_screen`` is forced on).

    Returns
    -------
    Path
        `path`.

    Raises
    ------
    RenderingUnavailable
        When a subprocess probe shows that off-screen rendering would crash.
    InputError
        If `path` is not a ``.png`` name, or as :func:`plot_labels`.
    """
    kwargs["off_screen"] = True
    require_rendering()
    plotter = plot_labels(labels, voxel_size, **kwargs)
    try:
        return _save_png(plotter, path)
    finally:
        plotter.close()
