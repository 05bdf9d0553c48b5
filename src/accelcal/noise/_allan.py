r"""The overlapping Allan deviation: the front door `allan`, its fast kernel, the cluster
sizes, the equivalent degrees of freedom and the chi-square intervals.

The kernel takes clean (n, p) float arrays (`allan` validates): the phase of each axis is
summed once and every cluster size costs one pass over it, in cache-sized blocks dealt
round the kernel threads, each sum correctly rounded, so the result does not depend on the
number of threads.
"""

from __future__ import annotations

import itertools
import math
import warnings
from typing import Any, Literal

import numpy as np
from scipy import special  # not scipy.stats: its import alone outlasts an hour's analysis

from .._blocks import in_parts
from .._blocks import threads as kernel_threads
from .._errors import AccelcalWarning, InputError, Notice
from ._results import AllanDeviation
from ._validate import _as_confidence, _as_positive, _as_samples

__all__ = ["TauSpec", "allan"]

_NOISE_SLOPES = np.array([-1.0, -0.5, 0.0, 0.5])  # white PM, white FM, flicker FM, RW FM
_CHUNK = 1 << 15  # second differences per block (256 kB, in cache)
_PARALLEL_SAMPLES = 1 << 16  # samples per axis from which the kernel threads share the work

TauSpec = Literal["octave", "decade"]


def allan(
    x: Any, fs: float, *, taus: TauSpec | Any = "octave", confidence: float = 0.683
) -> AllanDeviation:
    r"""Overlapping Allan deviation of a still recording, with confidence intervals.

    Parameters
    ----------
    x : (n,) or (n, p) array_like, any units
        Samples of a sensor at rest, one column per axis (pandas/polars frames work).
    fs : float
        Sample rate, Hz.
    taus : {"octave", "decade"} or (k,) array_like of float, s
        Cluster times. "octave": :math:`m = 1, 2, 4, \dots`; "decade":
        :math:`m = 1, 2, 4, 10, 20, 40, \dots`; an array of times is rounded to whole
        cluster sizes and duplicates are removed. Every `m` satisfies
        :math:`1 \le m \le \lfloor (n-1)/2 \rfloor`; times outside are dropped with an
        `AccelcalWarning`.
    confidence : float, optional
        Probability content of the intervals, in (0, 1); 0.683 is 1 sigma.

    Returns
    -------
    AllanDeviation

    Raises
    ------
    InputError
        For a malformed argument (the message names it and the rule).

    Notes
    -----
    The phase of each axis is summed once (float64, from the samples less their mean, so
    that an offset of 1 g or 33,000 counts costs no precision) and shared by every cluster
    size; each cluster size then costs one pass over it, in cache-sized blocks, so the work
    is :math:`O(n \log n)` for the octave grid. The axes and cluster sizes are shared among
    the kernel threads (``ACCELCAL_THREADS``); the result does not depend on their number.

    The interval is the chi-square interval ([SP1065]_ Sec. 5.3.3)

    .. math::

        \frac{\nu\, \hat\sigma^2}{\chi^2_{(1+c)/2}(\nu)} \le \sigma^2 \le
        \frac{\nu\, \hat\sigma^2}{\chi^2_{(1-c)/2}(\nu)}

    with the simple EDF approximations of [HAB1981]_ ([SP1065]_ Table 5), where
    :math:`N = n + 1` is the number of phase points,

    .. math::

        \nu_\text{WPM} &= \frac{(N+1)(N-2m)}{2(N-m)}, \qquad
        \nu_\text{WFM} = \left[\frac{3(N-1)}{2m} - \frac{2(N-2)}{N}\right]
            \frac{4m^2}{4m^2+5}, \\
        \nu_\text{FFM} &= \frac{2(N-2)^2}{2.3N-4.9}\ (m=1), \quad
            \frac{5N^2}{4m(N+3m)}\ (m \ge 2), \qquad
        \nu_\text{RWFM} = \frac{N-2}{m(N-3)^2}\left[(N-1)^2 - 3m(N-1) + 4m^2\right].

    The noise type at each point is the one whose ADEV slope (-1, -1/2, 0, +1/2 for
    white PM, white FM = white noise, flicker FM = bias instability, random-walk FM =
    rate random walk) is nearest to the local slope of the estimated curve.

    Examples
    --------
    >>> import numpy as np
    >>> from accelcal.noise import allan
    >>> y = np.random.default_rng(1).normal(0.0, 0.01, size=(100_000, 3))  # 100 Hz
    >>> curve = allan(y, 100.0)
    >>> curve.adev.shape, float(curve.tau[0])
    ((16, 3), 0.01)
    >>> bool(np.all(curve.adev_low < curve.adev) and np.all(curve.adev < curve.adev_high))
    True
    """
    arr, squeeze = _as_samples(x)
    fs = _as_positive(fs, "fs")
    confidence = _as_confidence(confidence)
    m = _cluster_sizes(taus, arr.shape[0], fs)
    avar = _oavar(arr, m)
    return _curve(avar, m, arr.shape[0], fs, confidence, squeeze)


