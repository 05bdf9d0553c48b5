"""The HTML report: sections, embedded images, escaping, refusal, the browser's view."""

from __future__ import annotations

import base64
import io
import re
import shutil
import subprocess
import sys
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import accelcal
from accelcal.recording import Recording, RecordingStream
from accelcal.simulate import lab_session, random_directions, random_sensor, tumble
from accelcal.summary import describe

pytest.importorskip("matplotlib")

from accelcal.report import figures, render_report, write_refusal_report, write_report
from accelcal.report.html import parameter_rows, verdict_of

IMG = re.compile(r'<img\b[^>]*\bsrc="([^"]*)"')


class FakeNoise:
    """Anything with the documented ``to_dict()`` (accelcal.noise is not needed)."""

    def to_dict(self) -> dict:
        tau = np.logspace(-2, 3, 16)
        axes = {}
        for k, ax in enumerate("xyz"):
            n = 2e-4 * (1 + 0.05 * k)
            adev = np.sqrt(n**2 / tau + (3e-5) ** 2 + (1e-6) ** 2 * tau / 3)
            axes[ax] = {"tau": tau.tolist(), "adev": adev.tolist(),
                        "adev_low": (adev * 0.8).tolist(), "adev_high": (adev * 1.25).tolist(),
                        "noise_density": n, "bias_instability": 3e-5 / 0.664,
                        "bias_instability_tau": 200.0, "random_walk": None}
        return {"fs": 100.0, "units": "g", "n_samples": 500_000, "axes": axes}


@pytest.fixture(scope="module")
def session():
    """A lab session with a temperature ramp, calibrated with temperature terms."""
    sensor = random_sensor("g", rng=2, temperature=True)
    sim = lab_session(sensor, rng=2, temperature=(15.0, 35.0))
    return sim, accelcal.calibrate(sim.recording, temperature=True)


def _images(page: str) -> list[bytes]:
    out = []
    for src in IMG.findall(page):
        assert src.startswith("data:image/png;base64,"), src[:40]
        out.append(base64.b64decode(src.split(",", 1)[1], validate=True))
    return out


def _check_images(page: str, expected: int) -> None:
    import matplotlib.image as mpimg

    blobs = _images(page)
    assert len(blobs) == expected
    for blob in blobs:
        assert blob.startswith(b"\x89PNG\r\n\x1a\n")
        img = mpimg.imread(io.BytesIO(blob), format="png")
        assert img.ndim == 3 and img.shape[0] > 200 and img.shape[1] > 800
        assert float(np.std(img[..., :3])) > 0.01  # not a blank canvas


def _check_self_contained(page: str) -> None:
    assert "Content-Security-Policy" in page
    assert "<script" not in page.lower()
    assert not re.search(r'(src|href)="(?!data:)', page)  # nothing to fetch


def test_report_of_a_lab_session(session, tmp_path):
    sim, res = session
    path = tmp_path / "report.html"
    write_report(path, res, recording=sim.recording, noise=FakeNoise())
    page = path.read_text(encoding="utf-8")
    for sid in ("verdict", "input", "parameters", "still", "coverage", "norm-error",
                "temperature", "noise", "details"):
        assert f'<section id="{sid}">' in page
    for text in ("Offset (mg)", "Scale error (%)", "Axis misalignment", "Offset drift",
                 "Gain drift", "Noise density N (µg/√Hz)", "19,751", "100 Hz",
                 "accelcal.simulate", "No warnings."):
        assert text in page
    assert '<div class="verdict ok">' in page
    _check_images(page, 5)  # signal, coverage, norm error, temperature, Allan
    _check_self_contained(page)
    assert not list(tmp_path.glob(".*.tmp"))  # the atomic write left nothing behind


def test_parameter_rows_match_the_truth(session):
    sim, res = session
    rows = {name: cells for name, cells, _ in parameter_rows(res)}
    truth = describe(replace(sim.truth, temperature=None))
    for cell, true in zip(rows["Offset (mg)"], truth["offset_mg"], strict=True):
        value, sigma = (float(v) for v in cell.split(" ± "))
        assert abs(value - true) < 5 * sigma + 0.05  # 0.05 mg: the simulated drift model
    for cell in rows["Axis misalignment (°): x–y, x–z, y–z"]:
        assert " ± " in cell


def test_report_without_recording_or_extras():
    res = accelcal.calibrate(lab_session(rng=1).recording)
    page = render_report(res)
    assert '<section id="temperature">' not in page and '<section id="noise">' not in page
    _check_images(page, 3)
    _check_self_contained(page)


def test_counts_report_gives_zero_g_and_sensitivity():
    sim = lab_session(random_sensor("counts", rng=4), rng=4)
    res = accelcal.calibrate(sim.recording)
    page = render_report(res, recording=sim.recording)
    assert "Zero-g reading (counts)" in page and "Sensitivity (counts per g)" in page
    assert "before calibration is not defined" in page
    _check_images(page, 3)


