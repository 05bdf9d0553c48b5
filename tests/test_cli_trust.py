"""The core commands refuse what they cannot do honestly, before doing any of it.

Each refusal: exit code 2 (bad input or usage) or 3 (data cannot support the request), the
exact one-line message, no traceback, no output file (nor temporary) left, inputs unchanged.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from accelcal import Calibration, Recording
from accelcal.cli import run
from accelcal.io import read, write_table
from accelcal.io.files import _host, remove_stale_temporaries
from helpers import cli_call, real, sha256


def _refusal(capsys: pytest.CaptureFixture[str], code: int, *argv: object) -> str:
    """Run a command that must be refused; return its one message (without the prefix)."""
    got, _, err = cli_call(capsys, *argv)
    assert "Traceback" not in err, err
    lines = err.strip().splitlines()
    assert got == code, err
    assert len(lines) == 1 and lines[0].startswith("accelcal: error: "), err
    return lines[0].removeprefix("accelcal: error: ")


def _listing(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


@pytest.fixture(scope="module")
def lab(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A 16-pose lab session in g and its calibration."""
    d = tmp_path_factory.mktemp("lab")
    x, cal = d / "x.csv", d / "cal.json"
    assert run(["simulate", "lab", "-o", str(x), "--seed", "1", "--poses", "16"]) == 0
    assert run(["calibrate", str(x), "-o", str(cal)]) == 0
    return {"x": x, "cal": cal}


@pytest.fixture
def work(tmp_path: Path, lab: dict[str, Path]) -> dict[str, Path]:
    """Private copies of the lab files in tmp_path."""
    x, cal = tmp_path / "x.csv", tmp_path / "cal.json"
    x.write_bytes(lab["x"].read_bytes())
    cal.write_bytes(lab["cal"].read_bytes())
    return {"dir": tmp_path, "x": x, "cal": cal}


# ----------------------------------------------------------------- 1. outputs vs inputs
def _spelled(x: Path, spelling: str) -> Path:
    """`x` itself, or a symbolic or hard link to it."""
    if spelling == "same":
        return x
    link = x.parent / f"{spelling}{x.suffix}"
    if spelling == "symlink":
        link.symlink_to(x)
    else:
        os.link(x, link)
    return link


@pytest.mark.parametrize("spelling", ["same", "symlink", "hardlink"])
@pytest.mark.parametrize(("command", "flag"), [
    ("calibrate", "-o"), ("calibrate", "--report"), ("still", "-o"), ("apply", "-o"),
])
def test_an_output_on_an_input_is_refused(capsys: pytest.CaptureFixture[str],
                                          work: dict[str, Path], command: str, flag: str,
                                          spelling: str) -> None:
    x = work["x"]
    before = sha256(x)
    target = _spelled(x, spelling)
    head = ["apply", work["cal"], x] if command == "apply" else [command, x]
    listing = _listing(work["dir"])
    msg = _refusal(capsys, 2, *head, flag, target)
    assert msg == f"{target}: {flag} would overwrite the input; choose another name"
    assert sha256(x) == before
    assert _listing(work["dir"]) == listing


def test_apply_output_on_the_calibration_is_refused(capsys: pytest.CaptureFixture[str],
                                                    work: dict[str, Path]) -> None:
    before = sha256(work["cal"])
    msg = _refusal(capsys, 2, "apply", work["cal"], work["x"], "-o", work["cal"])
    assert msg == f"{work['cal']}: -o would overwrite the calibration; choose another name"
    assert sha256(work["cal"]) == before


@pytest.mark.parametrize("argv", [
    ["calibrate", "{x}", "-o", "{d}/o.json", "--report", "{d}/o.json"],
    ["simulate", "lab", "--poses", "4", "-o", "{d}/s.csv", "--truth", "{d}/s.csv"],
])
def test_two_outputs_on_one_file_are_refused(capsys: pytest.CaptureFixture[str],
                                             work: dict[str, Path], argv: list[str]) -> None:
    listing = _listing(work["dir"])
    argv = [a.format(x=work["x"], d=work["dir"]) for a in argv]
    msg = _refusal(capsys, 2, *argv)
    second = "--report" if argv[0] == "calibrate" else "--truth"
    assert msg == f"{argv[-1]}: {second} and -o name the same file; give each its own name"
    assert _listing(work["dir"]) == listing


