"""ROS bag reader (accelcal.io.rosbag): bags written here with rosbags' writers and known
values (ROS 1, ROS 2 sqlite3 and mcap), read back exactly; selection, time sources, damage."""

from __future__ import annotations

import functools
import shutil
import sys
import tempfile
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from accelcal._errors import AccelcalWarning, InputError
from accelcal.io.rosbag import info_rosbag, read_rosbag, scan_rosbag
from accelcal.recording import concat

pytest.importorskip("rosbags")
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_typestore

IMU = "sensor_msgs/msg/Imu"
MAG = "sensor_msgs/msg/MagneticField"
T0 = 1_700_000_000_000_000_000  # ns since 1970


class Truth:
    """Known samples of one IMU topic: times (ns), acc (m/s^2), gyro (rad/s)."""

    def __init__(self, n: int, rng: int = 0, dt_ns: int = 5_000_000) -> None:
        g = np.random.default_rng(rng)
        self.stamp = T0 + np.arange(n, dtype=np.int64) * dt_ns + g.integers(0, 1000, n)
        self.log = self.stamp + 700_000  # logged 0.7 ms after sampling
        self.acc = g.normal([0, 0, 9.81], 0.05, (n, 3))
        self.gyro = g.normal(0, 0.01, (n, 3))
        self.frame = ["imu_link"[: k] for k in g.integers(0, 9, n)]  # varying lengths

    @classmethod
    def of(cls, time_s: np.ndarray, acc: np.ndarray, gyro: np.ndarray) -> Truth:
        """The samples of a recording, stamped from `T0`."""
        truth = cls(len(acc))
        truth.stamp = T0 + np.round(time_s * 1e9).astype(np.int64)
        truth.log = truth.stamp + 700_000
        truth.acc, truth.gyro = acc, gyro
        return truth


