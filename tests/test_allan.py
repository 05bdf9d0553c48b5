"""Tests of accelcal.noise.allan: the curve against allantools, its intervals, the fast
kernel (offsets, threads, blocks) and the front door's checks."""

from __future__ import annotations

import subprocess
import sys

import allantools
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from accelcal import AccelcalWarning, InputError
from accelcal.noise import _allan as kernel
from accelcal.noise import (
    allan,
    characterise,
    simulate_noise,
    simulate_rest,
)

FS = 100.0


# ---------------------------------------------------------------- Allan deviation itself


@pytest.mark.parametrize("taus", ["octave", "decade", np.array([0.01, 0.05, 0.3, 1.7, 12.0])])
def test_adev_matches_allantools(taus):
    rng = np.random.default_rng(11)
    y = rng.standard_normal((30_000, 3)) * [1e-3, 2e-3, 5e-4] + [0.01, -0.02, 1.0]
    y[:, 1] += np.cumsum(rng.standard_normal(30_000)) * 1e-5  # some random walk on y
    curve = allan(y, FS, taus=taus)
    for j in range(3):
        t_ref, ad_ref, _, n_ref = allantools.oadev(
            y[:, j], rate=FS, data_type="freq", taus=curve.tau
        )
        np.testing.assert_allclose(t_ref, curve.tau, rtol=1e-12)
        np.testing.assert_allclose(curve.adev[:, j], ad_ref, rtol=1e-9)
        np.testing.assert_array_equal(curve.n_clusters, n_ref)


def test_octave_grid_and_shapes():
    y = np.random.default_rng(0).standard_normal(1001)
    curve = allan(y, 10.0)
    assert curve.adev.shape == curve.tau.shape == (9,)  # m = 1 .. 256 <= (1001 - 1) // 2
    np.testing.assert_array_equal(curve.m, 2 ** np.arange(9))
    np.testing.assert_allclose(curve.tau, curve.m / 10.0)
    assert curve.n_axes == 1 and curve.n_samples == 1001
    assert allan(y[:, None], 10.0).adev.shape == (9, 1)
    with pytest.raises(ValueError):
        curve.adev[0] = 1.0  # read-only result


def test_taus_rounded_and_deduplicated():
    y = np.random.default_rng(1).standard_normal(5000)
    curve = allan(y, FS, taus=[0.011, 0.012, 0.02, 0.5, 0.5])
    np.testing.assert_array_equal(curve.m, [1, 2, 50])


def test_edf_is_the_simple_formula_of_sp1065():
    y = np.random.default_rng(2).standard_normal(20_000)
    curve = allan(y, FS)
    white = curve.noise_slope == -0.5
    assert white.sum() >= 10
    for m, edf in zip(curve.m[white], curve.edf[white], strict=True):
        assert edf == pytest.approx(allantools.edf_simple(20_001, m, 0), rel=1e-12)


def test_interval_is_chi_square():
    from scipy import stats

    y = np.random.default_rng(3).standard_normal(5000)
    curve = allan(y, FS, confidence=0.9)
    nu = curve.edf
    low = curve.adev * np.sqrt(nu / stats.chi2.ppf(0.95, nu))
    high = curve.adev * np.sqrt(nu / stats.chi2.ppf(0.05, nu))
    np.testing.assert_allclose(curve.adev_low, low, rtol=1e-12)
    np.testing.assert_allclose(curve.adev_high, high, rtol=1e-12)


@settings(max_examples=25, deadline=None)
@given(
    scale=st.floats(1e-6, 1e6) | st.floats(-1e6, -1e-6),
    offset=st.floats(-1e3, 1e3),
)
def test_adev_scales_and_ignores_offsets(scale, offset):
    y = np.random.default_rng(4).standard_normal(2000)
    base = allan(y, FS).adev
    np.testing.assert_allclose(allan(scale * y + offset, FS).adev, abs(scale) * base, rtol=1e-6)


def test_simulated_coefficients_have_the_standard_adev():
    """The simulator's white and random-walk terms are exact in expectation."""
    n = 400_000
    white = allan(simulate_noise(n, FS, white=2e-3, rng=5), FS)
    np.testing.assert_allclose(white.adev[:6], 2e-3 / np.sqrt(white.tau[:6]), rtol=0.01)
    rw = allan(simulate_noise(n, FS, random_walk=1e-4, rng=6), FS)
    np.testing.assert_allclose(rw.adev[:6], 1e-4 * np.sqrt(rw.tau[:6] / 3), rtol=0.015)