def test_report_speaks_the_output_units():
    """In m/s^2 the sensitivity is per m/s^2 and the errors are in mm/s^2, never mg."""
    sim = lab_session(random_sensor("counts", rng=4), rng=4)
    res = accelcal.calibrate(sim.recording, units="m/s^2")
    page = render_report(res, recording=sim.recording)
    assert "Sensitivity (counts per m/s^2)" in page
    assert " mm/s^2 after" in page and " mg after" not in page
    sens = 1 / np.linalg.norm(res.calibration.canonical().matrix, axis=0)
    assert f"{sens[0]:.1f}"[:-2] in page  # the raw reading per m/s^2, not per g


def test_text_is_escaped(session):
    _sim, res = session
    evil = "<script>alert('x')</script>"
    res2 = replace(res, provenance={**res.provenance, "input": evil,
                                    "metadata": {"device": evil}},
                   warnings=(evil,))
    page = render_report(res2)
    assert evil not in page
    assert "&lt;script&gt;" in page
    _check_self_contained(page)


def test_poor_coverage_verdict():
    d = random_directions(60, rng=7)
    sim = lab_session(rng=5, directions=d[d[:, 2] > -0.4][:20])
    with pytest.warns(accelcal.AccelcalWarning):
        res = accelcal.calibrate(sim.recording)
    v = verdict_of(res)
    assert v.label == "poor coverage" and "-z up" in v.fix
    page = render_report(res)
    assert '<div class="verdict poor">' in page and "How to fix:" in page


def test_verdict_reads_the_warnings_records_not_their_words(session):
    """The verdict comes from each warning's kind and fix; the words are only shown."""
    from accelcal._errors import Notice

    _sim, res = session
    poor = accelcal.Status.POOR
    cover = replace(res, status=poor, warnings=(
        Notice("the poses miss a face", kind="coverage", fix="turn it over"),
        Notice("a term is loose", kind="weak", fix="add poses between the axes")))
    v = verdict_of(cover)
    assert v.label == "poor coverage"
    assert v.fix == "turn it over and add poses between the axes, then calibrate again"
    other = replace(res, status=poor, warnings=(
        Notice("3 of 24 still periods disagree", kind="outliers", fix="see `accelcal still`"),
        Notice("only 9 still periods", kind="redundancy", fix="add poses")))
    v = verdict_of(other)
    assert (v.label, v.fix) == ("poor", "see `accelcal still`; add poses")
    # text that reads like a coverage warning, without its record, is not taken for one
    words = replace(res, status=poor, warnings=(
        "weakly determined: M_xy (+-0.01): poorly constrained; add poses between the axes",))
    v = verdict_of(words)
    assert (v.label, v.fix) == ("poor", "check the still periods (`accelcal still`)")


def test_refusal_report(tmp_path):
    sim = tumble(rng=3)
    with pytest.raises(accelcal.InsufficientDataError) as err:
        accelcal.calibrate(sim.recording)
    still = accelcal.find_still(sim.recording)
    path = tmp_path / "refused.html"
    write_refusal_report(path, str(err.value), still, recording=sim.recording)
    page = path.read_text(encoding="utf-8")
    assert '<div class="verdict refused">' in page
    assert "How to fix:</b> add poses between the axes" in page
    assert '<section id="coverage">' in page and '<section id="still">' in page
    assert '<section id="parameters">' not in page
    _check_images(page, 2)
    _check_self_contained(page)


def test_refusal_report_without_periods(tmp_path):
    rec = Recording(np.random.default_rng(0).normal(0, 0.3, (3000, 3)), 100.0, "g")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", accelcal.AccelcalWarning)
        still = accelcal.find_still(rec)
    assert len(still) == 0
    path = tmp_path / "none.html"
    write_refusal_report(path, "no still periods found", still, recording=rec)
    page = path.read_text(encoding="utf-8")
    assert "No still periods were found." in page
    _check_images(page, 1)


def test_bad_noise_leaves_no_file(session, tmp_path):
    _sim, res = session
    path = tmp_path / "r.html"
    path.write_text("old", encoding="utf-8")
    with pytest.raises(accelcal.InputError, match="to_dict"):
        write_report(path, res, noise=object())
    assert path.read_text(encoding="utf-8") == "old"
    with pytest.raises(accelcal.InputError, match="does not exist"):
        write_report(tmp_path / "missing" / "r.html", res)