@pytest.mark.parametrize("command", ["calibrate", "still", "apply", "simulate"])
def test_an_empty_output_name_is_refused(capsys: pytest.CaptureFixture[str],
                                         work: dict[str, Path], command: str) -> None:
    head = {"calibrate": ["calibrate", work["x"]], "still": ["still", work["x"]],
            "apply": ["apply", work["cal"], work["x"]], "simulate": ["simulate", "lab"]}
    listing = _listing(work["dir"])
    assert _refusal(capsys, 2, *head[command], "-o", "") == "-o is empty: give a file name"
    assert _listing(work["dir"]) == listing


@pytest.mark.parametrize("command", ["calibrate", "still", "apply", "simulate"])
def test_a_file_name_too_long_is_one_line(capsys: pytest.CaptureFixture[str],
                                          work: dict[str, Path], command: str) -> None:
    name = work["dir"] / ("a" * 300 + (".json" if command == "calibrate" else ".csv"))
    head = {"calibrate": ["calibrate", work["x"]], "still": ["still", work["x"]],
            "apply": ["apply", work["cal"], work["x"]], "simulate": ["simulate", "lab"]}
    listing = _listing(work["dir"])
    msg = _refusal(capsys, 2, *head[command], "-o", name)
    assert msg == f"{name}: cannot write here: File name too long"
    assert _listing(work["dir"]) == listing


def test_a_name_just_short_enough_is_written(capsys: pytest.CaptureFixture[str],
                                             work: dict[str, Path]) -> None:
    """The temporary beside a 250-character name keeps a legal name of its own."""
    out = work["dir"] / ("b" * 246 + ".csv")
    code, _, err = cli_call(capsys, "apply", work["cal"], work["x"], "-o", out)
    assert code == 0, err
    assert _listing(work["dir"]) == sorted(["cal.json", "x.csv", out.name])


# ----------------------------------------------------------------- 2. apply needs no rate
def test_apply_without_time_and_without_fs(capsys: pytest.CaptureFixture[str],
                                           work: dict[str, Path]) -> None:
    rows = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.5, 0.5, 0.5]])
    src = work["dir"] / "rows.csv"
    src.write_text("x,y,z\n" + "".join(",".join(str(float(v)) for v in r) + "\n" for r in rows),
                   encoding="utf-8")
    out = work["dir"] / "out.parquet"
    code, stdout, err = cli_call(capsys, "apply", work["cal"], src, "-o", out)
    assert code == 0, err
    assert stdout == f"calibrated 4 samples -> {out} (g)\n"
    table = pq.read_table(out)
    assert table.column_names == ["x", "y", "z"]  # no time column, none invented
    got = np.column_stack([table.column(a).to_numpy() for a in "xyz"])
    np.testing.assert_allclose(got, Calibration.load(work["cal"]).apply(rows), rtol=0,
                               atol=1e-12)


def test_apply_keeps_a_time_column_that_gives_no_rate(capsys: pytest.CaptureFixture[str],
                                                      work: dict[str, Path]) -> None:
    """Repeated time stamps give no sample rate; apply passes them through all the same."""
    src = work["dir"] / "stamps.csv"
    src.write_text("time,x,y,z\n0,1,0,0\n0,0,1,0\n1,0,0,1\n", encoding="utf-8")
    out = work["dir"] / "out.csv"
    code, _, err = cli_call(capsys, "apply", work["cal"], src, "-o", out)
    assert code == 0, err
    lines = out.read_text(encoding="utf-8").splitlines()
    assert lines[0] == "time,x,y,z"
    assert [line.split(",")[0] for line in lines[1:]] == ["0", "0", "1"]


