"""A folder on a full file system: a 64 kiB tmpfs filled to the last block (needs root to mount)."""

from __future__ import annotations

import contextlib
import shutil
import subprocess

import pytest


@contextlib.contextmanager
def full_disk(tmp_path):
    """Yield a folder where new files can be made but no byte can be written (ENOSPC); skip without mount."""
    mnt = tmp_path / "full"
    mnt.mkdir()
    if shutil.which("mount") is None or subprocess.run(
            ["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(mnt)], capture_output=True).returncode:
        pytest.skip("cannot mount a small tmpfs here (needs root)")
    try:
        with open(mnt / "filler", "wb", buffering=0) as fh:
            with contextlib.suppress(OSError):
                for _ in range(64):
                    fh.write(bytes(4096))
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], capture_output=True)


def left_in(folder) -> list[str]:
    """Names in `folder` (hidden ones too) other than the filler."""
    return sorted(p.name for p in folder.iterdir() if p.name != "filler")
