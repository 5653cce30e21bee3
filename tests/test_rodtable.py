"""The rod table: validation, canonical axes, exact round trip, bad input."""

from __future__ import annotations

import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest

from xraypack.errors import InputError
from xraypack.rodtable import RodTable, canonical_axes, read_rod_table


def make_table(rng, n=50, shape="cylinder"):
    u = rng.normal(size=(n, 3))
    return RodTable(
        centers=rng.uniform(-5, 5, size=(n, 3)) + [0, 0, 10],
        axes=u,
        lengths=rng.uniform(4, 8, n),
        diameters=rng.uniform(0.5, 1.0, n),
        shape=shape,
        container_radius=10.0,
        container_height=20.0,
        source="synthetic",
        meta={"voxel_size": 0.2, "seed": 7, "note": "hello"},
    )


def test_write_read_round_trip_is_bit_exact(tmp_path, rng):
    t = make_table(rng)
    path = t.write(tmp_path / "rods.csv")
    back = read_rod_table(path)
    for name in ("centers", "axes", "lengths", "diameters", "ids"):
        np.testing.assert_array_equal(getattr(back, name), getattr(t, name))
    assert back.container_radius == t.container_radius
    assert back.shape == "cylinder" and back.source == "synthetic" and back.units == "mm"
    assert back.meta["note"] == "hello" and float(back.meta["voxel_size"]) == 0.2


def test_readable_without_package(tmp_path, rng):
    # numpy's genfromtxt(names=True) takes the first comment line as the
    # names, so plain numpy reads the table with the comment lines dropped.
    t = make_table(rng, n=5)
    path = t.write(tmp_path / "rods.csv")
    with open(path) as fh:
        arr = np.genfromtxt((line for line in fh if not line.startswith("#")), delimiter=",", names=True)
    np.testing.assert_array_equal(arr["x"], t.centers[:, 0])
    np.testing.assert_array_equal(arr["uz"], t.axes[:, 2])


