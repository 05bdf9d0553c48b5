"""The magnetometer's fit: derivatives, recovery of simulated truth within the stated
1-sigma, the rotation into the accelerometer's axes, refusals and flags."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from accelcal import InputError, InsufficientDataError
from accelcal._errors import AccelcalWarning
from accelcal._periods import StillPeriods
from accelcal.gyro.so3 import exp_so3
from accelcal.mag import (
    MagCalibration,
    MagResult,
    calibrate_mag,
    coverage_of,
    dip_residuals,
    mag_session,
    norm_residuals,
    parse_field,
    random_mag,
    section_of,
)
from accelcal.model import Calibration


def quiet(fn, *args, **kw):
    """Call `fn` with accelcal's warnings silenced (they are tested where they matter)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", AccelcalWarning)
        return fn(*args, **kw)


# ---------------------------------------------------------------------------------------
# derivatives and the model
# ---------------------------------------------------------------------------------------
def _numeric(f, p, h=1e-7):
    return np.column_stack([(f(p + h * e) - f(p - h * e)) / (2 * h) for e in np.eye(len(p))])


def test_norm_jacobian_matches_finite_differences():
    gen = np.random.default_rng(0)
    x = gen.normal(size=(40, 3))
    p = np.concatenate([[1.1, 0.9, 1.05, 0.05, -0.03, 0.02], gen.normal(0, 0.1, 3)])
    _, j = norm_residuals(p[:6], p[6:], x)
    num = _numeric(lambda q: norm_residuals(q[:6], q[6:], x)[0], p)
    np.testing.assert_allclose(j, num, atol=1e-6)


def test_dip_jacobian_matches_finite_differences():
    gen = np.random.default_rng(1)
    xbar = gen.normal(size=(12, 3))
    f = gen.normal(size=(12, 3))
    f /= np.linalg.norm(f, axis=1)[:, None]
    r0 = exp_so3(np.array([0.3, -0.2, 1.0]))
    p = np.concatenate([[1.1, 0.9, 1.05, 0.05, -0.03, 0.02], gen.normal(0, 0.1, 3),
                        [0.2, -0.1, 0.05], [1.0]])

    def res(q):
        return dip_residuals(q[:6], q[6:9], r0, q[9:12], q[12], xbar, f)[0]

    _, j = dip_residuals(p[:6], p[6:9], r0, p[9:12], p[12], xbar, f)
    np.testing.assert_allclose(j, _numeric(res, p), atol=1e-6)


def test_calibration_round_trips():
    cal = random_mag("counts", rng=3)
    raw = np.random.default_rng(4).normal(0, 300, (20, 3))
    np.testing.assert_allclose(cal.invert(cal.apply(raw)), raw, atol=1e-9)
    back = MagCalibration.from_dict(cal.to_dict())
    np.testing.assert_array_equal(back.matrix, cal.matrix)
    assert (back.field, back.dip_deg, back.frame, back.raw_units) == (48.0, 60.0,
                                                                     "accelerometer", "counts")
    # the polar decomposition: rotation times symmetric
    np.testing.assert_allclose(cal.rotation @ cal.soft_iron, cal.matrix, atol=1e-12)
    np.testing.assert_allclose(cal.soft_iron, cal.soft_iron.T, atol=1e-12)


@pytest.mark.parametrize("bad, text", [
    ({"matrix": np.zeros((3, 3)), "offset": np.zeros(3)}, "singular"),
    ({"matrix": np.eye(3), "offset": [1, 2]}, "`offset` must be 3"),
    ({"matrix": np.eye(3), "offset": np.zeros(3), "units": "T"}, "`units` must be one of"),
    ({"matrix": np.eye(3), "offset": np.zeros(3), "field": -1.0}, "positive field"),
])
def test_calibration_refuses_bad_values(bad, text):
    with pytest.raises(InputError, match=text):
        MagCalibration(**bad)


