"""The report of the whole IMU (the gyroscope section), of the next poses to take, and of
refusals built from the exception's attributes."""

from __future__ import annotations

import re
from dataclasses import replace
from html import escape

import numpy as np
import pytest

import accelcal
from accelcal.guide import Target, plan
from accelcal.gyro import imu_session
from accelcal.imu import GyroOptions, calibrate_imu
from accelcal.simulate import lab_session, tumble

pytest.importorskip("matplotlib")

from accelcal.report import render_refusal, render_report, write_refusal_report, write_report
from accelcal.report.gyro import barely_turned, g_sensitivity_rows, gyro_rows

IMG = re.compile(r'<img\b[^>]*\bsrc="([^"]*)"')
OL = re.compile(r'<ol class="next-poses">(.*?)</ol>', re.S)


def _section(page: str, sid: str) -> str:
    start = page.index(f'<section id="{sid}">')
    return page[start:page.index("</section>", start)]


def _value_sigma(cell: str) -> tuple[float, float]:
    value, sigma = cell.split(" ± ")
    return float(value), float(sigma.split()[0])


@pytest.fixture(scope="module")
def imu():
    """A 12-pose hand-held session whose gyroscope reports deg/s, fitted with g-terms."""
    sim = imu_session(rng=1, n_poses=12, raw_units="deg/s")
    rec = replace(sim.recording, gyro=sim.gyro)
    res = calibrate_imu(rec, gyro_options=GyroOptions(model="full+g", raw_units="deg/s"))
    return sim, rec, res


@pytest.fixture(scope="module")
def imu_page(imu):
    _sim, rec, res = imu
    return render_report(res.accelerometer, recording=rec, gyro=res.gyroscope)


def test_gyroscope_section_holds_the_fitted_values(imu, imu_page):
    sim, _rec, res = imu
    g = res.gyroscope
    part = _section(imu_page, "gyroscope")
    rows = {name: cells for name, cells, _ in gyro_rows(g)}
    # the bias row shows the fit's zero-rate reading (deg/s) with its 1-sigma ...
    for cell, fitted, sd in zip(rows["Bias (°/s)"], g.calibration.bias, g.uncertainty.bias_dps,
                                strict=True):
        assert escape(cell) in part
        value, sigma = _value_sigma(cell)
        assert value == pytest.approx(fitted, abs=sigma) and sigma == pytest.approx(sd, rel=0.1)
    # ... which is the truth's within its uncertainty
    truth = sim.gyro_truth_in(res.accelerometer)
    for cell, true in zip(rows["Bias (°/s)"], truth.bias, strict=True):  # raw deg/s
        value, sigma = _value_sigma(cell)
        assert abs(value - true) < 5 * sigma + 1e-3
    # scale errors and tilts: the truth's within 5 sigma (the truth's gains in deg/s per deg/s)
    true_scale = (np.linalg.norm(truth.matrix, axis=0) * 180 / np.pi - 1) * 100
    for cell, true in zip(rows["Scale error (%)"], true_scale, strict=True):
        value, sigma = _value_sigma(cell)
        assert abs(value - true) < 5 * sigma + 1e-3
    mis = truth.misalignment_deg
    for i, ax in enumerate("xyz"):
        cells = rows[f"Tilt toward accelerometer {ax} (°)"]
        assert cells[i] == "—"
        for j in (j for j in range(3) if j != i):
            value, sigma = _value_sigma(cells[j])
            assert abs(value - mis[i, j]) < 5 * sigma + 1e-3
            assert escape(cells[j]) in part
    # the g-sensitivity table of model full+g
    assert "g-sensitivity (°/s per g, ± 1 σ)" in part
    for row in g_sensitivity_rows(g):
        assert "".join(f"<td>{escape(c)}</td>" for c in row) in part
    assert f"Turned about x, y, z in all: x {g.diagnostics.turned_deg[0]:.0f}°" in part
    assert "No gyroscope warnings." in part


def test_imu_report_has_the_per_move_figure(imu, imu_page):
    _sim, _rec, res = imu
    srcs = IMG.findall(imu_page)
    assert len(srcs) == 4  # signal, coverage, norm error, gyroscope moves
    assert all(s.startswith("data:image/png;base64,") for s in srcs)
    part = _section(imu_page, "gyroscope")
    assert 'alt="residual angle of every move of the gyroscope fit"' in part
    n = len(res.gyroscope.diagnostics.moves)
    assert f"<td>Moves used</td><td>{n}; 12 still periods gave the bias</td>" in part
    assert "<script" not in imu_page.lower()


def test_an_imu_result_is_reported_whole(imu, imu_page, tmp_path):
    _sim, rec, res = imu
    path = tmp_path / "imu.html"
    write_report(path, res, recording=rec)
    page = path.read_text(encoding="utf-8")
    assert _section(page, "gyroscope") == _section(imu_page, "gyroscope")
    with pytest.raises(accelcal.InputError, match="give no second one"):
        render_report(res, gyro=replace(res.gyroscope))
    with pytest.raises(accelcal.InputError, match="`gyro` must be a GyroResult"):
        render_report(res.accelerometer, gyro=res.gyroscope.calibration)


