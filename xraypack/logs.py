"""Logging: the library logs to ``logging.getLogger("xraypack")`` and prints nothing itself.

The library's modules log through child loggers (``xraypack.segment.clock``,
...): each stage of a segmentation is one INFO record. Nothing reaches stderr
unless a handler is configured, as the command line does with
:func:`log_to_stderr`; in Python::

    import logging
    logging.basicConfig(level=logging.INFO)   # or:
    logging.getLogger("xraypack").setLevel(logging.INFO)
"""

from __future__ import annotations

import logging
import sys
from collections.abc import Iterator
from contextlib import contextmanager

__all__ = ["LOGGER", "StderrHandler", "log_to_stderr"]

#: The library's top logger; a :class:`logging.NullHandler` keeps it silent by default.
LOGGER = logging.getLogger("xraypack")
LOGGER.addHandler(logging.NullHandler())


class StderrHandler(logging.StreamHandler):
    """The messages alone, one per line; a record with ``transient=True`` is overwritten on a terminal.

    Parameters
    ----------
    stream : file, optional
        Default ``sys.stderr`` (as it is when the handler is made).
    """

    def __init__(self, stream=None):
        super().__init__(sys.stderr if stream is None else stream)
        self.setFormatter(logging.Formatter("%(message)s"))

    def emit(self, record: logging.LogRecord) -> None:
        """Write `record`, ending it with a carriage return when transient and on a terminal.

        Parameters
        ----------
        record : logging.LogRecord
        """
        from .progress import bars_enabled

        transient = getattr(record, "transient", False) and bars_enabled(None, self.stream)
        self.terminator = "\r" if transient else "\n"
        super().emit(record)


@contextmanager
def log_to_stderr(level: int = logging.INFO) -> Iterator[StderrHandler]:
    """Show the library's records of `level` and above on stderr while the block runs.

    Parameters
    ----------
    level : int
        A :mod:`logging` level (``logging.INFO`` for ``-v``).

    Yields
    ------
    StderrHandler
        The handler, removed (and the logger's level restored) afterwards.
    """
    handler = StderrHandler()
    old = LOGGER.level
    LOGGER.addHandler(handler)
    LOGGER.setLevel(level)
    try:
        yield handler
    finally:
        LOGGER.removeHandler(handler)
        LOGGER.setLevel(old)
