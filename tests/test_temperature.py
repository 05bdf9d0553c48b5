"""Temperature drift: one-orientation chamber recordings, simulated and real."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

import accelcal
from accelcal import InputError, InsufficientDataError, simulate
from accelcal.temperature import temperature_drift
from helpers import sensor_in_model


def _chamber(rng: int):
    """A sensor lying still (+z up) while the chamber steps through temperatures."""
    sensor = sensor_in_model("triangular", rng=rng, temperature=True)
    d = np.tile([[0.0, 0.0, 1.0]], (30, 1))
    sim = simulate.lab_session(sensor, directions=d, pose_seconds=(20, 30),
                               temperature=(-5.0, 40.0), rng=rng)
    return sensor, sim


def test_chamber_drift_matches_the_truth():
    sensor, sim = _chamber(1)
    p = accelcal.find_still(sim.recording)
    d = temperature_drift(p)
    truth = sensor.truth
    # the reading drifts as m(T) = M(T)^-1 (g u - B(T)): differentiate numerically
    t = np.array([d.t0 - 0.5, d.t0 + 0.5])
    up = np.tile([0.0, 0.0, 1.0], (2, 1))
    m = truth.invert(up, t)
    slope_true = (m[1] - m[0]) / 1.0
    assert np.all(np.abs(d.slope - slope_true) < 4.5 * d.slope_sigma + 1e-7)
    assert d.t_min < 0 and d.t_max > 35


def test_narrow_range_is_refused():
    sim = simulate.lab_session(temperature=(20.0, 21.0), rng=2)
    with pytest.raises(InsufficientDataError, match="degC"):
        temperature_drift(accelcal.find_still(sim.recording))


def test_periods_do_not_span_a_temperature_ramp():
    sim = simulate.lab_session(directions=np.tile([[0, 0, 1.0]], (2, 1)),
                               pose_seconds=(200, 200), rng=3)
    rec = replace(sim.recording, temperature=np.linspace(10.0, 30.0, len(sim.recording)))
    p = accelcal.find_still(rec)
    assert len(p) > 10
    spans = [np.ptp(rec.temperature[a:b]) for a, b in zip(p.start, p.stop, strict=True)]
    assert max(spans) <= 1.0 + 1e-9


def test_real_chamber_recording(realdata):
    """ActiGraph Insight Watch lying still in a temperature chamber (-1 .. 30 degC).

    Documented result: one orientation (+z up), so the full temperature calibration is
    refused; the reading's norm drifts by about -0.4 mg/degC (12 mg over the 31 degC).
    """
    path = realdata / "pygt3x" / "temperature" / "CPW1C48210013_baseline.agdc"
    rec = accelcal.read(path)
    assert rec.temperature is not None and len(rec) == 409600
    p = accelcal.find_still(rec)
    flat = p.select(p.mean[:, 2] > 0.9)
    d = temperature_drift(flat)
    assert d.n_periods > 50 and d.t_max - d.t_min > 25
    assert -1e-3 < d.norm_slope < -1e-4  # g per degC
    assert d.norm_slope_sigma < 0.1 * abs(d.norm_slope)
    with pytest.raises(InsufficientDataError):
        accelcal.calibrate(p, temperature=True)


def test_periods_must_be_a_still_table():
    with pytest.raises(InputError, match=r"^`periods` must be StillPeriods \(from "
                       r"accelcal\.find_still\), got ndarray$"):
        temperature_drift(np.zeros((5, 3)))