def test_axes_are_unit_and_canonical(rng):
    u = canonical_axes([[0, 0, -2.0], [-1, 0, 0], [0, -3, 0], [1, 1, -1]])
    np.testing.assert_allclose(np.linalg.norm(u, axis=1), 1.0, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(u[0], [0, 0, 1])
    np.testing.assert_array_equal(u[1], [1, 0, 0])
    np.testing.assert_array_equal(u[2], [0, 1, 0])
    assert u[3, 2] > 0 and u[3, 0] < 0
    t = make_table(rng)
    assert np.all(t.axes[:, 2] >= 0)


def test_volumes_include_caps():
    t = RodTable(centers=[[0, 0, 5]] * 2, axes=[[0, 0, 1]] * 2, lengths=[6.0, 2.0], diameters=[2.0, 2.0],
                 shape="spherocylinder", container_radius=5, container_height=10, source="simulation")
    # l = L - 2a = 4 cylinder part + a sphere of radius 1; the second is a sphere.
    np.testing.assert_allclose(t.volumes(), [np.pi * 4 + 4 / 3 * np.pi, 4 / 3 * np.pi], rtol=1e-15)
    c = RodTable(centers=[[0, 0, 5]], axes=[[0, 0, 1]], lengths=[6.0], diameters=[2.0],
                 shape="cylinder", container_radius=5, container_height=10, source="scan")
    np.testing.assert_allclose(c.volumes(), [6 * np.pi], rtol=1e-15)
    np.testing.assert_allclose(c.packing_fraction(), 6 * np.pi / (np.pi * 25 * 10), rtol=1e-15)


GOOD = """# xraypack rod table v1
# shape: cylinder
# units: mm
# container_radius: 22.5
# container_height: 74.0
# source: scan
id,x,y,z,ux,uy,uz,length,diameter
0,1.0,2.0,3.0,0.0,0.0,1.0,25.7,3.2
1,1.0,2.0,9.0,1.0,0.0,0.0,25.7,3.2
"""


@pytest.mark.parametrize(
    "old,new,expect",
    [
        ("# shape: cylinder\n", "", "shape"),
        ("id,x,y,z,ux,uy,uz,length,diameter", "id,x,y,z,ux,uy,length,diameter", "uz"),
        ("1,1.0,2.0,9.0", "1,nan,2.0,9.0", "line 9: x"),
        ("1.0,0.0,0.0,25.7", "0.0,0.0,0.0,25.7", "line 9: the axis"),
        ("1.0,0.0,0.0,25.7", "1.0,0.0,0.0,-25.7", "line 9: length"),
        ("# shape: cylinder", "# shape: banana", "unknown shape 'banana'"),
        ("1,1.0,2.0,9.0", "1,abc,2.0,9.0", "line 9: x 'abc'"),
    ],
)
def test_bad_tables_name_file_row_problem(tmp_path, old, new, expect):
    path = tmp_path / "bad.csv"
    path.write_text(GOOD.replace(old, new, 1))
    with pytest.raises(InputError) as err:
        read_rod_table(path)
    msg = str(err.value)
    assert "bad.csv" in msg and expect in msg and "\n" not in msg


def test_row_messages_name_file_lines_and_plain_numbers(tmp_path):
    path = tmp_path / "bad.csv"
    path.write_text(GOOD.replace("# shape: cylinder", "# shape: spherocylinder")
                    .replace("1,1.0,2.0,9.0,1.0,0.0,0.0,25.7,3.2", "1,1.0,2.0,9.0,1.0,0.0,0.0,2.5,3.2"))
    with pytest.raises(InputError) as err:
        read_rod_table(path)
    # the rod is the file's 9th line (1-based, as an editor numbers it), not row 1 of the arrays
    assert str(err.value) == (f"rod table {path}: line 9: spherocylinder length 2.5 is shorter than its "
                              "diameter 3.2")
    with pytest.raises(InputError) as err:
        RodTable(centers=[[0, 0, 1], [0, 0, 2]], axes=[[0, 0, 1]] * 2, lengths=[1.0, np.float64(-12.8)],
                 diameters=[0.5, 0.5], shape="cylinder", container_radius=1, container_height=3, source="scan")
    assert str(err.value) == "rod table: rod at index 1: length -12.8 is not positive"


def test_a_byte_order_mark_is_read_past(tmp_path):
    path = tmp_path / "bom.csv"
    path.write_bytes(b"\xef\xbb\xbf" + GOOD.encode())
    t = read_rod_table(path)
    assert t.n == 2 and t.shape == "cylinder" and t.container_radius == 22.5


def test_good_table_reads(tmp_path):
    path = tmp_path / "good.csv"
    path.write_text(GOOD)
    t = read_rod_table(path)
    assert t.n == 2 and t.container_height == 74.0


def test_missing_file_and_unwritable_output(tmp_path, rng):
    with pytest.raises(InputError, match="no such file"):
        read_rod_table(tmp_path / "nope.csv")
    with pytest.raises(InputError, match="does not exist"):
        make_table(rng).write(tmp_path / "missing_dir" / "rods.csv")
    assert not (tmp_path / "missing_dir").exists()


def test_cli_unknown_command_exit_2():
    out = subprocess.run([sys.executable, "-m", "xraypack", "nonsense"], capture_output=True, text=True)
    assert out.returncode == 2
    assert len(out.stderr.strip().splitlines()) == 1 and "nonsense" in out.stderr


def test_written_files_get_the_normal_mode(tmp_path, rng):
    import os
    import stat

    mask = os.umask(0o022)
    try:
        path = make_table(rng, n=3).write(tmp_path / "rods.csv")
    finally:
        os.umask(mask)
    assert stat.S_IMODE(path.stat().st_mode) == 0o644


def test_repr_is_one_short_line_of_counts_and_container():
    from xraypack.samples import SAMPLE_ALPHA4_RODS

    t = read_rod_table(SAMPLE_ALPHA4_RODS)
    text = repr(t)
    assert "\n" not in text and len(text) < 200, text
    assert text.startswith(f"RodTable({t.n} cylinders from ") and f"R {t.container_radius:.4g} mm" in text


def test_to_pandas_is_what_pandas_reads_from_the_file(tmp_path, rng):
    pd = pytest.importorskip("pandas")
    t = make_table(rng, n=7).with_meta(volume_origin=[0.0, -1.5, -1.5])
    t = replace(t, columns={"quality": np.arange(7) % 3, "note": np.array(list("abcdefg"))})
    df = t.to_pandas()
    on_disk = pd.read_csv(t.write(tmp_path / "rods.csv"), comment="#")
    pd.testing.assert_frame_equal(df, on_disk)
    assert df.attrs["shape"] == "cylinder" and df.attrs["container_radius"] == 10.0
    assert df.attrs["seed"] == 7 and df.attrs["volume_origin"] == [0.0, -1.5, -1.5]
    back = RodTable.from_pandas(df)
    for name in ("centers", "axes", "lengths", "diameters", "ids"):
        np.testing.assert_array_equal(getattr(back, name), getattr(t, name))
    assert list(back.columns) == ["quality", "note"] and list(back.columns["note"]) == list("abcdefg")
    assert back.meta == t.meta and back.container_height == 20.0


def test_from_pandas_takes_metadata_as_keywords_and_names_bad_rows():
    pd = pytest.importorskip("pandas")
    df = pd.DataFrame({"x": [0.0, 1.0], "y": [0.0, 0.0], "z": [1.0, 2.0], "ux": [0, 0], "uy": [0, 1],
                       "uz": [1, 0], "length": [4.0, 4.0], "diameter": [1.0, 1.0]}, index=[10, 11])
    t = RodTable.from_pandas(df, shape="cylinder", container_radius=3, container_height=5, source="synthetic",
                             seed=4)
    assert t.n == 2 and list(t.ids) == [0, 1] and t.units == "mm" and t.meta == {"seed": 4}
    np.testing.assert_array_equal(t.axes[1], [0, 1, 0])
    np.testing.assert_allclose(t.packing_fraction(), 2 * np.pi * 0.25 * 4 / (np.pi * 9 * 5), rtol=1e-15)
    with pytest.raises(InputError, match=r"^DataFrame: no 'shape'; give it as from_pandas\(df, shape=...\)"):
        RodTable.from_pandas(df, container_radius=3, container_height=5, source="scan")
    with pytest.raises(InputError, match="^DataFrame: missing column 'uz'"):
        RodTable.from_pandas(df.drop(columns="uz"), shape="cylinder", container_radius=3, container_height=5,
                             source="scan")
    bad = df.assign(length=[4.0, -1.0])
    with pytest.raises(InputError, match="^DataFrame: row 11: length -1.0 is not positive$"):
        RodTable.from_pandas(bad, shape="cylinder", container_radius=3, container_height=5, source="scan")


def test_to_pandas_without_pandas_names_the_extra(monkeypatch, rng):
    monkeypatch.setitem(sys.modules, "pandas", None)
    with pytest.raises(ImportError, match=r"^RodTable.to_pandas needs pandas: pip install 'xraypack\[pandas\]'$"):
        make_table(rng, n=2).to_pandas()
