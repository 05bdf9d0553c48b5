"""What a command-line user meets: flags taken only as spelled, flags (never the library's
Python keywords) in every text the commands show or write, and `--json` on every command
that reports something, refusals included."""

from __future__ import annotations

import argparse
import dataclasses
import io
import json
import re
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

import accelcal
from accelcal._errors import AccelcalWarning, InsufficientDataError, Notice
from accelcal._hints import Hint, hinted
from accelcal.cli import _main, run
from accelcal.cli._flags import FLAGS
from accelcal.io import read
from accelcal.model import Calibration
from helpers import cli_call, local_client

pl = pytest.importorskip("polars")


def _parsers(p: argparse.ArgumentParser, name: str = "accelcal"):
    """(name, parser) of `p` and of every sub-parser below it, nested ones too."""
    yield name, p
    for action in p._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub, child in action.choices.items():
                yield from _parsers(child, f"{name} {sub}")


# ---------------------------------------------------------------------------- parsers
def test_no_parser_takes_abbreviated_flags() -> None:
    found = dict(_parsers(_main._parser()))
    assert {f"accelcal {c}" for c in _main._COMMANDS} | {"accelcal", "accelcal demo"} <= set(found)
    assert [n for n, p in found.items() if p.allow_abbrev] == []


def test_a_nested_sub_parser_takes_no_abbreviations_either() -> None:
    top = _main._parser()
    cmd = next(p for n, p in _parsers(top) if n == "accelcal still")
    nested = cmd.add_subparsers().add_parser("inner")  # as a command with sub-commands
    assert nested.allow_abbrev is False


@pytest.mark.parametrize("argv, flag", [
    (["calibrate", "x.csv", "--min-dur", "3"], "--min-dur"),
    (["batch", "x.csv", "--out", "o", "--ggir-c", "t.csv"], "--ggir-c"),
    (["still", "x.csv", "--thresh", "0.01"], "--thresh"),
    (["--vers"], "--vers"),
])
def test_an_abbreviated_flag_is_refused(capsys: pytest.CaptureFixture[str], argv: list[str],
                                        flag: str) -> None:
    code, out, err = cli_call(capsys, *argv)
    assert code == 2 and out == ""
    assert f"unrecognized arguments: {flag}" in err


