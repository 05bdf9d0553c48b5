"""A report of a long recording without a second pass: the detector's overview of every
block (`accelcal._overview`), the signal's envelope made of it (`overview_envelope`), and
the figures drawn in worker processes (`accelcal.report._draw`).

The overview's bins are checked against the samples themselves (the extremes of bins of
whole blocks, as `figures.envelope` gives them), its means against numpy's block means,
on both ways the detector reads (a file's block sums, chunks); the envelope's norm against
the calibration applied to those means by hand; the pages drawn by workers against the
same pages drawn here, byte for byte.
"""

from __future__ import annotations

import re
import time
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import accelcal
from accelcal import _overview, simulate, still
from accelcal.io import read, scan, write_table
from accelcal.model import Calibration

pytest.importorskip("matplotlib")

from accelcal.report import _draw, figures, render_report
from helpers import cli_call

FS = 25.0


def overview_of(stream, window: float = 1.0):
    with _overview.collecting() as seen:
        found = still.detect(stream, window=window)
    assert len(seen) == 1
    return seen[0], found


def reference_bins(acc: np.ndarray, time: np.ndarray, per: int):
    """The extremes of bins of `per` samples and their first times, by numpy."""
    at = np.arange(0, len(acc), per)
    return (np.minimum.reduceat(acc, at, axis=0), np.maximum.reduceat(acc, at, axis=0),
            time[at])


def assert_overview_is_the_samples(ov, rec, found) -> None:
    acc = np.asarray(rec.acc, dtype=np.float64)
    time = rec.time if rec.time is not None else np.arange(len(acc)) / rec.fs
    lo, hi, t0 = ov.bins()
    want = reference_bins(acc, np.asarray(time, dtype=np.float64), ov.per_bin * ov.size)
    assert np.array_equal(lo, want[0]) and np.array_equal(hi, want[1])
    assert np.array_equal(t0, want[2])
    assert len(lo) <= _overview.BINS and ov.samples == len(acc) == found.samples
    means = ov.means()
    at = np.arange(0, len(acc), ov.size)
    counts = np.diff(np.append(at, len(acc)))
    block_means = np.add.reduceat(acc, at, axis=0) / counts[:, None]
    assert means.dtype == np.float32 and len(means) == found.n_blocks
    assert np.allclose(means, block_means, rtol=1e-6, atol=1e-6)
    temps = ov.temperatures()
    if rec.temperature is None:
        assert np.isnan(temps).all()
    else:
        t = np.add.reduceat(np.asarray(rec.temperature, float), at) / counts
        assert np.allclose(temps, t, rtol=1e-6)


@pytest.fixture(scope="module")
def wear(tmp_path_factory):
    """2.5 h of simulated wrist wear, as .npy (block sums), .csv and .parquet (chunks)."""
    sim = simulate.free_living(simulate.random_sensor("g", rng=5), hours=2.5, fs=FS, rng=5)
    d = tmp_path_factory.mktemp("wear")
    acc = sim.recording.acc.astype(np.float32)
    np.save(d / "wear.npy", acc)
    rec = accelcal.Recording(acc.astype(np.float64), FS, "g",
                             time=1.7e9 + np.arange(len(acc)) / FS,
                             temperature=25.0 + np.sin(np.arange(len(acc)) / 5e4))
    write_table(d / "wear.parquet", rec)
    write_table(d / "wear.csv", rec)
    return sim, d


@pytest.mark.parametrize("name", ["wear.npy", "wear.parquet", "wear.csv"])
@pytest.mark.parametrize("window", [0.5, 2.0])
def test_the_overview_is_the_samples_at_a_coarser_grain(wear, name, window):
    _sim, d = wear
    p = d / name
    kw = {"fs": FS} if name.endswith(".npy") else {}
    stream = scan(p, chunk_size=7777, **kw)
    ov, found = overview_of(stream, window)
    rec = read(p, **kw)
    assert_overview_is_the_samples(ov, rec, found)


