"""The report's magnetometer section: the fitted values with their 1-sigma, the samples on
the sphere before and after, the |m| residual over time, the dip of every still period,
and a refused magnetometer's reason (from the library and from the command line)."""

from __future__ import annotations

import re
from dataclasses import replace
from html import unescape

import numpy as np
import pytest

from accelcal import InsufficientDataError
from accelcal.cli import run
from accelcal.imu import ImuResult, calibrate_imu
from accelcal.io.writers import write_table
from accelcal.mag import calibrate_mag, imu_mag_session, mag_session

pytest.importorskip("matplotlib")

from accelcal.report import render_report
from accelcal.report.mag import MagSamples, mag_rows, still_dips

IMG = re.compile(r'<img\b[^>]*\bsrc="([^"]*)"')


def _section(page: str, sid: str) -> str:
    start = page.index(f'<section id="{sid}">')
    return page[start:page.index("</section>", start)]


@pytest.fixture(scope="module")
def session():
    """An accelerometer + gyroscope + magnetometer session with a few interference
    samples, and its three fits."""
    sim = imu_mag_session(n_poses=12, rng=4, interference=12)
    rec = sim.recording
    res = calibrate_imu(rec)
    mag = calibrate_mag(rec.mag, accel=res.accelerometer, time=rec.time, field="48uT")
    return sim, rec, replace(res, magnetometer=mag)


@pytest.fixture(scope="module")
def page(session):
    _sim, rec, res = session
    return render_report(res, recording=rec)


def test_the_section_holds_the_fitted_values(session, page):
    _sim, _rec, res = session
    mag = res.magnetometer
    sec = unescape(_section(page, "magnetometer"))
    cal, d = mag.calibration, mag.diagnostics
    assert "48 uT (given)" in sec
    assert f"{d.interference} samples far off the field" in sec and d.interference >= 10
    assert f"{d.coverage.sections} of 100 equal-area sections" in sec
    for _name, cells, _meaning in mag_rows(mag):
        for c in cells:
            assert c in sec
    hard = mag_rows(mag)[0][1]
    for c, v in zip(hard, cal.hard_iron, strict=True):
        value, sigma = c.split(" ± ")
        assert float(value) == pytest.approx(v, abs=float(sigma))
    assert len(IMG.findall(sec)) == 3  # the sphere, the |m| residual, the dip


def test_the_dip_of_every_still_period_is_near_the_fitted_one(session):
    sim, rec, res = session
    mag = res.magnetometer
    t_mid, dip = still_dips(mag.calibration, res.accelerometer, MagSamples.of(rec))
    assert len(dip) == len(res.accelerometer.still) and np.all(np.diff(t_mid) > 0)
    assert np.mean(dip) == pytest.approx(mag.calibration.dip_deg, abs=0.05)
    assert np.mean(dip) == pytest.approx(sim.truth.dip_deg, abs=0.2)
    rms = float(np.sqrt(np.mean((dip - mag.calibration.dip_deg) ** 2)))
    assert rms == pytest.approx(res.magnetometer.diagnostics.dip_rms_deg, rel=0.5, abs=0.01)


def test_without_samples_the_section_has_no_figures(session):
    _sim, _rec, res = session
    sec = _section(render_report(res), "magnetometer")
    assert not IMG.findall(sec) and "No magnetometer samples given" in sec


def test_bad_samples_are_one_clear_error():
    with pytest.raises(Exception, match=r"an \(n, 3\) array"):
        MagSamples(np.zeros((4, 2)))
    with pytest.raises(Exception, match="one per sample"):
        MagSamples(np.zeros((4, 3)), time=np.zeros(3))


@pytest.fixture(scope="module")
def capped(session):
    """The same session with a magnetometer that saw a 40-degree cap of the sphere."""
    _sim, rec, res = session
    cap = mag_session(n=len(rec), fs=rec.fs, cap_deg=40.0, rng=5).raw
    return replace(rec, mag=cap), res.accelerometer


def test_a_refused_magnetometer_gets_its_reason(session, capped):
    _sim, _rec, res = session
    rec, accel = capped
    with pytest.raises(InsufficientDataError) as info:
        calibrate_mag(rec.mag, accel=accel, time=rec.time, field="48uT")
    page = render_report(ImuResult(accel, res.gyroscope), recording=rec, mag=info.value)
    sec = unescape(_section(page, "magnetometer"))
    assert "Magnetometer refused" in sec and str(info.value) in sec
    assert len(IMG.findall(sec)) == 1  # the raw readings on the sphere
    assert _section(page, "gyroscope")  # the other sensors stay reported


def test_a_refusals_hints_are_shown_in_the_readers_words(session, capped):
    """The page of the command line shows a refusal's hints as its flags (`wording`), the
    library's page as its keywords."""
    from accelcal._hints import Hint, hinted
    from accelcal.cli._flags import flagged

    _sim, _rec, res = session
    rec, accel = capped
    exc = InsufficientDataError(hinted("magnetometer: turned about one axis only; "
                                       "calibrate the magnetometer alone (",
                                       Hint("frame", "symmetric"), ")"))
    pages = {w: unescape(_section(render_report(ImuResult(accel, res.gyroscope),
                                                recording=rec, mag=exc, wording=w),
                                  "magnetometer")) for w in (None, flagged)}
    assert "alone (frame='symmetric')" in pages[None]
    assert "alone (--mag-frame symmetric)" in pages[flagged]
    assert "frame='symmetric'" not in pages[flagged]


def test_calibrate_report_with_a_refused_magnetometer(tmp_path, capsys, capped):
    rec, _accel = capped
    p = tmp_path / "cap.csv"
    write_table(p, replace(rec, gyro=None))
    report, out = tmp_path / "r.html", tmp_path / "c.json"
    assert run(["calibrate", str(p), "--field", "48uT", "--report", str(report),
                "-o", str(out)]) == 3
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "never pointed along the field" in err[0]
    assert not out.exists()  # no calibration file of a refused sensor
    sec = unescape(_section(report.read_text(), "magnetometer"))
    assert "Magnetometer refused" in sec and "never pointed along the field" in sec


def test_report_command_with_the_field(tmp_path, capsys):
    session = tmp_path / "session.csv"
    assert run(["simulate", "imu", "--mag", "-o", str(session), "--seed", "3"]) == 0
    out = tmp_path / "r.html"
    assert run(["report", str(session), "-o", str(out), "--field", "48uT"]) == 0
    sec = unescape(_section(out.read_text(), "magnetometer"))
    assert "Magnetometer calibration" in sec and "48 uT (given)" in sec
    assert len(IMG.findall(sec)) == 3
    assert run(["report", str(session), "-o", str(out), "--sensor", "magnetometer"]) == 2
    assert "drop --sensor magnetometer" in capsys.readouterr().err
