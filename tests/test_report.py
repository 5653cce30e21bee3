"""The HTML report: links only files that exist, shows the numbers, times and commands."""

from __future__ import annotations

import html.parser
from pathlib import Path

import numpy as np
import pytest

from xraypack.errors import InputError
from xraypack.report import Section, Table, format_number, write_report


class _Links(html.parser.HTMLParser):
    def __init__(self):
        super().__init__()
        self.links = []

    def handle_starttag(self, tag, attrs):
        for k, v in attrs:
            if k in ("href", "src"):
                self.links.append(v)


def links_of(path: Path) -> list[str]:
    p = _Links()
    p.feed(path.read_text())
    return p.links


def _png(path: Path) -> Path:
    from PIL import Image

    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(np.full((8, 8, 3), 128, np.uint8)).save(path)
    return path


def test_links_only_existing_files_and_shows_numbers(tmp_path):
    _png(tmp_path / "render.png")
    _png(tmp_path / "profiles" / "phi_z.png")
    (tmp_path / "rods.csv").write_text("x\n")
    sections = [
        Section("Segmentation", numbers={"rods found": 412, "phi": 0.371234567}, seconds=12.345,
                files=[("rods.csv", "rod table"), ("labels.tif", "labels")],
                commands=["xraypack segment sample.tif -o rods.csv --voxel-size 0.2"]),
        Section("Profiles", figures=[("profiles/phi_z.png", "phi(z)"), ("profiles/missing.png", "nope")],
                tables=[Table(["parameter", "value", "stderr"], [["phi_inf", 0.5923, 0.0012]], caption="fit")],
                seconds=0.5),
        Section("3D render", figures=[(tmp_path / "render.png", "rods")], error="stage X not available",
                seconds=0.25),
    ]
    out = write_report(tmp_path, title="xraypack demo <sample>", sections=sections)
    assert out == tmp_path / "report.html"
    links = links_of(out)
    assert sorted(set(links)) == ["profiles/phi_z.png", "render.png", "rods.csv"]
    for link in links:
        assert not Path(link).is_absolute() and (tmp_path / link).is_file()
    text = out.read_text()
    for expected in ("412", "0.3712", "0.5923", "0.0012", "12.35", "13.1",  # total 13.095 s
                     "xraypack segment sample.tif -o rods.csv --voxel-size 0.2",
                     "stage X not available", "labels.tif: not written", "figure not written: missing.png",
                     "xraypack demo &lt;sample&gt;"):
        assert expected in text, expected


def test_format_number():
    assert format_number(3) == "3"
    assert format_number(np.int64(7)) == "7"
    assert format_number(0.123456) == "0.1235"
    assert format_number((0.5, 0.01)) == "0.5 ± 0.01"
    assert format_number(float("nan")) == "n/a"
    assert format_number(2.5e-5) == "2.5000e-05"


def test_bad_input(tmp_path):
    with pytest.raises(InputError, match="report folder"):
        write_report(tmp_path / "nope", title="t", sections=[])
    with pytest.raises(InputError, match="row 0"):
        Table(["a", "b"], [[1]])
    with pytest.raises(InputError, match="sections"):
        write_report(tmp_path, title="t", sections=[{"title": "x"}])
    assert list(tmp_path.iterdir()) == []


def test_errors_below_rounding_and_errors_that_dwarf_the_value():
    from xraypack.report import error_text, format_number

    # a layer width held fixed: its bootstrap spread is rounding noise
    assert format_number((0.456, 7e-17)) == "0.456 ± 0"
    # a fit the data do not determine (the error 1e5 times the value)
    assert format_number((1.606, 1.3e5)) == "1.606 (not constrained)"
    assert format_number((0.4063, 0.037)) == "0.4063 ± 0.037"
    assert error_text(0.5, 0.27) == "0.27" and error_text(0.5, float("nan")) is None