def test_a_recording_of_unknown_length_merges_its_bins(wear, monkeypatch):
    _sim, d = wear
    monkeypatch.setattr(_overview, "BINS", 97)
    stream = scan(d / "wear.csv", chunk_size=5000)
    assert stream.n_samples is None  # a text file: no count before it is read
    ov, found = overview_of(stream, 1.0)
    assert len(ov.bins()[2]) <= 97 and ov.per_bin > 1
    assert_overview_is_the_samples(ov, read(d / "wear.csv"), found)


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(nbs=st.lists(st.integers(0, 40), min_size=1, max_size=8), per=st.integers(1, 9),
       seed=st.integers(0, 2**16))
def test_bins_cut_across_calls_are_the_bins_of_the_whole(nbs, per, seed):
    rng = np.random.default_rng(seed)
    n = sum(nbs)
    mean, lo = rng.normal(size=(n, 3)), rng.normal(size=(n, 3))
    hi = lo + rng.random((n, 3))
    t0 = np.cumsum(rng.random(n))
    ov = _overview.Overview(per_bin=per, size=4, fs=1.0)
    at = 0
    for k in nbs:
        ov.add(mean[at:at + k], lo[at:at + k], hi[at:at + k], t0[at:at + k], None, 4 * k)
        at += k
    ov.finish()
    got = ov.bins()
    if n == 0:
        assert len(got[2]) == 0
        return
    cut = np.arange(0, n, per)
    assert np.array_equal(got[0], np.minimum.reduceat(lo, cut, axis=0))
    assert np.array_equal(got[1], np.maximum.reduceat(hi, cut, axis=0))
    assert np.array_equal(got[2], t0[cut])
    assert np.array_equal(ov.means(), mean.astype(np.float32))


def test_no_overview_unless_asked(wear):
    _sim, d = wear
    with _overview.collecting() as seen:
        pass
    still.detect(scan(d / "wear.npy", fs=FS), window=1.0)
    assert seen == []


def test_the_envelope_of_the_overview_is_the_calibrated_norm_of_the_block_means(wear):
    _sim, d = wear
    p = d / "wear.parquet"
    ov, _found = overview_of(scan(p), 1.0)
    cal = Calibration(np.diag([1.01, 0.99, 1.02]) + 0.003, np.array([0.02, -0.01, 0.03]),
                      temperature=None)
    env = figures.overview_envelope(ov, cal)
    f = np.asarray(ov.means(), dtype=np.float64) @ cal.matrix.T + cal.offset
    norm = np.sqrt((f ** 2).sum(axis=1))
    cut = np.arange(0, len(norm), ov.per_bin)
    assert np.allclose(env.lo[:, 3], np.minimum.reduceat(norm, cut))
    assert np.allclose(env.hi[:, 3], np.maximum.reduceat(norm, cut))
    lo, hi, t0 = ov.bins()
    assert np.array_equal(env.lo[:, :3], lo) and np.array_equal(env.hi[:, :3], hi)
    assert np.array_equal(env.time, t0 - t0[0])
    assert env.t0 == t0[0] and env.block == ov.per_bin * ov.size and env.norm_of == ov.size


# ---------------------------------------------------------------------------------------
# the figures drawn by workers


def _masked(page: str) -> str:
    return re.sub(r"\d{4}-\d\d-\d\d \d\d:\d\d UTC", "DATE", page)


@pytest.fixture(scope="module")
def session():
    sim = simulate.lab_session(n_poses=14, rng=3)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", accelcal.AccelcalWarning)
        return sim.recording, accelcal.calibrate(sim.recording)


def workers(n: int):
    """Figure workers in the test process (which runs threads: forked from the server)."""
    return _draw.workers(n, method="forkserver")


