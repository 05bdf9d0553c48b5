"""`accelcal live` and its engine: a growing stream calibrated as `calibrate` calibrates it."""

from __future__ import annotations

import io
import json
import sys
import warnings

import numpy as np
import pytest

import accelcal
from accelcal import simulate as sim
from accelcal._errors import InputError
from accelcal.cli import run
from accelcal.guide import Target
from accelcal.live import LiveSession


def _lab(seed=3, poses=16):
    rng = np.random.default_rng(seed)
    return sim.lab_session(sim.random_sensor("g", rng=rng), n_poses=poses, fs=100, rng=rng)


def test_the_session_fits_as_periods_end_and_finishes_as_calibrate():
    rec = _lab().recording
    live = LiveSession(rec.fs, rec.units, target=Target(offset_mg=1e-6))
    counts = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for chunk in rec.chunks(41):
            up = live.add(chunk)
            if up is not None and up.new_periods:
                counts.append(len(up.periods))
                assert up.done is False  # an unreachable target is never met
        final = live.finish()
        ref = accelcal.calibrate(rec)
    assert counts == sorted(counts) and counts[-1] >= 14
    np.testing.assert_array_equal(final.calibration.matrix, ref.calibration.matrix)
    np.testing.assert_array_equal(final.calibration.offset, ref.calibration.offset)


def test_a_met_target_ends_the_session_early():
    rec = _lab(seed=8, poses=30).recording
    live = LiveSession(rec.fs, rec.units, target=Target(offset_mg=2.0, gain_ppm=2000,
                                                       angle_deg=0.2))
    done_at = None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for chunk in rec.chunks(100):
            up = live.add(chunk)
            if up is not None and up.done:
                done_at = len(live)
                break
    assert done_at is not None and done_at < len(rec)
    assert up.plan.met and up.result is not None


