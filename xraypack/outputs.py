"""Write outputs all-or-nothing.

A command that fails half way must not leave a file that looks complete.
:func:`atomic_file` and :func:`atomic_dir` write into a temporary sibling and
rename it into place only when the block finishes without an exception.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import stat
import tempfile
from pathlib import Path
from typing import Iterator

from .errors import InputError


def _umask_mode() -> int:
    """The mode a plain ``open(path, 'w')`` would give a new file (0666 less the umask)."""
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


def check_parent(path: Path, what: str) -> None:
    """InputError unless the folder of `path` exists (`what` names the output)."""
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.exists():
        raise InputError(f"{what} {path}: folder {parent} does not exist")
    if not parent.is_dir():
        raise InputError(f"{what} {path}: {parent} is not a folder")
    if not os.access(parent, os.W_OK):
        raise InputError(f"{what} {path}: folder {parent} is not writable")


def _is_special(path: Path) -> bool:
    """True if something other than a regular file or a folder is at `path` (FIFO, device, socket)."""
    try:
        mode = os.stat(path).st_mode
    except OSError:
        return False
    return not (stat.S_ISREG(mode) or stat.S_ISDIR(mode))


def _same(a: Path, b: Path) -> bool:
    """True if `a` and `b` name the same file (links and relative spellings resolved)."""
    try:
        return os.path.samefile(a, b)
    except OSError:
        return os.path.realpath(a) == os.path.realpath(b)


def check_outputs(outputs: dict, inputs: dict | None = None, *, folders: tuple = ()) -> None:
    """InputError unless every output path can be written without harming anything.

    Call it before anything is read or computed. An output is refused when it
    is one of the inputs, the same file as another output, exists and is not a
    regular file (FIFO, device, socket), or is a folder where a file is
    expected (or, for the options in `folders`, exists and is not a folder).

    Parameters
    ----------
    outputs : dict
        Option name (e.g. ``"-o"``) -> output path; None entries are skipped.
    inputs : dict, optional
        What an input is called in messages (e.g. ``"the input volume"``) -> path.
    folders : tuple of str, optional
        Options of `outputs` that name a folder, not a file.
    """
    outs = [(name, Path(p)) for name, p in outputs.items() if p is not None and str(p) != ""]
    ins = [(what, Path(p)) for what, p in (inputs or {}).items() if p is not None and str(p) != ""]
    for k, (name, path) in enumerate(outs):
        if name in folders:
            if path.exists() and not path.is_dir():
                raise InputError(f"{name} {path}: exists and is not a folder")
        else:
            if path.is_dir():
                raise InputError(f"{name} {path}: is a folder, expected a file name")
            if _is_special(path):
                raise InputError(f"{name} {path}: exists and is not a regular file")
        for what, src in ins:
            if _same(path, src):
                raise InputError(f"{name} {path}: is {what}; choose another file name")
        for other, opath in outs[:k]:
            if _same(path, opath):
                raise InputError(f"{name} {path}: is the same file as {other}; choose another file name")


@contextlib.contextmanager
def atomic_file(path: str | os.PathLike, *, what: str = "output") -> Iterator[Path]:
    """Yield a temporary path; on success rename it to `path`.

    Parameters
    ----------
    path : path-like
        Final file name.
    what : str, optional
        How the file is named in error messages.
    """
    path = Path(path)
    check_parent(path, what)
    if path.is_dir():
        raise InputError(f"{what} {path}: is a folder, expected a file name")
    if _is_special(path):
        # Renaming over a FIFO or a device node would replace the node itself.
        raise InputError(f"{what} {path}: exists and is not a regular file")
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".part", dir=path.parent or ".")
    os.close(fd)
    tmp = Path(tmp)
    try:
        yield tmp
        # mkstemp makes the file private (0600); give it the mode a normal write would.
        os.chmod(tmp, _umask_mode())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


@contextlib.contextmanager
def atomic_dir(path: str | os.PathLike, *, what: str = "output folder") -> Iterator[Path]:
    """Yield a temporary folder; on success move its files into `path`.

    `path` is created if needed. Files already in `path` that the block does
    not write are left alone; files it writes replace earlier ones.
    """
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise InputError(f"{what} {path}: exists and is not a folder")
    target_parent = path if path.exists() else path.parent
    check_parent(path if not path.exists() else path / "x", what)
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".part", dir=target_parent))
    try:
        yield tmp
        path.mkdir(parents=True, exist_ok=True)
        mode = _umask_mode()
        for item in sorted(tmp.iterdir()):
            if item.is_file():
                os.chmod(item, mode)
            dest = path / item.name
            if dest.is_dir() and not item.is_dir():
                shutil.rmtree(dest)
            if item.is_dir():
                if dest.exists():
                    shutil.rmtree(dest)
                shutil.move(str(item), str(dest))
            else:
                os.replace(item, dest)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
