"""A one-line progress bar on stderr, for stages that take more than a few seconds.

:class:`Bar` draws ``label [#####.....]  42 %  3.1 s`` on one line, redrawn in
place (carriage return), at most every ``interval`` seconds. It draws only when
enabled: by default (``enabled=None``) when its stream is a terminal, so that
batch runs, pipes and log files get nothing; ``True`` draws anyway, ``False``
never. When closed it erases its line, so that the stage's own summary line
(``--verbose``) takes its place.
"""

from __future__ import annotations

import sys
import time

__all__ = ["Bar", "bars_enabled"]


def bars_enabled(setting, stream=None) -> bool:
    """Whether bars draw: ``setting`` True/False, or None for "when `stream` (stderr) is a terminal"."""
    if setting is not None:
        return bool(setting)
    stream = sys.stderr if stream is None else stream
    isatty = getattr(stream, "isatty", None)
    try:
        return bool(isatty()) if isatty is not None else False
    except (ValueError, OSError):  # closed or detached stream
        return False


class Bar:
    """Progress of one stage: ``done`` out of ``total`` steps.

    Parameters
    ----------
    label : str
        Printed before the bar.
    total : int or float
        Steps to do (> 0; 0 or less gives a bar that is full at once).
    enabled : bool or None
        See :func:`bars_enabled`.
    stream : file, optional
        Default ``sys.stderr``.
    interval : float
        Least time (s) between two redraws.
    width : int
        Characters of the bar itself.

    Attributes
    ----------
    done : float
        Steps reported so far (never above `total`).
    """

    def __init__(self, label: str, total, *, enabled=None, stream=None, interval: float = 0.2,
                 width: int = 30):
        self.label = label
        self.total = float(total)
        self.stream = sys.stderr if stream is None else stream
        self.enabled = bars_enabled(enabled, self.stream)
        self.interval = float(interval)
        self.width = int(width)
        self.done = 0.0
        self.t0 = time.perf_counter()
        self._last = -float("inf")
        self._drawn = 0
        self.closed = False

    def update(self, n=1) -> None:
        """Add `n` steps."""
        self.set(self.done + n)

    def set(self, done) -> None:
        """Set the steps done so far (clipped to ``0 .. total``)."""
        self.done = min(max(float(done), 0.0), max(self.total, 0.0))
        now = time.perf_counter()
        if self.enabled and not self.closed and (now - self._last >= self.interval or self.done >= self.total):
            self._last = now
            self._draw(now)

    def _draw(self, now) -> None:
        frac = self.done / self.total if self.total > 0 else 1.0
        full = int(round(frac * self.width))
        text = (f"{self.label} [{'#' * full}{'.' * (self.width - full)}] {100 * frac:3.0f} %  "
                f"{now - self.t0:5.1f} s")
        self.stream.write("\r" + text + " " * max(self._drawn - len(text), 0))
        self.stream.flush()
        self._drawn = len(text)

    def close(self) -> None:
        """Mark the stage finished and erase the bar's line."""
        if self.closed:
            return
        if self.enabled and self._drawn:
            self.stream.write("\r" + " " * self._drawn + "\r")
            self.stream.flush()
        self.closed = True

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    def __call__(self, done, total=None) -> None:
        """``bar(done, total)``: the callback form the stages take (`total` may change)."""
        if total is not None:
            self.total = float(total)
        self.set(done)