def test_result_round_trips_through_its_dict():
    res = quiet(calibrate_mag, mag_session(rng=5).raw, field="48uT", raw_units="uT")
    back = MagResult.from_dict(res.to_dict())
    np.testing.assert_array_equal(back.calibration.matrix, res.calibration.matrix)
    np.testing.assert_array_equal(back.uncertainty.hard_iron, res.uncertainty.hard_iron)
    assert back.diagnostics.coverage.sections == res.diagnostics.coverage.sections
    assert str(back) == str(res)


def test_field_strengths_parse_with_units():
    assert parse_field("48uT") == (48.0, "uT")
    assert parse_field("48000 nT") == (48000.0, "nT")
    assert parse_field(0.48, "G") == (0.48, "G")
    for bad in ("48", "48 T", "-3uT", "uT"):
        with pytest.raises(InputError, match="field strength"):
            parse_field(bad)


def test_sections_are_equal_in_area():
    u = np.random.default_rng(0).normal(size=(1_000_000, 3))
    u /= np.linalg.norm(u, axis=1)[:, None]
    counts = np.bincount(section_of(u), minlength=100)
    assert counts.size == 100
    # each 1 % of the sphere: binomial spread of 10,000 is 1 %
    assert np.all(np.abs(counts / 10_000 - 1.0) < 0.05)


def test_coverage_names_the_axes_never_seen():
    u = np.tile([[0.0, 0.0, 1.0], [0.0, 0.1, 0.995]], (10, 1))
    cov = coverage_of(u / np.linalg.norm(u, axis=1)[:, None])
    assert cov.missing == ("+x", "-x", "+y", "-y", "-z")
    assert cov.spread_deg < 6.0


# ---------------------------------------------------------------------------------------
# the magnetometer alone: recovery within the stated 1-sigma
# ---------------------------------------------------------------------------------------
def _zscores_alone(seed: int, **kw) -> np.ndarray:
    sim = mag_session(rng=seed, **kw)
    res = quiet(calibrate_mag, sim.raw, field="48uT", raw_units=sim.truth.raw_units)
    cal, unc = res.calibration, res.uncertainty
    z_c = (cal.hard_iron - sim.truth.hard_iron) / unc.hard_iron
    iu = np.triu_indices(3)
    z_s = ((cal.matrix - sim.truth.soft_iron) / unc.matrix)[iu]
    return np.concatenate([z_c, z_s])


@pytest.mark.slow
def test_hard_and_soft_iron_recovered_within_their_sigma():
    z = np.array([_zscores_alone(seed, interference=20) for seed in range(24)])
    assert 0.8 < z.std() < 1.25, z.std()
    assert np.mean(np.abs(z) < 2.0) > 0.88
    assert np.all(np.abs(z.mean(axis=0)) < 0.7)  # no bias beyond chance (24 sessions)


def test_counts_and_interference_are_recovered_and_counted():
    sim = mag_session(rng=7, raw_units="counts", interference=40)
    res = quiet(calibrate_mag, sim.raw, field="48uT", raw_units="counts")
    cal = res.calibration
    np.testing.assert_allclose(cal.hard_iron, sim.truth.hard_iron,
                               atol=5 * res.uncertainty.hard_iron.max())
    np.testing.assert_allclose(cal.matrix, sim.truth.soft_iron,
                               atol=5 * res.uncertainty.matrix.max())
    # the bursts are 30-60 % of the field: each disturbed sample is counted, and no other
    assert 0.9 * sim.interference.sum() <= res.diagnostics.interference <= sim.interference.sum()
    assert res.diagnostics.noise == pytest.approx(0.3, rel=0.1)  # uT, from the residuals


def _direct_ellipsoid(raw: np.ndarray, field: float) -> tuple[np.ndarray, np.ndarray]:
    """The textbook fit: the quadric by linear least squares, its symmetric square root."""
    x, y, z = raw.T
    d = np.column_stack([x * x, y * y, z * z, 2 * x * y, 2 * x * z, 2 * y * z, 2 * x, 2 * y,
                         2 * z])
    v = np.linalg.lstsq(d, np.ones(len(raw)), rcond=None)[0]
    a = np.array([[v[0], v[3], v[4]], [v[3], v[1], v[5]], [v[4], v[5], v[2]]])
    centre = -np.linalg.solve(a, v[6:9])
    k = 1.0 + centre @ a @ centre
    ev, vec = np.linalg.eigh(a / k)
    return field * (vec * np.sqrt(ev)) @ vec.T, centre


