"""One BLAS thread while a fit runs.

The fits factor tall, narrow matrices (thousands of rows, 4 to 20 columns): OpenBLAS and
MKL split such a factorisation over every core, and the threads' start-up and hand-offs
then cost far more than the arithmetic (a 1545 x 9 SVD takes 0.3 ms on one thread and
50-100 ms on two busy cores; a fit of small.gt3x runs 30 of them). `one_thread` limits the
BLAS libraries numpy and scipy loaded to one thread for the duration (threadpoolctl, as
scikit-learn does); nested uses cost nothing, and results are bit-identical (the same
kernels run, on one thread).

>>> with one_thread():
...     with one_thread():
...         pass
"""

from __future__ import annotations

import functools
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any, TypeVar

__all__ = ["one_thread", "single_threaded"]

_local = threading.local()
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
    """BLAS limited to one thread inside the block (re-entrant; the outermost block
    restores the previous limits)."""
    depth = getattr(_local, "depth", 0)
    if depth:
        _local.depth = depth + 1
        try:
            yield
        finally:
            _local.depth -= 1
        return
    _local.depth = 1
    try:
        with _get_controller().limit(limits=1, user_api="blas"):
            yield
    finally:
        _local.depth = 0


def single_threaded(func: F) -> F:
    """`func` run inside `one_thread`."""

    @functools.wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        with one_thread():
            return func(*args, **kwargs)

    return wrapper  # type: ignore[return-value]
