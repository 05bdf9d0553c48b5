"""The command line, end to end: `accelcal.cli.run(argv)` in process, plus the console script.

Truth comes from `accelcal simulate` (the truth JSON it writes); limits follow from the
fit's own 1-sigma uncertainties (4.5 sigma: the chance that one of ~9 well-modelled numbers
passes it by noise alone is below 1e-4). Every refusal and bad input must end with its exit
code (3: data cannot support the request, 2: bad usage or input), ONE line on stderr starting
"accelcal: error:", no traceback, no output file (or stray temporary file) and an untouched
input file.
"""

from __future__ import annotations

import csv
import json
import os
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

import accelcal
from accelcal import simulate
from accelcal.cli import run
from accelcal.gravity import normal_gravity
from accelcal.io import write_table
from helpers import cli_call, sha256

K_SIGMA = 4.5
SEED_ROWS = [  # the seed document's four uncalibrated rows (m/s^2)
    [0.686143985, 9.693013241, 0.146230973],
    [0.307313184, -9.555131822, 0.121707371],
    [10.20588166, 0.146627372, 0.293913142],
    [-9.235730337, 0.149835656, -0.153514714],
]


# ---------------------------------------------------------------------------- helpers
def _one_error_line(err: str) -> str:
    """The single stderr line of a refusal; fails on tracebacks, warnings or extra lines."""
    assert "Traceback" not in err, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("accelcal: error: "), err
    return lines[0]


