"""The whole IMU: the accelerometer's calibration, then the gyroscope's (and the
magnetometer's) on top of it.

`calibrate_imu` is the front door: the accelerometer is fitted exactly as `calibrate` fits
it (the same still periods, the same model), and the gyroscope is fitted in that
accelerometer's frame from the moves between the still periods (`accelcal.gyro`, imu_tk's
method) or from a Ferraris session's labelled faces and turns (imucal's section list). The
calibration file holds them all (`accelcal.imu_calibration.ImuCalibration`, its one JSON
form): the accelerometer's ``matrix`` and ``offset`` as before, and ``gyroscope`` and
``magnetometer`` sections that readers of the accelerometer alone ignore.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ._errors import InputError, InsufficientDataError
from ._hints import Hint, hinted
from .imu_calibration import ImuCalibration, _gyroscope
from .options import FitOptions, StillOptions
from .recording import Recording

__all__ = ["GYRO_UNITS", "GyroOptions", "ImuCalibration", "ImuResult", "calibrate_imu",
           "gyro_section", "join_gyro"]

GYRO_UNITS: tuple[str, ...] = ("rad/s", "deg/s")
_GYRO_RAW_UNITS = ("counts", "rad/s", "deg/s", "unknown")
_METHODS = ("moves", "ferraris")


@dataclass(frozen=True)
class GyroOptions:
    """How the gyroscope is fitted (see `accelcal.gyro.calibrate_gyro`).

    `method` "moves" (rotations between still periods) or "ferraris" (with `sections`, the
    imucal section list ``{name: (start, end)}``); `model` "full", "full+g" or "bias";
    output `units` rad/s or deg/s; `raw_units` what the gyroscope reports.
    """

    method: str = "moves"
    model: str = "full"
    units: str = "rad/s"
    raw_units: str = "unknown"
    sections: Any = None

    def __post_init__(self) -> None:
        from .gyro import GYRO_MODELS

        for name, value, allowed in (("method", self.method, _METHODS),
                                     ("gyro_model", self.model, GYRO_MODELS),
                                     ("gyro_units", self.units, GYRO_UNITS),
                                     ("gyro_raw_units", self.raw_units, _GYRO_RAW_UNITS)):
            if value not in allowed:
                raise InputError(f"`{name}` must be one of {', '.join(allowed)}, "
                                 f"got {value!r}")
        if (self.method == "ferraris") != (self.sections is not None):
            raise InputError(hinted("the Ferraris method needs its section list (",
                                    Hint("sections"), "), and only it takes one"))


@dataclass(frozen=True, eq=False)
class ImuResult:
    """The calibrations of an IMU session: the accelerometer's, and the gyroscope's and the
    magnetometer's where the session has them (None otherwise)."""

    accelerometer: Any  # CalibrationResult
    gyroscope: Any  # accelcal.gyro.GyroResult, or None
    magnetometer: Any = None  # accelcal.mag.MagResult, or None

    @property
    def calibration(self) -> Any:
        """The accelerometer's `Calibration` (what `apply` applies to `acc`)."""
        return self.accelerometer.calibration

    @property
    def imu_calibration(self) -> ImuCalibration:
        """The sensors' calibrations, without the fits' uncertainty and diagnostics."""
        return ImuCalibration(
            self.accelerometer.calibration,
            None if self.gyroscope is None else self.gyroscope.calibration,
            None if self.magnetometer is None else self.magnetometer.calibration)

    @property
    def status(self) -> Any:
        """The accelerometer fit's `Status` (the gyroscope's own facts are in its result)."""
        return self.accelerometer.status

    def to_dict(self) -> dict[str, Any]:
        """The calibration file (`ImuCalibration.document`): the accelerometer's result, the
        gyroscope's and the magnetometer's as its ``gyroscope`` and ``magnetometer``
        sections (which readers of the accelerometer alone ignore); `ImuCalibration.load`
        reads it."""
        return ImuCalibration.document(
            self.accelerometer.to_dict(),
            None if self.gyroscope is None else self.gyroscope.to_dict(),
            None if self.magnetometer is None else self.magnetometer.to_dict())

    def __str__(self) -> str:
        parts = [self.accelerometer.details(), self.gyroscope, self.magnetometer]
        return "\n\n".join(str(p) for p in parts if p is not None)


