"""The still-period detector."""

from __future__ import annotations

import itertools
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import accelcal
from accelcal import InputError, simulate
from accelcal.still import find_still, still_from_points


def _inside(periods, truth: np.ndarray) -> np.ndarray:
    """Fraction of each detected period's samples inside some true still interval."""
    out = []
    for a, b in zip(periods.start, periods.stop, strict=True):
        overlap = np.clip(np.minimum(b, truth[:, 1]) - np.maximum(a, truth[:, 0]), 0, None)
        out.append(overlap.max() / (b - a))
    return np.array(out)


@pytest.mark.parametrize("units", ["g", "m/s^2", "counts"])
def test_lab_session_periods_match_the_truth(units):
    sim = simulate.lab_session(simulate.random_sensor(units, rng=1), n_poses=20, rng=2)
    p = find_still(sim.recording)
    assert len(p) == 20
    assert np.all(_inside(p, sim.still) == 1.0)
    used = p.n.sum() / np.diff(sim.still, axis=1).sum()
    assert used > 0.9  # periods keep nearly every still sample


def test_threshold_follows_the_units():
    sim = simulate.lab_session(rng=3)
    # raw units nobody could guess (norm ~3): no unit-based clamp of the threshold
    base = replace(sim.recording, units="unknown", acc=sim.recording.acc * 3.0)
    p1 = find_still(base)
    scaled = replace(base, acc=base.acc * 1000.0 + 5000.0)
    p2 = find_still(scaled)
    assert np.array_equal(p1.start, p2.start) and np.array_equal(p1.stop, p2.stop)
    assert p2.threshold == pytest.approx(1000.0 * p1.threshold, rel=1e-6)


@pytest.mark.parametrize("chunk", [7, 37, 1000, 4096])
def test_tiny_chunks_give_the_whole_array_result(chunk):
    rec = simulate.lab_session(n_poses=10, rng=4).recording
    whole = find_still(rec)
    parts = find_still(list(rec.chunks(chunk)))
    assert np.array_equal(whole.start, parts.start)
    assert np.array_equal(whole.stop, parts.stop)
    assert np.allclose(whole.t_stop, parts.t_stop, rtol=1e-12)
    assert np.allclose(whole.mean, parts.mean, rtol=1e-12)
    assert np.allclose(whole.std, parts.std, rtol=1e-9)


def test_array_input_needs_fs():
    acc = simulate.lab_session(n_poses=10, rng=4).recording.acc
    assert len(find_still(acc, fs=100.0)) == 10
    with pytest.raises(InputError, match="`fs`"):
        find_still(acc)


def test_free_living_periods_are_really_still():
    sim = simulate.free_living(hours=6, fs=50, rng=5)
    p = find_still(sim.recording)
    assert len(p) > 0.8 * len(sim.still)
    frac = _inside(p, sim.still)
    assert np.all(frac >= 0.98), frac.min()


def test_saturated_periods_are_excluded():
    sensor = simulate.random_sensor("g", rng=6)
    sensor = replace(sensor, range_g=0.9)  # one axis rails whenever it points up or down
    sim = simulate.lab_session(sensor, n_poses=16, rng=6)
    p = find_still(sim.recording)
    centre = sensor.truth.centre
    assert np.all(np.abs(p.mean - centre) < 0.9 - 1e-9)
    assert p.info["saturated_blocks"] > 0


def test_flat_imputed_data_is_not_still():
    rec = simulate.lab_session(n_poses=8, rng=7).recording
    acc = rec.acc.copy()
    acc[200:3000] = acc[200]  # idle-sleep style: the last value repeated
    p = find_still(replace(rec, acc=acc))
    assert not np.any((p.start < 3000) & (p.stop > 200 + 100))
    assert p.info["flat_blocks"] > 50


