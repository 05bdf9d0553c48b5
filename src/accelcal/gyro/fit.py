r"""Fit a gyroscope on top of an accelerometer calibration: rotations between still periods.

The method of Tedaldi, Pretto and Menegatti (ICRA 2014, section IV-B, Eq. 15-18), with the
bias refined jointly and the uncertainty reported:

1. **Bias**: the mean raw rate over every still period, weighted by its length over its
   variance (`accelcal.gyro.moves.still_rates`). The earth's rate (at most 0.0042 deg/s,
   15 deg/h) is below the resolution of MEMS gyroscopes over a session and is not modelled:
   it is part of the bias a still period shows.
2. **Gains and misalignment**: the calibrated rates, integrated over each move by exact
   per-interval rotations, must carry the accelerometer's gravity direction of one still
   period onto the next one's (`accelcal.gyro.moves`), the periods first trimmed where the
   gyroscope already turns (`quiet_session`). Generalised least squares over all moves
   (robust loss), the 9 terms of `Mg` and the 3 of the zero-rate reading together, with
   the still periods' bias as a prior of its own 1-sigma: the residuals are whitened by
   their covariance from both sensors' noise (`Moves.covariance`, `Whitener`; consecutive
   moves share a still period's direction), plus an extra scatter where the residuals
   show one.
3. **Uncertainty**: the covariance from the Jacobian at the optimum, scaled by the residual
   variance (as the accelerometer's fit does), plus what the accelerometer's own
   uncertainty carries into the gyroscope when a CalibrationResult brings it (the
   directions move with the accelerometer, and the fit with them: `_accel_share`). The
   driver, the whitening, the extra scatter, the covariance and the dilution of precision
   are the estimation core's (`accelcal.estimate`); this module holds the gyroscope's
   problem.
4. **Identifiability**: each matrix term's dilution of precision from the moves alone, in
   relative terms (unit-free); a term the moves cannot determine (every move turning about
   one axis, too few moves) is refused with the turns to add, never reported.

The start needs no guess of the raw units: the scale comes from the moves' angles over their
integrated raw rates, then a one-dimensional search of the residual over the scale.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from .._blas import single_threaded
from .._errors import AccelcalWarning, InputError, InsufficientDataError
from .._units import MAX_RAW
from ..estimate import (
    DOP_GEOMETRY,
    DOP_WEAK,
    BandedNoise,
    Identifiability,
    Whitener,
    covariance,
    extra_scatter,
    identifiability,
    least_squares,
    propagate,
    settle_scatter,
)
from ..model import Calibration
from ..options import LOSSES
from ..recording import Recording
from ..still import StillPeriods
from .model import (
    GYRO_RAW_UNITS,
    GyroCalibration,
    GyroDiagnostics,
    GyroResult,
    GyroUncertainty,
    to_output,
)
from .moves import Moves, build_moves, interval_stats, quiet_ranges, still_rates, still_regression

__all__ = ["GYRO_MODELS", "LOSSES", "Whitener", "calibrate_gyro", "move_residuals",
           "uncertainty_of"]

GYRO_MODELS: tuple[str, ...] = ("full", "full+g", "bias")
DOP_MAX = DOP_GEOMETRY  # beyond it the moves do not determine a matrix term
_MIN_ANGLE = np.deg2rad(10.0)  # moves that turn gravity less than this do not set the scale
_NOMINAL = {"rad/s": 1.0, "deg/s": math.pi / 180.0}
MATRIX_NAMES: tuple[str, ...] = tuple(f"M_{a}{b}" for a in "xyz" for b in "xyz")


@dataclass(frozen=True, eq=False)
class Session:
    """The checked inputs of a gyroscope fit (clean arrays).

    Attributes
    ----------
    acc, gyro : (n, 3) float arrays, raw units
    time : (n,) float array, s, increasing
    accel : Calibration
    still : StillPeriods
        In time order, with sample indices into `acc`.
    accel_cov : (12, 12) array or None
        The accelerometer's covariance of (matrix row by row, offset), when its
        CalibrationResult brings one (`Uncertainty.calibration_covariance`).
    """

    acc: np.ndarray
    gyro: np.ndarray
    time: np.ndarray
    accel: Calibration
    still: StillPeriods
    accel_cov: np.ndarray | None = None


# ---------------------------------------------------------------------------------------
# Inputs
# ---------------------------------------------------------------------------------------
def _samples(x: Any, name: str) -> np.ndarray:
    a = np.asarray(x)
    if a.ndim != 2 or a.shape[1] != 3 or a.dtype.kind not in "iuf":
        raise InputError(f"`{name}` must be an (n, 3) array of numbers, got "
                         f"{'shape ' + str(a.shape) if a.dtype.kind in 'iuf' else a.dtype}")
    a = a.astype(np.float64, copy=False)
    if not np.all(np.isfinite(a)):
        bad = int(np.argmax(~np.all(np.isfinite(a), axis=1)))
        raise InputError(f"`{name}` holds NaN or infinite values (first at row {bad}); "
                         "remove or interpolate those samples")
    big = np.abs(a) > MAX_RAW
    if big.any():
        row = int(np.argmax(big.any(axis=1)))
        raise InputError(f"`{name}` holds {a[row][big[row]][0]:.3g} at row {row}: beyond any "
                         f"sensor's range (at most {MAX_RAW:.3g}, a 32-bit count); the "
                         "values are damaged or wrongly scaled")
    return a


def gyro_samples(x: Any) -> np.ndarray:
    """The gyroscope's (n, 3) rates as float64, checked: finite, within a sensor's range,
    and alive (no axis reads one constant value: a dead or disabled gyroscope gives nothing
    to fit, and its moves make the solvers fail)."""
    g = _samples(x, "gyro")
    if len(g) == 0:
        return g
    flat = [i for i in range(3) if np.all(g[:, i] == g[0, i])]
    if flat:
        value = ", ".join(f"{g[0, i]:g}" for i in flat)
        which = ("on every axis" if len(flat) == 3 else
                 f"on its {' and '.join('xyz'[i] for i in flat)} axis"
                 f"{'es' if len(flat) > 1 else ''}")
        same = f"constant {g[0, flat[0]]:g}" if len({g[0, i] for i in flat}) == 1 else \
            f"constant values ({value})"
        raise InputError(f"the gyroscope reads {same} {which}: a dead or disabled "
                         "gyroscope (or the wrong columns); give its rates, or calibrate the "
                         "accelerometer alone (accelcal calibrate --no-gyro; in Python, "
                         "accelcal.calibrate)")
    return g


def _time_of(acc: Any, n: int, fs: float | None, time: Any) -> np.ndarray:
    if time is None and isinstance(acc, Recording) and acc.time is not None:
        time = acc.time
    if time is None:
        fs = acc.fs if fs is None and isinstance(acc, Recording) else fs
        if fs is None or not (np.isfinite(fs) and fs > 0):
            raise InputError(f"`fs` must be a positive sample rate in Hz (or give `time`), "
                             f"got {fs}")
        return np.arange(n) / float(fs)
    t = np.asarray(time, dtype=np.float64)
    if t.shape != (n,):
        raise InputError(f"`time` must have one value per sample ({n}), got shape {t.shape}")
    d = np.diff(t)
    if not (np.all(np.isfinite(t)) and np.all(d > 0)):
        raise InputError("`time` must be finite and strictly increasing (s)")
    return t - t[0]


def session_of(acc: Any, gyro: Any, accel: Any, *, fs: float | None = None,
               time: Any = None, still: StillPeriods | None = None) -> Session:
    """Check and normalise the inputs of `calibrate_gyro` (same arguments)."""
    from ..still import find_still

    cal = getattr(accel, "calibration", accel)
    if not isinstance(cal, Calibration):
        raise InputError("`accel` must be the accelerometer's Calibration or "
                         f"CalibrationResult, got {type(accel).__name__}")
    a = _samples(acc.acc if isinstance(acc, Recording) else acc, "acc")
    g = gyro_samples(gyro)
    if len(g) != len(a):
        raise InputError(f"`gyro` has {len(g)} samples and `acc` {len(a)}: put the gyroscope "
                         "on the accelerometer's sample times first (accelcal.gyro.align)")
    t = _time_of(acc, len(a), fs, time)
    if still is None:
        still = getattr(accel, "still", None)
    if still is None:
        rate = 1.0 / float(np.median(np.diff(t))) if len(t) > 1 else 1.0
        still = find_still(a, rate)
    if not isinstance(still, StillPeriods):
        raise InputError(f"`still` must be StillPeriods, got {type(still).__name__}")
    if still.info.get("source") == "points" or (len(still) and (
            np.any(still.start < 0) or np.any(still.stop > len(a))
            or np.any(still.stop <= still.start))):
        raise InputError("`still` must hold still periods of this recording (sample ranges "
                         "within its samples), as accelcal.find_still gives them")
    order = np.argsort(still.start, kind="stable")
    acc_cov = getattr(getattr(accel, "uncertainty", None), "calibration_covariance", None)
    return Session(a, g, t, cal, still.select(order), acc_cov)


def quiet_session(s: Session) -> Session:
    """The session with its still periods trimmed where the gyroscope already turns
    (`accelcal.gyro.moves.quiet_ranges`: the slow start and end of a hand's move that the
    accelerometer's detector took for rest), their accelerometer means and spreads taken
    over what is left."""
    per = s.still
    fs = 1.0 / float(np.median(np.diff(s.time))) if len(s.time) > 1 else 1.0
    c, noise = _robust_rest(s.gyro, per.start, per.stop)
    start, stop = quiet_ranges(s.gyro, fs, per.start, per.stop, c, noise)
    if np.array_equal(start, per.start) and np.array_equal(stop, per.stop):
        return s
    n, mean, var = interval_stats(s.acc, start, stop)
    trimmed = replace(per, start=start, stop=stop, t_start=s.time[start],
                      t_stop=s.time[stop - 1] + (s.time[1] - s.time[0] if len(s.time) > 1
                                                 else 0.0),
                      n=n.astype(np.int64), mean=mean, std=np.sqrt(var))
    return Session(s.acc, s.gyro, s.time, s.accel, trimmed, s.accel_cov)


def _robust_rest(gyro: np.ndarray, start: np.ndarray, stop: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray]:
    """The rate at rest and its noise per sample, robustly: the median of the still
    periods' samples, and the median absolute difference of consecutive samples (a slow
    turn the periods took in barely changes those differences, where it would inflate a
    standard deviation many times)."""
    idx = np.concatenate([np.arange(a, b) for a, b in zip(start, stop, strict=True)])
    x = gyro[idx]
    pairs = np.concatenate([np.arange(a, b - 1) for a, b in zip(start, stop, strict=True)])
    d = gyro[pairs + 1] - gyro[pairs]
    mad = 1.4826 * np.median(np.abs(d - np.median(d, axis=0)), axis=0) / np.sqrt(2.0)
    sd = np.std(d, axis=0) / np.sqrt(2.0)  # where most differences are 0 (a coarse LSB)
    return np.median(x, axis=0), np.maximum(np.where(mad > 0, mad, sd), 1e-300)


def _gravity_directions(s: Session) -> tuple[np.ndarray, np.ndarray]:
    """Unit gravity direction of every still period and the variance of one tangent
    component from the noise of its mean, rad^2."""
    per = s.still
    temp = per.temperature if s.accel.temperature is not None else None
    f = s.accel.apply(per.mean, temp)
    norm = np.linalg.norm(f, axis=1)
    std = np.nan_to_num(per.std, nan=0.0)
    m2 = s.accel.matrix ** 2
    var_f = (std ** 2 / np.maximum(per.n, 1)[:, None]) @ m2.T  # per calibrated axis
    return f / norm[:, None], var_f.sum(axis=1) / (3.0 * norm ** 2)


# ---------------------------------------------------------------------------------------
# Front door
# ---------------------------------------------------------------------------------------
@single_threaded
def calibrate_gyro(
    acc: Recording | np.ndarray,
    gyro: np.ndarray,
    accel: Any,
    *,
    fs: float | None = None,
    time: np.ndarray | None = None,
    still: StillPeriods | None = None,
    model: str = "full",
    units: str = "rad/s",
    raw_units: str = "unknown",
    loss: str = "huber",
) -> GyroResult:
    """Calibrate a gyroscope from still periods joined by moves (Tedaldi et al. 2014).

    Parameters
    ----------
    acc : Recording or (n, 3) array, raw units
        The accelerometer's samples (a Recording brings its `time` or `fs`).
    gyro : (n, 3) array, raw units (counts, deg/s or rad/s: the fit finds the scale)
        The gyroscope's samples at the same times (`accelcal.gyro.align` puts a separately
        sampled gyroscope there).
    accel : Calibration or CalibrationResult
        The accelerometer's calibration, used as it is; a CalibrationResult also brings
        its still periods and its uncertainty, which the gyroscope's stated uncertainty
        then carries (a bare Calibration is taken as exact).
    fs : float, optional
        Sample rate in Hz, when neither `time` nor the Recording gives the times.
    time : (n,) array, s, optional
        Sample times.
    still : StillPeriods, optional
        Still periods of this recording (default: the CalibrationResult's, else
        `accelcal.find_still`).
    model : {"full", "full+g", "bias"}
        "full": the 12 parameters (3 gains, 6 misalignments, 3 biases). "full+g": also the
        bias's dependence on the specific force (9 g-sensitivity terms, from the still
        periods' mean rates over their orientations; MEMS gyroscopes show 0.01-0.1 deg/s
        per g). "bias": the bias alone from the still periods, with nominal gains from
        `raw_units` (for sessions with too little motion for the gains).
    units : {"rad/s", "deg/s"}
        Output units.
    raw_units : {"counts", "rad/s", "deg/s", "unknown"}
        What the gyroscope reports (needed by ``model='bias'``, recorded otherwise).
    loss : {"huber", "cauchy", "soft_l1", "linear"}
        Robust loss on the moves' residuals, in standard deviations.

    Returns
    -------
    GyroResult

    Raises
    ------
    InsufficientDataError
        When the moves cannot determine the gains and misalignments (too few, or all
        turning about one axis); the message says which turns to add.

    Examples
    --------
    >>> from accelcal.gyro import imu_session
    >>> import accelcal
    >>> sim = imu_session(rng=3)
    >>> acc_cal = accelcal.calibrate(sim.recording)
    >>> res = calibrate_gyro(sim.recording, sim.gyro, acc_cal)
    >>> bool(res.diagnostics.rms_deg < 0.5)
    True
    """
    if model not in GYRO_MODELS:
        raise InputError(f"`model` must be one of {', '.join(map(repr, GYRO_MODELS))}, "
                         f"got {model!r}")
    if loss not in LOSSES:
        raise InputError(f"`loss` must be one of {', '.join(map(repr, LOSSES))}, got {loss!r}")
    if raw_units not in GYRO_RAW_UNITS:
        raise InputError(f"`raw_units` must be one of {', '.join(map(repr, GYRO_RAW_UNITS))}, "
                         f"got {raw_units!r}")
    k_out = to_output(units)
    if model == "bias" and raw_units not in _NOMINAL:
        raise InputError("the gyroscope's bias-only model keeps nominal gains: it needs the "
                         "gyroscope's raw units (deg/s or rad/s)")
    s = session_of(acc, gyro, accel, fs=fs, time=time, still=still)
    if len(s.still) == 0:
        raise InsufficientDataError("no still period found: the gyroscope's bias needs the "
                                    "sensor at rest; hold it still in several poses")
    s = quiet_session(s)
    u, var_u = _gravity_directions(s)
    c0, sig_c, noise, _ = still_rates(s.gyro, s.still.start, s.still.stop)
    rates = s.gyro
    if model == "full+g":
        force, force_means = _forces(s)
        c0, sig_c, k_raw, sig_k = _g_regression(s, force_means)
        rates = s.gyro - force @ k_raw.T
    moves = build_moves(rates, s.time, s.still.start, s.still.stop, u, var_u)
    if model == "bias":
        result = _bias_only(moves, c0, sig_c, raw_units, len(s.still))
    else:
        accel = None
        if s.accel_cov is not None and len(moves):
            accel = (_accel_jacobian(s, moves, u), s.accel_cov, s.accel.matrix)
        result = _fit_full(moves, c0, sig_c, noise, loss, raw_units, len(s.still), accel)
    if model == "full+g":
        result = _with_g(result, k_raw, sig_k)
    result = _in_units(result, units, k_out)
    for text in result.warnings:
        warnings.warn(text, AccelcalWarning, stacklevel=2)
    return result


def _in_units(res: GyroResult, units: str, k: float) -> GyroResult:
    """The result with the calibration in `units` (it is fitted in rad/s)."""
    if units == "rad/s":
        return res
    cal = res.calibration.to_units(units)
    u = res.uncertainty
    unc = GyroUncertainty(u.matrix * k, u.offset * k, u.gain_pct, u.misalignment_deg,
                          u.bias_dps, u.covariance * k * k,
                          None if u.g_sensitivity is None else u.g_sensitivity * k)
    return GyroResult(cal, unc, res.diagnostics, res.warnings)


def _forces(s: Session) -> tuple[np.ndarray, np.ndarray]:
    """Specific force in g of every sample and of every still period's mean (calibrated
    accelerometer; 1 g is the still periods' median norm)."""
    cal = replace(s.accel, temperature=None)  # per-sample temperatures are not at hand
    means = cal.apply(s.still.mean)
    g1 = float(np.median(np.linalg.norm(means, axis=1)))
    return cal.apply(s.acc) / g1, means / g1


