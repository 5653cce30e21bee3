"""Write outputs all-or-nothing.

A command that fails half way must not leave a file that looks complete.
:func:`atomic_file`, :func:`atomic_files` and :func:`atomic_dir` write into
temporary siblings and rename them into place only when the block finishes
without an exception. A full disk, a read-only file system or a folder that
refuses new files is an :class:`~xraypack.errors.InputError` naming the output.

Temporary names are ``.NAME.HOST-PID-XXXX.part`` (``.staged.npy`` for staged
label volumes): a process killed with SIGKILL cannot remove its own, so the
next write of the same target removes those of processes of this host that no
longer run (:func:`remove_stale`).
"""

from __future__ import annotations

import contextlib
import errno
import os
import re
import shutil
import socket
import stat
import tempfile
from pathlib import Path
from typing import Iterable, Iterator, Sequence

from .errors import InputError

#: errno values that only a write gives: no room, a read-only file system, a file too large.
WRITE_ERRNOS = {errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EFBIG}
#: errno values that are a failed write when they name one of the files being written.
PATH_ERRNOS = {errno.EACCES, errno.EPERM, errno.EIO, errno.ENOENT, errno.ENOTDIR}
_HOST = re.sub(r"[^A-Za-z0-9_]", "_", socket.gethostname()) or "host"


def _umask_mode() -> int:
    """The mode a plain ``open(path, 'w')`` would give a new file (0666 less the umask)."""
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


def check_parent(path: Path, what: str, *, write: bool = False) -> None:
    """InputError unless the folder of `path` exists (`what` names the output).

    Parameters
    ----------
    path : Path
        The output file.
    what : str
        How the output is named in the message.
    write : bool, optional
        Also write one byte to the probe file (a full disk takes an empty
        file but not its first byte).

    Raises
    ------
    InputError
        If the folder of `path` is missing, not a folder, not writable, or refuses a new file.
    """
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.exists():
        raise InputError(f"{what} {path}: folder {parent} does not exist")
    if not parent.is_dir():
        raise InputError(f"{what} {path}: {parent} is not a folder")
    _probe(parent, path, what, write=write)


def _probe(folder: Path, path: Path, what: str, *, write: bool) -> None:
    """InputError (naming `what` `path`) unless `folder` takes a new file, and with `write` its first byte."""
    if not os.access(folder, os.W_OK):
        raise InputError(f"{what} {path}: folder {folder} is not writable")
    # os.access trusts the mode bits (always writable for root); /proc and the like refuse new files anyway.
    try:
        fd, probe = tempfile.mkstemp(prefix=temp_prefix(path), suffix=".part", dir=folder)
    except OSError as err:
        raise InputError(f"{what} {path}: cannot create a file in {folder}: {err.strerror or err}") from None
    try:
        if write:
            os.write(fd, b"\0")
    except OSError as err:
        raise InputError(f"{what} {path}: cannot write it: {err.strerror or err}") from None
    finally:
        os.close(fd)
        with contextlib.suppress(OSError):
            os.unlink(probe)


def check_folder(path: str | os.PathLike, what: str) -> None:
    """InputError unless the output folder `path` can take a file with one byte in it.

    A folder that does not exist yet is made later with its parents; the
    nearest folder above it that exists is probed instead.

    Parameters
    ----------
    path : path-like
        The output folder.
    what : str
        How the output is named in the message.

    Raises
    ------
    InputError
        If `path` or the nearest existing path above it is not a folder, or
        that folder refuses a new file or its first byte (a full disk).
    """
    path = Path(path)
    base = path.absolute()
    while not base.exists() and base.parent != base:
        base = base.parent
    if not base.is_dir():
        raise InputError(f"{what} {path}: {base} is not a folder")
    _probe(base, path, what, write=True)


def temp_prefix(path: Path) -> str:
    """The start of this process's temporary names for `path` (``.NAME.HOST-PID-``).

    Parameters
    ----------
    path : Path
        The output file or folder.

    Returns
    -------
    str
        ``.NAME.HOST-PID-`` with this host's name and this process's id.
    """
    return f".{path.name}.{_HOST}-{os.getpid()}-"


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OSError):
        return True
    return True


