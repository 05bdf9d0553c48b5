r"""Fit a magnetometer: hard and soft iron from every sample, the axes from the dip.

The model is :math:`m = M_m r + B_m` with :math:`|m| = F` in every orientation. Every
sample is a point on that sphere (moves included): no stillness is needed for the hard and
soft iron.

1. **Start**: the closed-form algebraic ellipsoid (`ellipsoid_start`: linear least squares
   on the quadric of the standardised samples, as the accelerometer's start does on its
   still means), its shape's symmetric square root for :math:`M_m`; a sphere when the
   quadric is not an ellipsoid.
2. **Refine**: robust least squares (Huber, knee at `HUBER_SCALE` noise standard
   deviations) on the residuals :math:`(|m_i| - F) / \sigma` of every sample, the noise
   :math:`\sigma` estimated from the residuals (their robust standard deviation) and the fit
   repeated until it is the one it was weighted with. Samples beyond
   `INTERFERENCE_SIGMA` are counted as interference (Magneto rejects beyond 2 sigma: that
   would count 4.6 % of pure noise) and left out of a last pass: the robust loss bounds
   their pull, the last pass removes it.
3. **Gauge**. Alone, :math:`|Q m| = |m|` for every rotation `Q`: the magnetometer's axes
   cannot be seen, and :math:`M_m` is written symmetric (9 parameters: `S`, `B`;
   Magneto's and ArduPilot's form). With an accelerometer (its calibration and the
   session's still periods), :math:`M_m = R S`: `R` is the rotation into the calibrated
   accelerometer's axes, fixed by keeping the angle between calibrated gravity and the
   calibrated field constant over the still periods, 90 degrees plus the dip `I`
   (13 parameters: `S`, `B`, `R`, `I`; the still periods' dip residuals are whitened by
   their noise from both sensors plus a scatter estimated from them).

   **What the data determine.** The dip fixes `R` only through the still poses' relative
   orientations: when all of them are turned from one another about a single axis (a
   vehicle on the ground turned in yaw, a sensor rolled about one axis), a rotation of the
   magnetometer about that axis changes no dip angle (or only trades with the dip), and
   `R` about it is free. The fit measures this from the information of (`R`, `I`) in the
   still periods' residuals (dilution of precision per rotation axis) and refuses, naming
   the axis, when `R` is not determined: add still poses turned about another axis, or
   calibrate the magnetometer alone (``frame="symmetric"``). With poses spread over the
   sphere (every axis up and down at different headings) all three angles are determined.
4. **Uncertainty**: the covariance of the parameters from the Jacobian at the optimum
   (interference left out), scaled by the residual variance; propagated to the matrix,
   offset, hard iron, scale factors, field and dip. That covariance holds for independent
   samples; a sensor turned by hand and sampled fast gives residuals correlated over
   seconds (a drifting field, model error along the path). The samples' scores
   :math:`J_i^\top z_i`, summed over `BATCHES` consecutive batches, measure it: the
   batch-means ratio :math:`k^2 = \mathrm{tr}(H^{-1} \sum_b G_b G_b^\top) / (p s^2)`
   (:math:`H = J^\top J`, :math:`s^2` the residual variance) is 1 for independent
   samples, and the ellipsoid's variances are multiplied by it when it exceeds 1 by more
   than twice its spread, as the estimation core adds a scatter only beyond chance.
5. **Identifiability**: coverage of the sphere on equal-area sections and the dilution of
   precision of each parameter (`accelcal.mag.checks`); a cap of the sphere is refused
   with the directions missing, never fitted.

Without a field strength the calibrated field is in the raw readings' scale: `F` is their
mean norm about the fitted centre (Magneto's default), and the result says so.
"""

from __future__ import annotations

import datetime
import math
import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np

from .._blas import single_threaded
from .._errors import AccelcalWarning, InputError, Notice
from .._hints import Hint, hinted
from .._units import MAX_RAW
from ..estimate import (
    DOP_GEOMETRY,
    HUBER_SCALE,
    covariance,
    dilution,
    least_squares,
    propagate,
)
from ..gyro.so3 import exp_so3, right_jacobian, skew
from . import checks
from .model import (
    FIELD_UNITS,
    MAG_RAW_UNITS,
    MagCalibration,
    MagDiagnostics,
    MagResult,
    MagUncertainty,
    per_ut,
)

__all__ = ["DOP_MAX", "HUBER_SCALE", "calibrate_mag", "dip_residuals", "ellipsoid_start",
           "norm_residuals", "parse_field"]

DOP_MAX = DOP_GEOMETRY  # beyond it a parameter is not determined by the directions
BATCHES = 32  # consecutive batches of samples whose scores measure their correlation
MIN_PER_BATCH = 10  # samples a batch holds at the least (fewer batches below 320)
_FRAMES = ("auto", "symmetric", "accelerometer")
_S_NAMES = ("S_xx", "S_yy", "S_zz", "S_xy", "S_xz", "S_yz")
_C_NAMES = ("c_x", "c_y", "c_z")
_R_NAMES = ("R_x", "R_y", "R_z")
_SYM = ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))
MIN_STILL = 4  # still periods the dip and three rotation angles need at the least


# ---------------------------------------------------------------------------------------
# Residuals and Jacobians (normalised units: samples standardised, field 1)
# ---------------------------------------------------------------------------------------
def sym(s: np.ndarray) -> np.ndarray:
    """The symmetric matrix of the 6 entries ``(xx, yy, zz, xy, xz, yz)``."""
    return np.array([[s[0], s[3], s[4]], [s[3], s[1], s[5]], [s[4], s[5], s[2]]])


