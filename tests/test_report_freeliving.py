"""The report of free-living data: which model and why, no pose guide for wrist wear, GGIR's
error in the numbers, one clock zone, the imputed samples explained, a progress bar."""

from __future__ import annotations

import io
import json
import re
import sys
import warnings
from dataclasses import replace
from html import escape, unescape

import pytest

import accelcal
from accelcal import simulate
from accelcal._explain import model_choice

pytest.importorskip("matplotlib")

from accelcal.report import render_report
from accelcal.report.guidance import SESSION_HOURS, is_session
from accelcal.report.html import _input_rows
from helpers import cli_call, needs_real, real

OL = re.compile(r'<ol class="next-poses">')


def _quiet(data, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", accelcal.AccelcalWarning)
        return accelcal.calibrate(data, **kw)


def _section(page: str, sid: str) -> str:
    start = page.index(f'<section id="{sid}">')
    return page[start:page.index("</section>", start)]


def _kv(page: str, label: str) -> str:
    """The value cell of the row `label` of a key-value table, as text."""
    m = re.search(f"<tr><td>{re.escape(escape(label))}</td><td>(.*?)</td></tr>", page)
    assert m, label
    return unescape(m.group(1))


@pytest.fixture(scope="module")
def wrist(tmp_path_factory):
    """3 h of simulated wrist wear written as an AX3 .cwa file, and its calibration."""
    sim = simulate.free_living(simulate.random_sensor("g", rng=11), hours=3.0, fs=25.0,
                               temperature=(22.0, 30.0), rng=11)
    path = simulate.write_cwa(tmp_path_factory.mktemp("wrist") / "wrist.cwa", sim.recording)
    return sim, path, _quiet(str(path))


def test_the_report_says_which_model_and_why(wrist):
    _sim, _path, res = wrist
    page = render_report(res)
    part = _section(page, "parameters")
    why = dict(model_choice(res))
    for label, key in (("Model", "model"), ("Determined", "determined"),
                       ("Cross-axis terms", "cross-axis terms"),
                       ("Dilution of precision", "dilution of precision"),
                       ("Temperature", "temperature")):
        assert _kv(part, label) == why[key]
    assert why["determined"].startswith("all 9 parameters, by the geometry of the "
                                        f"{res.diagnostics.n_periods} still periods")


def test_the_report_gives_ggirs_error_and_the_held_out_error(wrist):
    _sim, _path, res = wrist
    d = res.diagnostics
    part = _section(render_report(res), "parameters")
    assert _kv(part, "GGIR's error (mean | |f| − g |)") == (
        f"{d.mean_abs_before_mg:.3g} mg before → {d.mean_abs_after_mg:.3g} mg after, over "
        f"{d.hours_still:.2f} h of still data")
    assert _kv(part, "Norm error RMS (weighted)").endswith(f"; held-out {d.held_out_mg:.3g} mg")


def test_what_decides_the_pose_guide_is_the_recordings_length(wrist):
    """Poses are suggested for sessions (up to 2 h), never for hours of wrist wear; the
    still periods and the fit are the same either way."""
    _sim, _path, res = wrist
    fs = res.provenance["fs"]
    assert res.provenance["samples"] / fs / 3600 == pytest.approx(3.0, abs=0.01)
    assert not is_session(3.0) and is_session(SESSION_HOURS) and is_session(None)
    worn = _section(render_report(res), "coverage")
    assert "No poses are suggested: this recording lasts 3.0 h, so it is free-living wear" \
        in worn
    assert "The target (" not in worn and not OL.search(worn)
    for hours in (0.5, SESSION_HOURS):
        session = replace(res, provenance={**res.provenance, "samples": int(hours * 3600 * fs)})
        part = _section(render_report(session), "coverage")
        assert "The target (0.5 mg, 200 ppm, 0.02 deg) is " in part  # the guide, met or not
        assert "No poses are suggested" not in part
    # a refusal of hours of wear suggests no poses either
    from accelcal.report import render_refusal

    sim = simulate.free_living(hours=2.5, fs=12.5, rng=5)
    still = accelcal.find_still(sim.recording)
    page = render_refusal(accelcal.InsufficientDataError("the still periods cannot tell"),
                          still, recording=sim.recording)
    assert "No poses are suggested: this recording lasts 2.5 h" in page
    assert not OL.search(page)


def _device_recording(n_imputed: int):
    rec = simulate.lab_session(rng=3).recording
    meta = {"format": "ActiGraph GT3X", "timezone": "-05:00:00", "zone": "-05:00",
            "time_is_local": True, "idle_sleep_mode": True, "n_imputed": n_imputed}
    return replace(rec, metadata=meta)


def test_the_clock_zone_is_shown_once_and_the_imputed_samples_are_explained():
    rec = _device_recording(n_imputed=len(simulate.lab_session(rng=3).recording) // 4)
    res = _quiet(rec)
    page = render_report(res, recording=rec)
    part = _section(page, "input")
    assert _kv(part, "Clock zone") == "-05:00 (the device's clock, in local time)"
    assert "-05:00:00" not in part and "Device: zone" not in part
    assert "Device: timezone" not in part and "Device: time_is_local" not in part
    share = 100.0 * (len(rec) // 4) / len(rec)
    assert _kv(part, "Imputed samples") == (
        f"{len(rec) // 4:,} ({share:.1f} % of the recording): samples the reader filled in "
        "where the device recorded none (idle sleep: the device stops sampling while it "
        "lies still, and the reader repeats the last sample); these flat stretches never "
        "count as still")
    assert "Device: n_imputed" not in part
    rows = dict(_input_rows({}, replace(rec, metadata={"time_is_local": True}), res.still,
                            None))
    assert rows["Clock zone"] == "not stated (the device's clock, in local time)"
    assert "Imputed samples" not in rows
    rows = dict(_input_rows({}, replace(rec, metadata={"zone": "Europe/London"}), res.still,
                            None))
    assert rows["Clock zone"] == "Europe/London (the times are shown in it)"


class _Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_report_shows_a_progress_bar_on_a_terminal_and_is_quiet_in_pipes(
        wrist, tmp_path, capsys, monkeypatch):
    _sim, path, _res = wrist
    code, out, err = cli_call(capsys, "report", path, "-o", tmp_path / "pipe.html")
    assert code == 0 and err == ""  # quiet in pipes
    tty = _Tty()
    monkeypatch.setattr(sys, "stderr", tty)
    code, out, _ = cli_call(capsys, "report", path, "-o", tmp_path / "tty.html")
    assert code == 0 and out.startswith("report -> ")
    bar = tty.getvalue()
    # 3 h of free-living data: read chunk by chunk while the still periods are found (not
    # read whole first), and drawn from that pass (not read again)
    stages = [bar.index(s) for s in ("still periods:", "drawing the figures")]
    assert stages == sorted(stages) and "reading:" not in bar  # the stages in order
    assert "sample" in bar and "\r" in bar


def test_report_reads_the_recording_as_calibrate_does(wrist, tmp_path, capsys):
    _sim, path, _res = wrist
    cal, rep = tmp_path / "c.json", tmp_path / "r.json"
    assert cli_call(capsys, "calibrate", path, "-o", cal)[0] == 0
    assert cli_call(capsys, "report", path, "-o", tmp_path / "r.html",
                    "--calibration-out", rep)[0] == 0
    a, b = json.loads(cal.read_text()), json.loads(rep.read_text())
    assert a["matrix"] == b["matrix"] and a["offset"] == b["offset"]
    assert a["provenance"]["metadata"] == b["provenance"]["metadata"]


@needs_real
@pytest.mark.slow
def test_report_of_a_real_wrist_recording(tmp_path, capsys):
    """ActiGraph's small.gt3x: 13.6 h of wrist wear, 45 % of it filled in over idle sleep."""
    src = real("pygt3x/small.gt3x")
    out, cal = tmp_path / "r.html", tmp_path / "r.json"
    code, _out, err = cli_call(capsys, "report", src, "-o", out, "--calibration-out", cal)
    assert code == 0, err
    page = out.read_text(encoding="utf-8")
    part = _section(page, "input")
    assert _kv(part, "Clock zone") == "-05:00 (the device's clock, in local time)"
    assert "-05:00:00" not in part  # the file's own text stays in the JSON of the result
    assert _kv(part, "Imputed samples").startswith("657,540 (44.8 % of the recording): ")
    coverage = _section(page, "coverage")
    assert "No poses are suggested: this recording lasts 13.6 h" in coverage
    assert not OL.search(coverage) and "tilted" not in coverage
    doc = json.loads(cal.read_text())
    assert doc["provenance"]["metadata"]["reader"].startswith("accelcal.io.gt3x")  # as calibrate
    fit = doc["fit"]
    params = _section(page, "parameters")
    assert _kv(params, "GGIR's error (mean | |f| − g |)").startswith(
        f"{fit['mean_abs_before_mg']:.3g} mg before → {fit['mean_abs_after_mg']:.3g} mg after")
    assert _kv(params, "Temperature") == ("no temperature terms: the still periods have no "
                                         "temperature reading")