def _g_regression(s: Session, force_means: np.ndarray):
    """Zero-rate reading and g-sensitivity from the still periods, refused when their
    orientations cannot separate the two."""
    k = len(force_means)
    spread = np.linalg.eigvalsh(np.cov(force_means.T)) if k > 1 else np.zeros(3)
    if k < 6 or spread[0] < 0.02:
        raise InsufficientDataError(
            "the gyroscope's model 'full+g' needs still poses with gravity along every axis "
            f"to tell the g-sensitivity from the bias; these {k} still periods span too "
            f"little of the sphere (least spread {np.sqrt(max(spread[0], 0.0)):.2f} g): "
            "add poses with x, y and z up and down, or use the gyroscope's model 'full'")
    return still_regression(s.gyro, s.still.start, s.still.stop, force_means)


def _with_g(res: GyroResult, k_raw: np.ndarray, sig_k: np.ndarray) -> GyroResult:
    """The result with its g-sensitivity terms G = -Mg K (output units per g)."""
    mg = res.calibration.matrix
    cal = replace(res.calibration, g_sensitivity=-mg @ k_raw)
    sig_g = np.sqrt((mg ** 2) @ (sig_k ** 2))  # the gains' own error is far smaller
    unc = replace(res.uncertainty, g_sensitivity=sig_g)
    return GyroResult(cal, unc, replace(res.diagnostics, model="full+g"), res.warnings)


