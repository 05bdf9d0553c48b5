r"""The Ferraris protocol: six labelled faces and a full turn about each axis.

Ferraris, Grimaldi and Parvis, "Procedure for effortless in-field calibration of three-axial
rate gyro and accelerometers", Sensors and Materials 7 (1995) 311-330; the section list as
imucal (mad-lab-fau) writes it: an object of sections ``x_p x_a y_p y_a z_p z_a x_rot y_rot
z_rot``, each ``{"start": i, "end": j}`` in samples (``end`` excluded).

- The faces (``x_p``: +x up, ``x_a``: +x down, ...) are six labelled still periods: they give
  the accelerometer (`accelcal.calibrate` with ``model='full'``, the labelled frame) and the
  gyroscope's zero-rate reading `c` (their weighted mean rate).
- Each turn is a full turn (360 degrees unless told) about the vertical with its axis up
  (``x_rot`` in the ``x_p`` position, ...). The integrated raw rate over turn `j`,
  :math:`W_j = \sum_k (\rho_k - c)\,\Delta t_k`, must be the turn's angle about the vertical,
  seen in body axes as the accelerometer's gravity direction :math:`u_j` during the turn:
  :math:`M_g W_j = \theta_j u_j` (Ferraris Eq. 13-15, with the measured axis in place of the
  nominal one), so :math:`M_g = [\theta_1 u_1, \theta_2 u_2, \theta_3 u_3]\, W^{-1}`: all 9
  terms at once. The turn's sign is read from the data, taking the gains positive.

The 1-sigma figures propagate the gyro noise over the turns, the zero-rate reading's
uncertainty and a turn-angle uncertainty of 0.5 degrees (a turn against a table edge). The
moves between consecutive faces, not used by the fit, give the per-move residual.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from .._blas import single_threaded
from .._errors import InputError, InsufficientDataError
from .._hints import message_of
from .._provenance import stamp, stamped
from ..fit import CalibrationResult, fit
from ..recording import Recording
from ..still import StillPeriods, guess_units
from .fit import (
    Session,
    _forces,
    _gravity_directions,
    _in_units,
    _rms,
    _samples,
    _time_of,
    gyro_samples,
    uncertainty_of,
)
from .model import GYRO_RAW_UNITS, GyroCalibration, GyroDiagnostics, GyroResult, to_output
from .moves import build_moves, still_rates, still_regression

__all__ = ["FERRARIS_SECTIONS", "FerrarisResult", "ferraris", "sections_from_json"]

FERRARIS_SECTIONS: tuple[str, ...] = ("x_p", "x_a", "y_p", "y_a", "z_p", "z_a",
                                      "x_rot", "y_rot", "z_rot")
_FACES = FERRARIS_SECTIONS[:6]  # in the order of accelcal's pose codes +x -x +y -y +z -z
_TURNS = FERRARIS_SECTIONS[6:]
_TURN_SIGMA_DEG = 0.5


@dataclass(frozen=True, eq=False)
class FerrarisResult:
    """Both calibrations of a Ferraris session.

    Attributes
    ----------
    accel : CalibrationResult
        The accelerometer, model ``full`` from the six labelled faces.
    gyro : GyroResult
        The gyroscope in that accelerometer's frame.
    """

    accel: Any
    gyro: GyroResult


def sections_from_json(text: str) -> dict[str, tuple[int, int]]:
    """The sections of imucal's section-list JSON, as ``{name: (start, end)}``.

    Both of pandas' layouts are read: one object per section (``{"x_p": {"start": 540,
    "end": 1271}, ...}``, imucal's example file) and one object per column (``{"start":
    {"x_p": 540, ...}, "end": {...}}``, ``DataFrame.to_json()``).

    Examples
    --------
    >>> sections_from_json('{"start": {"x_p": 5}, "end": {"x_p": 9}}')
    {'x_p': (5, 9)}
    """
    try:
        d = json.loads(text)
    except (json.JSONDecodeError, TypeError) as exc:
        raise InputError("not a section list: not valid JSON: " + message_of(exc)) from None
    if isinstance(d, dict) and set(d) == {"start", "end"} and isinstance(d["start"], dict):
        d = {k: {"start": v, "end": d["end"].get(k)} for k, v in d["start"].items()}
    if not isinstance(d, dict):
        raise InputError("not a section list: a JSON object of sections is needed")
    out = {}
    for name, sec in d.items():
        if not (isinstance(sec, dict) and all(_whole(sec.get(k)) for k in ("start", "end"))):
            raise InputError(f"section {name!r} must be {{\"start\": i, \"end\": j}} with "
                             f"whole sample numbers, got {str(sec)[:60]}")
        out[str(name)] = (int(sec["start"]), int(sec["end"]))
    return out


def _whole(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and float(x).is_integer()


def _check_sections(sections: Any, n: int) -> dict[str, tuple[int, int]]:
    if isinstance(sections, str):
        sections = sections_from_json(sections)
    if not isinstance(sections, dict):
        raise InputError("`sections` must map the section names to (start, end) sample "
                         f"ranges, got {type(sections).__name__}")
    missing = [s for s in FERRARIS_SECTIONS if s not in sections]
    if missing:
        raise InputError(f"the section list lacks {', '.join(missing)}: the Ferraris protocol "
                         "needs the six faces and the three turns")
    out = {}
    for name in FERRARIS_SECTIONS:
        a, b = (int(v) for v in sections[name])
        if not 0 <= a < b <= n or b - a < 2:
            raise InputError(f"section {name!r} ({a} to {b}) must be a range of at least 2 "
                             f"samples within the recording's {n}")
        out[name] = (a, b)
    return out


def _faces(acc: np.ndarray, time: np.ndarray, sec: dict[str, tuple[int, int]],
           units: str) -> StillPeriods:
    """The six faces as labelled still periods."""
    start = np.array([sec[f][0] for f in _FACES])
    stop = np.array([sec[f][1] for f in _FACES])
    mean = np.array([acc[a:b].mean(axis=0) for a, b in zip(start, stop, strict=True)])
    std = np.array([acc[a:b].std(axis=0, ddof=1) for a, b in zip(start, stop, strict=True)])
    return StillPeriods(start=start, stop=stop, t_start=time[start], t_stop=time[stop - 1],
                        n=stop - start, mean=mean, std=std, temperature=np.full(6, np.nan),
                        pose=np.arange(6, dtype=np.int8), units=units, info={"source": "ferraris"})


@single_threaded
def ferraris(
    acc: Recording | np.ndarray,
    gyro: np.ndarray,
    sections: Any,
    *,
    fs: float | None = None,
    units: str = "rad/s",
    raw_units: str = "unknown",
    accel_units: str = "g",
    gravity: float | None = None,
    turn_deg: float = 360.0,
    model: str = "full",
) -> FerrarisResult:
    """Calibrate accelerometer and gyroscope from a Ferraris session.

    Parameters
    ----------
    acc : Recording or (n, 3) array, raw units
        The accelerometer (a Recording brings its times or `fs`).
    gyro : (n, 3) array, raw units
        The gyroscope at the same times.
    sections : dict or str
        ``{name: (start, end)}`` sample ranges, or imucal's section-list JSON text
        (`sections_from_json`).
    fs : float, optional
        Sample rate in Hz, when the Recording has no times.
    units : {"rad/s", "deg/s"}
        The gyroscope's output units.
    raw_units : {"counts", "rad/s", "deg/s", "unknown"}
        What the gyroscope reports (recorded).
    accel_units, gravity
        The accelerometer's output units and local gravity (`accelcal.calibrate`).
    turn_deg : float
        The angle of each turn, degrees (720 for two turns on a turntable).
    model : {"full", "full+g"}
        "full+g" also fits the bias's g-sensitivity from the six faces (the mean rate of
        face i is ``c + K f_i``), as imucal does, and removes it from the turns' integrals
        (each turn's specific force that of its face).

    Returns
    -------
    FerrarisResult
    """
    if raw_units not in GYRO_RAW_UNITS:
        raise InputError(f"`raw_units` must be one of {', '.join(map(repr, GYRO_RAW_UNITS))}, "
                         f"got {raw_units!r}")
    if model not in ("full", "full+g"):
        raise InputError(f"the Ferraris protocol fits the gyroscope's model 'full' or "
                         f"'full+g', got {model!r}")
    if not (math.isfinite(turn_deg) and turn_deg > 0):
        raise InputError(f"`turn_deg` must be a positive angle in degrees, got {turn_deg}")
    a = _samples(acc.acc if isinstance(acc, Recording) else acc, "acc")
    g = gyro_samples(gyro)
    if len(g) != len(a):
        raise InputError(f"`gyro` has {len(g)} samples and `acc` {len(a)}: put the gyroscope "
                         "on the accelerometer's sample times first (accelcal.gyro.align)")
    t = _time_of(acc, len(a), fs, None)
    sec = _check_sections(sections, len(a))
    faces = _faces(a, t, sec, acc.units if isinstance(acc, Recording) else "unknown")
    acc_res = _fit_faces(faces, accel_units, gravity)
    gyro_res = _gyro(Session(a, g, t, acc_res.calibration, faces), sec,
                     math.radians(turn_deg), raw_units, model)
    return FerrarisResult(acc_res, _in_units(gyro_res, units, to_output(units)))


def _fit_faces(faces: StillPeriods, units: str, gravity: float | None) -> CalibrationResult:
    """The accelerometer's `full` fit of the six faces, stamped with its provenance (raw
    units guessed from the faces' means when they do not say, as `accelcal.calibrate` does
    for still periods)."""
    prov = stamp(faces)
    raw = faces.units
    if raw == "unknown":
        raw = guess_units(faces.mean)
        if raw != "unknown":
            prov["raw_units_guessed"] = raw
    return stamped(fit(faces, model="full", units=units, gravity=gravity, raw_units=raw), prov)


def _turn_sums(s: Session, sec: dict[str, tuple[int, int]], c: np.ndarray,
               k: np.ndarray | None = None):
    """Per turn: integrated raw rate W_j (columns, raw units x s, the rate at rest
    removed), the turn's axis u_j (columns: the label of its face, +x for ``x_rot``) and the
    variance of its components from the noise of that face's mean, duration and sum of
    dt^2.

    The accelerometer's frame is the faces' (model ``full`` maps each face onto its label),
    and the turn is made on the face, about the vertical (Ferraris's protocol, Eq. 15):
    in that frame its axis is the label itself. Not the direction the accelerometer reads
    while turning: a sensor off the turn's centre reads the centripetal acceleration too
    (at a turn in 6 s and 5 cm, 5 mg: a 0.3-degree tilt); nor the face's calibrated
    direction, which carries the accelerometer fit's residual. On imucal's example session
    the moves' gravity residual is 0.711 deg with the first, 0.673 with the second and
    0.638 with the label (imucal's own calibration: 0.671). `s.still` holds the faces in
    the order of `_FACES`."""
    w, axes, var_u = np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3))
    span, dt2 = np.empty(3), np.empty(3)
    faces = s.still
    for j, name in enumerate(_TURNS):
        a, b = sec[name]
        rho = 0.5 * (s.gyro[a:b - 1] + s.gyro[a + 1:b])  # interval means
        dt = np.diff(s.time[a:b])
        face = 2 * j  # x_p, y_p, z_p: the position the turn is made in
        f = s.accel.apply(faces.mean[face: face + 1])[0]
        norm = np.linalg.norm(f)
        rest = c if k is None else c + k @ (f / norm)  # the rate at rest here
        w[:, j] = ((rho - rest) * dt[:, None]).sum(axis=0)  # Eq. (13)
        axes[:, j] = np.eye(3)[j]
        spread = (faces.std[face] ** 2) @ (s.accel.matrix ** 2).T  # per calibrated axis
        var_u[:, j] = spread / faces.n[face] / norm ** 2
        span[j], dt2[j] = dt.sum(), float(dt @ dt)
    return w, axes, var_u, span, dt2


def _matrix(w: np.ndarray, axes: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """Mg with Mg W = [theta_j u_j] (Eq. 15 with the measured axes)."""
    return (axes * theta[None, :]) @ np.linalg.inv(w)


def _gyro(s: Session, sec: dict[str, tuple[int, int]], angle: float,
          raw_units: str, model: str = "full") -> GyroResult:
    faces = s.still
    c, sig_c, noise, _ = still_rates(s.gyro, faces.start, faces.stop)
    k = sig_k = None
    if model == "full+g":  # the faces' mean rates: c + K f, f in g
        f = s.accel.apply(faces.mean)
        c, sig_c, k, sig_k = still_regression(s.gyro, faces.start, faces.stop,
                                              f / np.linalg.norm(f, axis=1, keepdims=True))
    w, axes, var_u, span, dt2 = _turn_sums(s, sec, c, k)
    if not abs(np.linalg.det(w)) > 1e-12 * np.prod(np.linalg.norm(w, axis=0)):
        raise InsufficientDataError(
            "the three turns' integrated rates are not independent: turn about x in the x_p "
            "position, about y in y_p and about z in z_p, a full turn each")
    theta = angle * np.sign(np.diag(axes) * np.diag(w))  # gains taken positive
    mg = _matrix(w, axes, theta)
    cal = GyroCalibration(mg, -mg @ c, "rad/s", raw_units,
                          None if k is None else -mg @ k)
    var_in = np.concatenate([np.outer(noise ** 2, dt2).T.ravel(), sig_c ** 2,
                             np.full(3, math.radians(_TURN_SIGMA_DEG) ** 2), var_u.T.ravel()])
    cov = _covariance(np.concatenate([(w + np.outer(c, span)).T.ravel(), c, theta,
                                      axes.T.ravel()]), span, var_in)
    order = np.argsort(faces.start)
    ordered = Session(s.acc, s.gyro, s.time, s.accel, faces.select(order))
    u, var_u = _gravity_directions(ordered)
    rates = s.gyro if k is None else s.gyro - _forces(ordered)[0] @ k.T
    moves = build_moves(rates, s.time, ordered.still.start, ordered.still.stop, u, var_u)
    resid = np.degrees(moves.angles(mg, c))
    unc = uncertainty_of(cal, cov)
    if sig_k is not None:  # G = -Mg K: the gains' own error is far smaller
        unc = replace(unc, g_sensitivity=np.sqrt((mg ** 2) @ (sig_k ** 2)))
    diag = GyroDiagnostics(
        method="ferraris", model=model, n_still=len(faces), moves=moves.ranges,
        residual_deg=resid, rms_deg=_rms(resid),
        turned_deg=np.degrees(np.abs(mg @ w).sum(axis=1)), skipped=moves.skipped)
    return GyroResult(cal, unc, diag)


def _covariance(x0: np.ndarray, span: np.ndarray, var_in: np.ndarray) -> np.ndarray:
    """Covariance of (Mg row by row, Bg) from independent inputs x0 = (turn sums W0 by
    column, zero-rate reading, turn angles, turn axes by column) of variances `var_in`:
    linear propagation through the closed form (its Jacobian by central differences; the
    formula is smooth and exact, no noisy integral is differenced)."""
    def out(x: np.ndarray) -> np.ndarray:
        wx, cx, tx, ax = x[:9].reshape(3, 3).T, x[9:12], x[12:15], x[15:].reshape(3, 3).T
        m = _matrix(wx - np.outer(cx, span), ax, tx)
        return np.concatenate([m.ravel(), -m @ cx])

    jac = np.empty((12, len(x0)))
    for k in range(len(x0)):
        h = 1e-6 * max(abs(x0[k]), math.sqrt(var_in[k]), 1e-12)
        e = np.zeros(len(x0))
        e[k] = h
        jac[:, k] = (out(x0 + e) - out(x0 - e)) / (2 * h)
    return (jac * var_in) @ jac.T