def test_slow_rotation_is_not_a_pose():
    fs = 100.0
    t = np.arange(int(60 * fs)) / fs
    ang = np.deg2rad(90.0) * t / t[-1]  # 1.5 deg/s: every 1-s window looks quiet
    f = np.column_stack([np.sin(ang), np.zeros_like(ang), np.cos(ang)])
    rng = np.random.default_rng(8)
    acc = f + rng.normal(0, 0.004, f.shape)
    p = find_still(acc, fs=fs)
    spread = np.rad2deg(np.deg2rad(90.0) * (p.stop - p.start) / len(t))
    assert np.all(spread < 3.0)  # no period blends more than a few degrees of rotation


def test_points_table():
    pts = np.array([[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0], [-1.0, 0, 0]])
    p = still_from_points(pts, units="g")
    assert len(p) == 4 and np.all(p.n == 1) and np.all(np.isnan(p.std))
    with pytest.raises(InputError, match="NaN"):
        still_from_points(np.array([[1.0, np.nan, 0.0]]))


@pytest.mark.parametrize(("kw", "word"), [({"window": 0}, "`window`"),
                                          ({"threshold": -1}, "`threshold`"),
                                          ({"min_duration": -2}, "`min_duration`")])
def test_bad_settings(kw, word):
    rec = simulate.lab_session(n_poses=4, rng=0).recording
    with pytest.raises(InputError, match=word):
        find_still(rec, **kw)


def test_temperature_and_pose_are_carried():
    sim = simulate.tumble(rng=3)
    rec = replace(sim.recording, temperature=np.linspace(20.0, 24.0, len(sim.recording)))
    p = find_still(rec)
    assert list(p.pose) == [0, 1, 2, 3, 4, 5]
    mid = (p.start + p.stop) / 2 / len(rec)
    assert np.allclose(p.temperature, 20.0 + 4.0 * mid, atol=0.02)


def test_calibrate_reports_when_nothing_is_still():
    rng = np.random.default_rng(0)
    acc = rng.normal(0, 0.5, (6000, 3))
    with pytest.raises(accelcal.InsufficientDataError):
        accelcal.calibrate(acc, fs=100.0)


def test_threshold_is_clamped_in_physical_units():
    rec = simulate.lab_session(simulate.random_sensor("g", rng=1, noise_mg=0.2), rng=1).recording
    assert find_still(rec).threshold == pytest.approx(0.005)  # quiet sensor: 5 mg at least
    noisy = np.random.default_rng(0).normal(0, 0.5, (6000, 3))
    p = find_still(accelcal.Recording(noisy, 100.0, "g"))
    assert p.threshold == pytest.approx(0.040) and len(p) == 0


@pytest.mark.parametrize("units", ["g", "counts"])
def test_hand_held_poses_after_a_rest_on_the_table(units):
    """A quiet sensor rests first (its noise sets the floor), then is held by hand in 20
    poses whose tremor is several times that noise: calibrate looks again at a higher
    threshold, says so, and recovers the truth."""
    rng = np.random.default_rng(1)
    sensor = simulate.random_sensor(units, rng=rng, noise_mg=1.0)
    rest = simulate.lab_session(sensor, directions=[[0, 0, 1.0]], pose_seconds=(60, 60), rng=rng)
    poses = simulate.lab_session(sensor, n_poses=20, tremor_mg=8.0, rng=rng)
    rec = accelcal.Recording(np.vstack([rest.recording.acc, poses.recording.acc]), 100.0, units)
    assert len(find_still(rec)) < 5  # at the floor's threshold only the rest is still
    with pytest.warns(accelcal.AccelcalWarning, match="held by hand"):
        res = accelcal.calibrate(rec)
    assert len(res.still) == 21
    est, truth = res.calibration.canonical(), sensor.truth.canonical()
    sd = np.concatenate([res.uncertainty.matrix.ravel(), res.uncertainty.offset])
    err = np.concatenate([(est.matrix - truth.matrix).ravel(), est.offset - truth.offset])
    z = err[sd > 0] / sd[sd > 0]
    assert np.all(np.abs(z) < 4.5), z


