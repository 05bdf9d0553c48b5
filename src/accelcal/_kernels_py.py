"""The still detector's kernels in numpy: the twin of the compiled `accelcal._kernels`.

Each function has the signature, the checks and the results of its C namesake in
``_kernels.c``, bit for bit: the same operations on the same float64 values in the same
order (every sum runs sample after sample, as the C loops do; never numpy's pairwise
reduction), vectorised across blocks, windows or ranges instead of looping over them. The
buffers are read and written as the C reads them: the first items of each, in its bytes.
`accelcal._kernel_path` picks this module where the extension is not built (no compiler)
or when ``ACCELCAL_KERNELS=numpy``; ``tests/test_kernels_py.py`` holds the two to each
other.
"""

from __future__ import annotations

import operator
import sys
from typing import Any

import numpy as np

__all__ = ["block_keep", "block_mean", "block_stats", "range_median", "run_sums", "window_std"]

_MAX = sys.maxsize  # PY_SSIZE_T_MAX
_SAMPLE_TYPES = tuple(np.dtype(t) for t in (np.float64, np.float32, np.int16, np.int32))


def _items(buf: Any, dtype: Any, count: int, name: str, *, write: bool = False) -> np.ndarray:
    """The first `count` items of `dtype` in the bytes of `buf` (a C-contiguous buffer), as
    a view: the kernels' outputs are written through it."""
    raw = np.frombuffer(buf, dtype=np.uint8)
    if write and not raw.flags.writeable:
        raise TypeError(f"{name} must be a read-write bytes-like object")
    size = np.dtype(dtype).itemsize
    if count < 0 or count > raw.size // size:
        raise ValueError(f"{name} holds {raw.size} bytes, {count} items of {size} are needed")
    return raw[:count * size].view(dtype)


def _ranges(lo: Any, hi: Any, k: int, nb: int) -> tuple[np.ndarray, np.ndarray]:
    """The k ranges [lo, hi) of blocks (int64 buffers), each refused unless inside [0, nb)
    and not empty."""
    lo, hi = _items(lo, np.int64, k, "lo"), _items(hi, np.int64, k, "hi")
    bad = np.flatnonzero((lo < 0) | (hi <= lo) | (hi > nb))
    if len(bad):
        r = int(bad[0])
        raise ValueError(f"range {r} is [{lo[r]}, {hi[r]}), outside [0, {nb}) or empty")
    return lo, hi


def _samples(acc: Any, m: int) -> np.ndarray:
    """The first m rows of `acc`, refused as the C kernel refuses them."""
    a = np.asarray(acc)
    item = a.dtype.itemsize
    if a.dtype not in _SAMPLE_TYPES or not a.dtype.isnative or a.ndim != 2 \
            or a.shape[1] != 3 or a.shape[0] < m or any(s % item for s in a.strides) \
            or a.ctypes.data % item:
        raise ValueError(f"acc must be an aligned (>= {m}, 3) float64, float32, int16 or "
                         "int32 array in native byte order")
    return a[:m]