def test_apply_bad_table_still_names_its_fault(capsys: pytest.CaptureFixture[str],
                                               work: dict[str, Path]) -> None:
    """Without a rate the reader is tried again; its other refusals come through as they
    were."""
    src = work["dir"] / "text.csv"
    src.write_text("x,y,z\n1,0,0\n1,zero,0\n", encoding="utf-8")
    msg = _refusal(capsys, 2, "apply", work["cal"], src, "-o", work["dir"] / "o.csv")
    assert "'zero'" in msg and "--points" not in msg and "--fs" not in msg
    assert not (work["dir"] / "o.csv").exists()


# ----------------------------------------------------------------- 3. units
def _counts_table(path: Path, unit_names: bool) -> None:
    """Raw 16-bit counts around 33 000 (as an Xsens MTi gives), with or without units in the
    column names."""
    gen = np.random.default_rng(5)
    acc = 33_000 + gen.normal(0.0, 3.0, (400, 3)) + np.array([0.0, 0.0, 4096.0])
    names = ("x (counts)", "y (counts)", "z (counts)") if unit_names else ("x", "y", "z")
    write_table(path, Recording(acc=acc, fs=100.0, time=np.arange(400) / 100.0), names=names)


@pytest.mark.parametrize("unit_names", [True, False])
def test_a_g_calibration_on_counts_is_refused(capsys: pytest.CaptureFixture[str],
                                              work: dict[str, Path], unit_names: bool) -> None:
    src = work["dir"] / "counts.csv"
    _counts_table(src, unit_names)
    before = sha256(src)
    out = work["dir"] / "o.csv"
    msg = _refusal(capsys, 2, "apply", work["cal"], src, "-o", out)
    if unit_names:
        assert msg == (f"{src}: holds counts but the calibration was fitted to g; calibrate "
                       "this sensor's counts data instead, or give --raw-units if the file's "
                       "units are wrong")
    else:
        norm = np.median(np.linalg.norm(np.loadtxt(src, delimiter=",", skiprows=1)[:, 1:],
                                        axis=1))
        assert msg == (f"{src}: the readings are in neither g nor m/s^2 (median norm "
                       f"{norm:.4g}) but the calibration was fitted to g; calibrate this "
                       "sensor's raw data instead")
        # saying g does not make counts g: the norms refute it as the file is read
        msg = _refusal(capsys, 2, "apply", work["cal"], src, "-o", out, "--raw-units", "g")
        assert msg == (f"{src}: the readings' norms are about {norm:.3g} (median of the first "
                       "400 rows): raw counts, not g; drop --raw-units g (the units are then "
                       "judged from the data) or give --raw-units counts")
    assert not out.exists() and sha256(src) == before
    assert not list(work["dir"].glob(".*.tmp"))


def test_raw_units_other_than_the_calibrations(capsys: pytest.CaptureFixture[str],
                                               work: dict[str, Path]) -> None:
    # readings in g said to be m/s^2: the norms refute it as the file is read
    msg = _refusal(capsys, 2, "apply", work["cal"], work["x"], "-o", work["dir"] / "o.csv",
                   "--raw-units", "m/s^2")
    assert msg.startswith(f"{work['x']}: the readings' norms are about 1.0")
    assert msg.endswith("g, not m/s^2; drop --raw-units m/s^2 (the units are then judged "
                        "from the data) or give --raw-units g")
    # readings in m/s^2 said so, for a calibration of g
    rec = read(work["x"])
    si = work["dir"] / "si.csv"
    write_table(si, Recording(acc=rec.acc * 9.80665, fs=rec.fs, time=rec.time))
    msg = _refusal(capsys, 2, "apply", work["cal"], si, "-o", work["dir"] / "o.csv",
                   "--raw-units", "m/s^2")
    assert msg == (f"{si}: --raw-units says m/s^2 but the calibration was fitted to g; "
                   "calibrate this sensor's m/s^2 data instead, or drop --raw-units")


