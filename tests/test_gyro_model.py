"""The gyroscope calibration as a value: apply, invert, units, its file section."""

from __future__ import annotations

import json
import math
import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

import accelcal
from accelcal.gyro import GyroCalibration, GyroResult, calibrate_gyro, imu_session

small = st.floats(-0.05, 0.05, allow_nan=False)
matrices = arrays(np.float64, (3, 3), elements=small).map(lambda e: np.eye(3) * 0.01 + e * 0.01)
offsets = arrays(np.float64, (3,), elements=st.floats(-400.0, 400.0, allow_nan=False))


@settings(max_examples=60, deadline=None)
@given(matrices, offsets, st.sampled_from(["rad/s", "deg/s"]),
       arrays(np.float64, (5, 3), elements=st.floats(-4e4, 4e4, allow_nan=False)))
def test_apply_and_from_dict_round_trip(m, b, units, raw):
    cal = GyroCalibration(m, b, units, "counts")
    back = GyroCalibration.from_dict(json.loads(json.dumps(cal.to_dict())))
    assert np.array_equal(back.matrix, cal.matrix) and np.array_equal(back.offset, cal.offset)
    assert back.units == units and back.raw_units == "counts"
    assert np.allclose(back.apply(raw), cal.apply(raw))
    assert np.allclose(cal.invert(cal.apply(raw)), raw, atol=1e-6)
    assert np.allclose(cal.apply(cal.bias[None, :]), 0.0, atol=1e-9)


def test_units_convert_the_output_only():
    cal = GyroCalibration(np.eye(3) * 0.001, np.array([0.1, 0.0, -0.2]))
    deg = cal.to_units("deg/s")
    raw = np.array([[100.0, -50.0, 3.0]])
    assert np.allclose(deg.apply(raw), np.degrees(cal.apply(raw)))
    assert np.allclose(deg.bias, cal.bias) and np.allclose(deg.misalignment_deg, 0.0)


def test_misalignment_and_gains_read_the_columns():
    m = np.array([[1.0, 0.0, 0.0], [np.tan(np.radians(2.0)), 1.0, 0.0], [0.0, 0.0, 2.0]])
    cal = GyroCalibration(m, np.zeros(3))
    assert np.isclose(cal.misalignment_deg[1, 0], 2.0)  # gyro x tilted toward y
    assert np.allclose(cal.gains, [1.0 / np.cos(np.radians(2.0)), 1.0, 2.0])


@pytest.mark.parametrize(("section", "message"), [
    ({"matrix": [[1, 0, 0], [0, 1, 0], [0, 0, 1]]}, "`matrix` \\(3x3\\) and `offset`"),
    ({"matrix": [[1, 0], [0, 1]], "offset": [0, 0, 0]}, "`matrix` must be 3 x 3 numbers"),
    ({"matrix": np.eye(3).tolist(), "offset": [0, "1", 0]}, "`offset` must be 3 numbers"),
    ({"matrix": np.zeros((3, 3)).tolist(), "offset": [0, 0, 0]}, "singular"),
    ({"matrix": np.eye(3).tolist(), "offset": [0, 0, 0], "units": "rpm"}, "`units` must be"),
    ({"matrix": np.eye(3).tolist(), "offset": [0, True, 0]}, "`offset` must be 3 numbers"),
    ({"matrix": [[1, 0, 0], [0, 1], [0, 0, 1]], "offset": [0, 0, 0]},
     r"^`matrix` must be 3 x 3 numbers, got \[\[1, 0, 0\], \[0, 1\]"),
    ({"matrix": [[1, 0, 0], [0, [1], 0], [0, 0, 1]], "offset": [0, 0, 0]},
     "`matrix` must be 3 x 3 numbers"),
    ({"matrix": np.eye(3).tolist(), "offset": [0, [0, 1], 0]}, "`offset` must be 3 numbers"),
])
def test_bad_sections_are_refused(section, message):
    with pytest.raises(accelcal.InputError, match=message):
        GyroCalibration.from_dict(section)


def test_result_section_round_trips_through_json():
    sim = imu_session(rng=4, n_poses=12)
    res = calibrate_gyro(sim.recording, sim.gyro, sim.accel.truth.canonical(), units="deg/s")
    d = json.loads(json.dumps(res.to_dict(), allow_nan=False))
    assert set(d) >= {"matrix", "offset", "units", "uncertainty", "diagnostics"}
    back = GyroResult.from_dict(d)
    assert np.array_equal(back.calibration.matrix, res.calibration.matrix)
    assert np.array_equal(back.uncertainty.gain_pct, res.uncertainty.gain_pct)
    assert np.array_equal(back.diagnostics.residual_deg, res.diagnostics.residual_deg)
    assert np.array_equal(back.diagnostics.moves, res.diagnostics.moves)
    assert back.diagnostics.dop == pytest.approx(res.diagnostics.dop)
    text = str(res)
    assert res.calibration.raw_units == "unknown"  # no natural zero rate: not called a bias
    assert "zero-rate reading (raw units): " in text and "bias (deg/s" not in text
    assert "from raw 0" not in text  # a rate at raw 0 means nothing without a natural zero
    assert "gains" in text and "misalignment" in text and "+-" in text
    with pytest.raises(accelcal.InputError, match=r"GyroCalibration\.from_dict"):
        GyroResult.from_dict({"matrix": d["matrix"], "offset": d["offset"]})


@pytest.mark.parametrize("raw_units", ["deg/s", "rad/s", "counts"])
def test_the_bias_is_named_a_bias_only_for_physical_raw_units(raw_units):
    sim = imu_session(rng=4, n_poses=12, raw_units=raw_units)
    res = calibrate_gyro(sim.recording, sim.gyro, sim.accel.truth.canonical(), units="deg/s",
                         raw_units=raw_units)
    lines = str(res).splitlines()
    physical = raw_units != "counts"
    assert lines[1].startswith("bias (deg/s): " if physical
                               else f"zero-rate reading ({raw_units}): ")
    assert any(x.startswith("bias (deg/s)") for x in lines) is physical
    assert not any("from raw 0" in x for x in lines)


@pytest.mark.parametrize("raw_units", ["deg/s", "counts"])
def test_the_zero_rate_reading_is_shown_in_raw_units_to_its_sigmas_digits(raw_units):
    """Counts read "x 32771.53 +- 0.70" (the reading in counts, 1-sigma through the axis'
    gain), not a rate from raw 0 with four decimals whatever its precision."""
    sim = imu_session(rng=4, n_poses=12, raw_units=raw_units)
    res = calibrate_gyro(sim.recording, sim.gyro, sim.accel.truth.canonical(), units="deg/s",
                         raw_units=raw_units)
    cal, unc = res.calibration, res.uncertainty
    line = next(x for x in str(res).splitlines() if x.startswith("zero-rate reading"))
    cells = re.findall(r"([xyz]) (-?\d+\.?\d*) \+- (\d+\.?\d*)", line)
    assert [c[0] for c in cells] == ["x", "y", "z"], line
    sigma = unc.bias_dps / cal.gains  # deg/s per raw unit: the output units here
    for (_, value, sd), c, s in zip(cells, cal.bias, sigma, strict=True):
        decimals = len(value.partition(".")[2])
        assert decimals == len(sd.partition(".")[2]) == max(1 - math.floor(math.log10(s)), 0)
        assert float(value) == pytest.approx(c, abs=0.51 * 10.0**-decimals)
        assert float(sd) == pytest.approx(s, abs=0.51 * 10.0**-decimals)
        assert 10 <= float(sd) * 10**decimals < 100  # two significant digits
