"""Where tasks run: one after another in this process, or as Dask tasks.

:class:`Executor` is the only place in xraypack that starts or joins a Dask
cluster: a loopback ``LocalCluster`` of single-threaded worker processes, or an
existing scheduler given by its address. The segmentation's slab passes and the
sweeps both run through it.
"""

from __future__ import annotations

import logging
from typing import Any, Callable, Iterator, Sequence

from .errors import InputError

__all__ = ["Executor", "require_dask"]


def require_dask(what: str) -> None:
    """Raise an InputError naming `what` and how to install Dask when it is missing.

    Parameters
    ----------
    what : str
        What needs Dask, named in the message.

    Raises
    ------
    InputError
        If the ``distributed`` package is not installed.
    """
    import importlib.util

    if importlib.util.find_spec("distributed") is None:
        raise InputError(f"{what}: needs Dask; install it with pip install 'xraypack[dask]'")


class _Done:
    """The outcome of a task run in this process: its value, or the exception it raised."""

    def __init__(self, func, args, kwargs):
        try:
            self._value, self._error = func(*args, **kwargs), None
        except Exception as err:  # handed to the caller by result()
            self._value, self._error = None, err

    def result(self):
        if self._error is not None:
            raise self._error
        return self._value


class Executor:
    """Runs tasks serially, or on a local or remote Dask cluster.

    Parameters
    ----------
    workers : int, optional
        Start a loopback ``LocalCluster`` of this many single-threaded
        processes. None or 1 (and no `scheduler`): run in this process.
    scheduler : str, optional
        Address of an existing Dask scheduler (``tcp://HOST:8786``) instead.
    what : str
        The option or command named in errors (no Dask, no connection).
    serial_one : bool
        Whether ``workers=1`` means "in this process" (True) or one worker process.

    Examples
    --------
    >>> with Executor() as ex:
    ...     ex.map(pow, [(2, 3), (3, 2)])
    [8, 9]
    """

    def __init__(self, workers: int | None = None, scheduler: str | None = None, *, what: str = "workers",
                 serial_one: bool = True):
        self.client = self.cluster = None
        if scheduler is None and (workers is None or (workers == 1 and serial_one)):
            return
        require_dask(what)
        from distributed import Client, LocalCluster

        if scheduler:
            try:
                self.client = Client(scheduler, timeout="10s")
            except (OSError, TimeoutError) as err:
                raise InputError(f"{what}: cannot connect to the scheduler {scheduler} ({err})") from None
            except (ValueError, TypeError) as err:  # Dask cannot parse the address
                raise InputError(f"{what}: {scheduler!r} is not a scheduler address like tcp://HOST:8786 "
                                 f"({err})") from None
            return
        if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
            raise InputError(f"{what}: must be a positive whole number of processes, got {workers!r}")
        self.cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                    host="127.0.0.1", dashboard_address="127.0.0.1:0",
                                    silence_logs=logging.WARNING)
        self.client = Client(self.cluster)

    @property
    def serial(self) -> bool:
        """True when tasks run in this process."""
        return self.client is None

    def as_completed(self, func: Callable, calls: Sequence[tuple], *, kwargs: dict | None = None,
                     keys: Sequence[str] | None = None) -> Iterator[tuple[int, Any]]:
        """Run ``func(*call, **kwargs)`` for every call; yield ``(index, outcome)`` as each ends.

        ``outcome.result()`` returns the task's value or raises its exception,
        so that one failed task need not lose the others. Serially, the
        tasks run in order, each when the previous outcome has been taken.
        """
        kwargs = kwargs or {}
        if self.client is None:
            for i, call in enumerate(calls):
                yield i, _Done(func, call, kwargs)
            return
        from distributed import as_completed

        futures = [self.client.submit(func, *call, **kwargs, pure=False,
                                      **({"key": keys[i]} if keys is not None else {}))
                   for i, call in enumerate(calls)]
        index = {f.key: i for i, f in enumerate(futures)}
        for f in as_completed(futures):
            yield index[f.key], f

    def map(self, func: Callable, calls: Sequence[tuple], *, kwargs: dict | None = None,
            done: Callable[[int], None] | None = None) -> list:
        """Results of ``func(*call, **kwargs)`` in the order of `calls`; the first error is raised.

        `done` is called with the index of each task as it ends.
        """
        results = [None] * len(calls)
        for i, outcome in self.as_completed(func, calls, kwargs=kwargs):
            results[i] = outcome.result()
            if done is not None:
                done(i)
        return results

    def close(self) -> None:
        """Disconnect, and stop the local cluster if this executor started one."""
        if self.client is not None:
            self.client.close()
        if self.cluster is not None:
            self.cluster.close()
        self.client = self.cluster = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
