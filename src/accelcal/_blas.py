"""One BLAS thread while a fit runs.

The fits factor tall, narrow matrices (thousands of rows, 4 to 20 columns): OpenBLAS and
MKL split such a factorisation over every core, and the threads' start-up and hand-offs
then cost far more than the arithmetic (a 1545 x 9 SVD takes 0.3 ms on one thread and
50-100 ms on two busy cores; a fit of small.gt3x runs 30 of them). `one_thread` limits the
BLAS libraries numpy and scipy loaded to one thread for the duration of a fit in the main
thread (threadpoolctl, as scikit-learn does); nested uses cost nothing, fits in other
threads leave the process's setting alone, and results are bit-identical (the same kernels
run, on one thread).

>>> from threadpoolctl import threadpool_info
>>> before = [p["num_threads"] for p in threadpool_info() if p["user_api"] == "blas"]
>>> with one_thread():
...     with one_thread():
...         inside = [p["num_threads"] for p in threadpool_info() if p["user_api"] == "blas"]
>>> set(inside) <= {1}, [p["num_threads"] for p in threadpool_info()
...                      if p["user_api"] == "blas"] == before
(True, True)
"""

from __future__ import annotations

import functools
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any, TypeVar

__all__ = ["one_thread", "single_threaded"]

_depth = 0  # fits running in the main thread, nested
_limit: Any = None  # the outermost one's threadpoolctl limit, undone when it ends
_controller: Any = None
F = TypeVar("F", bound=Callable[..., Any])


def _get_controller() -> Any:
    global _controller
    if _controller is None:
        from threadpoolctl import ThreadpoolController

        _controller = ThreadpoolController()
    return _controller


@contextmanager
def one_thread() -> Iterator[None]:
    """BLAS limited to one thread inside the block, when it runs in the main thread
    (re-entrant: the outermost block restores what was there before). Elsewhere it does
    nothing: BLAS's thread count is shared by the whole process (and, in recent OpenBLAS,
    partly per thread), so a fit in one of several threads must not change it under the
    others."""
    global _depth, _limit
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    if _depth == 0:
        _limit = _get_controller().limit(limits=1, user_api="blas")
    _depth += 1
    try:
        yield
    finally:
        _depth -= 1
        if _depth == 0:
            _limit.restore_original_limits()
            _limit = None


def single_threaded(func: F) -> F:
    """`func` run inside `one_thread`."""

    @functools.wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        with one_thread():
            return func(*args, **kwargs)

    return wrapper  # type: ignore[return-value]