@pytest.mark.parametrize("seed, interference", [(11, 0), (12, 0), (13, 60), (14, 150)])
def test_residual_no_worse_than_a_direct_ellipsoid_fit(seed, interference):
    sim = mag_session(rng=seed, interference=interference)
    res = quiet(calibrate_mag, sim.raw, field="48uT", raw_units="uT")
    s, c = _direct_ellipsoid(sim.raw, 48.0)
    clean = ~sim.interference
    ours = np.linalg.norm(res.apply(sim.raw[clean]), axis=1) - 48.0
    theirs = np.linalg.norm((sim.raw[clean] - c) @ s, axis=1) - 48.0
    assert np.sqrt(np.mean(ours ** 2)) <= np.sqrt(np.mean(theirs ** 2)) * 1.001
    if interference:  # the robust loss keeps the bursts from pulling the centre
        err_ours = np.linalg.norm(res.calibration.hard_iron - sim.truth.hard_iron)
        assert err_ours < np.linalg.norm(c - sim.truth.hard_iron)


def test_without_a_field_the_scale_is_the_mean_norm():
    sim = mag_session(rng=2, raw_units="counts")
    with pytest.warns(AccelcalWarning, match="mean norm") as seen:
        res = calibrate_mag(sim.raw, raw_units="counts")
    assert {w.message.kind for w in seen} == {"field-scale"}
    cal = res.calibration
    assert cal.units == "raw" and res.diagnostics.field_source == "mean norm"
    raw_norm = np.mean(np.linalg.norm(sim.raw - cal.hard_iron, axis=1))
    assert cal.field == pytest.approx(raw_norm, rel=1e-9)
    # the same calibration as with the field given, but for the scale
    given = quiet(calibrate_mag, sim.raw, field="48uT", raw_units="counts").calibration
    np.testing.assert_allclose(cal.matrix * 48.0 / cal.field, given.matrix, rtol=1e-6)


# ---------------------------------------------------------------------------------------
# in the accelerometer's axes
# ---------------------------------------------------------------------------------------
def _with_still_poses(seed: int, poses: np.ndarray, n_still: int = 100,
                      truth: MagCalibration | None = None):
    """A magnetometer turned over the sphere, then held still in `poses` (body to world),
    with an exact accelerometer (identity calibration) reading gravity in each."""
    gen = np.random.default_rng(seed)
    truth = truth or random_mag("uT", rng=gen, rotation_deg=20.0)
    sim = mag_session(truth=truth, rng=gen)
    dip = math.radians(truth.dip_deg)
    h = 48.0 * np.array([math.cos(dip), 0.0, -math.sin(dip)])
    blocks, means, start = [sim.raw], [], len(sim.raw)
    starts = []
    for c in poses:
        m = np.tile(c.T @ h, (n_still, 1))
        blocks.append(truth.invert(m) + gen.normal(0.0, 0.3, m.shape))
        means.append(c.T @ np.array([0.0, 0.0, 1.0]))
        starts.append(start)
        start += n_still
    raw = np.vstack(blocks)
    k = len(poses)
    s = np.array(starts)
    per = StillPeriods(start=s, stop=s + n_still, t_start=s / 50.0,
                       t_stop=(s + n_still) / 50.0, n=np.full(k, n_still),
                       mean=np.array(means), std=np.zeros((k, 3)), temperature=np.full(k, np.nan),
                       pose=np.full(k, -1, dtype=np.int8), units="g")
    accel = Calibration(np.eye(3), np.zeros(3), model="full", units="g", gravity=1.0,
                        raw_units="g")
    return raw, truth, accel, per


def _spread_poses(gen: np.random.Generator, k: int) -> np.ndarray:
    return np.array([exp_so3(v) for v in gen.normal(0.0, 2.0, (k, 3))])