def test_units_of_a_bare_calibration_come_from_the_norms(capsys: pytest.CaptureFixture[str],
                                                         work: dict[str, Path]) -> None:
    full = json.loads(work["cal"].read_text(encoding="utf-8"))
    bare = work["dir"] / "bare.json"
    bare.write_text(json.dumps({"matrix": full["matrix"], "offset": full["offset"]}),
                    encoding="utf-8")
    out = work["dir"] / "o.csv"
    code, stdout, err = cli_call(capsys, "apply", bare, work["x"], "-o", out)
    assert code == 0, err
    assert stdout.endswith(f"-> {out} (g, judged from the norms)\n")
    eye = work["dir"] / "eye.json"  # raw counts through an identity: no units to tell
    eye.write_text(json.dumps({"matrix": np.eye(3).tolist(), "offset": [0, 0, 0]}),
                   encoding="utf-8")
    src = work["dir"] / "counts.csv"
    _counts_table(src, unit_names=False)
    code, stdout, err = cli_call(capsys, "apply", eye, src, "-o", out, "--json")
    assert code == 0, err
    assert json.loads(stdout) == {"output": str(out), "samples": 400, "units": None,
                                  "raw_units": None, "time": True}
    code, stdout, err = cli_call(capsys, "apply", eye, src, "-o", out)
    assert stdout == f"calibrated 400 samples -> {out} (units unknown: the calibration does " \
                     "not record them)\n"
    assert "(unknown)" not in stdout


def test_a_calibration_without_raw_units_is_judged_by_its_result(
        capsys: pytest.CaptureFixture[str], work: dict[str, Path]) -> None:
    d = json.loads(work["cal"].read_text(encoding="utf-8"))
    d["raw_units"] = "unknown"
    cal = work["dir"] / "unlabelled.json"
    cal.write_text(json.dumps(d), encoding="utf-8")
    out = work["dir"] / "o.csv"
    code, _, err = cli_call(capsys, "apply", cal, work["x"], "-o", out)
    assert code == 0, err  # its own data: norms near 1 g
    out.unlink()
    src = work["dir"] / "counts.csv"
    _counts_table(src, unit_names=False)
    msg = _refusal(capsys, 2, "apply", cal, src, "-o", out)
    acc = np.loadtxt(src, delimiter=",", skiprows=1)[:, 1:]
    med = np.median(np.linalg.norm(Calibration.from_dict(d).apply(acc), axis=1))
    assert msg == (f"{src}: calibrated, the readings' median norm is {med:.4g} g, far from "
                   "gravity (1 g): this is not the data the calibration was fitted to; apply "
                   "it to that sensor's raw data, or give --raw-units to apply it all the same")
    assert not out.exists()


def test_xsens_counts_refused_with_a_g_calibration(capsys: pytest.CaptureFixture[str],
                                                   work: dict[str, Path]) -> None:
    src = real("imu_tk/xsens_acc.mat")
    out = work["dir"] / "xs.csv"
    msg = _refusal(capsys, 2, "apply", work["cal"], src, "-o", out)
    assert msg.startswith(f"{src}: the readings are in neither g nor m/s^2 (median norm 5.7")
    assert not out.exists()


# ----------------------------------------------------------------- 4. ignored options
@pytest.mark.parametrize(("argv", "message"), [
    (["tumble", "--poses", "40"], "--poses applies to the lab and imu scenarios only, not "
                                  "tumble; drop it"),
    (["free-living", "--poses", "4"], "--poses applies to the lab and imu scenarios only, not "
                                      "free-living; drop it"),
    (["lab", "--hours", "5"], "--hours applies to the free-living and rest scenarios only, "
                              "not lab; drop it"),
    (["tumble", "--hours", "24"], "--hours applies to the free-living and rest scenarios "
                                  "only, not tumble; drop it"),
    (["rest", "--poses", "4"], "--poses applies to the lab and imu scenarios only, not rest; "
                               "drop it"),
    (["rest", "--units", "counts"], "the rest scenario simulates g or m/s^2; give --units g "
                                    "or m/s^2"),
])
def test_simulate_refuses_options_of_other_scenarios(capsys: pytest.CaptureFixture[str],
                                                     tmp_path: Path, argv: list[str],
                                                     message: str) -> None:
    assert _refusal(capsys, 2, "simulate", *argv, "-o", tmp_path / "s.csv") == message
    assert _listing(tmp_path) == []


