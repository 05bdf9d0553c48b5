"""The detector's streaming pass: every block of samples reduced to a row of sums.

`_Blocks` collects, chunk by chunk, one row per block (a quarter of the still window) with
the count, mean, squared deviations, extremes, times, temperature and pose label of its
samples; the compiled kernel (`accelcal._kernels`) does the per-sample work, on several
threads for long chunks. Blocks moving too much for any window to be still are counted,
not stored; `_Rails` keeps the running extremes of all blocks for the saturation test.
"""

from __future__ import annotations

import itertools
import os
import threading
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from . import _kernels
from .recording import Recording

BLOCKS_PER_WINDOW = 4  # blocks in one still window

# the block table's columns: dtype and per-row shape. Variances, extremes (for the rail test
# only), durations and temperatures are plenty in float32; means and start times stay float64.
_BLOCK_COLUMNS: dict[str, tuple[Any, tuple[int, ...]]] = {
    "n": (np.int32, ()), "mean": (np.float64, (3,)), "m2": (np.float32, (3,)),
    "lo": (np.float32, (3,)), "hi": (np.float32, (3,)), "flat": (np.bool_, ()),
    "temp": (np.float32, ()), "pose": (np.int8, ()), "t0": (np.float64, ()),
    "t1": (np.float32, ()), "idx": (np.int64, ()),
}


_RESERVE_ROWS = 1 << 22
# one chunk's columns before the kept rows go to the table (as the kernel writes them)
_SCRATCH_COLUMNS: dict[str, tuple[Any, tuple[int, ...]]] = {
    "n": (np.int32, ()), "mean": (np.float64, (3,)), "m2": (np.float64, (3,)),
    "lo": (np.float64, (3,)), "hi": (np.float64, (3,)), "flat": (np.bool_, ()),
    "temp": (np.float64, ()), "pose": (np.int8, ()), "t0": (np.float64, ()),
    "t1": (np.float64, ()), "idx": (np.int64, ()), "b3": (np.bool_, (3,)),
}


