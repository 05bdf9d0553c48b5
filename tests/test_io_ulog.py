"""PX4 ULog reader (accelcal.io.ulog) against pyulog's own decode of the real logs in
../shared/realdata/pyulog (skipped when absent)."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from accelcal._errors import AccelcalWarning, InputError
from accelcal.io.ulog import info_ulog, read_ulog, scan_ulog
from accelcal.recording import concat

pyulog = pytest.importorskip("pyulog")

SMALL = "sample_log_small.ulg"  # sensor_accel/gyro x3 instances at 1 Hz, sensor_combined
FLIGHT = "sample.ulg"  # sensor_combined only, 250 Hz


@pytest.fixture
def logs(realdata: Path) -> Path:
    path = realdata / "pyulog"
    if not path.is_dir():
        pytest.skip("../shared/realdata/pyulog is absent")
    return path


def dataset(path: Path, name: str, instance: int = 0):
    u = pyulog.ULog(str(path), message_name_filter_list=[name])
    return next(d for d in u.data_list if d.name == name and d.multi_id == instance).data


def read_quietly(path: Path, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", AccelcalWarning)
        return read_ulog(path, **kw)


def test_sensor_combined_matches_pyulog(logs):
    d = dataset(logs / FLIGHT, "sensor_combined")
    with pytest.warns(AccelcalWarning, match="already calibrated") as rec:
        r = read_ulog(logs / FLIGHT)
    assert [w.message.kind for w in rec] == ["already-calibrated"]
    assert "sensor_accel" in rec[0].message.fix
    assert len(r) == 17070 == len(d["timestamp"])
    assert r.units == "m/s^2" and r.metadata["gyro_units"] == "rad/s"
    assert r.metadata["topic"] == "sensor_combined" and r.metadata["already_calibrated"]
    assert r.fs == pytest.approx(250.0, rel=1e-6)
    acc = np.column_stack([d[f"accelerometer_m_s2[{i}]"] for i in range(3)])
    gyro = np.column_stack([d[f"gyro_rad[{i}]"] for i in range(3)])
    np.testing.assert_array_equal(r.acc, acc.astype(np.float64))
    # this log's accelerometer_timestamp_relative is 0: gyro and acc share their times
    np.testing.assert_allclose(r.gyro, gyro, rtol=0, atol=1e-7)
    np.testing.assert_array_equal(r.time, d["timestamp"] / 1e6)
    # still on the ground: the specific force is about 1 g
    assert np.median(np.linalg.norm(r.acc, axis=1)) == pytest.approx(9.81, abs=0.3)


def test_sensor_accel_instance_with_gyro_aligned(logs):
    acc = dataset(logs / SMALL, "sensor_accel", 1)
    gyro = dataset(logs / SMALL, "sensor_gyro", 1)
    r = read_ulog(logs / SMALL, topic="sensor_accel", instance=1)
    assert len(r) == 6 and r.metadata["instance"] == 1 and not r.metadata["already_calibrated"]
    np.testing.assert_array_equal(r.time, acc["timestamp_sample"] / 1e6)
    np.testing.assert_array_equal(r.acc[:, 2], acc["z"].astype(np.float64))
    np.testing.assert_array_equal(r.temperature, acc["temperature"].astype(np.float64))
    assert r.fs == pytest.approx(1.0, rel=1e-3)
    assert r.metadata["device_id"] == int(acc["device_id"][0])
    tg = gyro["timestamp_sample"] / 1e6
    want = np.interp(r.time, tg, gyro["x"])
    inside = (r.time >= tg[0]) & (r.time <= tg[-1])
    np.testing.assert_allclose(r.gyro[inside, 0], want[inside], rtol=1e-6)
    assert np.isnan(r.gyro[~inside]).all()


def test_default_is_raw_only_at_a_usable_rate(logs):
    # sensor_accel is there, at 1 Hz: too slow, so sensor_combined (with the warning)
    info = info_ulog(logs / SMALL)
    assert info["default"]["topic"] == "sensor_combined"
    assert "1 Hz" in info["default"]["why"]
    with pytest.warns(AccelcalWarning, match="already calibrated"):
        assert read_ulog(logs / SMALL).metadata["topic"] == "sensor_combined"


def test_info_lists_messages_and_instances(logs):
    info = info_ulog(logs / SMALL)
    assert info["format"] == "PX4 ULog" and info["damage"] is None
    got = {(m["name"], m["instance"]): m["samples"] for m in info["messages"]}
    assert got == {("sensor_accel", 0): 6, ("sensor_accel", 1): 6, ("sensor_accel", 2): 6,
                   ("sensor_combined", 0): 1298, ("sensor_gyro", 0): 6, ("sensor_gyro", 1): 6,
                   ("sensor_gyro", 2): 6, ("sensor_mag", 0): 6, ("sensor_mag", 1): 6,
                   ("vehicle_magnetometer", 0): 319}  # the magnetometer, read by read_ulog_mag
    mag = next(m for m in info["messages"] if m["name"] == "sensor_mag")
    assert mag["kind"] == "magnetometer" and mag["units"] == "gauss"
    flight = info_ulog(logs / FLIGHT)
    assert flight["dropouts"]["count"] == len(pyulog.ULog(str(logs / FLIGHT)).dropouts)


def test_stream_in_chunks_equals_read(logs):
    whole = read_quietly(logs / FLIGHT)
    with pytest.warns(AccelcalWarning):
        stream = scan_ulog(logs / FLIGHT, chunk_size=1000)
    assert stream.n_samples == len(whole) and stream.fs == whole.fs
    parts = list(stream)
    assert len(parts) == 18 and parts[1].metadata["chunk_start"] == 1000
    joined = concat(parts)
    np.testing.assert_array_equal(joined.acc, whole.acc)
    np.testing.assert_array_equal(joined.gyro, whole.gyro)
    assert len(list(stream)) == 18  # a second pass


def test_still_periods_of_the_stream_equal_those_of_the_recording(logs):
    from accelcal import find_still

    whole = read_quietly(logs / FLIGHT)
    with pytest.warns(AccelcalWarning):
        stream = scan_ulog(logs / FLIGHT, chunk_size=777)
    a, b = find_still(whole), find_still(stream)
    assert len(a) == len(b) > 0 and a.units == "m/s^2"
    np.testing.assert_array_equal(a.to_columns()["start"], b.to_columns()["start"])
    np.testing.assert_allclose(a.to_columns()["mean_z"], b.to_columns()["mean_z"], rtol=1e-12)


@pytest.mark.parametrize(
    ("kw", "message"),
    [
        ({"topic": "sensor_mag"}, "topic='sensor_mag' holds magnetometer data; accelcal reads "
                                  "acceleration from 'sensor_accel', 'sensor_combined'"),
        ({"topic": "vehicle_attitude"}, "topic='vehicle_attitude' is not an IMU message"),
        ({"topic": "sensor_accel", "instance": 3},
         "sensor_accel has no instance=3; the log holds instance 0, 1, 2"),
    ],
)
def test_selection_errors_name_what_is_there(logs, kw, message):
    with pytest.raises(InputError, match=message.replace("(", r"\(")):
        read_ulog(logs / SMALL, **kw)


def test_no_such_message(logs):
    with pytest.raises(InputError, match=r"no message topic='sensor_accel' in the log; it "
                                         r"holds 'sensor_combined'"):
        read_ulog(logs / FLIGHT, topic="sensor_accel")


def test_truncated_log_reads_up_to_the_cut(logs, tmp_path):
    data = (logs / FLIGHT).read_bytes()
    cut = tmp_path / "cut.ulg"
    cut.write_bytes(data[: len(data) // 2 + 3])
    with pytest.warns(AccelcalWarning) as rec:
        r = read_ulog(cut)
    damaged = [w.message for w in rec if w.message.kind == "damaged"]
    assert len(damaged) == 1 and "cut inside a message" in str(damaged[0])
    whole = read_quietly(logs / FLIGHT)
    assert 0 < len(r) < len(whole)
    np.testing.assert_array_equal(r.acc, whole.acc[: len(r)])
    assert info_ulog(cut)["damage"].startswith("the log is cut")


def test_nothing_readable_and_not_a_ulog(logs, tmp_path):
    head = tmp_path / "head.ulg"
    head.write_bytes((logs / FLIGHT).read_bytes()[:3000])
    with pytest.raises(InputError, match=r"no IMU samples in the log .*; the log is cut"):
        read_ulog(head)
    other = tmp_path / "other.ulg"
    other.write_text("not a log\n")
    with pytest.raises(InputError, match="not a readable PX4 ULog file"):
        read_ulog(other)
    with pytest.raises(InputError, match="no such file"):
        read_ulog(tmp_path / "missing.ulg")


# -- damaged logs never crash the reader ---------------------------------------------------


@settings(max_examples=20, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(kind=st.sampled_from(["flip", "zero", "truncate", "append"]), where=st.floats(0, 1),
       length=st.integers(1, 400))
def test_damaged_logs_read_or_refuse(logs, tmp_path_factory, kind, where, length):
    data = (logs / SMALL).read_bytes()
    at = int(where * (len(data) - 1))
    if kind == "truncate":
        data = data[:at]
    elif kind == "append":
        data = data + data[at : at + length * 20]
    else:
        block = bytes(b ^ 0x5A for b in data[at : at + length]) if kind == "flip" else (
            b"\0" * length)
        data = data[:at] + block[: len(data) - at] + data[at + length :]
    path = tmp_path_factory.mktemp("mutant") / "log.ulg"
    path.write_bytes(data)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", AccelcalWarning)
        try:
            r = read_ulog(path)
        except InputError as exc:
            assert "\n" not in str(exc)
            return
        info_ulog(path)
    assert r.acc.shape == (len(r), 3) and len(r) > 0
    assert np.isfinite(r.fs) and r.fs > 0