def test_height_without_latitude_is_refused(capsys: pytest.CaptureFixture[str],
                                            work: dict[str, Path]) -> None:
    msg = _refusal(capsys, 2, "calibrate", work["x"], "--height", "300")
    assert msg == ("--height only sets the height for --latitude's normal gravity; add "
                   "--latitude, or drop --height")


# ----------------------------------------------------------------- 5. flag ranges
@pytest.mark.parametrize(("argv", "message"), [
    (["--window", "1e9"], "--window must be at most 3600 s, got 1e+09"),
    (["--threshold", "1e300"], "--threshold must be at most 1e+06 raw units, got 1e+300"),
    (["--fs", "1e300"], "--fs must be at most 1e+06 Hz, got 1e+300"),
    (["--threshold", "inf"], "--threshold must be at most 1e+06 raw units, got inf"),
    (["--latitude", "45", "--height", "1e9"],
     "--height must be within -1000..20000 m above the ellipsoid, got 1e+09"),
    (["--latitude", "45", "--height", "nan"],
     "--height must be within -1000..20000 m above the ellipsoid, got nan"),
    # the library's own front doors (unchanged): they name the argument and the rule
    (["--window", "nan"], "`window` must be a positive number of seconds, got nan"),
    (["--window", "-1"], "`window` must be a positive number of seconds, got -1.0"),
    (["--threshold", "-2"], "`threshold` must be a positive number (raw units), got -2.0"),
    (["--min-duration", "-1"], "`min_duration` must be >= 0 s, got -1.0"),
    (["--fs", "nan"], "`fs` must be positive, got nan"),
    (["--gravity", "-1"], "`gravity` must be positive, got -1.0"),
    (["--latitude", "100"], "`latitude` must be within -90..90 degrees, got 100.0"),
    (["--latitude", "nan"], "`latitude` must be within -90..90 degrees, got nan"),
    (["--min-duration", "nan"], "`min_duration` must be >= 0 s, got nan"),
    (["--min-duration", "inf"], "`min_duration` must be >= 0 s, got inf"),
    (["--fs", "-1"], "`fs` must be positive, got -1.0"),
    (["--fs", "inf"], "--fs must be at most 1e+06 Hz, got inf"),
    (["--gravity", "nan"], "`gravity` must be positive, got nan"),
    (["--gravity", "0"], "`gravity` must be positive, got 0.0"),
])
def test_calibrate_flag_ranges(capsys: pytest.CaptureFixture[str], work: dict[str, Path],
                               argv: list[str], message: str) -> None:
    out = work["dir"] / "o.json"
    assert _refusal(capsys, 2, "calibrate", work["x"], "-o", out, *argv) == message
    assert not out.exists()


@pytest.mark.parametrize(("command", "argv", "message"), [
    ("still", ["--window", "1e9"], "--window must be at most 3600 s, got 1e+09"),
    ("still", ["--threshold", "-1"], "`threshold` must be a positive number (raw units), "
                                     "got -1.0"),
    ("apply", ["--fs", "nan"], "`fs` must be positive, got nan"),
    ("apply", ["--fs", "1e300"], "--fs must be at most 1e+06 Hz, got 1e+300"),
])
def test_still_and_apply_flag_ranges(capsys: pytest.CaptureFixture[str], work: dict[str, Path],
                                     command: str, argv: list[str], message: str) -> None:
    out = work["dir"] / "o.csv"
    head = ["apply", work["cal"]] if command == "apply" else [command]
    assert _refusal(capsys, 2, *head, work["x"], "-o", out, *argv) == message
    assert not out.exists()