def test_next_poses_are_those_of_the_plan(imu, imu_page):
    _sim, _rec, res = imu
    acc = res.accelerometer
    p = plan(acc.still, poses=3, model=acc.calibration.model, target=Target(), fitted=acc)
    assert p.met is False  # 12 poses are not enough for the default target
    part = _section(imu_page, "coverage")
    items = re.findall(r"<li><b>(.*?)</b>", OL.search(part).group(1))
    assert items == [escape(s.description) for s in p.next]
    assert "The target (0.5 mg, 200 ppm, 0.02 deg) is not met" in part
    assert f"about {p.needed} more poses reach it" in part
    first = p.next[0].expected
    assert f"offsets {first['offset_mg']:.3g} mg, gains {first['gain_ppm']:.3g} ppm" in part


def test_a_met_target_says_so():
    res = accelcal.calibrate(lab_session(rng=2).recording)
    page = render_report(res)
    part = _section(page, "coverage")
    assert "The target (0.5 mg, 200 ppm, 0.02 deg) is met." in part
    assert "next-poses" not in page
    assert len(IMG.findall(page)) == 3


def test_a_barely_turned_axis_is_named(imu):
    _sim, _rec, res = imu
    g = res.gyroscope
    assert barely_turned(np.array([700.0, 650.0, 40.0])) == ["z"]
    assert barely_turned(np.array([2000.0, 300.0, 1800.0])) == ["y"]  # < 1/4 of the most
    assert barely_turned(g.diagnostics.turned_deg) == []
    weak = replace(g, diagnostics=replace(g.diagnostics, turned_deg=np.array([700.0, 650.0,
                                                                               40.0])),
                   warnings=("the gains of gyro axis z are weakly determined",))
    page = render_report(res.accelerometer, gyro=weak)
    part = _section(page, "gyroscope")
    assert "Axis z was barely turned" in part
    assert "<li>the gains of gyro axis z are weakly determined</li>" in part


@pytest.fixture(scope="module")
def refused():
    sim = tumble(rng=3)
    with pytest.raises(accelcal.InsufficientDataError) as err:
        accelcal.calibrate(sim.recording)
    return sim, err.value


def test_refusal_report_from_the_exception(refused, tmp_path):
    sim, exc = refused
    path = tmp_path / "refused.html"
    write_refusal_report(path, exc, recording=sim.recording)  # the periods from exc.still
    page = path.read_text(encoding="utf-8")
    verdict = _section(page, "verdict")
    # the whole message, not a guessed split, and the fix from the alternatives
    assert f'<p class="headline">No calibration: {escape(str(exc))}.</p>' in verdict
    names = " or ".join(f"model='{m}'" for m in exc.alternatives)
    assert (f"How to fix:</b> {escape(f'calibrate again with {names}')}, which these still "
            "periods support.") in verdict
    assert f"reason: {exc.reason}; {exc.periods} still periods judged." in verdict
    p = plan(exc.still, poses=3, model="triangular", target=Target())
    items = re.findall(r"<li><b>(.*?)</b>", OL.search(_section(page, "coverage")).group(1))
    assert items == [escape(s.description) for s in p.next]
    assert len(IMG.findall(page)) == 2
    assert '<section id="parameters">' not in page


def test_refusal_report_wording_and_own_fix(refused):
    _sim, exc = refused
    page = render_refusal(exc, exc.still, wording=str.upper)
    assert f"No calibration: {escape(str(exc).upper())}." in page
    assert "CALIBRATE AGAIN WITH MODEL=" in page
    plain = accelcal.InsufficientDataError("the poses are too few; see the manual")
    plain.fix = "hold 12 poses"
    page = render_refusal(plain, exc.still)
    assert "No calibration: the poses are too few; see the manual." in page
    assert "How to fix:</b> hold 12 poses." in page
    # no structured fix: the message stands whole and the next poses are the fix
    bare = accelcal.InsufficientDataError("why: what")
    page = render_refusal(bare, exc.still)
    assert "No calibration: why: what." in page
    assert "How to fix:</b> take the next poses listed under Orientation coverage" in page
    with pytest.raises(accelcal.InputError, match="must carry them as `still`"):
        render_refusal(bare)


def test_counts_gyroscope_gives_zero_rate_reading_and_sensitivity():
    sim = imu_session(rng=2, n_poses=14)
    rec = replace(sim.recording, gyro=sim.gyro)
    res = calibrate_imu(rec, gyro_options=GyroOptions(raw_units="counts"))
    truth = sim.gyro_truth_in(res.accelerometer)
    rows = {name: cells for name, cells, _ in gyro_rows(res.gyroscope)}
    for cell, true in zip(rows["Zero-rate reading (counts)"], truth.bias, strict=True):
        assert cell.endswith(" °/s)")
        value, sigma = _value_sigma(cell.split(" (")[0])
        assert abs(value - true) < 5 * sigma
    true_sens = 1 / (np.linalg.norm(truth.matrix, axis=0) * 180 / np.pi)  # counts per deg/s
    for cell, true in zip(rows["Sensitivity (counts per °/s)"], true_sens, strict=True):
        value, sigma = _value_sigma(cell)
        assert abs(value - true) < 5 * sigma
