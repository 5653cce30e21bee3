"""Stage timings and progress of a segmentation run."""

from __future__ import annotations

import sys
import time

from ..progress import Bar, bars_enabled

__all__ = ["Clock"]


class Clock:
    """Times stages; with `verbose`, one line per stage on stderr.

    On big volumes (``big``), a ``stage ...`` line when a stage starts too,
    overwritten on a terminal.

    Parameters
    ----------
    verbose : bool
        Print the time and result of every stage.
    progress : callable, optional
        ``progress(stage, seconds)`` after every stage.
    bars : bool or None
        Progress bars of :meth:`bar`: None when stderr is a terminal, True, False.
    """

    def __init__(self, verbose, progress, bars=False):
        self.t = time.perf_counter()
        self.timings = {}
        self.verbose = verbose
        self.progress = progress
        self.big = False
        self.bars = bars_enabled(bars)

    def begin(self, stage):
        """Say that `stage` starts (verbose, big volumes only)."""
        if self.verbose and self.big:
            end = "\r" if sys.stderr.isatty() else "\n"
            sys.stderr.write(f"segment: {stage:<10} ...{end}")
            sys.stderr.flush()

    def bar(self, stage, total) -> Bar:
        """A progress bar for `stage` (drawn only when bars are enabled)."""
        return Bar(f"segment: {stage:<10}", total, enabled=self.bars)

    def lap(self, stage, note=""):
        """Add the time since the last lap to `stage`; print it with `note` when verbose."""
        now = time.perf_counter()
        dt = now - self.t
        self.timings[stage] = self.timings.get(stage, 0.0) + dt
        self.t = now
        if self.verbose:
            sys.stderr.write(f"segment: {stage:<10} {dt:7.2f} s  {note}\n")
            sys.stderr.flush()
        if self.progress is not None:
            self.progress(stage, dt)
