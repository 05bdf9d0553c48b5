"""A sensor turned by hand with short pauses calibrates with the defaults (issue 23, item 4).

Magneto's and MotionCal's users turn the sensor by hand and pause for half a second to a
second between turns: no 1-s window of such a session lasts the default 2 s. `calibrate`
then looks again in 0.25-s windows of 0.5 s or more and says so; a session whose default
periods calibrate (or are refused for their poses) never does.
"""

from __future__ import annotations

from contextlib import nullcontext
from dataclasses import fields

import numpy as np
import pytest

import accelcal
from accelcal import InsufficientDataError, simulate
from accelcal.recording import RecordingStream
from accelcal.still import StillPeriods, find_still
from helpers import cli_call
from sessions import hand_held


def _short_pauses(seed: int, units: str, tremor_mg: float) -> simulate.Simulation:
    """110 poses held by hand for 0.5-1 s, each reached by a 1-2 s turn that starts and
    ends slowly (the rate rises and falls as a cosine)."""
    sensor = simulate.random_sensor(units, rng=seed)
    return simulate.lab_session(sensor, n_poses=110, pose_seconds=(0.5, 1.0),
                                move_seconds=(1.0, 2.0), tremor_mg=tremor_mg, rng=seed)


def _same_periods(a: StillPeriods, b: StillPeriods) -> None:
    for f in fields(StillPeriods):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray):
            assert np.array_equal(x, y, equal_nan=True), f.name
    assert a.threshold == b.threshold and a.units == b.units


def _norm_rms_mg(cal: accelcal.Calibration, periods: StillPeriods) -> float:
    """RMS of | |f| - g | over the periods' means, mg."""
    f = cal.apply(periods.mean)
    return float(np.sqrt(np.mean((np.linalg.norm(f, axis=1) - 1.0) ** 2)) * 1e3)


@pytest.mark.parametrize(("seed", "units", "tremor_mg"),
                         [(0, "g", 1.0), (1, "counts", 2.0), (2, "g", 4.0)])
def test_short_pauses_calibrate_with_the_defaults_and_say_so(seed, units, tremor_mg):
    sim = _short_pauses(seed, units, tremor_mg)
    rec = sim.recording
    assert len(find_still(rec)) == 0  # the default windows find nothing
    with pytest.warns(accelcal.AccelcalWarning, match=r"0\.25-s windows") as seen:
        res = accelcal.calibrate(rec)
    notice = next(w.message for w in seen if getattr(w.message, "kind", "") ==
                  "windows_shortened")
    assert "window=0.25 min_duration=0.5" in notice.fix
    assert res.provenance["windows_shortened"] == {"window": 0.25, "min_duration": 0.5}
    assert "0.25-s windows" in res.message
    assert res.status.value == "ok"
    # the periods are those the shorter windows give, bit for bit
    _same_periods(res.still, find_still(rec, window=0.25, min_duration=0.5))
    assert len(res.still) >= 90
    # held out: poses of 4-8 s of the same sensor, never seen by the fit; the true
    # calibration's error on them is their noise floor
    held = find_still(simulate.lab_session(sim.sensor, n_poses=24, rng=100 + seed).recording)
    floor = _norm_rms_mg(sim.truth, held)
    assert _norm_rms_mg(res.calibration, held) < 1.6 * floor
    assert res.diagnostics.held_out_mg < 1.0


def test_the_command_calibrates_short_pauses_and_prints_the_decision(capsys, tmp_path):
    import json

    from accelcal.io import write_table

    path = tmp_path / "turns.csv"
    write_table(path, _short_pauses(3, "g", 2.0).recording)
    code, out, err = cli_call(capsys, "calibrate", path, "-o", tmp_path / "cal.json")
    assert code == 0
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("accelcal: warning: the still periods in "
                                                   "1-s windows (2 s or more) could not")
    assert "0.25-s windows (0.5 s or more" in lines[0]
    assert out.startswith("model triangular (lm, loss huber): ok")
    saved = json.loads((tmp_path / "cal.json").read_text())
    assert saved["provenance"]["windows_shortened"] == {"window": 0.25, "min_duration": 0.5}


def _counting(rec: accelcal.Recording) -> tuple[RecordingStream, list[int]]:
    passes: list[int] = []

    def chunks():
        passes.append(1)
        return rec.chunks(4096)

    return RecordingStream(chunks, rec.fs, rec.units, rec.metadata, len(rec)), passes


@pytest.mark.parametrize("name", ["lab", "hand-held", "counts"])
def test_sessions_the_defaults_calibrate_keep_their_periods_and_one_pass(name):
    rec = {"lab": lambda: simulate.lab_session(rng=1).recording,
           "hand-held": lambda: hand_held("g"),
           "counts": lambda: simulate.lab_session(simulate.random_sensor("counts", rng=1),
                                                  n_poses=12, rng=3).recording}[name]()
    stream, passes = _counting(rec)
    with pytest.warns(accelcal.AccelcalWarning) if name == "hand-held" else nullcontext():
        res = accelcal.calibrate(stream)
    assert len(passes) == 1
    assert "windows_shortened" not in res.provenance
    found = find_still(rec, threshold=res.provenance.get("threshold_raised"))
    _same_periods(res.still, found)


def test_a_refusal_for_the_poses_is_not_retried_in_shorter_windows():
    rec = simulate.tumble(rng=3).recording  # six faces, mostly still: triangular refused
    stream, passes = _counting(rec)
    with pytest.raises(InsufficientDataError) as err:
        accelcal.calibrate(stream)
    assert len(passes) == 1
    _same_periods(err.value.still, find_still(rec))


def test_nothing_still_in_shorter_windows_either_keeps_the_first_refusal():
    moving = np.array([0.0, 0.0, 1.0]) + np.random.default_rng(7).normal(0, 0.3, (3000, 3))
    with pytest.raises(InsufficientDataError, match=r"^no still periods found: no 1-s"):
        accelcal.calibrate(moving, fs=100.0, raw_units="g")


def test_windows_the_user_chose_are_kept():
    rec = _short_pauses(4, "g", 2.0).recording
    with pytest.raises(InsufficientDataError, match="no 1-s window"):
        accelcal.calibrate(rec, min_duration=3.0)
    with pytest.raises(InsufficientDataError, match=r"no 0\.6-s window"):
        accelcal.calibrate(rec, window=0.6, min_duration=2.0)



def test_at_a_low_rate_the_shorter_windows_hold_eight_samples():
    """At 25 Hz a 0.25-s window holds 6 samples, too few: 0.32-s windows are taken."""
    sim = simulate.lab_session(simulate.random_sensor("g", rng=5), n_poses=110, fs=25.0,
                               pose_seconds=(0.5, 1.0), move_seconds=(1.0, 2.0),
                               tremor_mg=2.0, rng=5)
    with pytest.warns(accelcal.AccelcalWarning, match=r"0\.32-s windows") as seen:
        res = accelcal.calibrate(sim.recording)
    assert res.provenance["windows_shortened"] == {"window": 0.32, "min_duration": 0.5}
    assert any("window=0.32 min_duration=0.5" in getattr(w.message, "fix", "") for w in seen)
    _same_periods(res.still, find_still(sim.recording, window=0.32, min_duration=0.5))
    assert res.status.value == "ok" and res.diagnostics.held_out_mg < 1.5


def test_a_flat_recording_is_refused_as_before():
    flat = np.tile([0.0, 0.0, 1.0], (9000, 1))
    with pytest.raises(InsufficientDataError, match=r"^no still periods found"):
        accelcal.calibrate(flat, fs=25.0, raw_units="g")
