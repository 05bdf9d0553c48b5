r"""The IEEE Std 952 readings of an Allan-deviation curve: velocity random walk N, bias
instability B and rate random walk K, each with its uncertainty or the reason it is not
there; `characterise` is `allan` followed by `noise_readings`.

Each axis is read in log space (`_Curve`): a line of fixed slope fitted by generalised
least squares where the curve has that slope (`_line_reading`), and the flat minimum
where the curve has stopped falling (`_bias_instability`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from scipy import special

from .._errors import InputError
from ._allan import _NOISE_SLOPES, TauSpec, allan
from ._results import AllanDeviation, AxisNoise, NoiseReport, Reading
from ._validate import _axis_names

__all__ = ["BIAS_INSTABILITY_FACTOR", "characterise", "noise_readings"]

BIAS_INSTABILITY_FACTOR = math.sqrt(2.0 * math.log(2.0) / math.pi)  # 0.6643, IEEE 952 C.1
"""Flat Allan-deviation level of flicker noise per unit of bias instability B."""

_SLOPE_TOL = 0.1  # accepted |slope - target| beyond the slope's own 1-sigma uncertainty
_SIGNIFICANCE = 2.0  # features (an upturn, a rise) must be this many sigma above the noise
_MINIMUM_PRECISION = 0.15  # the ADEV minimum is sought where ADEV is known to 15 % (1 sigma)
# correlation of ln(adev) at cluster sizes m and 2m, per noise type of _NOISE_SLOPES
# (measured on simulated octave curves: 0.4-0.5 white, 0.6-0.7 flicker, 0.88-0.9 random
# walk; white PM is taken like white FM); it decays as rho^|log2(m'/m)|
_NEIGHBOUR_CORRELATION = np.array([0.5, 0.5, 0.7, 0.9])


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
    * **Bound on K** (`AxisNoise.random_walk_bound`, on every curve): each term of the
      power-law model is non-negative, so at every cluster time
      :math:`K^2 \tau / 3 \le \sigma^2(\tau)`: the +1/2 line through the curve's last
      point, read at 3 s, bounds K. :math:`\sigma/\sqrt\tau` falls along white noise
      (slope -1/2) and flicker (0) and is flat along the +1/2 line, so the longest cluster
      time :math:`\tau_{max}` gives the tightest bound the recording supports. That point
      rests on one or two clusters (EDF :math:`\nu` about 1-2), and a random walk's
      estimate there falls below the truth more often than not, so the bound takes the
      one-sided 95 % upper confidence limit of :math:`\sigma(\tau_{max})`:

      .. math::

          K \le K_{max} = \hat\sigma(\tau_{max}) \sqrt{\frac{\nu}{\chi^2_{0.05}(\nu)}}
              \sqrt{\frac{3}{\tau_{max}}} .

      Where K is not determined (the curve does not rise yet), a filter that takes
      :math:`K_{max}` over-states the random walk, the conservative side (on simulated
      white noise with a random walk at the edge of detection, 1-2 in 40 recordings fall
      below the truth, against 23-27 in 40 for :math:`\hat\sigma(\tau_{max})` itself).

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
    tau = np.asarray(curve.tau)
    for j, name in enumerate(names):
        adev, low, high, edf = curve.axis(j)
        kind = curve.noise_slope if curve.adev.ndim == 1 else curve.noise_slope[:, j]
        axis = _read_axis(tau, adev, low, high, kind, z, curve.fs)
        result[name] = replace(axis, random_walk_bound=_random_walk_bound(tau, adev, edf))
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


# reading one axis ----------------------------------------------------------------------


def _read_axis(
    tau: np.ndarray,
    adev: np.ndarray,
    low: np.ndarray,
    high: np.ndarray,
    kind: np.ndarray,
    z: float,
    fs: float,
) -> AxisNoise:
    """The readings of one axis from its curve (`kind`: the noise slope assumed at each
    point; `z`: the normal quantile of the curve's confidence)."""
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


_BOUND_CONFIDENCE = 0.95  # one-sided confidence of the random walk's upper bound


def _random_walk_bound(tau: np.ndarray, adev: np.ndarray, edf: np.ndarray) -> Reading:
    """The upper bound on K from the curve's last point (see `noise_readings`)."""
    if tau.size == 0 or not adev[-1] > 0 or not edf[-1] > 0:
        return Reading(None, reason="the curve has no cluster time with a positive ADEV")
    nu = float(edf[-1])
    high = float(adev[-1]) * math.sqrt(nu / float(special.chdtri(nu, _BOUND_CONFIDENCE)))
    t = float(tau[-1])
    return Reading(high * math.sqrt(3.0 / t), tau_min=t, tau_max=t)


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