def block_stats(acc: Any, m: int, size: int, mean: Any, m2: Any, lo: Any, hi: Any) -> None:
    """Per-block mean, squared deviations (about the block's first sample, summed in
    order), minimum and maximum of m rows of 3 samples, into the (nb, 3) float64 outputs;
    NaN for all four on an axis with a non-finite sample in the block."""
    m, size = operator.index(m), operator.index(size)
    if m < 0 or size < 1 or m > _MAX // 3 - size:
        raise ValueError("need 0 <= m (not huge) and size >= 1")
    a = _samples(acc, m)
    nb = -(-m // size)
    out = [_items(o, np.float64, 3 * nb, name, write=True).reshape(nb, 3)
           for o, name in ((mean, "mean"), (m2, "m2"), (lo, "lo"), (hi, "hi"))]
    full = m // size
    if full:
        _block_loop(a[:full * size], size, [o[:full] for o in out])
    if full < nb:  # the last block, shorter
        _block_loop(a[full * size:], m - full * size, [o[full:] for o in out])


def _block_loop(a: np.ndarray, size: int, out: list[np.ndarray]) -> None:
    """`block_stats` of blocks of exactly `size` rows: sample i of every block at once."""
    ref = a[::size].astype(np.float64)
    s1, s2 = np.zeros_like(ref), np.zeros_like(ref)
    mn, mx = ref.copy(), ref.copy()
    with np.errstate(invalid="ignore", over="ignore"):
        for i in range(size):
            x = a[i::size].astype(np.float64)
            d = x - ref
            s1 += d
            s2 += d * d
            np.copyto(mn, x, where=x < mn)  # a NaN never compares: the extremes skip it
            np.copyto(mx, x, where=x > mx)
        k = float(size)
        ok = np.isfinite(s1) & np.isfinite(mn) & np.isfinite(mx)
        var = s2 - s1 * s1 / k
        stats = (ref + s1 / k, np.where(var > 0.0, var, 0.0), mn, mx)
    for o, s in zip(out, stats, strict=True):
        o[...] = np.where(ok, s, np.nan)


def block_keep(mean: Any, m2: Any, lo: Any, hi: Any, nb: int, bound: float,
               rail_level: Any, rail_count: Any, rail_m2: Any, t_mean: Any, t_m2: Any,
               t_lo: Any, t_hi: Any, t_flat: Any, rows: Any) -> tuple[int, int]:
    """Flat, motion and rail tests of a chunk's nb blocks; the kept blocks' statistics
    written to the t_* rows and their numbers to `rows`; the rails updated in place.
    Returns (kept, first block with a non-finite mean or -1)."""
    nb, bound = operator.index(nb), float(bound)
    if nb < 0 or nb > _MAX // 3:
        raise ValueError("need 0 <= nb (not huge)")
    f64, f32 = np.float64, np.float32
    mean, m2, lo, hi = (_items(b, f64, 3 * nb, name).reshape(nb, 3) for b, name in
                        ((mean, "mean"), (m2, "m2"), (lo, "lo"), (hi, "hi")))
    level = _items(rail_level, f64, 6, "rail_level", write=True)
    count = _items(rail_count, np.int64, 6, "rail_count", write=True)
    top = _items(rail_m2, f64, 6, "rail_m2", write=True)
    tm = _items(t_mean, f64, 3 * nb, "t_mean", write=True).reshape(nb, 3)
    t2, tl, th = (_items(b, f32, 3 * nb, name, write=True).reshape(nb, 3) for b, name in
                  ((t_m2, "t_m2"), (t_lo, "t_lo"), (t_hi, "t_hi")))
    tf = _items(t_flat, np.uint8, nb, "t_flat", write=True)
    tr = _items(rows, np.int64, nb, "rows", write=True)
    with np.errstate(over="ignore"):  # beyond float32: inf, as the C cast gives
        lo32, hi32 = lo.astype(f32), hi.astype(f32)
        for j in range(3):
            _fold_rail(hi32[:, j].astype(f64), m2[:, j], level, count, top, j, 1.0)
            _fold_rail(lo32[:, j].astype(f64), m2[:, j], level, count, top, 3 + j, -1.0)
        flat = np.all(hi == lo, axis=1)
        keep = np.flatnonzero(~np.any(m2 > bound, axis=1) | flat)
        k = len(keep)
        tm[:k], t2[:k], tl[:k], th[:k] = mean[keep], m2[keep], lo32[keep], hi32[keep]
    tf[:k], tr[:k] = flat[keep], keep
    bad = np.flatnonzero(~np.isfinite(mean).all(axis=1))
    return k, int(bad[0]) if len(bad) else -1


def _fold_rail(v: np.ndarray, q: np.ndarray, level: np.ndarray, count: np.ndarray,
               top: np.ndarray, r: int, sign: float) -> None:
    """Rail r folded over the blocks' extremes v in order (the highest for sign 1, the
    lowest for -1; non-finite ones skipped): a new level resets its count and squared
    deviations, the blocks at the level add theirs (q)."""
    ok = np.isfinite(v)
    if not ok.any():
        return
    v, q = v[ok], q[ok]
    best = v.max() if sign > 0 else v.min()
    if best * sign > level[r] * sign:  # the level rises at its first block, in order
        level[r], count[r], top[r] = v[np.argmax(v == best)], 0, 0.0
    at = q[v == level[r]]
    count[r] += len(at)
    top[r] = _running_max(top[r], at)


def _running_max(start: float, q: np.ndarray) -> float:
    """``r = q_i if q_i > r else r`` over q in order from `start`: the first of the largest
    values above `start` (NaN never is), else `start`."""
    q = q[q > start]
    return start if not len(q) else q[np.argmax(q == q.max())]


def run_sums(n: Any, mean: Any, m2: Any, temp: Any, lo: Any, hi: Any, k: int, cn: Any,
             c1: Any, c2: Any, ct: Any, ctn: Any) -> bool:
    """Cumulative sums (np.cumsum's order, row 0 zero) over the blocks of k ranges laid end
    to end, each about its first block's mean: counts, the counts times the mean's
    departure, the squared deviations, and the finite temperatures times the counts and
    their counts. Returns whether any temperature is finite."""
    k = operator.index(k)
    nb = np.frombuffer(n, dtype=np.uint8).size // 4
    if k < 0:
        raise ValueError("need k >= 0")
    n = _items(n, np.int32, nb, "n")
    mean = _items(mean, np.float64, 3 * nb, "mean").reshape(nb, 3)
    m2 = _items(m2, np.float32, 3 * nb, "m2").reshape(nb, 3)
    temp = _items(temp, np.float32, nb, "temp")
    lo, hi = _ranges(lo, hi, k, nb)
    lens = hi - lo
    rows = int(lens.sum())
    if rows > _MAX // 3 - 1:
        raise ValueError("the ranges hold too many rows")
    cn, ct, ctn = (_items(b, np.float64, rows + 1, name, write=True)
                   for b, name in ((cn, "cn"), (ct, "ct"), (ctn, "ctn")))
    c1, c2 = (_items(b, np.float64, 3 * (rows + 1), name, write=True).reshape(rows + 1, 3)
              for b, name in ((c1, "c1"), (c2, "c2")))
    sel = np.repeat(lo - (np.cumsum(lens) - lens), lens) + np.arange(rows)
    w = n[sel].astype(np.float64)
    with np.errstate(over="ignore", invalid="ignore"):
        c = mean[sel] - mean[np.repeat(lo, lens)]
    t = temp[sel].astype(np.float64)
    ok = np.isfinite(t)
    with np.errstate(over="ignore", invalid="ignore"):
        _cumsum(w, cn)
        _cumsum(c * w[:, None], c1)
        _cumsum(m2[sel].astype(np.float64) + c * c * w[:, None], c2)
        _cumsum(np.where(ok, t, 0.0) * w, ct)
        _cumsum(np.where(ok, w, 0.0), ctn)
    return bool(ok.any())


def _cumsum(x: np.ndarray, out: np.ndarray) -> None:
    """0, then the running sums of x, into out: the C's ``s = 0.0; s += x_i``."""
    out[0] = 0.0
    np.cumsum(np.concatenate([out[:1], x]), axis=0, out=out)


def range_median(m2: Any, n: Any, lo: Any, hi: Any, k: int, out: Any) -> None:
    """Per axis, the median (np.median's: the middle value or the mean of the two) of
    m2 / max(n - 1, 1) over each of k block ranges [lo, hi), into out (k x 3); NaN where
    a range holds a NaN."""
    k = operator.index(k)
    nb = np.frombuffer(n, dtype=np.uint8).size // 4
    if k < 0 or k > _MAX // 3:
        raise ValueError("need 0 <= k (not huge)")
    m2 = _items(m2, np.float32, 3 * nb, "m2").reshape(nb, 3)
    lo_, hi_ = _items(lo, np.int64, k, "lo"), _items(hi, np.int64, k, "hi")
    res = _items(out, np.float64, 3 * k, "out", write=True).reshape(k, 3)
    lo, hi = _ranges(lo_, hi_, k, nb)
    n = _items(n, np.int32, nb, "n").astype(np.int64)
    lens = hi - lo
    starts = np.cumsum(lens) - lens
    sel = np.repeat(lo - starts, lens) + np.arange(int(lens.sum()))
    seg = np.repeat(np.arange(k), lens)
    dof = np.where(n - 1 > 1, n - 1, 1).astype(np.float64)[sel]
    mid = starts + lens // 2
    even = lens % 2 == 0
    for j in range(3):
        x = m2[sel, j].astype(np.float64) / dof
        s = x[np.lexsort((x, seg))]  # sorted within each range, NaN last
        med = s[mid]
        with np.errstate(invalid="ignore"):  # inf - inf
            med[even] = (s[mid[even] - 1] + med[even]) / 2.0
        res[:, j] = np.where(np.logical_or.reduceat(np.isnan(x), starts), np.nan, med)


def block_mean(x: Any, m: int, size: int, out: Any) -> None:
    """Mean of the finite values of each block of x (float64, m), summed in order; NaN
    where a block has none."""
    m, size = operator.index(m), operator.index(size)
    if m < 0 or size < 1 or m > _MAX - size:
        raise ValueError("need 0 <= m (not huge) and size >= 1")
    nb = -(-m // size)
    x, res = _items(x, np.float64, m, "x"), _items(out, np.float64, nb, "out", write=True)
    ok = np.isfinite(x)
    v = np.where(ok, x, 0.0)  # + 0.0 leaves a sum as it is (it starts at +0.0)
    total, count = np.zeros(nb), np.zeros(nb, dtype=np.int64)
    with np.errstate(over="ignore", invalid="ignore"):
        for i in range(min(size, m)):
            part = slice(i, m, size)
            b = (m - i + size - 1) // size  # the blocks holding a sample i
            total[:b] += v[part]
            count[:b] += ok[part]
        res[:] = np.where(count > 0, total / count, np.nan)


def window_std(n: Any, mean: Any, m2: Any, nb: int, w: int, out: Any) -> None:
    """Per-axis standard deviation of the samples of every w consecutive blocks, pooled
    from their counts, means and squared deviations (sums in block order), into out
    (float32, (nb - w + 1) x 3)."""
    nb, w = operator.index(nb), operator.index(w)
    if nb < 0 or w < 1 or w > nb or nb > _MAX // 3:
        raise ValueError("need 1 <= w <= nb (not huge)")
    nwin = nb - w + 1
    n = _items(n, np.int32, nb, "n").astype(np.float64)
    m2 = _items(m2, np.float32, 3 * nb, "m2").reshape(nb, 3).astype(np.float64)
    res = _items(out, np.float32, 3 * nwin, "out", write=True).reshape(nwin, 3)
    mean = _items(mean, np.float64, 3 * nb, "mean").reshape(nb, 3)
    total, s1, ss = np.zeros(nwin), np.zeros((nwin, 3)), np.zeros((nwin, 3))
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        for i in range(w):
            total += n[i:i + nwin]
        for i in range(w):
            s1 += n[i:i + nwin, None] * mean[i:i + nwin]
        mu = s1 / total[:, None]
        for i in range(w):
            d = mean[i:i + nwin] - mu
            ss += m2[i:i + nwin] + n[i:i + nwin, None] * d * d
        dof = np.where(total - 1.0 > 1.0, total - 1.0, 1.0)[:, None]
        res[:] = np.sqrt(np.where(ss > 0.0, ss, 0.0) / dof)