# ---------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def files(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A lab session (16 poses), one of 5 poses (too few for the default model: its refusal
    names another model), the calibration of the first and a live stream of the second."""
    d = tmp_path_factory.mktemp("faces")
    out = {"lab": d / "lab.csv", "few": d / "few.csv", "cal": d / "cal.json",
           "stream": d / "stream.csv"}
    assert run(["simulate", "lab", "--poses", "16", "--seed", "5", "-o", str(out["lab"])]) == 0
    assert run(["simulate", "lab", "--poses", "5", "--seed", "4", "-o", str(out["few"])]) == 0
    assert run(["calibrate", str(out["lab"]), "-o", str(out["cal"])]) == 0
    rec = read(out["few"])
    rows = np.column_stack([rec.time, rec.acc])
    out["stream"].write_text("\n".join(",".join(f"{v:.9g}" for v in r) for r in rows) + "\n")
    return out


@pytest.fixture(scope="module")
def client():
    pytest.importorskip("distributed")
    with local_client(1) as c:
        yield c


def _live(capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch, stream: Path,
          *opts: str) -> tuple[int, str, str]:
    monkeypatch.setattr(sys, "stdin", io.StringIO(stream.read_text()))
    return cli_call(capsys, "live", "-", *opts)


# ---------------------------------------------------------------------------- 2. flags
_KEYWORD = re.compile(r"(?<![\w.-])(" + "|".join(FLAGS) + r")=")


def _keywords(text: str) -> list[str]:
    """The Python keyword notation (``model=``, ``threshold=``) of flagged parameters."""
    return [m.group(0) for m in _KEYWORD.finditer(text)]


def test_the_library_writes_keywords_the_command_line_flags() -> None:
    """The premise of the tests below: the Python API speaks in keywords, and says so."""
    from accelcal import calibrate
    from accelcal.export import export

    with pytest.raises(InsufficientDataError) as refusal:
        calibrate(np.tile([0.0, 0.0, 1.0], (6000, 1)), fs=100.0, threshold=1e-9)
    assert "threshold=" in str(refusal.value)
    cal = Calibration(np.eye(3), np.zeros(3), units="g", raw_units="g")
    with pytest.raises(InsufficientDataError, match=r"\(noise=\.\.\.\)"):
        export(cal, "kalibr")


def test_batch_console_summary_and_json_say_flags(capsys, files, client, tmp_path) -> None:
    out = tmp_path / "out"
    argv = ["batch", files["few"], files["lab"], "--out", out, "--scheduler",
            client.scheduler.address]
    code, stdout, err = cli_call(capsys, *argv, "--threshold", "1e-5")  # none still
    assert code == 4
    assert "give --threshold RAW (raw units) or a shorter --min-duration SECONDS" in err
    summary = pl.read_parquet(out / "summary.parquet")
    texts = [t for c in ("message", "reason", "warnings") for t in summary[c].to_list() if t]
    assert len(texts) >= 4 and all("--threshold RAW" in t for t in texts[:2])
    assert _keywords(stdout + err + (out / "summary.csv").read_text() + " ".join(texts)) == []
    code, stdout, err = cli_call(capsys, *argv, "--json")  # the few poses: another model
    assert code == 4
    got = json.loads(stdout)
    few = next(r for r in got["rows"] if r["file"] == str(files["few"]))
    assert few["verdict"] == "refused" and "or use --model sphere" in few["message"]
    assert _keywords(stdout + err + (out / "summary.csv").read_text()) == []
    # the records stay the library's: a Python reader of them meets keywords
    record = json.loads((out / "few.refused.json").read_text())["batch"]
    assert "model='sphere'" in record["message"]


def test_live_screen_and_result_say_flags(capsys, monkeypatch, files, tmp_path) -> None:
    code, out, err = _live(capsys, monkeypatch, files["stream"], "--fs", "100")
    assert code == 3  # five poses: refused at the end too
    assert "not yet:" in err and "or use --model sphere" in err
    assert _keywords(out + err) == []


def test_export_comments_and_json_say_flags(capsys, files, tmp_path) -> None:
    k = tmp_path / "imu.yaml"
    code, out, err = cli_call(capsys, "export", files["cal"], "--format", "kalibr", "-o", k)
    assert code == 3 and not k.exists()  # no noise: kalibr could not load the file
    assert "give it (--noise NOISE.json)" in err
    noise = tmp_path / "noise.json"  # both sensors' readings, no ROS topic
    axis = {"noise_density": 1e-3, "random_walk": 2e-5,
            "readings": {"random_walk": {"value": 2e-5, "reason": None}}}
    gyro = {"noise_density": 2e-4, "random_walk": 3e-6,
            "readings": {"random_walk": {"value": 3e-6, "reason": None}}}
    noise.write_text(json.dumps({  # as `accelcal noise --json` writes it
        "units": "m/s^2", "fs": 200.0, "axes": dict.fromkeys("xyz", axis),
        "gyroscope": {"units": "rad/s", "axes": dict.fromkeys("xyz", gyro)}}))
    code, out2, err2 = cli_call(capsys, "export", files["cal"], "--format", "kalibr", "-o", k,
                                "--noise", noise)
    assert code == 0
    comments = " ".join(line.lstrip("# ") for line in k.read_text().splitlines())
    assert "give --rostopic TOPIC the Imu topic" in comments  # wrapped lines joined
    code, shown, err3 = cli_call(capsys, "export", files["cal"], "--format", "kalibr", "--json",
                                 "--noise", noise)
    assert code == 0
    got = json.loads(shown)
    assert any("--rostopic TOPIC" in w for w in got["warnings"])
    assert _keywords(out + err + out2 + err2 + k.read_text() + shown + err3 + got["text"]) == []


def test_calibrate_report_still_noise_plan_say_flags(capsys, files, tmp_path) -> None:
    seen = []
    for argv in (["calibrate", files["few"]], ["calibrate", files["few"], "--json"],
                 ["calibrate", files["lab"], "--threshold", "1e-5", "--json"],
                 ["report", files["few"], "-o", tmp_path / "r.html", "--json"],
                 ["noise", files["lab"]], ["noise", files["lab"], "--json"],
                 ["plan", files["few"], "--model", "full", "--json"],
                 ["plan", files["few"], "--model", "full"]):
        code, out, err = cli_call(capsys, *argv)
        seen.append(out + err)
        assert code in (0, 3), err
    seen.append((tmp_path / "r.html").read_text())
    assert any("--model sphere" in s for s in seen) and any("--start " in s for s in seen)
    assert [k for s in seen for k in _keywords(s)] == []


def test_info_json_says_flags(capsys, tmp_path) -> None:
    pytest.importorskip("rosbags")
    from test_io_rosbag import Truth, write_bag

    bag = write_bag(tmp_path / "b", "mcap", {"/imu_a": Truth(90), "/imu_b": Truth(90, rng=1)})
    code, out, err = cli_call(capsys, "info", bag, "--json")
    assert code == 0, err
    assert "--topic /imu_a" in json.loads(out)["default"]["why"]
    assert _keywords(out) == []


def test_worded_keeps_a_notice_and_words_a_result() -> None:
    from accelcal.cli._flags import worded
    from accelcal.simulate import lab_session

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", AccelcalWarning)
        res = accelcal.calibrate(lab_session(n_poses=12, rng=3).recording)
    hint = Notice(hinted("coverage is thin: or use ", Hint("model", "gain")), kind="coverage",
                  fix=hinted("use ", Hint("model", "gain")))
    res = dataclasses.replace(res, verdict=hinted("fitted; give ", Hint("threshold"),
                                                  " next time"), warnings=(hint,))
    assert res.message.startswith("fitted; give threshold=... next time")
    got = worded(res)
    assert got.message.startswith("fitted; give --threshold RAW next time")
    assert got.warnings == ("coverage is thin: or use --model gain",)
    assert got.warnings[0].kind == "coverage" and got.warnings[0].fix == "use --model gain"
    assert res.warnings == (hint,) and got.calibration is res.calibration  # a copy
    # words are never rewritten: only hints become flags
    assert worded({"input": "fs=1.csv", "notes": ["fs=...", hinted(Hint("fs"))]}) == {
        "input": "fs=1.csv", "notes": ["fs=...", "--fs HZ"]}


# ---------------------------------------------------------------------------- 3. --json
def test_every_command_that_reports_takes_json() -> None:
    found = dict(_parsers(_main._parser()))
    commands = [*_main._COMMANDS, "demo"]
    without = [c for c in commands
               if "--json" not in found[f"accelcal {c}"]._option_string_actions]
    assert without == []


def _json_of(capsys, *argv) -> tuple[int, dict, str]:
    code, out, err = cli_call(capsys, *argv)
    return code, json.loads(out), err  # the whole of stdout is one JSON document


def test_json_of_each_command(capsys, monkeypatch, files, client, tmp_path) -> None:
    lab, cal = files["lab"], files["cal"]
    code, d, err = _json_of(capsys, "demo", "--json", "--seed", "3")
    assert code == 0, err
    assert d["result"]["fit"]["status"] == "ok" and len(d["canonical"]) == 9
    assert {c["name"] for c in d["canonical"]} >= {"R_xx", "b_z"}
    code, d, err = _json_of(capsys, "calibrate", lab, "--json")
    assert code == 0 and d["fit"]["status"] == "ok"
    code, d, err = _json_of(capsys, "apply", cal, lab, "-o", tmp_path / "a.csv", "--json")
    assert code == 0 and d["samples"] == len(read(lab))
    code, d, err = _json_of(capsys, "still", lab, "--json")
    assert code == 0 and len(d["periods"]) == 16
    code, d, err = _json_of(capsys, "info", lab, "--json")
    assert code == 0 and d["samples"] == len(read(lab))
    code, d, err = _json_of(capsys, "plan", lab, "--json")
    assert code == 0 and d["now"]["periods"] == 16
    code, d, err = _json_of(capsys, "simulate", "rest", "--hours", "0.02", "-o",
                            tmp_path / "rest.csv", "--json")
    assert code == 0 and d["still_intervals"] == 1
    code, d, err = _json_of(capsys, "noise", tmp_path / "rest.csv", "--json")
    assert code == 0 and d["n_samples"] == d["span"]["stop"]
    code, d, err = _json_of(capsys, "export", cal, "--format", "imu_tk", "--json")
    assert code == 0 and d["format"] == "imu_tk"
    code, d, err = _json_of(capsys, "report", lab, "-o", tmp_path / "r.html", "--json")
    assert code == 0 and d["status"] == "ok"
    monkeypatch.setattr(sys, "stdin", io.StringIO(
        "\n".join(lab.read_text().splitlines()[1:]) + "\n"))  # no header: t,x,y,z
    code, d, err = _json_of(capsys, "live", "-", "--json", "--until-end")
    assert code == 0 and d["fit"]["status"] == "ok" and d["fit"]["n_periods"] == 16
    code, d, err = _json_of(capsys, "batch", lab, "--out", tmp_path / "b", "--scheduler",
                            client.scheduler.address, "--json")
    assert code == 0 and d["verdicts"]["ok"] + d["verdicts"]["poor"] == 1
    assert d["files"] == 1 and d["computed"] == 1 and d["rows"][0]["file"] == str(lab)
    assert d["summary"] == str(tmp_path / "b" / "summary.csv")


def _refusal(capsys, *argv) -> dict:
    """A refusal under --json: exit 3, one error line on stderr, its JSON on stdout."""
    code, out, err = cli_call(capsys, *argv)
    assert code == 3, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    got = json.loads(out)
    assert got["status"] == "refused" and got["exit_code"] == 3
    assert lines[0] == f"accelcal: error: {got['reason']}"
    return got


def test_a_refusal_under_json_is_a_json_object(capsys, monkeypatch, files, tmp_path) -> None:
    lab, few = files["lab"], files["few"]
    got = _refusal(capsys, "noise", lab, "--json")  # a lab session is no still stretch
    assert got["command"] == "noise" and got["input"] == str(lab)
    assert "not one still stretch" in got["reason"] and "--start " in got["reason"]
    got = _refusal(capsys, "calibrate", few, "--json")
    assert got["command"] == "calibrate" and got["periods"] == 5 and got["model"] == "triangular"
    got = _refusal(capsys, "report", few, "-o", tmp_path / "r.html", "--json")
    assert got["command"] == "report" and got["output"] == str(tmp_path / "r.html")
    monkeypatch.setattr(sys, "stdin", io.StringIO(files["stream"].read_text()))
    got = _refusal(capsys, "live", "-", "--fs", "100", "--json", "--quiet")
    assert got["command"] == "live" and got["input"] == "-" and got["periods"] == 5


def test_a_refusal_without_json_prints_nothing_on_stdout(capsys, files) -> None:
    code, out, err = cli_call(capsys, "noise", files["lab"])
    assert code == 3 and out == "" and err.startswith("accelcal: error: ")