def _bias_only(moves: Moves, c0, sig_c, raw_units: str, n_still: int) -> GyroResult:
    mg = np.eye(3) * _NOMINAL[raw_units]
    cal = GyroCalibration(mg, -mg @ c0, "rad/s", raw_units)
    cov = np.zeros((12, 12))
    cov[9:, 9:] = mg @ np.diag(sig_c ** 2) @ mg.T
    resid = np.degrees(moves.angles(mg, c0)) if len(moves) else np.zeros(0)
    diag = GyroDiagnostics(
        method="moves", model="bias", n_still=n_still, moves=moves.ranges,
        residual_deg=resid, rms_deg=_rms(resid),
        turned_deg=np.degrees(moves.turned(mg, c0)), skipped=moves.skipped)
    return GyroResult(cal, uncertainty_of(cal, cov), diag)


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(x * x))) if len(x) else float("nan")


# ---------------------------------------------------------------------------------------
# The full fit
# ---------------------------------------------------------------------------------------
def _signed_permutations() -> np.ndarray:
    """The 48 signed permutation matrices, the identity first."""
    import itertools

    out = [np.eye(3)]
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1.0, -1.0), repeat=3):
            p = np.zeros((3, 3))
            p[np.arange(3), perm] = signs
            if not np.array_equal(p, np.eye(3)):
                out.append(p)
    return np.array(out)