@pytest.mark.parametrize(("argv", "message"), [
    (["free-living", "--hours", "0"], "--hours must be within 0.01..168 hours, got 0"),
    (["free-living", "--hours", "nan"], "--hours must be within 0.01..168 hours, got nan"),
    (["free-living", "--hours", "inf"], "--hours must be within 0.01..168 hours, got inf"),
    (["lab", "--noise-mg", "-1"], "--noise-mg must be within 0..1000 mg, got -1"),
    (["lab", "--noise-mg", "nan"], "--noise-mg must be within 0..1000 mg, got nan"),
    (["lab", "--seed", "-1"], "--seed must be a whole number >= 0, got -1"),
    (["lab", "--fs", "0"], "--fs must be within 1..10000 Hz, got 0"),
    (["lab", "--fs", "-5"], "--fs must be within 1..10000 Hz, got -5"),
    (["tumble", "--fs", "0.001"], "--fs must be within 1..10000 Hz, got 0.001"),
    (["lab", "--poses", "0"], "--poses must be within 1..10000 poses, got 0"),
    (["lab", "--fs", "1e300"], "--fs must be within 1..10000 Hz, got 1e+300"),
    (["free-living", "--hours", "168", "--fs", "100"],
     "--hours 168 at --fs 100 Hz makes up to 6.05e+07 samples, more than 3.2e+07 (about a "
     "week at 50 Hz); lower either"),
    (["lab", "--poses", "10000", "--fs", "1000"],
     "--poses 10000 at --fs 1000 Hz makes up to 1.1e+08 samples, more than 3.2e+07 (about a "
     "week at 50 Hz); lower either"),
])
def test_simulate_flag_ranges(capsys: pytest.CaptureFixture[str], tmp_path: Path,
                              argv: list[str], message: str) -> None:
    assert _refusal(capsys, 2, "simulate", *argv, "-o", tmp_path / "s.csv") == message
    assert _listing(tmp_path) == []


def test_demo_seed_range(capsys: pytest.CaptureFixture[str]) -> None:
    assert _refusal(capsys, 2, "demo", "--seed", "-1") == \
        "--seed must be a whole number >= 0, got -1"


# ----------------------------------------------------------------- 6. not regular files
@pytest.mark.parametrize("role", ["calibration", "input", "calibrate", "still"])
def test_a_fifo_is_refused_without_blocking(capsys: pytest.CaptureFixture[str],
                                            work: dict[str, Path], role: str) -> None:
    fifo = work["dir"] / "pipe"
    os.mkfifo(fifo)
    out = work["dir"] / "o.csv"
    argv = {"calibration": ["apply", fifo, work["x"], "-o", out],
            "input": ["apply", work["cal"], fifo, "-o", out],
            "calibrate": ["calibrate", fifo], "still": ["still", fifo]}[role]
    msg = _refusal(capsys, 2, *argv)  # opening it would wait for a writer forever
    assert msg == (f"{fifo}: is a named pipe (FIFO), not a regular file; give a file "
                   "(reading from pipes and devices is not supported)")
    assert not out.exists()


def test_a_device_is_refused_as_input_and_as_output(capsys: pytest.CaptureFixture[str],
                                                    work: dict[str, Path]) -> None:
    msg = _refusal(capsys, 2, "calibrate", "/dev/zero")
    assert msg == ("/dev/zero: is a character device, not a regular file; give a file "
                   "(reading from pipes and devices is not supported)")
    msg = _refusal(capsys, 2, "still", work["x"], "-o", "/dev/null")
    assert msg == "/dev/null: is a character device; give a regular file name for the output"
    assert Path("/dev/null").is_char_device()  # renaming onto it would have replaced it


