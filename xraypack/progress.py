"""Progress bars for stages that take more than a few seconds.

:class:`Bar` draws ``label [#####.....]  42 %  3.1 s`` on one line, redrawn in
place (carriage return), at most every ``interval`` seconds. It draws only when
enabled: by default (``enabled=None``) when its stream is a terminal, so that
batch runs, pipes and log files get nothing; ``True`` draws anyway, ``False``
never. When closed it erases its line, so that the stage's own summary line
(``--verbose``) takes its place.

:class:`TqdmBar` is the same bar drawn by ``tqdm.auto`` (a widget in a
notebook). :class:`Bars` makes the bars of a run, and :func:`stage_progress`
turns the ``progress=`` option of the library into one.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from typing import TextIO

__all__ = ["Bar", "TqdmBar", "Bars", "bars_enabled", "stage_progress"]


def bars_enabled(setting: bool | None, stream: TextIO | None = None) -> bool:
    """Whether bars draw.

    Parameters
    ----------
    setting : bool or None
        True or False; None for "when `stream` is a terminal".
    stream : file, optional
        Default ``sys.stderr``.

    Returns
    -------
    bool
    """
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

    def update(self, n: float = 1) -> None:
        """Add `n` steps.

        Parameters
        ----------
        n : int or float
        """
        self.set(self.done + n)

    def set(self, done: float) -> None:
        """Set the steps done so far.

        Parameters
        ----------
        done : int or float
            Clipped to ``0 .. total``.
        """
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

    def __call__(self, done: float, total: float | None = None) -> None:
        """``bar(done, total)``: the callback form the stages take (`total` may change)."""
        if total is not None and float(total) != self.total:
            self._retotal(float(total))
        self.set(done)

    def _retotal(self, total: float) -> None:
        self.total = total


class TqdmBar(Bar):
    """A :class:`Bar` drawn by ``tqdm.auto`` (a widget in a notebook).

    Parameters
    ----------
    label : str
        The bar's description.
    total : int or float
        Steps to do.
    stream : file, optional
        Where a text bar is drawn (default ``sys.stderr``).
    """

    def __init__(self, label: str, total, *, stream=None):
        from tqdm.auto import tqdm

        super().__init__(label, total, enabled=True, stream=stream)
        self._bar = tqdm(total=self.total, desc=label.strip(), leave=False, file=stream,
                         bar_format="{l_bar}{bar}| {elapsed}")

    def set(self, done: float) -> None:
        """Set the steps done so far.

        Parameters
        ----------
        done : int or float
            Clipped to ``0 .. total``.
        """
        new = min(max(float(done), 0.0), max(self.total, 0.0))
        if not self.closed and new != self.done:
            self._bar.update(new - self.done)
        self.done = new

    def close(self) -> None:
        """Mark the stage finished and remove the bar."""
        if not self.closed:
            self._bar.close()
            self.closed = True

    def _retotal(self, total: float) -> None:
        self.total = total
        self._bar.total = total
        self._bar.refresh()


def _have_tqdm() -> bool:
    from importlib.util import find_spec

    return find_spec("tqdm") is not None


class Bars:
    """Makes the progress bars of one run.

    Parameters
    ----------
    kind : {'auto', 'tqdm', 'builtin'}
        ``'auto'``: ``tqdm.auto`` when tqdm is installed, else :class:`Bar`.
    enabled : bool or None
        Whether the bars draw (see :func:`bars_enabled`); a tqdm bar always draws.
    stream : file, optional
        Default ``sys.stderr``.
    """

    def __init__(self, kind: str = "auto", *, enabled: bool | None = True, stream=None):
        if kind not in ("auto", "tqdm", "builtin"):
            raise ValueError(f"Bars: kind {kind!r} is not 'auto', 'tqdm' or 'builtin'")
        self.stream = stream
        self.enabled = bars_enabled(enabled, sys.stderr if stream is None else stream)
        self.tqdm = self.enabled and (kind == "tqdm" or (kind == "auto" and _have_tqdm()))

    def bar(self, label: str, total: float) -> Bar:
        """A bar for one stage.

        Parameters
        ----------
        label : str
            Drawn before the bar.
        total : int or float
            Steps to do.

        Returns
        -------
        Bar or TqdmBar
            A :class:`Bar` that draws nothing when the bars are not enabled.
        """
        if self.tqdm:
            return TqdmBar(label, total, stream=self.stream)
        return Bar(label, total, enabled=self.enabled, stream=self.stream)


def stage_progress(progress: bool | Callable[[str, float], None] | Bars | None) -> tuple:
    """The ``progress=`` option of the library as ``(bars, callback)``.

    Parameters
    ----------
    progress : None, bool, callable or Bars
        None or False: nothing; True: :class:`Bars` (tqdm when installed,
        else the built-in bar on stderr); a callable: called as
        ``progress(stage, seconds)`` after every stage; a :class:`Bars`:
        those bars.

    Returns
    -------
    bars : Bars or None
    callback : callable or None

    Raises
    ------
    InputError
        For anything else.
    """
    if progress is None or progress is False:
        return None, None
    if progress is True:
        return Bars(), None
    if isinstance(progress, Bars):
        return progress, None
    if callable(progress):
        return None, progress
    from .errors import InputError

    raise InputError(f"progress: {progress!r} is not True, False, a Bars or a callable progress(stage, seconds)")