def _d_sym(g: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Derivative of ``g . (S y)`` with respect to the 6 entries of `S` ((n, 3) -> (n, 6))."""
    return np.column_stack([g[:, a] * y[:, b] + (g[:, b] * y[:, a] if a != b else 0.0)
                            for a, b in _SYM])


def norm_residuals(s: np.ndarray, c: np.ndarray, x: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
    r"""Residuals :math:`|S (x_i - c)| - 1` ((n,)) and their Jacobian ((n, 9)) with respect
    to the 6 entries of the symmetric `S` and the centre `c`.

    Examples
    --------
    >>> x = np.array([[2.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    >>> e, j = norm_residuals(np.array([1.0, 1, 1, 0, 0, 0]), np.zeros(3), x)
    >>> e.tolist(), j[0, :3].tolist(), j[0, 6:].tolist()
    ([1.0, 0.0], [2.0, 0.0, 0.0], [-1.0, 0.0, 0.0])
    """
    sm = sym(s)
    y = x - c
    v = y @ sm  # S symmetric: rows of S y
    r = np.linalg.norm(v, axis=1)
    u = v / np.maximum(r, 1e-300)[:, None]
    return r - 1.0, np.hstack([_d_sym(u, y), -u @ sm])


def dip_residuals(s: np.ndarray, c: np.ndarray, r0: np.ndarray, omega: np.ndarray,
                  incl: float, xbar: np.ndarray, f: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray]:
    r"""Residuals of the angle between gravity and the field over the still periods,
    :math:`\phi_k - (\pi/2 + I)` (rad, (k,)), and their Jacobian ((k, 13)) with respect
    to (`S` 6, `c` 3, the rotation increment :math:`\omega` 3, the dip `I`).

    :math:`\phi_k` is the angle between the unit specific force `f_k` (calibrated
    accelerometer, pointing up at rest) and :math:`R S (\bar x_k - c)`, with
    :math:`R = R_0 \exp([\omega]_\times)`; at rest it is 90 degrees plus the dip.
    """
    sm = sym(s)
    e = exp_so3(omega)
    rot = r0 @ e
    y = xbar - c
    v = y @ sm
    vn = np.linalg.norm(v, axis=1)
    vh = v / vn[:, None]
    w = f @ rot  # R^T f: gravity in the symmetric frame
    cos = np.sum(w * vh, axis=1)
    cross = np.cross(vh, w)
    sin = np.linalg.norm(cross, axis=1)
    phi = np.arctan2(sin, cos)
    k = -1.0 / np.maximum(sin, 1e-12)
    g_v = k[:, None] * (w - cos[:, None] * vh) / vn[:, None]  # d phi / d v
    j_r = right_jacobian(omega)
    d_w = k[:, None] * vh  # d phi / d w; d w = [w]x J_r d omega
    d_omega = np.einsum("ka,kab,bc->kc", d_w, skew(w), j_r)
    jac = np.hstack([_d_sym(g_v, y), -g_v @ sm, d_omega, -np.ones((len(f), 1))])
    return phi - (math.pi / 2 + incl), jac


# ---------------------------------------------------------------------------------------
# The closed-form start
# ---------------------------------------------------------------------------------------
def ellipsoid_start(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    r"""Closed-form symmetric `S` (6 entries) and centre `c` with :math:`|S (x - c)| \approx 1`
    for standardised samples `x` ((n, 3)).

    The quadric :math:`x^\top A x + b^\top x + d = 0` is fitted by linear least squares
    (the smallest singular vector, as `accelcal.fit`'s start does on still means); its
    centre is :math:`-A^{-1} b / 2` and `S` the symmetric square root of its shape. When the
    quadric is no ellipsoid (a cap, a plane, too few points) a sphere is fitted instead,
    and when that fails too, the unit sphere about the mean.
    """
    px, py, pz = x.T
    one = np.ones_like(px)
    quad = np.column_stack([px * px, py * py, pz * pz, 2 * px * py, 2 * px * pz, 2 * py * pz,
                            px, py, pz, one])
    if len(x) > 10:
        v = np.linalg.svd(quad, full_matrices=False)[2][-1]
        a, b, d = sym(v[:6]), v[6:9], v[9]
        if np.trace(a) < 0:
            a, b, d = -a, -b, -d
        start = _from_quadric(a, b, d)
        if start is not None:
            return start
    sphere = np.column_stack([px * px + py * py + pz * pz, px, py, pz, one])
    if len(x) > 5:
        v = np.linalg.svd(sphere, full_matrices=False)[2][-1]
        start = _from_quadric(v[0] * np.eye(3), v[1:4], v[4])
        if start is not None:
            return start
    return np.array([1.0, 1, 1, 0, 0, 0]), x.mean(axis=0)


def _from_quadric(a: np.ndarray, b: np.ndarray, d: float
                  ) -> tuple[np.ndarray, np.ndarray] | None:
    try:
        centre = -0.5 * np.linalg.solve(a, b)
    except np.linalg.LinAlgError:
        return None
    k = centre @ a @ centre - d
    if not k > 0:
        return None
    ev, vec = np.linalg.eigh(a / k)
    if not ev[0] > 0 or not np.all(np.isfinite(ev)):
        return None
    sm = (vec * np.sqrt(ev)) @ vec.T
    return np.array([sm[0, 0], sm[1, 1], sm[2, 2], sm[0, 1], sm[0, 2], sm[1, 2]]), centre


# ---------------------------------------------------------------------------------------
# The problem and its solver
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class _Problem:
    """Whitened residuals of the normalised problem: the samples' norms (noise `sigma`),
    and with `f` the still periods' dip (1-sigma `sig_dip`, rad). Parameters: `S` (6),
    `c` (3), and with `f` the rotation increment (3) about `r0` and the dip (1)."""

    x: np.ndarray
    sigma: float
    xbar: np.ndarray | None = None
    f: np.ndarray | None = None
    sig_dip: np.ndarray | None = None
    r0: np.ndarray | None = None

    @property
    def size(self) -> int:
        return 9 if self.f is None else 13

    def evaluate(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Whitened residuals and their Jacobian ((m, size))."""
        e, j = norm_residuals(p[:6], p[6:9], self.x)
        z, jz = e / self.sigma, j / self.sigma
        if self.f is None:
            return z, jz
        d, jd = dip_residuals(p[:6], p[6:9], self.r0, p[9:12], p[12], self.xbar, self.f)
        jz = np.hstack([jz, np.zeros((len(z), 4))])
        return (np.concatenate([z, d / self.sig_dip]),
                np.vstack([jz, jd / self.sig_dip[:, None]]))


def _solve(prob: _Problem, p0: np.ndarray, loss: str = "huber") -> tuple[np.ndarray, int, bool]:
    """Robust least squares on `prob` from `p0` by the estimation core's driver
    (`accelcal.estimate.least_squares`): the parameters, evaluations, convergence."""
    sol = least_squares(prob.evaluate, p0, loss=loss, iterative=True)
    return sol.x, sol.nfev, sol.converged


def _robust_sigma(z: np.ndarray) -> float:
    """1.4826 times the median absolute residual: the noise's standard deviation, robust
    to interference."""
    return float(1.4826 * np.median(np.abs(z - np.median(z)))) or float(np.std(z)) or 1e-12


def _fit_norms(x: np.ndarray, loss: str) -> tuple[np.ndarray, float, int, bool]:
    """The symmetric fit on the norms alone, reweighted until the noise it was weighted
    with is the one its residuals show."""
    s0, c0 = ellipsoid_start(x)
    p = np.concatenate([s0, c0])
    sigma = _robust_sigma(norm_residuals(s0, c0, x)[0])
    nfev, ok = 0, True
    for _ in range(5):
        p, n_ev, ok = _solve(_Problem(x, sigma), p, loss)
        nfev += n_ev
        new = _robust_sigma(norm_residuals(p[:6], p[6:9], x)[0])
        done = abs(new - sigma) <= 0.05 * new
        sigma = new
        if done:
            break
    return p, sigma, nfev, ok


def dop_of(j: np.ndarray, names: tuple[str, ...]) -> tuple[dict[str, float], float]:
    """Dilution of precision of each parameter (`accelcal.estimate.dilution` of a Jacobian
    per unit of noise, over its rows) and the condition number of ``J^T J``."""
    d, cond = dilution(j, len(j))
    return dict(zip(names, map(float, d), strict=True)), cond


# ---------------------------------------------------------------------------------------
# Inputs
# ---------------------------------------------------------------------------------------
def mag_samples(x: Any) -> np.ndarray:
    """The magnetometer's (n, 3) readings as float64, checked: numbers, finite, within a
    sensor's range and not constant on an axis (a dead or absent magnetometer)."""
    a = np.asarray(x)
    if a.ndim != 2 or a.shape[1] != 3 or a.dtype.kind not in "iuf":
        raise InputError("`raw` must be an (n, 3) array of magnetometer readings, got "
                         f"{'shape ' + str(a.shape) if a.dtype.kind in 'iuf' else a.dtype}")
    a = a.astype(np.float64, copy=False)
    if not np.all(np.isfinite(a)):
        bad = int(np.argmax(~np.all(np.isfinite(a), axis=1)))
        raise InputError(f"`raw` holds NaN or infinite values (first at row {bad}); remove "
                         "or interpolate those samples")
    if np.any(np.abs(a) > MAX_RAW):
        raise InputError(f"`raw` holds values beyond any sensor's range ({MAX_RAW:.3g}): the "
                         "readings are damaged or wrongly scaled")
    if len(a) < 20:
        raise checks.insufficient("too_few_samples",
                                  f"magnetometer: {len(a)} samples cannot determine 9 hard- and "
                                  "soft-iron terms over the sphere: record the sensor turned "
                                  "through every orientation")
    flat = [i for i in range(3) if np.all(a[:, i] == a[0, i])]
    if flat:
        raise InputError(f"the magnetometer reads a constant value on its "
                         f"{' and '.join('xyz'[i] for i in flat)} axis: a dead or absent "
                         "magnetometer (or the wrong columns)")
    return a


def parse_field(value: Any, units: str | None = None) -> tuple[float, str]:
    """A field strength as (value, units) from ``"48uT"``, ``"0.48 G"``, ``"48000nT"``, or a
    number with `units` (default uT); checked to be positive.

    >>> parse_field("48uT"), parse_field("0.5G"), parse_field(480.0, "mG")
    ((48.0, 'uT'), (0.5, 'G'), (480.0, 'mG'))
    """
    import re

    if isinstance(value, str):
        m = re.fullmatch(r"\s*([0-9]*\.?[0-9]+(?:[eE][-+]?\d+)?)\s*(uT|µT|nT|mG|G)\s*", value)
        if m is None:
            raise InputError(f"a field strength is a number with its units, as 48uT, 48000nT, "
                             f"0.48G or 480mG; got {value!r}")
        number, units = float(m[1]), m[2].replace("µ", "u")
    elif isinstance(value, (int, float, np.number)) and not isinstance(value, bool):
        number, units = float(value), units or "uT"
    else:
        raise InputError(f"`field` must be a number or a text such as '48uT', got {value!r}")
    if units not in FIELD_UNITS:
        raise InputError(f"field units must be one of {', '.join(FIELD_UNITS)}, got {units!r}")
    if not (math.isfinite(number) and number > 0):
        raise InputError(f"a field strength must be positive, got {number:g} {units}")
    return number, units


def _still_inputs(accel: Any, still: Any, raw: np.ndarray, time: np.ndarray | None
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per still period: the mean raw field, the unit calibrated specific force, its
    tangent variance (rad^2) and the magnetometer's sample count; periods with fewer than
    3 magnetometer samples left out."""
    from ..model import Calibration

    cal = getattr(accel, "calibration", accel)
    if not isinstance(cal, Calibration):
        raise InputError("`accel` must be the accelerometer's Calibration or CalibrationResult, "
                         f"got {type(accel).__name__}")
    per = still if still is not None else getattr(accel, "still", None)
    if per is None or not hasattr(per, "mean"):
        raise InputError("the dip needs the session's still periods: give `still` "
                         "(accelcal.find_still of the accelerometer's recording) or a "
                         "CalibrationResult, which carries them")
    if time is not None:
        lo = np.searchsorted(time, per.t_start, side="left")
        hi = np.searchsorted(time, per.t_stop, side="left")
    else:
        if len(per) and int(np.max(per.stop)) > len(raw):
            raise InputError("the still periods run past the magnetometer's samples: give the "
                             "magnetometer's `time` (on the accelerometer's clock), or samples "
                             "at the accelerometer's sample times")
        lo, hi = np.asarray(per.start), np.asarray(per.stop)
    n = (hi - lo).astype(np.int64)
    use = np.flatnonzero(n >= 3)
    means = np.array([raw[lo[k]:hi[k]].mean(axis=0) for k in use]).reshape(-1, 3)
    temp = per.temperature[use] if cal.temperature is not None else None
    f = cal.apply(per.mean[use], temp) if len(use) else np.zeros((0, 3))
    norm = np.linalg.norm(f, axis=1)
    std = np.nan_to_num(per.std[use], nan=0.0)
    var_f = (std ** 2 / np.maximum(per.n[use], 1)[:, None]) @ (cal.matrix ** 2).T
    var_u = var_f.sum(axis=1) / (3.0 * np.maximum(norm, 1e-300) ** 2)
    return means, f / np.maximum(norm, 1e-300)[:, None], var_u, n[use]


def _times(time: Any, n: int) -> np.ndarray | None:
    if time is None:
        return None
    t = np.asarray(time, dtype=np.float64)
    if t.shape != (n,):
        raise InputError(f"`time` must have one value per sample ({n}), got shape {t.shape}")
    if not (np.all(np.isfinite(t)) and np.all(np.diff(t) >= 0)):
        raise InputError("`time` must be finite and increasing (s)")
    return t


# ---------------------------------------------------------------------------------------
# Front door
# ---------------------------------------------------------------------------------------
@single_threaded
def calibrate_mag(
    raw: Any,
    *,
    accel: Any = None,
    still: Any = None,
    time: Any = None,
    field: float | str | None = None,
    units: str | None = None,
    location: tuple[float, ...] | None = None,
    date: datetime.date | str | None = None,
    raw_units: str = "unknown",
    frame: str = "auto",
    max_offset: float | None = None,
    loss: str = "huber",
) -> MagResult:
    """Calibrate a magnetometer: hard iron, soft iron and, with an accelerometer, its axes.

    Parameters
    ----------
    raw : (n, 3) array, raw units
        The magnetometer's readings: every sample, still or moving.
    accel : Calibration or CalibrationResult, optional
        The accelerometer's calibration of the same session; with it the magnetometer is
        written in the calibrated accelerometer's axes, its rotation fixed by the dip over
        the still periods (a CalibrationResult brings them).
    still : StillPeriods, optional
        The session's still periods (default: the CalibrationResult's).
    time : (n,) array, s, optional
        The magnetometer's sample times on the accelerometer's clock (a separately sampled
        magnetometer); without it, sample `i` is the accelerometer's sample `i`.
    field : float or str, optional
        The local field strength: a number in `units` or a text such as ``"48uT"``.
    units : {"uT", "nT", "G", "mG"}, optional
        Output units (default: the field's; uT with `location`).
    location : (lat, lon) or (lat, lon, alt_m), optional
        Field strength and dip from the World Magnetic Model (pygeomag, the ``mag``
        extra); the fitted dip is checked against it.
    date : datetime.date or "YYYY-MM-DD", optional
        For `location` (default today).
    raw_units : {"uT", "nT", "G", "mG", "counts", "unknown"}
        What the magnetometer reports (for the plausibility checks and the output units
        without a field).
    frame : {"auto", "symmetric", "accelerometer"}
        "auto": the accelerometer's with `accel`, else symmetric.
    max_offset : float, optional
        The largest hard iron the sensor can hold, raw units (default: ArduPilot's 1800 mG
        in field units, a 16-bit full scale in counts).
    loss : {"huber", "cauchy", "soft_l1", "linear"}
        Robust loss, knee at `HUBER_SCALE` noise standard deviations.

    Returns
    -------
    MagResult

    Raises
    ------
    InsufficientDataError
        A cap of the sphere or a fit the directions cannot determine (``reason``
        "coverage" or "conditioning", naming the missing directions), a rotation to the
        accelerometer the still periods leave free ("rotation_free", "too_few_still"), or
        an implausible result ("field_implausible", "offset_implausible",
        "soft_iron_implausible").

    Examples
    --------
    >>> from accelcal.mag import mag_session
    >>> sim = mag_session(rng=1)
    >>> res = calibrate_mag(sim.raw, field="48uT", raw_units="uT")
    >>> bool(res.diagnostics.residual_pct < 1.0), res.calibration.frame
    (True, 'symmetric')
    """
    from .field import field_at

    checks_inputs(raw_units, frame, loss)
    x_raw = mag_samples(raw)
    t = _times(time, len(x_raw))
    if frame == "auto":
        frame = "symmetric" if accel is None else "accelerometer"
    if frame == "accelerometer" and accel is None:
        raise InputError(hinted(Hint("frame", "accelerometer"), " needs the accelerometer's "
                                "calibration (", Hint("accel"), ") and the session's still "
                                "periods"))
    wmm = None
    if location is not None:
        if field is not None:
            raise InputError(hinted("give the field strength (", Hint("field"),
                                    ") or a location (", Hint("location"), "), not both"))
        wmm = field_at(location, date)
    f_given = (wmm.field_ut, "uT") if wmm else None if field is None else parse_field(field,
                                                                                      units)
    out_units = _output_units(f_given, units, raw_units)
    if f_given is not None and out_units != f_given[1]:
        f_given = (f_given[0] * per_ut(out_units) / per_ut(f_given[1]), out_units)
    shift = x_raw.mean(axis=0)
    scale = float(np.sqrt(np.mean(np.sum((x_raw - shift) ** 2, axis=1))))
    x = (x_raw - shift) / scale
    p, sigma, nfev, ok = _fit_norms(x, loss)
    keep = np.abs(norm_residuals(p[:6], p[6:9], x)[0]) <= checks.INTERFERENCE_SIGMA * sigma
    if not keep.all():  # interference left out, as Magneto does: no pull on the result
        p, n_ev, ok = _solve(_Problem(x[keep], sigma), p, loss)
        nfev += n_ev
    _check_coverage(p, x, keep, _radius(f_given, raw_units, scale), -shift / scale)
    norm_f = _field_value(f_given, x_raw, out_units, raw_units)
    _plausible(p, shift, scale, norm_f, out_units, raw_units, max_offset)
    dip = None
    if frame == "accelerometer":
        p, dip, nfev2, ok2 = _fit_frame(p, x, sigma, keep, accel, still, x_raw, t, shift,
                                        scale, loss)
        nfev, ok = nfev + nfev2, ok and ok2
    result = _result(p, x, x_raw, t, sigma, keep, shift, scale, norm_f, out_units, raw_units,
                     dip, nfev, ok, "wmm" if wmm else "given" if f_given else "mean norm")
    result = _with_dip_check(result, wmm)
    for text in result.warnings:
        warnings.warn(text, AccelcalWarning, stacklevel=2)
    return result


def checks_inputs(raw_units: str, frame: str, loss: str) -> None:
    """Refuse options outside their choices (one line naming the argument)."""
    for name, value, allowed in (("raw_units", raw_units, MAG_RAW_UNITS),
                                 ("frame", frame, _FRAMES),
                                 ("loss", loss, ("huber", "cauchy", "soft_l1", "linear"))):
        if value not in allowed:
            raise InputError(f"`{name}` must be one of {', '.join(map(repr, allowed))}, "
                             f"got {value!r}")


def _output_units(f_given: tuple[float, str] | None, units: str | None, raw_units: str) -> str:
    if units is not None:
        if units not in FIELD_UNITS:
            raise InputError(f"`units` must be one of {', '.join(FIELD_UNITS)}, got {units!r}")
        if f_given is None and raw_units not in FIELD_UNITS:
            raise InputError(hinted("output units need a field strength (", Hint("field"),
                                    " or a location) when the raw units are not a field's "
                                    "(uT, nT, G, mG)"))
        return units
    if f_given is not None:
        return f_given[1]
    return raw_units if raw_units in FIELD_UNITS else "raw"


def _radius(f_given: tuple[float, str] | None, raw_units: str, scale: float) -> float | None:
    """The field's radius in standardised units, when the field and the raw units are
    known."""
    if f_given is None or raw_units not in FIELD_UNITS:
        return None
    return f_given[0] / per_ut(f_given[1]) * per_ut(raw_units) / scale


def _field_value(f_given: tuple[float, str] | None, x_raw: np.ndarray, units: str,
                 raw_units: str) -> Any:
    """The field strength in output units: the given one, or a function of the centre
    (the raw readings' mean norm about it, in the output units)."""
    if f_given is not None:
        return f_given[0]
    k = per_ut(units) / per_ut(raw_units) if units in FIELD_UNITS else 1.0
    return lambda c: k * float(np.mean(np.linalg.norm(x_raw - c, axis=1)))


def _check_coverage(p: np.ndarray, x: np.ndarray, keep: np.ndarray, radius: float | None,
                    zero: np.ndarray) -> None:
    """Refuse a session whose directions cannot determine the ellipsoid: too few sections
    of the sphere covered, or a parameter the directions dilute beyond `DOP_MAX`.
    `radius` is the field's radius in the standardised samples' units when the raw units
    and the field strength are known (None otherwise), `zero` the raw zero in them."""
    _, j = norm_residuals(p[:6], p[6:9], x[keep])
    dop, _ = dop_of(j, _S_NAMES + _C_NAMES)
    worst = max(dop.items(), key=lambda kv: kv[1])
    determined = worst[1] <= DOP_MAX
    v = (x - p[6:9]) @ sym(p[:6])
    about = "about the fitted centre"
    if not determined:  # the fitted centre means nothing: a sphere of the known radius
        v, about = _about_sphere(x[keep], radius, x, zero)
    u = v / np.maximum(np.linalg.norm(v, axis=1), 1e-300)[:, None]
    cov = checks.coverage_of(u, keep)
    if not determined or cov.fraction < checks.COVERAGE_MIN:
        raise checks.refusal(cov, None if determined else worst, DOP_MAX, about)


def _about_sphere(x: np.ndarray, radius: float | None, every: np.ndarray, zero: np.ndarray
                  ) -> tuple[np.ndarray, str]:
    """The samples `every` about the centre of the sphere of `radius` that best fits `x`
    (a cap of it places it well), or about the raw zero when the radius is unknown."""
    from scipy.optimize import least_squares

    if radius is None:
        return every - zero, "about the raw zero: the fit cannot place the centre"
    mean = x.mean(axis=0)
    normal = np.linalg.svd(x - mean, full_matrices=False)[2][-1]
    best = None
    for sign in (1.0, -1.0):
        c0 = mean + sign * normal * radius * 0.5

        def res(c: np.ndarray) -> np.ndarray:
            return np.linalg.norm(x - c, axis=1) - radius

        sol = least_squares(res, c0, method="lm", max_nfev=200)
        if best is None or sol.cost < best.cost:
            best = sol
    return every - best.x, "about the centre of a sphere of the field's radius"


def _plausible(p: np.ndarray, shift: np.ndarray, scale: float, norm_f: Any, units: str,
               raw_units: str, max_offset: float | None) -> None:
    centre = shift + scale * p[6:9]
    f = norm_f(centre) if callable(norm_f) else norm_f
    axes = np.linalg.eigvalsh(sym(p[:6])) * f / scale
    checks.check_plausible(f, units, raw_units, axes, centre, max_offset)


# ---------------------------------------------------------------------------------------
# The accelerometer's frame
# ---------------------------------------------------------------------------------------
def _proper_permutations() -> list[np.ndarray]:
    """The 24 rotations among signed permutation matrices, the identity first."""
    import itertools

    out = []
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1.0, -1.0), repeat=3):
            q = np.zeros((3, 3))
            q[np.arange(3), perm] = signs
            if np.linalg.det(q) > 0:
                out.append(q)
    out.sort(key=lambda q: -np.trace(q))
    return out


def _rotation_start(p: np.ndarray, xbar: np.ndarray, f: np.ndarray
                    ) -> tuple[np.ndarray, float]:
    """(R0, I0): the rotation and dip that best keep the dip constant with `S`, `c` fixed,
    from each of the 24 axis permutations (magnetometers are often mounted with their axes
    swapped or reversed against the accelerometer's) refined by least squares."""
    from scipy.optimize import least_squares

    v = (xbar - p[6:9]) @ sym(p[:6])
    v /= np.linalg.norm(v, axis=1)[:, None]
    rough = []
    for q in _proper_permutations():
        cosang = np.sum((f @ q) * v, axis=1)
        i0 = float(np.arcsin(np.clip(-np.median(cosang), -1, 1)))
        rough.append((float(np.sum((cosang + math.sin(i0)) ** 2)), i0, q))
    rough.sort(key=lambda r: r[0])
    best = (math.inf, np.eye(3), 0.0)
    for _, i0, q in rough[:4]:  # the axes that come nearest, refined

        def res(a: np.ndarray, q: np.ndarray = q) -> np.ndarray:
            return dip_residuals(p[:6], p[6:9], q, a[:3], a[3], xbar, f)[0]

        def jac(a: np.ndarray, q: np.ndarray = q) -> np.ndarray:
            return dip_residuals(p[:6], p[6:9], q, a[:3], a[3], xbar, f)[1][:, 9:]

        sol = least_squares(res, np.array([0.0, 0.0, 0.0, i0]), jac=jac, method="lm",
                            max_nfev=100)
        if sol.cost < best[0] - 1e-12:
            best = (float(sol.cost), q @ exp_so3(sol.x[:3]), float(sol.x[3]))
    return best[1], best[2]


def _dip_scatter(d: np.ndarray, var: np.ndarray, dof: int) -> float:
    """tau^2 (rad^2) with sum d^2 / (var + tau^2) = dof, or 0 when the noise explains the
    residuals (their chi^2 within two of its standard deviations of its mean)."""
    from scipy.optimize import brentq

    def chi2(t2: float) -> float:
        return float(np.sum(d * d / (var + t2)))

    if dof <= 0 or chi2(0.0) <= dof + 2.0 * math.sqrt(2.0 * dof):
        return 0.0
    return float(brentq(lambda t2: chi2(t2) - dof, 0.0, float(np.sum(d * d)) / dof + 1e-30,
                        xtol=1e-30, rtol=1e-6))


def _fit_frame(p: np.ndarray, x: np.ndarray, sigma: float, keep: np.ndarray, accel: Any,
               still: Any, x_raw: np.ndarray, t: np.ndarray | None, shift: np.ndarray,
               scale: float, loss: str):
    """The 13-parameter fit in the accelerometer's frame; returns (parameters with the
    rotation folded in, dip facts, evaluations, converged)."""
    means, f, var_u, n_mag = _still_inputs(accel, still, x_raw, t)
    k = len(means)
    if k < MIN_STILL:
        raise checks.insufficient(
            "too_few_still",
            f"magnetometer: {k} still period{'s' if k != 1 else ''} with magnetometer samples "
            f"cannot fix its rotation to the accelerometer (the dip and three angles need at "
            f"least {MIN_STILL}, turned about different axes): hold the sensor still in more "
            + hinted("poses, or calibrate the magnetometer alone (",
                     Hint("frame", "symmetric"), ")"))
    xbar = (means - shift) / scale
    r0, i0 = _rotation_start(p, xbar, f)
    var = var_u + sigma ** 2 / n_mag
    tau2 = float(np.mean(dip_residuals(p[:6], p[6:9], r0, np.zeros(3), i0, xbar, f)[0] ** 2))
    q = np.concatenate([p, np.zeros(3), [i0]])
    nfev, ok = 0, True
    for _ in range(4):
        prob = _Problem(x[keep], sigma, xbar, f, np.sqrt(var + tau2), r0)
        q, n_ev, ok = _solve(prob, q, loss)
        nfev += n_ev
        d = dip_residuals(q[:6], q[6:9], r0, q[9:12], q[12], xbar, f)[0]
        new = _dip_scatter(d, var, k - 4)
        done = abs(math.sqrt(new) - math.sqrt(tau2)) <= 0.1 * math.sqrt(new) + 1e-9
        tau2 = new
        if done:
            break
    prob = _Problem(x[keep], sigma, xbar, f, np.sqrt(var + tau2), r0)
    _check_rotation(prob, q, r0)
    d = dip_residuals(q[:6], q[6:9], r0, q[9:12], q[12], xbar, f)[0]
    facts = {"prob": prob, "r0": r0, "k": k, "rms_deg": math.degrees(math.sqrt(np.mean(d * d))),
             "scatter_deg": math.degrees(math.sqrt(tau2))}
    return q, facts, nfev, ok


def _check_rotation(prob: _Problem, q: np.ndarray, r0: np.ndarray) -> None:
    """Refuse a rotation to the accelerometer that the still periods leave free, naming
    the axis (in the accelerometer's axes) about which it is free."""
    d, jd = dip_residuals(q[:6], q[6:9], r0, q[9:12], q[12], prob.xbar, prob.f)
    j = jd[:, 9:]  # rotation and dip, per radian of dip residual
    normal = j.T @ j / len(j)
    a, b, c = normal[:3, :3], normal[:3, 3:], normal[3:, 3:]
    schur = a - b @ np.linalg.pinv(c) @ b.T  # the dip profiled out
    ev, vec = np.linalg.eigh(schur)
    if ev[0] > 1.0 / DOP_MAX ** 2:
        return
    rot = r0 @ exp_so3(q[9:12])
    axis = rot @ vec[:, 0]
    axis *= np.sign(axis[np.argmax(np.abs(axis))])
    name = "xyz"[int(np.argmax(np.abs(axis)))]
    raise checks.insufficient(
        "rotation_free",
        f"magnetometer: the {len(d)} still periods are turned from one another about one axis "
        f"only (near the accelerometer's {name} axis: {axis[0]:+.2f}, {axis[1]:+.2f}, "
        f"{axis[2]:+.2f}), so the magnetometer's rotation about it is free (dilution of "
        f"precision {1.0 / math.sqrt(max(ev[0], 1e-300)):.0f}): add still poses turned about "
        + hinted("another axis (tip the sensor onto another face), or calibrate the "
                 "magnetometer alone (", Hint("frame", "symmetric"), ")"))


# ---------------------------------------------------------------------------------------
# The result
# ---------------------------------------------------------------------------------------
def _outputs(q: np.ndarray, r0: np.ndarray | None, shift: np.ndarray, scale: float,
             norm_f: Any) -> np.ndarray:
    """(matrix row by row, offset, scale factors, field, dip in degrees): the figures of the
    normalised parameters `q`, in output and raw units."""
    centre = shift + scale * q[6:9]
    f = norm_f(centre) if callable(norm_f) else norm_f
    s = sym(q[:6]) * f / scale
    m = s if r0 is None else r0 @ exp_so3(q[9:12]) @ s
    dip = [math.degrees(q[12])] if r0 is not None else []
    return np.concatenate([m.ravel(), -m @ centre, np.linalg.eigvalsh(s), [f], dip])


def _covariance(prob: _Problem, q: np.ndarray) -> np.ndarray:
    """Covariance of the normalised parameters (`accelcal.estimate.covariance` of the
    whitened residuals; the interference is left out of them, so no residual is capped),
    the ellipsoid's part scaled by the samples' correlation (`correlation_ratio`)."""
    z, j = prob.evaluate(q)
    cov = covariance(j, z, len(q), cap=None)
    n = len(prob.x)
    k = math.sqrt(correlation_ratio(z[:n], j[:n, :9]))
    cov[:9, :] *= k
    cov[:, :9] *= k
    return cov


def correlation_ratio(z: np.ndarray, j: np.ndarray) -> float:
    """The batch-means ratio k^2 of the samples' whitened residuals `z` ((n,), in time
    order) and Jacobian `j` ((n, p)): the variance their scores show over `BATCHES`
    consecutive batches over the one independent samples would give; 1 while it lies
    within twice its spread of 1 (or too few samples to tell)."""
    n, p = j.shape
    b = min(BATCHES, n // MIN_PER_BATCH)
    if b < 8:
        return 1.0
    s2 = float(z @ z) / max(n - p, 1)
    edges = np.linspace(0, n, b, endpoint=False).astype(int)
    g = np.add.reduceat(j * z[:, None], edges)
    h_inv = np.linalg.pinv(j.T @ j)
    k2 = float(np.trace(h_inv @ (g.T @ g))) * b / (b - 1) / (p * max(s2, 1e-300))
    # its spread for independent samples: batch b's term is a quadratic form in a normal
    # vector of covariance H_b, of variance 2 tr((H^-1 H_b)^2)
    a = np.array([h_inv @ (jb.T @ jb) for jb in np.split(j, edges[1:])])
    spread = math.sqrt(2.0 * float(np.einsum("bij,bji->", a, a))) / p
    return k2 if k2 > 1.0 + 2.0 * spread else 1.0


def _propagate(q: np.ndarray, cov: np.ndarray, r0: np.ndarray | None, shift: np.ndarray,
               scale: float, norm_f: Any) -> tuple[np.ndarray, np.ndarray]:
    """The outputs (`_outputs`) and their covariance, by central differences of the
    (smooth, noise-free) map from the parameters."""
    out0 = _outputs(q, r0, shift, scale, norm_f)
    jac = np.zeros((len(out0), len(q)))
    for i in range(len(q)):
        h = 1e-6 * max(1.0, abs(q[i]))
        dq = np.zeros(len(q))
        dq[i] = h
        jac[:, i] = (_outputs(q + dq, r0, shift, scale, norm_f)
                     - _outputs(q - dq, r0, shift, scale, norm_f)) / (2 * h)
    return out0, propagate(cov, jac)


def _result(q, x, x_raw, t, sigma, keep, shift, scale, norm_f, units, raw_units, dip, nfev,
            ok, source) -> MagResult:
    prob = dip["prob"] if dip else _Problem(x[keep], sigma)
    r0 = dip["r0"] if dip else None
    out, cov_out = _propagate(q, _covariance(prob, q), r0, shift, scale, norm_f)
    sd = np.sqrt(np.maximum(np.diag(cov_out), 0.0))
    m, b, f = out[:9].reshape(3, 3), out[9:12], float(out[15])
    cal = MagCalibration(m, b, units, raw_units, f,
                         float(out[16]) if dip else None, float(sd[16]) if dip else None,
                         "accelerometer" if dip else "symmetric")
    cov_c = _covariance(prob, q)[6:9, 6:9] * scale ** 2
    rot_deg = None
    if dip:
        rot = r0 @ exp_so3(q[9:12])
        rot_deg = np.degrees(np.sqrt(np.maximum(np.diag(
            rot @ _covariance(prob, q)[9:12, 9:12] @ rot.T), 0.0)))
    unc = MagUncertainty(matrix=sd[:9].reshape(3, 3), offset=sd[9:12],
                         hard_iron=np.sqrt(np.maximum(np.diag(cov_c), 0.0)),
                         axes_pct=100.0 * sd[12:15] / out[12:15],
                         field=0.0 if source != "mean norm" else float(sd[15]),
                         covariance=cov_out[:12, :12],
                         dip_deg=float(sd[16]) if dip else None, rotation_deg=rot_deg)
    return MagResult(cal, unc, *_diagnostics(q, x, x_raw, t, sigma, keep, cal, prob, dip, nfev,
                                             ok, source))


def _diagnostics(q, x, x_raw, t, sigma, keep, cal, prob, dip, nfev, ok, source):
    """The fit's diagnostics and warnings."""
    m = cal.apply(x_raw)
    norms = np.linalg.norm(m, axis=1)
    resid = norms[keep] - cal.field
    raw_norm = np.linalg.norm(x_raw, axis=1)  # what the uncalibrated sensor shows
    before = 100.0 * float(np.std(raw_norm) / np.mean(raw_norm))
    _, j = norm_residuals(q[:6], q[6:9], x[keep])
    dop, cond = dop_of(j, _S_NAMES + _C_NAMES)
    u = m / np.maximum(norms, 1e-300)[:, None]
    cov = checks.coverage_of(u, keep)
    variation = checks.field_variation(norms, t, cal.field)
    n_bad = int(np.sum(~keep))
    notes: list[str] = []
    if n_bad > 0.01 * len(keep):
        notes.append(Notice(
            f"magnetometer: {n_bad} samples ({100.0 * n_bad / len(keep):.1f} %) lie more than "
            f"{checks.INTERFERENCE_SIGMA:.0f} noise sigma off the field (interference: a "
            "motor, current or steel nearby); they were down-weighted and left out of the "
            "figures", kind="interference",
            fix="calibrate away from motors, cables and steel, with the motors off"))
    if variation > checks.FIELD_VARIATION_PCT:
        notes.append(Notice(
            f"magnetometer: the field strength changes by {variation:.1f} % over the session "
            "(medians over time windows): a moving magnet, a current switched on, or the "
            "sensor's temperature; the calibration assumes a constant field",
            kind="field-varies", fix="record again away from changing currents and magnets"))
    if not ok:
        notes.append(Notice("magnetometer: the fit stopped before converging; check the "
                            "residuals", kind="convergence", fix=""))
    if source == "mean norm":
        notes.append(Notice(
            f"magnetometer: no field strength given: the calibrated field is the raw readings' "
            f"mean norm ({cal.field:.4g} {cal.units})", kind="field-scale",
            fix=hinted("give the local field strength (", Hint("field", "48uT"),
                       ") or the location (", Hint("location"), ")")))
    diag = MagDiagnostics(
        n_samples=len(x_raw), noise=float(sigma * cal.field), residual_rms=_rms(resid),
        residual_pct=100.0 * _rms(resid) / cal.field, residual_before_pct=before,
        interference=n_bad, coverage=cov, dop=dop, condition=cond,
        n_still=dip["k"] if dip else 0,
        dip_rms_deg=dip["rms_deg"] if dip else float("nan"),
        dip_scatter_deg=dip["scatter_deg"] if dip else 0.0, field_source=source,
        field_variation_pct=variation, iterations=nfev, converged=ok)
    return diag, tuple(notes)


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(x * x))) if len(x) else float("nan")


def _with_dip_check(res: MagResult, wmm: Any) -> MagResult:
    """A warning when the fitted dip disagrees with the World Magnetic Model's at the
    location given (beyond three of their combined sigmas and a degree)."""
    cal = res.calibration
    if wmm is None or cal.dip_deg is None:
        return res
    sigma = math.hypot(cal.dip_sigma_deg or 0.0, wmm.dip_sigma_deg)
    if abs(cal.dip_deg - wmm.dip_deg) <= max(3.0 * sigma, 1.0):
        return res
    from dataclasses import replace

    note = Notice(
        f"magnetometer: the fitted dip {cal.dip_deg:.2f} deg differs from the World Magnetic "
        f"Model's {wmm.dip_deg:.2f} deg at the location given: a wrong location or date, "
        "steel near the still poses, or a rotation the session barely fixes",
        kind="dip-mismatch", fix=hinted("check ", Hint("location"), " and ", Hint("date"),
                                        ", and calibrate away from steel"))
    return replace(res, warnings=(*res.warnings, note))