def _listing(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


def _within_sigma(est: np.ndarray, true: np.ndarray, sigma: np.ndarray, what: str) -> None:
    """|est - true| <= K_SIGMA sigma where sigma > 0; equality where the gauge fixes a zero."""
    est, true, sigma = (np.asarray(a, dtype=float) for a in (est, true, sigma))
    free = sigma > 0
    z = np.abs(est - true)[free] / sigma[free]
    assert np.all(z <= K_SIGMA), f"{what}: errors in sigma {np.round(z, 2)}"
    np.testing.assert_allclose(est[~free], true[~free], rtol=0, atol=1e-12, err_msg=what)


def _check_recovers(result: dict, truth: accelcal.Calibration) -> None:
    est = accelcal.Calibration.from_dict(result).canonical()
    tru = truth.canonical()
    u = result["uncertainty"]
    _within_sigma(est.matrix, tru.matrix, np.array(u["matrix"]), "canonical matrix")
    _within_sigma(est.offset, tru.offset, np.array(u["offset"]), "canonical offset")


def _read_csv_rows(path: Path) -> tuple[list[str], np.ndarray]:
    with Path(path).open(newline="", encoding="utf-8") as fh:
        rows = list(csv.reader(fh))
    return rows[0], np.array(rows[1:], dtype=float)


def _still_ranges(periods_csv: Path) -> list[tuple[int, int]]:
    with Path(periods_csv).open(newline="", encoding="utf-8") as fh:
        return [(int(r["start"]), int(r["stop"])) for r in csv.DictReader(fh)]


# ---------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def lab(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A 16-pose lab session in g (x.csv), its truth, its calibration and still periods."""
    d = tmp_path_factory.mktemp("lab")
    x, truth, cal, periods = d / "x.csv", d / "t.json", d / "cal.json", d / "periods.csv"
    assert run(["simulate", "lab", "-o", str(x), "--truth", str(truth), "--seed", "1",
                "--poses", "16"]) == 0
    assert run(["calibrate", str(x), "-o", str(cal)]) == 0
    assert run(["still", str(x), "-o", str(periods)]) == 0
    return {"dir": d, "x": x, "truth": truth, "cal": cal, "periods": periods}


@pytest.fixture
def work(tmp_path: Path, lab: dict[str, Path]) -> dict[str, Path]:
    """A private copy of the lab files plus an empty output folder."""
    for name in ("x.csv", "cal.json"):
        shutil.copy(lab["dir"] / name, tmp_path / name)
    out = tmp_path / "out"
    out.mkdir()
    return {"x": tmp_path / "x.csv", "cal": tmp_path / "cal.json", "out": out}


def _calibrate_json(capsys: pytest.CaptureFixture[str], path: Path, *opts: str) -> dict:
    code, out, err = cli_call(capsys, "calibrate", path, "--json", *opts)
    assert code == 0, err
    return json.loads(out)


# ---------------------------------------------------------------------------- demo
@pytest.mark.parametrize("units", ["g", "counts"])
def test_demo_prints_truth_vs_estimate(capsys: pytest.CaptureFixture[str], units: str) -> None:
    argv = ["demo"] if units == "g" else ["demo", "--units", "counts"]
    code, out, err = cli_call(capsys, *argv)
    assert code == 0, err
    assert "true vs estimated" in out
    assert f"raw units {units}" in out
    for name in ("R_xx", "R_xy", "R_xz", "R_yy", "R_yz", "R_zz", "b_x", "b_y", "b_z"):
        assert name in out
    # one "(z sigma)" per parameter, each an honest error/sigma ratio
    ratios = [float(v) for v in re.findall(r"\(\s*(-?\d+(?:\.\d+)?) sigma\)", out)]
    assert len(ratios) == 9, out
    assert max(abs(r) for r in ratios) <= K_SIGMA


# ---------------------------------------------------------------------------- calibrate
def test_calibrate_recovers_the_simulated_truth(lab: dict[str, Path]) -> None:
    result = json.loads(lab["cal"].read_text(encoding="utf-8"))
    cal = accelcal.Calibration.load(lab["cal"])
    truth = accelcal.Calibration.load(lab["truth"])
    assert cal.model == "triangular"
    assert result["fit"]["status"] == "ok"
    _check_recovers(result, truth)
    prov = result["provenance"]
    assert prov["sha256"] == sha256(lab["x"])
    assert prov["input"] == str(lab["x"])


def test_calibrate_json_prints_one_object(capsys: pytest.CaptureFixture[str],
                                          work: dict[str, Path]) -> None:
    out_file = work["out"] / "c.json"
    code, out, err = cli_call(capsys, "calibrate", work["x"], "--json", "-o", out_file)
    assert code == 0, err
    printed = json.loads(out)  # the whole of stdout is one JSON object
    assert isinstance(printed, dict)
    assert printed["fit"]["status"] == "ok"
    assert printed["model"] == "triangular"
    assert json.loads(out_file.read_text(encoding="utf-8")) == printed
    assert _listing(work["out"]) == ["c.json"]


def test_calibrate_text_summary(capsys: pytest.CaptureFixture[str], lab: dict[str, Path]) -> None:
    code, out, err = cli_call(capsys, "calibrate", lab["x"])
    assert code == 0, err
    assert "triangular" in out
    assert "ok" in out
    assert "M =" in out and "B =" in out


@pytest.mark.parametrize("model", ["gain", "sphere"])
def test_calibrate_reduced_models(capsys: pytest.CaptureFixture[str], lab: dict[str, Path],
                                  model: str) -> None:
    base = json.loads(lab["cal"].read_text(encoding="utf-8"))
    d = _calibrate_json(capsys, lab["x"], "--model", model)
    m = np.array(d["matrix"])
    assert d["model"] == model
    assert d["fit"]["status"] == "ok"
    np.testing.assert_array_equal(m - np.diag(np.diag(m)), 0.0)  # no cross terms
    if model == "sphere":
        np.testing.assert_allclose(np.diag(m), m[0, 0], rtol=1e-12)  # one common gain
    # the simulated sensor has ~1 deg non-orthogonality: a reduced model leaves it behind
    assert d["fit"]["rms_after_mg"] > 3 * base["fit"]["rms_after_mg"]


def test_calibrate_newton_agrees_with_lm(capsys: pytest.CaptureFixture[str],
                                         lab: dict[str, Path]) -> None:
    lm = json.loads(lab["cal"].read_text(encoding="utf-8"))
    nt = _calibrate_json(capsys, lab["x"], "--solver", "newton")
    assert nt["fit"]["solver"] == "newton"
    assert nt["fit"]["status"] == "ok"
    u = lm["uncertainty"]
    for key in ("matrix", "offset"):
        diff = np.abs(np.array(nt[key]) - np.array(lm[key]))
        assert np.all(diff <= 0.1 * np.array(u[key]) + 1e-12), key


@pytest.mark.parametrize(
    ("opts", "units", "gravity"),
    [
        (["--units", "m/s^2"], "m/s^2", 9.80665),
        (["--units", "m/s^2", "--gravity", "9.81"], "m/s^2", 9.81),
        (["--latitude", "45"], "g", normal_gravity(45.0, 0.0) / 9.80665),
        (["--units", "m/s^2", "--latitude", "45"], "m/s^2", normal_gravity(45.0, 0.0)),
    ],
)
def test_calibrate_units_and_gravity(capsys: pytest.CaptureFixture[str], lab: dict[str, Path],
                                     opts: list[str], units: str, gravity: float) -> None:
    base = json.loads(lab["cal"].read_text(encoding="utf-8"))
    d = _calibrate_json(capsys, lab["x"], *opts)
    assert d["units"] == units
    assert d["gravity"] == pytest.approx(gravity, rel=1e-12)
    # still data fix M and B up to the scale of g: the calibration scales with it
    k = gravity / base["gravity"]
    for key in ("matrix", "offset"):
        scaled = np.array(d[key]) / k
        sigma = np.array(base["uncertainty"][key])
        assert np.all(np.abs(scaled - np.array(base[key])) <= 0.05 * sigma + 1e-12), key
    # the calibrated norm is the requested gravity
    cal = accelcal.Calibration.from_dict(d)
    ranges = _still_ranges(lab["periods"])
    _, rows = _read_csv_rows(lab["x"])
    a, b = ranges[0]
    norm = np.linalg.norm(cal.apply(rows[a:b, 1:4]).mean(axis=0))
    assert norm == pytest.approx(gravity, rel=2e-3)


def test_latitude_45_is_the_wgs84_value(capsys: pytest.CaptureFixture[str],
                                       lab: dict[str, Path]) -> None:
    d = _calibrate_json(capsys, lab["x"], "--units", "m/s^2", "--latitude", "45")
    assert d["gravity"] == pytest.approx(9.806199, abs=2e-6)  # normal gravity at 45 deg


def test_gravity_and_latitude_together_are_refused(capsys: pytest.CaptureFixture[str],
                                                   work: dict[str, Path]) -> None:
    out = work["out"] / "c.json"
    code, _, err = cli_call(capsys, "calibrate", work["x"], "--gravity", "9.8", "--latitude", "3",
                         "-o", out)
    assert code == 2
    assert "--latitude" in _one_error_line(err)
    assert _listing(work["out"]) == []


def test_calibrate_points_from_period_means(capsys: pytest.CaptureFixture[str],
                                           lab: dict[str, Path], tmp_path: Path) -> None:
    """Rows of averaged readings (--points) give the truth back too."""
    with lab["periods"].open(newline="", encoding="utf-8") as fh:
        means = [[r["mean_x"], r["mean_y"], r["mean_z"]] for r in csv.DictReader(fh)]
    pts = tmp_path / "pts.csv"
    pts.write_text("x,y,z\n" + "".join(",".join(m) + "\n" for m in means), encoding="utf-8")
    d = _calibrate_json(capsys, pts, "--points")
    assert d["fit"]["n_periods"] == len(means)
    _check_recovers(d, accelcal.Calibration.load(lab["truth"]))


# ---------------------------------------------------------------------------- counts
def test_counts_session_calibrates(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    x, truth = tmp_path / "c.csv", tmp_path / "t.json"
    code, _, err = cli_call(capsys, "simulate", "lab", "--units", "counts", "-o", x, "--truth",
                         truth, "--seed", "2", "--poses", "16")
    assert code == 0, err
    _, rows = _read_csv_rows(x)
    raw = rows[:, 1:4]
    np.testing.assert_array_equal(raw, np.round(raw))  # whole counts
    assert np.all(np.abs(np.median(raw, axis=0) - 32768) < 4096)  # about a 32768 centre
    d = _calibrate_json(capsys, x)
    assert d["fit"]["status"] == "ok"
    assert d["units"] == "g"
    true_cal = accelcal.Calibration.load(truth)
    _check_recovers(d, true_cal)
    centre = accelcal.Calibration.from_dict(d).centre
    assert np.all(np.abs(centre - 32768) < 1000)
    # noise 16 counts per sample, ~560 samples per pose, 16 poses: the centre is known to
    # well under a count (1 sigma ~0.3); 2 counts is a loose bound
    np.testing.assert_allclose(centre, true_cal.centre, rtol=0, atol=2.0)


# ---------------------------------------------------------------------------- apply
@pytest.mark.parametrize("suffix", [".csv", ".parquet"])
def test_apply_calibrates_every_row(capsys: pytest.CaptureFixture[str], work: dict[str, Path],
                                    lab: dict[str, Path], suffix: str) -> None:
    before = sha256(work["x"])
    out = work["out"] / f"out{suffix}"
    code, stdout, err = cli_call(capsys, "apply", work["cal"], work["x"], "-o", out)
    assert code == 0, err
    assert sha256(work["x"]) == before
    assert _listing(work["out"]) == [out.name]
    _, rows = _read_csv_rows(work["x"])
    if suffix == ".csv":
        out_names, got = _read_csv_rows(out)
    else:
        table = pq.read_table(out)
        out_names = table.column_names
        got = np.column_stack([table.column(n).to_numpy() for n in ("time", "x", "y", "z")])
    assert out_names[:4] == ["time", "x", "y", "z"]
    assert got.shape[0] == rows.shape[0]
    assert f"{rows.shape[0]} samples" in stdout
    np.testing.assert_array_equal(got[:, 0], rows[:, 0])  # time kept, exactly
    f = got[:, 1:4]
    # still samples: calibrated norms are 1 g (per period to the fit's 0.1 mg level)
    ranges = _still_ranges(lab["periods"])
    assert len(ranges) == 16
    for a, b in ranges:
        assert np.linalg.norm(f[a:b].mean(axis=0)) == pytest.approx(1.0, abs=1e-3)
        per_sample = np.abs(np.linalg.norm(f[a:b], axis=1) - 1.0)
        assert np.median(per_sample) < 0.02  # 4 mg noise per axis
    cal = accelcal.Calibration.load(work["cal"])
    np.testing.assert_allclose(f, cal.apply(rows[:, 1:4]), rtol=0, atol=1e-12)


def test_options_may_stand_between_the_positional_arguments(
        capsys: pytest.CaptureFixture[str], work: dict[str, Path]) -> None:
    """`apply CAL -o OUT INPUT` and `apply CAL --json INPUT -o OUT` read as `apply CAL INPUT
    -o OUT` (argparse's intermixed parsing), the same file either way."""
    a, b = work["out"] / "a.csv", work["out"] / "b.csv"
    code, _, err = cli_call(capsys, "apply", work["cal"], "-o", a, work["x"])
    assert code == 0, err
    code, stdout, err = cli_call(capsys, "apply", work["cal"], "--json", work["x"], "-o", b)
    assert code == 0, err
    assert json.loads(stdout)["output"] == str(b)
    assert a.read_bytes() == b.read_bytes()


def test_apply_with_a_bare_matrix_and_offset(capsys: pytest.CaptureFixture[str],
                                             work: dict[str, Path]) -> None:
    full = json.loads(work["cal"].read_text(encoding="utf-8"))
    bare = work["x"].parent / "bare.json"
    bare.write_text(json.dumps({"matrix": full["matrix"], "offset": full["offset"]}),
                    encoding="utf-8")
    a, b = work["out"] / "a.csv", work["out"] / "b.csv"
    assert cli_call(capsys, "apply", work["cal"], work["x"], "-o", a)[0] == 0
    code, _, err = cli_call(capsys, "apply", bare, work["x"], "-o", b)
    assert code == 0, err
    np.testing.assert_array_equal(_read_csv_rows(a)[1], _read_csv_rows(b)[1])


@pytest.mark.parametrize("spelling", ["same", "dotted", "symlink"])
def test_apply_refuses_to_overwrite_its_input(capsys: pytest.CaptureFixture[str],
                                              work: dict[str, Path], spelling: str) -> None:
    x = work["x"]
    before = sha256(x)
    target = {"same": x, "dotted": x.parent / "out" / ".." / x.name}.get(spelling)
    if target is None:
        target = x.parent / "link.csv"
        target.symlink_to(x)
    code, _, err = cli_call(capsys, "apply", work["cal"], x, "-o", target)
    assert code == 2
    assert "overwrite" in _one_error_line(err)
    assert sha256(x) == before
    assert not [p for p in x.parent.rglob(".*.tmp")]


def test_apply_failure_midway_leaves_nothing(capsys: pytest.CaptureFixture[str],
                                            work: dict[str, Path]) -> None:
    """Text deep in the file: the writer is already open when the error comes."""
    names, rows = _read_csv_rows(work["x"])
    bad = work["x"].parent / "bad.csv"
    lines = [",".join(names)] + [",".join(repr(float(v)) for v in r) for r in rows[:3000]]
    lines[2500] = "25.0,abc,0,0"
    bad.write_text("\n".join(lines) + "\n", encoding="utf-8")
    before = sha256(bad)
    keep = work["out"] / "out.csv"
    keep.write_text("keep me\n", encoding="utf-8")
    code, _, err = cli_call(capsys, "apply", work["cal"], bad, "-o", keep)
    assert code == 2
    assert "'abc'" in _one_error_line(err)
    assert keep.read_text(encoding="utf-8") == "keep me\n"  # the old target is untouched
    assert _listing(work["out"]) == ["out.csv"]
    assert sha256(bad) == before


# ---------------------------------------------------------------------------- still
def test_still_prints_the_periods(capsys: pytest.CaptureFixture[str],
                                  lab: dict[str, Path]) -> None:
    code, out, err = cli_call(capsys, "still", lab["x"])
    assert code == 0, err
    assert "16 still periods" in out
    assert len(out.strip().splitlines()) >= 16


def test_still_json_and_table_agree(capsys: pytest.CaptureFixture[str], lab: dict[str, Path],
                                    tmp_path: Path) -> None:
    code, out, err = cli_call(capsys, "still", lab["x"], "--json")
    assert code == 0, err
    d = json.loads(out)
    assert d["threshold"] > 0
    periods = d["periods"]
    assert len(periods) == 16
    assert all(p["n"] >= 200 for p in periods)  # min duration 2 s at 100 Hz
    means = np.array([[p["mean_x"], p["mean_y"], p["mean_z"]] for p in periods])
    assert np.all(np.abs(np.linalg.norm(means, axis=1) - 1.0) < 0.15)  # raw, about 1 g
    table = tmp_path / "periods.csv"
    assert cli_call(capsys, "still", lab["x"], "-o", table)[0] == 0
    with table.open(newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    assert [int(r["start"]) for r in rows] == [p["start"] for p in periods]
    np.testing.assert_allclose([float(r["mean_x"]) for r in rows], means[:, 0], rtol=1e-12)


def test_still_on_free_living_data(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    x = tmp_path / "fl.csv"
    code, out, err = cli_call(capsys, "simulate", "free-living", "--hours", "0.5", "-o", x,
                           "--seed", "4", "--fs", "25")
    assert code == 0, err
    code, out, err = cli_call(capsys, "still", x, "--json", "--window", "10")
    assert code == 0, err
    periods = json.loads(out)["periods"]
    assert periods
    assert all(p["t_start"] >= 1.7e9 for p in periods)  # epoch times kept


# ---------------------------------------------------------------------------- refusals (3)
def _refused(capsys: pytest.CaptureFixture[str], src: Path, *opts: object) -> str:
    before = sha256(src)
    out = src.parent / "refused.json"
    code, _, err = cli_call(capsys, "calibrate", src, "-o", out, *opts)
    assert code == 3, err
    assert not out.exists()
    assert not list(src.parent.glob(".*.tmp"))
    assert sha256(src) == before
    return _one_error_line(err)


def test_refuses_the_seeds_four_rows(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    src = tmp_path / "seed.csv"
    src.write_text("x,y,z\n" + "".join(",".join(map(str, r)) + "\n" for r in SEED_ROWS),
                   encoding="utf-8")
    msg = _refused(capsys, src, "--points", "--units", "m/s^2")
    # no other model is named: none fits four poses without a +z/-z one (README, exit codes)
    assert msg == ("accelcal: error: 4 still periods cannot determine the 9 parameters of the "
                   "triangular model (no pose has +z/-z up): add poses between the axes (at "
                   "least 9 well-spread orientations)")


def test_refuses_poses_all_near_z(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    rng = np.random.default_rng(7)
    dirs = np.tile([[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]], (6, 1)) + rng.normal(0, 0.08, (12, 3))
    assert np.all(np.abs(dirs[:, 2]) / np.linalg.norm(dirs, axis=1) > np.cos(np.deg2rad(20)))
    sim = simulate.lab_session(simulate.random_sensor("g", rng=rng), directions=dirs, rng=rng)
    src = tmp_path / "zz.csv"
    write_table(src, sim.recording)
    msg = _refused(capsys, src)
    assert "--model" in msg
    assert re.search(r"[+-]x\b|\bX and Y\b", msg)  # says which directions are missing


def test_refuses_triangular_on_a_tumble(capsys: pytest.CaptureFixture[str],
                                        tmp_path: Path) -> None:
    src = tmp_path / "tumble.csv"
    assert cli_call(capsys, "simulate", "tumble", "-o", src, "--seed", "3")[0] == 0
    assert "--model gain" in _refused(capsys, src)


def test_refuses_full_model_without_poses(capsys: pytest.CaptureFixture[str],
                                          work: dict[str, Path]) -> None:
    assert "pose" in _refused(capsys, work["x"], "--model", "full")


def test_too_short_for_still_windows_names_points(capsys: pytest.CaptureFixture[str],
                                                  tmp_path: Path) -> None:
    src = tmp_path / "five.csv"
    src.write_text("time,x,y,z\n" + "".join(f"{i / 100},1,0,0\n" for i in range(5)),
                   encoding="utf-8")
    assert "--points" in _refused(capsys, src)


# ---------------------------------------------------------------------------- bad input (2)
BAD_TABLES = {
    "empty": ("", "empty"),
    "header_only": ("time,x,y,z\n", "header"),
    "nan": ("time,x,y,z\n0,1,0,0\n0.01,nan,0,0\n0.02,1,0,0\n", "NaN"),
    "inf": ("time,x,y,z\n0,1,0,0\n0.01,0,inf,0\n0.02,1,0,0\n", "infinite"),
    "text": ("time,x,y,z\n0,1,0,0\n0.01,1,zero,0\n0.02,1,0,0\n", "'zero'"),
    "one_column": ("x\n1\n2\n3\n", "one column"),
    "unknown_names": ("a,b,c\n1,2,3\n4,5,6\n", "--columns"),
    "time_back": ("time,x,y,z\n0,1,0,0\n0.02,1,0,0\n0.01,1,0,0\n", "time"),
}
COMMANDS = ["calibrate", "still", "apply"]


def _argv(command: str, cal: Path, src: object, out: Path) -> list[object]:
    if command == "apply":
        return ["apply", cal, src, "-o", out / "o.csv"]
    suffix = ".json" if command == "calibrate" else ".csv"
    return [command, src, "-o", out / f"o{suffix}"]


@pytest.mark.parametrize("command", COMMANDS)
@pytest.mark.parametrize("case", sorted(BAD_TABLES))
def test_bad_tables(capsys: pytest.CaptureFixture[str], work: dict[str, Path], case: str,
                    command: str) -> None:
    text, needle = BAD_TABLES[case]
    src = work["x"].parent / f"{case}.csv"
    src.write_text(text, encoding="utf-8")
    before = sha256(src)
    code, _, err = cli_call(capsys, *_argv(command, work["cal"], src, work["out"]))
    assert code == 2, err
    msg = _one_error_line(err)
    assert needle in msg
    assert src.name in msg  # names the file
    assert _listing(work["out"]) == []
    assert sha256(src) == before


@pytest.mark.parametrize("command", COMMANDS)
@pytest.mark.parametrize(("case", "needle"), [("directory", "directory"),
                                              ("missing", "no such file")])
def test_input_that_is_not_a_file(capsys: pytest.CaptureFixture[str], work: dict[str, Path],
                                  command: str, case: str, needle: str) -> None:
    src = work["x"].parent / case
    if case == "directory":
        src.mkdir()
    code, _, err = cli_call(capsys, *_argv(command, work["cal"], src, work["out"]))
    assert code == 2
    assert needle in _one_error_line(err)
    assert _listing(work["out"]) == []


@pytest.mark.parametrize("command", [*COMMANDS, "simulate"])
@pytest.mark.parametrize("where", ["missing_folder", "parent_is_a_file"])
def test_unwritable_output(capsys: pytest.CaptureFixture[str], work: dict[str, Path],
                           command: str, where: str) -> None:
    folder = work["out"] / "nowhere" if where == "missing_folder" else work["cal"]
    before = {p: sha256(p) for p in (work["x"], work["cal"])}
    if command == "simulate":
        argv: list[object] = ["simulate", "lab", "--poses", "4", "-o", folder / "s.csv"]
    else:
        argv = _argv(command, work["cal"], work["x"], folder)
    code, _, err = cli_call(capsys, *argv)
    assert code == 2
    msg = _one_error_line(err)
    assert "does not exist" in msg or "cannot write" in msg
    assert _listing(work["out"]) == []
    assert not list(work["x"].parent.glob(".*.tmp"))
    assert {p: sha256(p) for p in before} == before


@pytest.mark.skipif(not hasattr(os, "geteuid") or os.geteuid() == 0,
                    reason="root writes into read-only folders")
def test_read_only_output_folder(capsys: pytest.CaptureFixture[str],
                                 work: dict[str, Path]) -> None:
    ro = work["out"] / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        code, _, err = cli_call(capsys, "apply", work["cal"], work["x"], "-o", ro / "o.csv")
        assert code == 2
        assert "cannot write" in _one_error_line(err)
        assert _listing(ro) == []
    finally:
        ro.chmod(0o755)


def test_unknown_output_format(capsys: pytest.CaptureFixture[str], work: dict[str, Path]) -> None:
    code, _, err = cli_call(capsys, "apply", work["cal"], work["x"], "-o", work["out"] / "o.xlsx")
    assert code == 2
    assert ".parquet" in _one_error_line(err)
    assert _listing(work["out"]) == []


@pytest.mark.parametrize(("command", "columns", "needle"), [
    ("calibrate", "x,y", "--columns"),
    ("calibrate", "x,,z", "--columns"),
    ("calibrate", "x,y,z,time,temperature,pose", "at most five"),
    ("calibrate", "a,b,c", "'a'"),
    ("calibrate", "x,x,x", "two roles"),
    ("still", "x,y,q", "'q'"),
    ("apply", "x,y", "--columns"),
    ("apply", "z,y,nope", "'nope'"),
])
def test_bad_columns(capsys: pytest.CaptureFixture[str], work: dict[str, Path], command: str,
                     columns: str, needle: str) -> None:
    text = work["x"].read_text()  # plain x,y,z names, so that the cases below mean what they say
    work["x"].write_text(text.replace("x (g),y (g),z (g)", "x,y,z", 1))
    before = sha256(work["x"])
    argv = _argv(command, work["cal"], work["x"], work["out"])
    code, _, err = cli_call(capsys, *argv, "--columns", columns)
    assert code == 2
    assert needle in _one_error_line(err)
    assert _listing(work["out"]) == []
    assert sha256(work["x"]) == before


@pytest.mark.parametrize(("content", "needle"), [
    ("this is not json {", "JSON"),
    ('{"offset": [0, 0, 0]}', "matrix"),
    ('{"matrix": [[1, 0, 0], [0, 1, 0], [0, 0, 1]]}', "offset"),
    ("[1, 2, 3]", "matrix"),
    ('{"matrix": [[0, 0, 0], [0, 0, 0], [0, 0, 0]], "offset": [0, 0, 0]}', "singular"),
    ('{"matrix": [[1, 0], [0, 1]], "offset": [0, 0, 0]}', "matrix"),
    (None, "no such file"),
])
def test_bad_calibration_file(capsys: pytest.CaptureFixture[str], work: dict[str, Path],
                              content: str | None, needle: str) -> None:
    cal = work["x"].parent / "bad.json"
    if content is not None:
        cal.write_text(content, encoding="utf-8")
    before = sha256(work["x"])
    code, _, err = cli_call(capsys, "apply", cal, work["x"], "-o", work["out"] / "o.csv")
    assert code == 2
    assert needle in _one_error_line(err)
    assert _listing(work["out"]) == []
    assert sha256(work["x"]) == before


@pytest.mark.parametrize("argv", [
    [],
    ["calibrate"],
    ["calibrate", "x.csv", "--model", "bogus"],
    ["apply", "cal.json", "x.csv"],  # -o is required
    ["simulate", "moon", "-o", "x.csv"],
])
def test_usage_errors_exit_2(capsys: pytest.CaptureFixture[str], argv: list[str]) -> None:
    code, _, err = cli_call(capsys, *argv)
    assert code == 2
    assert "Traceback" not in err
    assert "usage" in err


# ---------------------------------------------------------------------------- real data
def test_xsens_recording(capsys: pytest.CaptureFixture[str], realdata: Path) -> None:
    src = realdata / "imu_tk" / "xsens_acc.mat"
    if not src.is_file():
        pytest.skip(f"{src} is absent")
    d = _calibrate_json(capsys, src, "--units", "m/s^2", "--gravity", "9.81744")
    assert d["fit"]["status"] == "ok"
    assert d["fit"]["rms_after_mg"] < 0.5
    m, b = np.array(d["matrix"]), np.array(d["offset"])
    centre = -np.linalg.solve(m, b)
    np.testing.assert_allclose(centre, [33123, 33276, 32360], rtol=0, atol=10)  # datasheet


# ---------------------------------------------------------------------------- console script
def _script() -> str:
    exe = shutil.which("accelcal")
    if exe is None:
        pytest.skip("the accelcal console script is not installed")
    return exe


def test_console_script(lab: dict[str, Path]) -> None:
    exe = _script()
    version = subprocess.run([exe, "--version"], capture_output=True, text=True, timeout=60)
    assert version.returncode == 0
    assert accelcal.__version__ in version.stdout
    assert re.fullmatch(r"accelcal \S+ \(kernels: (compiled C|numpy; .+)\)\n", version.stdout)
    done = subprocess.run([exe, "still", str(lab["x"]), "--json"], capture_output=True,
                          text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert len(json.loads(done.stdout)["periods"]) == 16
    assert done.stderr == ""  # quiet in pipes: no progress bar


def test_console_script_bad_input_exits_cleanly(tmp_path: Path) -> None:
    """A bad header must give exit 2 and one line every time, also as a real process.

    The process exits right after pyarrow parsed the file's head; a pyarrow thread-pool
    shutdown race (apache/arrow#34314) can turn that into SIGABRT ("terminate called
    without an active exception", exit 134) unless the head is parsed without threads.
    """
    exe = _script()
    src = tmp_path / "header.csv"
    src.write_text("time,x,y,z\n", encoding="utf-8")
    for i in range(20):  # the race hits ~1 run in 4: 20 clean runs make it unlikely
        command = ("still", "calibrate")[i % 2]
        done = subprocess.run([exe, command, str(src)], capture_output=True, text=True,
                              timeout=60)
        assert done.returncode == 2, done.stderr
        assert _one_error_line(done.stderr)