@pytest.mark.parametrize("lsb", [1 / 256, 1 / 64])
def test_coarse_quantisation_is_not_saturation(lsb):
    sim = simulate.tumble(tilt_deg=0.0, rng=3)
    acc = np.round(sim.recording.acc / lsb) * lsb  # poses flat on their up axis
    assert len(find_still(replace(sim.recording, acc=acc))) == 6


def test_dropping_motion_blocks_changes_nothing(monkeypatch):
    """Blocks too agitated for any window to be still are counted, not stored: the periods
    (and the noise floor) are those of the full block table."""
    rec = simulate.free_living(hours=2, fs=50, rng=8).recording
    kept = find_still(rec)
    assert kept.info["blocks_kept"] < 0.8 * kept.info["blocks"]
    monkeypatch.setattr("accelcal.still._cap", lambda units, threshold: None)
    full = find_still(rec)
    assert full.info["blocks_kept"] == full.info["blocks"]
    assert np.array_equal(kept.start, full.start) and np.array_equal(kept.stop, full.stop)
    assert np.allclose(kept.mean, full.mean, rtol=1e-12)
    assert kept.threshold == pytest.approx(full.threshold, rel=0.02)


def _rss_kb(field: str) -> int:
    lines = Path("/proc/self/status").read_text().splitlines()
    return next(int(line.split()[1]) for line in lines if line.startswith(field))


