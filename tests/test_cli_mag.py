"""The magnetometer from files and the command line: columns by name, a file of the
magnetometer alone, PX4 logs, `simulate`, `calibrate` with the three sensors, refusals and
bad inputs as one line."""

from __future__ import annotations

import json
import math
import warnings

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv
import pytest

from accelcal import Calibration, InputError, InsufficientDataError
from accelcal._errors import AccelcalWarning
from accelcal.cli import run
from accelcal.io import read, read_mag
from accelcal.io.writers import write_table
from accelcal.mag import MagCalibration, calibrate_mag, imu_mag_session, mag_session
from accelcal.recording import Recording
from helpers import real


def _table(path, names, n=30):
    gen = np.random.default_rng(0)
    cols = {"t": np.arange(n) / 10.0, "ax": gen.normal(0, 0.01, n), "ay": gen.normal(0, 0.01, n),
            "az": 1.0 + gen.normal(0, 0.01, n)}
    cols.update({name: 20.0 + gen.normal(0, 1, n) for name in names})
    pacsv.write_csv(pa.table(cols), path)
    return path


@pytest.mark.parametrize("names, units", [
    (("mx", "my", "mz"), "unknown"),
    (("mag_x", "mag_y", "mag_z"), "unknown"),
    (("magnetometer_x", "magnetometer_y", "magnetometer_z"), "unknown"),
    (("m_x (uT)", "m_y (uT)", "m_z (uT)"), "uT"),
    (("magnetic_field_x", "magnetic_field_y", "magnetic_field_z"), "unknown"),
    (("mag_x_gauss", "mag_y_gauss", "mag_z_gauss"), "G"),
    (("Mag X (mG)", "Mag Y (mG)", "Mag Z (mG)"), "mG"),
])
def test_magnetometer_columns_are_found_by_name(tmp_path, names, units):
    rec = read(_table(tmp_path / "s.csv", names))
    assert rec.mag is not None and rec.mag.shape == (30, 3)
    assert rec.metadata["mag_units"] == units
    assert rec.acc[0, 2] == pytest.approx(1.0, abs=0.1)  # the accelerometer stays itself
    mag = read_mag(tmp_path / "s.csv")
    np.testing.assert_array_equal(mag.acc, rec.mag)
    assert mag.metadata["sensor"] == "magnetometer"


def test_two_of_three_axes_are_no_magnetometer(tmp_path):
    rec = read(_table(tmp_path / "s.csv", ("mx", "my")))
    assert rec.mag is None
    with pytest.raises(InputError, match="no magnetometer columns"):
        read_mag(tmp_path / "s.csv")


def test_a_file_of_the_magnetometer_alone_needs_no_time(tmp_path):
    sim = mag_session(rng=1)
    p = tmp_path / "mag.csv"
    pacsv.write_csv(pa.table({n: sim.raw[:, i] for i, n in enumerate(("mx", "my", "mz"))}), p)
    rec = read(p)  # no time, no fs: a magnetometer alone is a set of points
    assert rec.metadata["sensor"] == "magnetometer" and rec.time is None
    np.testing.assert_allclose(rec.acc, sim.raw)


def test_written_sessions_read_back(tmp_path):
    sim = imu_mag_session(n_poses=8, rng=2)
    p = tmp_path / "imu.parquet"
    write_table(p, sim.recording)
    rec = read(p)
    np.testing.assert_allclose(rec.mag, sim.raw)
    assert rec.metadata["mag_units"] == "uT" and rec.gyro is not None


