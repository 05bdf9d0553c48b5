"""One BLAS thread while a fit runs in the main thread, the process's own setting back after
it; fits in other threads (a Dask worker's, a user's pool) leave the setting alone."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from accelcal._blas import one_thread

threadpoolctl = pytest.importorskip("threadpoolctl")


def _blas_threads() -> list[int]:
    return [p["num_threads"] for p in threadpoolctl.threadpool_info()
            if p["user_api"] == "blas"]


def test_fits_in_other_threads_leave_the_setting_alone():
    np.linalg.svd(np.ones((4, 3)))  # BLAS loaded
    before = _blas_threads()
    if not before or max(before) == 1:
        pytest.skip("BLAS runs one thread here already: nothing to restore")
    a_in, b_in, a_out = threading.Event(), threading.Event(), threading.Event()
    seen = {}

    def first():
        with one_thread():
            a_in.set()
            b_in.wait(5)
            seen["a"] = _blas_threads()
        a_out.set()

    def second():
        a_in.wait(5)
        with one_thread():
            b_in.set()
            a_out.wait(5)
            seen["b"] = _blas_threads()

    threads = [threading.Thread(target=first), threading.Thread(target=second)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(10)
    assert seen["a"] == before and seen["b"] == before  # other threads: left alone
    assert _blas_threads() == before


def test_nested_blocks_restore_once():
    np.linalg.svd(np.ones((4, 3)))  # BLAS loaded
    before = _blas_threads()
    with one_thread():
        with one_thread():
            pass
        inside = _blas_threads()
    assert set(inside) <= {1} and _blas_threads() == before
