"""The gyroscope from rotations between still periods: recovery of simulated truth within
the stated uncertainty, analytic Jacobians, identifiability refusals, bias-only fits."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import accelcal
from accelcal._hints import message_of
from accelcal.cli._flags import flagged
from accelcal.gyro import (
    GyroCalibration,
    calibrate_gyro,
    imu_session,
    move_residuals,
    random_gyro,
)
from accelcal.gyro.fit import session_of
from accelcal.gyro.moves import Moves, _tangent_basis


@pytest.fixture(scope="module", params=[0, 1])
def fitted(request):
    sim = imu_session(rng=request.param)
    acc = accelcal.calibrate(sim.recording)
    return sim, acc, calibrate_gyro(sim.recording, sim.gyro, acc)


def test_every_parameter_is_recovered_within_its_uncertainty(fitted):
    sim, acc, res = fitted
    truth = sim.gyro_truth_in(acc)  # the truth in the fitted accelerometer's frame
    unc = res.uncertainty
    z_m = (res.calibration.matrix - truth.matrix) / unc.matrix
    z_b = (res.calibration.offset - truth.offset) / unc.offset
    assert np.all(np.abs(z_m) < 4.0) and np.all(np.abs(z_b) < 4.0), (z_m, z_b)
    # and the 1-sigma figures are those of a good session, not inflated to pass
    assert np.all(unc.gain_pct < 0.05)
    off = ~np.eye(3, dtype=bool)
    assert np.all(unc.misalignment_deg[off] < 0.05) and np.all(unc.bias_dps < 0.01)
    assert np.allclose(np.diag(unc.misalignment_deg), 0.0)


def test_the_fitted_residual_is_that_of_the_true_calibration(fitted):
    sim, acc, res = fitted
    d = res.diagnostics
    true_resid = move_residuals(sim.recording, sim.gyro, acc, sim.gyro_truth_in(acc))
    assert len(d.residual_deg) == len(true_resid) == len(sim.still) - 1
    assert d.rms_deg <= np.sqrt(np.mean(true_resid ** 2)) * 1.001  # least squares
    assert d.rms_deg > 0.5 * np.sqrt(np.mean(true_resid ** 2))  # not overfitted
    assert d.rms_deg < 0.15 and d.converged
    assert np.all(np.array(list(d.dop.values())) < 5.0)
    assert np.all(d.turned_deg > 500.0)  # every axis turned


def test_output_in_deg_per_s_is_the_same_calibration(fitted):
    sim, acc, res = fitted
    deg = calibrate_gyro(sim.recording, sim.gyro, acc, units="deg/s")
    assert deg.calibration.units == "deg/s"
    assert np.allclose(deg.calibration.matrix, np.degrees(res.calibration.matrix), rtol=1e-6)
    assert np.allclose(deg.uncertainty.bias_dps, res.uncertainty.bias_dps, rtol=1e-6)
    w = deg.apply(sim.gyro[:100])
    assert np.allclose(w, np.degrees(res.apply(sim.gyro[:100])), rtol=1e-6, atol=1e-9)


def test_raw_units_do_not_matter():
    """The same motion read in deg/s or in counts gives the same calibrated rates."""
    sim = imu_session(rng=5, raw_units="deg/s")
    acc = accelcal.calibrate(sim.recording)
    res = calibrate_gyro(sim.recording, sim.gyro, acc)
    truth = sim.gyro_truth_in(acc)
    z = (res.calibration.matrix - truth.matrix) / res.uncertainty.matrix
    assert np.all(np.abs(z) < 4.0)
    assert np.allclose(res.calibration.bias, truth.bias, atol=5 * res.uncertainty.bias_dps)


def test_moves_jacobian_matches_finite_differences():
    rng = np.random.default_rng(0)
    lens = rng.integers(20, 200, 6)
    seg = np.concatenate([[0], np.cumsum(lens)])
    u = rng.normal(size=(2, 6, 3))
    u /= np.linalg.norm(u, axis=2, keepdims=True)
    moves = Moves(rho=rng.normal(500.0, 100.0, (seg[-1], 3)), dt=np.full(seg[-1], 0.01),
                  seg=seg, u0=u[0], u1=u[1], basis=_tangent_basis(u[1]), var_u=np.zeros(6),
                  sum_dt2=np.zeros(6), ranges=np.zeros((6, 2), int))
    mg = np.eye(3) * 0.01 + rng.normal(0.0, 1e-3, (3, 3))
    c = np.array([500.0, 510.0, 490.0])
    r, j = moves.jacobian(mg, c)
    theta = np.concatenate([mg.ravel(), c])

    def f(t):
        return moves.residual(t[:9].reshape(3, 3), t[9:]).ravel()

    assert np.allclose(r.ravel(), f(theta))
    for k in range(12):
        h = 1e-7 * max(1.0, abs(theta[k]))
        e = np.zeros(12)
        e[k] = h
        fd = (f(theta + e) - f(theta - e)) / (2 * h)
        assert np.allclose(j.reshape(-1, 12)[:, k], fd, rtol=1e-5, atol=1e-6 * np.abs(j).max())


@pytest.mark.parametrize(("axis", "others"), [("z", "x and y"), ("x", "y and z")])
def test_turns_about_one_axis_are_refused_with_the_turns_to_add(axis, others):
    sim = imu_session(rng=1, turn_axis=axis, n_poses=16)
    acc = sim.accel.truth.canonical()  # poses on one great circle: take the accelerometer
    with pytest.raises(accelcal.InsufficientDataError, match=f"turn about {others} as well"):
        calibrate_gyro(sim.recording, sim.gyro, acc)
    assert accelcal.InsufficientDataError.exit_code == 3


def test_too_few_moves_are_refused():
    sim = imu_session(rng=2, n_poses=4)
    acc = sim.accel.truth.canonical()
    with pytest.raises(accelcal.InsufficientDataError,
                       match="3 moves between still periods cannot determine") as e:
        calibrate_gyro(sim.recording, sim.gyro, acc, fs=100.0)
    assert str(e.value).endswith("or fit the gyroscope's bias alone (its model 'bias', "
                                 "nominal gains from its raw units deg/s or rad/s)")
    assert flagged(message_of(e.value)) == str(e.value)  # names no accelerometer flag


def test_bias_alone_when_asked_with_nominal_gains():
    sim = imu_session(rng=2, n_poses=4, raw_units="deg/s")
    acc = sim.accel.truth.canonical()
    with pytest.raises(accelcal.InputError) as e:
        calibrate_gyro(sim.recording, sim.gyro, acc, model="bias")
    assert str(e.value) == ("the gyroscope's bias-only model keeps nominal gains: it needs "
                            "the gyroscope's raw units (deg/s or rad/s)")
    assert flagged(message_of(e.value)) == str(e.value)  # names no accelerometer flag
    res = calibrate_gyro(sim.recording, sim.gyro, acc, model="bias", raw_units="deg/s",
                         units="deg/s")
    assert np.allclose(res.calibration.matrix, np.eye(3))
    assert np.allclose(res.calibration.bias, sim.gyro_truth.bias, atol=4 * 0.01)
    assert res.diagnostics.model == "bias" and len(res.diagnostics.moves) == 3


def test_bad_inputs_name_the_argument():
    sim = imu_session(rng=3, n_poses=6)
    acc = sim.accel.truth.canonical()
    with pytest.raises(accelcal.InputError, match=r"accelcal\.gyro\.align"):
        calibrate_gyro(sim.recording, sim.gyro[:-5], acc)
    with pytest.raises(accelcal.InputError, match="`accel` must be"):
        calibrate_gyro(sim.recording, sim.gyro, np.eye(3))
    with pytest.raises(accelcal.InputError, match="`model` must be"):
        calibrate_gyro(sim.recording, sim.gyro, acc, model="triangular")
    with pytest.raises(accelcal.InputError, match="`fs` must be"):
        calibrate_gyro(sim.recording.acc, sim.gyro, acc)
    bad = sim.gyro.copy()
    bad[7, 1] = np.nan
    with pytest.raises(accelcal.InputError, match="first at row 7"):
        calibrate_gyro(sim.recording, bad, acc)


def test_still_periods_come_from_the_accelerometer_result(fitted):
    sim, acc, _ = fitted
    s = session_of(sim.recording, sim.gyro, acc)
    assert s.still is not None and len(s.still) == len(acc.still)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        found = session_of(sim.recording, sim.gyro, acc.calibration)
    assert np.array_equal(found.still.start, s.still.start)


@pytest.fixture(scope="module")
def g_sensitive():
    gyro = random_gyro("counts", rng=100, g_sensitivity_dps=0.1)
    sim = imu_session(rng=0, gyro=gyro)
    acc = accelcal.calibrate(sim.recording)
    return sim, acc


def test_g_sensitivity_is_recovered_and_explains_the_moves(g_sensitive):
    sim, acc = g_sensitive
    truth = sim.gyro_truth_in(acc)
    plain = calibrate_gyro(sim.recording, sim.gyro, acc)
    res = calibrate_gyro(sim.recording, sim.gyro, acc, model="full+g", units="deg/s")
    truth = truth.to_units("deg/s")
    unc = res.uncertainty
    z_g = (res.calibration.g_sensitivity - truth.g_sensitivity) / unc.g_sensitivity
    z_m = (res.calibration.matrix - truth.matrix) / unc.matrix
    z_b = (res.calibration.offset - truth.offset) / unc.offset
    assert np.all(np.abs(z_g) < 4) and np.all(np.abs(z_m) < 4) and np.all(np.abs(z_b) < 4)
    assert res.diagnostics.model == "full+g"
    assert res.diagnostics.rms_deg < 0.5 * plain.diagnostics.rms_deg
    again = move_residuals(sim.recording, sim.gyro, acc, res.calibration)
    assert np.allclose(again, res.diagnostics.residual_deg)
    assert "g-sensitivity (deg/s per g" in str(res)


def test_g_sensitivity_needs_poses_all_round():
    sim = imu_session(rng=2, n_poses=5)
    with pytest.raises(accelcal.InsufficientDataError,
                       match="the gyroscope's model 'full\\+g' needs still") as e:
        calibrate_gyro(sim.recording, sim.gyro, sim.accel.truth.canonical(), model="full+g")
    assert str(e.value).endswith("or use the gyroscope's model 'full'")
    assert flagged(message_of(e.value)) == str(e.value)  # names no accelerometer flag


def test_a_g_sensitive_calibration_needs_the_specific_force():
    cal = GyroCalibration(np.eye(3), np.zeros(3), g_sensitivity=np.eye(3) * 0.01)
    with pytest.raises(accelcal.InputError, match="pass `accel`"):
        cal.apply(np.zeros((2, 3)))
    f = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
    assert np.allclose(cal.apply(np.zeros((2, 3)), f), f * 0.01)
    assert np.allclose(cal.invert(cal.apply(np.ones((2, 3)), f), f), 1.0)
    back = GyroCalibration.from_dict(cal.to_dict())
    assert np.array_equal(back.g_sensitivity, cal.g_sensitivity)


def test_refusals_carry_their_reason():
    sim = imu_session(rng=1, turn_axis="z", n_poses=16)
    with pytest.raises(accelcal.InsufficientDataError) as info:
        calibrate_gyro(sim.recording, sim.gyro, sim.accel.truth.canonical())
    assert info.value.reason == "undetermined"
    assert "gyro axes x, y and z" in str(info.value) or "gyro axes x and y" in str(info.value)


def test_gyro_axes_mounted_otherwise_than_the_accelerometers_are_found():
    """A gyroscope whose raw axes are the accelerometer's permuted and flipped (two chips
    on one board): the start tries the signed permutations and the fit lands on the truth."""
    g = random_gyro("counts", rng=9)
    turn = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, 1.0], [-1.0, 0.0, 0.0]])
    sim = imu_session(rng=4, gyro=GyroCalibration(g.matrix @ turn, g.offset, "rad/s", "counts"))
    acc = sim.accel.truth.canonical()
    res = calibrate_gyro(sim.recording, sim.gyro, acc)
    truth = sim.gyro_truth_in(acc)
    assert np.all(np.abs((res.calibration.matrix - truth.matrix) / res.uncertainty.matrix) < 4)
    assert res.diagnostics.rms_deg < 0.1