@pytest.mark.slow
def test_rotation_to_the_accelerometer_recovered_within_its_sigma():
    zs = []
    for seed in range(16):
        gen = np.random.default_rng(100 + seed)
        raw, truth, accel, per = _with_still_poses(seed, _spread_poses(gen, 12))
        res = quiet(calibrate_mag, raw, accel=accel, still=per, field="48uT", raw_units="uT")
        cal, unc = res.calibration, res.uncertainty
        assert cal.frame == "accelerometer"
        zs.append(np.concatenate([((cal.matrix - truth.matrix) / unc.matrix).ravel(),
                                  [(cal.dip_deg - truth.dip_deg) / cal.dip_sigma_deg]]))
    z = np.array(zs)
    assert 0.75 < z.std() < 1.3, z.std()
    assert 0.5 < z[:, -1].std() < 1.6  # the dip alone, 16 sessions


def test_mounted_axes_are_found():
    """A magnetometer mounted with x and y swapped and z reversed (as on many IMU chips)."""
    gen = np.random.default_rng(21)
    axes = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
    truth = random_mag("uT", rng=gen, axes=axes)
    raw, _, accel, per = _with_still_poses(21, _spread_poses(gen, 10), truth=truth)
    res = quiet(calibrate_mag, raw, accel=accel, still=per, field="48uT", raw_units="uT")
    np.testing.assert_allclose(res.calibration.matrix, truth.matrix,
                               atol=5 * res.uncertainty.matrix.max())


def test_still_poses_turned_about_one_axis_leave_the_rotation_free():
    c0 = exp_so3(np.array([0.3, -0.2, 0.0]))
    yaw = np.array([exp_so3(np.array([0.0, 0.0, a])) @ c0 for a in np.linspace(0, 5.5, 8)])
    raw, _, accel, per = _with_still_poses(31, yaw)
    with pytest.raises(InsufficientDataError, match="about one axis only") as exc:
        quiet(calibrate_mag, raw, accel=accel, still=per, field="48uT", raw_units="uT")
    assert exc.value.reason == "rotation_free"
    # the free axis is the vertical, in the accelerometer's axes: c0's up direction
    up = c0.T @ np.array([0.0, 0.0, 1.0])
    assert "xyz"[int(np.argmax(np.abs(up)))] + " axis" in str(exc.value)
    # alone, the same data give the symmetric form
    alone = quiet(calibrate_mag, raw, accel=accel, still=per, field="48uT", raw_units="uT",
                  frame="symmetric")
    assert alone.calibration.frame == "symmetric" and alone.calibration.dip_deg is None


def test_too_few_still_periods_are_refused():
    gen = np.random.default_rng(41)
    raw, _, accel, per = _with_still_poses(41, _spread_poses(gen, 3))
    with pytest.raises(InsufficientDataError, match="3 still periods") as exc:
        quiet(calibrate_mag, raw, accel=accel, still=per, field="48uT", raw_units="uT")
    assert exc.value.reason == "too_few_still"


# ---------------------------------------------------------------------------------------
# refusals and flags
# ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("cap", [45.0, 67.0])
def test_a_cap_of_the_sphere_is_refused_with_the_directions_missing(cap):
    sim = mag_session(rng=3, cap_deg=cap)
    with pytest.raises(InsufficientDataError, match="never pointed along the field") as exc:
        calibrate_mag(sim.raw, field="48uT", raw_units="uT")
    assert exc.value.reason in ("coverage", "conditioning")
    import re

    turned = float(re.search(r"turned only (\d+) degrees", str(exc.value))[1])
    assert abs(turned - cap) <= 2.0  # the cap's half-angle, as the field saw it


def test_a_ring_of_directions_is_refused():
    gen = np.random.default_rng(5)
    truth = random_mag("uT", rng=gen)
    phi = np.linspace(0, 8 * np.pi, 2000)
    u = np.column_stack([np.cos(phi), np.sin(phi), np.zeros_like(phi)])
    raw = truth.invert(48.0 * u) + gen.normal(0, 0.3, u.shape)
    with pytest.raises(InsufficientDataError, match=r"the sensor.s [+]z and -z never pointed"):
        calibrate_mag(raw, field="48uT", raw_units="uT")