@dataclass
class _Blocks:
    """Per-block sums collected chunk by chunk, in a table of preallocated columns.

    With the number of samples known in advance (`expect`), the columns are allocated once
    for every block the recording could keep: pages that no kept block reaches are never
    touched, so memory follows the kept blocks. Otherwise the columns double as they fill.
    """

    size: int
    cap: float | None = None  # no window with a block above this spread can be still
    expect: int | None = None  # blocks the recording will have, when known
    count: int = 0  # blocks seen, kept or not
    used: int = 0  # blocks kept (rows filled)
    rails: _Rails = field(default_factory=lambda: _Rails())
    first_non_finite: int | None = None  # sample number of the first NaN or inf
    table: dict[str, np.ndarray] = field(default_factory=dict)
    spare: dict[str, np.ndarray] = field(default_factory=dict)  # per-chunk scratch

    def _reserve(self, k: int) -> None:
        capacity = len(self.table["n"]) if self.table else 0
        if self.table and self.used + k <= capacity:
            return
        if not self.table and self.expect is not None and self.expect >= k:
            # at most 2^22 rows (~360 MB of address space, a fortnight at 100 Hz) up front,
            # for systems that count reserved memory in full (strict overcommit)
            grown = min(self.expect, max(k, _RESERVE_ROWS))
        else:
            grown = max(self.used + k, 2 * capacity, 1 << 12)
        for name, (dtype, shape) in _BLOCK_COLUMNS.items():
            col = np.empty((grown, *shape), dtype=dtype)
            if name in self.table:
                col[:self.used] = self.table[name][:self.used]
            self.table[name] = col

    def add(self, rec: Recording, offset: int, head: Recording | None = None) -> None:
        """Add the blocks of `rec` (all whole but perhaps the last), whose first sample is
        number `offset`; `head`, one whole block carried from the chunk before, goes first
        (so that a chunk needs no copy to complete it)."""
        first = 0 if head is None else 1
        nb = first + -(-len(rec) // self.size)
        cols = self._scratch(nb)
        if head is not None:
            self._columns(head, offset - self.size, cols, 0)
        self._columns(rec, offset, cols, first)
        m2, lo, hi = cols["m2"], cols["lo"], cols["hi"]
        np.all(np.equal(hi, lo, out=cols["b3"]), axis=1, out=cols["flat"])
        self.rails.update(hi, lo, np.greater(m2, 0.0, out=cols["b3"]))
        keep = self._keep(m2, cols["flat"], cols["b3"])
        np.add(np.arange(nb), self.count, out=cols["idx"])
        self.count += nb
        rows = np.flatnonzero(keep) if not keep.all() else None
        k = nb if rows is None else len(rows)
        self._reserve(k)
        for name in _BLOCK_COLUMNS:
            dest = self.table[name][self.used:self.used + k]
            if rows is None:
                dest[...] = cols[name]
            elif dest.dtype == cols[name].dtype:
                np.take(cols[name], rows, axis=0, out=dest)
            else:
                dest[...] = cols[name][rows]
        self.used += k

    def _scratch(self, nb: int) -> dict[str, np.ndarray]:
        """Per-chunk columns of at least `nb` rows, reused chunk after chunk: no fresh
        memory (and page faults) for every chunk."""
        if "n" not in self.spare or len(self.spare["n"]) < nb:
            self.spare = {name: np.empty((nb, *shape), dtype=dtype)
                          for name, (dtype, shape) in _SCRATCH_COLUMNS.items()}
        return {name: col[:nb] for name, col in self.spare.items()}

    def _columns(self, rec: Recording, offset: int, cols: dict[str, np.ndarray],
                 r0: int) -> None:
        """Per-block statistics of `rec` (samples `offset`...) into rows r0... of `cols`
        (all but `flat` and `idx`)."""
        acc = np.ascontiguousarray(rec.acc, dtype=np.float64)
        m, size, fs = acc.shape[0], self.size, rec.fs
        nb = -(-m // size)
        rows = slice(r0, r0 + nb)
        mean = cols["mean"][rows]
        _block_stats(acc, size, mean, cols["m2"][rows], cols["lo"][rows], cols["hi"][rows])
        if self.first_non_finite is None:
            nan = np.isnan(mean).any(axis=1)
            if nan.any():
                b = int(np.argmax(nan))
                bad = ~np.isfinite(acc[b * size:(b + 1) * size]).all(axis=1)
                self.first_non_finite = offset + b * size + int(np.argmax(bad))
        n = cols["n"][rows]
        n[:] = size
        n[-1] = m - (nb - 1) * size
        starts = np.arange(nb) * size
        if rec.time is None:
            np.divide(starts + offset, fs, out=cols["t0"][rows])
            np.divide(n - 1, fs, out=cols["t1"][rows])
        else:
            time = np.asarray(rec.time, dtype=np.float64)
            cols["t0"][rows] = time[starts]
            cols["t1"][rows] = time[starts + n - 1] - time[starts]
        self._block_mean(rec.temperature, nb, m, cols["temp"][rows])
        cols["pose"][rows] = self._block_pose(rec.pose, nb, m)

    def _keep(self, m2: np.ndarray, flat: np.ndarray, work: np.ndarray) -> np.ndarray:
        """Blocks that some window below `cap` could contain (all, without a cap).

        A window's variance is at least a block's squared deviations over the window's
        samples minus one, so a block above that bound on any axis rules out every window
        holding it; such blocks (motion) are counted, not stored (NaN compares False, so a
        block with non-finite samples stays). `work` is scratch of m2's shape.
        """
        if self.cap is None:
            return np.ones(len(m2), dtype=bool)
        bound = self.cap**2 * (BLOCKS_PER_WINDOW * self.size - 1)
        moving = np.any(np.greater(m2, bound, out=work), axis=1)
        return ~moving | flat

    def _block_mean(self, x, nb, m, out):
        """Mean of the finite values of each block into `out` (NaN where a block has none)."""
        if x is None:
            out[:] = np.nan
            return
        _kernels.block_mean(np.ascontiguousarray(x, dtype=np.float64), m, self.size, out)

    def _block_pose(self, p, nb, m):
        if p is None:
            return np.full(nb, -1, dtype=np.int8)
        idx = np.arange(nb) * self.size
        lo = np.minimum.reduceat(p, idx)
        hi = np.maximum.reduceat(p, idx)
        return np.where(lo == hi, lo, -1).astype(np.int8)

    def arrays(self) -> dict[str, np.ndarray]:
        """The block table (views of the filled rows)."""
        if not self.table:
            return {name: np.empty((0, *shape), dtype=dtype)
                    for name, (dtype, shape) in _BLOCK_COLUMNS.items()}
        return {name: col[:self.used] for name, col in self.table.items()}


@dataclass
class _Rails:
    """Running extremes of every axis over all blocks, kept or not (for the rail test):
    the level, how many blocks reach it, and whether a moving block is among them."""

    hi: np.ndarray = field(default_factory=lambda: np.full(3, -np.inf))
    lo: np.ndarray = field(default_factory=lambda: np.full(3, np.inf))
    n_hi: np.ndarray = field(default_factory=lambda: np.zeros(3, dtype=np.int64))
    n_lo: np.ndarray = field(default_factory=lambda: np.zeros(3, dtype=np.int64))
    moving_hi: np.ndarray = field(default_factory=lambda: np.zeros(3, dtype=bool))
    moving_lo: np.ndarray = field(default_factory=lambda: np.zeros(3, dtype=bool))

    def update(self, hi: np.ndarray, lo: np.ndarray, moving: np.ndarray) -> None:
        """Fold in a chunk's block extremes ((nb, 3), compared at the stored float32)."""
        hi = hi.astype(np.float32).astype(np.float64)
        lo = lo.astype(np.float32).astype(np.float64)
        for k in range(3):
            _fold(self.hi, self.n_hi, self.moving_hi, k, hi[:, k], moving[:, k], 1.0)
            _fold(self.lo, self.n_lo, self.moving_lo, k, lo[:, k], moving[:, k], -1.0)


def _fold(ext, count, mov, k, v, moving, sign) -> None:
    """Update the extreme ext[k] (max for sign +1, min for -1) with values v."""
    ok = np.isfinite(v)
    if not ok.any():
        return
    v, moving = v[ok] * sign, moving[ok]
    best = v.max()
    if best > ext[k] * sign:
        ext[k], count[k], mov[k] = best * sign, 0, False
    if best == ext[k] * sign:
        at = v == best
        count[k] += int(at.sum())
        mov[k] |= bool(np.any(moving[at]))


_PARALLEL_ROWS = 1 << 17  # chunks at least this long are split across threads
_pool: ThreadPoolExecutor | None = None  # the kernel's worker threads, made on first use
_pool_lock = threading.Lock()


def _forget_pool() -> None:
    """A forked child has the parent's pool object but none of its threads: start afresh."""
    global _pool, _pool_lock
    _pool, _pool_lock = None, threading.Lock()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_forget_pool)


def _threads() -> int:
    """Threads for the block kernel: the CPUs this process may use, at most 4."""
    try:
        n = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        n = os.cpu_count() or 1
    return max(1, min(n, 4))


def _block_stats(acc: np.ndarray, size: int, *out: np.ndarray) -> None:
    """The compiled per-block statistics of `acc` ((m, 3) C-contiguous float64) into `out`
    (mean, m2, lo, hi; (nb, 3) each), in block-aligned slices on several threads for long
    chunks (the kernel releases the GIL)."""
    global _pool
    m = acc.shape[0]
    nb = out[0].shape[0]
    parts = _threads() if m >= _PARALLEL_ROWS else 1
    if parts == 1:
        _kernels.block_stats(acc, m, size, *out)
        return
    with _pool_lock:
        if _pool is None:
            _pool = ThreadPoolExecutor(_threads(), thread_name_prefix="accelcal-blocks")
    edges = np.linspace(0, nb, parts + 1).astype(int)
    jobs = []
    for b0, b1 in itertools.pairwise(edges.tolist()):
        rows = acc[b0 * size:min(b1 * size, m)]
        jobs.append(_pool.submit(_kernels.block_stats, rows, len(rows), size,
                                 *(o[b0:b1] for o in out)))
    for job in jobs:
        job.result()
