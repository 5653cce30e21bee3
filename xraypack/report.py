"""One HTML page with every result of a run: figures, numbers, times, commands.

:func:`write_report` writes ``DIR/report.html`` from a list of
:class:`Section` objects. Figures and files are linked by paths relative to
``DIR``, and only when the file exists (a stage that failed leaves a note, not a
broken link). The page is self-contained HTML with no scripts and no external
resources, so it opens from a folder copied anywhere.

Examples
--------
>>> import tempfile
>>> d = tempfile.mkdtemp()
>>> s = Section("Rods", numbers={"rods found": 412, "phi": 0.3712}, seconds=1.5,
...             commands=["xraypack segment scan.tif -o rods.csv"])
>>> write_report(d, title="demo", sections=[s]).name
'report.html'
"""

from __future__ import annotations

import html
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from .errors import InputError
from .outputs import atomic_file

if TYPE_CHECKING:
    from collections.abc import Iterable

__all__ = ["Section", "Table", "write_report", "format_number", "error_text", "UNCONSTRAINED"]


@dataclass
class Table:
    """A table of numbers for the report.

    Parameters
    ----------
    columns : sequence of str
        Column headers.
    rows : sequence of sequences
        One sequence per row, as long as `columns`.
    caption : str, optional
    """

    columns: list
    rows: list
    caption: str = ""

    def __post_init__(self):
        self.columns = [str(c) for c in self.columns]
        self.rows = [list(r) for r in self.rows]
        for i, r in enumerate(self.rows):
            if len(r) != len(self.columns):
                raise InputError(f"table {self.caption!r}: row {i} has {len(r)} values for "
                                 f"{len(self.columns)} columns")


@dataclass
class Section:
    """One stage of a run, as it appears in the report.

    Parameters
    ----------
    title : str
    text : str, optional
        A paragraph (plain text, escaped).
    numbers : dict, optional
        Summary numbers ``name -> value``; a value may be a ``(value, stderr)`` pair.
    tables : list of Table, optional
    figures : list of (path, caption), optional
        Images, by path inside the report folder (or relative to it).
    files : list of (path, description), optional
        Other outputs (CSV, rod tables) to link.
    commands : list of str, optional
        The exact command lines that reproduce the outputs of this section.
    seconds : float, optional
        Wall time of the stage, for the time-per-stage table.
    error : str, optional
        Why the stage did not run or failed; shown prominently.
    """

    title: str
    text: str = ""
    numbers: dict = field(default_factory=dict)
    tables: list = field(default_factory=list)
    figures: list = field(default_factory=list)
    files: list = field(default_factory=list)
    commands: list = field(default_factory=list)
    seconds: float | None = None
    error: str | None = None


#: A standard error this many times the value (and above 1) says the value is not constrained.
UNCONSTRAINED = 100.0


def error_text(value: float, err: float, efmt: str = ".2g") -> str | None:
    """The text of a standard error beside `value`: ``0`` below rounding, a note when it dwarfs the value.

    Parameters
    ----------
    value : float
        The value the error belongs to.
    err : float
        Its standard error (1 sigma).
    efmt : str
        Format of the error.

    Returns
    -------
    str or None
        None when `err` is not finite (unknown); ``'0'`` when it is below
        1e-9 of the value (a value held fixed, with rounding noise); ``'(not
        constrained)'`` when it exceeds :data:`UNCONSTRAINED` times the value
        and 1 (a fit the data do not determine); else the formatted error.
    """
    if err is None or not math.isfinite(err):
        return None
    if abs(err) <= 1e-9 * abs(value):
        return "0"
    if abs(err) > max(UNCONSTRAINED * abs(value), 1.0):
        return "(not constrained)"
    return f"{err:{efmt}}"


def format_number(value: object) -> str:
    """Numbers as they appear in the report: 4 significant digits, ints exact, ``v ± s`` pairs.

    A pair is a value and its standard error; the error gets 2 significant digits.

    Parameters
    ----------
    value : object
        A number, a ``(value, error)`` pair, or anything else (shown as ``str``).

    Returns
    -------
    str
        The text: ints exact, floats to 4 significant digits (exponent form
        from 1e5 and below 1e-3), NaN as ``n/a``.
    """
    if isinstance(value, (tuple, list)) and len(value) == 2:
        err = value[1]
        if isinstance(err, float) and math.isfinite(err) and isinstance(value[0], (int, float)):
            text = error_text(float(value[0]), err)
            return f"{format_number(value[0])} {text}" if text.startswith("(") else f"{format_number(value[0])} ± {text}"
        return f"{format_number(value[0])} ± {format_number(err)}"
    if isinstance(value, bool) or value is None:
        return str(value)
    try:
        import numpy as np

        if isinstance(value, np.generic):
            value = value.item()
    except ImportError:  # pragma: no cover
        pass
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "n/a"
        if value != 0 and (abs(value) >= 1e5 or abs(value) < 1e-3):
            return f"{value:.4e}"
        return f"{value:.4g}"
    return str(value)


