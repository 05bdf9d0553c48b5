"""Calibrate while the samples arrive: `LiveSession`, the engine of `accelcal live`.

A session keeps the samples so far (a calibration session is minutes long: a few MB), finds
the still periods again as time passes (the same detector as `find_still`, so a period is
seen as it ends), refits with the same `fit` as `calibrate` whenever a period is added, and
plans the next pose (`accelcal.guide`). Samples with a magnetometer (`Recording.mag`) also
get its coverage planned then (`accelcal.mag.plan_mag`), and the session is done when both
targets are met. On a finished stream its result equals `calibrate` on
the same samples, because it is `calibrate` on them.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np

from ._errors import AccelcalWarning, ConvergenceError, InputError, InsufficientDataError
from ._hints import message_of
from .guide import Plan, Target, plan
from .options import FitOptions, StillOptions
from .recording import Recording, concat
from .still import StillPeriods, find_still

__all__ = ["LiveSession", "LiveUpdate"]

_REDETECT_SECONDS = 1.0  # the detector runs again after this much new data


@dataclass(frozen=True)
class LiveUpdate:
    """What changed after new samples: the periods, the fit (or why not) and the plan."""

    periods: StillPeriods
    new_periods: int
    result: Any  # CalibrationResult or None
    refusal: str | None
    plan: Plan | None
    done: bool
    mag_plan: Any = None  # accelcal.mag.MagPlan, when the samples carry a magnetometer


class LiveSession:
    """Still periods, fit and plan of a growing recording.

    Parameters
    ----------
    fs : float
        Sample rate, Hz.
    units : str
        Raw units of the samples ("g", "m/s^2", "counts" or "unknown").
    fit_options, still_options : optional
        As for `accelcal.calibrate`.
    target : Target, optional
        The session is `done` when the fit's 1-sigma uncertainties meet it.
    poses : int
        Poses the plan suggests after each update.
    mag_target : int
        Equal-area sections (of 100) the magnetometer's field must be seen in, when the
        samples carry one (`accelcal.mag.plan_mag`).
    mag_field, mag_units : optional
        The field strength (``"48uT"``) and the magnetometer's raw units, as for
        `accelcal.mag.calibrate_mag`.
    """

    def __init__(self, fs: float, units: str = "unknown", *,
                 fit_options: FitOptions | None = None,
                 still_options: StillOptions | None = None,
                 target: Target | None = None, poses: int = 1, mag_target: int = 70,
                 mag_field: Any = None, mag_units: str = "unknown") -> None:
        if not (isinstance(fs, (int, float)) and fs > 0):
            raise InputError(f"`fs` must be a positive number, got {fs!r}")
        self.fs = float(fs)
        self.units = units
        self.fit_options = fit_options or FitOptions()
        self.still_options = still_options or StillOptions()
        self.target = target
        self.poses = poses
        self._chunks: list[Recording] = []
        self._n = 0
        self._seen_at = 0
        self._complete = 0
        self.periods: StillPeriods | None = None
        self.result: Any = None
        self._refusal: str | None = None
        self._plan: Plan | None = None
        self._done = False
        self.mag_target, self.mag_field, self.mag_units = mag_target, mag_field, mag_units
        self._mag_plan: Any = None

    def __len__(self) -> int:
        return self._n

    def recording(self) -> Recording:
        """Every sample so far as one recording."""
        if not self._chunks:
            raise InsufficientDataError("no samples yet")
        rec = concat(self._chunks)
        self._chunks = [rec]
        return rec

    def add(self, chunk: Recording) -> LiveUpdate | None:
        """Take new samples; an update once a second of data has come since the last one."""
        if len(chunk) == 0:
            return None
        self._chunks.append(chunk)
        self._n += len(chunk)
        if self._n - self._seen_at < _REDETECT_SECONDS * self.fs:
            return None
        return self.update(final=False)

    def update(self, *, final: bool = True) -> LiveUpdate:
        """Detect, refit when a period was added, plan. `final`: the stream has ended, so
        the last period counts even if it runs to the end."""
        self._seen_at = self._n
        per = self._detect()
        complete = len(per) if final else int(np.sum(per.stop < self._n - self._tail()))
        new = complete - self._complete
        if new <= 0 and not final:
            return LiveUpdate(per, 0, self.result, self._refusal, self._plan, self._done,
                              self._mag_plan)
        self._complete = complete
        first = self._first(per, complete)
        self._refusal = self._refit(first)
        self._plan = plan(first, poses=self.poses, model=self.fit_options.model,
                          target=self.target, fitted=self.result)
        self._mag_plan = self._plan_mag()
        self._done = (self.result is not None and bool(self._plan.met)
                      and (self._mag_plan is None or self._mag_plan.met))
        p, done, refusal = self._plan, self._done, self._refusal
        return LiveUpdate(per, max(new, 0), self.result, refusal, p, done, self._mag_plan)

    _MAG_POINTS = 4000  # magnetometer samples the live coverage is fitted on (evenly)

    def _plan_mag(self) -> Any:
        """The magnetometer's coverage and orientations to add (None without one)."""
        mag = self.recording().mag
        if mag is None or len(mag) < 10:
            return None
        from .mag import plan_mag

        pick = np.linspace(0, len(mag) - 1, min(len(mag), self._MAG_POINTS)).astype(np.int64)
        try:
            return plan_mag(mag[pick], field=self.mag_field, raw_units=self.mag_units,
                            poses=self.poses, target_sections=self.mag_target)
        except InsufficientDataError:  # refused for its values: no coverage to show yet
            return None

    def _tail(self) -> int:
        """Samples at the end within which a period may still grow."""
        return int(np.ceil(self.still_options.window * self.fs)) + 1

    def _detect(self) -> StillPeriods:
        o = self.still_options
        rec = self.recording()
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", AccelcalWarning)
                self.periods = find_still(rec, window=o.window, threshold=o.threshold,
                                          min_duration=o.min_duration)
        except InsufficientDataError:
            from .still import still_from_points

            self.periods = still_from_points(np.zeros((0, 3)), units=self.units)
        return self.periods

    @staticmethod
    def _first(per: StillPeriods, k: int) -> StillPeriods:
        """The first `k` periods (those that have ended)."""
        return per.select(np.arange(len(per)) < k)

    def _refit(self, per: StillPeriods) -> str | None:
        """Fit the completed periods as `calibrate` does; the refusal text when it cannot."""
        from .pipeline import calibrate

        o = self.fit_options
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", AccelcalWarning)
                self.result = calibrate(
                    per, model=o.model, solver=o.solver, units=o.units,
                    gravity=o.gravity, loss=o.loss, temperature=o.temperature,
                    raw_units=o.raw_units)
        except (InsufficientDataError, ConvergenceError) as exc:
            self.result = None
            return message_of(exc)
        return None

    def finish(self) -> Any:
        """`calibrate` on every sample: the result `accelcal calibrate` gives the same file
        (with a magnetometer, an `accelcal.imu.ImuResult` with it fitted on top)."""
        from .pipeline import calibrate

        o, s = self.fit_options, self.still_options
        rec = self.recording()
        res = calibrate(rec, model=o.model, solver=o.solver, units=o.units,
                        gravity=o.gravity, loss=o.loss, temperature=o.temperature,
                        raw_units=o.raw_units, window=s.window, threshold=s.threshold,
                        min_duration=s.min_duration)
        if rec.mag is None:
            return res
        from .imu import ImuResult
        from .mag import calibrate_mag

        return ImuResult(res, None, calibrate_mag(rec.mag, accel=res, time=rec.time,
                                                  field=self.mag_field,
                                                  raw_units=self.mag_units, loss=o.loss))