def _allantools_oavar(y, m):
    """The overlapping Allan variance of every column by allantools (the reference kernel)."""
    cols = [allantools.oadev(y[:, j], rate=1.0, data_type="freq", taus=m.astype(float))
            for j in range(y.shape[1])]
    for t_ref, *_ in cols:
        np.testing.assert_array_equal(t_ref, m)
    return np.column_stack([c[1] for c in cols]) ** 2


@pytest.mark.parametrize("case", ["rest", "rest_rw_decade", "counts", "one_axis"])
def test_readings_from_the_kernel_equal_those_from_allantools(case, monkeypatch):
    """Every reading (N, B, K, their intervals, the reasons) is what the allantools variances
    give: the fast kernel changes nothing a user reads."""
    taus = "decade" if case.endswith("decade") else "octave"
    if case == "rest":
        y, fs = simulate_rest(0.4, FS, rng=31).acc, FS
    elif case == "rest_rw_decade":
        y, fs = simulate_rest(0.5, 50.0, random_walk=3e-5, up="-x", rng=32).acc, 50.0
    elif case == "counts":
        y = simulate_noise(150_000, FS, white=0.03, flicker=0.01, n_axes=3, rng=33)
        y = np.round(y * 100.0) + np.array([33000.0, -120.0, 16000.0])
        fs = FS
    else:
        y, fs = simulate_noise(200_000, FS, white=1e-3, flicker=1e-4, rng=34), FS
    fast = characterise(y, fs, taus=taus).to_dict()
    monkeypatch.setattr(kernel, "_oavar", _allantools_oavar)
    ref = characterise(y, fs, taus=taus).to_dict()
    assert sum(r["value"] is not None for a in ref["axes"].values()
               for r in a["readings"].values()) >= 2  # something is read, not all undetermined
    for name, a in ref["axes"].items():
        for key, r in a["readings"].items():
            got = fast["axes"][name]["readings"][key]
            assert got["reason"] == r["reason"], (name, key)
            for field in ("value", "sigma", "low", "high", "tau_min", "tau_max"):
                assert (got[field] is None) == (r[field] is None), (name, key, field)
                if r[field] is not None:
                    assert got[field] == pytest.approx(r[field], rel=1e-9), (name, key, field)
        np.testing.assert_allclose(fast["axes"][name]["adev"], a["adev"], rtol=1e-9)


@pytest.mark.parametrize(("offset", "white", "bits"), [(33_000.0, 0.01, 20), (1.0, 1e-5, 36)])
def test_a_large_offset_changes_nothing(offset, white, bits):
    """Raw counts of 33,000 (noise 0.1 count) or 1 g (noise 1e-4 g): the phase is summed from
    the samples less their mean, so the offset costs no precision. The samples are multiples
    of 2^-bits, so adding the offset is exact and any change comes from the kernel."""
    y = simulate_noise(1_000_000, FS, white=white, random_walk=white / 10, n_axes=2, rng=35)
    y = np.round(y * 2.0**bits) / 2.0**bits
    assert np.array_equal((y + offset) - offset, y)
    base = allan(y, FS)
    shifted = allan(y + offset, FS)
    np.testing.assert_allclose(shifted.adev, base.adev, rtol=1e-9, atol=0.0)
    np.testing.assert_array_equal(shifted.noise_slope, base.noise_slope)
    # the float64 sums of the samples as they are lose more than 1e-8 somewhere here
    raw = np.concatenate([[0.0], np.cumsum(y[:, 0] + offset)])
    naive = [np.mean((raw[2 * m:] - 2 * raw[m:-m] + raw[:-2 * m]) ** 2) / (2 * m**2)
             for m in base.m.tolist()]
    assert np.abs(np.sqrt(naive) / base.adev[:, 0] - 1.0).max() > 1e-8


