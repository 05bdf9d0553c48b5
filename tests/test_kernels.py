"""The per-block reductions in use (compiled, or numpy: `ACCELCAL_KERNELS`) against plain
numpy."""

from __future__ import annotations

import itertools
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import accelcal
from accelcal import InputError, Recording, RecordingStream, _blocks, simulate
from accelcal._kernel_path import kernels as _kernels
from accelcal.io import read
from accelcal.pipeline import to_stream
from accelcal.still import find_still
from helpers import needs_real, real


def _reference(acc: np.ndarray, size: int) -> tuple[np.ndarray, ...]:
    """Mean, squared deviations, min and max per block, one block at a time."""
    rows = []
    for start in range(0, len(acc), size):
        b = acc[start:start + size]
        mean = b.mean(axis=0)
        rows.append((mean, ((b - mean) ** 2).sum(axis=0), b.min(axis=0), b.max(axis=0)))
    return tuple(np.array(r) for r in zip(*rows, strict=True))


def _stats(acc: np.ndarray, size: int) -> tuple[np.ndarray, ...]:
    nb = -(-len(acc) // size)
    out = tuple(np.empty((nb, 3)) for _ in range(4))
    _kernels.block_stats(acc, len(acc), size, *out)
    return out


@settings(max_examples=60, deadline=None)
@given(m=st.integers(1, 300), size=st.integers(1, 40), offset=st.sampled_from([0.0, 1.0, 3e4]),
       seed=st.integers(0, 2**32 - 1), n_bad=st.integers(0, 3))
def test_block_stats_match_numpy(m, size, offset, seed, n_bad):
    rng = np.random.default_rng(seed)
    acc = offset + rng.normal(0.0, 0.01, (m, 3))
    bad = np.zeros((m, 3), dtype=bool)
    for _ in range(n_bad):  # NaN and inf samples: their block's axis becomes NaN
        i, j = rng.integers(m), rng.integers(3)
        acc[i, j] = rng.choice([np.nan, np.inf, -np.inf])
        bad[i, j] = True
    mean, m2, lo, hi = _stats(acc, size)
    ref = _reference(np.where(bad, 0.0, acc), size)
    starts = np.arange(0, m, size)
    hit = np.logical_or.reduceat(bad, starts, axis=0)
    for got, want, tol in zip((mean, m2, lo, hi), ref, (1e-9 * (1 + offset), 1e-12, 0, 0),
                              strict=True):
        assert np.all(np.isnan(got[hit]))
        np.testing.assert_allclose(got[~hit], want[~hit], rtol=1e-9, atol=tol)


@pytest.mark.parametrize("layout", ["fortran", "fortran slice", "column slice", "reversed"])
def test_block_stats_read_any_strides_without_a_copy(layout):
    """A Fortran-ordered array (as a data frame gives), its slices and other strided views
    give the statistics of their contiguous copy, to the bit."""
    rng = np.random.default_rng(7)
    c = 3e4 + rng.normal(0.0, 1.0, (1003, 3))
    view = {"fortran": np.asfortranarray(c), "fortran slice": np.asfortranarray(c)[17:900],
            "column slice": np.column_stack([c, c])[:, 1:4], "reversed": c[::-2]}[layout]
    assert not view.flags.c_contiguous and _blocks._samples(view) is view
    for got, want in zip(_stats(view, 25), _stats(np.ascontiguousarray(view), 25),
                         strict=True):
        np.testing.assert_array_equal(got, want)


def test_squared_deviations_do_not_cancel_for_large_counts():
    # 16-bit counts near 33000 with a spread of a few counts: the naive sum of squares
    # about zero would lose every digit of the variance
    rng = np.random.default_rng(0)
    acc = 33123.0 + rng.integers(-3, 4, (1000, 3)).astype(float)
    _, m2, _, _ = _stats(acc, 1000)
    np.testing.assert_allclose(m2[0], ((acc - acc.mean(axis=0)) ** 2).sum(axis=0), rtol=1e-12)


def test_block_mean_ignores_non_finite_values():
    x = np.array([1.0, np.nan, 3.0, np.inf, np.nan, np.nan, 5.0])
    out = np.empty(3)
    _kernels.block_mean(x, len(x), 3, out)
    np.testing.assert_array_equal(out, [2.0, np.nan, 5.0])


def test_short_buffers_are_refused():
    acc = np.zeros((10, 3))
    small = np.empty((1, 3))
    with pytest.raises(ValueError, match="mean holds 24 bytes, 6 items of 8 are needed"):
        _kernels.block_stats(acc, 10, 5, small, np.empty((2, 3)), np.empty((2, 3)),
                             np.empty((2, 3)))
    with pytest.raises(ValueError, match=r"acc must be an aligned \(>= 11, 3\) float64"):
        _kernels.block_stats(acc, 11, 5, *(np.empty((3, 3)) for _ in range(4)))
    # other types, byte orders and shapes; float32 samples one byte off their alignment
    unaligned = np.frombuffer(np.zeros(121, np.uint8).data, np.float32, 30, 1).reshape(10, 3)
    for wrong in (acc.astype(np.float16), acc.astype(np.uint16), acc.astype(np.int64),
                  acc[:, :2], acc.astype(">f8"), acc.astype(">i2"), unaligned):
        with pytest.raises(ValueError, match="acc must be an aligned"):
            _kernels.block_stats(wrong, 10, 5, *(np.empty((2, 3)) for _ in range(4)))
    with pytest.raises(ValueError, match="size >= 1"):
        _kernels.block_mean(np.zeros(4), 4, 0, np.empty(4))
    with pytest.raises(ValueError, match="not huge"):  # no size product may overflow
        _kernels.block_stats(acc, 2**62, 4, *(np.empty((3, 3)) for _ in range(4)))
    with pytest.raises(ValueError, match="n holds 8 bytes, 3 items of 4 are needed"):
        _kernels.window_std(np.zeros(2, np.int32), np.zeros((3, 3)),
                            np.zeros((3, 3), np.float32), 3, 2, np.empty((2, 3), np.float32))


@pytest.mark.parametrize("row", [0, 24, 25, 4999, 5000, 9999])
def test_the_first_non_finite_sample_is_found_in_any_chunking(row):
    rng = np.random.default_rng(row)
    acc = rng.normal(0.0, 0.01, (10_000, 3)) + np.array([0.0, 0.0, 1.0])
    acc[row, 2] = np.nan
    acc[min(row + 3000, 9999), 0] = np.inf  # a later one does not move the answer
    rec = Recording(acc, 100.0, "g")
    for chunk in (37, 1000, 1 << 20):
        assert find_still(list(rec.chunks(chunk))).info["first_non_finite"] == row
    with pytest.raises(InputError, match=f"first at row {row}\\)"):
        accelcal.calibrate(acc, fs=100.0)
    stream = RecordingStream(lambda: rec.chunks(1000), rec.fs, rec.units)
    for data in (rec, stream):  # one rule for arrays, recordings and streams
        with pytest.raises(InputError, match=f"first at row {row}\\); remove or interpolate"):
            accelcal.calibrate(data)
    with pytest.raises(InputError, match=f"first at row {row}\\)"):
        accelcal.calibrate(rec, method="ggir")


def test_threaded_blocks_equal_one_thread(monkeypatch):
    sim = simulate.free_living(hours=1.0, rng=4)
    one = find_still(sim.recording)
    monkeypatch.setattr(_blocks, "_PARALLEL_ROWS", 1000)
    monkeypatch.setattr(_blocks, "_threads", lambda: 3)
    many = find_still(sim.recording)
    assert len(one) > 3
    for name in ("start", "stop", "n", "mean", "std", "t_start", "t_stop"):
        np.testing.assert_array_equal(getattr(many, name), getattr(one, name))


@settings(max_examples=40, deadline=None)
@given(nb=st.integers(1, 30), size=st.integers(2, 12), w=st.integers(1, 6),
       offset=st.sampled_from([0.0, 3e4]), seed=st.integers(0, 2**32 - 1))
def test_window_std_pools_blocks_exactly(nb, size, w, offset, seed):
    w = min(w, nb)
    rng = np.random.default_rng(seed)
    acc = offset + rng.normal(0.0, 1.0, (nb * size, 3)) * rng.uniform(0.001, 1.0, (nb, 1, 1)) \
        .repeat(size, axis=1).reshape(-1, 1)
    mean, m2, _, _ = _stats(acc, size)
    out = np.empty((nb - w + 1, 3), dtype=np.float32)
    n = np.full(nb, size, dtype=np.int32)
    _kernels.window_std(n, mean, m2.astype(np.float32), nb, w, out)
    want = [acc[a * size:(a + w) * size].std(axis=0, ddof=1) for a in range(nb - w + 1)]
    np.testing.assert_allclose(out, np.array(want), rtol=1e-5, atol=1e-9)


def _keep_reference(mean, m2, lo, hi, bound, level, count, rail_m2):
    """block_keep in plain numpy, the rails folded chunk by chunk as a whole."""
    flat = np.all(hi == lo, axis=1)
    keep = ~np.any(m2 > bound, axis=1) | flat
    for k in range(6):
        sign, v = (1.0, hi[:, k].astype(np.float32)) if k < 3 else \
            (-1.0, lo[:, k - 3].astype(np.float32))
        v = v.astype(np.float64)
        ok = np.isfinite(v)
        if not ok.any():
            continue
        best = (v[ok] * sign).max()
        if best > level[k] * sign:
            level[k], count[k], rail_m2[k] = best * sign, 0, 0.0
        if best == level[k] * sign:
            at = ok & (v * sign == best)
            count[k] += int(at.sum())
            rail_m2[k] = max(rail_m2[k], float(np.max(m2[at, k % 3])))
    bad = np.flatnonzero(~np.isfinite(mean).all(axis=1))
    return np.flatnonzero(keep), flat, (int(bad[0]) if len(bad) else -1)


@settings(max_examples=60, deadline=None)
@given(nb=st.integers(0, 60), seed=st.integers(0, 2**32 - 1), n_bad=st.integers(0, 3),
       bound=st.sampled_from([0.0, 1e-4, 1e-2, np.inf]), chunks=st.integers(1, 3))
def test_block_keep_matches_numpy(nb, seed, n_bad, bound, chunks):
    rng = np.random.default_rng(seed)
    # levels on a coarse grid so that extremes tie (rails), some blocks flat
    mean = rng.integers(-3, 4, (nb, 3)) / 2.0
    m2 = rng.choice([0.0, 1e-5, 1e-3, 0.1], (nb, 3))
    half = np.where(m2 > 0, 0.5, 0.0)
    lo, hi = mean - half, mean + half
    for _ in range(n_bad):
        if nb:
            i, j = rng.integers(nb), rng.integers(3)
            mean[i, j] = m2[i, j] = lo[i, j] = hi[i, j] = np.nan
    level, count = np.repeat([-np.inf, np.inf], 3), np.zeros(6, np.int64)
    rail_m2 = np.zeros(6)
    ref_level, ref_count, ref_m2 = level.copy(), count.copy(), rail_m2.copy()
    edges = np.linspace(0, nb, chunks + 1).astype(int)
    for a, z in itertools.pairwise(edges):
        k_nb = z - a
        t = {"mean": np.empty((k_nb, 3)), "m2": np.empty((k_nb, 3), np.float32),
             "lo": np.empty((k_nb, 3), np.float32), "hi": np.empty((k_nb, 3), np.float32),
             "flat": np.empty(k_nb, np.bool_)}
        rows = np.empty(k_nb, np.int64)
        parts = [np.ascontiguousarray(x[a:z]) for x in (mean, m2, lo, hi)]
        kept, bad = _kernels.block_keep(*parts, k_nb, bound, level, count, rail_m2, t["mean"],
                                        t["m2"], t["lo"], t["hi"], t["flat"], rows)
        want, flat, want_bad = _keep_reference(*parts, bound, ref_level, ref_count, ref_m2)
        np.testing.assert_array_equal(rows[:kept], want)
        assert bad == want_bad
        np.testing.assert_array_equal(t["mean"][:kept], parts[0][want])
        for name, col in zip(("m2", "lo", "hi"), parts[1:], strict=True):
            np.testing.assert_array_equal(t[name][:kept], col[want].astype(np.float32))
        np.testing.assert_array_equal(t["flat"][:kept], flat[want])
    np.testing.assert_array_equal(level, ref_level)
    np.testing.assert_array_equal(count, ref_count)
    np.testing.assert_array_equal(rail_m2, ref_m2)


def test_block_keep_refuses_short_buffers():
    z = np.zeros((4, 3))
    f = np.zeros((4, 3), np.float32)
    rails = (np.zeros(6), np.zeros(6, np.int64), np.zeros(6))
    with pytest.raises(ValueError, match="t_m2 holds 36 bytes, 12 items of 4 are needed"):
        _kernels.block_keep(z, z, z, z, 4, 1.0, *rails, z, f[:3], f, f,
                            np.zeros(4, np.bool_), np.zeros(4, np.int64))
    with pytest.raises(ValueError, match="rail_count holds 40 bytes"):
        _kernels.block_keep(z, z, z, z, 4, 1.0, rails[0], np.zeros(5, np.int64), rails[2],
                            z, f, f, f, np.zeros(4, np.bool_), np.zeros(4, np.int64))


@settings(max_examples=60, deadline=None)
@given(nb=st.integers(1, 80), k=st.integers(1, 6), seed=st.integers(0, 2**32 - 1),
       ties=st.booleans())
def test_range_median_matches_numpy(nb, k, seed, ties):
    rng = np.random.default_rng(seed)
    m2 = rng.gamma(2.0, 1e-4, (nb, 3)).astype(np.float32)
    if ties:  # repeated values (quantised data, flat blocks)
        m2 = rng.choice([0.0, 1e-4, 2e-4], (nb, 3)).astype(np.float32)
    n = rng.choice([1, 2, 24, 25], nb).astype(np.int32)
    lo = rng.integers(0, nb, k)
    hi = np.minimum(lo + rng.integers(1, 40, k), nb)
    out = np.empty((k, 3))
    _kernels.range_median(m2, n, lo, hi, k, out)
    want = [np.median(m2[a:z] / np.maximum(n[a:z, None] - 1, 1), axis=0)
            for a, z in zip(lo, hi, strict=True)]
    np.testing.assert_array_equal(out, np.array(want))


def test_range_median_is_nan_for_a_nan_and_refuses_bad_ranges():
    m2 = np.ones((4, 3), np.float32)
    m2[2, 1] = np.nan
    out = np.empty((1, 3))
    _kernels.range_median(m2, np.full(4, 5, np.int32), np.array([0]), np.array([4]), 1, out)
    np.testing.assert_array_equal(out, [[0.25, np.nan, 0.25]])
    with pytest.raises(ValueError, match=r"range 0 is \[3, 5\), outside \[0, 4\) or empty"):
        _kernels.range_median(m2, np.full(4, 5, np.int32), np.array([3]), np.array([5]), 1,
                              out)


@settings(max_examples=60, deadline=None)
@given(nb=st.integers(1, 60), k=st.integers(1, 5), seed=st.integers(0, 2**32 - 1),
       temp=st.sampled_from(["none", "some", "all"]))
def test_run_sums_are_numpys_cumulative_sums(nb, k, seed, temp):
    rng = np.random.default_rng(seed)
    n = rng.integers(1, 30, nb).astype(np.int32)
    mean = 3e4 + rng.normal(0.0, 1.0, (nb, 3))
    m2 = rng.gamma(2.0, 1.0, (nb, 3)).astype(np.float32)
    t = (20.0 + rng.normal(0.0, 1.0, nb)).astype(np.float32)
    t[rng.random(nb) < {"none": 1.0, "some": 0.4, "all": 0.0}[temp]] = np.nan
    cuts = np.sort(rng.choice(np.arange(nb + 1), min(2 * k, nb + 1), replace=False))
    lo = np.ascontiguousarray(cuts[0::2][:len(cuts) // 2])
    hi = np.ascontiguousarray(cuts[1::2])
    rows = int((hi - lo).sum())
    out = [np.empty(rows + 1), np.empty((rows + 1, 3)), np.empty((rows + 1, 3)),
           np.empty(rows + 1), np.empty(rows + 1)]
    has = _kernels.run_sums(n, mean, m2, t, lo, hi, len(lo), *out)
    sel = np.concatenate([np.arange(a, z) for a, z in zip(lo, hi, strict=True)]).astype(int)
    ref = np.repeat(mean[lo], hi - lo, axis=0)
    w = n[sel].astype(np.float64)
    c = mean[sel] - ref
    ok = np.isfinite(t[sel].astype(np.float64))
    want = [np.cumsum(w), np.cumsum(c * w[:, None], axis=0),
            np.cumsum(m2[sel] + c * c * w[:, None], axis=0),
            np.cumsum(np.where(ok, t[sel], 0.0) * w), np.cumsum(np.where(ok, w, 0.0))]
    assert has == bool(ok.any())
    for got, exp in zip(out, want, strict=True):
        assert not got[0].any()
        np.testing.assert_array_equal(got[1:], exp)


def test_kernel_threads_follow_the_setting_and_the_cgroup_quota(monkeypatch, tmp_path):
    monkeypatch.setenv("ACCELCAL_THREADS", "3")
    assert _blocks._threads() == 3
    for bad in ("0", "two", "-1", "\u00b2", "1000"):
        monkeypatch.setenv("ACCELCAL_THREADS", bad)
        with pytest.raises(InputError, match=r"ACCELCAL_THREADS=.*whole number of threads"):
            _blocks._threads()
    with pytest.raises(InputError, match="ACCELCAL_THREADS"):  # also for short input
        find_still(np.zeros((1000, 3)), fs=100.0)
    monkeypatch.delenv("ACCELCAL_THREADS")
    v2 = tmp_path / "v2"
    v2.mkdir()
    for text, want in (("max 100000\n", None), ("150000 100000\n", 1.5), ("junk", None)):
        (v2 / "cpu.max").write_text(text)
        assert _blocks._cpu_quota(v2) == want
    v1 = tmp_path / "v1" / "cpu"
    v1.mkdir(parents=True)
    (v1 / "cpu.cfs_period_us").write_text("100000\n")
    for text, want in (("-1\n", None), ("200000\n", 2.0)):
        (v1 / "cpu.cfs_quota_us").write_text(text)
        assert _blocks._cpu_quota(v1.parent) == want
    assert _blocks._cpu_quota(tmp_path / "none") is None
    # 8 CPUs in the affinity mask, a container's quota of 1.5 caps them at 1
    monkeypatch.setattr(_blocks.os, "sched_getaffinity", lambda pid: set(range(8)),
                        raising=False)
    monkeypatch.setattr(_blocks, "_cpu_quota", lambda: 1.5)
    _blocks.usable_cpus.cache_clear()
    try:
        assert _blocks.usable_cpus() == 1 and _blocks._threads() == 1
        monkeypatch.setattr(_blocks, "_cpu_quota", lambda: None)
        _blocks.usable_cpus.cache_clear()
        assert _blocks.usable_cpus() == 8 and _blocks._threads() == 4  # at most 4
    finally:
        monkeypatch.undo()
        _blocks.usable_cpus.cache_clear()


_KERNEL_TYPES = (np.float64, np.float32, np.int16, np.int32)


def _elements(dtype) -> st.SearchStrategy:
    """Any value of the type: NaN, inf and the extremes of floats, the full range of ints."""
    if np.dtype(dtype).kind == "f":
        return st.floats(width=np.dtype(dtype).itemsize * 8)
    info = np.iinfo(dtype)
    return st.integers(int(info.min), int(info.max))


def _layout(base: np.ndarray, layout: str) -> np.ndarray:
    """A view of `base` ((m + 7, 3)) in the given memory layout, of m rows."""
    m = len(base) - 7
    return {"C": lambda: base[:m], "Fortran": lambda: np.asfortranarray(base)[3:m + 3],
            "row slice": lambda: base[::-1][:m], "column slice":
            lambda: np.column_stack([base, base])[:m, 2:5],
            "every other row": lambda: np.repeat(base, 2, axis=0)[:2 * m:2]}[layout]()


def _sequential_reference(acc: np.ndarray, size: int) -> tuple[np.ndarray, ...]:
    """The kernel's operations in numpy (np.cumsum sums in order): per block, the sums of
    the departures from the first sample and of their squares, then mean and m2 from them;
    NaN where those sums or the extremes are not finite."""
    out = []
    for start in range(0, len(acc), size):
        b = acc[start:start + size]
        k, ref = float(len(b)), b[0]
        with np.errstate(invalid="ignore", over="ignore"):
            d = b - ref
            s1, s2 = np.cumsum(d, axis=0)[-1], np.cumsum(d * d, axis=0)[-1]
            lo, hi = b.min(axis=0), b.max(axis=0)
            ok = np.isfinite(s1) & np.isfinite(lo) & np.isfinite(hi)  # NaN or inf in b
            var = s2 - s1 * s1 / k
            stats = (ref + s1 / k, np.where(var > 0.0, var, 0.0), lo, hi)  # inf - inf: 0
        out.append([np.where(ok, s, np.nan) for s in stats])
    return tuple(np.array(c).reshape(-1, 3) for c in zip(*out, strict=True))


@settings(max_examples=150, deadline=None)
@given(data=st.data(), dtype=st.sampled_from(_KERNEL_TYPES), m=st.integers(1, 120),
       size=st.integers(1, 30), layout=st.sampled_from(["C", "Fortran", "row slice",
                                                         "column slice", "every other row"]))
def test_block_stats_of_any_type_are_those_of_its_float64_copy(data, dtype, m, size, layout):
    """float32, int16 and int32 samples, read in place in any strides and in two chunks
    split at a block edge, give the statistics of the samples' float64 copy bit for bit
    (NaN and inf included), which are those of the kernel's sums done in numpy."""
    from hypothesis.extra.numpy import arrays

    base = data.draw(arrays(dtype, (m + 7, 3), elements=_elements(dtype)))
    if base.dtype.kind == "f":  # a few NaN and inf samples in most examples
        for i, j, x in data.draw(st.lists(st.tuples(st.integers(0, m + 6), st.integers(0, 2),
                                                     st.sampled_from([np.nan, np.inf, -np.inf])),
                                           max_size=3)):
            base[i, j] = x
    view = _layout(base, layout)
    assert _blocks._samples(view) is view  # read in place, no copy
    cut = data.draw(st.integers(0, -(-m // size))) * size
    nb = -(-m // size)
    got = tuple(np.empty((nb, 3)) for _ in range(4))
    for rows, r0 in ((view[:cut], 0), (view[cut:], cut // size)):
        if len(rows):
            _kernels.block_stats(rows, len(rows), size, *(g[r0:] for g in got))
    copy = view.astype(np.float64)
    for g, want in zip(got, _stats(copy, size), strict=True):
        np.testing.assert_array_equal(g.view(np.uint64), want.view(np.uint64))
    for g, want in zip(got, _sequential_reference(copy, size), strict=True):
        np.testing.assert_array_equal(g, want)


def _assert_same_periods(got, want) -> None:
    """Every column of two detections, bit for bit, and the detector's facts."""
    assert len(got) == len(want) and got.units == want.units
    for name in ("start", "stop", "t_start", "t_stop", "n", "mean", "std", "temperature",
                 "pose"):
        a, b = getattr(got, name), getattr(want, name)
        assert a.dtype == b.dtype and a.shape == b.shape, name
        assert a.tobytes() == b.tobytes(), name
    assert np.float64(got.threshold).tobytes() == np.float64(want.threshold).tobytes()
    assert got.info == want.info


@pytest.mark.parametrize("session", ["lab", "free-living"])
def test_still_periods_of_float32_and_int16_samples_equal_their_float64_copy(session):
    """A reader's float32 or int16 samples, read in place, give the still periods of the
    same values in float64, at any chunk size (a block split across chunks included)."""
    sim = simulate.lab_session(temperature=(20.0, 30.0), rng=5) if session == "lab" else \
        simulate.free_living(hours=0.5, rng=6)
    rec = sim.recording
    counts = np.clip(np.round(rec.acc * 4096), -32768, 32767).astype(np.int16)
    cases = [(rec, rec),
             (replace(rec, acc=rec.acc.astype(np.float32)),
              replace(rec, acc=rec.acc.astype(np.float32).astype(np.float64))),
             (replace(rec, acc=counts, units="counts"),
              replace(rec, acc=counts.astype(np.float64), units="counts"))]
    for given_, copy in cases:
        assert _blocks._samples(given_.acc) is given_.acc  # no float64 copy of the samples
        whole = find_still(copy)
        assert len(whole) >= (10 if session == "lab" else 3)
        for chunk in (997, 1 << 14, len(rec)):
            _assert_same_periods(find_still(list(given_.chunks(chunk))), whole)
            _assert_same_periods(find_still(list(copy.chunks(chunk))), whole)
    # an array of float32 or int16 reaches the kernel as it is, through either front door
    for acc in (rec.acc.astype(np.float32), counts):
        _assert_same_periods(find_still(acc, fs=rec.fs),
                             find_still(acc.astype(np.float64), fs=rec.fs))
        assert next(iter(to_stream(acc, fs=rec.fs))).acc.dtype == acc.dtype


@needs_real
@pytest.mark.parametrize("rel, per_unit", [("imu_tk/xsens_acc.mat", 1),  # uint16 counts
                                           ("openmovement/example-610-steps.cwa", 256)])
def test_real_counts_and_float32_give_the_periods_of_their_float64_copy(rel, per_unit):
    """A real file's own counts (int16, or int32 above 2^15) and its samples in float32,
    read in place in chunks, give the still periods of the same values in float64."""
    rec = read(real(rel))
    acc = rec.acc.astype(np.float64)
    counts = np.round(acc * per_unit)
    assert np.array_equal(counts, acc * per_unit)  # the file holds whole counts
    itype = np.int16 if np.abs(counts).max() < 2**15 else np.int32
    for given_, units in ((counts.astype(itype), "counts"), (acc.astype(np.float32), rec.units)):
        got = find_still(list(replace(rec, acc=given_, units=units).chunks(4099)))
        want = find_still(replace(rec, acc=given_.astype(np.float64), units=units))
        assert len(want) >= 10
        _assert_same_periods(got, want)
