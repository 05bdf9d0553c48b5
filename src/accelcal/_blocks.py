"""The detector's streaming pass: every block of samples reduced to a row of sums.

`_Blocks` collects, chunk by chunk, one row per block (a quarter of the still window) with
the count, mean, squared deviations, extremes, times, temperature and pose label of its
samples; the compiled kernel (`accelcal._kernels`) does the per-sample work, on several
threads for long chunks. Blocks moving too much for any window to be still are counted,
not stored; `_Rails` keeps the running extremes of all blocks for the saturation test.
"""

from __future__ import annotations

import functools
import itertools
import math
import os
import threading
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ._errors import InputError
from ._kernel_path import kernels as _kernels
from ._units import MAX_RAW
from .recording import Recording

BLOCKS_PER_WINDOW = 4  # blocks in one still window

# the block table's columns: dtype and per-row shape. Variances, extremes (for the rail test
# only), durations and temperatures are plenty in float32; means and start times stay float64.
_BLOCK_COLUMNS: dict[str, tuple[Any, tuple[int, ...]]] = {
    "n": (np.int32, ()), "mean": (np.float64, (3,)), "m2": (np.float32, (3,)),
    "lo": (np.float32, (3,)), "hi": (np.float32, (3,)), "flat": (np.bool_, ()),
    "temp": (np.float32, ()), "pose": (np.int8, ()), "t0": (np.float64, ()),
    "t1": (np.float32, ()), "idx": (np.int64, ()),
    # the largest of the three squared deviations (float64, as the motion test reads them):
    # a later, lower cap can drop blocks from the table exactly as a new pass would
    "spread": (np.float64, ()),
}


_RESERVE_ROWS = 1 << 22
# one chunk's statistics as the kernel writes them, before the kept rows go to the table
_SCRATCH_COLUMNS: dict[str, tuple[Any, tuple[int, ...]]] = {
    "mean": (np.float64, (3,)), "m2": (np.float64, (3,)), "lo": (np.float64, (3,)),
    "hi": (np.float64, (3,)), "rows": (np.int64, ()),
}


def motion_bound(cap: float | None, size: int) -> float:
    """The squared deviations (per axis) above which a block of `size` samples moves too
    much for any window of `cap` spread to be still: no window holding it can be."""
    return math.inf if cap is None else float(cap**2 * (BLOCKS_PER_WINDOW * size - 1))


