"""`accelcal calibrate` of a whole IMU: the gyroscope fitted on top of the accelerometer."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from accelcal.cli import run
from accelcal.gyro import ferraris_session, imu_session
from accelcal.io.writers import write_table
from accelcal.recording import Recording

XSENS = Path(__file__).resolve().parents[2] / "shared" / "realdata" / "imu_tk"


def _pair(tmp_path, sim, gyro_offset_s=0.0):
    """The session as imu_tk keeps it: one file of acc, one of gyro, each with its time."""
    rec = sim.recording
    acc, gyr = tmp_path / "acc.csv", tmp_path / "gyro.csv"
    write_table(acc, rec, names=("ax", "ay", "az"))
    t = np.asarray(rec.time, float) + gyro_offset_s
    write_table(gyr, Recording(acc=sim.gyro, fs=rec.fs, time=t), names=("gx", "gy", "gz"))
    return acc, gyr


def test_both_sensors_are_written_and_the_gyroscope_is_the_truth(tmp_path, capsys):
    sim = imu_session(n_poses=20, rng=11)
    acc, gyr = _pair(tmp_path, sim)
    out = tmp_path / "imu.json"
    assert run(["calibrate", str(acc), "--gyro", str(gyr), "--raw-units", "counts",
                "-o", str(out)]) == 0
    text = capsys.readouterr().out
    assert "gyroscope (moves, model full)" in text and "misalignment" in text
    d = json.loads(out.read_text())
    g = d["gyroscope"]
    assert g["units"] == "rad/s" and np.shape(g["matrix"]) == (3, 3)
    assert d["provenance"]["gyro_input"] == str(gyr)
    from accelcal.gyro import GyroCalibration

    fitted = GyroCalibration.from_dict(g)
    # one frame for the IMU: the fitted accelerometer's (triangular) axes, a rotation R of
    # the true body axes, R = M_fit M_true^-1 up to noise (its nearest rotation)
    u, _, vt = np.linalg.svd(np.asarray(d["matrix"]) @ np.linalg.inv(sim.accel.truth.matrix))
    rot = u @ vt
    probe = sim.gyro[::200]
    want = sim.gyro_truth.apply(probe) @ rot.T
    sd = np.radians(np.asarray(g["uncertainty"]["bias_dps"]).max())
    err = np.abs(fitted.apply(probe) - want)
    scale = np.abs(want).max(axis=1, keepdims=True)
    # within the bias's 1-sigma x 5 plus the gains' and angles' share of the rate
    assert np.all(err < 5 * sd + 5e-3 * scale), (err.max(), sd)


def test_deg_per_second_output(tmp_path, capsys):
    sim = imu_session(n_poses=16, rng=12)
    acc, gyr = _pair(tmp_path, sim)
    out = tmp_path / "imu.json"
    assert run(["calibrate", str(acc), "--gyro", str(gyr), "--gyro-units", "deg/s",
                "-o", str(out), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["gyroscope"]["units"] == "deg/s"


def test_turns_about_one_axis_are_refused_with_the_turns_to_add(tmp_path, capsys):
    sim = imu_session(n_poses=16, turn_axis="z", rng=13)
    acc, gyr = _pair(tmp_path, sim)
    assert run(["calibrate", str(acc), "--gyro", str(gyr)]) == 3
    err = capsys.readouterr().err
    assert "add" in err and err.count("\n") == 1  # the accelerometer refuses first here


def test_files_that_do_not_overlap_in_time_are_refused(tmp_path, capsys):
    sim = imu_session(n_poses=12, rng=14)
    acc, gyr = _pair(tmp_path, sim, gyro_offset_s=1e5)
    assert run(["calibrate", str(acc), "--gyro", str(gyr)]) == 2
    assert "overlap" in capsys.readouterr().err


def test_a_ferraris_session_with_imucals_section_list(tmp_path, capsys):
    sim, sections = ferraris_session(rng=15)
    acc, gyr = _pair(tmp_path, sim)
    sec = tmp_path / "sections.json"
    sec.write_text(json.dumps({k: {"start": int(a), "end": int(b)}
                               for k, (a, b) in sections.items()}))
    out = tmp_path / "cal.json"
    assert run(["calibrate", str(acc), "--gyro", str(gyr), "--protocol", "ferraris",
                "--sections", str(sec), "-o", str(out)]) == 0
    d = json.loads(out.read_text())
    assert d["model"] == "full" and "gyroscope" in d
    assert d["gyroscope"]["diagnostics"]["method"] == "ferraris"


@pytest.mark.parametrize("argv, message", [
    (["--no-gyro", "--gyro", "G"], "--no-gyro calibrates the accelerometer only"),
    (["--sections", "S"], "--sections labels a Ferraris session"),
    (["--protocol", "ferraris"], "needs --sections FILE.json"),
])
def test_contradictory_gyroscope_flags(tmp_path, capsys, argv, message):
    sim = imu_session(n_poses=10, rng=16)
    acc, gyr = _pair(tmp_path, sim)
    argv = [str(gyr) if a == "G" else str(tmp_path / "s.json") if a == "S" else a
            for a in argv]
    (tmp_path / "s.json").write_text("{}")
    assert run(["calibrate", str(acc), *argv]) == 2
    assert message in capsys.readouterr().err


@pytest.mark.skipif(not XSENS.is_dir(), reason="../shared/realdata is absent")
def test_the_xsens_session_calibrates_both_sensors(tmp_path, capsys):
    out = tmp_path / "xsens.json"
    assert run(["calibrate", str(XSENS / "xsens_acc.mat"), "--gyro",
                str(XSENS / "xsens_gyro.mat"), "--units", "m/s^2", "--gravity", "9.81744",
                "-o", str(out)]) == 0
    g = json.loads(out.read_text())["gyroscope"]
    # the residual of the moves: imu_tk's own calibration carries them at about 0.5 deg
    assert g["diagnostics"]["rms_deg"] < 0.6
    assert len(g["diagnostics"]["residual_deg"]) >= 30


def test_simulate_imu_then_calibrate_finds_the_gyro_columns(tmp_path, capsys):
    rec, truth, cal = tmp_path / "imu.csv", tmp_path / "truth.json", tmp_path / "cal.json"
    assert run(["simulate", "imu", "-o", str(rec), "--truth", str(truth), "--seed", "3",
                "--poses", "16"]) == 0
    t = json.loads(truth.read_text())
    assert set(t) >= {"accelerometer", "gyroscope"} and t["gyro_raw_units"] == "deg/s"
    assert run(["calibrate", str(rec), "-o", str(cal)]) == 0  # gyro columns: both sensors
    assert "gyroscope" in json.loads(cal.read_text())
    capsys.readouterr()
    assert run(["calibrate", str(rec), "--no-gyro", "--json"]) == 0
    assert "gyroscope" not in json.loads(capsys.readouterr().out)


def test_apply_calibrates_the_gyro_columns_or_leaves_them_out(tmp_path, capsys):
    import pyarrow.parquet as pq

    from accelcal.gyro import GyroCalibration

    rec, cal, acc_only = tmp_path / "imu.csv", tmp_path / "cal.json", tmp_path / "acc.json"
    assert run(["simulate", "imu", "-o", str(rec), "--seed", "4", "--poses", "14"]) == 0
    assert run(["calibrate", str(rec), "-o", str(cal)]) == 0
    out = tmp_path / "out.parquet"
    assert run(["apply", str(cal), str(rec), "-o", str(out)]) == 0
    t = pq.read_table(out)
    assert t.column_names == ["time", "x", "y", "z", "gx", "gy", "gz"]
    import accelcal

    raw = accelcal.read(rec)
    gcal = GyroCalibration.from_dict(json.loads(cal.read_text())["gyroscope"])
    got = np.column_stack([t[c].to_numpy() for c in ("gx", "gy", "gz")])
    np.testing.assert_allclose(got, gcal.apply(raw.gyro), rtol=0, atol=1e-12)
    capsys.readouterr()
    assert run(["calibrate", str(rec), "--no-gyro", "-o", str(acc_only)]) == 0
    assert run(["apply", str(acc_only), str(rec), "-o", str(tmp_path / "o2.parquet")]) == 0
    assert "gyroscope columns are left out" in capsys.readouterr().err
    assert "gx" not in pq.read_table(tmp_path / "o2.parquet").column_names


def test_hours_of_free_living_with_a_gyroscope_calibrate_the_accelerometer_only(
        tmp_path, capsys):
    from accelcal import simulate as sim

    rng = np.random.default_rng(8)
    day = sim.free_living(sim.random_sensor("g", rng=rng), hours=3, fs=10, rng=rng)
    rec = day.recording
    path = tmp_path / "wrist.csv"
    write_table(path, Recording(acc=rec.acc, fs=rec.fs, time=rec.time,
                                gyro=rng.normal(0, 0.01, rec.acc.shape)))
    out = tmp_path / "cal.json"
    assert run(["calibrate", str(path), "-o", str(out)]) == 0
    assert "only the accelerometer is calibrated" in capsys.readouterr().err
    assert "gyroscope" not in json.loads(out.read_text())


def test_an_accelerometers_file_given_as_the_gyroscope_is_refused(tmp_path, capsys):
    sim = imu_session(n_poses=12, rng=17)
    acc, _ = _pair(tmp_path, sim)
    assert run(["calibrate", str(acc), "--gyro", str(acc)]) == 2
    assert "are an accelerometer's" in capsys.readouterr().err
    assert run(["calibrate", str(acc), "--gyro", str(tmp_path / "missing.csv")]) == 2
    assert "missing.csv: no such file" in capsys.readouterr().err


def test_rates_that_do_not_turn_gravity_are_refused_not_fitted(tmp_path, capsys):
    sim = imu_session(n_poses=14, rng=18)
    rec = sim.recording
    acc = tmp_path / "acc.csv"
    write_table(acc, rec, names=("ax", "ay", "az"))
    junk = tmp_path / "junk.csv"  # the accelerometer's own samples, named as rates
    write_table(junk, Recording(acc=np.asarray(rec.acc, float), fs=rec.fs,
                                time=np.asarray(rec.time)), names=("gx", "gy", "gz"))
    rep, out = tmp_path / "refused.html", tmp_path / "cal.json"
    assert run(["calibrate", str(acc), "--gyro", str(junk), "-o", str(out), "--report",
                str(rep), "--json"]) == 3
    got = capsys.readouterr()
    assert "do not turn gravity from one still period to the next" in got.err
    assert "--gyro FILE" in got.err  # the library's keyword, shown as the flag
    assert json.loads(got.out)["status"] == "refused"
    assert rep.stat().st_size > 0 and not out.exists()


def test_ferraris_refuses_the_accelerometer_options_it_would_ignore(tmp_path, capsys):
    sim, sections = ferraris_session(rng=19)
    acc, gyr = _pair(tmp_path, sim)
    sec = tmp_path / "sections.json"
    sec.write_text(json.dumps({k: {"start": int(a), "end": int(b)}
                               for k, (a, b) in sections.items()}))
    assert run(["calibrate", str(acc), "--gyro", str(gyr), "--protocol", "ferraris",
                "--sections", str(sec), "--model", "gain", "--loss", "linear"]) == 2
    assert "drop --model, --loss" in capsys.readouterr().err


def test_report_of_an_imu_session_has_the_gyroscope(tmp_path, capsys):
    rec, rep, cal = tmp_path / "imu.csv", tmp_path / "r.html", tmp_path / "cal.json"
    assert run(["simulate", "imu", "-o", str(rec), "--seed", "6", "--poses", "14"]) == 0
    assert run(["report", str(rec), "-o", str(rep), "--calibration-out", str(cal)]) == 0
    assert 'id="gyroscope"' in rep.read_text()  # the report's gyroscope section
    assert "gyroscope" in json.loads(cal.read_text())


# -- --gyro FILE on every command that reads a recording --------------------------------
@pytest.fixture(scope="module")
def imu_pair(tmp_path_factory):
    """imu_tk's layout (acc and gyro files, each with its time) and the IMU's calibration."""
    d = tmp_path_factory.mktemp("pair")
    sim = imu_session(n_poses=16, rng=31)
    acc, gyr = _pair(d, sim, gyro_offset_s=0.004)  # the gyroscope sampled 4 ms later
    cal = d / "imu.json"
    assert run(["calibrate", str(acc), "--gyro", str(gyr), "-o", str(cal)]) == 0
    return acc, gyr, cal


@pytest.mark.parametrize("command", ["calibrate", "apply", "report", "noise"])
def test_every_command_takes_the_gyroscope_the_same_way(command, capsys):
    from accelcal.cli._main import _parser

    sub = next(a for a in _parser()._actions if a.dest == "command" or a.choices)
    flag = next(a for a in sub.choices[command]._actions if "--gyro" in a.option_strings)
    assert flag.metavar == "FILE" and "interpolated onto the accelerometer's" in flag.help


def test_apply_calibrates_a_gyroscope_file_onto_the_samples(imu_pair, tmp_path, capsys):
    import pyarrow.parquet as pq

    import accelcal
    from accelcal.cli._options import read_rates
    from accelcal.gyro import GyroCalibration
    from accelcal.imu import join_gyro

    acc, gyr, cal = imu_pair
    out = tmp_path / "out.parquet"
    capsys.readouterr()
    assert run(["apply", str(cal), str(acc), "--gyro", str(gyr), "-o", str(out)]) == 0
    said = capsys.readouterr()
    assert "gx, gy, gz in rad/s" in said.out and said.err == ""
    t = pq.read_table(out)
    assert t.column_names == ["time", "x", "y", "z", "gx", "gy", "gz"]
    gcal = GyroCalibration.from_dict(json.loads(cal.read_text())["gyroscope"])
    joined = join_gyro(accelcal.read(acc), read_rates(str(gyr), None))
    want = gcal.apply(joined.gyro)
    got = np.column_stack([t[c].to_numpy() for c in ("gx", "gy", "gz")])
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
    # the rates interpolated 4 ms back onto the accelerometer's times, not taken as they are
    raw = accelcal.read(gyr, columns={"x": "gx", "y": "gy", "z": "gz", "time": "time"})
    assert not np.allclose(got, gcal.apply(np.asarray(raw.acc, float)), atol=1e-9)


def test_apply_says_when_the_gyroscope_section_is_not_used(imu_pair, tmp_path, capsys):
    import pyarrow.parquet as pq

    acc, _, cal = imu_pair
    out = tmp_path / "acc.parquet"
    capsys.readouterr()
    assert run(["apply", str(cal), str(acc), "-o", str(out)]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"accelcal: warning: {acc}: the calibration's gyroscope section was not "
                   "used: the input has no gyro columns, so only the acceleration is written"]
    assert pq.read_table(out).column_names == ["time", "x", "y", "z"]


def test_apply_refuses_a_gyroscope_file_it_cannot_use(imu_pair, tmp_path, capsys):
    acc, gyr, cal = imu_pair
    acc_only = tmp_path / "acc_only.json"
    d = json.loads(cal.read_text())
    del d["gyroscope"]
    acc_only.write_text(json.dumps(d))
    out = tmp_path / "out.parquet"
    assert run(["apply", str(acc_only), str(acc), "--gyro", str(gyr), "-o", str(out)]) == 2
    assert capsys.readouterr().err.strip() == (
        f"accelcal: error: {acc_only} has no gyroscope section, so --gyro's rates would not "
        "be calibrated: calibrate the IMU with its gyroscope (accelcal calibrate ... --gyro "
        "FILE), or drop --gyro")
    no_time = tmp_path / "no_time.csv"
    import accelcal

    write_table(no_time, Recording(acc=accelcal.read(acc).acc, fs=100.0))
    assert run(["apply", str(cal), str(no_time), "--gyro", str(gyr), "-o", str(out)]) == 2
    assert "has no time column, and --gyro joins the rates by time: give --fs HZ" in \
        capsys.readouterr().err
    assert not out.exists()


def test_apply_joins_the_gyroscope_chunk_by_chunk():
    """Chunks without time are counted from the first sample: the same rates as the whole."""
    import argparse

    from accelcal.cli.apply import _gyro_joined
    from accelcal.imu import join_gyro

    rng = np.random.default_rng(3)
    whole = Recording(acc=rng.normal(size=(1000, 3)), fs=50.0)
    gyro = Recording(acc=rng.normal(size=(1100, 3)), fs=55.0, time=np.arange(1100) / 55.0)
    args = argparse.Namespace(fs=50.0, input="in.csv")
    chunks = list(_gyro_joined(args, gyro, iter(whole.chunks(64))))
    np.testing.assert_allclose(np.vstack([c.gyro for c in chunks]),
                               join_gyro(whole, gyro).gyro, rtol=0, atol=0)


def test_report_takes_a_gyroscope_file(imu_pair, tmp_path, capsys):
    acc, gyr, _ = imu_pair
    page, cal = tmp_path / "r.html", tmp_path / "c.json"
    assert run(["report", str(acc), "--gyro", str(gyr), "-o", str(page),
                "--calibration-out", str(cal)]) == 0
    d = json.loads(cal.read_text())
    assert "gyroscope" in d and d["provenance"]["gyro_input"] == str(gyr)
    assert d["gyroscope"]["diagnostics"]["rms_deg"] < 1.0
    assert page.stat().st_size > 0


def test_noise_reads_a_gyroscope_file_at_its_own_samples(tmp_path, capsys):
    """A gyroscope file sampled half a sample after the accelerometer: its white noise is
    read from its own samples over the span (interpolated, it reads about 5 % low)."""
    from accelcal.noise import simulate_noise, simulate_rest

    fs, n_true = 100.0, 2e-4
    rest = simulate_rest(0.1, fs, flicker=0.0, rng=7)
    t = np.arange(len(rest)) / fs
    acc, gyr = tmp_path / "acc.csv", tmp_path / "gyro.csv"
    write_table(acc, Recording(acc=rest.acc, fs=fs, time=t))
    rates = simulate_noise(len(rest) + 200, fs, white=n_true, n_axes=3, rng=8)
    write_table(gyr, Recording(acc=rates, fs=fs, time=np.arange(len(rates)) / fs - 1.0 + 0.005),
                names=("gx_rad_s", "gy_rad_s", "gz_rad_s"))
    yaml_out = tmp_path / "imu.yaml"
    assert run(["noise", str(acc), "--gyro", str(gyr), "--start", "10", "--stop", "300",
                "--json", "--kalibr", str(yaml_out)]) == 0
    g = json.loads(capsys.readouterr().out)["gyroscope"]
    assert g["units"] == "rad/s" and g["n_samples"] == 29000
    for ax in g["axes"].values():
        assert ax["noise_density"] == pytest.approx(n_true, rel=0.025)
    from helpers import kalibr_load

    assert kalibr_load(yaml_out.read_text())["gyroscope_noise_density"] == pytest.approx(
        n_true, rel=0.05)
    assert run(["noise", str(acc), "--gyro", str(gyr), "--no-gyro"]) == 2
    assert "drop --gyro or --no-gyro" in capsys.readouterr().err
    late = tmp_path / "late.csv"
    write_table(late, Recording(acc=rates, fs=fs, time=np.arange(len(rates)) / fs + 500.0),
                names=("gx", "gy", "gz"))
    assert run(["noise", str(acc), "--gyro", str(late)]) == 2
    assert "does not cover the span analysed" in capsys.readouterr().err