def _link(directory: Path, path) -> str | None:
    """The relative link to `path` if the file exists, else None."""
    p = Path(path)
    full = p if p.is_absolute() else directory / p
    if not full.is_file():
        return None
    return Path(os.path.relpath(full.resolve(), directory.resolve())).as_posix()


def _esc(text) -> str:
    return html.escape(str(text), quote=True)


def _table_html(table: Table) -> str:
    out = ["<table>"]
    if table.caption:
        out.append(f"<caption>{_esc(table.caption)}</caption>")
    out.append("<tr>" + "".join(f"<th>{_esc(c)}</th>" for c in table.columns) + "</tr>")
    for row in table.rows:
        out.append("<tr>" + "".join(f"<td>{_esc(format_number(v))}</td>" for v in row) + "</tr>")
    out.append("</table>")
    return "\n".join(out)


_CSS = """
body { font-family: sans-serif; max-width: 1100px; margin: 2em auto; padding: 0 1em; color: #222; }
h1 { border-bottom: 2px solid #444; } h2 { margin-top: 2em; border-bottom: 1px solid #bbb; }
table { border-collapse: collapse; margin: 0.8em 0; } caption { text-align: left; font-style: italic; }
td, th { border: 1px solid #ccc; padding: 0.25em 0.7em; text-align: left; }
td { font-variant-numeric: tabular-nums; }
figure { margin: 1em 0; } figure img { max-width: 100%; border: 1px solid #ddd; }
pre { background: #f4f4f4; padding: 0.6em; overflow-x: auto; }
.error { background: #fde8e8; border-left: 4px solid #c33; padding: 0.5em 1em; }
.missing { color: #a33; }
"""


def write_report(directory: str | os.PathLike, *, title: str, sections: Iterable[Section],
                 intro: str = "") -> Path:
    """Write ``DIRECTORY/report.html`` (atomically).

    Parameters
    ----------
    directory : path-like
        Existing folder holding the figures and files the sections name.
    title : str
        The page's heading.
    sections : sequence of Section
        The sections, in order.
    intro : str, optional
        A paragraph under the title.

    Returns
    -------
    Path
        The report file.

    Raises
    ------
    InputError
        If `directory` does not exist, a section is not a :class:`Section`,
        or the report cannot be written.
    """
    directory = Path(directory)
    if not directory.is_dir():
        raise InputError(f"report folder {directory}: does not exist")
    sections = list(sections)
    for s in sections:
        if not isinstance(s, Section):
            raise InputError(f"sections: expected Section objects, got {type(s).__name__}")
    body = [f"<h1>{_esc(title)}</h1>"]
    if intro:
        body.append(f"<p>{_esc(intro)}</p>")
    timed = [s for s in sections if s.seconds is not None]
    if timed:
        rows = [[s.title, round(float(s.seconds), 2), "failed" if s.error else "ok"] for s in timed]
        rows.append(["total", round(sum(float(s.seconds) for s in timed), 2), ""])
        body.append("<h2>Time per stage</h2>")
        body.append(_table_html(Table(["stage", "seconds", "status"], rows)))
    for s in sections:
        body.append(f"<h2>{_esc(s.title)}</h2>")
        if s.error:
            body.append(f'<p class="error">{_esc(s.error)}</p>')
        if s.text:
            body.append(f"<p>{_esc(s.text)}</p>")
        if s.numbers:
            body.append(_table_html(Table(["quantity", "value"], [[k, v] for k, v in s.numbers.items()])))
        for t in s.tables:
            body.append(_table_html(t))
        for path, caption in s.figures:
            link = _link(directory, path)
            if link is None:
                body.append(f'<p class="missing">figure not written: {_esc(Path(path).name)}</p>')
                continue
            body.append(f'<figure><a href="{_esc(link)}"><img src="{_esc(link)}" alt="{_esc(caption)}"></a>'
                        f"<figcaption>{_esc(caption)}</figcaption></figure>")
        if s.files:
            items = []
            for path, desc in s.files:
                link = _link(directory, path)
                if link is None:
                    items.append(f'<li class="missing">{_esc(Path(path).name)}: not written</li>')
                else:
                    items.append(f'<li><a href="{_esc(link)}">{_esc(link)}</a>: {_esc(desc)}</li>')
            body.append("<ul>" + "".join(items) + "</ul>")
        if s.commands:
            body.append("<p>To reproduce:</p><pre>" + "\n".join(_esc(c) for c in s.commands) + "</pre>")
    page = ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<title>{_esc(title)}</title><style>{_CSS}</style></head><body>\n"
            + "\n".join(body) + "\n</body></html>\n")
    out = directory / "report.html"
    with atomic_file(out, what="report") as tmp:
        tmp.write_text(page, encoding="utf-8")
    return out