def _scale_cost(moves: Moves, axes: np.ndarray, c0: np.ndarray, scales: np.ndarray) -> np.ndarray:
    """Robust cost (sum of squared angles, each capped at 0.5 rad) at each scale."""
    ang = moves.scaled(scales).angles(axes, c0).reshape(len(scales), len(moves))
    return np.sum(np.minimum(ang, 0.5) ** 2, axis=1)


def start_of(moves: Moves, c0: np.ndarray, raw_units: str = "unknown"
             ) -> tuple[float, np.ndarray]:
    """A start for the fit: ``Mg = scale * axes`` (axes a signed permutation, the identity
    unless the gyroscope's axes are mounted otherwise than the accelerometer's).

    The scale is bracketed by the moves' angles over their integrated raw rates (a move
    turns at least by the angle between its two gravity directions), then found by a
    search of the residual over the scale on the moves that turn gravity most.
    """
    alpha = np.arccos(np.clip(np.einsum("ma,ma->m", moves.u0, moves.u1), -1.0, 1.0))
    path = np.add.reduceat(np.linalg.norm(moves.rho - c0, axis=1) * moves.dt, moves.seg[:-1])
    big = (alpha > _MIN_ANGLE) & (path > 0)
    if raw_units in _NOMINAL:
        ref, lo, hi = _NOMINAL[raw_units], 1 / 1.5, 1.5
    elif np.any(big):
        ref, lo, hi = float(np.median(alpha[big] / path[big])), 0.7, 5.0
    else:  # nothing turns: any scale (the dilution of precision will tell)
        return 1.0 / max(float(np.median(path)), 1e-300), np.eye(3)
    sub = moves.subset(np.argsort(-alpha)[: min(10, len(moves))])
    grid = ref * np.geomspace(lo, hi, 40)  # steps of 5 % (1.5 % with the nominal units)
    fine = np.geomspace(0.96, 1.04, 13)
    best = (np.inf, 1.0, np.eye(3))
    for axes in _signed_permutations():
        cost = _scale_cost(sub, axes, c0, grid)
        s = grid[int(np.argmin(cost))]
        cost_f = _scale_cost(sub, axes, c0, s * fine)
        if cost_f.min() < best[0]:
            best = (float(cost_f.min()), float(s * fine[int(np.argmin(cost_f))]), axes)
        if np.sqrt(best[0] / len(sub)) < np.deg2rad(10.0):  # found: the identity, mostly
            break
    return best[1], best[2]


