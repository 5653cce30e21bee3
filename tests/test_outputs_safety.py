"""Outputs never replace an input, another output, or a node that is not a regular file.

Every case must be refused with exit status 2 and one line on stderr naming the
option, before anything is read or computed: the inputs stay byte for byte the
same and no file appears.
"""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import ROOT
from xraypack.errors import InputError
from xraypack.outputs import atomic_dir, atomic_file, check_outputs
from xraypack.rodtable import RodTable
from xraypack.volume import write_volume

needs_fifo = pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="no named pipes on this system")


def cli(cwd, *args):
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.run([sys.executable, "-m", "xraypack", *map(str, args)], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=120)


def _table():
    return RodTable(centers=[[0, 0, 1.0], [0.5, 0, 2.5]], axes=[[1, 0, 0.1], [0, 1, 0]], lengths=[2.0, 2.0],
                    diameters=[0.5, 0.5], shape="cylinder", container_radius=3, container_height=4,
                    source="synthetic")


@pytest.fixture
def work(tmp_path):
    """A folder with a tiny volume v.tif and a tiny rod table t.csv."""
    write_volume(tmp_path / "v.tif", np.arange(4 * 5 * 6, dtype=np.uint16).reshape(4, 5, 6), voxel_size=0.1)
    _table().write(tmp_path / "t.csv")
    return tmp_path


def _snapshot(folder):
    return {p.name: (p.read_bytes() if p.is_file() else None) for p in sorted(folder.iterdir())}


