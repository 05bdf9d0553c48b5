"""Decoding ActiGraph log.bin operations into samples, and cutting them into chunks.

The operations come from `accelcal.io._gt3x_log._walk`: runs of activity records (`_Act`)
decode to samples in g as actfast (12-bit ACTIVITY records) or pygt3x (int16 ACTIVITY2
records) decodes them, idle-sleep fills (`_Fill`) to copies of the last sample; `_rechunk`
cuts the pieces into `Recording` chunks with their imputed ranges.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np

from .._kernel_path import kernels as _kernels
from ._gt3x_log import _Act, _Block, _Fill
from ._readers import _seconds

__all__ = ["FILL_SECONDS", "MAX_RUN", "MIN_RUN", "block_sums", "op_spans", "op_times",
           "pieces"]

FILL_SECONDS = 4096  # idle-sleep seconds per decoded piece
MIN_RUN, MAX_RUN = 8, 4096  # activity records per decoded piece


def _parts(op: _Act | _Fill, rate: int, run: int) -> Iterator[slice]:
    """The records (of an `_Act`) or seconds (of a `_Fill`) decoded together."""
    if isinstance(op, _Act):
        total, step = len(op.idx), run
    else:
        total, step = op.seconds, max(1, FILL_SECONDS * 30 // max(rate, 1))
    for a in range(0, total, step):
        yield slice(a, min(a + step, total))


def op_times(op: _Act | _Fill, mode: str, rate: int, run: int, only: slice | None = None
             ) -> Iterator[np.ndarray]:
    """The sample times (s) of each part of `op`, as `_pieces` gives them (of the part
    `only`, when given)."""
    for part in _parts(op, rate, run) if only is None else (only,):
        if isinstance(op, _Fill):
            yield _fill_time(op, part, rate)
        elif mode == "actfast":
            yield _activity_time(op, part)
        else:
            yield _activity2_time(op, part, rate)


def op_spans(op: _Act | _Fill, mode: str, rate: int, run: int
             ) -> Iterator[tuple[slice, tuple[np.ndarray, np.ndarray] | None, int]]:
    """Each part of `op`, as `_pieces` gives them, with the times (s) of the first and
    last sample of each of its records and its samples (`_activity_span`), or (None, 0)
    where its samples' own times (`op_times` of the part) are needed to put them in
    order."""
    for part in _parts(op, rate, run):
        span = (_activity_span(op, part) if isinstance(op, _Act) and mode == "actfast"
                else None)
        yield part, span, (0 if span is None else int(op.n[part].sum()))


def pieces(
    ops: Iterator[Any], mode: str, rate: int, acc_scale: float, run: int, *,
    compiled: bool = False, float32: bool = False,
) -> Iterator[tuple[np.ndarray, np.ndarray, np.ndarray, tuple | None]]:
    """(time (m,) s, acc (m, 3) g, imputed (m,) bool, span) per run of records or fill;
    ACTIVITY samples decoded by `accelcal._kernels.gt3x_activity` when `compiled`, and then
    kept in float32 when `float32` (the values actfast computes; else float64, as the
    reference); `span` as `op_spans` gives it."""
    for op in ops:
        if isinstance(op, _Act):
            for part in _parts(op, rate, run):
                if mode == "actfast":
                    acc = _decode_compiled(op, part) if compiled else _decode_activity(op, part)
                    if compiled and not float32:
                        acc = acc.astype(np.float64)
                    yield (_activity_time(op, part), acc, _none(op, part),
                           _activity_span(op, part))
                else:
                    time = _activity2_time(op, part, rate)
                    yield (time, _decode_activity2(op, part, rate, acc_scale), _none(op, part),
                           None)
        elif isinstance(op, _Fill):
            for part in _parts(op, rate, run):
                time = _fill_time(op, part, rate)
                acc = np.broadcast_to(op.values / acc_scale, (time.size, 3))
                yield time, acc, np.ones(time.size, dtype=bool), None


def _none(op: _Act, part: slice) -> np.ndarray:
    return np.zeros(int(op.n[part].sum()), dtype=bool)


def _fill_time(op: _Fill, part: slice, rate: int) -> np.ndarray:
    sec = op.start + np.arange(part.start, part.stop, dtype=np.float64)
    return (sec[:, None] + np.arange(rate) / rate).reshape(-1)


def _activity_time(op: _Act, part: slice) -> np.ndarray:
    """actfast's times: sample i of a record at ``t * 1e9 + (1e9 // rate) * i`` ns (u32)."""
    idx, n, rate = op.idx[part], op.n[part], op.rate[part]
    step = (1_000_000_000 // rate).astype(np.uint32)
    start = op.block.ts[idx] * 1_000_000_000
    if np.all(n == n[0]):
        offs = step[:, None] * np.arange(int(n[0]), dtype=np.uint32)[None, :]
        t_ns = (start[:, None] + offs.astype(np.int64)).reshape(-1)
    else:
        rec = np.repeat(np.arange(idx.size), n)
        i = (np.arange(rec.size) - np.repeat(np.cumsum(n) - n, n)).astype(np.uint32)
        t_ns = start[rec] + (step[rec] * i).astype(np.int64)
    time = t_ns.astype(np.float64)
    time /= 1e9
    return time


def _activity_span(op: _Act, part: slice) -> tuple[np.ndarray, np.ndarray] | None:
    """The times (s) of the first and last sample of each record of `part` that holds
    samples, as `_activity_time` gives them, when within every such record they strictly
    increase: the steps (``(1e9 // rate) * i`` ns, u32) do not wrap and stay apart in float
    seconds at these times (four float steps); else None."""
    n = op.n[part]
    has = n > 0
    if not has.any():
        return None
    idx, n, rate = op.idx[part][has], n[has].astype(np.int64), op.rate[part][has]
    step = (1_000_000_000 // rate).astype(np.int64)
    if not np.all(step * (n - 1) < 2**32):  # the u32 offsets would wrap
        return None
    first = op.block.ts[idx] * 1_000_000_000
    last = first + step * (n - 1)
    big = float(max(np.abs(first).max(), np.abs(last).max()))
    if not step[n > 1].min(initial=2**62) > 4.0 * (np.spacing(big) + 1e9 * np.spacing(big / 1e9)):
        return None
    return _seconds(first), _seconds(last)


def _activity2_time(op: _Act, part: slice, rate: int) -> np.ndarray:
    sec = op.block.ts[op.idx[part]].astype(np.float64)
    return (sec[:, None] + np.arange(rate) / rate).reshape(-1)


def _gather(blk: _Block, idx: np.ndarray, nbytes: int) -> np.ndarray:
    """(k, nbytes) uint8: the first `nbytes` payload bytes of records `idx`."""
    at = (blk.pos[idx] + 8)[:, None] + np.arange(nbytes)[None, :]
    return blk.data[np.minimum(at, blk.data.size - 1)]


def _decode_activity(op: _Act, part: slice) -> np.ndarray:
    """(m, 3) g of the records `part` of `op`, in file order."""
    idx, n, scale = op.idx[part], op.n[part], op.scale[part]
    accs: list[tuple[np.ndarray, np.ndarray]] = []
    for m in np.unique(n).tolist():  # records of one length decode together
        sel = n == m
        nbytes = -(-m * 9 // 2)  # 36 bits per sample
        raw = _gather(op.block, idx[sel], nbytes + (-nbytes % 3)).astype(np.int32)
        b0, b1, b2 = raw[:, 0::3], raw[:, 1::3], raw[:, 2::3]
        v = np.empty((raw.shape[0], 2 * b0.shape[1]), dtype=np.int32)
        v[:, 0::2] = (b0 << 4) | (b1 >> 4)
        v[:, 1::2] = ((b1 & 0x0F) << 8) | b2
        v = v[:, : 3 * m]
        v[v > 2047] -= 4096
        yxz = v.reshape(-1, m, 3).astype(np.float32)
        acc = np.empty_like(yxz)
        s = scale[sel][:, None]
        np.divide(yxz[:, :, 1], s, out=acc[:, :, 0])
        np.divide(yxz[:, :, 0], s, out=acc[:, :, 1])
        np.divide(yxz[:, :, 2], s, out=acc[:, :, 2])
        accs.append((np.flatnonzero(sel), acc))
    if len(accs) == 1:
        acc = accs[0][1].reshape(-1, 3)
    else:  # back to file order
        starts = np.concatenate([[0], np.cumsum(n)[:-1]])
        acc = np.empty((int(n.sum()), 3), dtype=np.float32)
        for rows, a in accs:
            dest = (starts[rows][:, None] + np.arange(a.shape[1])[None, :]).reshape(-1)
            acc[dest] = a.reshape(-1, 3)
    return acc.astype(np.float64)


def _decode_compiled(op: _Act, part: slice) -> np.ndarray:
    """`_decode_activity` in `accelcal._kernels.gt3x_activity`: the same samples, in
    float32 (m, 3)."""
    idx, n = op.idx[part], op.n[part].astype(np.int64)
    acc = np.empty((int(n.sum()), 3), dtype=np.float32)
    _kernels.gt3x_activity(op.block.data, op.block.pos[idx].astype(np.int64), n,
                           op.scale[part].astype(np.float32), acc)
    return acc


def _decode_activity2(op: _Act, part: slice, rate: int, acc_scale: float) -> np.ndarray:
    """(m, 3) g of the ACTIVITY2 records `part` of `op`."""
    raw = _gather(op.block, op.idx[part], 6 * rate)
    return raw.view("<i2").reshape(-1, 3).astype(np.float64) / acc_scale


def block_sums(ops: Iterator[Any], size: int, meta: dict[str, Any]) -> Iterator[Any]:
    """The still detector's block sums of actfast's ACTIVITY records straight from the
    log's bytes (`accelcal._kernels.gt3x_stats`): what `pieces` (compiled, float32) cut in
    blocks of `size` samples and summed by the detector's kernels gives, to the bit, with
    no samples or times in memory; `accelcal.io.cwa.BlockSums` per run of records. Only
    for a recording whose survey kept every sample (`ops` as actfast walks the records)."""
    from .cwa import BlockSums

    carry = np.zeros(_GT3X_CARRY)
    cols: list[np.ndarray] = []
    done = emitted = 0  # samples summed, rows given

    def run(data, pos, n, scale, start_ns, step, flush: bool) -> BlockSums:
        nonlocal cols, done, emitted
        rows = (int(carry[0]) + int(n.sum())) // size + 1
        if not cols or len(cols[4]) < rows:
            cols = [np.empty((rows, 3)) for _ in range(4)] + [np.empty(rows) for _ in range(2)]
        got = _kernels.gt3x_stats(data, pos, n, scale, start_ns, step, size, flush, carry,
                                  *cols)
        first, done = emitted, done + int(n.sum())
        emitted += got
        m = min(done, emitted * size) - first * size
        return BlockSums({**meta, "chunk_start": first * size, "imputed_ranges": []}, first,
                         got, m, *(c[:got] for c in cols[:4]), cols[4][:got],
                         cols[5][:got], np.full(got, np.nan))

    for op in ops:
        if not isinstance(op, _Act):  # (actfast's walk fills no idle sleep: no `_Fill`)
            continue
        for part in _parts(op, 1, MAX_RUN):
            idx, n = op.idx[part], op.n[part].astype(np.int64)
            yield run(op.block.data, op.block.pos[idx].astype(np.int64), n,
                      op.scale[part].astype(np.float32), op.block.ts[idx] * 1_000_000_000,
                      (1_000_000_000 // op.rate[part]).astype(np.int64), False)
    none = np.empty(0, np.int64)
    yield run(np.empty(0, np.uint8), none, none, np.empty(0, np.float32), none, none, True)


_GT3X_CARRY = 20  # the partial sums of a block cut by the end of a run (`gt3x_stats`)