def test_detector_memory_follows_the_chunk_and_the_rests_not_the_samples():
    # 22 h at 100 Hz (192 MB as one float64 array), streamed in 2^18-row chunks: mostly
    # motion with a 5-minute rest every hour, in a new orientation each time. Resident
    # memory, not tracemalloc: the block table is reserved for every block the recording
    # could keep, and only the pages that kept blocks fill become resident.
    from accelcal import Recording, RecordingStream

    try:
        Path("/proc/self/clear_refs").write_text("5")  # resets VmHWM to the current RSS
    except OSError:
        pytest.skip("needs Linux /proc/self/clear_refs to measure peak resident memory")
    fs, chunk, n = 100.0, 1 << 18, 8_000_000
    hour = int(3600 * fs)
    poses = simulate.random_directions(n // hour + 1, rng=7)

    def chunks():
        rng = np.random.default_rng(5)
        for start in range(0, n, chunk):
            i = start + np.arange(min(chunk, n - start))
            rest = (i % hour) < 300 * fs
            acc = poses[i // hour] + rng.normal(0.0, np.where(rest, 0.002, 0.3)[:, None],
                                                (len(i), 3))
            yield Recording(acc, fs, "g")

    stream = RecordingStream(chunks, fs, "g", n_samples=n)
    before = _rss_kb("VmRSS") * 1024
    periods = find_still(stream)
    grew = _rss_kb("VmHWM") * 1024 - before
    assert len(periods) == len(poses)
    kept = periods.info["blocks_kept"]
    chunk_bytes = chunk * 3 * 8
    # a few chunks of the generator's own temporaries, ~90 B per kept block (a table whose
    # every reserved page were touched would add ~28 MB and fail this)
    assert grew < 6 * chunk_bytes + 100 * kept, (grew, kept)
    assert grew < 0.25 * n * 3 * 8


@pytest.mark.parametrize("fs", [50.0, 25.0, 12.5])
def test_ggir_windows_are_whole_aligned_windows_with_numpy_statistics(fs):
    # merge=False: every period is one non-overlapping window, on the window grid, with
    # the mean and std of exactly its samples (at 25 and 12.5 Hz too, where a 10-s window
    # is no whole number of quarter-window blocks)
    rec = simulate.free_living(hours=2.0, fs=fs, rng=6).recording
    p = find_still(rec, window=10.0, threshold=0.013, min_duration=0.0, merge=False)
    size = int(10 * fs)  # samples per 10-s window
    assert len(p) > 20
    assert np.all(p.stop - p.start == size)
    assert np.all(p.start % size == 0)
    for a, b, mean, std in zip(p.start, p.stop, p.mean, p.std, strict=True):
        np.testing.assert_allclose(mean, rec.acc[a:b].mean(axis=0), rtol=1e-12)
        np.testing.assert_allclose(std, rec.acc[a:b].std(axis=0, ddof=1), rtol=1e-6)
    assert np.all(p.std.max(axis=1) <= 0.013)


def test_all_nan_or_empty_input_is_a_clear_error():
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no RuntimeWarning on the way to the error
        with pytest.raises(InputError, match=r"NaN or infinite values \(first at row 0\)"):
            accelcal.calibrate(np.full((1000, 3), np.nan), fs=100.0)
        with pytest.raises(InputError, match="holds no samples"):
            find_still([accelcal.Recording(np.zeros((0, 3)), 100.0, "g")])


def test_a_forked_child_can_still_use_the_threaded_kernel(monkeypatch):
    import multiprocessing as mp

    from accelcal import _blocks

    if "fork" not in mp.get_all_start_methods():
        pytest.skip("needs the fork start method")
    monkeypatch.setattr(_blocks, "_PARALLEL_ROWS", 1000)
    rec = simulate.lab_session(n_poses=10, rng=4).recording
    n = len(find_still(rec))  # the parent makes the worker pool
    ctx = mp.get_context("fork")
    with ctx.Pool(1) as pool:  # the child must not wait on the parent's (absent) threads
        got = pool.apply_async(_count_still, (rec,)).get(timeout=60)
    assert got == n == 10


def _count_still(rec) -> int:
    return len(find_still(rec))


def test_a_drift_at_the_end_of_a_rest_is_trimmed():
    """A rest whose last half second has crept 3 mg (a motion onset, far below the
    threshold) ends where the creep starts: its blocks' means depart from the rest's by
    many standard errors."""
    fs, rng = 100.0, np.random.default_rng(3)
    acc = np.array([0.0, 0.0, 1.0]) + rng.normal(0.0, 0.001, (3000, 3))
    acc[1950:2000, 0] += 0.003  # the last 2 blocks of the rest
    acc[2000:] += rng.normal(0.0, 0.3, (1000, 3))  # then motion
    periods = find_still(acc, fs=fs)
    assert len(periods) == 1
    assert acc[1900:2000].std(axis=0).max() < periods.threshold  # its windows pass as still
    assert periods.start[0] == 0 and periods.stop[0] == 1950


def test_trimming_many_pieces_at_once_equals_trimming_one_at_a_time():
    """The pieces trimmed side by side end where the rule, one piece and one step at a
    time, ends them."""
    from accelcal import still

    rng = np.random.default_rng(11)
    sizes = rng.integers(1, 30, 200)
    mean = rng.normal(0.0, 1.0, (sizes.sum(), 3)) * 1e-3
    edges = np.concatenate([[0], np.cumsum(sizes)])
    for a, z in itertools.pairwise(edges):  # drifting edges on many pieces
        k = rng.integers(0, 4)
        mean[a:a + k] += rng.choice([0.0, 5e-3], (k, 3))
        mean[z - k:z] += rng.choice([0.0, 5e-3], (k, 3))
    nb = len(mean)
    b = {"n": np.full(nb, 25, np.int32), "mean": mean,
         "m2": rng.gamma(4.0, 24 * 1e-6 / 4, (nb, 3)).astype(np.float32),
         "temp": np.full(nb, np.nan, np.float32)}
    pieces = np.column_stack([edges[:-1], edges[1:]])
    rs = still._RunStats(b, *pieces.T)
    got = still._trim_all(rs, b, pieces)

    def one(i, j):
        var = np.maximum(np.median(b["m2"][i:j] / 24.0, axis=0), 1e-300)
        while j - i > 2:
            for edge, rest in ((i, (i + 1, j)), (j - 1, (i, j - 1))):
                n_r, m_r, _, _ = rs.stats(*rest)
                n_e, m_e, _, _ = rs.stats(edge, edge + 1)
                if np.any(np.abs(m_e - m_r) / np.sqrt(var / n_e + var / n_r) > 3.0):
                    i, j = rest
                    break
            else:
                return i, j
        return i, j

    want = np.array([one(int(i), int(j)) for i, j in pieces])
    assert (want != pieces).any(axis=1).sum() > 20  # many pieces lost edges
    np.testing.assert_array_equal(got, want)


@settings(max_examples=80, deadline=None)
@given(n=st.integers(1, 60), q=st.floats(0.0, 1.0), seed=st.integers(0, 2**32 - 1))
def test_the_noise_floor_quantile_is_numpys(n, q, seed):
    from accelcal.still import _quantile

    x = np.random.default_rng(seed).gamma(2.0, 0.002, n).astype(np.float32)
    assert _quantile(x, q) == pytest.approx(float(np.quantile(x, q)), rel=2e-7)


@pytest.mark.parametrize("fs, size", [(10.0, 3), (30.0, 8), (50.0, 13), (100.0, 25),
                                      (12.5, 3)])
def test_blocks_round_to_the_nearest_sample_and_the_window_says_so(fs, size):
    """A quarter window of 2.5 samples is 3 (halves go up, not to even), and the detector
    reports the window it used."""
    sim = simulate.lab_session(n_poses=6, fs=fs, rng=1)
    periods = find_still(sim.recording, window=1.0)
    assert periods.info["block_samples"] == size
    assert periods.info["window"] == pytest.approx(4 * size / fs)
    assert periods.info["window_requested"] == 1.0


@pytest.mark.parametrize("lsb", [1 / 300, 1 / 1000, 1 / 4096])
def test_quantised_noise_at_rest_is_not_a_rail(lsb):
    """A sensor at rest reaches the top of its own noise in many quiet blocks: that level
    is no sensor limit (it marked every block saturated, and found no still period)."""
    from accelcal.noise import simulate_rest

    rec = simulate_rest(5 / 60, 100.0, rng=2)  # 1 mg per sample: 0.25-3 counts of noise
    rec = replace(rec, acc=np.round(rec.acc / lsb), units="counts")
    p = find_still(rec)
    assert p.info["saturated_blocks"] == 0
    assert len(p) == 1 and p.n.sum() == len(rec)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), thr=st.sampled_from([1e-3, 3e-3, 1e-2]),
       poses=st.booleans())
