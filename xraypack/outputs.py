"""Write outputs all-or-nothing.

A command that fails half way must not leave a file that looks complete.
:func:`atomic_file` and :func:`atomic_dir` write into a temporary sibling and
rename it into place only when the block finishes without an exception.
"""

from __future__ import annotations

import contextlib
import os
import shutil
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