def _curve(avar: np.ndarray, m: np.ndarray, n: int, fs: float, confidence: float,
           squeeze: bool) -> AllanDeviation:
    """The frozen `AllanDeviation` of the (k, p) variances `avar` at cluster sizes `m`:
    deviations, noise types, EDF and intervals, read-only, 1-D again for a 1-D input."""
    adev = np.sqrt(avar)
    slope = _noise_slopes(adev, m)
    edf = _edf(n + 1, m[:, None], slope)
    low, high = _chi2_interval(avar, edf, confidence)

    def out(a: np.ndarray) -> np.ndarray:
        a = a[:, 0] if squeeze else a
        a.flags.writeable = False
        return a

    tau = m / fs
    n_clusters = n + 1 - 2 * m
    for a in (m, tau, n_clusters):
        a.flags.writeable = False
    return AllanDeviation(
        tau=tau,
        m=m,
        adev=out(adev),
        adev_low=out(low),
        adev_high=out(high),
        edf=out(edf),
        noise_slope=out(slope),
        n_clusters=n_clusters,
        fs=fs,
        n_samples=n,
        confidence=confidence,
    )


def _cluster_sizes(taus: Any, n: int, fs: float) -> np.ndarray:
    """The cluster sizes of `taus` for `n` samples at `fs` Hz: ascending, distinct, from 1
    to (n - 1) // 2; times outside that range are dropped with a warning."""
    m_max = (n - 1) // 2
    if isinstance(taus, str):
        if taus == "octave":
            m = 2 ** np.arange(int(math.log2(m_max)) + 1)
        elif taus == "decade":
            decades = 10 ** np.arange(int(math.log10(m_max)) + 1)
            m = (decades[:, None] * np.array([1, 2, 4])).ravel()
            m = m[m <= m_max]
        else:
            raise InputError(
                f"`taus` must be 'octave', 'decade' or an array of times in s, got {taus!r}"
            )
        return m.astype(np.int64)
    try:
        t = np.asarray(taus, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InputError(f"`taus` must be 'octave', 'decade' or an array of times: {exc}") from None
    if t.ndim != 1 or t.size == 0:
        raise InputError(f"`taus` must be a non-empty 1-D array of times, got shape {t.shape}")
    if not np.all(np.isfinite(t) & (t > 0)):
        raise InputError("`taus` must hold positive finite times in s")
    m = np.unique(np.round(t * fs)).astype(np.int64)
    keep = (m >= 1) & (m <= m_max)
    if not np.any(keep):
        raise InputError(
            f"`taus` must lie between 1/fs = {1 / fs:g} s and (n-1)//2/fs = {m_max / fs:g} s"
            f" for this recording, got {t.min():g} to {t.max():g} s"
        )
    if not np.all(keep):
        text = (f"{int(np.sum(~keep))} of the cluster times lie outside {1 / fs:g} to "
                f"{m_max / fs:g} s for this recording and were dropped")
        fix = f"keep `taus` within {1 / fs:g} to {m_max / fs:g} s"
        warnings.warn(Notice(text, kind="taus", fix=fix), AccelcalWarning, stacklevel=3)
    return m[keep]


# kernels (clean arrays, no checks) -----------------------------------------------------


def _oavar(y: np.ndarray, m: np.ndarray) -> np.ndarray:
    """Overlapping Allan variance, (k, p), of clean (n, p) samples, Eq. (11) of SP1065.

    One phase per axis (`_phase`), computed once and shared by every cluster size; as many
    axes at a time as there are kernel threads (that many phases held), and their
    (cluster size, axis) sums spread over the threads (numpy releases the GIL in its loops).
    Each sum is one sequential call, so the result does not depend on the thread count.
    """
    n, p = y.shape
    threads = kernel_threads()
    sums = np.empty((m.size, p))
    phases = np.empty((min(threads, p), n + 1))
    for a in range(0, p, threads):
        _group_sums(y, range(a, min(a + threads, p)), m, phases, sums, threads)
    mf = m.astype(float)[:, None]
    return sums / (2.0 * mf**2 * (n + 1 - 2 * mf))


def _group_sums(y: np.ndarray, cols: range, m: np.ndarray, phases: np.ndarray,
                sums: np.ndarray, threads: int) -> None:
    """The sums of squared second differences of the axes `cols` into `sums[:, cols]`.

    Their phases first (one thread per axis), then the work dealt round the threads: the
    cluster sizes up to a block long (`_near_sums`) a range of blocks at a time, each block
    read from memory once for all of them, and the longer ones one by one. Every sum is
    the correctly rounded sum (`math.fsum`) of the same per-block terms either way.
    """
    parallel = y.shape[0] >= _PARALLEL_SAMPLES
    in_parts(len(cols), lambda s, e: [_phase(y[:, cols[c]], phases[c]) for c in range(s, e)],
             parallel)
    near = int(np.searchsorted(m, _CHUNK, side="right"))  # m ascending
    blocks = -(-(phases.shape[1] - 2 * int(m[0])) // _CHUNK)
    terms = np.zeros((len(cols), near, blocks))
    edges = np.linspace(0, blocks, threads + 1).astype(int).tolist() if near else []
    jobs = [(c, -1, a, z) for c in range(len(cols)) for a, z in itertools.pairwise(edges)]
    jobs += [(c, i, 0, 0) for i in range(near, m.size) for c in range(len(cols))]

    def part(s: int, e: int) -> None:
        buf = np.empty(_CHUNK)
        for w in range(s, e):
            for c, i, a, z in jobs[w::threads]:
                if i < 0:
                    _near_sums(phases[c], m[:near].tolist(), terms[c], a, z, buf)
                else:
                    sums[i, cols[c]] = _sum_second_diff_sq(phases[c], int(m[i]), buf)

    in_parts(threads, part, parallel)
    for c, col in enumerate(cols):
        sums[:near, col] = [math.fsum(row) for row in terms[c]]


def _phase(col: np.ndarray, out: np.ndarray) -> None:
    """The phase of `col` ((n,), any strides) into `out` ((n + 1,)), in units of
    :math:`\\tau_0`: :math:`x_0 = 0,\\ x_j = \\sum_{i<j} (y_i - \\bar y)`. Removing the mean
    first keeps the float64 sums small: with a 1 g or 33,000-count offset they would grow
    to :math:`n \\bar y` and round off the second differences."""
    out[0] = 0.0
    np.subtract(col, col.mean(), out=out[1:])
    np.cumsum(out[1:], out=out[1:])


def _near_sums(phase: np.ndarray, m: list[int], out: np.ndarray, b0: int, b1: int,
               buf: np.ndarray) -> None:
    """Blocks `b0` to `b1` of the sums of every cluster size in `m` (ascending, none longer
    than a block) into `out[i, block]`: the block and the two after it stay in cache."""
    size = buf.size
    for b in range(b0, b1):
        start = b * size
        for i, mi in enumerate(m):
            length = phase.size - 2 * mi
            if start >= length:
                break
            out[i, b] = _block_sum(phase, mi, start, min(start + size, length), buf)


def _sum_second_diff_sq(phase: np.ndarray, m: int, buf: np.ndarray) -> float:
    """Sum of (x[j+2m] - 2 x[j+m] + x[j])^2 over j, block by block (`_block_sum`)."""
    length = phase.size - 2 * m
    return math.fsum(_block_sum(phase, m, start, min(start + buf.size, length), buf)
                     for start in range(0, length, buf.size))


def _block_sum(phase: np.ndarray, m: int, start: int, stop: int, buf: np.ndarray) -> float:
    """Sum of (x[j+2m] - 2 x[j+m] + x[j])^2 for j in [start, stop), in `buf` (no other
    temporaries). The squares are summed by einsum's own loop, not a BLAS dot: on long
    blocks OpenBLAS starts threads of its own, which spin against the kernel threads and a
    busy machine (10x slower measured on 2 shared cores)."""
    b = buf[: stop - start]
    np.subtract(phase[start + 2 * m : stop + 2 * m], phase[start + m : stop + m], out=b)
    b -= phase[start + m : stop + m]
    b += phase[start:stop]
    return float(np.einsum("i,i->", b, b))


def _noise_slopes(adev: np.ndarray, m: np.ndarray) -> np.ndarray:
    """Power-law noise slope (-1, -1/2, 0, 1/2) assumed at each point, like `adev`.

    The nearest to the local slope, made non-decreasing in tau: the log-log slope of a sum
    of power laws never decreases, so a noisy long-tau point cannot fall back to a steeper
    (and far more optimistic) noise type.
    """
    if m.size < 2:
        return np.full(adev.shape, -0.5)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.gradient(np.log(adev), np.log(m.astype(float)), axis=0)
    s = np.where(np.isfinite(s), s, -0.5)
    nearest = _NOISE_SLOPES[np.argmin(np.abs(s[..., None] - _NOISE_SLOPES), axis=-1)]
    return np.maximum.accumulate(nearest, axis=0)


def _edf(N: int, m: np.ndarray, slope: np.ndarray) -> np.ndarray:
    """Simple EDF of the overlapping Allan variance, SP1065 Table 5 (HAB1981)."""
    N = float(N)
    m = np.broadcast_to(m.astype(float), slope.shape)
    wpm = (N + 1) * (N - 2 * m) / (2 * (N - m))
    wfm = (3 * (N - 1) / (2 * m) - 2 * (N - 2) / N) * (4 * m**2 / (4 * m**2 + 5))
    ffm = np.where(m == 1, 2 * (N - 2) ** 2 / (2.3 * N - 4.9), 5 * N**2 / (4 * m * (N + 3 * m)))
    rwfm = (N - 2) / (m * (N - 3) ** 2) * ((N - 1) ** 2 - 3 * m * (N - 1) + 4 * m**2)
    edf = np.select([slope == -1.0, slope == -0.5, slope == 0.0], [wpm, wfm, ffm], rwfm)
    return np.maximum(edf, 1.0)


def _chi2_interval(
    avar: np.ndarray, edf: np.ndarray, confidence: float
) -> tuple[np.ndarray, np.ndarray]:
    """Chi-square interval of the deviation (SP1065 Sec. 5.3.3), with the chi-square
    quantile :math:`\\chi^2_q(\\nu) = 2 P^{-1}(\\nu/2, q)` (the inverse regularised lower
    incomplete gamma function, as `scipy.stats.chi2.ppf` computes it)."""
    lo_q = 2.0 * special.gammaincinv(edf / 2.0, 0.5 + confidence / 2.0)
    hi_q = 2.0 * special.gammaincinv(edf / 2.0, 0.5 - confidence / 2.0)
    return np.sqrt(avar * edf / lo_q), np.sqrt(avar * edf / hi_q)