def calibrate_imu(recording: Recording, *, gyro: Recording | None = None,
                  fit: FitOptions | None = None, still: StillOptions | None = None,
                  gyro_options: GyroOptions | None = None) -> ImuResult:
    """Calibrate the accelerometer and the gyroscope of one session.

    Parameters
    ----------
    recording : Recording
        The session: `acc`, and `gyro` when the same file holds the rates.
    gyro : Recording, optional
        A separately sampled gyroscope (its `acc` holds the rates, with its own `time`):
        interpolated onto the accelerometer's times; refused when the two do not overlap.
    fit, still : optional
        The accelerometer's options, as for `accelcal.calibrate`.
    gyro_options : GyroOptions, optional

    Returns
    -------
    ImuResult
    """
    from . import gyro as gy
    from .pipeline import calibrate

    fit = fit or FitOptions()
    still = still or StillOptions()
    go = gyro_options or GyroOptions()
    rates = _rates(recording, gyro)
    if go.method == "ferraris":
        res = gy.ferraris(recording, rates, go.sections, units=go.units,
                          raw_units=go.raw_units, accel_units=fit.units, gravity=fit.gravity,
                          model=go.model)
        return ImuResult(res.accel, res.gyro)
    accel = calibrate(recording, model=fit.model, solver=fit.solver, units=fit.units,
                      gravity=fit.gravity, loss=fit.loss, temperature=fit.temperature,
                      raw_units=fit.raw_units, window=still.window,
                      threshold=still.threshold, min_duration=still.min_duration)
    g = gy.calibrate_gyro(recording, rates, accel, time=_times(recording), model=go.model,
                          units=go.units, raw_units=go.raw_units, loss=fit.loss)
    _check_moves(g, accel.still)
    return ImuResult(accel, g)


_MAX_MOVE_RMS_DEG = 5.0  # a calibrated gyroscope carries gravity within a degree or so


def _check_moves(g: Any, still: Any) -> None:
    """Refuse a gyroscope whose calibrated rates do not carry gravity from one still period
    to the next: not this session's gyroscope, not its time, or not a gyroscope."""
    rms = g.diagnostics.rms_deg
    if g.diagnostics.model != "bias" and not rms <= _MAX_MOVE_RMS_DEG:
        exc = InsufficientDataError(
            f"the gyroscope's rates do not turn gravity from one still period to the next: "
            f"per-move residual {rms:.3g} degrees RMS (a calibrated gyroscope stays within "
            + hinted("about a degree); check that ", Hint("gyro"), " is this session's "
                     "gyroscope, on the accelerometer's clock, and in its own columns"))
        exc.reason, exc.periods = "moves_do_not_fit", g.diagnostics.n_still
        exc.still = still  # the accelerometer's periods: a refusal report needs no re-read
        raise exc


def _times(rec: Recording) -> np.ndarray:
    """Sample times, s: the recording's own, else from its rate (a chunk's counted from the
    recording's first sample, ``metadata["chunk_start"]``)."""
    if rec.time is not None:
        return np.asarray(rec.time, dtype=float)
    first = int((rec.metadata or {}).get("chunk_start", 0))
    return (first + np.arange(len(rec))) / rec.fs


def _rates(rec: Recording, gyro: Recording | None) -> np.ndarray:
    """The gyroscope's samples at the accelerometer's times, checked before any fit
    (`accelcal.gyro.fit.gyro_samples`: finite, in range, not a dead gyroscope)."""
    from .gyro import align
    from .gyro.fit import gyro_samples

    if gyro is None:
        if rec.gyro is None:
            raise InputError(hinted("the recording has no gyroscope columns (gx, gy, gz, "
                                    "gyro_x, ...): give the gyroscope's file (", Hint("gyro"),
                                    ")"))
        return gyro_samples(rec.gyro)
    if rec.gyro is not None:
        raise InputError("the recording has gyroscope columns already; give no second "
                         "gyroscope file")
    return gyro_samples(align(_times(rec), _times(gyro), gyro_samples(gyro.acc)))


def join_gyro(recording: Recording, gyro: Recording) -> Recording:
    """`recording` with the rates of a separately sampled gyroscope on its samples.

    The one way a gyroscope's own file joins a recording (`calibrate_imu`'s `gyro`, and
    the ``--gyro FILE`` of every command): the rates interpolated onto the recording's
    times (`accelcal.gyro.align`).

    Parameters
    ----------
    recording : Recording
        The accelerometer's samples (a whole recording or one chunk of it), without gyro
        columns; its times, or its sample rate from its first sample when it has none.
    gyro : Recording
        The gyroscope: `acc` holds the rates (n, 3) in its raw units, with its own `time`
        on the same clock; ``metadata["gyro_units"]`` says those units when known.

    Returns
    -------
    Recording
        `recording` with `gyro` set and ``metadata["gyro_units"]`` the gyroscope's.

    Raises
    ------
    InputError
        When `recording` has gyro columns already, or the two do not overlap in time.
    """
    from dataclasses import replace

    rates = _rates(recording, gyro)
    told = (gyro.metadata or {}).get("gyro_units", "unknown")
    return replace(recording, gyro=rates,
                   metadata={**dict(recording.metadata or {}), "gyro_units": told})


def gyro_section(doc: Any) -> Any:
    """The `GyroCalibration` of a calibration file's ``gyroscope`` section (None without);
    `ImuCalibration.from_dict` reads both sensors."""
    return _gyroscope(doc)