def test_runs_split_as_the_greedy_rule_one_block_at_a_time(seed, thr, poses):
    """A run is cut where the plain greedy rule, one block at a time, cuts it: a period
    grows while its spread stays within the threshold and its pose stays one."""
    from accelcal import still

    rng = np.random.default_rng(seed)
    nb = int(rng.integers(2, 400))
    mean = np.cumsum(rng.normal(0.0, thr / 3, (nb, 3)), axis=0)
    mean[rng.random(nb) < 0.02] += 5 * thr  # a jolt now and then
    b = {"n": np.full(nb, 25, np.int32), "mean": mean,
         "m2": rng.gamma(4.0, 24 * (thr / 4) ** 2 / 4, (nb, 3)).astype(np.float32),
         "temp": np.full(nb, np.nan, np.float32)}
    pose = (np.cumsum(rng.random(nb) < 0.03) if poses else np.zeros(nb)).astype(np.int8)
    rs = still._RunStats(b, np.array([0]), np.array([nb]))

    def plain(i, j):
        if np.all(rs.stats(i, j)[2] <= thr) and np.all(pose[i:j] == pose[i]):
            return [(i, j)]
        out, a = [], i
        for k in range(i + 1, j + 1):
            if k == j:
                out.append((a, k))
                break
            if np.any(rs.stats(a, k + 1)[2] > thr) or pose[k] != pose[a]:
                out.append((a, k))
                a = k
        return out

    assert still._split_run(rs, 0, nb, thr, pose) == plain(0, nb)
