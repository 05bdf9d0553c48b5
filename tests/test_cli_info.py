"""`accelcal info` (accelcal.cli.info) on a CSV, a device file, a ROS bag and a ULog log:
the text block and the JSON agree with the readers."""

from __future__ import annotations

import argparse
import json
import re

import numpy as np
import pytest

from accelcal._errors import InputError
from accelcal.cli import info as cli_info
from accelcal.io.fileinfo import file_info, input_kind


def info_cli(argv: list[str], capsys) -> str:
    """Run `accelcal info ...` through its own parser (as `accelcal.cli.run` does)."""
    parser = argparse.ArgumentParser(prog="accelcal")
    cli_info.register(parser.add_subparsers())
    args = parser.parse_args(["info", *argv])
    assert args.func(args) == 0
    return capsys.readouterr().out


def aligned(text: str) -> bool:
    """Every line's value starts in the same column."""
    lines = text.rstrip("\n").splitlines()
    first = lines[0]
    col = len(first) - len(first.split("  ")[-1].lstrip())
    return all(len(ln) > col and ln[col] != " " and ln[col - 1] == " " for ln in lines)


@pytest.fixture
def csv(tmp_path):
    path = tmp_path / "s.csv"
    t = np.arange(500) / 100.0
    data = np.column_stack([t, np.ones((500, 3)), np.full(500, 25.0)])
    np.savetxt(path, data, delimiter=",", header="time,x,y,z,temperature", comments="")
    return path


def test_csv_text_and_json(csv, capsys):
    out = info_cli([str(csv)], capsys)
    assert aligned(out)
    assert "samples   500\n" in out and "rate      100 Hz\n" in out
    assert "channels  acc, time, temperature\n" in out
    d = json.loads(info_cli([str(csv), "--json"], capsys))
    assert d["input"] == "table" and d["format"] == "csv" and d["samples"] == 500
    assert d["rate_hz"] == pytest.approx(100.0) and d["span_s"] == pytest.approx(4.99)
    assert d["columns"]["temperature"] == "temperature" and d["units"] == "unknown"


def test_table_without_time_takes_fs(tmp_path, capsys):
    path = tmp_path / "n.csv"
    np.savetxt(path, np.ones((40, 3)), delimiter=",", header="x,y,z", comments="")
    d = json.loads(info_cli([str(path), "--fs", "20", "--raw-units", "g", "--json"], capsys))
    assert d["samples"] == 40 and d["rate_hz"] == 20 and d["units"] == "g"
    assert d["channels"] == ["acc"] and d["span_s"] == pytest.approx(39 / 20)


def test_device_file(realdata, capsys):
    path = realdata / "GGIRread" / "ax3_testfile.cwa"
    if not path.exists():
        pytest.skip("the AX3 test file is absent")
    d = json.loads(info_cli([str(path), "--json"], capsys))
    assert d["input"] == "device" and d["samples"] == 17400 and d["rate_hz"] == 100
    assert d["units"] == "g" and "temperature" in d["channels"]
    assert "serial" in info_cli([str(path)], capsys)


def test_ros_bag(tmp_path, capsys):
    pytest.importorskip("rosbags")
    from test_io_rosbag import Truth, write_bag

    path = write_bag(tmp_path / "b", "mcap", {"/imu": Truth(90)}, mag=True)
    out = info_cli([str(path)], capsys)
    assert aligned(out)
    assert "ROS 2 bag (mcap)" in out and "reads   /imu (the only Imu topic)" in out
    assert "(the bag: log times of all its topics)\n" in out
    assert "/mag  sensor_msgs/msg/MagneticField  1 msgs" in out
    d = json.loads(info_cli([str(path), "--json"], capsys))
    assert d["input"] == "ros bag" and d["default"]["topic"] == "/imu"
    imu = next(t for t in d["topics"] if t["name"] == "/imu")
    assert imu["messages"] == 90 and imu["rate_hz"] == pytest.approx(200, rel=1e-2)
    with pytest.raises(InputError, match=r"fs=\.\.\. applies to tables and device files"):
        file_info(path, fs=100.0)


def test_ulog(realdata, capsys):
    pytest.importorskip("pyulog")
    path = realdata / "pyulog" / "sample_log_small.ulg"
    if not path.exists():
        pytest.skip("../shared/realdata/pyulog is absent")
    out = info_cli([str(path)], capsys)
    assert aligned(out)
    assert re.search(r"messages  sensor_accel +instance 0  6 samples", out)
    # the magnetometer calibrate reads when sensor_mag is too sparse
    assert re.search(r"vehicle_magnetometer +instance 0  319 samples +50 Hz +gauss +calibrated",
                     out)
    assert "reads     sensor_combined instance 0 (sensor_accel is logged at 1 Hz" in out
    d = json.loads(info_cli([str(path), "--json"], capsys))
    assert d["input"] == "ulog" and len(d["messages"]) == 10
    assert input_kind(path) == "ulog"


def test_ulog_span_says_what_it_is_of(realdata, capsys):
    """The span of the samples read (on their own clock, s since boot, as `still` prints
    it) and the whole log's: this log lasts 19:34, its sensor_combined 6.5 s."""
    pytest.importorskip("pyulog")
    import warnings

    from accelcal import AccelcalWarning, read

    path = realdata / "pyulog" / "sample_log_small.ulg"
    if not path.exists():
        pytest.skip("../shared/realdata/pyulog is absent")
    out = info_cli([str(path)], capsys)
    assert aligned(out)
    assert "span      6.496 s from t = 20.327 s (sensor_combined instance 0, the samples read)\n" \
        in out
    assert "log       1174.1 s from t = 20.309 s (the whole log; times in s since boot)\n" in out
    d = json.loads(info_cli([str(path), "--json"], capsys))
    assert d["log_span_s"] == pytest.approx(1174.058246) and d["log_start"] == 20.309082
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", AccelcalWarning)  # sensor_combined is calibrated
        rec = read(path)
    assert d["start"] == rec.time[0] and d["span_s"] == pytest.approx(rec.time[-1] - rec.time[0])


def test_missing_file(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        file_info(tmp_path / "nothing.csv")


def test_through_the_command_line(csv, capsys, monkeypatch):
    from accelcal.cli import _main, run

    if "info" not in _main._COMMANDS:  # until it is in the command list
        monkeypatch.setattr(_main, "_COMMANDS", (*_main._COMMANDS, "info"))
    assert run(["info", str(csv), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["samples"] == 500
    assert run(["info", str(csv.with_name("missing.csv"))]) == 2
    assert "accelcal: error: " in capsys.readouterr().err
