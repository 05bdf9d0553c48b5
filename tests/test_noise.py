"""Tests of accelcal.noise: Allan deviation against allantools, readings against known truth."""

from __future__ import annotations

import json
import math
import re
import subprocess
import sys

import allantools
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from accelcal import AccelcalWarning, InputError, InsufficientDataError, Recording
from accelcal.noise import (
    BIAS_INSTABILITY_FACTOR,
    AllanDeviation,
    allan,
    characterise,
    check_still,
    noise_readings,
    simulate_noise,
    simulate_rest,
)
from accelcal.noise import _allan as kernel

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


# ---------------------------------------------------------------- readings vs truth


def test_white_noise_density_within_its_interval():
    truth = 1e-3
    y = simulate_noise(400_000, FS, white=truth, n_axes=3, rng=20)
    report = characterise(y, FS, units="g", confidence=0.95)
    for ax in report.axes.values():
        nd = ax.noise_density
        assert nd.low < truth < nd.high
        assert (nd.high - nd.low) / truth < 0.02  # informative, not absurdly wide
        assert nd.tau_min == pytest.approx(1 / FS)
        assert ax.white_sigma.value == pytest.approx(nd.value * math.sqrt(FS))
        assert ax.random_walk.value is None and ax.random_walk.reason


def test_random_walk_within_its_interval():
    truth = 1e-4
    y = simulate_noise(400_000, FS, random_walk=truth, rng=21)
    k = characterise(y, FS, confidence=0.95).axes["x"].random_walk
    assert k.low < truth < k.high
    assert (k.high - k.low) / truth < 0.03


def test_random_walk_read_beside_white_noise():
    y = simulate_noise(1_000_000, FS, white=1e-3, random_walk=1e-4, rng=22)
    ax = characterise(y, FS, confidence=0.95).axes["x"]
    assert ax.random_walk.value == pytest.approx(1e-4, rel=0.15)
    assert ax.random_walk.tau_min > 10.0  # read on the +1/2 part of the curve only
    assert ax.noise_density.low < 1e-3 < ax.noise_density.high


def test_noise_density_interval_coverage():
    """The 68.3 % intervals of N hold the truth about 68 % of the time."""
    truth = 1e-3
    hits = []
    for seed in range(40):
        y = simulate_noise(20_000, FS, white=truth, rng=seed)
        nd = characterise(y, FS).axes["x"].noise_density
        hits.append(nd.low < truth < nd.high)
    assert 0.45 <= np.mean(hits) <= 0.92  # binomial(40, 0.683) +- 3 sigma


def test_flicker_gives_flat_region_and_bias_instability():
    truth = 1e-3
    y = simulate_noise(1_000_000, FS, white=1e-3, flicker=truth, rng=23)
    report = characterise(y, FS)
    curve, ax = report.curve, report.axes["x"]
    mid = (curve.tau >= 20) & (curve.tau <= 400)  # white has faded; record 10^4 s
    slope = np.gradient(np.log(curve.adev), np.log(curve.tau))[mid]
    assert np.all(np.abs(slope) < 0.15)
    np.testing.assert_allclose(curve.adev[mid], BIAS_INSTABILITY_FACTOR * truth, rtol=0.25)
    bi = ax.bias_instability
    assert bi.value == pytest.approx(truth, rel=0.25)
    assert bi.low < bi.value < bi.high
    assert bi.tau_min <= ax.bias_instability_tau <= bi.tau_max


def test_short_recording_leaves_bias_and_random_walk_undetermined():
    y = simulate_noise(2000, FS, white=1e-3, n_axes=3, rng=24)
    report = characterise(y, FS)
    for ax in report.axes.values():
        assert ax.noise_density.determined
        for reading in (ax.bias_instability, ax.random_walk):
            assert reading.value is None and reading.sigma is None
            assert "record longer" in reading.reason
        assert ax.bias_instability_tau is None
    d = report.to_dict()
    assert d["axes"]["z"]["bias_instability"] is None
    assert d["axes"]["z"]["readings"]["random_walk"]["reason"]


def test_constant_signal_is_not_determined():
    ax = characterise(np.ones(1000), FS).axes["x"]
    assert ax.noise_density.value is None and "constant" in ax.noise_density.reason