def kept_under(table: dict[str, np.ndarray], cap: float | None, size: int) -> np.ndarray:
    """The rows of a block table that a pass with `cap` would have kept (the motion test of
    `accelcal._kernels.block_keep`: flat blocks stay, NaN compares false)."""
    return ~(table["spread"] > motion_bound(cap, size)) | table["flat"]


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
    out_of_range: tuple[int, float] | None = None  # first block beyond `MAX_RAW`: (sample
    #                                                number of its start, its extreme)
    table: dict[str, np.ndarray] = field(default_factory=dict)
    spare: dict[str, np.ndarray] = field(default_factory=dict)  # per-chunk scratch
    overview: Any = None  # an `accelcal._overview.Overview` of every block, when kept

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
        parts = [rec] if head is None else [head, rec]
        first = 0 if head is None else 1
        nb = first + -(-len(rec) // self.size)
        cols = self._scratch(nb)
        stats = (cols["mean"], cols["m2"], cols["lo"], cols["hi"])
        r0 = 0
        for part in parts:
            acc = _samples(part.acc)
            r1 = r0 + -(-len(acc) // self.size)
            block_stats(acc, self.size, *(c[r0:r1] for c in stats))
            r0 = r1
        base = offset - first * self.size  # sample number of block 0
        m = first * self.size + len(rec)  # samples in the blocks
        k, bad, rows, n, kept = self._keep(stats, cols["rows"], nb, base, m)
        if bad >= 0 and self.first_non_finite is None:
            acc = parts[0].acc if bad < first else rec.acc
            b0 = bad * self.size if bad < first else (bad - first) * self.size
            ok = np.isfinite(acc[b0:b0 + self.size]).all(axis=1)
            self.first_non_finite = base + bad * self.size + int(np.argmin(ok))
        t = self.table
        self._times(parts, first, rows, n, base, rec.fs, t["t0"][kept], t["t1"][kept])
        temp = self._block_values(parts, "temperature", nb)
        t["temp"][kept] = temp if np.isscalar(temp) else temp[rows]
        pose = self._block_values(parts, "pose", nb)
        t["pose"][kept] = pose if np.isscalar(pose) else pose[rows]
        if self.overview is not None:
            starts = (np.concatenate([np.asarray(q.time[::self.size], dtype=np.float64)
                                      for q in parts]) if parts[-1].time is not None
                      else (base + np.arange(nb) * self.size) / rec.fs)
            self.overview.add(stats[0], stats[2], stats[3], starts,
                              None if np.isscalar(temp) else temp, m)
        self.count += nb
        self.used += k

    def add_sums(self, sums: Any) -> None:
        """Add blocks whose sums a compiled decoder made from a device file's own bytes
        (`accelcal.io.cwa.BlockSums`: statistics, times and temperatures per block, the
        first being block ``sums.first`` of the recording): the table, rails and checks
        `add` would make of the same samples, to the bit. Their samples are finite."""
        nb, base = sums.nb, sums.first * self.size
        if nb == 0:
            return
        stats = (sums.mean, sums.m2, sums.lo, sums.hi)
        rows_out = self._scratch(nb)["rows"]
        k, bad, rows, _n, kept = self._keep(stats, rows_out, nb, base, sums.m)
        if bad >= 0:  # a decoder's samples are finite: a damaged decoder, not a recording
            raise RuntimeError(f"non-finite block sums from the decoder at block {bad}")
        t = self.table
        if sums.t0 is None:  # no times: sample numbers over the rate, as `_times` has them
            np.divide(rows * self.size + base, sums.fs, out=t["t0"][kept])
            np.divide(_n - 1, sums.fs, out=t["t1"][kept])
        else:
            t0 = sums.t0[rows]
            t["t0"][kept] = t0
            t["t1"][kept] = sums.tl[rows] - t0
        t["temp"][kept] = np.nan if sums.temp is None else sums.temp[rows]
        t["pose"][kept] = -1
        if self.overview is not None:
            starts = ((base + np.arange(nb) * self.size) / sums.fs if sums.t0 is None
                      else sums.t0[:nb])
            self.overview.add(sums.mean[:nb], sums.lo[:nb], sums.hi[:nb], starts,
                              None if sums.temp is None else sums.temp[:nb], sums.m)
        self.count += nb
        self.used += k

    def _keep(self, stats: tuple[np.ndarray, ...], rows_out: np.ndarray, nb: int, base: int,
              m: int) -> tuple[int, int, np.ndarray, np.ndarray, slice]:
        """The range check, the flat, motion and rail tests of `nb` blocks' statistics
        (block 0 starting at sample `base`, `m` samples in all); the kept blocks' statistics
        go straight to the table, with their spread, count and place. Returns how many were
        kept, the first non-finite block (-1: none), their rows, counts and table rows."""
        if self.out_of_range is None:
            self._check_range(stats[2], stats[3], base)
        self._reserve(nb)
        t, u = self.table, slice(self.used, self.used + nb)
        k, bad = _kernels.block_keep(*stats, nb, motion_bound(self.cap, self.size),
                                     self.rails.level, self.rails.count, self.rails.m2,
                                     t["mean"][u], t["m2"][u], t["lo"][u], t["hi"][u],
                                     t["flat"][u], rows_out)
        rows = rows_out[:k]
        spread, m2 = t["spread"][self.used:self.used + k], stats[1]  # one column at a time:
        np.fmax(m2[rows, 0], m2[rows, 1], out=spread)  # a tenth of a row-wise reduce's time
        np.fmax(spread, m2[rows, 2], out=spread)
        kept = slice(self.used, self.used + k)
        n = t["n"][kept]
        n[:] = self.size
        if k and rows[-1] == nb - 1:
            n[-1] = m - (nb - 1) * self.size
        np.add(rows, self.count, out=t["idx"][kept])
        return k, bad, rows, n, kept

    def _check_range(self, lo: np.ndarray, hi: np.ndarray, base: int) -> None:
        """Note the first block whose extremes lie beyond any sensor's range (`MAX_RAW`;
        NaN blocks are `first_non_finite`'s): from the per-block extremes, no pass over
        the samples."""
        if not (np.fmax.reduce(hi, axis=None) > MAX_RAW
                or np.fmin.reduce(lo, axis=None) < -MAX_RAW):
            return
        big = np.flatnonzero(np.any((hi > MAX_RAW) | (lo < -MAX_RAW), axis=1))[0]
        values = np.concatenate([hi[big][hi[big] > MAX_RAW], lo[big][lo[big] < -MAX_RAW]])
        self.out_of_range = (base + int(big) * self.size, float(values[0]))

    def _scratch(self, nb: int) -> dict[str, np.ndarray]:
        """Per-chunk columns of at least `nb` rows, reused chunk after chunk: no fresh
        memory (and page faults) for every chunk."""
        if "mean" not in self.spare or len(self.spare["mean"]) < nb:
            self.spare = {name: np.empty((nb, *shape), dtype=dtype)
                          for name, (dtype, shape) in _SCRATCH_COLUMNS.items()}
        return {name: col[:nb] for name, col in self.spare.items()}

    def _times(self, parts, first, rows, n, base, fs, t0, t1) -> None:
        """Time of the first sample of each kept block, and of its last after that."""
        if parts[-1].time is None:
            np.divide(rows * self.size + base, fs, out=t0)
            np.divide(n - 1, fs, out=t1)
            return
        starts = rows * self.size
        time = np.asarray(parts[-1].time, dtype=np.float64)
        if first:  # block 0 is the carried head, the rest start a block later in `time`
            starts -= self.size
            if len(rows) and rows[0] == 0:
                head = np.asarray(parts[0].time, dtype=np.float64)
                t0[0], t1[0] = head[0], head[n[0] - 1] - head[0]
                starts, n, t0, t1 = starts[1:], n[1:], t0[1:], t1[1:]
        t0[:] = time[starts]
        t1[:] = time[starts + n - 1] - t0

    def _block_values(self, parts, name, nb) -> Any:
        """Per-block temperature (mean of the finite values, NaN for none) or pose label
        (-1 where the block holds several) of all `nb` blocks (a scalar when there is
        none)."""
        if getattr(parts[-1], name) is None:
            return np.nan if name == "temperature" else -1
        out = np.empty(nb) if name == "temperature" else np.empty(nb, dtype=np.int8)
        r = 0
        for part in parts:  # the carried head is whole blocks of its own
            x = getattr(part, name)
            k = -(-len(x) // self.size)
            if name == "temperature":
                x = np.ascontiguousarray(x, dtype=np.float64)
                _kernels.block_mean(x, len(x), self.size, out[r:r + k])
            else:
                idx = np.arange(k) * self.size
                lo, hi = np.minimum.reduceat(x, idx), np.maximum.reduceat(x, idx)
                out[r:r + k] = np.where(lo == hi, lo, -1)
            r += k
        return out

    def arrays(self) -> dict[str, np.ndarray]:
        """The block table (views of the filled rows)."""
        if not self.table:
            return {name: np.empty((0, *shape), dtype=dtype)
                    for name, (dtype, shape) in _BLOCK_COLUMNS.items()}
        return {name: col[:self.used] for name, col in self.table.items()}


@dataclass
class _Rails:
    """Running extremes of every axis over all blocks, kept or not (for the rail test):
    the level, how many blocks reach it, and the largest squared deviations on that axis
    among them; the highest x, y, z first, then the lowest (folded in by the kernel, the
    levels at float32)."""

    level: np.ndarray = field(default_factory=lambda: np.repeat([-np.inf, np.inf], 3))
    count: np.ndarray = field(default_factory=lambda: np.zeros(6, dtype=np.int64))
    m2: np.ndarray = field(default_factory=lambda: np.zeros(6))

    @property
    def hi(self) -> np.ndarray:
        return self.level[:3]

    @property
    def lo(self) -> np.ndarray:
        return self.level[3:]

    @property
    def n_hi(self) -> np.ndarray:
        return self.count[:3]

    @property
    def n_lo(self) -> np.ndarray:
        return self.count[3:]

    @property
    def m2_hi(self) -> np.ndarray:
        return self.m2[:3]

    @property
    def m2_lo(self) -> np.ndarray:
        return self.m2[3:]


_PARALLEL_ROWS = 1 << 17  # chunks at least this long are split across threads
_PARALLEL_PARTS = 1 << 12  # and tables of at least this many rows
_pool: ThreadPoolExecutor | None = None  # the kernel's worker threads, made on first use
_pool_lock = threading.Lock()


def _forget_pool() -> None:
    """A forked child has the parent's pool object but none of its threads (and perhaps
    other CPUs): start afresh."""
    global _pool, _pool_lock
    _pool, _pool_lock = None, threading.Lock()
    usable_cpus.cache_clear()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_forget_pool)


THREADS_ENV = "ACCELCAL_THREADS"  # the kernel threads per process, when set


def threads() -> int:
    """Threads for the kernels: `ACCELCAL_THREADS` when set (a positive integer), else
    the CPUs this process may use, at most 4."""
    text = os.environ.get(THREADS_ENV, "").strip()
    if text:
        if not (text.isascii() and text.isdigit() and 1 <= int(text) <= _MAX_THREADS):
            raise InputError(f"{THREADS_ENV}={text!r}: give a whole number of threads from 1 "
                             f"to {_MAX_THREADS}")
        return int(text)
    return min(usable_cpus(), 4)


_MAX_THREADS = 256


@functools.cache
def usable_cpus() -> int:
    """The CPUs this process may use: its affinity, and its cgroup's CPU quota (in a
    container). Found once per process: the kernels ask for every chunk."""
    try:
        n = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        n = os.cpu_count() or 1
    quota = _cpu_quota()
    if quota is not None:
        n = min(n, int(quota))
    return max(1, n)


def _cpu_quota(root: Path = Path("/sys/fs/cgroup")) -> float | None:
    """CPUs' worth of time this process's cgroup may use (cgroup v2 `cpu.max`, or v1's CFS
    quota over its period); None where there is no limit or no cgroup file to say."""
    try:
        if (root / "cpu.max").exists():
            quota, period = (root / "cpu.max").read_text().split()
        else:
            quota = (root / "cpu" / "cpu.cfs_quota_us").read_text().strip()
            period = (root / "cpu" / "cpu.cfs_period_us").read_text().strip()
        if quota in ("max", "-1"):
            return None
        return int(quota) / int(period)
    except (OSError, ValueError):
        return None


# the sample types the block kernel reads in place (device files decode to int16 or float32)
SAMPLE_TYPES = tuple(np.dtype(t) for t in (np.float64, np.float32, np.int16, np.int32))


def _samples(acc: np.ndarray) -> np.ndarray:
    """`acc` as the block kernel reads it: (n, 3) float64, float32, int16 or int32 in any
    strides, native byte order and aligned, as it is when it can be (a Fortran-ordered array
    from a data frame, a reader's float32 or int16 samples are not copied), else converted
    to float64."""
    ok = acc.dtype in SAMPLE_TYPES and acc.dtype.isnative and acc.flags.aligned \
        and acc.ndim == 2 and all(st % acc.itemsize == 0 for st in acc.strides)
    return acc if ok else np.ascontiguousarray(acc, dtype=np.float64)


def as_samples(data: Any) -> np.ndarray:
    """An array of samples given by the user (any array-like) as the detector keeps it: its
    own type where the block kernel reads that in place (`SAMPLE_TYPES`), else float64."""
    acc = np.asarray(data)
    return acc if acc.dtype in SAMPLE_TYPES else np.asarray(acc, dtype=np.float64)


def block_stats(acc: np.ndarray, size: int, *out: np.ndarray) -> None:
    """The compiled per-block statistics of `acc` ((m, 3), see `_samples`) into `out`
    (mean, m2, lo, hi; (nb, 3) each), in block-aligned slices on several threads for long
    chunks (the kernel releases the GIL)."""
    m = acc.shape[0]

    def part(b0: int, b1: int) -> None:
        rows = acc[b0 * size:min(b1 * size, m)]
        _kernels.block_stats(rows, len(rows), size, *(o[b0:b1] for o in out))

    in_parts(out[0].shape[0], part, m >= _PARALLEL_ROWS)


def block_extremes(acc: Any, size: int) -> tuple[np.ndarray, np.ndarray]:
    """The minimum and maximum per axis of each block of `size` rows of `acc` ((m, 3); the
    last block may be shorter), (nb, 3) float64 each, as numpy's ``min`` and ``max`` of the
    samples give them: by the compiled block kernel, on the kernel threads for long arrays,
    and by numpy for a block that holds a value that is not finite (the kernel marks the
    whole block; numpy's NaN and infinities are kept)."""
    acc = _samples(np.asarray(acc))
    nb = -(-acc.shape[0] // size)
    out = [np.empty((nb, 3)) for _ in range(4)]
    if nb:
        block_stats(acc, size, *out)
    lo, hi = out[2], out[3]
    for b in np.flatnonzero(~(np.isfinite(lo).all(axis=1) & np.isfinite(hi).all(axis=1))):
        rows = np.asarray(acc[b * size:(b + 1) * size], dtype=np.float64)
        lo[b], hi[b] = rows.min(axis=0), rows.max(axis=0)
    return lo, hi


def in_parts(n: int, job, parallel: bool | None = None) -> None:
    """Run `job(a, z)` over [0, n) in one slice per kernel thread or in one piece: in
    slices when `parallel`, by default when n is at least `_PARALLEL_PARTS`. The jobs call
    kernels that release the GIL."""
    global _pool
    if parallel is None:
        parallel = n >= _PARALLEL_PARTS
    parts = min(threads(), n) if parallel else 1
    if parts <= 1:
        job(0, n)
        return
    with _pool_lock:
        if _pool is None:
            _pool = ThreadPoolExecutor(threads(), thread_name_prefix="accelcal-blocks")
    edges = np.linspace(0, n, parts + 1).astype(int).tolist()
    for done in [_pool.submit(job, a, z) for a, z in itertools.pairwise(edges)]:
        done.result()
