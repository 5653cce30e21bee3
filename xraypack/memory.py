"""How much memory a command may use, and the check made before a large allocation.

The limit is the memory available now (``MemAvailable``), or the
``--max-memory`` of the command. Commands that allocate grids or meshes
estimate what they need first and refuse, with one line, what exceeds it.
"""

from __future__ import annotations

import math
import re

from .errors import InputError
from .readers.common import available_memory, human_bytes

__all__ = ["parse_memory", "memory_limit", "check_fits"]

_UNITS = {"": 1, "b": 1, "k": 2**10, "m": 2**20, "g": 2**30, "t": 2**40}


def parse_memory(text: str | int | float, *, option: str = "--max-memory") -> int:
    """Bytes of a size written as ``N``, ``N B``, ``NK``, ``NM``, ``NG`` or ``NT`` (powers of 1024).

    ``KiB``/``KB`` and the like are accepted; case does not matter.

    Parameters
    ----------
    text : str or number
        The size (a number is read as its text).
    option : str, optional
        The option named in the message.

    Returns
    -------
    int
        The size in bytes, rounded down.

    Raises
    ------
    InputError
        Not a size, or not positive.
    """
    m = re.fullmatch(r"\s*([0-9]*\.?[0-9]+(?:[eE][+-]?[0-9]+)?)\s*([kKmMgGtT]?)(?:i?[bB])?\s*", str(text))
    if m is None:
        raise InputError(f"{option}: {text!r} is not a size (e.g. 8G, 512M, 1000000)")
    value = float(m[1]) * _UNITS[m[2].lower()]
    if not (math.isfinite(value) and value >= 1):
        raise InputError(f"{option}: must be a positive size, got {text!r}")
    return int(value)


def memory_limit(max_memory: int | None = None) -> tuple[int, str]:
    """The byte limit and how it is named: `max_memory` if given, else the memory available now.

    Parameters
    ----------
    max_memory : int, optional
        A limit in bytes (the ``--max-memory`` of a command).

    Returns
    -------
    limit : int
        The limit in bytes.
    named : str
        How the limit is named in messages.
    """
    if max_memory is not None:
        return int(max_memory), f"the --max-memory of {human_bytes(max_memory)}"
    have = available_memory()
    return have, f"the {human_bytes(have)} available"


def check_fits(where: str, need: float, *, max_memory: int | None = None, hint: str = "") -> None:
    """InputError naming `where` when `need` bytes exceed :func:`memory_limit`.

    Parameters
    ----------
    where : str
        What would be allocated (``"grid of 10x10x10 voxels"``).
    need : float
        Estimated bytes.
    max_memory : int, optional
        The limit instead of the memory available.
    hint : str, optional
        What to change, appended after a semicolon.

    Raises
    ------
    InputError
        If `need` exceeds the limit.
    """
    limit, named = memory_limit(max_memory)
    if need > limit:
        tail = f"; {hint}" if hint else ""
        raise InputError(f"{where}: needs about {human_bytes(need)} of memory, more than {named}{tail}")
