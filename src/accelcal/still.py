r"""Still periods: the sufficient statistic of a recording for calibration.

The detector reads a recording chunk by chunk and keeps, per *block* of samples (a quarter
of the window), the count, mean, sum of squared deviations, extremes and mean temperature.
After the pass (which needs memory proportional to the number of blocks, not samples):

1. a window (``window`` seconds, sliding by one block) is still when the standard deviation
   of every axis is below the threshold; a block is still when a still window covers it;
2. runs of still blocks become periods, split wherever the merged standard deviation of the
   run would exceed the threshold (a slow rotation is not a pose), unless the run's level
   wanders (`accelcal._wander.wandering`: a minute or more whose block means move slowly
   and alike along gravity and across it, as a bias's random walk moves them over hours;
   a turn moves them across gravity only); the edge blocks of a period that depart from
   the rest (motion onset) are trimmed, in a wandering run against the next 8 windows only,
   so that a 3-h rest stays one period however far its level wanders;
3. blocks that are flat on all three axes (imputed or idle-sleep data) or that touch the
   sensor's range (saturation) are never still; periods shorter than ``min_duration`` go.

The automatic threshold is a multiple of the noise floor: the low quantile of the window
standard deviations, in raw units, so counts, g and m/s^2 all work without flags.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ._blocks import _PARALLEL_PARTS as _PARALLEL_BLOCKS
from ._blocks import BLOCKS_PER_WINDOW as _BLOCKS_PER_WINDOW
from ._blocks import _Blocks, _Rails, as_samples, in_parts, kept_under
from ._blocks import threads as _threads
from ._errors import InputError
from ._hints import Hint, hinted
from ._kernel_path import kernels as _kernels
from ._overview import started as overview_started
from ._periods import StillPeriods, still_from_points
from ._units import MAX_RAW, POSE_NAMES, convert
from ._wander import centre_of, wandering
from .recording import Recording, RecordingStream

__all__ = ["POSE_NAMES", "Detection", "StillPeriods", "detect", "find_still", "still_from_points"]

_FLOOR_QUANTILE = 0.05
_THRESHOLD_FACTOR = 4.0
_MIN_THRESHOLD_G = 0.005
_MAX_THRESHOLD_G = 0.040
_TEMP_STEP = 1.0  # degC: the widest temperature span of one period
_TRIM_REACH = 8 * _BLOCKS_PER_WINDOW  # blocks an edge block is compared with (8 windows)
# the block table's columns the compiled kernels read, as they read them
_SUM_COLUMNS = (("n", np.int32), ("mean", np.float64), ("m2", np.float32), ("temp", np.float32))


def guess_units(acc: np.ndarray) -> str:
    """"g" or "m/s^2" when the readings' median norm says so unmistakably, else "unknown".

    Near 1 is g, near 9.8 is m/s^2 (offsets and gains of a few percent do not blur the two,
    and gravity dominates even in motion); counts with an offset have neither.
    `acc` is (n, 3), raw samples or still means; the first 100 000 rows are used.
    """
    if len(acc) == 0:
        return "unknown"
    with np.errstate(invalid="ignore", over="ignore"):
        norms = np.linalg.norm(np.asarray(acc[:100_000], float), axis=1)
    norms = norms[np.isfinite(norms)]
    if len(norms) == 0:
        return "unknown"
    med = float(np.median(norms))
    if 0.8 <= med <= 1.2:
        return "g"
    if 8.0 <= med <= 12.0:
        return "m/s^2"
    return "unknown"


def _cap(units: str, threshold: float | None) -> float | None:
    """The largest threshold this detection could use, when it is known in advance."""
    if threshold is not None:
        return float(threshold)
    scale = convert("g", units)
    return None if scale is None else _MAX_THRESHOLD_G * scale


def _block_size(window: float, fs: float, per_window: int = _BLOCKS_PER_WINDOW) -> int:
    """Samples per block (a quarter of the window, or the whole window when `per_window` is
    1), refusing windows of too few samples."""
    samples = window * fs
    if samples < 2 * _BLOCKS_PER_WINDOW:
        need = 2 * _BLOCKS_PER_WINDOW / fs
        raise InputError(
            f"a window of {window:g} s holds {samples:.1f} samples at {fs:g} Hz; give a "
            + hinted(f"window of at least {need:g} s (", Hint("window"), ")"))
    return int(np.floor(window / per_window * fs + 0.5))  # nearest, halves up (not to even)


def _collect_blocks(chunks: Iterable[Recording], window: float, per_window: int, progress,
                    threshold: float | None = None) -> tuple:
    _threads()  # a bad ACCELCAL_THREADS is refused whatever the recording's length
    sums_of = getattr(getattr(chunks, "open_chunks", None), "blocks", None)
    if sums_of is not None and chunks.n_samples:
        return _collect_sums(chunks, sums_of, window, per_window, progress, threshold)
    blocks: _Blocks | None = None
    carry: Recording | None = None  # samples short of a whole block, from the last chunk
    fs = units = None
    total = 0
    metadata: dict[str, Any] = {}
    first_time: float | None = None  # the recording's first reading (a finite time)
    n_samples = getattr(chunks, "n_samples", None)
    for chunk in chunks:
        if first_time is None and chunk.time is not None and len(chunk):
            t = np.asarray(chunk.time[:1], dtype=np.float64)
            first_time = float(t[0]) if np.isfinite(t[0]) else None
        if blocks is None:
            fs, units, metadata = chunk.fs, chunk.units, dict(chunk.metadata)
            if units == "unknown":
                units = guess_units(chunk.acc)
            size = _block_size(window, fs, per_window)
            expect = None if n_samples is None else -(-int(n_samples) // size)
            blocks = _Blocks(size=size, cap=_cap(units, threshold), expect=expect,
                             overview=overview_started(expect, size, fs))
        m = len(chunk)
        head = None
        if carry is not None:  # complete the carried block (a copy of one block)
            fill = min(blocks.size - len(carry), m)
            carry = _join(carry, chunk.slice(0, fill))
            chunk = chunk.slice(fill, m)
            if len(carry) == blocks.size:
                head, carry = carry, None
                total += blocks.size
        whole = (len(chunk) // blocks.size) * blocks.size
        if whole:
            blocks.add(chunk.slice(0, whole), total, head)
            total += whole
        elif head is not None:
            blocks.add(head, total - blocks.size)
        if whole < len(chunk):
            carry = chunk.slice(whole, len(chunk))
        if progress is not None:
            progress(m)
    if blocks is None or (total == 0 and carry is None):
        raise InputError("the recording holds no samples")
    if carry is not None:
        blocks.add(carry, total)
        total += len(carry)
    if blocks.overview is not None:
        blocks.overview.finish()
    return blocks, fs, units, total, metadata, first_time


def _collect_sums(stream: RecordingStream, sums_of, window: float, per_window: int,
                  progress, threshold: float | None) -> tuple:
    """`_collect_blocks` of a reader that sums the blocks itself (a compiled device
    decoder: ``stream.open_chunks.blocks(size)`` yields `accelcal.io.cwa.BlockSums`): the
    same table, to the bit, with no samples in memory."""
    fs, units = stream.fs, stream.units
    if units == "unknown":  # guessed from the first chunk, as the chunks' pass guesses them
        chunks = iter(stream)
        units = guess_units(next(chunks).acc)
        getattr(chunks, "close", lambda: None)()  # (its file closed now, not when collected)
    size = _block_size(window, fs, per_window)
    n_samples = int(stream.n_samples)
    expect = -(-n_samples // size)
    blocks = _Blocks(size=size, cap=_cap(units, threshold), expect=expect,
                     overview=overview_started(expect, size, fs))
    total = 0
    first_time: float | None = None
    metadata: dict[str, Any] = {}
    for sums in sums_of(size):
        if not metadata:
            metadata = dict(sums.metadata)  # as the first chunk's
        if first_time is None and sums.nb and sums.t0 is not None:
            first_time = float(sums.t0[0]) if np.isfinite(sums.t0[0]) else None
        blocks.add_sums(sums)
        end = sums.first * size + sums.m
        if progress is not None and end > total:
            progress(end - total)
        total = max(total, end)
    if blocks.count == 0:
        raise InputError("the recording holds no samples")
    if blocks.overview is not None:
        blocks.overview.finish()
    return blocks, fs, units, total, metadata, first_time


def _join(a: Recording, b: Recording) -> Recording:
    def cat(x, y):
        return None if x is None or y is None else np.concatenate([x, y])

    return Recording(np.concatenate([a.acc, b.acc]), b.fs, b.units, cat(a.time, b.time),
                     cat(a.temperature, b.temperature), cat(a.pose, b.pose), b.metadata)


def _window_std(b: dict[str, np.ndarray], w: int) -> np.ndarray:
    """Per-axis std of every window of `w` consecutive blocks ((nb - w + 1, 3), float32),
    pooled exactly from the blocks' counts, means and squared deviations (compiled)."""
    nb = len(b["n"])
    out = np.empty((max(nb - w + 1, 0), 3), dtype=np.float32)
    n, mean, m2 = (np.ascontiguousarray(b[k], dtype=t) for k, t in _SUM_COLUMNS[:3])

    def part(a: int, z: int) -> None:  # windows a..z-1, from blocks a..z+w-2
        _kernels.window_std(n[a:z + w - 1], mean[a:z + w - 1], m2[a:z + w - 1], z - a + w - 1,
                            w, out[a:z])

    if len(out):
        in_parts(len(out), part)
    return out


