r"""Allan deviation of a still recording and the IEEE Std 952 noise readings.

The overlapping Allan variance of samples :math:`y_i` (any units, rate :math:`f_s`,
:math:`\tau_0 = 1/f_s`) at cluster time :math:`\tau = m \tau_0` is computed from the
integrated signal ("phase") :math:`x_0 = 0,\ x_{j} = \tau_0 \sum_{i<j} (y_i - \bar y)`,
:math:`j = 0 \dots n`:

.. math::

    \sigma^2(\tau) = \frac{1}{2 \tau^2 (n + 1 - 2m)}
        \sum_{j=0}^{n - 2m} \left(x_{j+2m} - 2 x_{j+m} + x_j\right)^2 ,

([SP1065]_ Eq. (11); removing the mean changes nothing but the rounding). A still
accelerometer's curve is read with the standard power-law model ([IEEE952]_ Annex C, Table C.1;
[ElSheimy2008]_ Table 1):

.. math::

    \sigma^2(\tau) = \frac{N^2}{\tau} + \frac{2 \ln 2}{\pi} B^2 + \frac{K^2 \tau}{3},

with :math:`N` the velocity random walk (white noise, slope -1/2, read at :math:`\tau = 1`
s), :math:`B` the bias instability (flicker noise, flat region at :math:`0.664\,B`) and
:math:`K` the rate random walk (slope +1/2, read at :math:`\tau = 3` s).

Units. With samples in `u` (g, m/s^2, counts), :math:`N` is in u/sqrt(Hz) = u sqrt(s), the
level of the *two-sided* power spectral density of IEEE 952, so the per-sample standard
deviation of white noise at rate :math:`f_s` is :math:`\sigma = N \sqrt{f_s}` (Kalibr's
"continuous-time noise density" follows the same convention). A datasheet that quotes a
one-sided density over :math:`0 \dots f_s/2` gives :math:`\sqrt 2\, N`. :math:`B` is in u,
:math:`K` in u/s/sqrt(Hz) = u/sqrt(s).

References
----------
.. [IEEE952] IEEE Std 952-1997, *IEEE Standard Specification Format Guide and Test Procedure
   for Single-Axis Interferometric Fiber Optic Gyros*, Annex C (Allan variance method).
.. [ElSheimy2008] N. El-Sheimy, H. Hou and X. Niu, "Analysis and modeling of inertial sensors
   using Allan variance", *IEEE Trans. Instrum. Meas.* 57(1), 140-149, 2008.
.. [SP1065] W. J. Riley, *Handbook of Frequency Stability Analysis*, NIST Special
   Publication 1065, 2008 (Eq. (11); EDF in Table 5, Sec. 5.3).
.. [HAB1981] D. A. Howe, D. W. Allan and J. A. Barnes, "Properties of signal sources and
   measurement methods", *Proc. 35th Annual Frequency Control Symposium*, 1981.
"""

from __future__ import annotations

import itertools
import math
import warnings
from dataclasses import dataclass, replace
from typing import Any, Literal

import numpy as np
import scipy.fft
from scipy import special  # not scipy.stats: its import alone outlasts an hour's analysis

from ._blocks import _threads, in_parts
from ._errors import AccelcalWarning, InputError, InsufficientDataError
from ._format import raw_name
from .model import STANDARD_GRAVITY
from .recording import Recording
from .still import StillPeriods, find_still

__all__ = [
    "BIAS_INSTABILITY_FACTOR",
    "AllanDeviation",
    "AxisNoise",
    "NoiseReport",
    "Reading",
    "allan",
    "characterise",
    "check_still",
    "noise_readings",
    "simulate_noise",
    "simulate_rest",
]

BIAS_INSTABILITY_FACTOR = math.sqrt(2.0 * math.log(2.0) / math.pi)  # 0.6643, IEEE 952 C.1
"""Flat Allan-deviation level of flicker noise per unit of bias instability B."""

_SLOPE_TOL = 0.1  # accepted |slope - target| beyond the slope's own 1-sigma uncertainty
_SIGNIFICANCE = 2.0  # features (an upturn, a rise) must be this many sigma above the noise
_MINIMUM_PRECISION = 0.15  # the ADEV minimum is sought where ADEV is known to 15 % (1 sigma)
_NOISE_SLOPES = np.array([-1.0, -0.5, 0.0, 0.5])  # white PM, white FM, flicker FM, RW FM
# correlation of ln(adev) at cluster sizes m and 2m, per noise type of _NOISE_SLOPES
# (measured on simulated octave curves: 0.4-0.5 white, 0.6-0.7 flicker, 0.88-0.9 random
# walk; white PM is taken like white FM); it decays as rho^|log2(m'/m)|
_NEIGHBOUR_CORRELATION = np.array([0.5, 0.5, 0.7, 0.9])
_CHUNK = 1 << 15  # second differences per block (256 kB, in cache)
_PARALLEL_SAMPLES = 1 << 16  # samples per axis from which the kernel threads share the work
_MAX_MOVING = 0.10  # check_still: refuse a span more than 10 % of which is not still
_TURN = 10.0  # check_still: a new pose when neighbouring still means differ by 10 thresholds

TauSpec = Literal["octave", "decade"]