@dataclass(frozen=True, eq=False)
class _Problem:
    """The weighted least-squares problem in normalised parameters p = (X, d):
    ``Mg = scale * X``, ``c = c0 + q * d``; the moves' residuals whitened by their
    covariance (`Whitener`), the zero-rate reading's prior by its 1-sigma."""

    moves: Moves
    c0: np.ndarray
    sig_c: np.ndarray
    q: np.ndarray
    scale: float
    white: Whitener

    def unpack(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self.scale * p[:9].reshape(3, 3), self.c0 + self.q * p[9:]

    def evaluate(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Whitened residuals (2m + 3,) and their Jacobian (2m + 3, 12)."""
        mg, c = self.unpack(p)
        r, j = self.moves.jacobian(mg, c)
        m = len(self.moves)
        j = j.reshape(2 * m, 12)
        j[:, :9] *= self.scale
        j[:, 9:] *= self.q
        z = np.concatenate([self.white(r.ravel()), self.q * p[9:] / self.sig_c])
        jz = np.vstack([self.white(j),
                        np.hstack([np.zeros((3, 9)), np.diag(self.q / self.sig_c)])])
        return z, jz


def _noise(moves: Moves, mg: np.ndarray, c: np.ndarray, noise: np.ndarray) -> BandedNoise:
    """The moves' residuals' covariance at (mg, c) from the sensors' noise
    (`Moves.covariance`)."""
    return BandedNoise(*moves.covariance(mg, c, noise))


def identifiability_of(moves: Moves, mg: np.ndarray, c: np.ndarray) -> Identifiability:
    """The verdict on the 9 matrix terms from the moves alone: their dilution of precision
    (relative: ``Mg = scale * X``; unit-free) and the condition number of their normal
    matrix."""
    m = len(moves)
    if m == 0:
        return Identifiability(MATRIX_NAMES, np.full(9, np.inf), np.inf)
    _, j = moves.jacobian(mg, c)
    return identifiability(
        MATRIX_NAMES, j.reshape(2 * m, 12)[:, :9] * (np.linalg.norm(mg) / math.sqrt(3.0)), m)


def _refusal(moves: Moves, ident: Identifiability, turned: np.ndarray) -> InsufficientDataError:
    """Why the moves cannot determine the matrix, and the turns that would (the refusal
    carries the verdict, with those turns, as its `identifiability`)."""
    other = ("or fit the gyroscope's bias alone (its model 'bias', nominal gains from its "
             "raw units deg/s or rad/s)")
    m = len(moves)
    if 2 * m < 9:
        fix = "hold the sensor still in at least 6 poses, turning it about x, y and z between them"
        return _insufficient(
            "too_few_moves",
            f"{m} move{'s' if m != 1 else ''} between still periods cannot determine the "
            f"gyroscope's 9 gains and misalignments (each move gives 2 constraints): {fix}, "
            f"{other}", replace(ident, fix=fix))
    cols = sorted({k % 3 for k in np.flatnonzero(~(ident.dop <= DOP_MAX))})
    bad = [a for j, a in enumerate("xyz") if j in cols]
    want = [a for j, a in enumerate("xyz") if turned[j] < 0.25 * turned.max()] or bad
    deg = ", ".join(f"{a} {np.degrees(t):.0f}" for a, t in zip("xyz", turned, strict=True))
    fix = (f"turn about {_and(want)} as well: tip the sensor over between still poses so that "
           f"it turns about {'/'.join(want)}")
    return _insufficient(
        "undetermined",
        f"the {m} moves do not determine the gains and misalignment of gyro "
        f"{'axes' if len(bad) > 1 else 'axis'} {_and(bad)} (dilution of precision above "
        f"{DOP_MAX:.0f}; turned about {deg} deg in all): {fix}, {other}",
        replace(ident, fix=fix))


def _insufficient(reason: str, text: str, ident: Identifiability) -> InsufficientDataError:
    """The refusal, with a machine-readable `reason` ("too_few_moves", "undetermined") and
    the verdict it rests on (`identifiability`)."""
    return InsufficientDataError(text, reason=reason, identifiability=ident)


def _and(items: list[str]) -> str:
    return items[0] if len(items) == 1 else f"{', '.join(items[:-1])} and {items[-1]}"


def _weak(names: tuple[str, ...], dop: np.ndarray) -> list[str]:
    weak = [f"{n} ({d:.0f})" for n, d in zip(names, dop, strict=True) if d > DOP_WEAK]
    if not weak:
        return []
    return [f"the moves determine {', '.join(weak)} weakly (dilution of precision); turn "
            "about every axis between still poses for a firmer gyroscope calibration"]


def _fit_full(moves: Moves, c0, sig_c, noise, loss: str, raw_units: str,
              n_still: int, accel: tuple | None = None) -> GyroResult:
    scale, axes = start_of(moves, c0, raw_units) if len(moves) else (1.0, np.eye(3))
    ident = identifiability_of(moves, scale * axes, c0)
    if 2 * len(moves) < 9 or not np.all(ident.dop <= DOP_MAX):
        raise _refusal(moves, ident, moves.turned(scale * axes, c0))
    q = np.where(noise > 0, noise, np.maximum(sig_c, 1e-12))
    sig_c = np.maximum(sig_c, 1e-12 * q)
    # weights first as wide as the start's residuals (so that the robust loss does not
    # treat every move as an outlier), then the noise plus the scatter the fit leaves
    p = np.concatenate([axes.ravel(), np.zeros(3)])
    mg, c = scale * axes, c0
    tau2 = float(np.mean(moves.residual(mg, c) ** 2))

    def step(state, tau2):  # until the scatter the fit leaves is the one it was weighted with
        p, mg, c = state
        prob = _Problem(moves, c0, sig_c, q, scale, _noise(moves, mg, c, noise).whitener(tau2))
        fit = least_squares(prob.evaluate, p, loss=loss)
        mg, c = prob.unpack(fit.x)
        new = _scatter(moves, mg, c, noise, accel)
        return (fit.x, mg, c), fit, new

    def settled(tau2, new, _state):
        return abs(math.sqrt(new) - math.sqrt(tau2)) <= 0.1 * math.sqrt(new) + 1e-9

    (p, mg, c), tau2, nfev, ok = settle_scatter(step, (p, mg, c), tau2, settled)
    prob = _Problem(moves, c0, sig_c, q, scale, _noise(moves, mg, c, noise).whitener(tau2))
    ident = identifiability_of(moves, mg, c)
    dop, cond = ident.dop, ident.condition
    turned = moves.turned(mg, c)
    if not np.all(dop <= DOP_MAX):
        raise _refusal(moves, ident, turned)
    if ident.weak:
        ident = replace(ident, fix="turn about every axis between still poses")
    cal = GyroCalibration(mg, -mg @ c, "rad/s", raw_units)
    cov = _covariance(prob, p, mg, c)
    if accel is not None:
        cov = cov + _accel_share(prob, p, mg, c, *accel)
    resid = np.degrees(moves.angles(mg, c))
    notes = _weak(MATRIX_NAMES, dop)
    if not ok:
        notes.append("the gyroscope fit stopped before converging; check the moves' residuals")
    if moves.skipped:
        notes.append(f"{moves.skipped} moves were left out: the time stamps have a gap there")
    diag = GyroDiagnostics(
        method="moves", model="full", n_still=n_still, moves=moves.ranges, residual_deg=resid,
        rms_deg=_rms(resid), scatter_deg=float(np.degrees(np.sqrt(tau2))),
        turned_deg=np.degrees(turned), dop=dict(zip(MATRIX_NAMES, map(float, dop), strict=True)),
        condition=cond, iterations=nfev, converged=ok, skipped=moves.skipped,
        identifiability=ident)
    return GyroResult(cal, uncertainty_of(cal, cov), diag, tuple(notes))


def _covariance(prob: _Problem, p: np.ndarray, mg: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Covariance of (Mg row by row, Bg), rad/s: (J^T J)^-1 scaled by the residual variance,
    mapped from the normalised parameters."""
    z, j = prob.evaluate(p)
    return propagate(covariance(j, z, 12), _to_calibration(prob, mg, c))


def _to_calibration(prob: _Problem, mg: np.ndarray, c: np.ndarray) -> np.ndarray:
    """(12, 12): the change of (Mg row by row, Bg) per change of the normalised
    parameters."""
    a = np.zeros((12, 12))
    a[:9, :9] = prob.scale * np.eye(9)
    for i in range(3):  # Bg = -Mg c
        a[9 + i, 3 * i: 3 * i + 3] = -prob.scale * c
    a[9:, 9:] = -mg * prob.q[None, :]
    return a


def _scatter(moves: Moves, mg: np.ndarray, c: np.ndarray, noise: np.ndarray,
             accel: tuple | None) -> float:
    r"""The extra scatter the moves' residuals at (mg, c) show beyond the sensors' noise
    (`accelcal.estimate.extra_scatter`) and, when it is known (`accel`), beyond what the
    accelerometer's own uncertainty explains.

    The accelerometer's error :math:`da` moves every direction, so the residuals carry
    :math:`J_a\, da` beside the noise: their covariance is :math:`S + 	au^2 I + J_a
    \Sigma_a J_a^	op`, and :math:`	au^2` is found as the estimation core's rule does
    (:math:`r^	op (\ldots)^{-1} r` = the degrees of freedom, 0 while the chi^2 lies within
    two of its standard deviations), the low-rank term by Woodbury's identity. Left out,
    the part of the accelerometer's error the gyroscope cannot absorb is taken for scatter
    and flattens the weights."""
    r = moves.residual(mg, c).ravel()
    band = _noise(moves, mg, c, noise)
    if accel is None:
        return extra_scatter(r, band, 9)
    from scipy.optimize import brentq

    ends, acc_cov, _ = accel
    rot, _ = moves.rotations(mg, c)
    ja = (moves.basis @ (np.swapaxes(rot, 1, 2) @ ends[0] - ends[1])).reshape(len(r), 12)
    w, v = np.linalg.eigh(0.5 * (acc_cov + acc_cov.T))
    keep = w > max(float(w.max()), 0.0) * 1e-12
    low = ja @ (v[:, keep] * np.sqrt(w[keep]))

    def quadratic(tau2: float) -> float:
        white = band.whitener(tau2)
        zr, zl = white(r), white(low)
        y = zl.T @ zr
        return float(zr @ zr - y @ np.linalg.solve(np.eye(low.shape[1]) + zl.T @ zl, y))

    dof = len(r) - 9
    if dof <= 0 or quadratic(0.0) <= dof + 2.0 * math.sqrt(2.0 * dof):
        return 0.0
    hi = float(np.sum(r * r)) / dof + 1e-30
    return float(brentq(lambda t2: quadratic(t2) - dof, 0.0, hi, xtol=1e-30, rtol=1e-6))


def _accel_jacobian(s: Session, moves: Moves, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    r"""(m, 3, 12) twice: the gravity direction before and after each move by the
    accelerometer's matrix (row by row) and offset, to first order (without its
    temperature terms).

    Still period k's direction is :math:`u_k = f_k / |f_k|`, :math:`f_k = M m_k + B`, so
    :math:`du_k = (I - u_k u_k^\top)(dM\, m_k + dB) / |f_k|`; move i from period k to
    k + 1 (`accelcal.gyro.moves`) changes by :math:`B_i (R_i^\top du_k - du_{k+1})`."""
    per = s.still
    temp = per.temperature if s.accel.temperature is not None else None
    norm = np.linalg.norm(s.accel.apply(per.mean, temp), axis=1)
    proj = np.eye(3)[None] - u[:, :, None] * u[:, None, :]
    du = np.concatenate([np.einsum("kar,ks->kars", proj, per.mean).reshape(len(u), 3, 9),
                         proj], axis=2) / norm[:, None, None]
    idx = np.searchsorted(per.stop[:-1] - 1, moves.ranges[:, 0])
    return du[idx], du[idx + 1]


def _accel_share(prob: _Problem, p: np.ndarray, mg: np.ndarray, c: np.ndarray,
                 ends: tuple[np.ndarray, np.ndarray], acc_cov: np.ndarray,
                 acc_matrix: np.ndarray) -> np.ndarray:
    r"""The covariance of (Mg, Bg) that the accelerometer's own uncertainty adds.

    The gyroscope is fitted holding the accelerometer fixed, so an error :math:`da` of
    the accelerometer (matrix and offset) moves the fit by :math:`-(J^\top J)^{-1} J^\top
    J_a\, da` (whitened Jacobians by the gyroscope's and the accelerometer's parameters,
    `_accel_jacobian` at the fit's rotations), while the truth the fit should find, the
    gyroscope in the fitted accelerometer's frame, turns with the least-squares rotation
    from the true accelerometer to the fitted one (`Calibration.rotation_to`), to first
    order :math:`I + \mathrm{skew}(dM\, M^{-1})`. With :math:`S` the difference of the two,
    the share is :math:`S \Sigma_a S^\top`: the sequential estimate's covariance
    (`accelcal.bounds.imu_cramer_rao_bound`)."""
    _, jz = prob.evaluate(p)
    m = len(prob.moves)
    rot, _ = prob.moves.rotations(mg, c)
    jac = prob.moves.basis @ (np.swapaxes(rot, 1, 2) @ ends[0] - ends[1])
    jaw = np.vstack([prob.white(jac.reshape(2 * m, 12)), np.zeros((3, 12))])
    moved = -_to_calibration(prob, mg, c) @ np.linalg.lstsq(jz, jaw, rcond=None)[0]
    turned = np.zeros((12, 12))
    minv = np.linalg.inv(acc_matrix)
    for r in range(3):
        for col in range(3):
            e = np.outer(np.eye(3)[r], minv[col])  # e_rc M^-1
            k = 0.5 * (e - e.T)
            turned[:9, 3 * r + col] = (k @ mg).ravel()
            turned[9:, 3 * r + col] = -k @ mg @ c
    sens = moved - turned
    return propagate(acc_cov, sens)


def uncertainty_of(cal: GyroCalibration, cov: np.ndarray) -> GyroUncertainty:
    """The 1-sigma figures of a calibration from the covariance ((12, 12), its units) of
    (matrix row by row, offset): entries, gains (%), misalignments (deg), bias (deg/s)."""
    m = cal.matrix
    sd = np.sqrt(np.maximum(np.diag(cov), 0.0))
    gains = cal.gains
    gain_pct = np.zeros(3)
    mis = np.zeros((3, 3))
    for j in range(3):
        idx = [3 * i + j for i in range(3)]
        grad = m[:, j] / gains[j]
        var = propagate(cov[np.ix_(idx, idx)], grad)
        gain_pct[j] = 100.0 * math.sqrt(max(var, 0.0)) / gains[j]
        for i in range(3):
            if i == j:
                continue
            rho2 = m[i, j] ** 2 + m[j, j] ** 2
            g2 = np.array([m[j, j], -m[i, j]]) / rho2
            sub = cov[np.ix_([3 * i + j, 3 * j + j], [3 * i + j, 3 * j + j])]
            mis[i, j] = math.degrees(math.sqrt(max(propagate(sub, g2), 0.0)))
    # the rate a still gyroscope reads after calibration, Mg (c_true - c): dBg + dMg c
    lin = np.zeros((3, 12))
    for i in range(3):
        lin[i, 3 * i: 3 * i + 3] = cal.bias
        lin[i, 9 + i] = 1.0
    k = to_output("deg/s") / to_output(cal.units)
    bias = np.sqrt(np.maximum(np.diag(propagate(cov, lin)), 0.0)) * k
    return GyroUncertainty(matrix=sd[:9].reshape(3, 3), offset=sd[9:], gain_pct=gain_pct,
                           misalignment_deg=mis, bias_dps=bias, covariance=cov)


def move_residuals(acc: Recording | np.ndarray, gyro: np.ndarray, accel: Any,
                   gyro_cal: GyroCalibration, *, fs: float | None = None,
                   time: np.ndarray | None = None, still: StillPeriods | None = None
                   ) -> np.ndarray:
    """Check a pair of calibrations on a session: per move between consecutive still
    periods, the angle (degrees) between the gravity direction the calibrated gyroscope
    carries over and the one the calibrated accelerometer sees after the move.

    Arguments as in `calibrate_gyro`; `gyro_cal` is the gyroscope calibration to check
    (any units). The moves are those `calibrate_gyro` fits (the still periods trimmed
    where the gyroscope turns, `quiet_session`), whatever the calibration. Returns an (m,)
    array, degrees.
    """
    s = quiet_session(session_of(acc, gyro, accel, fs=fs, time=time, still=still))
    u, var_u = _gravity_directions(s)
    cal = gyro_cal.to_units("rad/s")
    rates = s.gyro
    if cal.g_sensitivity is not None:
        k_raw = -np.linalg.solve(cal.matrix, cal.g_sensitivity)
        rates = s.gyro - _forces(s)[0] @ k_raw.T
    moves = build_moves(rates, s.time, s.still.start, s.still.stop, u, var_u)
    return np.degrees(moves.angles(cal.matrix, cal.bias)) if len(moves) else np.zeros(0)