def test_cli_live_on_a_stream_writes_what_calibrate_writes(tmp_path, monkeypatch, capsys):
    lab = tmp_path / "lab.csv"
    assert run(["simulate", "lab", "--poses", "14", "--seed", "5", "-o", str(lab)]) == 0
    capsys.readouterr()
    assert run(["simulate", "lab", "--poses", "14", "--seed", "5", "--stream",
                "--speed", "0"]) == 0
    stream = capsys.readouterr().out
    monkeypatch.setattr(sys, "stdin", io.StringIO(stream))
    out = tmp_path / "live.json"
    assert run(["live", "-", "-o", str(out), "--until-end", "--quiet"]) == 0
    ref = tmp_path / "ref.json"
    assert run(["calibrate", str(lab), "-o", str(ref)]) == 0
    a, b = json.loads(out.read_text()), json.loads(ref.read_text())
    np.testing.assert_allclose(a["matrix"], b["matrix"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(a["offset"], b["offset"], rtol=0, atol=1e-9)


def test_cli_live_shows_the_next_pose_and_stops_at_the_target(tmp_path, monkeypatch, capsys):
    assert run(["simulate", "lab", "--poses", "40", "--seed", "6", "--stream",
                "--speed", "0"]) == 0
    stream = capsys.readouterr().out
    monkeypatch.setattr(sys, "stdin", io.StringIO(stream))
    out = tmp_path / "cal.json"
    assert run(["live", "-", "-o", str(out), "--target", "1mg,1000ppm,0.1deg"]) == 0
    err = capsys.readouterr().err
    assert "next pose:" in err and "(target met)" in err and "|" in err
    n_used = json.loads(out.read_text())["fit"]["n_periods"]
    assert n_used < 40  # stopped before the stream's end


@pytest.mark.parametrize("text, message", [
    ("1,2\n3,4\n", "a line of 2 fields"),
    ("a,b,c\n1,2,3\n", "names no x, y and z columns"),
    ("0.1,0,0,1\n0.2,0,x,1\n", "not numbers in the layout"),
])
def test_cli_live_refuses_a_bad_stream(text, message, monkeypatch, capsys):
    monkeypatch.setattr(sys, "stdin", io.StringIO(text * 60))
    assert run(["live", "-", "--fs", "100"]) == 2
    assert message in capsys.readouterr().err


def test_cli_live_needs_a_rate(monkeypatch, capsys):
    monkeypatch.setattr(sys, "stdin", io.StringIO("0,0,1\n" * 100))
    assert run(["live", "-"]) == 2
    assert "give --fs" in capsys.readouterr().err


def test_a_session_refuses_a_bad_rate():
    with pytest.raises(InputError, match="`fs` must be a positive number"):
        LiveSession(0.0)


def test_simulate_needs_one_destination(capsys):
    assert run(["simulate", "lab"]) == 2
    assert "give -o FILE" in capsys.readouterr().err


def test_cli_live_reads_udp_datagrams(tmp_path, capsys):
    import socket
    import threading
    import time

    assert run(["simulate", "lab", "--poses", "40", "--seed", "9", "--stream",
                "--speed", "0"]) == 0
    lines = capsys.readouterr().out.splitlines(keepends=True)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    out = tmp_path / "cal.json"
    codes = []
    t = threading.Thread(target=lambda: codes.append(run(
        ["live", f"udp://127.0.0.1:{port}", "-o", str(out), "--quiet",
         "--target", "1mg,1000ppm,0.1deg"])))
    t.start()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        for i in range(0, len(lines), 50):
            if not t.is_alive():
                break
            s.sendto("".join(lines[i:i + 50]).encode(), ("127.0.0.1", port))
            time.sleep(0.002)
    t.join(timeout=60)
    assert codes == [0] and json.loads(out.read_text())["fit"]["n_periods"] >= 9


# ---------------------------------------------------------------------------------------
# the magnetometer's coverage, live
# ---------------------------------------------------------------------------------------
_EASY = Target(offset_mg=5.0, gain_ppm=5000.0, angle_deg=0.5)


def _mag_run(mag_target):
    from accelcal.mag import imu_mag_session

    rec = imu_mag_session(n_poses=12, rng=4).recording
    live = LiveSession(rec.fs, rec.units, target=_EASY, mag_target=mag_target,
                       mag_field="48uT", mag_units="uT")
    ups = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for chunk in rec.chunks(200):
            up = live.add(chunk)
            if up is not None and up.new_periods:
                ups.append(up)
                if up.done:
                    break
    return rec, live, ups


def test_the_magnetometers_coverage_grows_and_is_part_of_the_target():
    rec, live, ups = _mag_run(100)  # a target this session cannot reach
    sections = [u.mag_plan.coverage.sections for u in ups]
    assert sections[-1] >= sections[0] + 30, sections
    assert any(u.plan.met for u in ups)  # the accelerometer's target alone is met ...
    assert not any(u.done for u in ups)  # ... but not the magnetometer's
    assert all(u.mag_plan.next for u in ups)  # and it says which orientation to add
    rec, live, ups = _mag_run(40)
    assert ups[-1].done and ups[-1].mag_plan.met and ups[-1].plan.met
    assert len(live) < len(rec)  # stopped before the stream's end
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # few still periods so far: the fit says so
        final = live.finish()
    assert final.magnetometer.calibration.frame == "accelerometer"
    assert final.magnetometer.calibration.field == 48.0


def test_cli_live_shows_the_magnetometers_coverage(tmp_path, monkeypatch, capsys):
    session = tmp_path / "s.csv"
    assert run(["simulate", "imu", "--mag", "-o", str(session), "--seed", "3"]) == 0
    capsys.readouterr()
    monkeypatch.setattr(sys, "stdin", io.StringIO(session.read_text()))
    out = tmp_path / "cal.json"
    assert run(["live", "-", "-o", str(out), "--field", "48uT", "--target",
                "5mg,5000ppm,0.5deg", "--mag-target", "60"]) == 0
    captured = capsys.readouterr()
    assert "of 100 sections of the sphere (target 60)" in captured.err
    assert "next orientation:" in captured.err and "(target met)" in captured.err
    assert "magnetometer (in the accelerometer's axes)" in captured.out
    doc = json.loads(out.read_text())
    assert doc["magnetometer"]["field"] == 48.0
    assert doc["magnetometer"]["coverage"]["sections"] >= 60
    assert run(["live", "-", "--mag-target", "0"]) == 2
