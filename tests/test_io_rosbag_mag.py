"""ROS bags' sensor_msgs/MagneticField topics (accelcal.io.rosbag.read_rosbag_mag): bags
written here with rosbags' writers and known fields (ROS 1, ROS 2 sqlite3 and mcap), read
back exactly in uT; the topic chosen; `info` and `calibrate bag --field 48uT`."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from accelcal._errors import InputError
from accelcal.cli import run
from accelcal.io import read_mag
from accelcal.io.rosbag import info_rosbag, read_rosbag_mag

pytest.importorskip("rosbags")
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_typestore

from accelcal.mag import MagCalibration, imu_mag_session
from test_io_rosbag import IMU, MAG, T0, Truth, imu_message

KINDS = ["ros1", "sqlite3", "mcap"]


class Field:
    """Known samples of one MagneticField topic: stamps (ns) and the field (tesla)."""

    def __init__(self, stamp: np.ndarray, tesla: np.ndarray) -> None:
        self.stamp, self.tesla = np.asarray(stamp, np.int64), np.asarray(tesla, float)
        self.frame = ["mag_link"[: k % 9] for k in range(len(self.stamp))]  # varying lengths

    @classmethod
    def random(cls, n: int, rng: int = 0) -> Field:
        g = np.random.default_rng(rng)
        stamp = T0 + np.arange(n, dtype=np.int64) * 10_000_000 + g.integers(0, 1000, n)
        return cls(stamp, g.normal(0, 30e-6, (n, 3)))


def mag_message(ts, field: Field, i: int):
    T = ts.types
    ns = int(field.stamp[i])
    header = dict(stamp=T["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9),
                  frame_id=field.frame[i])
    if "seq" in T["std_msgs/msg/Header"].__dataclass_fields__:
        header["seq"] = i
    return T[MAG](header=T["std_msgs/msg/Header"](**header),
                  magnetic_field=T["geometry_msgs/msg/Vector3"](*field.tesla[i]),
                  magnetic_field_covariance=np.full(9, 1e-12))


def write_mag_bag(path: Path, kind: str, mags: dict[str, Field],
                  imu: dict[str, Truth] | None = None) -> Path:
    """A bag of `kind` ("ros1", "sqlite3", "mcap") with the MagneticField topics `mags`
    and the Imu topics `imu`, each message logged 0.5 ms after its stamp."""
    if kind == "ros1":
        ts = get_typestore(Stores.ROS1_NOETIC)
        writer, serialize = Writer1(path), ts.serialize_ros1
    else:
        ts = get_typestore(Stores.ROS2_HUMBLE)
        plugin = StoragePlugin.MCAP if kind == "mcap" else StoragePlugin.SQLITE3
        writer = Writer2(path, version=8, storage_plugin=plugin)
        serialize = ts.serialize_cdr
    events = []
    with writer:
        for name, truth in (imu or {}).items():
            c = writer.add_connection(name, IMU, typestore=ts)
            events += [(int(truth.log[i]), c, IMU, imu_message(ts, truth, i))
                       for i in range(len(truth.stamp))]
        for name, field in mags.items():
            c = writer.add_connection(name, MAG, typestore=ts)
            events += [(int(field.stamp[i]) + 500_000, c, MAG, mag_message(ts, field, i))
                       for i in range(len(field.stamp))]
        for log, c, msgtype, msg in sorted(events, key=lambda e: e[0]):
            writer.write(c, log, serialize(msg, msgtype))
    return path


def _path(tmp_path: Path, kind: str, name: str = "mag") -> Path:
    return tmp_path / (f"{name}.bag" if kind == "ros1" else f"{name}_{kind}")


@pytest.mark.parametrize("kind", KINDS)
def test_fields_and_times_read_back_exactly_in_ut(tmp_path, kind):
    field = Field.random(300)
    path = write_mag_bag(_path(tmp_path, kind), kind, {"/mag": field},
                         imu={"/imu": Truth(50)})
    r = read_rosbag_mag(path)
    np.testing.assert_allclose(r.acc, field.tesla * 1e6, rtol=1e-15, atol=0)
    np.testing.assert_array_equal(r.time, field.stamp / 1e9)
    assert r.fs == pytest.approx(100.0, rel=1e-3)
    m = r.metadata
    assert m["sensor"] == "magnetometer" and m["mag_units"] == "uT"
    assert m["topic"] == "/mag" and m["msgtype"] == MAG and m["time_source"] == "header.stamp"
    assert "gyro_units" not in m
    np.testing.assert_array_equal(read_mag(path).acc, r.acc)  # the front door goes here


def test_topic_selection(tmp_path):
    a, b = Field.random(40, rng=1), Field.random(60, rng=2)
    path = write_mag_bag(tmp_path / "two.bag", "ros1", {"/mag0": a, "/mag1": b},
                         imu={"/imu": Truth(20)})
    with pytest.raises(InputError, match=r"2 sensor_msgs/msg/MagneticField topics: '/mag0', "
                                         r"'/mag1'; choose one with topic='/mag0'"):
        read_rosbag_mag(path)
    np.testing.assert_allclose(read_rosbag_mag(path, topic="mag1").acc, b.tesla * 1e6)
    with pytest.raises(InputError, match=r"topic='/imu' holds sensor_msgs/msg/Imu; accelcal "
                                         r"reads sensor_msgs/msg/MagneticField topics"):
        read_rosbag_mag(path, topic="/imu")
    info = info_rosbag(path)
    assert info["magnetometer"]["topic"] is None and "2 sensor_msgs" in info["magnetometer"]["why"]


def test_a_bag_without_a_magnetometer(tmp_path):
    path = write_mag_bag(tmp_path / "imu.bag", "ros1", {}, imu={"/imu": Truth(20)})
    with pytest.raises(InputError, match=r"no sensor_msgs/msg/MagneticField topic in the bag"):
        read_mag(path)
    assert info_rosbag(path)["magnetometer"] is None


def test_info_lists_the_magnetometer_as_read(tmp_path, capsys):
    path = write_mag_bag(tmp_path / "b", "mcap", {"/mag": Field.random(90)},
                         imu={"/imu": Truth(90)})
    assert run(["info", str(path)]) == 0
    out = capsys.readouterr().out
    assert "/mag  sensor_msgs/msg/MagneticField  90 msgs" in out
    assert "/mag as the magnetometer (the only MagneticField topic; tesla read as uT)" in out


@pytest.mark.parametrize("kind", ["ros1", "mcap"])
def test_calibrate_a_bag_fits_the_magnetometer(tmp_path, capsys, kind):
    sim = imu_mag_session(n_poses=12, rng=6, gyro_raw_units="rad/s")
    rec = sim.imu.recording
    t = np.asarray(rec.time, float) - rec.time[0]
    scale = {"counts": 9.80665 / 4096, "g": 9.80665}.get(rec.units, 1.0)  # to m/s^2
    truth = Truth.of(t, np.asarray(rec.acc, float) * scale, np.asarray(sim.imu.gyro, float))
    field = Field(truth.stamp, sim.raw * 1e-6)  # uT -> tesla, at the Imu's stamps
    bag = write_mag_bag(_path(tmp_path, kind, "session"), kind, {"/mag": field},
                        imu={"/imu": truth})
    out = tmp_path / "cal.json"
    assert run(["calibrate", str(bag), "--field", "48uT", "-o", str(out)]) == 0
    m = json.loads(out.read_text())["magnetometer"]
    assert m["raw_units"] == "uT" and m["frame"] == "accelerometer" and m["field"] == 48.0
    fitted = MagCalibration.from_dict(m)
    np.testing.assert_allclose(fitted.hard_iron, sim.truth.hard_iron,
                               atol=6 * max(m["uncertainty"]["hard_iron"]))
    assert fitted.dip_deg == pytest.approx(sim.truth.dip_deg,
                                           abs=6 * fitted.dip_sigma_deg + 0.02)
    capsys.readouterr()
    assert run(["calibrate", str(bag), "--mag-topic", "/nope", "--field", "48uT"]) == 2
    assert "no topic --mag-topic /nope in the bag" in capsys.readouterr().err