def _noise_floor(wstd: np.ndarray, valid: np.ndarray, n_motion: int = 0) -> float:
    """The 5 % quantile of the window standard deviations (median over the axes), counting
    `n_motion` windows of dropped blocks as larger than every kept one."""
    ok = valid & (wstd[:, 0] > 0) & (wstd[:, 1] > 0) & (wstd[:, 2] > 0)
    count = int(np.count_nonzero(ok))
    if count == 0:
        return float("inf") if n_motion else float("nan")
    q = _FLOOR_QUANTILE * (count + n_motion) / count
    if q > 1.0:
        return float("inf")  # the quiet windows are fewer than 5 %: the floor lies in motion
    # the windows left out sort above every other (a gather of the rest costs more)
    return float(np.median([_quantile(np.where(ok, wstd[:, k], np.inf), q, count)
                            for k in range(3)]))


def _quantile(x: np.ndarray, q: float, count: int | None = None) -> float:
    """The `q` quantile of the `count` smallest values of `x` (all by default),
    interpolated linearly between order statistics as `np.quantile` does (equal to its
    float32 result within rounding), from a partial sort of just the two needed."""
    count = len(x) if count is None else count
    at = q * (count - 1)
    k = min(int(at), count - 1)
    if k + 1 >= count:
        return float(np.partition(x, k)[k])
    a, b = np.partition(x, [k, k + 1])[k:k + 2].astype(np.float64)
    return float(a + (at - k) * (b - a))