def test_report_to_dict_is_json_ready():
    y = simulate_noise(50_000, FS, white=1e-3, n_axes=3, rng=25)
    report = characterise(y, FS, units="g", axes=("a", "b", "c"))
    d = json.loads(json.dumps(report.to_dict()))
    assert d["fs"] == FS and d["units"] == "g" and set(d["axes"]) == {"a", "b", "c"}
    a = d["axes"]["a"]
    assert len(a["tau"]) == len(a["adev"]) == len(a["adev_low"]) == len(a["adev_high"])
    for key in ("noise_density", "white_sigma", "bias_instability", "random_walk"):
        assert key in a and key in a["readings"]
    assert a["noise_density"] == pytest.approx(1e-3, rel=0.05)


# ---------------------------------------------------------------- simulator


def test_simulate_is_reproducible_and_components_independent():
    a = simulate_noise(1000, FS, white=1e-3, rng=7)
    np.testing.assert_array_equal(a, simulate_noise(1000, FS, white=1e-3, rng=7))
    np.testing.assert_array_equal(
        a, simulate_noise(1000, FS, white=1e-3, rng=np.random.default_rng(7))
    )
    both = simulate_noise(1000, FS, white=1e-3, flicker=1e-4, rng=7)
    flick = simulate_noise(1000, FS, flicker=1e-4, rng=7)
    np.testing.assert_allclose(both, a + flick, atol=1e-15)
    assert simulate_noise(10, FS, n_axes=2, rng=0).shape == (10, 2)
    assert not np.any(simulate_noise(10, FS, rng=0))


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


def test_other_front_door_errors():
    with pytest.raises(InputError, match="`curve` must be an AllanDeviation"):
        noise_readings({"tau": [1.0]})
    curve = allan(np.zeros((100, 3)) + np.arange(100)[:, None] % 3, FS)
    assert isinstance(curve, AllanDeviation)
    with pytest.raises(InputError, match="`axes` must give 3 distinct names"):
        noise_readings(curve, axes=("x", "x", "y"))
    with pytest.raises(InputError, match="`n` must be at least 1"):
        simulate_noise(0, FS)
    with pytest.raises(InputError, match="`white` must be non-negative"):
        simulate_noise(10, FS, white=-1.0)
    with pytest.raises(InputError, match="`rng` must be a numpy Generator"):
        simulate_noise(10, FS, rng="seed")


# ---------------------------------------------------------------- rest recordings, stillness


def test_simulate_rest_is_gravity_plus_the_noise_it_claims():
    rec = simulate_rest(1.0, FS, white=100e-6, flicker=300e-6, units="m/s^2", up="-y", rng=9)
    g = 9.80665
    assert rec.acc.shape == (360_000, 3) and rec.units == "m/s^2" and rec.fs == FS
    assert rec.metadata["noise_density"] == pytest.approx(100e-6 * g, rel=1e-15)
    assert rec.metadata["bias_instability"] == pytest.approx(300e-6 * g, rel=1e-15)
    np.testing.assert_allclose(rec.acc.mean(axis=0), [0.0, -g, 0.0], atol=1e-3)
    curve = allan(rec.acc, FS, taus=[0.01, 20.48])
    n, b = 100e-6 * g, 300e-6 * g
    expect = np.sqrt(n**2 / curve.tau + (BIAS_INSTABILITY_FACTOR * b) ** 2)  # IEEE 952 C.1
    for j in range(3):  # white-dominated at 10 ms, flicker-dominated (flat) at 20 s
        np.testing.assert_allclose(curve.adev[:, j], expect, rtol=0.12)
    same = simulate_rest(1.0, FS, white=100e-6, flicker=300e-6, up="-y", rng=9)
    np.testing.assert_allclose(rec.acc, same.acc * g, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"hours": 0}, r"`hours` must be positive, got 0"),
        ({"units": "counts"}, r"`units` must be 'g' or 'm/s\^2', got 'counts'"),
        ({"up": "z"}, r"`up` must be one of \+x, -x, \+y, -y, \+z, -z, got 'z'"),
        ({"white": -1.0}, r"`white` must be non-negative"),
        ({"hours": 1e-6}, r"at least 3 samples, got 0"),
    ],
)
def test_simulate_rest_argument_errors(kwargs, match):
    args = {"hours": 0.01} | kwargs
    with pytest.raises(InputError, match=match):
        simulate_rest(args.pop("hours"), FS, **args)


