"""The gyroscope on imu_tk's real Xsens session (../shared/realdata/imu_tk, skipped when
absent), beside imu_tk's own calibration of the same session."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import accelcal
from accelcal.gyro import GyroCalibration, calibrate_gyro, move_residuals

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "realdata" / "imu_tk"

# imu_tk's result on this session (its test_imu_calib app, built by
# ../shared/tools/build_imu_tk.sh): calibrated = T K (raw - bias)
IMU_TK_ACC = (np.array([[1, -0.0033593, -0.00890639], [0, 1, -0.0213341], [0, 0, 1]]),
              np.array([0.00241278, 0.00242712, 0.00241168]),
              np.array([33124.2, 33275.2, 32364.4]))
IMU_TK_GYRO = (np.array([[1, 0.00593634, 0.00111101], [0.00808812, 1, -0.0535569],
                         [0.0253067, -0.0025513, 1]]),
               np.array([0.000209295, 0.000209899, 0.000209483]),
               np.array([32777.1, 32459.8, 32511.8]))

pytestmark = pytest.mark.skipif(not DATA.exists(), reason="../shared/realdata is absent")


@pytest.fixture(scope="module")
def xsens():
    acc = accelcal.read(DATA / "xsens_acc.mat", units="counts")  # text, `t x y z`
    gyro = np.loadtxt(DATA / "xsens_gyro.mat")
    assert np.array_equal(gyro[:, 0], acc.time)  # one clock, line by line
    acc_res = accelcal.calibrate(acc, units="m/s^2", gravity=9.81744)
    return acc, gyro[:, 1:], acc_res, calibrate_gyro(acc, gyro[:, 1:], acc_res, raw_units="counts")


def _imu_tk():
    t, k, b = IMU_TK_ACC
    m = t @ np.diag(k)
    acc = accelcal.Calibration(m, -m @ b, units="m/s^2", gravity=9.81744, raw_units="counts")
    t, k, b = IMU_TK_GYRO
    m = t @ np.diag(k)
    return acc, GyroCalibration(m, -m @ b, "rad/s", "counts")


def test_xsens_gyroscope_agrees_with_imu_tk_within_a_few_sigma(xsens):
    _, _, _, res = xsens
    _, tk = _imu_tk()
    cal, unc = res.calibration, res.uncertainty
    assert res.diagnostics.converged and len(res.diagnostics.moves) >= 30
    gain_diff = (cal.gains / tk.gains - 1.0) * 100.0
    assert np.all(np.abs(gain_diff) < 4 * unc.gain_pct + 0.05), gain_diff
    off = ~np.eye(3, dtype=bool)
    mis_diff = (cal.misalignment_deg - tk.misalignment_deg)[off]
    assert np.all(np.abs(mis_diff) < 4 * unc.misalignment_deg[off] + 0.05), mis_diff
    # the datasheet's 4778, 4758, 4766 counts per rad/s (imu_tk_matlab), within 0.5 %
    assert np.all(np.abs(1.0 / cal.gains / np.array([4778, 4758, 4766]) - 1.0) < 0.005)


def test_xsens_moves_carried_at_least_as_well_as_by_imu_tk(xsens):
    acc, gyro, acc_res, res = xsens
    tk_acc, tk_gyro = _imu_tk()
    ours = move_residuals(acc, gyro, acc_res, res.calibration)
    theirs = move_residuals(acc, gyro, tk_acc, tk_gyro, still=acc_res.still)
    assert np.allclose(ours, res.diagnostics.residual_deg)
    rms = (lambda x: float(np.sqrt(np.mean(x * x))))  # noqa: E731
    assert rms(ours) <= rms(theirs)
    assert rms(ours) < 0.6  # degrees, over ~36 hand moves of up to 180 degrees


def test_xsens_still_bias_sigma_covers_the_scatter_of_its_periods(xsens):
    """The periods' mean rates scatter more than their noise (the bias varies with the
    orientation): the 1-sigma of the bias grows with that scatter instead of the noise
    alone, which would claim 0.002 deg/s."""
    _, _, _, res = xsens
    assert np.all(res.uncertainty.bias_dps > 0.005)
    assert np.all(res.uncertainty.bias_dps < 0.03)


def test_xsens_g_sensitivity_explains_most_of_the_moves_residual(xsens):
    """The Xsens gyroscope's still means follow the orientation (up to 0.15 deg/s per g):
    with its g-sensitivity fitted the moves are carried four times better than imu_tk's
    calibration carries them."""
    acc, gyro, acc_res, _ = xsens
    full_g = calibrate_gyro(acc, gyro, acc_res, model="full+g", raw_units="counts")
    tk_acc, tk_gyro = _imu_tk()
    theirs = move_residuals(acc, gyro, tk_acc, tk_gyro, still=acc_res.still)
    assert full_g.diagnostics.rms_deg < 0.2
    assert full_g.diagnostics.rms_deg < 0.4 * float(np.sqrt(np.mean(theirs ** 2)))
    k = np.degrees(np.abs(full_g.calibration.g_sensitivity))
    assert 0.05 < k.max() < 0.3  # deg/s per g: a MEMS gyroscope's size


def test_xsens_counts_show_the_zero_rate_reading_in_counts_beside_imu_tks(xsens):
    """Raw counts have no natural zero: the text gives the zero-rate reading in counts to
    its sigma's digits (imu_tk's 32777.1, 32459.8, 32511.8 beside it), not a rate of
    +395.2217 deg/s "from raw 0"."""
    _, _, _, res = xsens
    lines = str(res).splitlines()
    assert not any("from raw 0" in x or x.startswith("bias (deg/s)") for x in lines)
    line = next(x for x in lines if x.startswith("zero-rate reading (counts): "))
    cells = line.split(": ", 1)[1].split("  ")
    values = [float(c.split()[1]) for c in cells]
    sigmas = [float(c.split()[3]) for c in cells]
    assert [c.split()[0] for c in cells] == ["x", "y", "z"]
    assert all(0.1 < s < 10 for s in sigmas)  # counts, not deg/s
    assert all(len(c.split()[1].partition(".")[2]) == 2 for c in cells)  # 0.70: 2 decimals
    np.testing.assert_allclose(values, res.calibration.bias, rtol=0, atol=0.006)
    assert np.all(np.abs(np.array(values) - IMU_TK_GYRO[2]) < 10)  # imu_tk's, within counts