def remove_stale(path: Path) -> list[Path]:
    """Remove the temporary siblings of `path` left by processes of this host that no longer run.

    Temporaries of running processes, and of other hosts (a shared folder),
    are left alone; one that cannot be removed is skipped.

    Parameters
    ----------
    path : Path
        The output file or folder whose temporaries are looked for.

    Returns
    -------
    list of Path
        The temporaries removed.
    """
    path = Path(path)
    pattern = re.compile(re.escape(f".{path.name}.") + r"(?P<host>[A-Za-z0-9_]+)-(?P<pid>\d+)-[^.]+"
                         r"\.(part|staged\.npy)(\.[A-Za-z0-9]+)?$")
    removed = []
    try:
        entries = list(os.scandir(path.parent if str(path.parent) else "."))
    except OSError:
        return removed
    for entry in entries:
        m = pattern.match(entry.name)
        if m is None or m["host"] != _HOST or int(m["pid"]) == os.getpid() or _alive(int(m["pid"])):
            continue
        try:
            if entry.is_dir(follow_symlinks=False):
                shutil.rmtree(entry.path)
            else:
                os.unlink(entry.path)
            removed.append(Path(entry.path))
        except OSError:
            pass
    return removed


def write_error(err: BaseException, paths: Iterable[str | os.PathLike] = ()) -> bool:
    """True if `err` is a failed write: no room, a read-only file system, no permission.

    ENOSPC, EDQUOT, EROFS and EFBIG always are; EACCES, EPERM, EIO, ENOENT and
    ENOTDIR only when they name a file under one of `paths` (the files or
    folders being written), so that a missing input stays what it is. numpy's
    ``tofile`` (behind tifffile) reports a short write as a bare
    ``OSError('N requested and M written')``; that counts too.

    Parameters
    ----------
    err : BaseException
        The error raised.
    paths : iterable of path-like, optional
        The files or folders being written.

    Returns
    -------
    bool
        Whether `err` is a failed write (broken pipes and interrupts never are).
    """
    if not isinstance(err, OSError) or isinstance(err, (BrokenPipeError, InterruptedError)):
        return False
    if err.errno in WRITE_ERRNOS or (err.errno is None and "written" in str(err)):
        return True
    if err.errno in PATH_ERRNOS and err.filename is not None:
        name = os.path.abspath(os.fsdecode(err.filename))
        return any(name == os.path.abspath(p) or name.startswith(os.path.abspath(p) + os.sep) for p in paths)
    return False


class WriteError(InputError):
    """An output that cannot be written: no room, a read-only file system, no permission."""


def _cannot_write(what: str, path: Path, err: OSError) -> WriteError:
    reason = err.strerror or str(err)
    if err.errno is None and "written" in str(err):
        reason = f"short write ({err}): the disk is probably full"
    return WriteError(f"{what} {path}: cannot write it: {reason}")


def make_temp(path: Path, what: str, *, suffix: str = ".part", folder: bool = False) -> Path:
    """A new temporary sibling of `path` (file or folder), after removing stale ones of the same target.

    Parameters
    ----------
    path : Path
        The final file or folder.
    what : str
        How the output is named in the message.
    suffix : str, optional
        Ending of the temporary name.
    folder : bool, optional
        Make a folder instead of an empty file.

    Returns
    -------
    Path
        The temporary, named ``.NAME.HOST-PID-XXXX<suffix>`` beside `path`.

    Raises
    ------
    WriteError
        If it cannot be created.
    """
    path = Path(path)
    remove_stale(path)
    parent = path.parent if str(path.parent) else Path(".")
    try:
        if folder:
            return Path(tempfile.mkdtemp(prefix=temp_prefix(path), suffix=suffix, dir=parent))
        fd, tmp = tempfile.mkstemp(prefix=temp_prefix(path), suffix=suffix, dir=parent)
        os.close(fd)
        return Path(tmp)
    except OSError as err:
        raise WriteError(f"{what} {path}: cannot create a file in {parent}: {err.strerror or err}") from None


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
    regular file (FIFO, device, socket), is a folder where a file is expected
    (or, for the options in `folders`, exists and is not a folder), or when its
    folder is missing, refuses new files or has no room for a byte.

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
            check_parent(path, name, write=True)
        for what, src in ins:
            if _same(path, src):
                raise InputError(f"{name} {path}: is {what}; choose another file name")
        for other, opath in outs[:k]:
            if _same(path, opath):
                raise InputError(f"{name} {path}: is the same file as {other}; choose another file name")