# --------------------------------------------------------------------------------------
# result types
# --------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class AllanDeviation:
    """Overlapping Allan deviation with confidence intervals (made by `allan`).

    Attributes
    ----------
    tau : (k,) array, s
        Cluster times :math:`\\tau = m / f_s`.
    m : (k,) int array
        Cluster sizes in samples.
    adev : (k,) or (k, p) array, units of the input
        Overlapping Allan deviation; the shape follows the input ((n,) gives (k,)).
    adev_low, adev_high : arrays like `adev`
        Lower and upper bound of the `confidence` interval.
    edf : array like `adev`
        Equivalent degrees of freedom of each variance estimate.
    noise_slope : array like `adev`
        The log-log slope of the power-law noise assumed for the EDF at each point
        (-1, -1/2, 0 or +1/2).
    n_clusters : (k,) int array
        Number of overlapping second differences, :math:`n + 1 - 2m`.
    fs : float
        Sample rate, Hz.
    n_samples : int
        Samples per axis.
    confidence : float
        Probability content of the intervals (0.683 is 1 sigma).
    """

    tau: np.ndarray
    m: np.ndarray
    adev: np.ndarray
    adev_low: np.ndarray
    adev_high: np.ndarray
    edf: np.ndarray
    noise_slope: np.ndarray
    n_clusters: np.ndarray
    fs: float
    n_samples: int
    confidence: float

    @property
    def n_axes(self) -> int:
        """Number of axes (1 for a 1-D input)."""
        return 1 if self.adev.ndim == 1 else int(self.adev.shape[1])

    def axis(self, j: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Return ``(adev, adev_low, adev_high, edf)`` of axis `j`, each (k,)."""
        arrays = (self.adev, self.adev_low, self.adev_high, self.edf)
        if self.adev.ndim == 1:
            if j != 0:
                raise InputError(f"`j` must be 0 for a single-axis curve, got {j}")
            return arrays
        return tuple(a[:, j] for a in arrays)  # type: ignore[return-value]


@dataclass(frozen=True)
class Reading:
    """One noise reading with its uncertainty, or the reason it could not be read.

    Attributes
    ----------
    value : float or None
        The reading; None when the feature is not present in the curve.
    sigma : float or None
        Its 1-sigma uncertainty (from the Allan-deviation confidence intervals).
    low, high : float or None
        Its interval at the curve's confidence level.
    tau_min, tau_max : float or None
        The range of cluster times (s) the reading was taken from.
    reason : str or None
        Why the reading is not determined (None when it is).
    """

    value: float | None
    sigma: float | None = None
    low: float | None = None
    high: float | None = None
    tau_min: float | None = None
    tau_max: float | None = None
    reason: str | None = None

    @property
    def determined(self) -> bool:
        """True when the reading has a value."""
        return self.value is not None

    def scaled(self, factor: float) -> Reading:
        """The same reading multiplied by a positive `factor` (a change of units)."""
        if self.value is None:
            return self
        return Reading(
            self.value * factor,
            _mul(self.sigma, factor),
            _mul(self.low, factor),
            _mul(self.high, factor),
            self.tau_min,
            self.tau_max,
            None,
        )

    def to_dict(self) -> dict[str, float | str | None]:
        """JSON-ready dict of the fields."""
        return {
            "value": self.value,
            "sigma": self.sigma,
            "low": self.low,
            "high": self.high,
            "tau_min": self.tau_min,
            "tau_max": self.tau_max,
            "reason": self.reason,
        }


@dataclass(frozen=True)
class AxisNoise:
    """The IEEE Std 952 readings of one axis.

    Attributes
    ----------
    noise_density : Reading
        Velocity random walk :math:`N`, units/sqrt(Hz) (ADEV of the -1/2 line at 1 s).
    white_sigma : Reading
        Per-sample white-noise standard deviation at the recording's rate,
        :math:`N \\sqrt{f_s}`, units.
    bias_instability : Reading
        :math:`B` = flat minimum / 0.664, units.
    bias_instability_tau : float or None
        Cluster time of the minimum, s.
    random_walk : Reading
        Rate random walk :math:`K`, units/sqrt(s) (ADEV of the +1/2 line at 3 s).
    """

    noise_density: Reading
    white_sigma: Reading
    bias_instability: Reading
    bias_instability_tau: float | None
    random_walk: Reading


@dataclass(frozen=True, eq=False)
class NoiseReport:
    """Noise readings of every axis and the curve they were read from.

    Attributes
    ----------
    fs : float
        Sample rate, Hz.
    units : str
        Units of the samples (the readings carry units, units/sqrt(Hz), units/sqrt(s)).
    axes : dict of str to AxisNoise
        Readings per axis name.
    curve : AllanDeviation
        The Allan deviation the readings come from.
    """

    fs: float
    units: str
    axes: dict[str, AxisNoise]
    curve: AllanDeviation

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict (floats, strings, lists and None only)."""
        axes: dict[str, Any] = {}
        for j, (name, ax) in enumerate(self.axes.items()):
            adev, low, high, _ = self.curve.axis(j)
            readings = {
                "noise_density": ax.noise_density,
                "white_sigma": ax.white_sigma,
                "bias_instability": ax.bias_instability,
                "random_walk": ax.random_walk,
            }
            entry: dict[str, Any] = {key: r.value for key, r in readings.items()}
            entry["bias_instability_tau"] = ax.bias_instability_tau
            entry["tau"] = [float(t) for t in self.curve.tau]
            entry["adev"] = [float(v) for v in adev]
            entry["adev_low"] = [float(v) for v in low]
            entry["adev_high"] = [float(v) for v in high]
            entry["readings"] = {key: r.to_dict() for key, r in readings.items()}
            axes[name] = entry
        return {
            "fs": float(self.fs),
            "units": self.units,
            "confidence": float(self.curve.confidence),
            "n_samples": int(self.curve.n_samples),
            "axes": axes,
        }


# --------------------------------------------------------------------------------------
# front doors
# --------------------------------------------------------------------------------------


def allan(
    x: Any,
    fs: float,
    *,
    taus: TauSpec | Any = "octave",
    confidence: float = 0.683,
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
    n = arr.shape[0]
    m = _cluster_sizes(taus, n, fs)
    avar = _oavar(arr, m)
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


def noise_readings(
    curve: AllanDeviation,
    *,
    units: str = "raw units",
    axes: Any = None,
) -> NoiseReport:
    r"""Read velocity random walk, bias instability and rate random walk off a curve.

    Parameters
    ----------
    curve : AllanDeviation
        From `allan`.
    units : str, optional
        Units of the samples, carried into the report.
    axes : sequence of str, optional
        Axis names; default "x", "y", "z" (for up to three axes) or "axis0", ...

    Returns
    -------
    NoiseReport

    Notes
    -----
    Let :math:`s_j` be the local log-log slope of the curve (central differences) and
    :math:`u_j` its 1-sigma uncertainty from the intervals of the neighbouring points.

    * **N**: the points with :math:`|s_j + 1/2| \le 0.1 + u_j`, in the run (at least two
      consecutive points) that holds the best-determined point. The level of the -1/2 line
      through them is fitted in log space and read at :math:`\tau = 1` s,
      :math:`\ln N = \sum_j w_j (\ln\hat\sigma_j + \tfrac12 \ln\tau_j)`, by generalised
      least squares: the points share the data, so :math:`\ln\hat\sigma_j` are correlated,
      modelled as :math:`C_{jl} = u_j u_l \rho^{|\log_2(m_l/m_j)|}` with :math:`u_j` the
      1-sigma of :math:`\ln\hat\sigma_j` from its interval and :math:`\rho` = 0.5 (white),
      0.7 (flicker), 0.9 (random walk), the octave-neighbour correlations measured on
      simulated curves. The weights :math:`w \propto C^{-1}\mathbf 1` are clipped at zero
      and the 1-sigma of the reading is :math:`\sqrt{w^\top C w}` (relative).
    * **B**: the minimum :math:`\hat\sigma_\text{min}` of the curve (among the points
      whose ADEV is known to 15 %, 1 sigma, i.e. EDF of about 22 or more: the last few
      points are too noisy, and biased low for flicker noise, to place it) divided by
      :math:`\sqrt{2\ln2/\pi} = 0.664`, provided the curve has stopped falling: some later
      point lies :math:`2\sigma` above the -1/2 line through the minimum (or the minimum is
      the first point and the curve starts flat, or it is the last of those points, the two
      before lie within :math:`2\sigma` of it and it lies :math:`2\sigma` above the -1/2
      line of N: a flat region that runs to the end of the well-determined points). Picking
      a minimum of noisy points biases the reading slightly low.
    * **K**: as N with slope +1/2 on the points from the minimum on, read at
      :math:`\tau = 3` s (:math:`K = \hat\sigma \sqrt{3/\tau}`), provided the curve rises
      :math:`2\sigma` above its minimum there.

    The intervals cover the statistical error only, not the bias of a slope line read where
    another noise term still contributes.

    Examples
    --------
    >>> from accelcal.noise import allan, noise_readings, simulate_noise
    >>> y = simulate_noise(200_000, 100.0, white=1e-3, rng=7)
    >>> nd = noise_readings(allan(y, 100.0)).axes["x"].noise_density
    >>> round(nd.value, 4), nd.tau_min, nd.high / nd.low < 1.01
    (0.001, 0.01, True)
    """
    if not isinstance(curve, AllanDeviation):
        raise InputError(
            f"`curve` must be an AllanDeviation (from accelcal.noise.allan), got "
            f"{type(curve).__name__}"
        )
    names = _axis_names(axes, curve.n_axes)
    z = float(special.ndtri(0.5 + curve.confidence / 2.0))  # the normal quantile
    result: dict[str, AxisNoise] = {}
    for j, name in enumerate(names):
        adev, low, high, _ = curve.axis(j)
        kind = curve.noise_slope if curve.adev.ndim == 1 else curve.noise_slope[:, j]
        result[name] = _read_axis(np.asarray(curve.tau), adev, low, high, kind, z, curve.fs)
    return NoiseReport(fs=curve.fs, units=str(units), axes=result, curve=curve)


def characterise(
    x: Any,
    fs: float,
    *,
    units: str = "raw units",
    taus: TauSpec | Any = "octave",
    confidence: float = 0.683,
    axes: Any = None,
) -> NoiseReport:
    """Allan deviation and IEEE Std 952 noise readings of a still recording.

    The front door of ``accelcal noise``: `allan` followed by `noise_readings`.

    Parameters
    ----------
    x : (n,) or (n, p) array_like, any units
        Samples of a sensor at rest.
    fs : float
        Sample rate, Hz.
    units : str, optional
        Units of `x` (for the report).
    taus : {"octave", "decade"} or array_like of float, s
        Cluster times, as in `allan`.
    confidence : float, optional
        Probability content of the intervals.
    axes : sequence of str, optional
        Axis names, as in `noise_readings`.

    Returns
    -------
    NoiseReport

    Examples
    --------
    >>> from accelcal.noise import characterise, simulate_noise
    >>> y = simulate_noise(100_000, 100.0, white=2e-4, random_walk=1e-5, n_axes=3, rng=3)
    >>> report = characterise(y, 100.0, units="g")
    >>> sorted(report.axes), round(report.axes["z"].noise_density.value, 5)
    (['x', 'y', 'z'], 0.0002)
    >>> sorted(report.to_dict())
    ['axes', 'confidence', 'fs', 'n_samples', 'units']
    """
    curve = allan(x, fs, taus=taus, confidence=confidence)
    return noise_readings(curve, units=units, axes=axes)


def check_still(
    rec: Recording,
    *,
    window: float = 1.0,
    threshold: float | None = None,
    min_duration: float = 2.0,
    times: Any = None,
) -> StillPeriods:
    """Refuse a recording that is not one still stretch; warn when a small part moves.

    The Allan deviation reads noise only when nothing else moves the signal: a pose change
    is a step of up to 1 g and a few seconds of handling outweigh hours of noise at long
    cluster times. The still periods of `rec` are found as `accelcal.still.find_still`
    finds them (with `window`, `threshold`, `min_duration`); the samples outside every
    period are *moving*.
    The recording is refused when

    * it is shorter than `window` or `min_duration` (nothing to check it with),
    * no still period is found,
    * more than 10 % of its samples are moving, or
    * two consecutive still periods differ in mean by more than 10 thresholds on an axis
      (the sensor was turned: a new pose; a slow drift splits a period into pieces that
      differ by about 2-4 thresholds).

    Otherwise, when more than `window` seconds are moving, an `AccelcalWarning` says how
    much and where. The messages name the still periods and suggest ``--start``/``--stop``.

    Parameters
    ----------
    rec : Recording
        The samples to analyse, raw units.
    window, threshold, min_duration
        As in `accelcal.still.find_still` (s, raw units, s).
    times : (n,) array_like of float, s, optional
        Time of each sample for the messages, s from the start of the whole recording;
        default ``arange(n) / fs``.

    Returns
    -------
    StillPeriods
        The still periods found.

    Raises
    ------
    InsufficientDataError
        When the recording is refused (the message says why and which stretch to take).

    Examples
    --------
    >>> from accelcal.noise import check_still, simulate_rest
    >>> rec = simulate_rest(0.1, 100.0, rng=2)
    >>> len(check_still(rec))
    1
    """
    n = len(rec)
    t = np.arange(n) / rec.fs if times is None else np.asarray(times, dtype=float)
    span = _Span(t, rec.fs)
    if n / rec.fs < max(window, min_duration):
        raise InsufficientDataError(
            f"the span {span.text(0, n)} lasts {n / rec.fs:.3g} s: too short to check that the "
            f"sensor is still ({window:g}-s windows, still periods of {min_duration:g} s or "
            "more); give a longer span")
    periods = find_still(rec, window=window, threshold=threshold, min_duration=min_duration)
    if len(periods) == 0:
        units = raw_name(periods.units)
        raise InsufficientDataError(
            f"the span {span.text(0, n)} holds no still period (threshold "
            f"{periods.threshold:.3g} {units}): the sensor moves throughout, and the Allan "
            "deviation needs it at rest; record it lying still, or give --threshold (raw "
            "units) if it is this noisy at rest")
    moving = n - int(periods.n.sum())
    step = np.abs(np.diff(periods.mean, axis=0)).max(axis=1, initial=0.0)
    turned = np.flatnonzero(step > _TURN * periods.threshold)
    if moving > _MAX_MOVING * n or turned.size:
        raise InsufficientDataError(span.refusal(periods, moving / n, turned))
    if moving / rec.fs > window:
        warnings.warn(
            f"{moving / rec.fs:.3g} s of the span {span.text(0, n)} ({100 * moving / n:.2g} %) "
            f"is not still ({span.gaps(periods)}): the readings include that motion; to leave "
            f"it out analyse one still stretch, {span.hint(periods)}",
            AccelcalWarning, stacklevel=2)
    return periods


@dataclass(frozen=True, eq=False)
class _Span:
    """Sample indices to times (s from the start of the recording) for `check_still`."""

    t: np.ndarray
    fs: float

    def at(self, i: Any) -> float:
        """Time of sample `i`; one past the last sample for ``i == n``."""
        i = int(i)
        return float(self.t[i]) if i < len(self.t) else float(self.t[-1]) + 1.0 / self.fs

    def text(self, i: Any, j: Any) -> str:
        return f"{self.at(i):.2f}-{self.at(j):.2f} s"

    def refusal(self, p: StillPeriods, moving: float, turned: np.ndarray) -> str:
        """Why the span is not one still stretch (`moving`: the fraction not still;
        `turned`: the periods after which the sensor turns)."""
        why = [f"{len(p)} still periods cover only {100 * (1 - moving):.0f} % of it"
               ] if moving > _MAX_MOVING else []
        if turned.size:
            why.append(f"the sensor turns between the still periods ending at "
                       f"{self.at(p.stop[turned[0]]):.2f} s and starting at "
                       f"{self.at(p.start[turned[0] + 1]):.2f} s")
        return (f"the span {self.text(0, len(self.t))} is not one still stretch: "
                f"{' and '.join(why)}; the Allan deviation needs the sensor at rest throughout: "
                f"analyse one still stretch, {self.hint(p)}")

    def hint(self, p: StillPeriods) -> str:
        """--start/--stop around the longest still period, and the next longest two."""
        order = np.argsort(-p.n, kind="stable")
        k = int(order[0])
        a = math.floor(self.at(p.start[k]) * 100) / 100
        b = math.ceil(self.at(p.stop[k]) * 100) / 100
        text = f"e.g. --start {a:.2f} --stop {b:.2f}"
        if len(p) == 1:
            return text + " (the still period found)"
        others = ", ".join(self.text(p.start[o], p.stop[o]) for o in order[1:3])
        return text + f" (the longest of {len(p)} still periods; others: {others})"

    def gaps(self, p: StillPeriods) -> str:
        """The longest three moving stretches between and around the periods, in time order."""
        a = np.r_[0, p.stop]
        b = np.r_[p.start, len(self.t)]
        keep = np.flatnonzero(b > a)
        keep = np.sort(keep[np.argsort(a[keep] - b[keep], kind="stable")[:3]])
        more = "" if len(np.flatnonzero(b > a)) <= 3 else ", ..."
        return "at " + ", ".join(self.text(a[g], b[g]) for g in keep) + more


def simulate_noise(
    n: int,
    fs: float,
    *,
    white: float = 0.0,
    flicker: float = 0.0,
    random_walk: float = 0.0,
    n_axes: int | None = None,
    rng: np.random.Generator | int | None = None,
) -> np.ndarray:
    r"""Coloured noise of known IEEE Std 952 coefficients N, B and K.

    Parameters
    ----------
    n : int
        Number of samples.
    fs : float
        Sample rate, Hz.
    white : float, optional
        Velocity random walk :math:`N`, units/sqrt(Hz): samples of standard deviation
        :math:`N\sqrt{f_s}`, so :math:`\sigma^2(\tau) = N^2/\tau` exactly.
    flicker : float, optional
        Bias instability :math:`B`, units: noise of one-sided spectral density
        :math:`S(f) = B^2/(\pi f)` (the two-sided :math:`B^2/(2\pi f)` of [IEEE952]_) for
        :math:`1/T \lesssim f \le f_s/2`, made by shaping white noise in the Fourier domain.
        Its Allan deviation is flat at :math:`\sqrt{2\ln 2/\pi}\,B = 0.664\,B` for
        :math:`\tau_0 \ll \tau \ll T` (it falls off as :math:`\tau` nears the record
        length :math:`T`, which holds no lower frequencies).
    random_walk : float, optional
        Rate random walk :math:`K`, units/sqrt(s): each sample is the mean, over its
        sample interval, of a Wiener process of diffusion :math:`K^2`, so
        :math:`\sigma^2(\tau) = K^2\tau/3` exactly.
    n_axes : int, optional
        With an integer, return (n, n_axes) independent columns; default (n,).
    rng : numpy.random.Generator, int or None
        Random source or seed (no global state is used). The three components come from
        independent streams, so switching one on leaves the others unchanged.

    Returns
    -------
    (n,) or (n, n_axes) array, units
        Zero-mean noise.

    Examples
    --------
    >>> from accelcal.noise import simulate_noise
    >>> y = simulate_noise(10_000, 50.0, white=1e-3, flicker=1e-4, n_axes=3, rng=0)
    >>> y.shape
    (10000, 3)
    """
    n = _as_count(n, "n", minimum=1)
    fs = _as_positive(fs, "fs")
    white = _as_nonnegative(white, "white")
    flicker = _as_nonnegative(flicker, "flicker")
    random_walk = _as_nonnegative(random_walk, "random_walk")
    p = 1 if n_axes is None else _as_count(n_axes, "n_axes", minimum=1)
    gen = _as_rng(rng)
    seeds = gen.integers(0, 2**63 - 1, size=3)
    shape = (n, p)
    y = np.zeros(shape)
    if white > 0.0:
        y += white * math.sqrt(fs) * np.random.default_rng(seeds[0]).standard_normal(shape)
    if flicker > 0.0:
        y += _flicker(n, p, fs, flicker, np.random.default_rng(seeds[1]))
    if random_walk > 0.0:
        y += _random_walk(n, p, fs, random_walk, np.random.default_rng(seeds[2]))
    return y[:, 0] if n_axes is None else y


def simulate_rest(
    hours: float,
    fs: float = 100.0,
    *,
    white: float = 100e-6,
    flicker: float = 50e-6,
    random_walk: float = 0.0,
    units: str = "g",
    up: str = "+z",
    rng: np.random.Generator | int | None = None,
) -> Recording:
    r"""A recording of an accelerometer lying at rest, with noise of known N, B and K.

    Gravity along one axis plus the three-axis noise of `simulate_noise`: what
    ``accelcal noise`` reads its coefficients back from.

    Parameters
    ----------
    hours : float
        Length, hours.
    fs : float, optional
        Sample rate, Hz.
    white, flicker, random_walk : float, optional
        Velocity random walk :math:`N` in g/sqrt(Hz), bias instability :math:`B` in g and
        rate random walk :math:`K` in g/sqrt(s), on every axis (see `simulate_noise`);
        always in g, converted when `units` is m/s^2. The defaults, 100 ug/sqrt(Hz) and
        50 ug, are a good consumer MEMS accelerometer.
    units : {"g", "m/s^2"}, optional
        Units of the samples.
    up : {"+x", "-x", "+y", "-y", "+z", "-z"}, optional
        The axis that points up (reads +1 g).
    rng : numpy.random.Generator, int or None
        Random source or seed.

    Returns
    -------
    Recording
        (n, 3) samples in `units`, n = round(hours * 3600 * fs), no time column; its
        `metadata` holds the truth in the samples' units: ``noise_density``,
        ``bias_instability``, ``random_walk`` and ``up``.

    Examples
    --------
    >>> from accelcal.noise import characterise, simulate_rest
    >>> rec = simulate_rest(0.5, 100.0, flicker=0.0, rng=4)
    >>> rec.acc.shape, rec.units, rec.metadata["noise_density"]
    ((180000, 3), 'g', 0.0001)
    >>> round(characterise(rec.acc, rec.fs).axes["z"].noise_density.value, 5)
    0.0001
    """
    hours = _as_positive(hours, "hours")
    fs = _as_positive(fs, "fs")
    scale = {"g": 1.0, "m/s^2": STANDARD_GRAVITY}.get(units) if isinstance(units, str) else None
    if scale is None:
        raise InputError(f"`units` must be 'g' or 'm/s^2', got {units!r}")
    axis = _POSE_AXES.get(up) if isinstance(up, str) else None
    if axis is None:
        raise InputError(f"`up` must be one of {', '.join(_POSE_AXES)}, got {up!r}")
    n = round(hours * 3600.0 * fs)
    if n < 3:
        raise InputError(f"`hours` * 3600 * `fs` must give at least 3 samples, got {n}")
    truth = {"noise_density": _as_nonnegative(white, "white") * scale,
             "bias_instability": _as_nonnegative(flicker, "flicker") * scale,
             "random_walk": _as_nonnegative(random_walk, "random_walk") * scale}
    acc = simulate_noise(n, fs, white=truth["noise_density"], flicker=truth["bias_instability"],
                         random_walk=truth["random_walk"], n_axes=3, rng=rng)
    acc[:, axis[0]] += axis[1] * scale
    return Recording(acc, fs, units, metadata={**truth, "up": up, "source": "simulate_rest"})


_POSE_AXES = {"+x": (0, 1.0), "-x": (0, -1.0), "+y": (1, 1.0), "-y": (1, -1.0),
              "+z": (2, 1.0), "-z": (2, -1.0)}


# --------------------------------------------------------------------------------------
# validation helpers
# --------------------------------------------------------------------------------------


def _as_samples(x: Any) -> tuple[np.ndarray, bool]:
    """(n, p) float array of `x` and whether `x` was 1-D."""
    try:
        arr = np.asarray(x, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InputError(f"`x` must be an (n,) or (n, p) array of numbers: {exc}") from None
    one_d = arr.ndim == 1
    if one_d:
        arr = arr[:, None]
    if arr.ndim != 2:
        raise InputError(f"`x` must be an (n,) or (n, p) array, got shape {arr.shape}")
    n, p = arr.shape
    if p == 0:
        raise InputError("`x` must have at least one column, got shape (n, 0)")
    if n < p:
        raise InputError(
            f"`x` must be (n, p) with samples in rows, got shape {arr.shape}: pass x.T"
        )
    if n < 3:
        raise InputError(f"`x` must hold at least 3 samples per axis, got {n}")
    if not np.all(np.isfinite(arr)):
        raise InputError("`x` holds a NaN or infinite value: drop or fill those samples first")
    return arr, one_d


def _as_positive(value: Any, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise InputError(f"`{name}` must be a positive number, got {value!r}")
    v = float(value)
    if not (math.isfinite(v) and v > 0.0):
        raise InputError(f"`{name}` must be positive, got {value!r}")
    return v


def _as_nonnegative(value: Any, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise InputError(f"`{name}` must be a non-negative number, got {value!r}")
    v = float(value)
    if not (math.isfinite(v) and v >= 0.0):
        raise InputError(f"`{name}` must be non-negative and finite, got {value!r}")
    return v


def _as_count(value: Any, name: str, *, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise InputError(f"`{name}` must be an integer, got {value!r}")
    if value < minimum:
        raise InputError(f"`{name}` must be at least {minimum}, got {value}")
    return int(value)


def _as_confidence(value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise InputError(f"`confidence` must be a number in (0, 1), got {value!r}")
    v = float(value)
    if not 0.0 < v < 1.0:
        raise InputError(f"`confidence` must lie in (0, 1), got {value!r}")
    return v


def _as_rng(rng: Any) -> np.random.Generator:
    if isinstance(rng, np.random.Generator):
        return rng
    if rng is None or (isinstance(rng, (int, np.integer)) and not isinstance(rng, bool)):
        if rng is not None and rng < 0:
            raise InputError(f"`rng` must be a non-negative seed, got {rng}")
        return np.random.default_rng(rng)
    raise InputError(f"`rng` must be a numpy Generator, an int seed or None, got {rng!r}")


def _axis_names(axes: Any, p: int) -> list[str]:
    if axes is None:
        return list("xyz"[:p]) if p <= 3 else [f"axis{j}" for j in range(p)]
    if isinstance(axes, str):
        axes = list(axes) if len(axes) == p else [axes]
    names = [str(a) for a in axes]
    if len(names) != p or len(set(names)) != p:
        raise InputError(f"`axes` must give {p} distinct names, got {names!r}")
    return names


def _cluster_sizes(taus: Any, n: int, fs: float) -> np.ndarray:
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
        warnings.warn(
            f"{int(np.sum(~keep))} of the cluster times lie outside {1 / fs:g} to "
            f"{m_max / fs:g} s for this recording and were dropped",
            AccelcalWarning,
            stacklevel=3,
        )
    return m[keep]


# --------------------------------------------------------------------------------------
# kernels (clean arrays, no checks)
# --------------------------------------------------------------------------------------


def _oavar(y: np.ndarray, m: np.ndarray) -> np.ndarray:
    """Overlapping Allan variance, (k, p), of clean (n, p) samples, Eq. (11) of SP1065.

    One phase per axis (`_phase`), computed once and shared by every cluster size; as many
    axes at a time as there are kernel threads (that many phases held), and their
    (cluster size, axis) sums spread over the threads (numpy releases the GIL in its loops).
    Each sum is one sequential call, so the result does not depend on the thread count.
    """
    n, p = y.shape
    threads = _threads()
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


def _flicker(n: int, p: int, fs: float, b: float, rng: np.random.Generator) -> np.ndarray:
    """Flicker noise of one-sided PSD B^2/(pi f) by Fourier shaping of white noise."""
    length = scipy.fft.next_fast_len(2 * n, real=True)  # padding: no wrap-around
    f = np.fft.rfftfreq(length, d=1.0 / fs)
    gain = np.zeros_like(f)
    # unit white noise has one-sided PSD 2/fs; scale it to B^2 / (pi f)
    gain[1:] = np.sqrt(b**2 / (math.pi * f[1:]) * fs / 2.0)
    white = rng.standard_normal((length, p))
    spec = scipy.fft.rfft(white, axis=0) * gain[:, None]
    y = scipy.fft.irfft(spec, n=length, axis=0)[:n]
    return y - y.mean(axis=0)


def _random_walk(n: int, p: int, fs: float, k: float, rng: np.random.Generator) -> np.ndarray:
    """Interval means of a Wiener process of diffusion K^2 (exact sigma^2 = K^2 tau / 3)."""
    dt = 1.0 / fs
    step = k * math.sqrt(dt) * rng.standard_normal((n, p))
    bridge = k * math.sqrt(dt / 12.0) * rng.standard_normal((n, p))
    level = np.cumsum(step, axis=0) - step  # W at the start of each interval
    return level + 0.5 * step + bridge


# --------------------------------------------------------------------------------------
# readings
# --------------------------------------------------------------------------------------


def _read_axis(
    tau: np.ndarray,
    adev: np.ndarray,
    low: np.ndarray,
    high: np.ndarray,
    kind: np.ndarray,
    z: float,
    fs: float,
) -> AxisNoise:
    if tau.size < 3:
        why = f"the curve has {tau.size} cluster times; at least 3 are needed"
        return _undetermined(why)
    if not np.all(adev > 0):
        return _undetermined("the Allan deviation is zero at some cluster time (constant signal)")
    c = _Curve(
        tau=tau,
        lt=np.log(tau),
        la=np.log(adev),
        dlo=np.log(adev) - np.log(low),
        dhi=np.log(high) - np.log(adev),
        rho=_NEIGHBOUR_CORRELATION[np.searchsorted(_NOISE_SLOPES, kind)],
        z=z,
    )
    nd = _line_reading(c, -0.5, 1.0, start=0)
    white = nd.scaled(math.sqrt(fs)) if nd.determined else Reading(None, reason=nd.reason)
    precise = c.sl <= _MINIMUM_PRECISION
    if not np.any(precise):
        why = f"no cluster time has its ADEV known to {_MINIMUM_PRECISION:.0%} (record longer)"
        return AxisNoise(nd, white, Reading(None, reason=why), None, Reading(None, reason=why))
    i_min = int(np.argmin(np.where(precise, c.la, np.inf)))
    bi, bi_tau = _bias_instability(c, i_min, int(np.flatnonzero(precise)[-1]), nd)
    rw = _line_reading(c, 0.5, 3.0, start=i_min)
    if rw.determined:
        j = _tau_index(c.lt, rw.tau_max)
        if not c.la[j] - c.la[i_min] > _SIGNIFICANCE * math.hypot(c.sl[j], c.sl[i_min]):
            rw = Reading(
                None,
                reason="the curve does not rise significantly above its minimum: "
                "no rate random walk within the recording (record longer)",
            )
    return AxisNoise(nd, white, bi, bi_tau, rw)


@dataclass(frozen=True, eq=False)
class _Curve:
    """One axis in log space: ln tau, ln adev and the log distances to the bounds."""

    tau: np.ndarray
    lt: np.ndarray
    la: np.ndarray
    dlo: np.ndarray
    dhi: np.ndarray
    rho: np.ndarray
    z: float

    @property
    def sl(self) -> np.ndarray:
        """1-sigma of ln(adev)."""
        return (self.dlo + self.dhi) / (2.0 * self.z)

    @property
    def slope(self) -> np.ndarray:
        """Local log-log slope (central differences)."""
        return np.gradient(self.la, self.lt)

    @property
    def slope_sd(self) -> np.ndarray:
        """1-sigma of `slope`, neighbours treated as independent."""
        k = self.la.size
        lo = np.r_[0, np.arange(k - 1)]
        hi = np.r_[np.arange(1, k), k - 1]
        return np.hypot(self.sl[lo], self.sl[hi]) / (self.lt[hi] - self.lt[lo])

    def covariance(self, run: slice) -> np.ndarray:
        """Model covariance of ln(adev) over `run` (AR(1) in log2 of the cluster size)."""
        sl = self.sl[run]
        lag = np.abs(self.lt[run, None] - self.lt[None, run]) / math.log(2.0)
        rho = np.maximum(self.rho[run, None], self.rho[None, run])
        return sl[:, None] * sl[None, :] * rho**lag

    def reading(self, value: float, run: slice, w: np.ndarray) -> Reading:
        """A reading of `value`, the mean of ln-levels on `run` with weights `w` (sum 1).

        Its 1-sigma in log space is :math:`\\sqrt{w^\\top C w}`; the interval keeps the
        asymmetry of the chi-square intervals of the points.
        """
        s = math.sqrt(max(float(w @ self.covariance(run) @ w), 0.0))
        a = np.abs(w)
        scale = s / float(a @ self.sl[run])
        return Reading(
            value=value,
            sigma=value * s,
            low=value * math.exp(-scale * float(a @ self.dlo[run])),
            high=value * math.exp(scale * float(a @ self.dhi[run])),
            tau_min=float(self.tau[run.start]),
            tau_max=float(self.tau[run.stop - 1]),
        )


def _undetermined(why: str) -> AxisNoise:
    return AxisNoise(
        Reading(None, reason=why),
        Reading(None, reason=why),
        Reading(None, reason=why),
        None,
        Reading(None, reason=why),
    )


def _tau_index(lt: np.ndarray, tau: float | None) -> int:
    return int(np.argmin(np.abs(lt - math.log(tau or 1.0))))


def _line_reading(c: _Curve, target: float, tau_read: float, *, start: int) -> Reading:
    """Fit a line of slope `target` where the curve has it; read it at `tau_read`."""
    ok = np.abs(c.slope - target) <= _SLOPE_TOL + c.slope_sd
    ok[:start] = False
    runs = [r for r in _runs(ok) if r.stop - r.start >= 2]
    if not runs:
        return Reading(
            None,
            reason=f"no range of at least two cluster times where the slope is {target:+g}"
            + (" after the minimum (record longer)" if target > 0 else ""),
        )
    sl = c.sl
    run = min(runs, key=lambda r: float(sl[r].min()))
    # generalised least squares for the level of a line of fixed slope
    cov = c.covariance(run)
    w = np.clip(np.linalg.solve(cov, np.ones(cov.shape[0])), 0.0, None)
    w /= w.sum()
    level = c.la[run] + target * (math.log(tau_read) - c.lt[run])  # ln of the reading
    value = math.exp(float(w @ level))
    return c.reading(value, run, w)


def _bias_instability(c: _Curve, i: int, last: int, nd: Reading) -> tuple[Reading, float | None]:
    """Flat minimum / 0.664, if the curve has stopped falling at its minimum `i`.

    `last` is the longest cluster time whose ADEV is known well enough to hold the minimum.
    """
    tau_i = float(c.tau[i])
    sl = c.sl
    if i == last and not _ends_flat(c, i, nd):
        why = (
            f"the curve is still falling at the longest cluster time with a well-determined "
            f"ADEV ({tau_i:g} s): no flat region within the recording (record longer)"
        )
        return Reading(None, reason=why), None
    if i == 0 and not abs(c.slope[0]) <= _SLOPE_TOL + c.slope_sd[0]:
        why = "the curve rises from the shortest cluster time: no flat region"
        return Reading(None, reason=why), None
    if i > 0 and not _left_white_line(c, i, nd):
        why = (
            "the curve does not leave the -1/2 slope significantly at its minimum "
            f"({tau_i:g} s): no flat region within the recording (record longer)"
        )
        return Reading(None, reason=why), None
    same = np.abs(c.la - c.la[i]) <= _SIGNIFICANCE * np.hypot(sl, sl[i])
    run = next(r for r in _runs(same) if r.start <= i < r.stop)
    value = math.exp(c.la[i]) / BIAS_INSTABILITY_FACTOR  # IEEE 952 Table C.1
    point = c.reading(value, slice(i, i + 1), np.ones(1))
    tau_min, tau_max = float(c.tau[run.start]), float(c.tau[run.stop - 1])
    return replace(point, tau_min=tau_min, tau_max=tau_max), tau_i


def _ends_flat(c: _Curve, i: int, nd: Reading) -> bool:
    """Whether a minimum `i` at the last well-determined point closes a flat region: the
    two points before lie within 2 sigma of its level, and it lies significantly above the
    -1/2 line (a still-falling white curve is an octave's factor sqrt(2) higher per point)."""
    if i < 2:
        return False
    near = np.abs(c.la[i - 2 : i] - c.la[i]) <= _SIGNIFICANCE * np.hypot(c.sl[i - 2 : i], c.sl[i])
    return bool(np.all(near)) and _left_white_line(c, i, nd)


def _left_white_line(c: _Curve, i: int, nd: Reading) -> bool:
    """Whether point `i` (or a later one) lies significantly above the -1/2 line."""
    sl = c.sl
    if nd.value is not None and nd.sigma is not None:
        excess = c.la[i] - (math.log(nd.value) - 0.5 * c.lt[i])
        if excess > _SIGNIFICANCE * math.hypot(sl[i], nd.sigma / nd.value):
            return True
    later = np.arange(i + 1, c.la.size)
    excess_later = c.la[later] - (c.la[i] - 0.5 * (c.lt[later] - c.lt[i]))
    return bool(np.any(excess_later > _SIGNIFICANCE * np.hypot(sl[later], sl[i])))


def _runs(mask: np.ndarray) -> list[slice]:
    """Slices of the runs of True in a 1-D boolean mask."""
    edges = np.flatnonzero(np.diff(np.r_[0, mask.astype(np.int8), 0]))
    return [slice(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2], strict=True)]


def _mul(v: float | None, factor: float) -> float | None:
    return None if v is None else v * factor