def _assert_refused(work, args, option, words):
    before = _snapshot(work)
    r = cli(work, *args)
    assert r.returncode == 2, (r.returncode, r.stdout, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert f"{option} " in lines[0] and words in lines[0], lines[0]
    assert _snapshot(work) == before  # inputs unchanged, nothing new


@pytest.mark.parametrize("args,option,words", [
    (["segment", "v.tif", "-o", "v.tif", "-q"], "-o", "is the input volume"),
    (["segment", "v.tif", "-o", "./v.tif", "-q"], "-o", "is the input volume"),
    (["segment", "v.tif", "-o", "r.csv", "--labels", "v.tif", "-q"], "--labels", "is the input volume"),
    (["segment", "v.tif", "-o", "r.csv", "--report", "r.csv", "-q"], "--report", "is the same file as -o"),
    (["segment", "v.tif", "-o", "r.csv", "--labels", "./r.csv", "-q"], "--labels", "is the same file as -o"),
    (["synth", "t.csv", "-o", "t.csv", "--voxel-size", "0.4"], "-o", "is the input rod table"),
    (["synth", "t.csv", "-o", "x.tif", "--labels", "t.csv", "--voxel-size", "0.4"], "--labels",
     "is the input rod table"),
    (["synth", "t.csv", "-o", "x.tif", "--labels", "x.tif", "--voxel-size", "0.4"], "--labels",
     "is the same file as -o"),
    (["render", "t.csv", "-o", "t.csv"], "-o", "is the input rod table"),
    (["profiles", "t.csv", "-o", "t.csv"], "-o", "exists and is not a folder"),
    (["fit", "t.csv", "-o", "t.csv"], "-o", "exists and is not a folder"),
    (["segment", "v.tif", "-o", ".", "-q"], "-o", "is a folder, expected a file name"),
])
def test_output_is_an_input_or_another_output(work, args, option, words):
    _assert_refused(work, args, option, words)


def test_symlink_to_the_input_counts_as_the_input(work):
    os.symlink(work / "v.tif", work / "link.tif")
    _assert_refused(work, ["segment", "v.tif", "-o", "link.tif", "-q"], "-o", "is the input volume")
    _assert_refused(work, ["segment", "link.tif", "-o", str(work / "v.tif"), "-q"], "-o", "is the input volume")


@needs_fifo
@pytest.mark.parametrize("args,option", [
    (["segment", "v.tif", "-o", "p", "-q"], "-o"),
    (["segment", "v.tif", "-o", "r.csv", "--labels", "p", "-q"], "--labels"),
    (["segment", "v.tif", "-o", "r.csv", "--report", "p", "-q"], "--report"),
    (["synth", "t.csv", "-o", "p", "--voxel-size", "0.4"], "-o"),
    (["synth", "t.csv", "-o", "x.tif", "--labels", "p", "--voxel-size", "0.4"], "--labels"),
    (["render", "t.csv", "-o", "p"], "-o"),
    (["simulate", "--alpha", "2", "--n", "4", "--radius", "3", "--height", "6", "-o", "p"], "-o"),
    (["profiles", "t.csv", "-o", "p"], "-o"),
])
def test_fifo_output_is_refused(work, args, option):
    os.mkfifo(work / "p")
    words = "is not a folder" if args[0] == "profiles" else "exists and is not a regular file"
    _assert_refused(work, args, option, words)
    assert not (work / "p").is_file()


@pytest.mark.skipif(not (hasattr(os, "geteuid") and os.geteuid() == 0 and os.path.exists("/dev/full")),
                    reason="only as root, with /dev/full")
@pytest.mark.parametrize("args,option", [
    (["segment", "v.tif", "-o", "/dev/full", "-q"], "-o"),
    (["segment", "v.tif", "-o", "r.csv", "--labels", "/dev/full", "-q"], "--labels"),
    (["synth", "t.csv", "-o", "/dev/full", "--voxel-size", "0.4"], "-o"),
])
def test_device_output_is_refused(work, args, option):
    before = os.stat("/dev/full")
    _assert_refused(work, args, option, "exists and is not a regular file")
    after = os.stat("/dev/full")
    assert after.st_rdev == before.st_rdev and after.st_ino == before.st_ino


@needs_fifo
def test_atomic_file_refuses_a_fifo(tmp_path):
    os.mkfifo(tmp_path / "p")
    with pytest.raises(InputError, match="exists and is not a regular file"):
        with atomic_file(tmp_path / "p", what="rod table") as tmp:
            tmp.write_text("x")
    assert not (tmp_path / "p").is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p"]


def test_check_outputs_accepts_distinct_new_files(tmp_path):
    (tmp_path / "in.csv").write_text("x")
    (tmp_path / "old.csv").write_text("old")  # an existing regular file may be replaced
    check_outputs({"-o": tmp_path / "old.csv", "--labels": tmp_path / "new.tif", "--report": None},
                  {"the input": tmp_path / "in.csv"})
    check_outputs({"-o": tmp_path / "out"}, {"the input": tmp_path / "in.csv"}, folders=("-o",))
    with pytest.raises(InputError, match=r"^-o .*: is the input; choose another file name$"):
        check_outputs({"-o": Path(str(tmp_path) + "/./in.csv")}, {"the input": tmp_path / "in.csv"})


# ---------------------------------------------------------------- failed writes and killed writers
def _dead_pid():
    """The id of a process that has ended."""
    p = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    return int(p.stdout)


def test_a_full_disk_is_one_error_naming_the_file_and_leaves_nothing(tmp_path):
    from fulldisk import full_disk, left_in

    with full_disk(tmp_path) as disk:
        with pytest.raises(InputError, match=r"rod table .*r\.csv: cannot write it: No space left"):
            with atomic_file(disk / "r.csv", what="rod table") as tmp:
                tmp.write_bytes(bytes(100_000))
        with pytest.raises(InputError, match=r"output folder .*out: cannot write it"):
            with atomic_dir(disk / "out", what="output folder") as tmp:
                (tmp / "a.csv").write_bytes(bytes(100_000))
        assert left_in(disk) == []


def test_a_write_error_inside_the_block_is_named_without_a_disk(tmp_path):
    import errno

    def fill(tmp):
        raise OSError(errno.ENOSPC, "No space left on device")

    with pytest.raises(InputError, match=r"volume .*v\.tif: cannot write it: No space left on device"):
        with atomic_file(tmp_path / "v.tif", what="volume") as tmp:
            fill(tmp)
    # numpy's short write, as tifffile reports it
    with pytest.raises(InputError, match="short write .*disk is probably full"):
        with atomic_file(tmp_path / "v.tif", what="volume"):
            raise OSError("998784 requested and 1864 written")
    # a missing input read inside the block stays what it is
    with pytest.raises(FileNotFoundError):
        with atomic_file(tmp_path / "v.tif", what="volume"):
            open(tmp_path / "no_such_input.csv")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.skipif(not Path("/proc/self").is_dir(), reason="no /proc")
def test_a_folder_that_refuses_new_files_is_one_error(tmp_path):
    with pytest.raises(InputError, match=r"rod table /proc/r\.csv: cannot create a file in /proc"):
        with atomic_file("/proc/r.csv", what="rod table"):
            pass


def test_stale_temporaries_of_dead_processes_are_removed_by_the_next_write(tmp_path):
    from xraypack.outputs import _HOST

    dead, alive = _dead_pid(), os.getppid()
    stale = [tmp_path / f".v.tif.{_HOST}-{dead}-abcd1234.part", tmp_path / f".v.tif.{_HOST}-{dead}-x1.staged.npy",
             tmp_path / f".v.tif.{_HOST}-{dead}-x2.part.vtp"]
    keep = [tmp_path / f".v.tif.{_HOST}-{alive}-abcd1234.part",  # a running writer
            tmp_path / f".v.tif.otherhost-{dead}-abcd1234.part",  # another machine's, in a shared folder
            tmp_path / f".w.tif.{_HOST}-{dead}-abcd1234.part"]  # another target
    for p in stale + keep:
        p.write_text("x")
    with atomic_file(tmp_path / "v.tif") as tmp:
        tmp.write_text("new")
    assert (tmp_path / "v.tif").read_text() == "new"
    assert not any(p.exists() for p in stale) and all(p.exists() for p in keep)


KILLED_WRITER = """
import os, signal, sys
from xraypack.outputs import atomic_files
with atomic_files([sys.argv[1], sys.argv[2]]) as (a, b):
    a.write_text("volume")
    b.write_text("labels")
    os.kill(os.getpid(), signal.SIGKILL)
"""


def test_a_writer_killed_after_writing_every_file_leaves_no_target_and_the_rerun_cleans_up(tmp_path):
    from xraypack.outputs import atomic_files

    v, lab = tmp_path / "v.tif", tmp_path / "l.tif"
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    r = subprocess.run([sys.executable, "-c", KILLED_WRITER, str(v), str(lab)], env=env, capture_output=True)
    assert r.returncode == -9
    left = sorted(p.name for p in tmp_path.iterdir())
    assert len(left) == 2 and all(n.endswith(".part") for n in left)  # both complete, neither renamed
    with atomic_files([v, lab]) as (a, b):
        a.write_text("volume")
        b.write_text("labels")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["l.tif", "v.tif"]


def test_an_error_in_the_block_leaves_neither_file(tmp_path):
    from xraypack.outputs import atomic_files

    (tmp_path / "l.tif").write_text("old labels")
    with pytest.raises(ZeroDivisionError):
        with atomic_files([tmp_path / "v.tif", tmp_path / "l.tif"]) as (a, b):
            b.write_text("new labels")
            a.write_text("half a volume")
            1 / 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["l.tif"]
    assert (tmp_path / "l.tif").read_text() == "old labels"