def _auto_threshold(floor: float, units: str) -> float:
    """4 x the noise floor; in g or m/s^2 also kept within 5..40 mg, so that hand-held
    tremor on a quiet sensor still counts as still and a recording that never rests does
    not."""
    thr = _THRESHOLD_FACTOR * floor
    scale = convert("g", units)
    if scale is not None and not np.isnan(thr):  # a floor beyond the data clamps to the top
        thr = float(np.clip(thr, _MIN_THRESHOLD_G * scale, _MAX_THRESHOLD_G * scale))
    return thr


class _RunStats:
    """Cumulative sums over disjoint, sorted block ranges [lo_k, hi_k), each about its own
    reference (its first block's mean), for O(1) statistics of any sub-range of one of them.
    Built once for a batch of ranges: the sums stay at the scale of each range's own
    spread."""

    def __init__(self, b: dict[str, np.ndarray], lo, hi):
        self.lo = np.ascontiguousarray(np.atleast_1d(lo), dtype=np.int64)
        hi = np.ascontiguousarray(np.atleast_1d(hi), dtype=np.int64)
        lens = hi - self.lo
        rows = int(lens.sum())
        self.first = np.cumsum(lens) - lens  # compact row of each range's first block
        self.ref = b["mean"][self.lo]
        self.cn, self.ct, self.ctn = np.empty(rows + 1), np.empty(rows + 1), np.empty(rows + 1)
        self.c1, self.c2 = np.empty((rows + 1, 3)), np.empty((rows + 1, 3))
        has_temp = _kernels.run_sums(
            *(np.ascontiguousarray(b[k], dtype=t) for k, t in _SUM_COLUMNS), self.lo, hi,
            len(self.lo), self.cn, self.c1, self.c2, self.ct, self.ctn)
        if not has_temp:  # no temperature at all: no sums of it
            self.ct = self.ctn = None

    def _compact(self, i, j):
        """Compact rows of blocks i and j - 1 (+1), and the range that holds them."""
        owner = np.searchsorted(self.lo, i, side="right") - 1
        shift = self.first[owner] - self.lo[owner]
        return i + shift, j + shift, owner

    def stats_many(self, i: np.ndarray, j: np.ndarray) -> tuple[np.ndarray, ...]:
        """`stats` of many sub-ranges [i_k, j_k) at once ((k,), (k, 3), (k, 3), (k,))."""
        i, j, owner = self._compact(i, j)
        n = self.cn[j] - self.cn[i]
        s1 = self.c1[j] - self.c1[i]
        s2 = self.c2[j] - self.c2[i]
        mean = s1 / n[:, None]
        var = np.maximum(s2 - n[:, None] * mean**2, 0.0) / np.maximum(n - 1.0, 1.0)[:, None]
        if self.ct is None:
            temp = np.full(len(n), np.nan)
        else:
            nt = self.ctn[j] - self.ctn[i]
            with np.errstate(invalid="ignore", divide="ignore"):
                temp = np.where(nt > 0, (self.ct[j] - self.ct[i]) / nt, np.nan)
        return n, mean + self.ref[owner], np.sqrt(var), temp

    def stats(self, i: int, j: int) -> tuple[float, np.ndarray, np.ndarray, float]:
        """Count, mean, std and mean temperature of blocks [i, j) (inside one range)."""
        n, mean, sd, temp = self.stats_many(np.array([i]), np.array([j]))
        return float(n[0]), mean[0], sd[0], float(temp[0])