def _check_target(path: Path, what: str) -> None:
    check_parent(path, what)
    if path.is_dir():
        raise InputError(f"{what} {path}: is a folder, expected a file name")
    if _is_special(path):
        # Renaming over a FIFO or a device node would replace the node itself.
        raise InputError(f"{what} {path}: exists and is not a regular file")


@contextlib.contextmanager
def atomic_file(path: str | os.PathLike, *, what: str = "output") -> Iterator[Path]:
    """Yield a temporary path; on success rename it to `path`.

    Parameters
    ----------
    path : path-like
        Final file name.
    what : str, optional
        How the file is named in error messages.

    Yields
    ------
    Path
        The temporary file to write, beside `path`.

    Raises
    ------
    InputError
        The folder is missing or not writable, `path` is a folder or a special
        file, or the write fails for want of room or permission.
    """
    with atomic_files([path], what=what) as (tmp,):
        yield tmp


@contextlib.contextmanager
def atomic_files(paths: Sequence[str | os.PathLike], *,
                 what: str | Sequence[str] = "output") -> Iterator[list[Path]]:
    """Yield one temporary path per target; when the block succeeds, rename them all.

    Nothing is renamed before every file is complete, so an exception (or a
    SIGKILL while the files are written) leaves none of the targets new; only
    the renames themselves, microseconds, could be cut in between.

    Parameters
    ----------
    paths : sequence of path-like
        Final file names (different files).
    what : str or sequence of str, optional
        How each file is named in error messages.

    Yields
    ------
    list of Path
        One temporary file per target, in the order of `paths`.

    Raises
    ------
    InputError
        As :func:`atomic_file`, for any of the targets.
    """
    paths = [Path(p) for p in paths]
    whats = [what] * len(paths) if isinstance(what, str) else list(what)
    for path, w in zip(paths, whats):
        _check_target(path, w)
    tmps: list[Path] = []
    try:
        for path, w in zip(paths, whats):
            tmps.append(make_temp(path, w))
        current = None
        try:
            yield list(tmps)
            mode = _umask_mode()
            for current, (tmp, path) in enumerate(zip(tmps, paths)):
                # mkstemp makes the file private (0600); give it the mode a normal write would.
                os.chmod(tmp, mode)
            for current, (tmp, path) in enumerate(zip(tmps, paths)):
                os.replace(tmp, path)
        except OSError as err:
            if write_error(err, tmps + paths):
                if current is None:  # in the block: the file named by the error, else the first
                    named = [k for k, t in enumerate(tmps) if err.filename is not None
                             and os.path.abspath(os.fsdecode(err.filename)).startswith(os.path.abspath(t))]
                    current = named[0] if named else 0
                raise _cannot_write(whats[current], paths[current], err) from None
            raise
    finally:
        for tmp in tmps:
            if tmp.exists():
                tmp.unlink()


@contextlib.contextmanager
def atomic_dir(path: str | os.PathLike, *, what: str = "output folder") -> Iterator[Path]:
    """Yield a temporary folder; on success move its files into `path`.

    `path` is created if needed. Files already in `path` that the block does
    not write are left alone; files it writes replace earlier ones.

    Parameters
    ----------
    path : path-like
        The output folder.
    what : str, optional
        How the folder is named in error messages.

    Yields
    ------
    Path
        The temporary folder to write into, beside `path`.

    Raises
    ------
    InputError
        If `path` exists and is not a folder, its parent is missing or not
        writable, or the write fails for want of room or permission.
    """
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise InputError(f"{what} {path}: exists and is not a folder")
    target_parent = path if path.exists() else path.parent
    check_parent(path if not path.exists() else path / "x", what)
    tmp = make_temp(target_parent / path.name, what, folder=True)
    try:
        try:
            yield tmp
            path.mkdir(parents=True, exist_ok=True)
            _move_into(tmp, path)
        except OSError as err:
            if write_error(err, (tmp, path)):
                raise _cannot_write(what, path, err) from None
            raise
        except WriteError as err:  # a file of the block: named by its final path, not the temporary one
            raise WriteError(str(err).replace(str(tmp), str(path))) from None
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _move_into(tmp: Path, path: Path) -> None:
    """Move every entry of the folder `tmp` into the folder `path`, replacing what is there."""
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