def test_real_noise_report_is_accepted(session):
    noise_mod = pytest.importorskip("accelcal.noise")
    if not hasattr(noise_mod, "characterise"):
        pytest.skip("accelcal.noise.characterise is not there yet")
    y = noise_mod.simulate_noise(50_000, 100.0, white=2e-4, n_axes=3, rng=1)
    page = render_report(session[1], noise=noise_mod.characterise(y, 100.0, units="g"))
    assert '<section id="noise">' in page
    _check_images(page, 5)


def test_missing_matplotlib_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    monkeypatch.setitem(sys.modules, "matplotlib.figure", None)
    with pytest.raises(accelcal.InputError, match=r"pip install 'accelcal\[plot\]'"):
        figures.require_matplotlib()


def test_envelope_is_bounded_and_keeps_extremes():
    n = 1_234_567
    acc = np.zeros((n, 3))
    acc[:, 2] = 1.0
    acc[777_777, 0] = 5.0  # a single-sample spike must survive the decimation
    rec = Recording(acc, fs=100.0, units="g", time=1.7e9 + np.arange(n) / 100.0)
    env = figures.envelope(rec)
    _t, y = env.line(0)
    assert len(y) <= figures.MAX_POINTS and y.max() == 5.0
    assert env.t0 == pytest.approx(1.7e9) and env.time[0] == 0.0
    assert env.time[-1] <= (n - 1) / 100.0
    stream = RecordingStream(lambda: rec.chunks(100_003), rec.fs, rec.units)
    env2 = figures.envelope(stream)  # unknown length: counted first, then read in chunks
    np.testing.assert_array_equal(env2.lo, env.lo)
    np.testing.assert_array_equal(env2.hi, env.hi)


@settings(max_examples=30, deadline=None)
@given(n=st.integers(1, 5000), chunk=st.integers(1, 3000), points=st.integers(2, 400),
       dtype=st.sampled_from([np.float32, np.float64]), bad=st.booleans())
def test_envelope_is_the_extremes_of_its_blocks(n, chunk, points, dtype, bad):
    """Whatever the chunks and the sample type, each point is the minimum and maximum of
    its block of samples, as numpy finds them (a NaN or an infinity kept)."""
    rng = np.random.default_rng(n)
    acc = rng.normal(0.0, 1.0, (n, 3)).astype(dtype)
    if bad:
        acc[rng.integers(0, n, 3), rng.integers(0, 3, 3)] = [np.nan, np.inf, -np.inf]
    rec = Recording(acc, fs=50.0, units="g")
    stream = RecordingStream(lambda: rec.chunks(chunk), rec.fs, rec.units, n_samples=n)
    env = figures.envelope(stream, max_points=points)
    block = env.block
    v = np.column_stack([acc.astype(float), np.linalg.norm(acc.astype(float), axis=1)])
    starts = np.arange(0, n, block)
    want_lo = np.array([v[a:a + block].min(axis=0) for a in starts])
    want_hi = np.array([v[a:a + block].max(axis=0) for a in starts])
    np.testing.assert_array_equal(env.lo, want_lo)
    np.testing.assert_array_equal(env.hi, want_hi)
    np.testing.assert_array_equal(env.time, starts / 50.0)


def _chromium_run(args: list[str], tmp: Path) -> subprocess.CompletedProcess:
    exe = shutil.which("chromium")
    assert exe is not None
    prof = tmp / "profile"
    shutil.rmtree(prof, ignore_errors=True)
    cmd = [exe, "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
           "--disable-background-networking", "--disable-component-update", "--disable-sync",
           f"--user-data-dir={prof}", "--enable-logging=stderr", "--v=0", *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=180, check=False)


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("chromium") is None, reason="no chromium binary")
def test_report_in_headless_chromium(session, tmp_path):
    from PIL import Image

    sim, res = session
    path = tmp_path / "report.html"
    write_report(path, res, recording=sim.recording, noise=FakeNoise())
    url = path.resolve().as_uri()
    shot = tmp_path / "shot.png"
    run = _chromium_run([f"--screenshot={shot}", "--window-size=1280,4000", url], tmp_path)
    assert run.returncode == 0, run.stderr[-2000:]
    console = [ln for ln in run.stderr.splitlines()
               if ("CONSOLE" in ln or "Uncaught" in ln) and path.name in ln]
    assert not console, console
    with Image.open(shot) as im:
        assert im.size == (1280, 4000)
        px = np.asarray(im.convert("RGB"), dtype=float)
    assert px.std() > 20.0  # figures and text, not a blank page
    assert len(np.unique(px[::4, ::4].reshape(-1, 3), axis=0)) > 500
    dom = _chromium_run(["--dump-dom", url], tmp_path)
    assert dom.returncode == 0
    srcs = IMG.findall(dom.stdout)
    assert len(srcs) == len(IMG.findall(path.read_text(encoding="utf-8"))) == 5
    assert all(s.startswith("data:image/png;base64,") for s in srcs)
