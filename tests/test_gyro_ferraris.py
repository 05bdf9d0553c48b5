"""The Ferraris protocol: six labelled faces and three full turns (imucal's section list)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import accelcal
from accelcal.gyro import FERRARIS_SECTIONS, ferraris, ferraris_session, sections_from_json

# imucal's example section list (example_data/example_ferraris_session_list.json)
IMUCAL_EXAMPLE = ('{"x_p":{"start":540,"end":1271},"x_a":{"start":1620,"end":2361},'
                  '"y_p":{"start":2814,"end":3298},"y_a":{"start":3740,"end":4152},'
                  '"z_p":{"start":4522,"end":4975},"z_a":{"start":5376,"end":5983},'
                  '"x_rot":{"start":6770,"end":7093},"y_rot":{"start":8081,"end":8405},'
                  '"z_rot":{"start":9205,"end":9512}}')


def test_imucal_section_lists_read_in_both_layouts():
    rows = sections_from_json(IMUCAL_EXAMPLE)
    assert tuple(rows) == FERRARIS_SECTIONS and rows["x_rot"] == (6770, 7093)
    columns = json.dumps({"start": {k: v[0] for k, v in rows.items()},
                          "end": {k: v[1] for k, v in rows.items()}})
    assert sections_from_json(columns) == rows
    with pytest.raises(accelcal.InputError, match="whole sample numbers"):
        sections_from_json('{"x_p": {"start": "a", "end": 3}}')


@pytest.fixture(scope="module", params=[0, 1])
def session(request):
    sim, sections = ferraris_session(rng=request.param)
    with pytest.warns(accelcal.AccelcalWarning, match="redundancy"):  # 6 faces, 12 terms
        res = ferraris(sim.recording, sim.gyro, sections)
    return sim, sections, res


def test_ferraris_recovers_both_sensors_within_their_uncertainty(session):
    sim, _, res = session
    acc = res.accel.calibration
    assert acc.model == "full"
    assert np.allclose(acc.matrix, sim.accel.truth.matrix, rtol=0, atol=5e-3 * 2.4e-4)
    truth = sim.gyro_truth_in(acc)
    unc = res.gyro.uncertainty
    z_m = (res.gyro.calibration.matrix - truth.matrix) / unc.matrix
    z_b = (res.gyro.calibration.offset - truth.offset) / unc.offset
    assert np.all(np.abs(z_m) < 4.0) and np.all(np.abs(z_b) < 4.0), (z_m, z_b)
    d = res.gyro.diagnostics
    assert d.method == "ferraris" and d.n_still == 6 and len(d.moves) == 5
    assert d.rms_deg < 0.5  # the moves between the faces, not used by the fit


def test_ferraris_and_the_moves_agree(session):
    """The moves between the faces, which the Ferraris fit does not use, are carried over
    as well as the truth carries them plus what the stated gain uncertainty allows on a
    half turn."""
    sim, _, res = session
    truth = sim.gyro_truth_in(res.accel.calibration)
    from accelcal.gyro import move_residuals

    still = res.accel.still.select(np.argsort(res.accel.still.start))
    true_resid = move_residuals(sim.recording, sim.gyro, res.accel, truth, still=still)
    allowed = np.hypot(np.sqrt(np.mean(true_resid ** 2)),
                       180.0 * res.gyro.uncertainty.gain_pct.max() / 100.0)
    assert res.gyro.diagnostics.rms_deg < 3 * allowed


def test_missing_sections_are_named(session):
    sim, sections, _ = session
    partial = {k: v for k, v in sections.items() if k != "y_rot"}
    with pytest.raises(accelcal.InputError, match="lacks y_rot"):
        ferraris(sim.recording, sim.gyro, partial)
    beyond = dict(sections, z_a=(0, len(sim.gyro) + 5))
    with pytest.raises(accelcal.InputError, match="'z_a'"):
        ferraris(sim.recording, sim.gyro, beyond)


IMUCAL = Path(__file__).resolve().parent / "data" / "imucal"


def _imucal_session():
    d = np.genfromtxt(IMUCAL / "example_ferraris_session.csv", delimiter=",", names=True)
    acc = np.column_stack([d["acc_x"], d["acc_y"], d["acc_z"]])
    gyr = np.column_stack([d["gyr_x"], d["gyr_y"], d["gyr_z"]])
    return accelcal.Recording(acc=acc, fs=102.4, units="m/s^2"), gyr


def _imucal_calibration():
    """imucal's calibration of its own session, in accelcal's terms: acc = M raw + B,
    w = Mg raw + Bg + G f (f in g), from R_a^-1 K_a^-1 (raw - b_a) and
    R_g^-1 K_g^-1 (raw - K_ga acc - b_g)."""
    from accelcal.gyro import GyroCalibration

    c = {k: np.array(v) for k, v in json.loads(
        (IMUCAL / "imucal_ferraris_calibration.json").read_text()).items()
         if isinstance(v, list)}
    m = np.linalg.inv(c["R_a"]) @ np.linalg.inv(c["K_a"])
    acc = accelcal.Calibration(m, -m @ c["b_a"], units="m/s^2", raw_units="m/s^2",
                               gravity=9.80665, model="full")
    mg = np.linalg.inv(c["R_g"]) @ np.linalg.inv(c["K_g"])
    g = -mg @ c["K_ga"] * 9.80665  # deg/s per g of calibrated specific force
    return acc, GyroCalibration(mg, -mg @ c["b_g"], "deg/s", "deg/s", g)


def test_ferraris_carries_gravity_at_least_as_well_as_imucal_on_imucal_s_session():
    """imucal's example session: each calibration (its own accelerometer and gyroscope,
    gauge-free) judged by the gravity it carries between the session's still periods."""
    from accelcal.gyro import move_residuals

    rec, gyr = _imucal_session()
    sections = (IMUCAL / "example_ferraris_session_list.json").read_text()
    with pytest.warns(accelcal.AccelcalWarning, match="redundancy"):
        ours = ferraris(rec, gyr, sections, units="deg/s", raw_units="deg/s",
                        accel_units="m/s^2")
    still = accelcal.find_still(rec)
    rms = (lambda x: float(np.sqrt(np.mean(np.square(x)))))  # noqa: E731
    theirs = rms(move_residuals(rec, gyr, *_imucal_calibration(), still=still))
    mine = rms(move_residuals(rec, gyr, ours.accel, ours.gyro.calibration, still=still))
    assert len(move_residuals(rec, gyr, ours.accel, ours.gyro.calibration, still=still)) >= 10
    assert mine <= theirs, (mine, theirs)
    assert theirs < 1.0  # imucal's calibration is a good one: the comparison means something
