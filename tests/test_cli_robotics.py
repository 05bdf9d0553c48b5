"""Robot logs through the command line: a ROS bag's IMU calibrated (both sensors), the topic
chosen, the log's noise with the gyroscope's readings."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("rosbags")

from accelcal.cli import run
from accelcal.gyro import imu_session
from test_io_rosbag import Truth, write_bag


def _session_bag(tmp_path, topics=("/imu",)):
    sim = imu_session(n_poses=16, raw_units="rad/s", rng=21)
    rec = sim.recording
    t = np.asarray(rec.time, float) - rec.time[0]
    scale = {"counts": 9.80665 / 4096, "g": 9.80665}.get(rec.units, 1.0)  # to nominal m/s^2
    truth = Truth.of(t, np.asarray(rec.acc, float) * scale, np.asarray(sim.gyro, float))
    return write_bag(tmp_path / "session.bag", "ros1", dict.fromkeys(topics, truth)), sim


def test_a_bag_session_calibrates_both_sensors(tmp_path, capsys):
    bag, _ = _session_bag(tmp_path)
    out = tmp_path / "cal.json"
    assert run(["calibrate", str(bag), "-o", str(out)]) == 0
    d = json.loads(out.read_text())
    assert d["raw_units"] == "m/s^2" and "gyroscope" in d
    assert d["gyroscope"]["diagnostics"]["rms_deg"] < 0.5


def test_several_imu_topics_need_one_chosen(tmp_path, capsys):
    bag, _ = _session_bag(tmp_path, topics=("/imu", "/imu_b"))
    assert run(["calibrate", str(bag), "--no-gyro"]) == 2
    err = capsys.readouterr().err
    assert "/imu" in err and "/imu_b" in err and "--topic" in err
    assert run(["calibrate", str(bag), "--no-gyro", "--topic", "/imu_b", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["fit"]["n_periods"] >= 9


def test_topic_is_refused_for_a_table(tmp_path, capsys):
    csv = tmp_path / "lab.csv"
    assert run(["simulate", "lab", "-o", str(csv), "--seed", "1"]) == 0
    assert run(["calibrate", str(csv), "--topic", "/imu"]) == 2
    assert "--topic NAME applies to ROS bags and ULog logs" in capsys.readouterr().err


def test_noise_of_a_resting_bag_reads_the_gyroscope(tmp_path, capsys):
    rng = np.random.default_rng(5)
    n, fs = 60_000, 200.0
    acc = np.array([0, 0, 9.80665]) + rng.normal(0, 0.02, (n, 3))
    gyro = rng.normal(0, 0.002, (n, 3))  # white: N = sigma / sqrt(fs)
    truth = Truth.of(np.arange(n) / fs, acc, gyro)
    bag = write_bag(tmp_path / "rest.bag", "ros1", {"/imu": truth})
    assert run(["noise", str(bag), "--json"]) == 0
    g = json.loads(capsys.readouterr().out)["gyroscope"]
    assert g["units"] == "rad/s"
    want = 0.002 / np.sqrt(fs)
    for ax in g["axes"].values():
        assert ax["noise_density"] == pytest.approx(want, rel=0.05)
        assert ax["angle_random_walk_deg_per_sqrt_h"] == pytest.approx(
            np.degrees(want) * 60, rel=0.05)


def test_noise_of_a_bag_writes_its_topic_into_kalibrs_file(tmp_path, capsys):
    """kalibr's imu.yaml of a bag: the bag's Imu topic, its rate, both sensors; kalibr
    (its ImuParameters checks) loads it."""
    from helpers import kalibr_load

    rng = np.random.default_rng(6)
    n, fs = 12_000, 200.0
    acc = np.array([0, 0, 9.80665]) + rng.normal(0, 0.02, (n, 3))
    truth = Truth.of(np.arange(n) / fs, acc, rng.normal(0, 0.002, (n, 3)))
    bag = write_bag(tmp_path / "rest.bag", "ros1", {"/vi_sensor/imu": truth})
    out = tmp_path / "imu.yaml"
    assert run(["noise", str(bag), "--kalibr", str(out)]) == 0
    err = capsys.readouterr().err
    d = kalibr_load(out.read_text())
    assert d["rostopic"] == "/vi_sensor/imu" and "rostopic is /imu0" not in err
    from accelcal import read

    assert d["update_rate"] == pytest.approx(read(bag).fs, rel=1e-8)  # the rate read
    assert d["update_rate"] == pytest.approx(fs, rel=1e-4)
    assert d["gyroscope_noise_density"] == pytest.approx(0.002 / np.sqrt(fs), rel=0.1)


def test_a_ros2_bag_folder_calibrates_with_its_digest(tmp_path, capsys):
    sim = imu_session(n_poses=14, raw_units="rad/s", rng=22)
    rec = sim.recording
    t = np.asarray(rec.time, float) - rec.time[0]
    scale = {"counts": 9.80665 / 4096, "g": 9.80665}.get(rec.units, 1.0)
    truth = Truth.of(t, np.asarray(rec.acc, float) * scale, np.asarray(sim.gyro, float))
    bag = write_bag(tmp_path / "session_mcap", "mcap", {"/imu": truth})
    out = tmp_path / "cal.json"
    assert run(["calibrate", str(bag), "--topic", "/imu", "-o", str(out)]) == 0
    d = json.loads(out.read_text())
    assert len(d["provenance"]["sha256"]) == 64 and "gyroscope" in d
    assert d["gyroscope"]["raw_units"] == "rad/s"  # a ROS Imu message's rates are rad/s
    assert run(["report", str(bag), "--topic", "/imu", "-o", str(tmp_path / "r.html")]) == 0


def test_info_takes_the_read_flags_and_shows_flags(tmp_path, capsys):
    bag, _ = _session_bag(tmp_path, topics=("/imu", "/imu_b"))
    assert run(["info", str(bag), "--topic", "/imu"]) == 0
    out = capsys.readouterr().out
    assert "/imu_b" in out and "topic=" not in out
