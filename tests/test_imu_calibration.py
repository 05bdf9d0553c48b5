"""`ImuCalibration`: both sensors' calibrations in one value with one JSON form, read and
written the way earlier accelcal versions read and wrote the IMU's file."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from accelcal import Calibration, ImuCalibration, InputError, TemperatureTerms
from accelcal.gyro import GyroCalibration, GyroResult
from accelcal.mag import MagCalibration
from accelcal.model import MODELS, RAW_UNITS, UNITS

# written by `accelcal calibrate session.csv -o imu_calibration_v1.json --gyro-raw-units
# counts` (accelcal 0.x, before ImuCalibration) on `accelcal simulate imu -o session.csv
# --poses 16 --seed 7 --units counts`
V1 = Path(__file__).parent / "data" / "imu_calibration_v1.json"

_small = st.floats(-0.05, 0.05, allow_nan=False)
_gain = st.floats(0.2, 5.0, allow_nan=False)
_offset = st.floats(-100, 100, allow_nan=False)


@st.composite
def accelerometers(draw: st.DrawFn) -> Calibration:
    m = np.diag(draw(st.tuples(_gain, _gain, _gain)))
    m[np.triu_indices(3, 1)] = draw(st.tuples(_small, _small, _small))
    b = np.array(draw(st.tuples(_offset, _offset, _offset))) * 1e-3
    temp = None
    if draw(st.booleans()):
        temp = TemperatureTerms(draw(st.floats(-20, 60)), b * 1e-2,
                                np.array(draw(st.tuples(_small, _small, _small))) * 1e-2)
    return Calibration(m, b, model=draw(st.sampled_from(MODELS)),
                       units=draw(st.sampled_from(UNITS)),
                       raw_units=draw(st.sampled_from(RAW_UNITS)),
                       gravity=draw(st.one_of(st.none(), st.floats(0.5, 20.0))),
                       temperature=temp)


@st.composite
def gyroscopes(draw: st.DrawFn) -> GyroCalibration | None:
    if not draw(st.booleans()):
        return None
    t = np.eye(3)
    t[~np.eye(3, dtype=bool)] = draw(st.tuples(*[_small] * 6))
    m = t @ np.diag(draw(st.tuples(_gain, _gain, _gain))) * 1e-3
    g = np.array(draw(st.tuples(*[_small] * 9))).reshape(3, 3) if draw(st.booleans()) else None
    return GyroCalibration(m, np.array(draw(st.tuples(_offset, _offset, _offset))) * 1e-3,
                           draw(st.sampled_from(["rad/s", "deg/s"])),
                           draw(st.sampled_from(["counts", "rad/s", "deg/s", "unknown"])), g)


@st.composite
def magnetometers(draw: st.DrawFn) -> MagCalibration | None:
    if not draw(st.booleans()):
        return None
    t = np.eye(3)
    t[~np.eye(3, dtype=bool)] = draw(st.tuples(*[_small] * 6))
    m = t @ np.diag(draw(st.tuples(_gain, _gain, _gain)))
    frame = draw(st.sampled_from(["symmetric", "accelerometer"]))
    dip = draw(st.one_of(st.none(), st.floats(-89, 89)))
    return MagCalibration(m, np.array(draw(st.tuples(_offset, _offset, _offset))),
                          draw(st.sampled_from(["uT", "nT", "G", "mG", "raw"])),
                          draw(st.sampled_from(["uT", "G", "counts", "unknown"])),
                          draw(st.floats(0.1, 1e5)), dip, None if dip is None else 0.1, frame)


def _same_mag(a: MagCalibration, b: MagCalibration) -> None:
    np.testing.assert_array_equal(a.matrix, b.matrix)
    np.testing.assert_array_equal(a.offset, b.offset)
    assert (a.units, a.raw_units, a.field, a.dip_deg, a.dip_sigma_deg, a.frame) == \
        (b.units, b.raw_units, b.field, b.dip_deg, b.dip_sigma_deg, b.frame)


@settings(max_examples=60, deadline=None)
@given(acc=accelerometers(), gyro=gyroscopes(), mag=magnetometers())
def test_the_json_form_round_trips_and_is_stable(acc, gyro, mag):
    imu = ImuCalibration(acc, gyro, mag)
    text = imu.to_json()
    json.loads(text, parse_constant=lambda c: pytest.fail(f"{c} in the file"))
    back = ImuCalibration.from_json(text)
    assert back.allclose(imu, rtol=0, atol=0)
    assert (back.accelerometer.units, back.accelerometer.raw_units, back.accelerometer.model) \
        == (acc.units, acc.raw_units, acc.model)
    if gyro is None:
        assert back.gyroscope is None and "gyroscope" not in json.loads(text)
    else:
        g = back.gyroscope
        assert (g.units, g.raw_units) == (gyro.units, gyro.raw_units)
        if gyro.g_sensitivity is None:
            assert g.g_sensitivity is None
        else:
            np.testing.assert_array_equal(g.g_sensitivity, gyro.g_sensitivity)
    if mag is None:
        assert back.magnetometer is None and "magnetometer" not in json.loads(text)
    else:
        _same_mag(back.magnetometer, mag)
    assert ImuCalibration.from_json(back.to_json()).to_json() == back.to_json()


@settings(max_examples=30, deadline=None)
@given(mag=magnetometers().filter(lambda m: m is not None))
def test_a_magnetometer_alone_is_a_file_of_its_section(mag):
    imu = ImuCalibration(None, magnetometer=mag)
    doc = imu.to_dict()
    assert list(doc) == ["magnetometer"] and doc["magnetometer"] == mag.to_dict()
    back = ImuCalibration.from_json(imu.to_json())
    assert back.accelerometer is None and back.gyroscope is None and back.allclose(imu)
    _same_mag(back.magnetometer, mag)
    raw = np.array([[10.0, -20.0, 30.0], [0.5, 0.25, -1.0]])
    np.testing.assert_array_equal(back.field(raw), raw @ mag.matrix.T + mag.offset)
    with pytest.raises(InputError, match="a magnetometer's alone: apply it with `field`"):
        back.apply(raw)


def test_a_magnetometers_file_is_refused_where_the_accelerometer_is_needed(tmp_path, capsys):
    from accelcal.cli import run

    path = tmp_path / "mag.json"
    mag = MagCalibration(np.eye(3), np.zeros(3), units="uT", raw_units="uT", field=48.0)
    ImuCalibration(None, magnetometer=mag).save(path)
    assert ImuCalibration.load(path).magnetometer is not None
    with pytest.raises(InputError, match=r"mag\.json: holds a magnetometer's calibration "
                                         "alone, and this needs the accelerometer's"):
        ImuCalibration.load(path, accelerometer=True)
    rec = tmp_path / "rec.csv"
    rec.write_text("x,y,z\n" + "0,0,1\n" * 50)
    assert run(["apply", str(path), str(rec), "-o", str(tmp_path / "out.csv")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("accelcal: error: ") and "holds a magnetometer's calibration" in err
    assert "\n" not in err and not (tmp_path / "out.csv").exists()


@settings(max_examples=30, deadline=None)
@given(acc=accelerometers(), gyro=gyroscopes(), mag=magnetometers())
def test_the_file_is_an_accelerometer_calibration_with_sensor_sections(acc, gyro, mag):
    """Every reader of the accelerometer alone reads an IMU's file: its keys are those of
    `Calibration.to_dict` (and only the other sensors' sections besides)."""
    doc = ImuCalibration(acc, gyro, mag).to_dict()
    assert list(doc) == [*acc.to_dict(), *(["gyroscope"] if gyro is not None else []),
                         *(["magnetometer"] if mag is not None else [])]
    assert Calibration.from_dict(doc).allclose(acc, rtol=0, atol=0)
    if gyro is not None:
        assert doc["gyroscope"] == gyro.to_dict()
    if mag is not None:
        assert doc["magnetometer"] == mag.to_dict()


def test_a_file_of_the_earlier_form_loads_both_sensors(tmp_path):
    path = tmp_path / "imu.json"
    shutil.copy(V1, path)
    doc = json.loads(path.read_text())
    imu = ImuCalibration.load(path)
    assert imu.accelerometer.allclose(Calibration.load(path), rtol=0, atol=0)
    fitted = GyroResult.from_dict(doc["gyroscope"]).calibration
    np.testing.assert_array_equal(imu.gyroscope.matrix, fitted.matrix)
    np.testing.assert_array_equal(imu.gyroscope.offset, doc["gyroscope"]["offset"])
    assert (imu.gyroscope.units, imu.gyroscope.raw_units) == ("rad/s", "counts")
    # written again, the calibration keeps the earlier file's keys and values
    again = imu.to_dict()
    for key, value in again.items():
        if key != "gyroscope":
            assert doc[key] == value, key
    for key, value in again["gyroscope"].items():
        assert doc["gyroscope"][key] == value, key


def test_an_accelerometer_file_is_an_imu_without_a_gyroscope(tmp_path):
    cal = Calibration(np.diag([1.01, 0.99, 1.0]), np.array([0.01, 0.0, -0.02]), units="g")
    path = tmp_path / "acc.json"
    cal.save(path)
    imu = ImuCalibration.load(path)
    assert imu.gyroscope is None and imu.accelerometer.allclose(cal)
    f, w = imu.apply(np.array([[0.0, 0.0, 1.0]]))
    np.testing.assert_allclose(f, cal.apply(np.array([[0.0, 0.0, 1.0]])))
    assert w is None
    with pytest.raises(InputError, match="no gyroscope section"):
        imu.apply(np.zeros((1, 3)), gyro=np.zeros((1, 3)))


def test_g_sensitivity_takes_the_calibrated_force_in_units_of_gravity():
    acc = Calibration(np.eye(3) * 9.80665, np.zeros(3), units="m/s^2", gravity=9.80665)
    gyro = GyroCalibration(np.eye(3) * 0.01, np.zeros(3), "rad/s", "counts",
                           np.diag([0.1, 0.2, 0.3]))
    imu = ImuCalibration(acc, gyro)
    raw_acc, raw_gyro = np.array([[0.0, 0.0, 1.0]]), np.array([[10.0, 20.0, 30.0]])
    f, w = imu.apply(raw_acc, gyro=raw_gyro)
    np.testing.assert_allclose(f, [[0.0, 0.0, 9.80665]])
    np.testing.assert_allclose(w, gyro.apply(raw_gyro, np.array([[0.0, 0.0, 1.0]])))
    np.testing.assert_allclose(w, [[0.1, 0.2, 0.6]])
    with pytest.raises(InputError, match="g-sensitivity terms: pass the calibrated"):
        imu.rates(raw_gyro)


def test_bad_parts_and_a_bad_section_are_refused_naming_them(tmp_path):
    cal = Calibration(np.eye(3), np.zeros(3))
    with pytest.raises(InputError, match="`accelerometer` must be a Calibration or None, "
                                         "got dict"):
        ImuCalibration({"matrix": 1})  # type: ignore[arg-type]
    with pytest.raises(InputError, match="`gyroscope` must be a GyroCalibration or None"):
        ImuCalibration(cal, cal)  # type: ignore[arg-type]
    path = tmp_path / "bad.json"
    path.write_text(json.dumps({**cal.to_dict(), "gyroscope": {"matrix": [[1, 0, 0]] * 3}}))
    with pytest.raises(InputError, match=r"bad\.json: `gyroscope`: a `gyroscope` section "
                                         r"must be an object with `matrix`"):
        ImuCalibration.load(path)
    assert Calibration.load(path).allclose(cal)  # the accelerometer's readers are not affected
    path.write_text(json.dumps({**cal.to_dict(), "magnetometer": {"matrix": 1}}))
    with pytest.raises(InputError, match=r"bad\.json: `magnetometer`: a `magnetometer` "
                                         r"section must be an object"):
        ImuCalibration.load(path)
    with pytest.raises(InputError, match="needs its accelerometer's"):
        ImuCalibration(None, GyroCalibration(np.eye(3), np.zeros(3)))
    with pytest.raises(InputError, match="needs its accelerometer's"):
        ImuCalibration(None)


def test_a_calibrate_result_of_the_three_sensors_loads_as_one(tmp_path, monkeypatch):
    """`accelcal calibrate` of an accelerometer + gyroscope + magnetometer session: the file
    loads as the three calibrations, each what its section says; written again, its sections
    keep their calibrations' keys and values."""
    from accelcal.cli import run

    monkeypatch.chdir(tmp_path)
    assert run(["simulate", "imu", "--mag", "-o", "s.csv", "--seed", "3", "--poses", "16"]) == 0
    assert run(["calibrate", "s.csv", "--field", "48uT", "-o", "imu.json"]) == 0
    doc = json.loads((tmp_path / "imu.json").read_text())
    imu = ImuCalibration.load(tmp_path / "imu.json")
    assert imu.accelerometer.allclose(Calibration.from_dict(doc), rtol=0, atol=0)
    m = imu.magnetometer
    np.testing.assert_array_equal(m.matrix, doc["magnetometer"]["matrix"])
    np.testing.assert_array_equal(m.offset, doc["magnetometer"]["offset"])
    assert (m.units, m.field, m.frame) == ("uT", 48.0, "accelerometer")
    np.testing.assert_array_equal(imu.gyroscope.matrix, doc["gyroscope"]["matrix"])
    again = imu.to_dict()
    for section in ("gyroscope", "magnetometer"):
        for key, value in again[section].items():
            assert doc[section][key] == value, (section, key)