def imu_message(ts, truth: Truth, i: int, *, zero_stamp: bool = False,
                no_gyro: bool = False):
    T = ts.types
    ns = 0 if zero_stamp else int(truth.stamp[i])
    header = dict(stamp=T["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9),
                  frame_id=truth.frame[i])
    if "seq" in T["std_msgs/msg/Header"].__dataclass_fields__:
        header["seq"] = i
    v3 = T["geometry_msgs/msg/Vector3"]
    gyro_cov = np.zeros(9)
    gyro_cov[0] = -1.0 if no_gyro else 0.0
    return T[IMU](
        header=T["std_msgs/msg/Header"](**header),
        orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
        orientation_covariance=np.full(9, 0.5),
        angular_velocity=v3(*truth.gyro[i]),
        angular_velocity_covariance=gyro_cov,
        linear_acceleration=v3(*truth.acc[i]),
        linear_acceleration_covariance=np.full(9, 0.25),
    )


def mag_message(ts, ns: int):
    T = ts.types
    header = dict(stamp=T["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9),
                  frame_id="mag")
    if "seq" in T["std_msgs/msg/Header"].__dataclass_fields__:
        header["seq"] = 0
    return T[MAG](header=T["std_msgs/msg/Header"](**header),
                  magnetic_field=T["geometry_msgs/msg/Vector3"](x=2e-5, y=0.0, z=4e-5),
                  magnetic_field_covariance=np.zeros(9))


def write_bag(path: Path, kind: str, topics: dict[str, Truth], *, mag: bool = False,
              zero_stamp=lambda i: False, no_gyro: bool = False, compression=None,
              chunk_threshold: int | None = None) -> Path:
    """A bag of `kind` ("ros1", "sqlite3", "mcap") with the Imu `topics` (and /mag)."""
    if kind == "ros1":
        ts = get_typestore(Stores.ROS1_NOETIC)
        writer = Writer1(path)
        if compression:
            writer.set_compression(compression)
        if chunk_threshold:
            writer.chunk_threshold = chunk_threshold
        serialize = ts.serialize_ros1
    else:
        ts = get_typestore(Stores.ROS2_HUMBLE)
        plugin = StoragePlugin.MCAP if kind == "mcap" else StoragePlugin.SQLITE3
        writer = Writer2(path, version=8, storage_plugin=plugin)
        serialize = ts.serialize_cdr
    with writer:
        conns = {name: writer.add_connection(name, IMU, typestore=ts) for name in topics}
        if mag:
            mconn = writer.add_connection("/mag", MAG, typestore=ts)
            writer.write(mconn, T0, serialize(mag_message(ts, T0), MAG))
        for name, truth in topics.items():
            for i in range(len(truth.stamp)):
                msg = imu_message(ts, truth, i, zero_stamp=zero_stamp(i), no_gyro=no_gyro)
                writer.write(conns[name], int(truth.log[i]), serialize(msg, IMU))
    return path


KINDS = ["ros1", "sqlite3", "mcap"]


def bag_path(tmp_path: Path, kind: str) -> Path:
    return tmp_path / ("imu.bag" if kind == "ros1" else f"imu_{kind}")


@pytest.mark.parametrize("kind", KINDS)
def test_values_and_header_times_read_back_exactly(tmp_path, kind):
    truth = Truth(400)
    path = write_bag(bag_path(tmp_path, kind), kind, {"/imu": truth}, mag=True)
    r = read_rosbag(path)
    assert len(r) == 400 and r.units == "m/s^2"
    np.testing.assert_array_equal(r.acc, truth.acc)
    np.testing.assert_array_equal(r.gyro, truth.gyro)
    np.testing.assert_array_equal(r.time, truth.stamp / 1e9)
    assert r.fs == pytest.approx(200.0, rel=1e-3)
    m = r.metadata
    assert m["gyro_units"] == "rad/s" and m["time_source"] == "header.stamp"
    assert m["topic"] == "/imu" and m["magnetometer_topics"] == ["/mag"]
    assert m["format"] == ("ROS 1 bag" if kind == "ros1" else f"ROS 2 bag ({kind})")


@pytest.mark.parametrize("kind", ["ros1", "mcap"])
def test_unset_stamps_take_the_log_time(tmp_path, kind):
    truth = Truth(300, rng=1)
    path = write_bag(bag_path(tmp_path, kind), kind, {"/imu": truth},
                     zero_stamp=lambda i: i % 3 == 0)
    r = read_rosbag(path)
    want = np.where(np.arange(300) % 3 == 0, truth.log, truth.stamp) / 1e9
    np.testing.assert_array_equal(r.time, want)
    assert r.metadata["time_source"] == "mixed"
    path2 = write_bag(tmp_path / ("zero.bag" if kind == "ros1" else "zero"), kind, {"/imu": truth},
                      zero_stamp=lambda i: True)
    r2 = read_rosbag(path2)
    np.testing.assert_array_equal(r2.time, truth.log / 1e9)
    assert r2.metadata["time_source"] == "log time"


def test_ros2_bag_by_folder_metadata_or_storage_file(tmp_path):
    truth = Truth(50)
    folder = write_bag(tmp_path / "b", "sqlite3", {"/imu": truth})
    storage = next(folder.glob("*.db3"))
    for path in (folder, folder / "metadata.yaml", storage):
        np.testing.assert_array_equal(read_rosbag(path).acc, truth.acc)


def test_compressed_ros1_and_no_gyro(tmp_path):
    truth = Truth(300, rng=2)
    path = write_bag(tmp_path / "lz4.bag", "ros1", {"/imu": truth}, no_gyro=True,
                     compression=Writer1.CompressionFormat.LZ4)
    r = read_rosbag(path)
    np.testing.assert_array_equal(r.acc, truth.acc)
    assert r.gyro is None and r.metadata["gyro_units"] is None


def test_a_topic_without_acceleration_is_refused(tmp_path):
    ts = get_typestore(Stores.ROS2_HUMBLE)
    path = tmp_path / "gyro_only"
    truth = Truth(20)
    with Writer2(path, version=8, storage_plugin=StoragePlugin.MCAP) as w:
        c = w.add_connection("/gyro", IMU, typestore=ts)
        for i in range(20):
            msg = imu_message(ts, truth, i)
            msg.linear_acceleration_covariance[0] = -1.0  # ROS: "no linear acceleration"
            w.write(c, int(truth.log[i]), ts.serialize_cdr(msg, IMU))
    with pytest.raises(InputError, match=r"topic='/gyro' says its messages carry no linear "
                                         r"acceleration"):
        read_rosbag(path)


def test_stream_in_small_chunks_equals_read(tmp_path):
    truth = Truth(103)
    path = write_bag(tmp_path / "s.bag", "ros1", {"/imu": truth})
    stream = scan_rosbag(path, chunk_size=10)
    assert stream.n_samples == 103 and stream.units == "m/s^2"
    parts = list(stream)
    assert [len(p) for p in parts] == [10] * 10 + [3]
    assert parts[4].metadata["chunk_start"] == 40
    whole = concat(parts)
    np.testing.assert_array_equal(whole.acc, truth.acc)
    np.testing.assert_array_equal(whole.gyro, truth.gyro)
    assert len(concat(stream)) == 103  # a second pass reads the bag anew


def test_topic_selection(tmp_path):
    a, b = Truth(60, rng=3), Truth(80, rng=4)
    path = write_bag(tmp_path / "two.bag", "ros1", {"/imu0": a, "/imu1": b}, mag=True)
    with pytest.raises(InputError, match=r"2 sensor_msgs/msg/Imu topics: '/imu0', '/imu1'; "
                                         r"choose one with topic='/imu0'"):
        read_rosbag(path)
    np.testing.assert_array_equal(read_rosbag(path, topic="/imu1").acc, b.acc)
    np.testing.assert_array_equal(read_rosbag(path, topic="imu0").acc, a.acc)
    with pytest.raises(InputError, match=r"no topic topic='/cam' in the bag; it holds "
                                         r"'/imu0' \(sensor_msgs/msg/Imu\), '/imu1'"):
        read_rosbag(path, topic="/cam")
    with pytest.raises(InputError, match=r"topic='/mag' holds sensor_msgs/msg/MagneticField; "
                                         r"accelcal reads sensor_msgs/msg/Imu topics "
                                         r"\(this bag's: '/imu0', '/imu1'\)"):
        read_rosbag(path, topic="/mag")


def test_no_imu_topic(tmp_path):
    ts = get_typestore(Stores.ROS1_NOETIC)
    path = tmp_path / "mag.bag"
    with Writer1(path) as w:
        c = w.add_connection("/mag", MAG, typestore=ts)
        w.write(c, T0, ts.serialize_ros1(mag_message(ts, T0), MAG))
    with pytest.raises(InputError, match=r"no sensor_msgs/msg/Imu topic in the bag; it holds "
                                         r"'/mag' \(sensor_msgs/msg/MagneticField\)"):
        read_rosbag(path)
    info = info_rosbag(path)
    assert info["topics"][0]["kind"] == "magnetometer" and info["default"]["topic"] is None


@pytest.mark.parametrize("kind", ["ros1", "mcap"])
def test_truncated_bag_reads_up_to_the_damage(tmp_path, kind):
    truth = Truth(600, rng=5)
    path = write_bag(bag_path(tmp_path, kind), kind, {"/imu": truth}, chunk_threshold=30_000)
    if kind == "ros1":
        cut = tmp_path / "cut.bag"
        data = path.read_bytes()
        cut.write_bytes(data[: len(data) // 2])
    else:
        cut = tmp_path / "cut_mcap"
        cut.mkdir()
        (cut / "metadata.yaml").write_bytes((path / "metadata.yaml").read_bytes())
        storage = next(path.glob("*.mcap"))
        data = storage.read_bytes()
        (cut / storage.name).write_bytes(data[: len(data) // 2])
    with pytest.warns(AccelcalWarning, match="read from the start") as rec:
        r = read_rosbag(cut)
    assert [w.message.kind for w in rec] == ["damaged"]
    text = str(rec[0].message)
    if kind == "ros1":
        assert "of its data are lost" in text
    else:
        lost = 600 - len(r)
        assert f"metadata.yaml lists 600 messages on '/imu': {lost} " in text
    assert 200 < len(r) < 600
    np.testing.assert_array_equal(r.acc, truth.acc[: len(r)])
    np.testing.assert_array_equal(r.time, truth.stamp[: len(r)] / 1e9)
    assert info_rosbag(cut)["damage"].startswith("rosbags cannot open it")


def test_damage_inside_an_indexed_ros1_bag(tmp_path):
    truth = Truth(600, rng=7)
    path = write_bag(tmp_path / "d.bag", "ros1", {"/imu": truth}, chunk_threshold=30_000)
    data = bytearray(path.read_bytes())
    third = data.find(b"op=\x05", data.find(b"op=\x05", data.find(b"op=\x05") + 1) + 1)
    data[third - 4 : third] = b"\xff" * 4  # the third chunk's header damaged; index intact
    path.write_bytes(bytes(data))
    assert scan_rosbag(path).n_samples == 600  # the index still lists every message
    with pytest.warns(AccelcalWarning, match=r"of the 600 messages on '/imu' were read; the "
                                             r"last \d+ \(\d+%\) could not be") as rec:
        r = read_rosbag(path)
    assert [w.message.kind for w in rec] == ["damaged"]
    assert 100 < len(r) < 600
    at = np.searchsorted(truth.stamp / 1e9, r.time - 1e-6)  # the samples 5 ms apart
    np.testing.assert_array_equal(r.acc, truth.acc[at])  # what is read is what was written


def test_a_simulated_session_through_a_bag_calibrates_as_the_recording(tmp_path):
    import accelcal
    from accelcal import simulate

    sim = simulate.lab_session(simulate.random_sensor("m/s^2", rng=3), n_poses=12, rng=3)
    rec = sim.recording
    gyro = np.random.default_rng(3).normal(0, 0.01, (len(rec), 3))
    path = write_bag(tmp_path / "session", "mcap", {"/imu": Truth.of(rec.time, rec.acc, gyro)})
    back = read_rosbag(path)
    np.testing.assert_array_equal(back.acc, rec.acc)
    np.testing.assert_array_equal(back.gyro, gyro)
    assert back.fs == pytest.approx(rec.fs, rel=1e-6)
    want, got = accelcal.calibrate(rec), accelcal.calibrate(back)
    np.testing.assert_allclose(got.calibration.matrix, want.calibration.matrix, atol=1e-12)
    np.testing.assert_allclose(got.calibration.offset, want.calibration.offset, atol=1e-12)
    assert len(got.still) == len(want.still)


def test_nothing_readable(tmp_path):
    path = write_bag(tmp_path / "x.bag", "ros1", {"/imu": Truth(100)})
    head = tmp_path / "head.bag"
    head.write_bytes(path.read_bytes()[:200])
    with pytest.raises(InputError, match="nothing is readable"):
        read_rosbag(head)
    junk = tmp_path / "junk.bag"
    junk.write_bytes(b"not a bag at all\n" * 10)
    with pytest.raises(InputError, match="cannot read the bag"):
        read_rosbag(junk)
    (tmp_path / "folder").mkdir()
    with pytest.raises(InputError, match=r"is a folder without metadata\.yaml"):
        read_rosbag(tmp_path / "folder")
    with pytest.raises(InputError, match="no such file or folder"):
        read_rosbag(tmp_path / "missing.bag")


def test_info_lists_topics_types_counts_and_rates(tmp_path):
    a = Truth(120, rng=6)
    path = write_bag(tmp_path / "i.bag", "ros1", {"/imu": a}, mag=True)
    info = info_rosbag(path)
    assert info["format"] == "ROS 1 bag" and info["damage"] is None
    rows = {t["name"]: t for t in info["topics"]}
    assert rows["/imu"]["type"] == IMU and rows["/imu"]["messages"] == 120
    assert rows["/imu"]["rate_hz"] == pytest.approx(200.0, rel=1e-2)
    assert rows["/mag"]["messages"] == 1 and rows["/mag"]["units"] == "T"
    assert info["default"] == {"topic": "/imu", "why": "the only Imu topic"}
    assert info["start"] == pytest.approx(T0 / 1e9)
    assert info["span_s"] == pytest.approx((a.log[-1] - T0) / 1e9)


def test_missing_rosbags_says_how_to_install(tmp_path, monkeypatch):
    path = write_bag(tmp_path / "m.bag", "ros1", {"/imu": Truth(10)})
    monkeypatch.setitem(sys.modules, "rosbags.highlevel", None)
    with pytest.raises(InputError, match=r"^reading ROS bags needs rosbags: pip install "
                                         r"'accelcal\[robotics\]'$"):
        read_rosbag(path)


def test_no_warnings_on_a_sound_bag(tmp_path):
    path = write_bag(tmp_path / "ok", "mcap", {"/imu": Truth(30)})
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        read_rosbag(path)


# -- damaged bags never crash the reader ---------------------------------------------------
MUTATIONS = ("flip", "zero", "0xff", "truncate", "append")


@functools.cache
def corpus() -> dict[str, bytes]:
    """Storage bytes of small bags: ROS 1 (plain, lz4, bz2), MCAP, sqlite3 (built once; not
    a fixture, so that hypothesis does not print them with a failing example)."""
    folder = Path(tempfile.mkdtemp())
    truth = Truth(150, rng=9)
    out = {}
    for name, comp in (("plain", None), ("lz4", Writer1.CompressionFormat.LZ4),
                       ("bz2", Writer1.CompressionFormat.BZ2)):
        path = write_bag(folder / f"{name}.bag", "ros1", {"/imu": truth}, mag=True,
                         compression=comp, chunk_threshold=8000)
        out[f"{name}.bag"] = path.read_bytes()
    for kind in ("mcap", "sqlite3"):
        path = write_bag(folder / kind, kind, {"/imu": truth})
        storage = next(f for f in path.iterdir() if f.suffix in (".mcap", ".db3"))
        out[kind] = storage.read_bytes()
        out[kind + ".yaml"] = (path / "metadata.yaml").read_bytes()
    shutil.rmtree(folder)
    return out


def mutate(data: bytes, kind: str, where: float, length: int) -> bytes:
    at = int(where * (len(data) - 1))
    if kind == "truncate":
        return data[:at]
    if kind == "append":
        return data + data[at : at + length * 50]
    fill = {"zero": b"\0", "0xff": b"\xff"}.get(kind)
    block = bytes(b ^ 0x5A for b in data[at : at + length]) if fill is None else fill * length
    return data[:at] + block[: len(data) - at] + data[at + length :]


@settings(max_examples=25, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(name=st.sampled_from(["plain.bag", "lz4.bag", "bz2.bag", "mcap", "sqlite3"]),
       kind=st.sampled_from(MUTATIONS), where=st.floats(0, 1), length=st.integers(1, 64))
def test_damaged_bags_read_or_refuse(tmp_path_factory, name, kind, where, length):
    folder = tmp_path_factory.mktemp("mutant")
    data = mutate(corpus()[name], kind, where, length)
    if name.endswith(".bag"):
        path = folder / name
        path.write_bytes(data)
    else:
        path = folder / "bag"
        path.mkdir()
        (path / f"bag.{'mcap' if name == 'mcap' else 'db3'}").write_bytes(data)
        (path / "metadata.yaml").write_bytes(corpus()[name + ".yaml"].replace(
            f"{name}.{'mcap' if name == 'mcap' else 'db3'}".encode(),
            f"bag.{'mcap' if name == 'mcap' else 'db3'}".encode()))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", AccelcalWarning)
        try:
            r = read_rosbag(path)
        except InputError as exc:
            assert "\n" not in str(exc)
            return
        info_rosbag(path)
    assert r.acc.shape == (len(r), 3) and len(r) > 0
    assert np.isfinite(r.fs) and r.fs > 0
