"""The README's and the documentation's examples, run as they are written: their commands
succeed, their printed output is what accelcal prints, their Python runs. (The README is
the front page; the long sections it had live in docs/, read here in the order below.)"""

from __future__ import annotations

import re
import shlex
import warnings
from pathlib import Path

import numpy as np
import pytest

import accelcal
from accelcal import simulate
from accelcal.cli import run
from helpers import real

ROOT = Path(__file__).resolve().parents[1]
_PAGES = ("README.md", "docs/getting-started.md", "docs/guides/wearables.md",
          "docs/guides/robotics.md", "docs/guides/magnetometer.md", "docs/guides/lab.md",
          "docs/concepts/model.md", "docs/concepts/still.md", "docs/concepts/uncertainty.md",
          "docs/concepts/conventions.md", "docs/benchmarks.md", "docs/development.md")


def _text(name: str) -> str:
    return (ROOT / name).read_text(encoding="utf-8") if (ROOT / name).exists() else ""


# each page ends with a heading, so that a section read up to the next heading stops there
README = "".join(_text(name) + "\n## (end of page)\n" for name in _PAGES)
MAGNETOMETER = _text("docs/guides/magnetometer.md")


def _block_after(marker: str, lang: str = "") -> str:
    """The first fenced code block after the text `marker`."""
    at = README.index(marker)
    m = re.compile(r"^```" + lang + r"\n(.*?)^```", re.S | re.M).search(README, at)
    assert m, f"no code block after {marker!r}"
    return m.group(1)


def _argv(line: str) -> list[str]:
    words = shlex.split(line.split("  #")[0])
    assert words[0] == "accelcal", line
    return words[1:]