def test_nan_in_a_magnetometer_column_is_one_line(tmp_path, capsys):
    p = _table(tmp_path / "s.csv", ("mx", "my", "mz"))
    text = p.read_text().splitlines()
    head = text[0].split(",")
    row = text[3].split(",")
    row[head.index('"mx"') if '"mx"' in head else head.index("mx")] = "nan"
    text[3] = ",".join(row)
    p.write_text("\n".join(text) + "\n")
    assert run(["calibrate", str(p), "--field", "48uT"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "NaN" in err[0]


# ---------------------------------------------------------------------------------------
# PX4 logs
# ---------------------------------------------------------------------------------------
def test_px4_magnetometers_are_read():
    pytest.importorskip("pyulog")
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        rec = read_mag(real("pyulog/sample_log_small.ulg"))
    assert rec.metadata["topic"] == "vehicle_magnetometer"  # sensor_mag has 6 messages only
    assert rec.metadata["mag_units"] == "G" and rec.metadata["already_calibrated"]
    assert any(getattr(w.message, "kind", "") == "already-calibrated" for w in seen)
    norm = np.linalg.norm(rec.acc, axis=1)
    assert 0.2 < np.median(norm) < 0.7  # gauss: the Earth's field
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        raw = read_mag(real("pyulog/sample_log_small.ulg"), topic="sensor_mag", instance=1)
    assert raw.metadata["instance"] == 1 and len(raw) == 6


def test_px4s_sample_log_turns_too_little_and_is_refused(capsys):
    pytest.importorskip("pyulog")
    p = real("pyulog/sample.ulg")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rec = read_mag(p)
    assert rec.metadata["topic"] == "sensor_combined"  # magnetometer_ga, older PX4
    assert len(rec) < 0.5 * 17070  # held values read once
    with pytest.raises(InsufficientDataError, match=r"turned only 2[01] degrees") as exc:
        calibrate_mag(rec.acc, time=rec.time, raw_units="G")
    assert exc.value.reason in ("coverage", "conditioning")
    assert run(["calibrate", str(p), "--sensor", "magnetometer"]) == 3
    err = capsys.readouterr().err
    assert "turned only 2" in err and "never pointed along the field" in err


# ---------------------------------------------------------------------------------------
# the World Magnetic Model
# ---------------------------------------------------------------------------------------
def test_the_world_magnetic_models_field_and_dip():
    pytest.importorskip("pygeomag")
    from accelcal.mag import field_at

    f = field_at((52.0, 0.0), "2025-06-01")
    assert f.model == "WMM-2025"
    # NOAA's calculator for 52 N, 0 E, 2025-06-01: 49,225 nT, inclination 66.94 deg
    assert f.field_ut == pytest.approx(49.225, abs=0.01)
    assert f.dip_deg == pytest.approx(66.94, abs=0.01)


def test_a_location_gives_the_field_and_checks_the_dip():
    pytest.importorskip("pygeomag")
    from dataclasses import replace

    from accelcal.mag import field_at, random_mag

    wmm = field_at((52.0, 0.0), "2025-06-01")
    truth = replace(random_mag("uT", rng=4), field=wmm.field_ut, dip_deg=wmm.dip_deg)
    sim = imu_mag_session(n_poses=14, fs=50.0, truth=truth, rng=4)
    from accelcal import calibrate

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", AccelcalWarning)
        acc = calibrate(sim.recording)
        res = calibrate_mag(sim.raw, accel=acc, location=(52.0, 0.0), date="2025-06-01",
                            raw_units="uT")
    assert res.diagnostics.field_source == "wmm" and res.calibration.units == "uT"
    assert res.calibration.field == pytest.approx(wmm.field_ut)
    assert not any("dip" in w for w in res.warnings)
    with pytest.warns(AccelcalWarning, match="differs from the World Magnetic Model") as seen:
        calibrate_mag(sim.raw, accel=acc, location=(-30.0, 20.0), date="2025-06-01",
                      raw_units="uT")
    assert "dip-mismatch" in {w.message.kind for w in seen}


def test_a_location_without_pygeomag_says_how_to_install_it(monkeypatch):
    import sys

    from accelcal.mag import field_at

    monkeypatch.setitem(sys.modules, "pygeomag", None)
    with pytest.raises(InputError, match=r"accelcal\[mag\]"):
        field_at((52.0, 0.0))


@pytest.mark.parametrize("location, text", [
    ((95.0, 0.0), "latitude must be"), (("a", 1), "LAT,LON"), ((1.0,), "LAT,LON"),
])
def test_bad_locations_are_one_line(location, text):
    from accelcal.mag import field_at

    with pytest.raises(InputError, match=text):
        field_at(location)


# ---------------------------------------------------------------------------------------
# the command line
# ---------------------------------------------------------------------------------------
def test_calibrate_writes_the_three_sensors(tmp_path, capsys):
    session, truth = tmp_path / "session.csv", tmp_path / "truth.json"
    assert run(["simulate", "imu", "--mag", "-o", str(session), "--truth", str(truth),
                "--seed", "3", "--interference", "20"]) == 0
    out = tmp_path / "cal.json"
    capsys.readouterr()
    assert run(["calibrate", str(session), "--field", "48uT", "-o", str(out)]) == 0
    text = capsys.readouterr().out
    assert "gyroscope (moves" in text and "magnetometer (in the accelerometer's axes)" in text
    doc = json.loads(out.read_text())
    m = doc["magnetometer"]
    assert {"matrix", "offset", "units", "field", "dip_deg", "uncertainty", "coverage",
            "diagnostics"} <= set(m)
    assert m["units"] == "uT" and m["field"] == 48.0 and m["frame"] == "accelerometer"
    assert m["diagnostics"]["interference"] >= 15
    Calibration.load(out)  # older readers: the accelerometer, the new section ignored
    t = json.loads(truth.read_text())
    fitted = MagCalibration.from_dict(m)
    true = MagCalibration.from_dict(t["magnetometer"])
    assert fitted.dip_deg == pytest.approx(true.dip_deg, abs=6 * fitted.dip_sigma_deg + 0.02)
    # gauge-free: the hard iron in raw units
    np.testing.assert_allclose(fitted.hard_iron, true.hard_iron,
                               atol=6 * max(m["uncertainty"]["hard_iron"]))


def test_calibrate_a_magnetometer_alone_and_a_cap(tmp_path, capsys):
    p = tmp_path / "mag.csv"
    assert run(["simulate", "mag", "-o", str(p), "--seed", "1"]) == 0
    out = tmp_path / "mag.json"
    assert run(["calibrate", str(p), "--field", "48uT", "-o", str(out), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out.split("\n", 1)[1])
    assert doc["magnetometer"]["frame"] == "symmetric"
    assert json.loads(out.read_text())["magnetometer"]["field"] == 48.0
    cap = tmp_path / "cap.csv"
    assert run(["simulate", "mag", "-o", str(cap), "--seed", "1", "--cap-deg", "60"]) == 0
    capsys.readouterr()
    assert run(["calibrate", str(cap), "--field", "48uT", "-o", str(tmp_path / "c.json")]) == 3
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "never pointed along the field" in err[0]
    assert not (tmp_path / "c.json").exists()  # no partial output


def test_a_headerless_file_with_sensor_magnetometer(tmp_path, capsys):
    sim = mag_session(rng=2, raw_units="counts")
    p = tmp_path / "mag.txt"
    np.savetxt(p, sim.raw, fmt="%.0f")
    assert run(["calibrate", str(p), "--sensor", "magnetometer", "--mag-raw-units", "counts",
                "--field", "48uT", "--json"]) == 0
    m = json.loads(capsys.readouterr().out)["magnetometer"]
    assert m["raw_units"] == "counts" and m["units"] == "uT"
    np.testing.assert_allclose(m["hard_iron"], sim.truth.hard_iron,
                               atol=6 * max(m["uncertainty"]["hard_iron"]))


@pytest.mark.parametrize("argv, code, text", [
    (["--field", "48"], 2, "field strength is a number with its units"),
    (["--field", "48uT", "--no-mag"], 2, "--no-mag leaves the magnetometer out"),
    (["--date", "2025-01-01", "--field", "48uT"], 2, "add --location"),
    (["--field", "300uT"], 3, "outside the Earth's"),
])
def test_bad_magnetometer_options_are_one_line(tmp_path, capsys, argv, code, text):
    p = tmp_path / "mag.csv"
    write_table(p, Recording(acc=mag_session(rng=3).raw, fs=50.0),
                names=("mx (uT)", "my (uT)", "mz (uT)"))
    assert run(["calibrate", str(p), *argv]) == code
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and text in err[0], err


def test_magnetometer_options_on_a_file_without_one(tmp_path, capsys):
    p = tmp_path / "lab.csv"
    assert run(["simulate", "lab", "-o", str(p), "--seed", "1"]) == 0
    capsys.readouterr()
    assert run(["calibrate", str(p), "--field", "48uT"]) == 2
    assert "the input has none" in capsys.readouterr().err


def test_simulate_refuses_magnetometer_flags_elsewhere(tmp_path, capsys):
    p = str(tmp_path / "x.csv")
    assert run(["simulate", "lab", "--mag", "-o", p]) == 2
    assert run(["simulate", "imu", "--interference", "3", "-o", p]) == 2
    assert run(["simulate", "mag", "--cap-deg", "0", "-o", p]) == 2
    assert math.isfinite(1.0)