# ----------------------------------------------------------------- 7. killed runs
@pytest.fixture(scope="module")
def big(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A million samples in g: apply takes a second or two to write them as CSV."""
    folder = tmp_path_factory.mktemp("big")
    gen = np.random.default_rng(7)
    acc = gen.normal(0.0, 0.01, (1_000_000, 3)) + np.array([0.0, 0.0, 1.0])
    src = folder / "big.parquet"
    write_table(src, Recording(acc=acc, fs=100.0, time=np.arange(len(acc)) / 100.0))
    return src


ACCELCAL = [sys.executable, "-c", "import sys; from accelcal.cli import main; main(sys.argv[1:])"]


def _start_apply(cal: Path, src: Path, out: Path) -> tuple[subprocess.Popen, Path]:
    """Start `accelcal apply` in a real process; return it once its temporary is growing."""
    proc = subprocess.Popen([*ACCELCAL, "apply", str(cal), str(src),
                             "-o", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        tmp = list(out.parent.glob(f".{out.name}.{proc.pid}-*.tmp"))
        if tmp and tmp[0].stat().st_size > 0:
            return proc, tmp[0]
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.005)
    raise AssertionError("apply wrote no temporary file")


def test_sigterm_and_sigkill_leave_no_temporary_for_long(work: dict[str, Path],
                                                         big: Path) -> None:
    src = big
    out = work["dir"] / "out.csv"
    proc, tmp = _start_apply(work["cal"], src, out)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 128 + signal.SIGTERM, err
    assert err == "accelcal: terminated\n"
    assert not tmp.exists() and not out.exists()

    proc, tmp = _start_apply(work["cal"], src, out)
    proc.kill()
    proc.communicate(timeout=60)
    assert tmp.exists() and not out.exists()  # SIGKILL cannot be caught ...
    done = subprocess.run([*ACCELCAL, "apply", str(work["cal"]), str(work["x"]), "-o",
                           str(out)], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert not tmp.exists()  # ... the next run of the same output removes what it left
    assert _listing(work["dir"]) == ["cal.json", "out.csv", "x.csv"]


LIMITED = [sys.executable, "-c",  # at most 1 MB per file written: writes beyond fail (EFBIG)
           "import resource, signal, sys; signal.signal(signal.SIGXFSZ, signal.SIG_IGN); "
           "resource.setrlimit(resource.RLIMIT_FSIZE, (1_000_000, 1_000_000)); "
           "from accelcal.cli import main; main(sys.argv[1:])"]


@pytest.mark.parametrize("suffix", [".csv", ".parquet", ".npy"])
def test_a_write_that_fails_midway_is_one_line(work: dict[str, Path], big: Path,
                                               suffix: str) -> None:
    src = big
    out = work["dir"] / f"out{suffix}"
    done = subprocess.run([*LIMITED, "apply", str(work["cal"]), str(src), "-o", str(out)],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 2, done.stderr
    assert done.stderr == f"accelcal: error: {out}: cannot write: File too large\n"
    assert _listing(work["dir"]) == ["cal.json", "x.csv"]


def test_only_dead_writers_temporaries_are_removed(tmp_path: Path) -> None:
    gone = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True)
    dead = int(gone.stdout)
    live = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        host = _host()
        names = [f".o.csv.{dead}-{host}.abcd_123.tmp",  # the only stale one of o.csv
                 f".o.csv.{live.pid}-{host}.abcd_123.tmp", f".o.csv.{os.getpid()}-{host}."
                 "abcd_123.tmp", f".o.csv.{dead}-another-machine.abcd_123.tmp",
                 f".o.csv.1.csv.{dead}-{host}.abcd_123.tmp", f".o.csv.{dead}.abcd_123.tmp",
                 "o.csv"]
        for n in names:
            (tmp_path / n).write_text("x", encoding="utf-8")
        removed = remove_stale_temporaries(tmp_path / "o.csv")
    finally:
        live.kill()
        live.wait()
    assert removed == [tmp_path / names[0]]
    assert _listing(tmp_path) == sorted(names[1:])


# ----------------------------------------------------------------- 8. --json
def test_a_refused_calibrate_json_still_prints_json(capsys: pytest.CaptureFixture[str],
                                                    tmp_path: Path) -> None:
    src = tmp_path / "tumble.csv"
    assert run(["simulate", "tumble", "--seed", "3", "-o", str(src)]) == 0
    capsys.readouterr()
    code, out, err = cli_call(capsys, "calibrate", src, "--json")
    assert code == 3
    line = err.strip()
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1
    got = json.loads(out)
    assert got["status"] == "refused"
    assert f"accelcal: error: {got['reason']}" == line
    assert got["periods"] == 6  # the six faces of the tumble
    assert got["model"] == "triangular" and got["input"] == str(src)
    assert got["exit_code"] == 3 and got["raw_units"] == "g" and got["threshold"] > 0


def test_simulate_rest_writes_known_noise(capsys: pytest.CaptureFixture[str],
                                         tmp_path: Path) -> None:
    out, truth = tmp_path / "rest.csv", tmp_path / "noise.json"
    code, stdout, err = cli_call(capsys, "simulate", "rest", "--hours", "0.05", "--fs", "50",
                              "--noise-mg", "2", "--seed", "1", "-o", out, "--truth", truth,
                              "--json")
    assert code == 0, err
    n = round(0.05 * 3600 * 50)
    assert json.loads(stdout) == {"output": str(out), "samples": n, "units": "g", "fs": 50.0,
                                  "duration_s": pytest.approx(n / 50), "still_intervals": 1,
                                  "truth": str(truth)}
    assert json.loads(truth.read_text(encoding="utf-8")) == {
        "units": "g", "fs": 50.0, "noise_density": pytest.approx(0.002 / np.sqrt(50)),
        "bias_instability": 5e-05, "random_walk": 0.0, "up": "+z"}
    rows = np.loadtxt(out, delimiter=",", skiprows=1)
    assert out.read_text(encoding="utf-8").split("\n", 1)[0] == "time,x (g),y (g),z (g)"
    np.testing.assert_allclose(rows[:, 0], np.arange(n) / 50.0, rtol=0, atol=1e-12)
    np.testing.assert_allclose(rows[:, 1:].mean(axis=0), [0, 0, 1], rtol=0, atol=5e-4)
    np.testing.assert_allclose(np.diff(rows[:, 1:], axis=0).std(axis=0) / np.sqrt(2), 0.002,
                               rtol=0.05)  # white noise per sample; the flicker is slow


def test_simulate_and_apply_json(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    sim, truth, out = tmp_path / "s.csv", tmp_path / "t.json", tmp_path / "o.parquet"
    code, stdout, err = cli_call(capsys, "simulate", "lab", "--poses", "1", "--seed", "2", "-o",
                              sim, "--truth", truth, "--json")
    assert code == 0, err
    got = json.loads(stdout)
    n = len(sim.read_text(encoding="utf-8").splitlines()) - 1
    assert got == {"output": str(sim), "samples": n, "units": "g", "fs": 100.0,
                   "duration_s": pytest.approx(n / 100.0), "still_intervals": 1,
                   "truth": str(truth)}
    code, stdout, _ = cli_call(capsys, "simulate", "lab", "--poses", "1", "--seed", "2", "-o",
                            sim)
    assert re.fullmatch(rf"wrote {n} samples \(\d+ s, 1 still interval\) -> {sim}\n", stdout)
    code, stdout, err = cli_call(capsys, "apply", truth, sim, "-o", out, "--json")
    assert code == 0, err
    assert json.loads(stdout) == {"output": str(out), "samples": n, "units": "g",
                                  "raw_units": "g", "time": True}
    assert pq.ParquetFile(out).metadata.num_rows == n


def test_hosts_with_a_long_common_name_keep_apart(tmp_path, monkeypatch):
    """Pods of one deployment share a long hostname start: one must not take the other's
    live temporary for a stale one of its own."""
    import socket

    from accelcal.io import files

    target = tmp_path / "out.json"
    pod = "calibration-worker-deployment-7d9f8c6b5-"
    monkeypatch.setattr(socket, "gethostname", lambda: pod + "xyz12")
    theirs = tmp_path / f"{files._temp_prefix(target, 999_999_999)}abcd1234.tmp"
    theirs.write_text("half")
    monkeypatch.setattr(socket, "gethostname", lambda: pod + "abcde")
    assert remove_stale_temporaries(target) == [] and theirs.exists()
    monkeypatch.setattr(socket, "gethostname", lambda: pod + "xyz12")
    assert remove_stale_temporaries(target) == [theirs] and not theirs.exists()