@pytest.fixture
def workdir(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    return tmp_path


def test_what_it_does_runs_line_by_line(workdir, capsys):
    """Every command of 'What it does', in order, in one folder, succeeds."""
    free = simulate.free_living(simulate.random_sensor("g", rng=4), hours=1.0, fs=50.0, rng=4)
    simulate.write_cwa(workdir / "week.cwa", free.recording)
    lines = [ln for ln in _block_after("## What it does").splitlines() if ln.strip()]
    assert len(lines) >= 8
    for line in lines:
        code = run(_argv(line))
        out = capsys.readouterr()
        assert code == 0, (line, out.err)
        assert "Traceback" not in out.err
    for name in ("session.csv", "truth.json", "cal.json", "week.parquet", "rest.csv",
                 "report.html"):
        assert (workdir / name).stat().st_size > 0, name


def test_the_refusal_example_prints_what_the_readme_shows(workdir, capsys):
    block = _block_after("Exit codes:").splitlines()
    command, expected = block[0].removeprefix("$ "), block[1]
    rows = np.array([[0.686143985, 9.693013241, 0.146230973],  # the seed document's rows
                     [0.307313184, -9.555131822, 0.121707371],
                     [10.20588166, 0.146627372, 0.293913142],
                     [-9.235730337, 0.149835656, -0.153514714]])
    (workdir / "seed_rows.csv").write_text(
        "x,y,z\n" + "".join(",".join(map(str, r.tolist())) + "\n" for r in rows),
        encoding="utf-8")
    assert run(_argv(command)) == 3
    assert capsys.readouterr().err.strip() == expected


def test_python_example_runs(workdir, capsys):
    assert run(["simulate", "lab", "-o", "session.csv"]) == 0
    capsys.readouterr()
    code = _block_after("Python:", "python")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", accelcal.AccelcalWarning)
        exec(compile(code, "README.md", "exec"), {})
    assert accelcal.Calibration.load(workdir / "cal.json").model == "triangular"


def test_noise_example_prints_the_readme_table(workdir, capsys):
    """The simulated rest recording and the noise table of 'Noise and temperature'."""
    block = [ln for ln in _block_after("## Noise and temperature").splitlines() if ln.strip()]
    commands = [ln for ln in block if ln.startswith("accelcal ")]
    table = [ln for ln in block if not ln.startswith("accelcal ")]
    for line in commands:
        code = run(_argv(line))
        out = capsys.readouterr().out
        assert code == 0, line
    printed = [ln for ln in out.splitlines() if ln.strip()]
    want = {ln.split()[0]: ln.split()[1:] for ln in table[1:]}
    rows = [ln.split() for ln in printed]
    got = {r[0]: r[1:] for r in rows if r[0] in want and len(r) == len(table[1].split())}
    assert got.keys() == want.keys()
    for axis, cells in want.items():
        for w, g in zip(cells, got[axis], strict=True):
            if w == "-":
                assert g == "-", (axis, got[axis])
            else:
                assert float(g) == pytest.approx(float(w), rel=1e-3), (axis, got[axis])
    assert (workdir / "allan.png").stat().st_size > 0


def test_xsens_figures_are_the_ones_printed(capsys):
    path = real("imu_tk/xsens_acc.mat")
    text = README[README.index("Real data: imu_tk's Xsens"):]
    text = " ".join(text[: text.index("## ")].split())
    assert run(["calibrate", str(path), "--units", "m/s^2"]) == 0
    out = capsys.readouterr().out
    rms = re.search(r"after ([\d.]+) mm/s\^2", out).group(1)
    assert f"{float(rms) / 9.80665:.3f} mg RMS" in text
    zero = re.search(r"zero-g reading \[([^\]]+)\]", out).group(1).split()
    sens = re.search(r"sensitivity \[([^\]]+)\]", out).group(1).split()
    assert f"({', '.join(zero)}) counts" in text
    assert f"({', '.join(sens)}) counts per m/s^2" in text
    assert re.search(r"(\d+) still periods used|still periods used: (\d+)", out).group(2) in text


def test_the_imu_example_runs_line_by_line(workdir, capsys):
    lines = [ln for ln in _block_after("## The whole IMU").splitlines() if ln.strip()]
    assert len(lines) == 4
    for line in lines:
        code = run(_argv(line))
        out = capsys.readouterr()
        assert code == 0, (line, out.err)
    # imu_tk's gyro file: T (unit diagonal), K, b, and its convention
    rows = [ln.split() for ln in out.out.splitlines()[:3]]
    assert [float(r[i]) for i, r in enumerate(rows)] == [1.0, 1.0, 1.0]
    assert "w = T * K * (raw - b)" in out.out
    for name in ("imu.csv", "imu_truth.json", "imu.json", "imu_calibrated.parquet"):
        assert (workdir / name).stat().st_size > 0, name


def _prose(start: str) -> str:
    """The README's text from `start` to the next heading, on one line."""
    text = README[README.index(start):]
    return " ".join(text[: text.index("## ")].split())


def test_the_pixhawk_noise_figures_are_the_ones_printed(capsys):
    """sample.ulg: the still period `still` lists, the span noise is given, the gyroscope's
    angle random walk over it; and the spans `info` states of sample_log_small.ulg."""
    import json

    pytest.importorskip("pyulog")
    text = _prose("On PX4's sample log")
    m = re.search(r"lists at ([\d.]+)-([\d.]+) s \(`--start \1 --stop \2`\) gives a gyroscope "
                  r"angle random walk of ([\d.]+)-([\d.]+) deg/sqrt\(h\)", text)
    assert m, text[:300]
    path = real("pyulog/sample.ulg")
    assert run(["still", str(path)]) == 0
    assert f"{m[1]:>10} {m[2]:>10}" in capsys.readouterr().out
    assert run(["noise", str(path), "--start", m[1], "--stop", m[2], "--json"]) == 0
    arw = [a["angle_random_walk_deg_per_sqrt_h"]
           for a in json.loads(capsys.readouterr().out)["gyroscope"]["axes"].values()]
    assert (f"{min(arw):.2f}", f"{max(arw):.2f}") == (m[3], m[4])
    info = _prose("`accelcal info FILE [--json]`")
    m = re.search(r"reads ([\d.]+) s of `(\w+)` from t = ([\d.]+) s, in a log of ([\d.]+) s",
                  info)
    assert m, info[:400]
    assert run(["info", str(real("pyulog/sample_log_small.ulg"))]) == 0
    out = capsys.readouterr().out
    assert f"span      {m[1]} s from t = {m[3]} s ({m[2]} instance 0" in out
    assert f"log       {m[4]} s from t = " in out


def test_the_xsens_noise_figure_is_the_one_printed(tmp_path, capsys):
    import json

    path = real("imu_tk/xsens_acc.mat")
    m = re.search(r"`--start ([\d.]+) --stop ([\d.]+)` on the calibrated samples gives N = "
                  r"([\d.]+) m/s\^2/sqrt\(Hz\) per axis", _prose("The span analysed must be"))
    assert m
    assert run(["calibrate", str(path), "--units", "m/s^2", "-o", str(tmp_path / "c.json")]) == 0
    capsys.readouterr()
    assert run(["noise", str(path), "--start", m[1], "--stop", m[2], "--calibration",
                str(tmp_path / "c.json"), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert all(f"{ax['noise_density']:.1g}" == m[3] for ax in d["axes"].values())


def test_the_wrist_account_is_the_one_printed(capsys):
    path = real("pygt3x/small.gt3x")
    block = _block_after("prints the same account in text").splitlines()
    assert run(["calibrate", str(path)]) == 0
    out = capsys.readouterr().out.splitlines()
    cut = block.index("...")
    assert block[:cut] == out[:cut]  # the verdict and why, line by line
    assert all(ln in out for ln in block[cut + 1:])  # the physical figures


def test_the_magnetometer_examples_print_what_the_readme_shows(workdir, capsys):
    """The magnetometer section: the three sensors' session, a magnetometer alone and the
    refusal of a cap print what the README shows."""
    section = MAGNETOMETER
    blocks = re.findall(r"^```\n(.*?)^```", section, re.S | re.M)
    commands, imu_out, alone_commands, alone_out, refusal = blocks[:5]
    for line in commands.strip().splitlines():
        assert run(_argv(line)) == 0, line
    assert capsys.readouterr().out.rstrip().endswith(imu_out.rstrip())
    for line in alone_commands.strip().splitlines():
        assert run(_argv(line)) == 0, line
    assert capsys.readouterr().out.split("\n", 1)[1].rstrip() == alone_out.rstrip()
    assert run(["simulate", "mag", "-o", "cap.csv", "--seed", "1", "--cap-deg", "60"]) == 0
    capsys.readouterr()
    command, expected = refusal.strip().splitlines()
    assert run(_argv(command.removeprefix("$ "))) == 3
    assert capsys.readouterr().err.strip() == expected


def test_the_magnetometer_plan_and_report_run_as_the_readme_shows(workdir, capsys):
    """The magnetometer section: `plan` on the cap prints what the README shows, and the
    report commands write reports with the magnetometer's section."""
    section = MAGNETOMETER[:MAGNETOMETER.index("### The whole IMU")]
    blocks = re.findall(r"^```\n(.*?)^```", section, re.S | re.M)
    plan_command, plan_out, report_commands = blocks[5:8]
    assert run(["simulate", "mag", "-o", "cap.csv", "--seed", "1", "--cap-deg", "60"]) == 0
    capsys.readouterr()
    assert run(_argv(plan_command.strip())) == 0
    assert capsys.readouterr().out.rstrip() == plan_out.rstrip()
    assert run(["simulate", "imu", "--mag", "-o", "session.csv", "--seed", "3"]) == 0
    for line in report_commands.strip().splitlines():
        (workdir / "report.html").unlink(missing_ok=True)
        assert run(_argv(line)) == 0, line
        assert '<section id="magnetometer">' in (workdir / "report.html").read_text()


def test_the_whole_imu_exports_are_the_files_the_readme_shows(workdir, capsys):
    """'The whole IMU to ArduPilot and PX4': its commands write the parameter files shown
    (their parameter lines) and print the warnings shown."""
    section = MAGNETOMETER[MAGNETOMETER.index("### The whole IMU to ArduPilot"):]
    commands, ardupilot, px4, warnings = re.findall(r"^```\n(.*?)^```", section, re.S | re.M)
    lines = commands.strip().splitlines()
    for line in lines[:2]:
        assert run(_argv(line)) == 0, line
    capsys.readouterr()
    assert run(_argv(lines[2])) == 0
    printed = [ln for ln in capsys.readouterr().err.splitlines() if "warning" in ln]
    assert printed == warnings.strip().splitlines()
    assert run(_argv(lines[3])) == 0
    for name, shown in (("imu.param", ardupilot), ("imu.params", px4)):
        text = (workdir / name).read_text()
        values = [ln for ln in text.splitlines() if ln and not ln.startswith("#")]
        assert values == shown.strip().splitlines(), name