def _batches(ranges: np.ndarray, rows: int = 1 << 17) -> Iterable[np.ndarray]:
    """Consecutive groups of ranges holding about `rows` blocks (a longer range alone), so
    that the cumulative sums of one group at a time bound the detector's memory."""
    ends = np.cumsum(ranges[:, 1] - ranges[:, 0])
    start = 0
    while start < len(ranges):
        before = ends[start - 1] if start else 0
        stop = max(int(np.searchsorted(ends, before + rows, side="right")), start + 1)
        yield ranges[start:stop]
        start = stop


def _periods_of(b, ranges: np.ndarray, thr: float, bsize: int, total: int,
                split: bool = True, centre: np.ndarray | None = None
                ) -> dict[str, np.ndarray]:
    """The periods of still ranges, batch by batch: split, trimmed and cut at temperature
    steps (with `split`; GGIR's windows are taken as they are). `centre` is the sensor's
    centre in raw units (`accelcal._wander.centre_of`; default zero)."""
    centre = np.zeros(3) if centre is None else centre
    out = []
    for part in _batches(ranges):
        rs = _RunStats(b, *part.T)
        pieces = part
        if split:
            pieces = _split_temperature_all(b["temp"], _trim_all(rs, b, _split_all(
                rs, b, part, thr, centre), centre=centre))
        out.append(_rows(rs, b, pieces, bsize, total))
    if not out:
        return _rows(None, b, ranges, bsize, total)
    return {k: np.concatenate([o[k] for o in out]) for k in out[0]}


def _split_run(rs: _RunStats, i: int, j: int, thr: float, pose: np.ndarray) -> list[tuple]:
    """Split blocks [i, j) into consistent periods (greedy): std of each <= thr."""
    _, _, sd, _ = rs.stats(i, j)
    if np.all(sd <= thr) and pose[i] == pose[j - 1] and np.all(pose[i:j] == pose[i]):
        return [(i, j)]
    out = []
    a = i
    while a < j:
        # the first block k > a that [a, k + 1) cannot take (too much spread, another
        # pose), tested many at a time: looking ahead 32 blocks, then twice as far
        cut, lo, ahead = None, a + 1, 32
        while cut is None and lo < j:
            ks = np.arange(lo, min(j, lo + ahead))
            _, _, sd, _ = rs.stats_many(np.full(len(ks), a), ks + 1)
            bad = np.any(sd > thr, axis=1) | (pose[ks] != pose[a])
            if bad.any():
                cut = int(ks[np.argmax(bad)])
            lo, ahead = lo + len(ks), 2 * ahead
        out.append((a, j if cut is None else cut))
        a = j if cut is None else cut
    return out


def find_still(
    data: Recording | Iterable[Recording] | np.ndarray,
    fs: float | None = None,
    *,
    window: float = 1.0,
    threshold: float | None = None,
    min_duration: float = 2.0,
    range_limit: float | Sequence[float] | None = None,
    merge: bool = True,
    progress: Any = None,
) -> StillPeriods:
    """Find the still periods of a recording.

    Parameters
    ----------
    data : Recording, iterable of Recording chunks, or (n, 3) array
        The samples (raw units). An array needs `fs`.
    fs : float, optional
        Sample rate in Hz (only for an array).
    window : float
        Window length, s: a window is still when every axis' std is below the threshold.
    threshold : float, optional
        Standard-deviation threshold in raw units. Default: automatic, ``4 x`` the noise
        floor (the 5 % quantile of the window standard deviations), kept within 5-40 mg
        when the units are g or m/s^2.
    min_duration : float
        Shortest period kept, s.
    range_limit : float or (3,) floats, optional
        Absolute raw value at which the sensor saturates. Default: the extremes seen in
        the recording, when a block sits on them.
    merge : bool
        Merge adjacent still windows into periods (default). With False every
        non-overlapping still window is a period of its own, as GGIR does.
    progress : callable, optional
        Called with the number of samples consumed after every chunk.

    Returns
    -------
    StillPeriods

    Examples
    --------
    >>> from accelcal.simulate import lab_session
    >>> sim = lab_session(n_poses=12, rng=0)
    >>> len(find_still(sim.recording))
    12
    """
    chunks = _as_chunks(data, fs)
    _check_settings(window, threshold, min_duration)
    found = detect(chunks, window=window, threshold=threshold, progress=progress, merge=merge)
    return found.periods(window=window, threshold=threshold, min_duration=min_duration,
                         range_limit=range_limit, merge=merge)


