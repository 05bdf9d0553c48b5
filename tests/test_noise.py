"""Tests of accelcal.noise's readings (N, B, K) against known truth, and of its simulator."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from accelcal import InputError
from accelcal.noise import (
    BIAS_INSTABILITY_FACTOR,
    AllanDeviation,
    allan,
    characterise,
    noise_readings,
    simulate_noise,
)

FS = 100.0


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


def test_random_walk_bound_is_the_upper_limit_of_the_last_point():
    """K <= sigma(tau_max) sqrt(3 / tau_max), sigma at its one-sided 95 % upper limit
    (chi-square of the last point's EDF), on every axis; it holds where K is not read."""
    from scipy import stats

    y = simulate_noise(2000, FS, white=1e-3, n_axes=3, rng=24)
    report = characterise(y, FS)
    for j, ax in enumerate(report.axes.values()):
        assert ax.random_walk.value is None
        adev, _, _, edf = report.curve.axis(j)
        tau = report.curve.tau[-1]
        want = adev[-1] * math.sqrt(edf[-1] / stats.chi2.ppf(0.05, edf[-1])) * math.sqrt(3 / tau)
        b = ax.random_walk_bound
        assert b.value == pytest.approx(want, rel=1e-12)
        assert b.tau_min == b.tau_max == tau and b.reason is None
    d = report.to_dict()["axes"]["x"]
    assert d["random_walk_bound"] == report.axes["x"].random_walk_bound.value
    assert d["readings"]["random_walk_bound"]["tau_max"] == report.curve.tau[-1]


def test_random_walk_bound_lies_above_a_random_walk_too_weak_to_read():
    """A random walk at the edge of detection (2000 s at 100 Hz, K = white / 100): K is not
    read, and the bound lies above the truth in all but about 5 % of recordings (the point
    estimate at tau_max itself falls below it in most)."""
    truth, below, unread = 1e-5, 0, 0
    for seed in range(40):
        y = simulate_noise(200_000, FS, white=1e-3, random_walk=truth, rng=seed)
        ax = characterise(y, FS).axes["x"]
        unread += ax.random_walk.value is None
        below += ax.random_walk_bound.value < truth
    assert unread == 40
    assert below <= 6  # binomial(40, 0.05): P(more than 6) < 1 %


def test_a_constant_signal_has_no_random_walk_bound():
    ax = characterise(np.ones(1000), FS).axes["x"]
    assert ax.random_walk_bound.value is None and "positive ADEV" in ax.random_walk_bound.reason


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
