"""Regression tests for inputs that once gave wrong answers instead of clear refusals."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

import accelcal
from accelcal import InputError, InsufficientDataError, simulate
from accelcal.cli import run
from accelcal.fit import fit
from accelcal.io.writers import write_table
from accelcal.still import find_still, still_from_points


@pytest.mark.parametrize("row", [0, 5000])
def test_one_nan_sample_costs_only_its_block(row):
    rec = simulate.lab_session(n_poses=24, rng=3).recording
    clean = find_still(rec)
    acc = rec.acc.copy()
    acc[row] = np.nan
    dirty = find_still(replace(rec, acc=acc))
    assert len(dirty) >= len(clean) - 1
    assert np.all(np.isfinite(dirty.mean))


def test_swapped_pose_labels_are_refused():
    sim = simulate.tumble(tilt_deg=0.1, repeats=2, rng=4)
    pose = sim.recording.pose.copy()
    swap = {0: 1, 1: 0}
    pose = np.array([swap.get(int(p), int(p)) for p in pose], dtype=np.int8)
    with pytest.raises(InsufficientDataError, match="away from their label"):
        fit(find_still(replace(sim.recording, pose=pose)), model="full")


def test_one_repeated_label_is_refused():
    means = simulate.random_directions(12, 1)
    with pytest.raises(InsufficientDataError, match="label"):
        fit(still_from_points(means, units="g", pose=np.zeros(12, np.int8)), model="full")


def test_period_temperature_ignores_missing_values():
    sim = simulate.lab_session(n_poses=8, rng=5)
    t = np.linspace(15.0, 35.0, len(sim.recording))
    holes = t.copy()
    holes[::50] = np.nan
    a = find_still(replace(sim.recording, temperature=t))
    b = find_still(replace(sim.recording, temperature=holes))
    assert np.allclose(a.temperature, b.temperature, atol=0.01)


def test_apply_refuses_missing_temperatures():
    cal = accelcal.Calibration(np.eye(3), np.zeros(3),
                               temperature=accelcal.TemperatureTerms(25.0, np.zeros(3)))
    with pytest.raises(InputError, match="first at sample 1"):
        cal.apply(np.zeros((3, 3)), np.array([20.0, np.nan, 21.0]))


def test_temperature_fit_without_temperatures_says_so():
    p = find_still(simulate.lab_session(rng=1).recording)
    with pytest.raises(InsufficientDataError, match="no still period has a temperature"):
        fit(p, temperature=True)


@pytest.mark.parametrize("window", [float("nan"), float("inf"), 0.0])
def test_bad_window(window):
    with pytest.raises(InputError, match="`window`"):
        find_still(simulate.lab_session(n_poses=4, rng=0).recording, window=window)


def test_low_rate_needs_a_longer_window():
    rec = simulate.lab_session(n_poses=12, fs=2.0, pose_seconds=(30, 40), rng=2).recording
    with pytest.raises(InputError, match=r"window=\.\.\."):
        find_still(rec)
    assert len(find_still(rec, window=8.0, min_duration=8.0)) >= 10


def _csv(tmp_path, rec, name="x.csv"):
    path = tmp_path / name
    write_table(path, rec, names=tuple(f"{a} ({rec.units})" for a in "xyz"))
    return path


def test_cli_apply_refuses_other_raw_units(tmp_path, capsys):
    g = simulate.lab_session(simulate.random_sensor("g", rng=1), n_poses=16, rng=1).recording
    c = simulate.lab_session(simulate.random_sensor("counts", rng=1), n_poses=16, rng=1).recording
    xg, xc = _csv(tmp_path, g, "g.csv"), _csv(tmp_path, c, "c.csv")
    assert run(["calibrate", str(xg), "-o", str(tmp_path / "cal.json")]) == 0
    capsys.readouterr()
    assert run(["apply", str(tmp_path / "cal.json"), str(xc), "-o", str(tmp_path / "o.csv")]) == 2
    assert "fitted to g" in capsys.readouterr().err
    assert not (tmp_path / "o.csv").exists()


def test_cli_ggir_refuses_options_it_would_ignore(tmp_path, capsys):
    x = _csv(tmp_path, simulate.lab_session(n_poses=8, rng=1).recording)
    assert run(["calibrate", str(x), "--ggir", "--model", "full"]) == 2
    assert "drop --model" in capsys.readouterr().err
    assert run(["calibrate", str(x), "--ggir", "--temperature"]) == 2
    assert "drop --temperature" in capsys.readouterr().err
    # what the method does anyway may be said: no temperature terms
    long = _csv(tmp_path, simulate.lab_session(n_poses=16, pose_seconds=(15.0, 20.0),
                                               rng=1).recording, "long.csv")
    assert run(["calibrate", str(long), "--ggir", "--no-temperature"]) == 0


def test_cli_full_model_with_temperature_prints_its_summary(tmp_path, capsys):
    sensor = simulate.random_sensor("g", rng=2, temperature=True)
    sim = simulate.tumble(sensor, tilt_deg=0.0, repeats=3, rng=2)
    rec = replace(sim.recording, temperature=np.linspace(10.0, 40.0, len(sim.recording)))
    x = _csv(tmp_path, rec)
    code = run(["calibrate", str(x), "--model", "full", "--temperature", "-o",
                str(tmp_path / "c.json")])
    assert code == 0, capsys.readouterr().err
    assert "temperature terms" in capsys.readouterr().out


def test_input_hash_runs_beside_and_is_cancelled_on_failure(tmp_path, monkeypatch):
    import hashlib

    from accelcal import pipeline

    p = tmp_path / "still.csv"
    sim = simulate.lab_session(n_poses=12, rng=2)
    accelcal.io.write_table(p, sim.recording)
    res = accelcal.calibrate(p)
    assert res.provenance["sha256"] == hashlib.sha256(p.read_bytes()).hexdigest()

    started = []

    class Spy(pipeline._Digest):
        def __init__(self, path):
            super().__init__(path)
            self.cancelled = False
            started.append(self)

        def cancel(self):
            self.cancelled = True
            super().cancel()

    def boom(*args, **kwargs):
        raise accelcal.InputError("detector failed")

    monkeypatch.setattr(pipeline, "_Digest", Spy)
    monkeypatch.setattr(pipeline, "detect", boom)
    with pytest.raises(accelcal.InputError, match="detector failed"):
        accelcal.calibrate(p)
    assert len(started) == 1 and started[0].cancelled
    # a cancelled hash stops reading and says so; the thread's errors reach result()
    import threading

    stop = threading.Event()
    stop.set()
    with pytest.raises(InterruptedError, match="cancelled"):
        pipeline.sha256_of(p, stop=stop)
    with pytest.raises(FileNotFoundError):
        pipeline._Digest(tmp_path / "absent.csv").result()