def detect(
    data: Recording | Iterable[Recording] | np.ndarray,
    fs: float | None = None,
    *,
    window: float = 1.0,
    threshold: float | None = None,
    progress: Any = None,
    merge: bool = True,
) -> Detection:
    """Read a recording once into the detector's block table (see `Detection`).

    `window` sets the blocks (a quarter of it each, where runs of still windows are merged
    into periods and their edges found to a quarter window; with `merge` False the whole
    window, so that every window holds exactly its length's samples, as GGIR's do at any
    rate); `threshold` the largest threshold the table must answer (None: any automatic
    one). The other parameters are those of `find_still`, which is
    ``detect(...).periods(...)``.

    Examples
    --------
    >>> from accelcal.simulate import lab_session
    >>> found = detect(lab_session(n_poses=12, rng=0).recording)
    >>> periods = found.periods()
    >>> len(periods), found.covers(threshold=2 * periods.threshold)
    (12, True)
    """
    chunks = _as_chunks(data, fs)
    _check_settings(window, threshold, 0.0)
    per_window = _BLOCKS_PER_WINDOW if merge else 1
    blocks, fs_, units, total, meta, first_time = _collect_blocks(
        chunks, window, per_window, progress, threshold)
    _refuse_out_of_range(blocks)
    return Detection(blocks.arrays(), fs_, units, total, meta, blocks.size, blocks.count,
                     blocks.rails, _cap(units, threshold), blocks.first_non_finite,
                     first_time, per_window)


def _refuse_out_of_range(blocks: _Blocks) -> None:
    """Readings beyond any sensor's range are damage or a wrong scale: refused before the
    noise floor and thresholds are formed from sums their squares overflow (NaN and
    infinite readings are refused with their row by `calibrate`, as `first_non_finite`)."""
    if blocks.out_of_range is None or blocks.first_non_finite is not None:
        return
    start, value = blocks.out_of_range
    raise InputError(
        f"`data` reads {value:.3g} in the block from sample {start}: beyond any sensor's "
        f"range (at most {MAX_RAW:.3g} in any unit, a 32-bit count); the values are damaged "
        "or scaled wrongly")


@dataclass(frozen=True, eq=False)
class Detection:
    """One pass of the detector over a recording: the statistics of its blocks.

    `periods` thresholds the table at any settings it covers (`covers`): the same still
    periods, bit for bit, as a new `find_still` of the recording, without reading a sample
    again (a refused fit retried at a higher threshold, a report of a refusal).

    Attributes
    ----------
    blocks : dict of arrays
        The kept blocks' columns (count, mean, squared deviations, extremes, times,
        temperature, pose, place among all blocks, spread).
    fs : float
        Sample rate, Hz.
    units : str
        Raw units (guessed from the first chunk when the recording did not say).
    samples : int
        Samples read.
    metadata : dict
        The recording's metadata.
    block_size : int
        Samples per block.
    n_blocks : int
        Blocks read, kept or not.
    rails : _Rails
        Extremes of all blocks (the saturation test).
    cap : float or None
        Blocks too agitated for a window below this spread to be still were not kept
        (None: every block was).
    first_non_finite : int or None
        Sample number of the first NaN or inf.
    first_time : float or None
        Time of the recording's first sample (s; None without time): the periods'
        ``info["first_time"]``, where a clock's text is reckoned from (`accelcal._clock`).
    per_window : int
        Blocks per window (4; 1 for a table of whole windows, ``detect(merge=False)``).
    """

    blocks: dict[str, np.ndarray] = field(repr=False)
    fs: float
    units: str
    samples: int
    metadata: dict[str, Any] = field(repr=False)
    block_size: int
    n_blocks: int
    rails: _Rails = field(repr=False)
    cap: float | None
    first_non_finite: int | None
    first_time: float | None = None
    per_window: int = _BLOCKS_PER_WINDOW

    def covers(self, *, window: float = 1.0, threshold: float | None = None) -> bool:
        """True when `periods` can answer these settings: blocks of this size, and none
        dropped that a threshold this high could hold."""
        if _block_size(window, self.fs, self.per_window) != self.block_size:
            return False
        cap = _cap(self.units, threshold)
        return self.cap is None or (cap is not None and cap <= self.cap)

    def periods(
        self,
        *,
        window: float = 1.0,
        threshold: float | None = None,
        min_duration: float = 2.0,
        range_limit: float | Sequence[float] | None = None,
        merge: bool = True,
    ) -> StillPeriods:
        """The still periods at these settings (those of `find_still`).

        Raises
        ------
        InputError
            When the table does not cover them (`covers`): find the periods with
            `find_still` on the recording.
        """
        _check_settings(window, threshold, min_duration)
        if not self.covers(window=window, threshold=threshold):
            raise InputError(
                f"window {window:g} s, threshold {threshold!r} need a new pass over the "
                f"recording (this table holds blocks of {self.block_size} samples, kept up to "
                f"a spread of {self.cap!r}): call find_still on the recording")
        table = self.blocks
        keep = kept_under(table, _cap(self.units, threshold), self.block_size)
        if not keep.all():  # the blocks a pass with this lower cap drops
            table = {k: v[keep] for k, v in table.items()}
        periods = _detect(self, table, window, threshold, min_duration, range_limit, merge)
        periods.info["first_non_finite"] = self.first_non_finite
        return periods


