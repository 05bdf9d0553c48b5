"""Tests of accelcal.noise.check_still and simulate_rest: rest recordings, and refusing a
recording that is not one still stretch."""

from __future__ import annotations

import re

import numpy as np
import pytest

from accelcal import AccelcalWarning, InputError, InsufficientDataError, Recording
from accelcal.noise import (
    BIAS_INSTABILITY_FACTOR,
    allan,
    check_still,
    simulate_rest,
)

FS = 100.0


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