def test_axes_and_thread_counts_do_not_change_a_bit(monkeypatch):
    """Each (cluster size, axis) sum is one sequential pass: the result is the same, bit for
    bit, on one thread or several, and for an axis alone or beside others."""
    n = kernel._PARALLEL_SAMPLES + 5000  # long enough for the threads to share the work
    y = simulate_noise(n, FS, white=1e-3, random_walk=1e-5, n_axes=3, rng=36)
    y[:, 2] += 1.0
    monkeypatch.setenv("ACCELCAL_THREADS", "1")
    one = allan(y, FS).adev
    for threads in ("2", "3", "4"):  # 2: the third axis alone, its cluster sizes shared
        monkeypatch.setenv("ACCELCAL_THREADS", threads)
        np.testing.assert_array_equal(allan(y, FS).adev, one)
    np.testing.assert_array_equal(allan(np.asfortranarray(y), FS).adev, one)
    for j in range(3):
        np.testing.assert_array_equal(allan(y[:, j], FS).adev, one[:, j])


@pytest.mark.parametrize("taus", ["octave", "decade", [0.01, 0.07, 20.0, 50.0], [20.0, 50.0]])
def test_tiny_blocks_give_the_same_curve(taus, monkeypatch):
    """Blocks of 1000 second differences: most cluster sizes longer than a block (summed one
    by one), the rest a block range at a time on several threads; the same curve to
    rounding, and bit for bit on any number of threads."""
    y = simulate_noise(kernel._PARALLEL_SAMPLES + 5000, FS, white=1e-3, random_walk=1e-5,
                       n_axes=3, rng=37)
    ref = allan(y, FS, taus=taus).adev
    monkeypatch.setattr(kernel, "_CHUNK", 1000)
    monkeypatch.setenv("ACCELCAL_THREADS", "1")
    one = allan(y, FS, taus=taus).adev
    np.testing.assert_allclose(one, ref, rtol=1e-12)
    for threads in ("2", "3"):
        monkeypatch.setenv("ACCELCAL_THREADS", threads)
        np.testing.assert_array_equal(allan(y, FS, taus=taus).adev, one)


def test_noise_imports_no_scipy_stats():
    """The quantiles come from scipy.special: scipy.stats alone takes longer to import than
    the Allan deviation of an hour at 100 Hz takes to compute."""
    probe = "import sys, accelcal.noise; print('scipy.stats' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", probe], check=True, capture_output=True,
                         text=True).stdout.strip()
    assert out == "False"


# ---------------------------------------------------------------- argument validation


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"fs": -1}, r"`fs` must be positive, got -1"),
        ({"fs": 0.0}, r"`fs` must be positive"),
        ({"fs": "100"}, r"`fs` must be a positive number"),
        ({"taus": "weekly"}, r"`taus` must be 'octave', 'decade'"),
        ({"taus": [-1.0]}, r"`taus` must hold positive"),
        ({"taus": [1e6]}, r"`taus` must lie between"),
        ({"taus": [[0.1]]}, r"`taus` must be a non-empty 1-D"),
        ({"confidence": 1.5}, r"`confidence` must lie in \(0, 1\)"),
    ],
)
def test_allan_argument_errors(kwargs, match):
    args = {"x": np.zeros((100, 3)), "fs": FS} | kwargs
    x, fs = args.pop("x"), args.pop("fs")
    with pytest.raises(InputError, match=match):
        allan(x, fs, **args)


@pytest.mark.parametrize(
    ("x", "match"),
    [
        (np.zeros((3, 100)), r"samples in rows.*pass x.T"),
        (np.zeros((10, 3, 2)), r"`x` must be an \(n,\) or \(n, p\) array"),
        (np.array([1.0, np.nan, 2.0, 3.0]), r"`x` holds a NaN"),
        (np.zeros(2), r"at least 3 samples"),
        (["a", "b", "c"], r"`x` must be an \(n,\) or \(n, p\) array of numbers"),
    ],
)
def test_allan_bad_samples(x, match):
    with pytest.raises(InputError, match=match):
        allan(x, FS)


def test_some_taus_out_of_range_warns():
    with pytest.warns(AccelcalWarning, match="were dropped") as caught:
        curve = allan(np.random.default_rng(0).standard_normal(100), FS, taus=[0.01, 100.0])
    np.testing.assert_array_equal(curve.m, [1])
    (w,) = caught
    assert w.message.kind == "taus" and w.message.fix == "keep `taus` within 0.01 to 0.49 s"
    assert w.filename == __file__  # it points at the call of allan
