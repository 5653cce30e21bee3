"""Stage timings and progress of a segmentation run.

Every stage is one INFO record of the ``xraypack.segment.clock`` logger
(``segment: flood  1.23 s  ...``); progress bars and a ``progress(stage,
seconds)`` callback come from the ``progress=`` option
(:func:`~xraypack.progress.stage_progress`).
"""

from __future__ import annotations

import logging
import sys
import time
import warnings
from collections.abc import Callable

from ..logs import LOGGER
from ..progress import Bar, Bars, bars_enabled, stage_progress

__all__ = ["Clock", "clock_for_call"]

log = LOGGER.getChild("segment.clock")


class Clock:
    """Times stages, logs one line per stage, draws the bars of the long stages.

    On big volumes (``big``), a transient ``stage ...`` record when a stage
    starts too (overwritten on a terminal).

    Parameters
    ----------
    progress : None, bool, callable or Bars
        See :func:`~xraypack.progress.stage_progress`.
    echo : bool
        Also write every stage line on stderr, whatever the logging
        configuration (the deprecated ``verbose=True``).
    """

    def __init__(self, progress=None, *, echo: bool = False):
        self.t = time.perf_counter()
        self.timings: dict[str, float] = {}
        self._bars, self.progress = stage_progress(progress)
        self.echo = bool(echo)
        self.big = False
        #: Whether the bars draw.
        self.bars = self._bars is not None and self._bars.enabled

    def _say(self, text: str, transient: bool = False) -> None:
        if self.echo:
            end = "\r" if transient and bars_enabled(None) else "\n"
            sys.stderr.write(text + end)
            sys.stderr.flush()
        else:
            log.info(text, extra={"transient": transient})

    def begin(self, stage: str) -> None:
        """Say that `stage` starts (big volumes only).

        Parameters
        ----------
        stage : str
        """
        if self.big and (self.echo or log.isEnabledFor(logging.INFO)):
            self._say(f"segment: {stage:<10} ...", transient=True)

    def bar(self, stage: str, total: float) -> Bar:
        """A progress bar for `stage`.

        Parameters
        ----------
        stage : str
        total : int or float
            Steps to do.

        Returns
        -------
        Bar or TqdmBar
            One that draws nothing when the run has no bars.
        """
        label = f"segment: {stage:<10}"
        return self._bars.bar(label, total) if self._bars is not None else Bar(label, total, enabled=False)

    def lap(self, stage: str, note: str = "") -> None:
        """Add the time since the last lap to `stage`; log it with `note`.

        Parameters
        ----------
        stage : str
        note : str
            What the stage found or decided.
        """
        now = time.perf_counter()
        dt = now - self.t
        self.timings[stage] = self.timings.get(stage, 0.0) + dt
        self.t = now
        self._say(f"segment: {stage:<10} {dt:7.2f} s  {note}".rstrip())
        if self.progress is not None:
            self.progress(stage, dt)


def clock_for_call(progress: bool | Callable[[str, float], None] | Bars | None = None,
                   deprecated: dict | None = None, *, what: str = "segment_volume") -> Clock:
    """The :class:`Clock` of one call, from its ``progress=`` and the deprecated keywords.

    Parameters
    ----------
    progress : None, bool, callable or Bars
        See :func:`~xraypack.progress.stage_progress`.
    deprecated : dict, optional
        ``verbose`` (bool: stage lines on stderr) and ``bars`` (bool or None:
        the built-in bars, None for "on a terminal"), each with a
        :class:`DeprecationWarning`.
    what : str
        The function's name, for the messages.

    Returns
    -------
    Clock

    Raises
    ------
    TypeError
        For any other keyword, as Python does for an unknown one.
    """
    deprecated = dict(deprecated or {})
    unknown = sorted(set(deprecated) - {"verbose", "bars"})
    if unknown:
        raise TypeError(f"{what}() got an unexpected keyword argument {unknown[0]!r}")
    if "verbose" in deprecated:
        warnings.warn(f"{what}: verbose= is deprecated; the stages are logged to logging.getLogger('xraypack') "
                      "(e.g. logging.basicConfig(level=logging.INFO))", DeprecationWarning, stacklevel=3)
    if "bars" in deprecated:
        warnings.warn(f"{what}: bars= is deprecated; use progress=True", DeprecationWarning, stacklevel=3)
        if deprecated["bars"] is not False and progress is None:
            progress = Bars("builtin", enabled=deprecated["bars"])
    return Clock(progress, echo=bool(deprecated.get("verbose", False)))