def test_check_still_takes_quantised_counts_at_rest_as_one_period():
    # integer counts at rest reach their extremes in many blocks: not a rail (saturation)
    acc = np.round(simulate_rest(0.02, FS, rng=3).acc * 300.0 + [33000.0, 33300.0, 32400.0])
    periods = check_still(Recording(acc, FS, "counts"))
    assert len(periods) == 1 and periods.start[0] == 0 and periods.stop[0] == len(acc)


def test_check_still_refuses_a_turn_and_names_the_times():
    a = simulate_rest(0.01, FS, rng=1).acc  # 36 s +z up
    b = simulate_rest(0.01, FS, up="+x", rng=2).acc
    rec = Recording(np.vstack([a, b]), FS, "g")
    with pytest.raises(InsufficientDataError) as err:
        check_still(rec, times=np.arange(len(rec)) / FS + 100.0)
    msg = str(err.value)
    assert msg.startswith("the span 100.00-172.00 s is not one still stretch: the sensor turns "
                          "between the still periods ending at 1")
    assert "e.g. start=1" in msg and "\n" not in msg
    assert re.search(r"analyse one still stretch, e\.g\. start=100\.00 stop=1[23]\d\.\d\d "
                     r"\(the longest of 2 still periods; others: 1[34]\d\.\d\d-172\.00 s\)$", msg)


def test_a_short_bump_warns_with_a_notice_of_the_span_to_take():
    acc = simulate_rest(0.1, FS, flicker=0.0, rng=4).acc  # 360 s
    acc[20000:20300] += 0.05 * np.sin(np.arange(300) / 10.0)[:, None]  # 3 s, back to rest
    with pytest.warns(AccelcalWarning, match=r"^3 s of the span 0\.00-360\.00 s") as caught:
        periods = check_still(Recording(acc, FS, "g"))
    assert len(periods) == 2
    (w,) = caught
    assert w.message.kind == "motion" and w.filename == __file__
    assert w.message.fix == ("analyse one still stretch, e.g. start=0.00 stop=200.00 (the "
                             "longest of 2 still periods; others: 203.00-360.00 s)")


def test_a_span_too_short_or_never_still_is_refused():
    rec = simulate_rest(0.0005, FS, rng=5)  # 1.8 s
    with pytest.raises(InsufficientDataError, match=r"^the span 0\.00-1\.80 s lasts 1\.8 s: "
                       r"too short to check that the sensor is still \(1-s windows, still "
                       r"periods of 2 s or more\); give a longer span$"):
        check_still(rec)
    moving = np.array([0.0, 0.0, 1.0]) + np.random.default_rng(7).normal(0.0, 0.3, (3000, 3))
    with pytest.raises(InsufficientDataError, match=r"^the span 0\.00-30\.00 s holds no still "
                       r"period \(threshold 0\.04 g\): the sensor moves throughout"):
        check_still(Recording(moving, FS, "g"))


def test_bias_instability_read_where_the_flat_region_reaches_the_last_precise_point():
    # 4 h of flicker under white noise: the flat region runs to the last well-determined
    # cluster time, where the minimum often falls; it is read there, and never for white noise
    flicker, white = [], []
    for seed in range(4):
        y = simulate_noise(144_000, 10.0, white=1e-4, flicker=50e-6, n_axes=3, rng=seed)
        flicker += [a.bias_instability.value for a in characterise(y, 10.0).axes.values()]
        w = simulate_noise(144_000, 10.0, white=1e-4, n_axes=3, rng=seed)
        white += [a.bias_instability.value for a in characterise(w, 10.0).axes.values()]
    read = [v for v in flicker if v is not None]
    assert len(read) >= 11
    np.testing.assert_allclose(read, 50e-6, rtol=0.2)
    assert white == [None] * 12