@pytest.mark.parametrize("field, raw_units, reason", [
    ("200uT", "uT", "field_implausible"),  # beyond the Earth's
    ("5uT", "uT", "field_implausible"),
    ("48nT", "counts", "field_implausible"),
])
def test_implausible_fields_are_refused(field, raw_units, reason):
    sim = mag_session(rng=1, raw_units=raw_units)
    with pytest.raises(InsufficientDataError, match="outside the Earth's") as exc:
        calibrate_mag(sim.raw, field=field, raw_units=raw_units)
    assert exc.value.reason == reason


def test_soft_iron_beyond_ardupilots_limits_is_refused():
    sim = mag_session(truth=random_mag("uT", rng=1, hard_iron_ut=2.0), rng=1)
    with pytest.raises(InsufficientDataError, match="ArduPilot's limits") as exc:
        calibrate_mag(sim.raw * 6.0, field="48uT", raw_units="uT")  # a 6x wrong scale
    assert exc.value.reason == "soft_iron_implausible"


def test_hard_iron_beyond_the_sensors_range_is_refused():
    truth = random_mag("uT", rng=2, hard_iron_ut=400.0)  # 4000 mG, ArduPilot's limit 1800
    sim = mag_session(truth=truth, rng=2)
    with pytest.raises(InsufficientDataError, match="beyond what the sensor can hold") as exc:
        calibrate_mag(sim.raw, field="48uT", raw_units="uT")
    assert exc.value.reason == "offset_implausible"
    quiet(calibrate_mag, sim.raw, field="48uT", raw_units="uT", max_offset=1000.0)


def test_a_field_that_changes_with_time_is_flagged():
    """Two turns over the sphere, the field 8 % stronger in the second (a current switched
    on): the fit cannot take it for soft iron, the medians over time show it."""
    from dataclasses import replace

    truth = random_mag("uT", rng=6)
    first = mag_session(truth=truth, rng=6)
    second = mag_session(truth=replace(truth, field=48.0 * 1.08), rng=7)
    raw = np.vstack([first.raw, second.raw])
    time = np.concatenate([first.time, second.time + first.time[-1] + 0.02])
    with pytest.warns(AccelcalWarning, match="changes by") as seen:
        res = calibrate_mag(raw, time=time, field="48uT", raw_units="uT")
    assert "field-varies" in {w.message.kind for w in seen}
    assert res.diagnostics.field_variation_pct > 5.0
    again = mag_session(truth=truth, rng=8)
    steady = quiet(calibrate_mag, np.vstack([first.raw, again.raw]), time=time, field="48uT",
                   raw_units="uT")
    assert steady.diagnostics.field_variation_pct < 1.0


@pytest.mark.parametrize("raw, text", [
    (np.zeros((100, 2)), r"\(n, 3\) array"),
    (np.full((100, 3), np.nan), "NaN"),
    (np.column_stack([np.ones(100), np.arange(100.0), np.arange(100.0)]), "constant value"),
])
def test_bad_readings_are_one_line(raw, text):
    with pytest.raises(InputError, match=text) as exc:
        calibrate_mag(raw, field="48uT")
    assert "\n" not in str(exc.value)


def test_bad_options_name_the_argument():
    raw = mag_session(rng=1).raw
    with pytest.raises(InputError, match="`frame` must be one of"):
        calibrate_mag(raw, frame="north")
    with pytest.raises(InputError, match="needs the accelerometer"):
        calibrate_mag(raw, frame="accelerometer")
    with pytest.raises(InputError, match="not both"):
        calibrate_mag(raw, field="48uT", location=(52.0, 0.0))


def test_the_correlation_ratio_sees_samples_that_repeat():
    """Independent samples give 1; the same samples each repeated ten times in a row (ten
    times fewer independent ones, as a fast-sampled slow motion gives) give about 10."""
    from accelcal.mag.fit import correlation_ratio

    gen = np.random.default_rng(5)
    z, j = gen.normal(size=3200), gen.normal(size=(3200, 9))
    assert correlation_ratio(z, j) == 1.0
    k2 = correlation_ratio(np.repeat(z[:320], 10), np.repeat(j[:320], 10, axis=0))
    assert 7.0 < k2 < 13.0, k2