def _check_settings(window: float, threshold: float | None, min_duration: float) -> None:
    if not (np.isfinite(window) and window > 0):
        raise InputError(f"`window` must be a positive number of seconds, got {window}")
    if not (np.isfinite(min_duration) and min_duration >= 0):
        raise InputError(f"`min_duration` must be >= 0 s, got {min_duration}")
    if threshold is not None and not (np.isfinite(threshold) and threshold > 0):
        raise InputError(f"`threshold` must be a positive number (raw units), got {threshold}")


def _as_chunks(data: Any, fs: float | None) -> Iterable[Recording]:
    if isinstance(data, Recording):  # a stream of known length: the table is sized once
        return RecordingStream(lambda: data.chunks(1 << 20), data.fs, data.units,
                               data.metadata, len(data))
    if isinstance(data, np.ndarray) or (isinstance(data, (list, tuple)) and data and not \
            isinstance(data[0], Recording)):
        if fs is None or not fs > 0:
            raise InputError(f"`fs` must be a positive sample rate in Hz for an array, got {fs}")
        acc = as_samples(data)
        if acc.ndim != 2 or acc.shape[1] != 3:
            raise InputError(f"`data` must be an (n, 3) array, got shape {acc.shape}")
        return Recording(acc, float(fs)).chunks(1 << 20)
    return data


def _detect(found: Detection, b, window, threshold, min_duration, range_limit, merge):
    """Periods from the block table `b` of `found` (the kept blocks; `b["idx"]` their place
    among all blocks, the others being motion too strong for any window to be still)."""
    fs, units, total, bsize = found.fs, found.units, found.samples, found.block_size
    nb_all = found.n_blocks
    nb = len(b["n"])
    w = min(found.per_window, nb_all)
    idx = b["idx"]
    mean = b["mean"]
    finite = np.isfinite(mean[:, 0]) & np.isfinite(mean[:, 1]) & np.isfinite(mean[:, 2])
    flat = b["flat"]
    sat = _saturated(b, range_limit, found.rails)
    bad = ~finite | flat | sat
    if not np.all(finite):  # keep NaN out of the rolling sums; the windows are masked anyway
        b = dict(b, mean=b["mean"].copy(), m2=b["m2"].copy())  # the table stays as read
        b["mean"][~finite] = 0.0
        b["m2"][~finite] = 0.0
    if nb >= w:
        wstd = _window_std(b, w)
        whole = (idx[w - 1:] - idx[: len(idx) - w + 1]) == w - 1  # w consecutive blocks
        wbad = (np.convolve(bad.astype(float), np.ones(w), "valid") > 0) | ~whole
    else:  # nothing (or too little) was quiet enough to keep
        wstd, whole, wbad = np.zeros((0, 3), np.float32), np.zeros(0, bool), np.zeros(0, bool)
    n_motion = max(nb_all - w + 1 - int(np.sum(whole)), 0)  # windows holding dropped blocks
    floor = _noise_floor(wstd, ~wbad, n_motion)
    thr = float(threshold) if threshold is not None else _auto_threshold(floor, units)
    info = {"blocks": nb_all, "blocks_kept": nb, "block_samples": bsize,
            "flat_blocks": int(flat.sum()), "saturated_blocks": int(sat.sum()),
            "noise_floor": floor, "samples": total, "fs": fs,
            "window": found.per_window * bsize / fs, "window_requested": window,
            "first_time": found.first_time}
    if not np.isfinite(thr):
        return _empty(units, thr, info)
    wstill = (wstd[:, 0] <= thr) & (wstd[:, 1] <= thr) & (wstd[:, 2] <= thr) & ~wbad
    if not merge:  # every non-overlapping still window is a period of its own (GGIR)
        picked = np.flatnonzero(wstill & (idx[: len(wstill)] % w == 0))
        windows = np.column_stack([picked, picked + w]).astype(np.int64)
        return _table(_periods_of(b, windows, thr, bsize, total, split=False), units, thr,
                      info)
    still = np.zeros(nb, dtype=bool)
    for k in range(w):  # a block is still when any still window covers it
        still[k: k + len(wstill)] |= wstill
    still &= ~bad
    centre = centre_of(b["mean"], still, units)
    rows = _periods_of(b, _ranges(still, idx), thr, bsize, total, centre=centre)
    long = rows["t_stop"] - rows["t_start"] >= min_duration - 0.5 / fs
    return _table({k: v[long] for k, v in rows.items()}, units, thr, info)


