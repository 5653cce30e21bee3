"""The rod table: the one format written by the scan pipeline and the simulator.

A rod table is a CSV file with ``# key: value`` metadata lines first
(``docs/rod-table.md``). This module is the only place that parses or
writes it. :class:`RodTable` holds the rods as arrays and the container and
metadata as fields.

Examples
--------
>>> import numpy as np
>>> t = RodTable(centers=[[0, 0, 5.0]], axes=[[0, 0, 1.0]], lengths=[8.0],
...              diameters=[1.0], shape="cylinder", container_radius=3.0,
...              container_height=10.0, source="synthetic")
>>> round(float(t.volumes()[0]), 6)
6.283185
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field, replace
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .errors import InputError
from .outputs import atomic_file

if TYPE_CHECKING:
    import pandas
    from numpy.typing import ArrayLike

__all__ = ["RodTable", "read_rod_table", "canonical_axes", "check_rows", "SHAPES", "SOURCES"]

HEADER = "# xraypack rod table v1"
SHAPES = ("cylinder", "spherocylinder")
SOURCES = ("scan", "simulation", "synthetic")
COLUMNS = ("id", "x", "y", "z", "ux", "uy", "uz", "length", "diameter")
REQUIRED_KEYS = ("shape", "units", "container_radius", "container_height", "source")
#: Metadata keys with a numeric value, parsed to float on read.
FLOAT_KEYS = ("container_radius", "container_height", "top_cut", "alpha", "phi", "box_size")


def canonical_axes(axes: ArrayLike) -> np.ndarray:
    """Normalise rod axes and fix their sign.

    The sign is chosen so that ``uz >= 0``; for ``uz == 0``, ``ux > 0``; for
    ``uz == ux == 0``, ``uy > 0`` (``docs/rod-table.md``).

    Parameters
    ----------
    axes : (N, 3) array_like
        Axis vectors of any non-zero length.

    Returns
    -------
    (N, 3) ndarray of float64
        Unit vectors with the canonical sign.
    """
    u = np.array(axes, dtype=np.float64, copy=True).reshape(-1, 3)
    norm = np.linalg.norm(u, axis=1)
    if np.any(~np.isfinite(norm)) or np.any(norm == 0):
        bad = int(np.flatnonzero(~np.isfinite(norm) | (norm == 0))[0])
        raise InputError(f"axes: rod at index {bad} has a zero-length or non-finite axis")
    # Leave axes that are already unit (to rounding) untouched, so that a
    # write/read round trip is exact to the last bit.
    renorm = np.abs(norm - 1.0) > 4 * np.finfo(np.float64).eps
    u[renorm] /= norm[renorm, None]
    flip = (u[:, 2] < 0) | ((u[:, 2] == 0) & (u[:, 0] < 0)) | (
        (u[:, 2] == 0) & (u[:, 0] == 0) & (u[:, 1] < 0)
    )
    u[flip] *= -1.0
    # -0.0 would print as "-0.0": make the zero components positive.
    u += 0.0
    return u


def _num(v) -> str:
    """A number as Python prints a float (``-12.8``, ``nan``), whatever its numpy type."""
    return repr(float(v))


def check_rows(centers: np.ndarray, axes: np.ndarray, lengths: np.ndarray, diameters: np.ndarray, shape: str,
               where: str, rows: Sequence[str] | None = None) -> None:
    """Raise :class:`InputError` naming the first rod that is not a valid rod.

    Parameters
    ----------
    centers, axes : (N, 3) ndarray
        Rod centres (table units) and axes (any non-zero length).
    lengths, diameters : (N,) ndarray
        Rod lengths and diameters (table units).
    shape : {'cylinder', 'spherocylinder'}
        The rod shape (a spherocylinder may not be shorter than its diameter).
    where : str
        How the table is named in the message.
    rows : sequence of str, optional
        How each rod is named; default ``'rod at index i'`` (from 0).

    Raises
    ------
    InputError
        A non-finite value, a zero-length axis, a length or diameter that is not
        positive, a spherocylinder shorter than its diameter.
    """
    def name(i) -> str:
        return str(rows[i]) if rows is not None else f"rod at index {i}"

    arrays = {
        "x": centers[:, 0], "y": centers[:, 1], "z": centers[:, 2],
        "ux": axes[:, 0], "uy": axes[:, 1], "uz": axes[:, 2], "length": lengths, "diameter": diameters,
    }
    for col, arr in arrays.items():
        bad = np.flatnonzero(~np.isfinite(arr))
        if bad.size:
            raise InputError(f"{where}: {name(bad[0])}: {col} is {_num(arr[bad[0]])}, not a finite number")
    checks = [
        (np.linalg.norm(axes, axis=1) == 0, lambda i: "the axis (ux, uy, uz) has zero length"),
        (~(lengths > 0), lambda i: f"length {_num(lengths[i])} is not positive"),
        (~(diameters > 0), lambda i: f"diameter {_num(diameters[i])} is not positive"),
    ]
    if shape == "spherocylinder":
        checks.append((lengths < diameters, lambda i: f"spherocylinder length {_num(lengths[i])} is shorter "
                       f"than its diameter {_num(diameters[i])}"))
    first = [(int(np.flatnonzero(bad)[0]), k) for k, (bad, _) in enumerate(checks) if bad.any()]
    if first:
        i, k = min(first)
        raise InputError(f"{where}: {name(i)}: {checks[k][1](i)}")


@dataclass
class RodTable:
    """Rods of one packing and the container they are in.

    Parameters
    ----------
    centers : (N, 3) array_like
        Rod centres (x, y, z) in `units`, container frame: origin on the axis
        at the inner floor, z up.
    axes : (N, 3) array_like
        Rod axis directions; normalised and sign-canonicalised on creation.
    lengths : (N,) array_like
        End-to-end lengths (a spherocylinder's caps included).
    diameters : (N,) array_like
        Rod diameters ``2a``.
    shape : {'cylinder', 'spherocylinder'}
    container_radius, container_height : float
        Inner radius and the height that packing fractions refer to.
    source : {'scan', 'simulation', 'synthetic'}
    units : str, optional
        Length unit of every position and size (default ``'mm'``).
    ids : (N,) array_like of int, optional
        Rod ids; ``0 .. N-1`` by default.
    meta : dict, optional
        Further metadata (``voxel_size``, ``top_cut``, ``seed``, ``alpha``,
        ``phi``, ...). Values are kept as given and written with ``str``
        (floats with ``repr``).
    columns : dict of str to (N,) array, optional
        Further per-rod columns (quality flags, labels), written after the
        contract's columns.
    """

    centers: np.ndarray
    axes: np.ndarray
    lengths: np.ndarray
    diameters: np.ndarray
    shape: str
    container_radius: float
    container_height: float
    source: str
    units: str = "mm"
    ids: np.ndarray | None = None
    meta: dict = field(default_factory=dict)
    columns: dict = field(default_factory=dict)

    def __post_init__(self):
        self.centers = np.asarray(self.centers, dtype=np.float64).reshape(-1, 3)
        n = len(self.centers)
        self.axes = np.asarray(self.axes, dtype=np.float64).reshape(-1, 3)
        self.lengths = np.asarray(self.lengths, dtype=np.float64).reshape(-1)
        self.diameters = np.asarray(self.diameters, dtype=np.float64).reshape(-1)
        if self.ids is None:
            self.ids = np.arange(n, dtype=np.int64)
        self.ids = np.asarray(self.ids, dtype=np.int64).reshape(-1)
        for name in ("axes", "lengths", "diameters", "ids"):
            if len(getattr(self, name)) != n:
                raise InputError(
                    f"rod table: {name} has {len(getattr(self, name))} rows, centers has {n}"
                )
        self.columns = {k: np.asarray(v).reshape(-1) for k, v in self.columns.items()}
        for k, v in self.columns.items():
            if len(v) != n:
                raise InputError(f"rod table: column {k!r} has {len(v)} rows, centers has {n}")
        self.container_radius = float(self.container_radius)
        self.container_height = float(self.container_height)
        self.meta = dict(self.meta)
        self.validate()
        self.axes = canonical_axes(self.axes) if n else np.zeros((0, 3))

    def __repr__(self) -> str:
        """One line: the counts, the rods' shape and source, the container (not the arrays)."""
        u = self.units
        box = (f"periodic box {self.container_height:.4g} {u}" if self.is_periodic else
               f"container R {self.container_radius:.4g} {u}, H {self.container_height:.4g} {u}")
        extra = f", columns {', '.join(self.columns)}" if self.columns else ""
        return f"RodTable({self.n} {self.shape}s from {self.source}, {box}{extra})"

    # ------------------------------------------------------------------ checks
    def validate(self, where: str = "rod table", *, rows: Sequence[str] | None = None) -> None:
        """Raise :class:`InputError` naming the first problem found.

        Parameters
        ----------
        where : str
            How the table is named in the message.
        rows : sequence of str, optional
            How each rod is named (e.g. ``'line 43'`` of a file); default
            ``'rod at index i'``, counted from 0 as the arrays are.
        """
        if self.shape not in SHAPES:
            raise InputError(f"{where}: unknown shape {self.shape!r} (expected one of {', '.join(SHAPES)})")
        if self.source not in SOURCES:
            raise InputError(f"{where}: unknown source {self.source!r} (expected one of {', '.join(SOURCES)})")
        for name in ("container_radius", "container_height"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise InputError(f"{where}: {name} must be a positive number, got {_num(v)}")
        check_rows(self.centers, self.axes, self.lengths, self.diameters, self.shape, where, rows)

    # -------------------------------------------------------------- properties
    @property
    def n(self) -> int:
        """Number of rods."""
        return len(self.centers)

    def __len__(self) -> int:
        return self.n

    @property
    def median_length(self) -> float:
        """The median rod length ``L`` that profiles are scaled by."""
        if self.n == 0:
            raise InputError("rod table: has no rods, so no rod length L")
        return float(np.median(self.lengths))

    @property
    def aspect_ratios(self) -> np.ndarray:
        """``length / diameter`` of every rod (the paper's alpha)."""
        return self.lengths / self.diameters

    def volumes(self) -> np.ndarray:
        """Volume of every rod, by its shape (spherocylinder caps included).

        Returns
        -------
        (N,) ndarray
            In ``units**3``.
        """
        a = 0.5 * self.diameters
        if self.shape == "cylinder":
            return np.pi * a**2 * self.lengths
        core = self.lengths - 2 * a
        return np.pi * a**2 * core + 4.0 / 3.0 * np.pi * a**3

    def segment_half_lengths(self) -> np.ndarray:
        """Half length of the axis segment: ``L/2`` for cylinders, ``L/2 - a`` for spherocylinders.

        Returns
        -------
        (N,) ndarray
        """
        if self.shape == "cylinder":
            return 0.5 * self.lengths
        return 0.5 * (self.lengths - self.diameters)

    def endpoints(self) -> tuple[np.ndarray, np.ndarray]:
        """The two ends of each rod's axis segment (see :meth:`segment_half_lengths`).

        Returns
        -------
        start, end : (N, 3) ndarray
            ``centre -/+ half length * axis``.
        """
        h = self.segment_half_lengths()[:, None]
        return self.centers - h * self.axes, self.centers + h * self.axes

    @property
    def is_periodic(self) -> bool:
        """True for a periodic cubic box (metadata ``geometry: periodic_box``)."""
        return str(self.meta.get("geometry", "cylinder")) == "periodic_box"

    @property
    def container_volume(self) -> float:
        """``pi R^2 H`` for a cylinder; ``box_size**3`` for a periodic box.

        A periodic box has metadata ``geometry: periodic_box`` and ``box_size``;
        its ``container_radius`` is ``box_size / 2`` and its
        ``container_height`` is ``box_size`` by convention.
        """
        if self.is_periodic:
            return float(self.meta["box_size"]) ** 3
        return math.pi * self.container_radius**2 * self.container_height

    def packing_fraction(self) -> float:
        """Global phi: total rod volume over the container volume.

        Returns
        -------
        float
        """
        return float(self.volumes().sum() / self.container_volume)

    # ---------------------------------------------------------------- editing
    def subset(self, mask: ArrayLike) -> RodTable:
        """A new table with the rods selected.

        Parameters
        ----------
        mask : (N,) bool array_like, or index array

        Returns
        -------
        RodTable
            The same metadata; the ids and extra columns of the rods kept.
        """
        idx = np.arange(self.n)[mask]
        return replace(
            self,
            centers=self.centers[idx], axes=self.axes[idx], lengths=self.lengths[idx],
            diameters=self.diameters[idx], ids=self.ids[idx],
            columns={k: v[idx] for k, v in self.columns.items()}, meta=dict(self.meta),
        )

    def in_mm(self) -> "RodTable":
        """The table with every length in mm.

        Known length units (``um``, ``cm``, ``m``, ...) are converted; a unit
        that is not a length (the simulator's default ``arbitrary``) is taken
        as mm, with a warning. A table already in mm is returned as it is.

        Returns
        -------
        RodTable
        """
        import warnings

        from .volume import UNIT_TO_MM

        unit = str(self.units).strip().lower()
        if unit == "mm":
            return self
        scale = UNIT_TO_MM.get(unit)
        if scale is None:
            warnings.warn(f"rod table: units {self.units!r} are not a length; taken as mm", stacklevel=2)
            return replace(self, units="mm", meta=dict(self.meta, units_taken_as_mm=self.units))
        meta = dict(self.meta)
        for key in ("box_size", "top_cut", "voxel_size"):
            if key in meta:
                try:
                    meta[key] = float(meta[key]) * scale
                except (TypeError, ValueError):
                    pass
        return replace(
            self, centers=self.centers * scale, lengths=self.lengths * scale,
            diameters=self.diameters * scale, container_radius=self.container_radius * scale,
            container_height=self.container_height * scale, units="mm", meta=meta,
        )

    def with_meta(self, **kwargs: object) -> RodTable:
        """A copy with metadata keys added or replaced.

        Parameters
        ----------
        **kwargs
            Metadata keys and values.

        Returns
        -------
        RodTable
        """
        meta = dict(self.meta)
        meta.update(kwargs)
        return replace(self, meta=meta)

    # --------------------------------------------------------------------- io
    def write(self, path: str | os.PathLike) -> Path:
        """Write the table atomically (no partial file on failure).

        Floats are written with ``repr`` so that reading them back is exact.

        Parameters
        ----------
        path : path-like

        Returns
        -------
        Path
            `path`.

        Raises
        ------
        InputError
            A missing folder, a metadata value on several lines.
        """
        path = Path(path)
        lines = [HEADER]
        head = self._head()
        for key, val in list(head.items()) + [(k, v) for k, v in self.meta.items() if k not in head]:
            text = _format_meta(val)
            if "\n" in text or "\r" in text:
                raise InputError(f"rod table metadata {key!r}: value must be on one line")
            lines.append(f"# {key}: {text}")
        extra = list(self.columns)
        lines.append(",".join(COLUMNS + tuple(extra)))
        cols = [self.ids, self.centers[:, 0], self.centers[:, 1], self.centers[:, 2],
                self.axes[:, 0], self.axes[:, 1], self.axes[:, 2], self.lengths, self.diameters]
        cols += [self.columns[k] for k in extra]
        formatted = [_format_column(c) for c in cols]
        lines.extend(",".join(row) for row in zip(*formatted))
        with atomic_file(path, what="rod table") as tmp:
            tmp.write_text("\n".join(lines) + "\n")
        return path

    # ----------------------------------------------------------------- pandas
    def to_pandas(self) -> pandas.DataFrame:
        """The rods as a :class:`pandas.DataFrame`, as ``pd.read_csv(path, comment="#")`` reads the file.

        Returns
        -------
        pandas.DataFrame
            One row per rod, the file's columns in its order (``id, x, y, z,
            ux, uy, uz, length, diameter``, then the extra columns); the
            metadata (``shape``, ``units``, ``container_radius``,
            ``container_height``, ``source`` and every key of :attr:`meta`)
            in ``df.attrs``.

        Raises
        ------
        ImportError
            Without pandas (``pip install 'xraypack[pandas]'``).
        """
        pd = _pandas("RodTable.to_pandas")
        cols = {"id": self.ids}
        for k, name in enumerate("xyz"):
            cols[name] = self.centers[:, k]
        for k, name in enumerate(("ux", "uy", "uz")):
            cols[name] = self.axes[:, k]
        cols.update(length=self.lengths, diameter=self.diameters)
        cols.update({k: v for k, v in self.columns.items() if k not in cols})
        df = pd.DataFrame({k: np.array(v, copy=True) for k, v in cols.items()})
        df.attrs.update(self._head())
        df.attrs.update({k: v for k, v in self.meta.items() if k not in df.attrs})
        return df

    @classmethod
    def from_pandas(cls, df: pandas.DataFrame, **meta: object) -> RodTable:
        """A rod table from a DataFrame with the file's columns.

        Parameters
        ----------
        df : pandas.DataFrame
            Columns ``x, y, z, ux, uy, uz, length, diameter`` (``id``
            optional: ``0 .. N-1``); every other column is kept in
            :attr:`columns`. Its ``attrs`` (as :meth:`to_pandas` writes
            them) give the metadata.
        **meta
            Metadata that add to or replace ``df.attrs``: ``shape``,
            ``container_radius``, ``container_height`` and ``source`` are
            needed from one or the other; ``units`` defaults to ``'mm'``;
            any other key goes to :attr:`meta`.

        Returns
        -------
        RodTable
            Validated, with canonical axes (as any table made).

        Raises
        ------
        InputError
            A missing column or metadata key, a column that is not numbers,
            or a rod that is not valid (named by its DataFrame index).
        """
        where = "DataFrame"
        names = [str(c) for c in getattr(df, "columns", ())]
        missing = [c for c in COLUMNS[1:] if c not in names]
        if missing:
            raise InputError(f"{where}: missing column {missing[0]!r} (expected {','.join(COLUMNS)})")
        info = dict(getattr(df, "attrs", {}) or {})
        info.update(meta)
        info.setdefault("units", "mm")
        absent = [k for k in REQUIRED_KEYS if k not in info]
        if absent:
            raise InputError(f"{where}: no {absent[0]!r}; give it as from_pandas(df, {absent[0]}=...) or in df.attrs")
        values = {}
        for c in COLUMNS:
            if c == "id" and c not in names:
                continue
            try:
                values[c] = np.asarray(df[c], dtype=np.int64 if c == "id" else np.float64)
            except (TypeError, ValueError):
                raise InputError(f"{where}: column {c!r} is not {'integers' if c == 'id' else 'numbers'}") from None
        centers = np.column_stack([values[c] for c in ("x", "y", "z")]).reshape(-1, 3)
        axes = np.column_stack([values[c] for c in ("ux", "uy", "uz")]).reshape(-1, 3)
        labels = list(getattr(df, "index", range(len(centers))))
        check_rows(centers, axes, values["length"], values["diameter"], str(info["shape"]), where,
                   [f"row {_label(v)}" for v in labels])
        head = {k: info.pop(k) for k in REQUIRED_KEYS}
        extra = {c: np.asarray(df[c]) for c in names if c not in COLUMNS}
        return cls(centers=centers, axes=axes, lengths=values["length"], diameters=values["diameter"],
                   ids=values.get("id"), columns=extra, meta=info, **head)

    def _head(self) -> dict:
        """The required metadata keys, in the file's order."""
        return {"shape": self.shape, "units": self.units, "container_radius": self.container_radius,
                "container_height": self.container_height, "source": self.source}

    @classmethod
    def read(cls, path: str | os.PathLike) -> "RodTable":
        """Read and validate a rod table; see :func:`read_rod_table`.

        Parameters
        ----------
        path : path-like

        Returns
        -------
        RodTable
        """
        return read_rod_table(path)


def _pandas(what: str):
    """The pandas module, or a one-line ImportError naming the extra that installs it."""
    try:
        import pandas
    except ImportError:
        raise ImportError(f"{what} needs pandas: pip install 'xraypack[pandas]'") from None
    return pandas


def _label(v) -> str:
    """A DataFrame index label as text (``7``, ``'a'``), numpy scalars as plain Python values."""
    return repr(v.item() if isinstance(v, np.generic) else v)


def _format_meta(val) -> str:
    if isinstance(val, (float, np.floating)):
        return repr(float(val))
    if isinstance(val, (list, tuple, np.ndarray)):
        return ",".join(_format_meta(v) for v in val)
    return str(val)


def _format_column(col: np.ndarray) -> list[str]:
    col = np.asarray(col)
    if col.dtype.kind in "iub":
        return [str(int(v)) for v in col]
    if col.dtype.kind == "f":
        return [repr(float(v)) for v in col]
    return [str(v) for v in col]


def read_rod_table(path: str | os.PathLike) -> RodTable:
    """Read a rod table file.

    Parameters
    ----------
    path : path-like
        CSV file in the format of ``docs/rod-table.md``.

    Returns
    -------
    RodTable
        The rods, container and metadata of the file (lengths in its ``units``).

    Raises
    ------
    InputError
        One-line message naming the file, the row and the problem: missing file,
        missing key or column, a value that is not a number, a NaN, a zero-length
        axis, a non-positive length or diameter, an unknown shape.
    """
    path = Path(path)
    if not path.exists():
        raise InputError(f"rod table {path}: no such file")
    if path.is_dir():
        raise InputError(f"rod table {path}: is a folder, not a file")
    try:
        text = path.read_text(encoding="utf-8-sig")  # a byte-order mark (spreadsheet export) is skipped
    except UnicodeDecodeError:
        raise InputError(f"rod table {path}: not a text file") from None
    meta: dict[str, str] = {}
    header = None
    rows: list[tuple[int, list[str]]] = []
    for lineno, line in enumerate(text.splitlines(), start=1):
        stripped = line.strip()
        if not stripped:
            continue
        if stripped.startswith("#"):
            body = stripped[1:].strip()
            if ":" in body and header is None:
                key, _, val = body.partition(":")
                meta[key.strip()] = val.strip()
            continue
        if header is None:
            header = [h.strip() for h in stripped.split(",")]
            continue
        rows.append((lineno, [v.strip() for v in stripped.split(",")]))
    where = f"rod table {path}"
    for key in REQUIRED_KEYS:
        if key not in meta:
            raise InputError(f"{where}: missing metadata line '# {key}: ...'")
    if header is None:
        raise InputError(f"{where}: no column header line (expected {','.join(COLUMNS)})")
    missing = [c for c in COLUMNS if c not in header]
    if missing:
        raise InputError(f"{where}: missing column {missing[0]!r}")
    index = {name: i for i, name in enumerate(header)}
    n = len(rows)
    data = {c: np.empty(n) for c in COLUMNS if c != "id"}
    ids = np.empty(n, dtype=np.int64)
    extra_names = [h for h in header if h not in COLUMNS]
    extra_raw: dict[str, list[str]] = {h: [] for h in extra_names}
    for r, (lineno, vals) in enumerate(rows):
        if len(vals) != len(header):
            raise InputError(f"{where}: line {lineno}: {len(vals)} values for {len(header)} columns")
        for c in COLUMNS:
            s = vals[index[c]]
            if c == "id":
                try:
                    ids[r] = int(s)
                except ValueError:
                    raise InputError(f"{where}: line {lineno}: id {s!r} is not an integer") from None
                continue
            try:
                v = float(s)
            except ValueError:
                raise InputError(f"{where}: line {lineno}: {c} {s!r} is not a number") from None
            if not math.isfinite(v):
                raise InputError(f"{where}: line {lineno}: {c} is {s}, not a finite number")
            data[c][r] = v
        for h in extra_names:
            extra_raw[h].append(vals[index[h]])
    fields = {}
    for key in ("container_radius", "container_height"):
        try:
            fields[key] = float(meta[key])
        except ValueError:
            raise InputError(f"{where}: {key} {meta[key]!r} is not a number") from None
    if meta["shape"] not in SHAPES:
        raise InputError(f"{where}: unknown shape {meta['shape']!r} (expected one of {', '.join(SHAPES)})")
    centers = np.column_stack([data["x"], data["y"], data["z"]]) if n else np.zeros((0, 3))
    axes = np.column_stack([data["ux"], data["uy"], data["uz"]]) if n else np.zeros((0, 3))
    # Row checks here, so that the message names the file's line (1-based, as an editor shows it).
    check_rows(centers, axes, data["length"], data["diameter"], meta["shape"], where,
               [f"line {lineno}" for lineno, _ in rows])
    other = {k: _parse_meta(k, v) for k, v in meta.items()
             if k not in REQUIRED_KEYS and not k.startswith("xraypack rod table")}
    columns = {h: _parse_column(vals) for h, vals in extra_raw.items()}
    try:
        return RodTable(
            centers=centers, axes=axes, lengths=data["length"], diameters=data["diameter"], ids=ids,
            shape=meta["shape"], units=meta["units"], source=meta["source"],
            container_radius=fields["container_radius"], container_height=fields["container_height"],
            meta=other, columns=columns,
        )
    except InputError as err:
        raise InputError(f"{where}: {str(err).removeprefix('rod table: ')}") from None


def _parse_meta(key: str, val: str):
    if key in FLOAT_KEYS:
        try:
            return float(val)
        except ValueError:
            return val
    return val


def _parse_column(vals: list[str]) -> np.ndarray:
    for conv, dtype in ((int, np.int64), (float, np.float64)):
        try:
            return np.array([conv(v) for v in vals], dtype=dtype)
        except ValueError:
            continue
    return np.array(vals, dtype=object)
