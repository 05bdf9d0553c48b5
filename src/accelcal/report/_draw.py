"""The report's figures drawn in worker processes, beside the calibration.

Beyond the calibration, a report's time is matplotlib's: its import (half a second) and its
drawing (a few tenths of a second a figure), all of it holding the GIL, so that a thread
beside the calibration slows it about as much as it brings. `workers` (the command line's
``report``) starts processes that load matplotlib at once, while the recording is read and
calibrated; `drawn(fn, *args)` then hands them a figure (the function of
`accelcal.report.figures` and its data, which pickle) and returns a placeholder of its
image, and `resolved(page)` puts each PNG in its place once drawn. The figures are the
same, byte for byte: the same functions draw them with the same library. Without workers
(the library's calls), or when a worker fails, a figure is drawn here, at once.
"""

from __future__ import annotations

import contextlib
import importlib.util
import itertools
import multiprocessing
import os
import signal
import sys
import threading
import uuid
from collections.abc import Callable, Iterator
from concurrent.futures import Future, ProcessPoolExecutor
from typing import Any

from .._errors import InputError
from ._markup import figure_to_data_uri

__all__ = ["drawn", "require_matplotlib", "resolved", "workers"]

_INSTALL = "the report needs matplotlib: pip install 'accelcal[plot]'"
_NICE = 10  # the workers' priority below this process's
_WAIT = 300.0  # s a figure is waited for before it is drawn here instead
_pool: ProcessPoolExecutor | None = None
_pending: dict[str, tuple[Future, Callable[..., Any], tuple, dict]] = {}
_lock = threading.Lock()
_prefix = f"accelcal-figure-{uuid.uuid4().hex}-"
_count = itertools.count()


_PRELOAD = ["accelcal.report._draw", "accelcal.report.figures", "matplotlib.figure",
            "matplotlib.backends.backend_agg"]


@contextlib.contextmanager
def workers(n: int = 2, method: str | None = None) -> Iterator[None]:
    """Draw the figures of the reports rendered inside on `n` worker processes, started
    now (they load matplotlib while the caller goes on); they stop at the end, at once
    when it ends in an error (a Ctrl-C: they are stopped, not waited for).

    The workers are forked from this process, on Linux, while it runs no other thread (a
    fork copies what is loaded already, and no lock another thread could hold); else (or
    with no matplotlib) there are none and each figure is drawn here. `method`
    ``"forkserver"`` forks them from multiprocessing's fork server instead, which loads
    matplotlib once for all the workers of the process: for a caller whose main module
    may be imported again (the server's children import it, as spawn's do: a script's
    code must be under ``if __name__ == "__main__"``).
    """
    global _pool
    if method is None and sys.platform == "linux" and threading.active_count() == 1:
        method = "fork"
    if (_pool is not None or n < 1 or method is None
            or importlib.util.find_spec("matplotlib") is None):
        yield
        return
    try:
        pool = ProcessPoolExecutor(n, mp_context=_context(method), initializer=_warm)
        for _ in range(n):  # start the workers now
            pool.submit(os.getpid)
    except (OSError, RuntimeError, ValueError):  # no processes here: draw in this one
        yield
        return
    _pool = pool
    try:
        yield
    except BaseException:
        _pool = None
        _stop(pool)
        raise
    _pool = None
    try:
        pool.shutdown(wait=True, cancel_futures=True)
    except BaseException:  # a Ctrl-C while they finish: stop them
        _stop(pool)
        raise


def _stop(pool: ProcessPoolExecutor) -> None:
    """Stop the workers now: no figure is waited for (a second Ctrl-C cannot leave the
    process waiting on them at exit)."""
    processes = list(getattr(pool, "_processes", {}).values())  # (the pool's own table)
    pool.shutdown(wait=False, cancel_futures=True)
    for proc in processes:
        with contextlib.suppress(Exception):
            proc.terminate()
    for proc in processes:
        with contextlib.suppress(Exception):
            proc.join(1.0)


def _context(method: str) -> Any:
    ctx = multiprocessing.get_context(method)
    if method == "forkserver":
        ctx.set_forkserver_preload(_PRELOAD)  # (once the server runs, it keeps its own)
    return ctx


def require_matplotlib() -> None:
    """`InputError` with the install hint when matplotlib is missing (found, not loaded,
    when the workers draw)."""
    if _pool is not None:
        if importlib.util.find_spec("matplotlib") is None:
            raise InputError(_INSTALL)
        return
    from .figures import require_matplotlib as loaded

    loaded()


def drawn(fn: Callable[..., Any], *args: Any, **kwargs: Any) -> str:
    """The figure ``fn(*args, **kwargs)`` as a PNG data URI: a placeholder that `resolved`
    replaces while workers draw, the image itself otherwise."""
    pool = _pool
    if pool is not None:
        with contextlib.suppress(Exception):  # a broken pool, data that do not pickle
            future = pool.submit(_draw, fn, args, kwargs)
            token = f"{_prefix}{next(_count)}."  # ended: no token begins another
            with _lock:
                _pending[token] = (future, fn, args, kwargs)
            return token
    return _here(fn, args, kwargs)


def resolved(page: str) -> str:
    """`page` with each figure placeholder replaced by its image (waiting for the workers);
    a figure a worker could not draw is drawn here (its error, if any, raised here)."""
    with _lock:
        mine = [t for t in _pending if t in page]
        jobs = {t: _pending.pop(t) for t in mine}
    for token, (future, fn, args, kwargs) in jobs.items():
        try:
            uri = future.result(timeout=_WAIT)
        except Exception:  # the worker's failure (or the figure's error, or a worker that
            uri = _here(fn, args, kwargs)  # never answers): as if drawn here
        page = page.replace(token, uri)
    return page


def _here(fn: Callable[..., Any], args: tuple, kwargs: dict) -> str:
    return figure_to_data_uri(fn(*args, **kwargs))


def _draw(fn: Callable[..., Any], args: tuple, kwargs: dict) -> str:
    """In a worker: the figure drawn and encoded."""
    return _here(fn, args, kwargs)


def _warm() -> None:
    """A worker's start: matplotlib's figure, canvas and text machinery loaded (and the
    fonts found) by drawing one small figure, at a lower priority than the calibration it
    runs beside (its figures are wanted once the calibration is done). Ctrl-C is the
    parent's to answer (it stops the workers): a worker ignores it, and ends at a SIGTERM
    without a word (not by the handler of the command line it was forked from)."""
    with contextlib.suppress(Exception):
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
    with contextlib.suppress(Exception):
        os.nice(_NICE)
    with contextlib.suppress(Exception):  # the figures import it again and say why
        import io

        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        from . import figures  # noqa: F401

        fig = Figure(figsize=(1.0, 1.0))
        FigureCanvasAgg(fig)
        ax = fig.add_subplot()
        ax.plot([0.0, 1.0], [0.0, 1.0], label="x")
        ax.fill_between([0.0, 1.0], [0.0, 0.5], [0.5, 1.0])
        ax.set_xlabel("time (s)")
        ax.set_title("warm-up")
        ax.legend()
        fig.savefig(io.BytesIO(), format="png", dpi=20)