def test_workers_draw_the_same_page_byte_for_byte(session):
    rec, res = session
    here = render_report(res, recording=rec)
    with workers(2):
        assert _draw._pool is not None
        there = render_report(res, recording=rec)
        assert _draw._pending == {}  # every figure put in its place
    assert _masked(there) == _masked(here)
    assert here.count("data:image/png;base64,") >= 3
    assert _draw._prefix not in there


def test_many_figures_each_in_its_place(session):
    _rec, res = session
    d = res.diagnostics
    want = [_draw.drawn(figures.temperature_figure, np.arange(3.0) + k, d.residuals_mg[:3],
                        None) for k in range(12)]
    assert len(set(want)) == 12
    with workers(2):
        tokens = [_draw.drawn(figures.temperature_figure, np.arange(3.0) + k,
                              d.residuals_mg[:3], None) for k in range(12)]
        page = _draw.resolved("|".join(tokens))
    assert page.split("|") == want  # no token is the start of another


def test_the_platforms_without_fork_or_a_threaded_process_draw_here(monkeypatch):
    monkeypatch.setattr(_draw.threading, "active_count", lambda: 2)
    with _draw.workers(2):
        assert _draw._pool is None
    monkeypatch.setattr(_draw.threading, "active_count", lambda: 1)
    monkeypatch.setattr(_draw.sys, "platform", "darwin")
    with _draw.workers(2):
        assert _draw._pool is None


def test_an_error_inside_stops_the_workers_at_once():
    with pytest.raises(KeyboardInterrupt), workers(2):
        procs = list(_draw._pool._processes.values())
        assert procs
        raise KeyboardInterrupt
    assert _draw._pool is None
    assert not any(proc.is_alive() for proc in procs)


def test_a_figure_a_worker_cannot_draw_is_drawn_here(session):
    _rec, res = session

    class Unpicklable(np.ndarray):
        def __reduce__(self):
            raise TypeError("this array does not pickle")

    per = res.still
    mid = np.asarray(0.5 * (per.t_start + per.t_stop)).view(Unpicklable)
    d = res.diagnostics
    want = _draw.drawn(figures.norm_error_figure, np.asarray(mid), d.residuals_mg,
                       d.residuals_before_mg)
    with workers(1):
        token = _draw.drawn(figures.norm_error_figure, mid, d.residuals_mg,
                            d.residuals_before_mg)
        assert token.startswith(_draw._prefix)
        assert _draw.resolved(f"<img src='{token}'>") == f"<img src='{want}'>"


def test_a_worker_that_never_answers_is_not_waited_for(session, monkeypatch):
    _rec, res = session
    d = res.diagnostics
    want = _draw.drawn(figures.temperature_figure, np.arange(3.0), d.residuals_mg[:3], None)
    monkeypatch.setattr(_draw, "_WAIT", 0.0)
    with workers(1):
        _draw._pool.submit(time.sleep, 2.0)  # the one worker busy: the figure waits behind
        token = _draw.drawn(figures.temperature_figure, np.arange(3.0), d.residuals_mg[:3],
                            None)
        assert _draw.resolved(token) == want


def test_a_figures_error_is_raised_as_if_drawn_here(session):
    with workers(1), pytest.raises(ValueError):  # x and y of different lengths
        token = _draw.drawn(figures.temperature_figure, np.zeros(3), np.zeros(4), None)
        _draw.resolved(token)
    assert _draw._pending == {}


def test_a_long_recording_is_reported_without_a_second_pass(wear, tmp_path, capsys,
                                                           monkeypatch):
    _sim, d = wear

    def no_second_pass(*_a, **_k):
        raise AssertionError("the report read the recording again for its envelope")

    monkeypatch.setattr(figures, "envelope", no_second_pass)
    out = tmp_path / "r.html"
    code, _out, err = cli_call(capsys, "report", d / "wear.npy", "--fs", FS, "-o", out)
    assert code == 0, err
    page = out.read_text()
    assert page.count("data:image/png;base64,") >= 3 and _draw._prefix not in page
    assert Path(out).stat().st_size > 10_000