def _ranges(still: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """(k, 2) [start, stop) of the runs of still blocks, cut where the blocks' places jump
    (dropped motion between them)."""
    joined = np.zeros(len(still), dtype=bool)  # block i continues the range of block i - 1
    joined[1:] = still[1:] & still[:-1] & (np.diff(idx) == 1)
    starts = np.flatnonzero(still & ~joined)
    ends = np.flatnonzero(still & ~np.append(joined[1:], False)) + 1
    return np.column_stack([starts, ends]).astype(np.int64)


def _split_all(rs: _RunStats, b, ranges: np.ndarray, thr: float, centre: np.ndarray
               ) -> np.ndarray:
    """`_split_run` of every range: those within the threshold with one pose label stay
    whole (decided at once), and so do those of one label whose level wanders beyond the
    threshold without turning (`accelcal._wander.wandering`: a bias's random walk over
    hours); the others are split one by one."""
    if not len(ranges):
        return ranges
    pose = b["pose"]
    i, j = ranges.T
    _, _, sd, _ = rs.stats_many(i, j)
    a = int(i[0])  # label changes over the blocks of these ranges only
    p = pose[a:int(j[-1])]
    changes = np.concatenate([[0], np.cumsum(p[1:] != p[:-1])])
    one_pose = changes[j - 1 - a] == changes[i - a]
    whole = np.all(sd <= thr, axis=1) & one_pose
    if whole.all():
        return ranges
    wide = np.flatnonzero(~whole & one_pose)
    if len(wide):
        whole[wide] = wandering(b, ranges[wide], centre)
    if whole.all():
        return ranges
    out: list[tuple[int, int]] = []
    for k in range(len(ranges)):
        a, z = int(i[k]), int(j[k])
        out += [(a, z)] if whole[k] else _split_run(rs, a, z, thr, pose)
    return np.array(out, dtype=np.int64).reshape(-1, 2)


def _trim_all(rs: _RunStats, b, pieces: np.ndarray, z_max: float = 3.0, *,
              centre: np.ndarray | None = None, reach: int = _TRIM_REACH) -> np.ndarray:
    """Drop edge blocks whose mean departs from the rest of their piece (motion onset).

    The test uses the within-block variance (the median over the piece's blocks, immune to
    between-block shifts): an edge block goes when its mean differs from the mean of the
    remaining blocks by more than `z_max` standard errors on any axis. In a piece whose
    level wanders (`accelcal._wander.wandering`, with the sensor's `centre`, raw units;
    zero by default) the remaining blocks are the next `reach` only: a move's onset departs
    from the blocks beside it, while a level that wanders (a random walk of the bias over
    hours) departs from blocks far away, so that against the whole of a long piece every
    edge would depart, block after block. Each step tests the first block, and the last
    only when the first stays; pieces of more than two blocks step together until none
    changes.
    """
    out = pieces.copy()
    live = np.flatnonzero(pieces[:, 1] - pieces[:, 0] > 2)
    if not len(live):
        return out
    span = np.full(len(pieces), np.iinfo(np.int64).max // 4)  # the whole piece
    long = np.flatnonzero(pieces[:, 1] - pieces[:, 0] > reach + 1)  # others: the same
    if len(long):
        centre = np.zeros(3) if centre is None else centre
        span[long[wandering(b, pieces[long], centre)]] = reach
    wvar = np.empty((len(live), 3))
    lo, hi = np.ascontiguousarray(pieces[live, 0]), np.ascontiguousarray(pieces[live, 1])

    n, m2 = (np.ascontiguousarray(b[k], dtype=dict(_SUM_COLUMNS)[k]) for k in ("n", "m2"))

    def medians(a: int, z: int) -> None:
        _kernels.range_median(m2, n, lo[a:z], hi[a:z], z - a, wvar[a:z])

    in_parts(len(live), medians, parallel=int(np.sum(hi - lo)) >= _PARALLEL_BLOCKS)
    wvar = np.maximum(wvar, 1e-300)

    def departs(edge, rest_i, rest_j, var):
        n_r, m_r, _, _ = rs.stats_many(rest_i, rest_j)
        n_e, m_e, _, _ = rs.stats_many(edge, edge + 1)
        z = np.abs(m_e - m_r) / np.sqrt(var / n_e[:, None] + var / n_r[:, None])
        return np.any(z > z_max, axis=1)

    while len(live):
        i, j, far = out[live, 0], out[live, 1], span[live]
        first = departs(i, i + 1, np.minimum(j, i + 1 + far), wvar)
        last = np.zeros_like(first)
        rest = ~first
        if rest.any():
            i, j, far = i[rest], j[rest], far[rest]
            last[rest] = departs(j - 1, np.maximum(i, j - 1 - far), j - 1, wvar[rest])
        out[live[first], 0] += 1
        out[live[last], 1] -= 1
        keep = (first | last) & (out[live, 1] - out[live, 0] > 2)
        live, wvar = live[keep], wvar[keep]
    return out


def _split_temperature_all(temp: np.ndarray, pieces: np.ndarray) -> np.ndarray:
    """`_split_temperature` of every piece (pieces without a temperature, or spanning at
    most the step, decided at once)."""
    if not len(pieces):
        return pieces
    base = int(pieces[:, 0].min())  # the blocks of these pieces only
    temp = temp[base:int(pieces[:, 1].max())]
    i, j = pieces.T - base
    finite = np.isfinite(temp)
    lacking = np.concatenate([[0], np.cumsum(~finite)])
    full = lacking[j] == lacking[i]  # every block of the piece has a temperature
    if not full.any():
        return pieces
    edges = np.column_stack([i, j]).ravel()
    t = np.append(np.where(finite, temp, 0.0), 0.0)  # reduceat needs j < len
    span = (np.maximum.reduceat(t, edges) - np.minimum.reduceat(t, edges))[::2]
    split = full & (span > _TEMP_STEP)
    if not split.any():
        return pieces
    out: list[tuple[int, int]] = []
    for k in range(len(pieces)):
        a, z = int(i[k]), int(j[k])
        out += _split_temperature(temp, a, z) if split[k] else [(a, z)]
    return base + np.array(out, dtype=np.int64).reshape(-1, 2)


def _table(rows: dict[str, np.ndarray], units: str, thr: float, info: dict) -> StillPeriods:
    if not len(rows["n"]):
        return _empty(units, thr, info)
    return StillPeriods(**rows, units=units, threshold=thr, info=info)


def _split_temperature(temp: np.ndarray, i: int, j: int, step: float = _TEMP_STEP) -> list:
    """Cut a period wherever its temperature has moved `step` degC from where the piece
    began, so that every period has one temperature (a chamber ramp is many periods)."""
    t = temp[i:j]
    if not np.all(np.isfinite(t)) or np.ptp(t) <= step:
        return [(i, j)]
    out, a = [], 0
    ref = t[0]
    for k in range(1, len(t)):
        if abs(t[k] - ref) > step / 2:
            out.append((i + a, i + k))
            a, ref = k, t[k]
    out.append((i + a, j))
    return out


def _rows(rs: _RunStats | None, b, pieces: np.ndarray, bsize: int, total: int
          ) -> dict[str, np.ndarray]:
    """The periods' columns from their block ranges."""
    i, j = pieces[:, 0], pieces[:, 1]
    n, mean, sd, temp = rs.stats_many(i, j) if len(pieces) else (
        np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0))  # rs may be None
    start = b["idx"][i] * bsize
    stop = np.minimum((b["idx"][j - 1] + 1) * bsize, total)
    t_last = b["t0"][j - 1] + b["t1"][j - 1].astype(np.float64)  # the last sample's time
    per = (t_last - b["t0"][i]) / np.maximum(stop - start - 1, 1)
    return {"start": start, "stop": stop, "t_start": b["t0"][i], "t_stop": t_last + per,
            "n": n.astype(np.int64), "mean": mean, "std": sd, "temperature": temp,
            "pose": b["pose"][i]}


_RAIL_MOTION = 16.0  # a block at a rail moves: its variance 16x (std 4x) the still blocks'


def _saturated(b, range_limit, rails: _Rails) -> np.ndarray:
    """Blocks touching the sensor's range: `range_limit`, or else a rail, a level that
    several blocks reach with motion among them (motion clips there too: a block at that
    level varies 16 times more than the kept blocks' median). A lone peak is not a rail, nor
    the top of a pose of coarsely quantised data, nor the top of the noise of a sensor at
    rest."""
    if range_limit is not None:
        lim = np.broadcast_to(np.asarray(range_limit, dtype=float), (3,))
        return np.any((b["hi"] >= lim) | (b["lo"] <= -lim), axis=1)
    several = np.concatenate([rails.n_hi, rails.n_lo]) > 1
    finite = np.all(np.isfinite(b["m2"]), axis=1)
    if not several.any() or not finite.any():
        return np.zeros(len(b["hi"]), dtype=bool)
    m2 = b["m2"] if finite.all() else b["m2"][finite]  # (no copy when all are finite)
    quiet = np.tile(np.median(m2, axis=0), 2)  # per axis, of the kept blocks
    rail = several & (rails.m2 > _RAIL_MOTION * quiet)
    if not rail.any():  # no rail (the usual case): nothing to compare
        return np.zeros(len(b["hi"]), dtype=bool)
    out = np.zeros(len(b["hi"]), dtype=bool)
    level = rails.level.astype(np.float32)
    for r in np.flatnonzero(rail):  # the axes with a rail only (one or two, of six)
        col = b["hi"][:, r] if r < 3 else b["lo"][:, r - 3]
        out |= col >= level[r] if r < 3 else col <= level[r]
    return out


def _empty(units, thr, info) -> StillPeriods:
    z = np.zeros(0)
    return StillPeriods(np.zeros(0, int), np.zeros(0, int), z, z, np.zeros(0, int),
                        np.zeros((0, 3)), np.zeros((0, 3)), z, np.zeros(0, np.int8),
                        units=units, threshold=thr, info=info)
