"""`accelcal noise`, `export` and `report` on the command line: stillness, spans, units,
kalibr fields never invented, outputs that would destroy an input, --json.

Truth comes from `accelcal.noise.simulate_rest` (known N, B, K) and from recordings built
here with a known still layout. Every refusal: its exit code, ONE stderr line (exact, or
exact up to the detector's edge blocks), no output file, the input unchanged.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from accelcal import Recording
from accelcal.io import write_table
from accelcal.noise import simulate_rest
from helpers import cli_call, kalibr_load, real, sha256

FS = 100.0
N_TRUE = 100e-6  # g/sqrt(Hz), simulate_rest's default


# ---------------------------------------------------------------------------- helpers
def _one_line(err: str, prefix: str = "accelcal: error: ") -> str:
    assert "Traceback" not in err, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith(prefix), err
    return lines[0][len(prefix):]


def _files(folder: Path) -> set[str]:
    return {p.name for p in folder.iterdir()}


def _write(path: Path, acc: np.ndarray, names: tuple[str, ...] = ("x", "y", "z")) -> Path:
    write_table(path, Recording(np.asarray(acc, float), FS), names=names)
    return path


@pytest.fixture(scope="module")
def rest(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """10 minutes at rest, in g (columns without units: the norms must tell)."""
    rec = simulate_rest(1 / 6, FS, flicker=0.0, rng=5)
    return _write(tmp_path_factory.mktemp("rest") / "rest.parquet", rec.acc)


def _turned(seed: int = 1) -> np.ndarray:
    """60 s with +z up, a 2-s turn, 30 s with +x up (g)."""
    rng = np.random.default_rng(seed)
    a = np.zeros((6000, 3))
    a[:, 2] = 1.0
    s = np.linspace(0.0, np.pi / 2, 200)
    turn = np.column_stack([np.sin(s), np.zeros_like(s), np.cos(s)])
    b = np.zeros((3000, 3))
    b[:, 0] = 1.0
    return np.vstack([a, turn, b]) + rng.normal(0.0, 1e-3, (9200, 3))


# ---------------------------------------------------------------------------- stillness
def test_a_turned_sensor_is_refused_with_the_stretches_to_take(
        capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    src = _write(tmp_path / "poses.csv", _turned())
    before = sha256(src)
    code, out, err = cli_call(capsys, "noise", src, "--fs", FS, "--plot", tmp_path / "a.png",
                           "--kalibr", tmp_path / "imu.yaml")
    assert code == 3 and out == ""
    msg = _one_line(err)
    pattern = (
        rf"{re.escape(str(src))}: the span 0\.00-92\.00 s is not one still stretch: the sensor "
        r"turns between the still periods ending at (59\.\d\d|60\.00) s and starting at "
        r"(6[12]\.\d\d) s; the Allan deviation needs the sensor at rest throughout: analyse "
        r"one still stretch, e\.g\. --start (0\.00) --stop (59\.\d\d|60\.00) \(the longest of "
        r"2 still periods; others: 6[12]\.\d\d-92\.00 s\)")
    m = re.fullmatch(pattern, msg)
    assert m, msg
    assert _files(tmp_path) == {"poses.csv"} and sha256(src) == before
    # the suggested span is still: no warning, and the white noise of the simulation (1 mg)
    code, out, err = cli_call(capsys, "noise", src, "--fs", FS, "--start", m[3], "--stop", m[4],
                           "--json")
    assert code == 0 and err == ""
    d = json.loads(out)
    assert d["span"]["start"] == 0 and d["warnings"] == []
    for ax in d["axes"].values():
        assert ax["white_sigma"] == pytest.approx(1e-3, rel=0.05)


def test_motion_over_a_tenth_of_the_span_is_refused(capsys: pytest.CaptureFixture[str],
                                                    tmp_path: Path) -> None:
    acc = simulate_rest(0.05, FS, rng=2).acc  # 180 s
    rng = np.random.default_rng(3)
    acc[6000:9000] += rng.normal(0.0, 0.2, (3000, 3))  # 30 s shaken, same pose on average
    src = _write(tmp_path / "shaken.npy", acc)
    code, out, err = cli_call(capsys, "noise", src, "--fs", FS)
    assert code == 3 and out == ""
    msg = _one_line(err)
    assert re.fullmatch(
        rf"{re.escape(str(src))}: the span 0\.00-180\.00 s is not one still stretch: 2 still "
        r"periods cover only (8\d) % of it; the Allan deviation needs the sensor at rest "
        r"throughout: analyse one still stretch, e\.g\. --start 9\d\.\d\d --stop 180\.00 "
        r"\(the longest of 2 still periods; others: 0\.00-60\.\d\d s\)", msg), msg


def test_a_short_bump_is_a_warning_naming_it(capsys: pytest.CaptureFixture[str],
                                             tmp_path: Path) -> None:
    acc = simulate_rest(0.1, FS, flicker=0.0, rng=4).acc  # 360 s
    acc[20000:20300] += 0.05 * np.sin(np.arange(300) / 10.0)[:, None]  # 3 s, back to rest
    src = _write(tmp_path / "bump.npy", acc)
    code, out, err = cli_call(capsys, "noise", src, "--fs", FS, "--json")
    assert code == 0
    warning = _one_line(err, "accelcal: warning: ")
    assert re.fullmatch(
        r"3(\.\d+)? s of the span 0\.00-360\.00 s \(0\.8\d? %\) is not still \(at "
        r"(199\.\d\d|200\.00)-(203\.\d\d|203\.00) s\): the readings include that motion; to "
        r"leave it out analyse one still stretch, e\.g\. --start 0\.00 --stop "
        r"(199\.\d\d|200\.00) \(the longest of 2 still periods; others: "
        r"20[0-3]\.\d\d-360\.00 s\)",
        warning), warning
    assert json.loads(out)["warnings"] == [warning]


def test_no_still_period_at_all(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    rng = np.random.default_rng(7)
    acc = np.array([0.0, 0.0, 1.0]) + rng.normal(0.0, 0.3, (3000, 3))  # shaken throughout
    src = _write(tmp_path / "moving.npy", acc)
    code, _, err = cli_call(capsys, "noise", src, "--fs", FS, "--raw-units", "g")
    assert code == 3
    assert _one_line(err) == (
        f"{src}: the span 0.00-30.00 s holds no still period (threshold 0.04 g): the sensor "
        "moves throughout, and the Allan deviation needs it at rest; record it lying still, or "
        "give --threshold RAW (raw units) if it is this noisy at rest")


# ---------------------------------------------------------------------------- spans
def test_rest_reads_the_simulated_noise_in_guessed_g(capsys: pytest.CaptureFixture[str],
                                                     rest: Path) -> None:
    code, out, err = cli_call(capsys, "noise", rest, "--fs", FS)
    assert code == 0 and err == ""
    head = out.splitlines()[0]
    assert head == ("noise of 60000 samples (0.00-600.00 s) at 100 Hz (g, guessed from the "
                    "norms; --raw-units to override)")
    code, out, _ = cli_call(capsys, "noise", rest, "--fs", FS, "--json")
    d = json.loads(out)
    assert d["units"] == "g" and d["units_guessed"] is True
    for ax in d["axes"].values():
        assert ax["noise_density"] == pytest.approx(N_TRUE, rel=0.03)


def test_seconds_and_sample_indices_select_the_same_span(
        capsys: pytest.CaptureFixture[str], rest: Path) -> None:
    spans = []
    for start, stop in (("10", "250.5"), ("10s", "250.5s"), ("1000samples", "25050samples")):
        code, out, err = cli_call(capsys, "noise", rest, "--fs", FS, "--start", start, "--stop",
                               stop, "--json")
        assert code == 0 and err == "", err
        d = json.loads(out)
        spans.append(d["span"])
        assert d["n_samples"] == 24050
    assert spans[0] == spans[1] == spans[2] == {"start": 1000, "stop": 25050, "t_start": 10.0,
                                                "t_stop": 250.5}


def test_date_times_select_the_span_on_the_recordings_clock(
        capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    """--start/--stop as `still` prints them: instants for epoch seconds (any offset), the
    clock's own reading for naive date-times (a clock of unknown zone); the same samples
    as seconds from the first sample."""
    import datetime as dt

    rec = simulate_rest(0.05, FS, flicker=0.0, rng=3)  # 180 s
    t0 = 1_600_000_000.0  # 2020-09-13T12:26:40Z
    epoch = tmp_path / "epoch.parquet"
    write_table(epoch, Recording(rec.acc, FS, time=t0 + np.arange(len(rec)) / FS))
    naive = tmp_path / "naive.csv"
    clock = [dt.datetime.fromtimestamp(t0 + k / FS, dt.timezone.utc).strftime(
        "%Y-%m-%d %H:%M:%S.%f") for k in range(len(rec))]
    naive.write_text("time,x,y,z\n" + "".join(
        f"{c},{a[0]:.9g},{a[1]:.9g},{a[2]:.9g}\n" for c, a in zip(clock, rec.acc, strict=True)))

    def span(src: Path, start: str, stop: str) -> dict:
        code, out, err = cli_call(capsys, "noise", src, "--start", start, "--stop", stop,
                                  "--json")
        assert code == 0, err
        return json.loads(out)["span"]

    want = span(epoch, "10", "100.5")
    assert (want["start"], want["stop"]) == (1000, 10050)
    for got in (span(epoch, "2020-09-13T12:26:50Z", "2020-09-13 14:28:20.5+02:00"),
                span(naive, "2020-09-13T12:26:50", "2020-09-13 12:28:20.500")):
        assert got == pytest.approx(want, abs=1e-6)  # the clock's seconds: float64 of 1.6e9
    code, _, err = cli_call(capsys, "noise", naive, "--start", "2020-09-13T12:26:50Z")
    assert code == 2 and "the device's clock has no stated zone" in _one_line(err)
    code, _, err = cli_call(capsys, "noise", epoch, "--start", "2020-09-13T12:00:00Z")
    assert code == 2 and "comes before the recording's first sample" in _one_line(err)


def test_times_are_on_the_recordings_own_clock(capsys: pytest.CaptureFixture[str],
                                               tmp_path: Path) -> None:
    """A table whose time column starts at 500 s (a log's seconds since boot): `still`
    prints its periods at 500 s and more, and noise --start/--stop take those times; a
    time before the first sample is refused with the range; the sample index counts from
    the first sample."""
    acc = _turned()
    src = tmp_path / "boot.csv"
    write_table(src, Recording(acc, FS, time=500.0 + np.arange(len(acc)) / FS))
    code, out, _ = cli_call(capsys, "still", src, "--json")
    assert code == 0
    first = json.loads(out)["periods"][0]
    assert first["t_start"] == pytest.approx(500.0, abs=0.05)  # the still listing's base
    code, out, err = cli_call(capsys, "noise", src, "--start", f"{first['t_start']:.2f}",
                              "--stop", f"{first['t_stop']:.2f}", "--json")
    assert code == 0 and err == "", err
    d = json.loads(out)
    assert d["span"]["start"] == 0 and d["span"]["t_start"] == 500.0
    assert d["span"]["t_stop"] == pytest.approx(first["t_stop"], abs=0.011)
    code, out, _ = cli_call(capsys, "noise", src, "--start", "510", "--stop", "4000samples",
                            "--json")
    assert code == 0 and json.loads(out)["span"] == {"start": 1000, "stop": 4000,
                                                     "t_start": 510.0, "t_stop": 540.0}
    code, _, err = cli_call(capsys, "noise", src, "--start", "10", "--stop", "50")
    assert code == 2 and _one_line(err) == (
        "--start 10 lies before the first sample: the recording runs 500.00-592.00 s (on the "
        "recording's clock, as `accelcal still` and `info` print them); give a time within it")
    code, _, err = cli_call(capsys, "noise", src)  # the refusal's hint is on the same base
    assert code == 3 and "e.g. --start 500.00 --stop 5" in _one_line(err)


def test_the_pixhawk_logs_still_period_is_the_span_noise_takes(
        capsys: pytest.CaptureFixture[str]) -> None:
    """PX4's sample log: `still` lists 143.32-179.23 s (seconds since boot); noise takes
    exactly that span."""
    pytest.importorskip("pyulog")
    src = real("pyulog/sample.ulg")
    code, out, _ = cli_call(capsys, "still", src, "--json")
    longest = max(json.loads(out)["periods"], key=lambda p: p["n"])
    a, b = f"{longest['t_start']:.2f}", f"{longest['t_stop']:.2f}"
    assert (a, b) == ("143.32", "179.23")
    code, out, err = cli_call(capsys, "noise", src, "--start", a, "--stop", b, "--json")
    assert code == 0, err
    d = json.loads(out)
    assert d["span"]["t_start"] == pytest.approx(143.32, abs=0.004)
    assert d["span"]["t_stop"] == pytest.approx(179.23, abs=0.004)
    assert d["n_samples"] == pytest.approx(longest["n"], abs=2)


@pytest.mark.parametrize(("argv", "code", "message"), [
    (["--start", "abc"], 2, "--start takes a time in seconds as `accelcal still` prints it "
     "(45, 45.5s), a sample index (4500samples) or a date-time; got 'abc'"),
    (["--start", "-5"], 2, "--start -5 lies before the first sample: the recording runs "
     "0.00-600.00 s (on the recording's clock, as `accelcal still` and `info` print them); "
     "give a time within it"),
    (["--stop", "700"], 2, "--stop 700 lies beyond the end of the recording (600.00 s, 60000 "
     "samples)"),
    (["--stop", "60001samples"], 2, "--stop 60001samples lies beyond the end of the recording "
     "(60000 samples, 600.00 s)"),
    (["--start", "600"], 2, "--start 600 lies at the end of the recording (60000 samples, "
     "600.00 s): give an earlier start"),
    (["--start", "50", "--stop", "40"], 2, "--stop 40 must come after --start 50 (samples "
     "4000 and 5000): give a later --stop"),
    (["--start", "10", "--stop", "11"], 3, "the span 10.00-11.00 s lasts 1 s: too short to "
     "check that the sensor is still (1-s windows, still periods of 2 s or more); give a "
     "longer span"),
])
def test_bad_spans(capsys: pytest.CaptureFixture[str], rest: Path, tmp_path: Path,
                   argv: list[str], code: int, message: str) -> None:
    got, out, err = cli_call(capsys, "noise", rest, "--fs", FS, *argv, "--kalibr",
                          tmp_path / "imu.yaml")
    assert got == code and out == ""
    prefix = f"{rest}: " if code == 3 else ""
    assert _one_line(err) == prefix + message
    assert not (tmp_path / "imu.yaml").exists()


# ---------------------------------------------------------------------------- units
def test_counts_stay_raw_units(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    acc = simulate_rest(0.05, FS, flicker=0.0, rng=8).acc * 4096.0 + [120.0, -80.0, 40.0]
    src = _write(tmp_path / "counts.npy", acc)
    code, out, err = cli_call(capsys, "noise", src, "--fs", FS)
    assert code == 0 and err == ""
    assert out.splitlines()[0] == ("noise of 18000 samples (0.00-180.00 s) at 100 Hz (raw "
                                   "units; give --calibration for g or m/s^2)")
    code, out, _ = cli_call(capsys, "noise", src, "--fs", FS, "--json")
    d = json.loads(out)
    assert d["units"] == "raw units" and "unknown" not in out
    assert d["axes"]["x"]["noise_density"] == pytest.approx(4096 * N_TRUE, rel=0.1)
    code, out, _ = cli_call(capsys, "noise", src, "--fs", FS, "--raw-units", "counts", "--json")
    assert json.loads(out)["units"] == "counts"
    code, out, err = cli_call(capsys, "noise", src, "--fs", FS, "--units", "m/s^2")
    assert code == 2 and out == ""
    assert _one_line(err) == ("cannot convert raw units to m/s^2: give --calibration (a fit of "
                              "this sensor) to calibrate them first")
    code, _, err = cli_call(capsys, "noise", src, "--fs", FS, "--kalibr", tmp_path / "imu.yaml")
    assert code == 2
    assert _one_line(err) == ("--kalibr needs readings in g or m/s^2, these are in raw units: "
                              "give --calibration (a fit of this sensor) or --raw-units")
    assert _files(tmp_path) == {"counts.npy"}


# ---------------------------------------------------------------------------- kalibr
G_TRUE = 2e-4  # rad/s/sqrt(Hz), the simulated gyroscope's white noise


@pytest.fixture(scope="module")
def imu_rest(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """10 minutes of an IMU at rest: acc in g (norms tell), rates in rad/s (names tell)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from accelcal.noise import simulate_noise

    acc = simulate_rest(1 / 6, FS, flicker=0.0, rng=5).acc
    rates = simulate_noise(len(acc), FS, white=G_TRUE, n_axes=3, rng=6)
    cols = {n: acc[:, i] for i, n in enumerate("xyz")}
    cols.update({f"g{a}_rad_s": rates[:, i] for i, a in enumerate("xyz")})
    path = tmp_path_factory.mktemp("imu") / "imu_rest.parquet"
    pq.write_table(pa.table(cols), path)
    return path


def test_kalibr_writes_the_six_keys_kalibr_needs(capsys: pytest.CaptureFixture[str],
                                                 imu_rest: Path, tmp_path: Path) -> None:
    """10 minutes show no random walk: each is written as its upper bound (the largest
    axis' bound in the JSON), with a warning; no bag: rostopic /imu0, with a warning."""
    out_path = tmp_path / "imu.yaml"
    code, out, err = cli_call(capsys, "noise", imu_rest, "--fs", FS, "--units", "m/s^2",
                              "--json", "--kalibr", out_path)
    assert code == 0, err
    d = json.loads(out)
    doc = kalibr_load(out_path.read_text())
    assert doc["rostopic"] == "/imu0" and doc["update_rate"] == FS
    for sensor, name in ((d, "accelerometer"), (d["gyroscope"], "gyroscope")):
        axes = sensor["axes"].values()
        assert all(ax["random_walk"] is None for ax in axes)  # 10 min: too short
        assert doc[f"{name}_random_walk"] == max(ax["random_walk_bound"] for ax in axes)
        assert doc[f"{name}_noise_density"] == max(ax["noise_density"] for ax in axes)
    assert doc["accelerometer_noise_density"] == pytest.approx(N_TRUE * 9.80665, rel=0.05)
    assert doc["gyroscope_noise_density"] == pytest.approx(G_TRUE, rel=0.05)
    said = [w.removeprefix("accelcal: warning: ") for w in err.strip().splitlines()]
    assert said == d["warnings"] and len(said) == 3
    assert said[0] == ("--kalibr: rostopic is /imu0: the noise names no ROS topic (its "
                       "recording is not a ROS bag); give --rostopic TOPIC the Imu topic "
                       "kalibr reads")
    assert [w.split(" ")[1] for w in said[1:]] == ["accelerometer_random_walk",
                                                   "gyroscope_random_walk"]
    assert all(" is an upper bound, " in w for w in said[1:])
    code, _, err = cli_call(capsys, "noise", imu_rest, "--fs", FS, "--kalibr", out_path,
                            "--rostopic", "/imu/data_raw")
    assert code == 0 and kalibr_load(out_path.read_text())["rostopic"] == "/imu/data_raw"
    assert "rostopic is /imu0" not in err


def test_kalibr_refuses_an_accelerometer_without_its_gyroscope(
        capsys: pytest.CaptureFixture[str], rest: Path, imu_rest: Path, tmp_path: Path) -> None:
    """kalibr needs the gyroscope's two keys: no file (not even the plot), exit 3."""
    before = sha256(rest)
    code, out, err = cli_call(capsys, "noise", rest, "--fs", FS, "--kalibr",
                              tmp_path / "imu.yaml", "--plot", tmp_path / "allan.png")
    assert code == 3 and out == ""
    assert _one_line(err) == (
        "--kalibr: kalibr's imu.yaml needs the gyroscope's noise too (gyroscope_noise_density, "
        "gyroscope_random_walk) and the noise given has none (an accelerometer-only analysis): "
        "analyse the IMU's rates over the same still span (a recording with gyro columns, or "
        "--gyro FILE); kalibr cannot load the file without them, and accelcal does not invent "
        "them")
    code, _, err = cli_call(capsys, "noise", imu_rest, "--fs", FS, "--no-gyro", "--kalibr",
                            tmp_path / "imu.yaml")
    assert code == 3 and "needs the gyroscope's noise too" in _one_line(err)
    assert _files(tmp_path) == set() and sha256(rest) == before
    code, _, err = cli_call(capsys, "noise", rest, "--fs", FS, "--rostopic", "/imu")
    assert code == 2 and _one_line(err) == ("--rostopic names the topic in kalibr's imu.yaml: "
                                            "use it with --kalibr FILE")


def test_export_kalibr_writes_what_noise_kalibr_writes(capsys: pytest.CaptureFixture[str],
                                                       imu_rest: Path, rest: Path,
                                                       tmp_path: Path) -> None:
    noise = tmp_path / "noise.json"
    code, out, _ = cli_call(capsys, "noise", imu_rest, "--fs", FS, "--json", "--kalibr",
                            tmp_path / "direct.yaml")
    noise.write_text(out)
    direct = kalibr_load((tmp_path / "direct.yaml").read_text())
    cal = tmp_path / "cal.json"
    cal.write_text(json.dumps({"matrix": np.eye(3).tolist(), "offset": [0.0, 0.0, 0.0],
                               "units": "g", "raw_units": "g"}))
    code, out, err = cli_call(capsys, "export", cal, "--format", "kalibr", "--noise", noise,
                              "--rostopic", "/imu0")
    assert code == 0, err
    assert kalibr_load(out) == direct  # the same six values, none invented
    assert "accelerometer_random_walk is an upper bound" in err
    assert "rostopic is /imu0" not in err  # given
    # without noise, or with an accelerometer's alone: refused, one line, no file
    code, out, _ = cli_call(capsys, "noise", rest, "--fs", FS, "--json")
    (tmp_path / "acc.json").write_text(out)
    for extra, message in (
            ([], "kalibr's imu.yaml needs the IMU's noise (accelerometer_noise_density, "
                 "accelerometer_random_walk, gyroscope_noise_density, gyroscope_random_walk) "
                 "and none was given: run `accelcal noise --json` on a still recording of the "
                 "IMU and give it (--noise NOISE.json); kalibr cannot load the file without "
                 "them"),
            (["--noise", tmp_path / "acc.json"], "kalibr's imu.yaml needs the gyroscope's "
             "noise too")):
        code, out, err = cli_call(capsys, "export", cal, "--format", "kalibr", *extra, "-o",
                                  tmp_path / "out.yaml")
        assert code == 3 and out == ""
        assert _one_line(err).startswith(message)
        assert not (tmp_path / "out.yaml").exists()
    code, _, err = cli_call(capsys, "export", cal, "--format", "c", "--rostopic", "/imu")
    assert code == 2 and _one_line(err) == ("--rostopic names the topic in kalibr's imu.yaml: "
                                            "use it with --format kalibr")


def test_export_refuses_raw_unit_noise(capsys: pytest.CaptureFixture[str],
                                       tmp_path: Path) -> None:
    noise = tmp_path / "noise.json"
    noise.write_text(json.dumps({"units": "raw units", "axes": {"x": {"noise_density": 1.0,
                                                                      "random_walk": None}}}))
    cal = tmp_path / "cal.json"
    cal.write_text(json.dumps({"matrix": np.eye(3).tolist(), "offset": [0.0, 0.0, 0.0],
                               "units": "g"}))
    code, out, err = cli_call(capsys, "export", cal, "--format", "kalibr", "--noise", noise,
                           "-o", tmp_path / "imu.yaml")
    assert code == 2 and out == ""
    assert _one_line(err) == (f"{noise}: the noise readings are in raw units; kalibr needs g or "
                              "m/s^2: run `accelcal noise --calibration CAL.json --json` on the "
                              "still recording")
    assert not (tmp_path / "imu.yaml").exists()


# ---------------------------------------------------------------------------- paths
@pytest.mark.parametrize(("flags", "message"), [
    (["--plot", "{src}"], "{src}: --plot would overwrite the input; choose another name"),
    (["--kalibr", "{src}"], "{src}: --kalibr would overwrite the input; choose another name"),
    (["--plot", "{d}/x.png", "--kalibr", "{d}/x.png"],
     "{d}/x.png: --kalibr and --plot name the same file; give each its own name"),
    (["--plot", "{d}/x.txt"], "{d}/x.txt: --plot is written as .png, .svg or .pdf; give such "
     "a name"),
])
def test_noise_outputs_never_destroy_inputs(capsys: pytest.CaptureFixture[str],
                                            tmp_path: Path, flags: list[str],
                                            message: str) -> None:
    src = _write(tmp_path / "rest.npy", simulate_rest(0.01, FS, rng=1).acc)
    before = sha256(src)
    fill = {"src": src, "d": tmp_path}
    code, out, err = cli_call(capsys, "noise", src, "--fs", FS,
                           *[f.format(**fill) for f in flags])
    assert code == 2 and out == ""
    assert _one_line(err) == message.format(**fill)
    assert sha256(src) == before and _files(tmp_path) == {"rest.npy"}


def test_noise_calibration_is_an_input(capsys: pytest.CaptureFixture[str],
                                       tmp_path: Path) -> None:
    src = _write(tmp_path / "rest.npy", simulate_rest(0.01, FS, rng=1).acc)
    cal = tmp_path / "cal.json"
    cal.write_text(json.dumps({"matrix": np.eye(3).tolist(), "offset": [0.0, 0.0, 0.0]}))
    before = sha256(cal)
    code, _, err = cli_call(capsys, "noise", src, "--fs", FS, "--calibration", cal, "--kalibr",
                         cal)
    assert code == 2
    assert _one_line(err) == f"{cal}: --kalibr would overwrite --calibration; choose another name"
    assert sha256(cal) == before


def test_export_output_equal_to_its_input(capsys: pytest.CaptureFixture[str],
                                          tmp_path: Path) -> None:
    cal = tmp_path / "cal.json"
    cal.write_text(json.dumps({"matrix": np.eye(3).tolist(), "offset": [0.0, 0.0, 0.0],
                               "units": "g", "raw_units": "g"}))
    before = sha256(cal)
    (tmp_path / "link.json").symlink_to(cal)
    for target, name in ((cal, cal), (tmp_path / "link.json", tmp_path / "link.json")):
        code, out, err = cli_call(capsys, "export", cal, "--format", "json", "-o", target)
        assert code == 2 and out == ""
        assert _one_line(err) == f"{name}: -o would overwrite the calibration; choose another name"
    assert sha256(cal) == before and _files(tmp_path) == {"cal.json", "link.json"}


def test_export_still_block_without_mean(capsys: pytest.CaptureFixture[str],
                                         tmp_path: Path) -> None:
    cal = tmp_path / "cal.json"
    cal.write_text(json.dumps({"matrix": np.eye(3).tolist(), "offset": [0.0, 0.0, 0.0],
                               "units": "g", "raw_units": "g", "still": {"n": [10]}}))
    code, out, err = cli_call(capsys, "export", cal, "--format", "px4", "-o", tmp_path / "p.txt")
    assert code == 2 and out == ""
    msg = _one_line(err)
    assert msg.startswith(f"{cal}: `still.mean`") and "still_means" not in msg
    assert not (tmp_path / "p.txt").exists()


def test_export_json_says_what_it_wrote(capsys: pytest.CaptureFixture[str],
                                        tmp_path: Path) -> None:
    cal = tmp_path / "cal.json"
    cal.write_text(json.dumps({"matrix": [[1.02, 0.01, 0.0], [0.0, 0.98, 0.0], [0.0, 0.0, 1.0]],
                               "offset": [0.01, 0.0, 0.0], "units": "g", "raw_units": "g"}))
    target = tmp_path / "ardupilot.parm"
    code, out, err = cli_call(capsys, "export", cal, "--format", "ardupilot", "-o", target,
                              "--json")
    assert code == 0
    d = json.loads(out)
    assert d["output"] == str(target) and d["format"] == "ardupilot" and d["lossy"] is True
    assert d["warnings"] and all(f"accelcal: warning: {w}" in err for w in d["warnings"])
    assert len(re.findall(r"^INS_ACCOFFS_[XYZ],", target.read_text(), re.M)) == 3
    code, out, _ = cli_call(capsys, "export", cal, "--format", "json", "--json")
    d = json.loads(out)
    assert d["output"] is None and json.loads(d["text"])["offset"] == [0.01, 0.0, 0.0]


# ---------------------------------------------------------------------------- report
@pytest.fixture(scope="module")
def lab(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from accelcal import simulate

    s = simulate.lab_session(simulate.random_sensor("g", rng=3), n_poses=12, fs=FS, rng=3)
    path = tmp_path_factory.mktemp("lab") / "lab.csv"
    write_table(path, s.recording, names=("x (g)", "y (g)", "z (g)"))
    return path


def test_report_outputs_never_destroy_inputs(capsys: pytest.CaptureFixture[str], lab: Path,
                                             tmp_path: Path) -> None:
    before = sha256(lab)
    code, out, err = cli_call(capsys, "report", lab, "-o", lab)
    assert code == 2 and out == ""
    assert _one_line(err) == f"{lab}: -o would overwrite the input; choose another name"
    r = tmp_path / "r.html"
    code, out, err = cli_call(capsys, "report", lab, "-o", r, "--calibration-out", r)
    assert code == 2 and out == ""
    assert _one_line(err) == f"{r}: --calibration-out and -o name the same file; give each its " \
                             "own name"
    assert sha256(lab) == before and not r.exists()


def test_report_json(capsys: pytest.CaptureFixture[str], lab: Path, tmp_path: Path) -> None:
    r, c = tmp_path / "r.html", tmp_path / "c.json"
    code, out, _ = cli_call(capsys, "report", lab, "-o", r, "--calibration-out", c, "--json")
    assert code == 0
    assert json.loads(out) == {"status": "ok", "output": str(r), "format": "html",
                               "calibration_out": str(c), "warnings": []}
    assert r.read_text().startswith("<!DOCTYPE html") or "<html" in r.read_text()
    assert json.loads(c.read_text())["fit"]["status"] == "ok"


def test_refused_report_json(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    src = _write(tmp_path / "one.npy", simulate_rest(0.02, FS, rng=6).acc)  # one pose
    r = tmp_path / "r.html"
    code, out, err = cli_call(capsys, "report", src, "--fs", FS, "--raw-units", "g", "-o", r,
                           "--json")
    assert code == 3
    reason = _one_line(err)
    assert json.loads(out) == {"status": "refused", "reason": reason, "output": str(r),
                               "format": "html", "warnings": [], "exit_code": 3,
                               "command": "report", "input": str(src), "periods": 1}
    assert "1 still period cannot determine" in reason
    assert r.exists()  # a refusal still leaves a report saying why


# ---------------------------------------------------------------------------- real data
def test_xsens_session_is_refused_and_its_rest_read(capsys: pytest.CaptureFixture[str],
                                                    tmp_path: Path) -> None:
    src = real("imu_tk/xsens_acc.mat")
    code, out, err = cli_call(capsys, "noise", src)
    assert code == 3 and out == ""
    assert _one_line(err) == (  # times on the file's own clock, as `still` prints them
        f"{src}: the span 0.03-511.73 s is not one still stretch: 37 still periods cover only "
        "66 % of it and the sensor turns between the still periods ending at 52.27 s and "
        "starting at 55.77 s; the Allan deviation needs the sensor at rest throughout: analyse "
        "one still stretch, e.g. --start 0.02 --stop 52.28 (the longest of 37 still periods; "
        "others: 374.99-386.99 s, 176.51-188.26 s)")
    cal = tmp_path / "cal.json"
    code, _, _ = cli_call(capsys, "calibrate", src, "--units", "m/s^2", "-o", cal)
    assert code == 0
    code, out, err = cli_call(capsys, "noise", src, "--start", "0.03", "--stop", "45",
                           "--calibration", cal, "--json")
    assert code == 0 and err == ""
    d = json.loads(out)
    assert d["units"] == "m/s^2" and (d["span"]["start"], d["span"]["stop"]) == (0, 4497)
    assert d["span"]["t_start"] == pytest.approx(0.02984)  # the file's first time
    for ax in d["axes"].values():  # 0.0008 m/s^2/sqrt(Hz) on every axis at rest
        assert 0.00075 < ax["noise_density"] < 0.0009


def test_noise_through_a_calibration(capsys: pytest.CaptureFixture[str], rest: Path,
                                     tmp_path: Path) -> None:
    cal = tmp_path / "cal.json"
    cal.write_text(json.dumps({"matrix": (2.0 * np.eye(3)).tolist(), "offset": [0.0, 0.0, 0.0],
                               "units": "g", "raw_units": "g"}))
    code, out, err = cli_call(capsys, "noise", rest, "--fs", FS, "--calibration", cal, "--json")
    assert code == 0 and err == ""
    d = json.loads(out)
    assert d["units"] == "g" and d["units_guessed"] is False
    assert d["axes"]["z"]["noise_density"] == pytest.approx(2 * N_TRUE, rel=0.03)
    cal.write_text(json.dumps({"matrix": np.eye(3).tolist(), "offset": [0.0, 0.0, 0.0],
                               "units": "g", "raw_units": "counts"}))
    code, out, err = cli_call(capsys, "noise", rest, "--fs", FS, "--calibration", cal)
    assert code == 2 and out == ""
    assert _one_line(err) == (f"{rest}: holds g (from the norms) but {cal} was fitted to "
                              "counts; give the calibration of this sensor, or --raw-units if "
                              "the file's units are wrong")


def test_json_cluster_times_are_the_grid_without_float_noise(capsys: pytest.CaptureFixture[str],
                                                             tmp_path: Path) -> None:
    """A rate estimated from time stamps (250.00000000003 Hz) makes tau = m / fs read
    0.0039999999999995595; the JSON holds the grid's 0.004, the fitted readings whole."""
    from accelcal.noise import characterise

    rec = simulate_rest(0.05, 250.0, rng=3)
    src = tmp_path / "rest.csv"
    write_table(src, Recording(acc=rec.acc, fs=250.0, time=np.arange(len(rec)) * 0.004))
    code, out, err = cli_call(capsys, "noise", src, "--json")
    assert code == 0, err
    d = json.loads(out)
    assert d["fs"] != 250.0  # the rate the time stamps give, to the last bit
    x = d["axes"]["x"]
    m = np.round(np.array(x["tau"]) * 250.0)
    assert x["tau"] == [float(f"{k / 250.0:.12g}") for k in m] and x["tau"][0] == 0.004
    reading = x["readings"]["noise_density"]
    assert reading["tau_min"] in x["tau"] and reading["tau_max"] in x["tau"]
    curve = characterise(rec.acc, d["fs"], units="g")
    np.testing.assert_allclose(x["tau"], curve.curve.tau, rtol=1e-12, atol=0)  # rounding
    assert x["noise_density"] == curve.axes["x"].noise_density.value  # fitted: kept whole
