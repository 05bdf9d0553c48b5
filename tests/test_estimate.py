"""The estimation core (`accelcal.estimate`): its driver, noise models, extra-scatter rule,
covariance, propagation and identifiability verdict, checked against known truth, and the
sensors' refusals carrying the verdict as a record."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import accelcal
from accelcal import estimate as est
from accelcal._periods import still_from_points
from accelcal.fit import fit
from accelcal.gyro import calibrate_gyro, imu_session


class Circle:
    """A circle through points: the core's interface for a toy sensor."""

    names = ("c_x", "c_y", "R")

    def __init__(self, pts: np.ndarray, sigma: float) -> None:
        self.pts, self.sigma = pts, sigma

    def residual(self, t):
        d = self.pts - t[:2]
        rho = np.linalg.norm(d, axis=1)
        return rho - t[2], np.c_[-d / rho[:, None], -np.ones(len(d))]

    def noise(self, t):
        return est.DiagonalNoise(np.full(len(self.pts), self.sigma**2))

    def unit_free(self, t, jac):
        return jac * np.array([1.0, 1.0, t[2]]) / t[2]


def _circle(seed: int, n: int = 40, sigma: float = 0.02, arc: float = 2 * np.pi,
            tau: float = 0.0) -> Circle:
    gen = np.random.default_rng(seed)
    a = gen.uniform(0.0, arc, n)
    radial = 3.0 + gen.normal(0.0, tau, n)  # an extra scatter the stated noise lacks
    pts = np.c_[1 + radial * np.cos(a), 2 + radial * np.sin(a)]
    return Circle(pts + gen.normal(0.0, sigma, (n, 2)), sigma)


def test_a_circle_is_recovered_within_the_covariance_it_states():
    """Over many noisy circles the spread of the estimates is the covariance stated."""
    truth = np.array([1.0, 2.0, 3.0])
    fits = [est.estimate(_circle(s), np.array([0.7, 2.4, 2.5])) for s in range(60)]
    errors = np.array([f.theta - truth for f in fits])
    stated = np.sqrt(np.mean([np.diag(f.covariance) for f in fits], axis=0))
    np.testing.assert_allclose(errors.std(axis=0), stated, rtol=0.3)
    assert np.all(np.abs(errors.mean(axis=0)) < 3 * stated / np.sqrt(len(fits)))
    # white noise: no scatter beyond what the median of 40 residuals shows by chance
    taus = np.sqrt([f.tau2 for f in fits])
    assert all(f.converged for f in fits) and np.median(taus) < 0.01 and taus.max() < 0.03
    assert all(f.identifiability.by_geometry for f in fits)


def test_an_extra_scatter_is_found_and_weights_the_fit():
    """Radii scattered by 0.1 beyond the stated 0.02 noise: tau is found, and the stated
    1-sigma of R grows with it (the spread of R is 0.1 / sqrt(n))."""
    fits = [est.estimate(_circle(s, n=200, tau=0.1), np.array([1.0, 2.0, 3.0]))
            for s in range(20)]
    taus = np.sqrt([f.tau2 for f in fits])
    assert 0.08 < np.median(taus) < 0.12
    sd_r = np.sqrt(np.median([f.covariance[2, 2] for f in fits]))
    assert sd_r == pytest.approx(0.1 / np.sqrt(200), rel=0.25)


def test_an_arc_leaves_the_centre_free_and_the_verdict_says_so():
    full = est.estimate(_circle(1), np.array([1.1, 1.9, 3.0])).identifiability
    arc = est.estimate(_circle(1, arc=np.deg2rad(10.0), sigma=1e-4),
                       np.array([1.1, 1.9, 3.0])).identifiability
    assert full.by_geometry and not full.weak
    assert not arc.by_geometry and set(arc.weak) >= {"c_x", "R"}
    assert arc.levels()["c_x"] in (est.Level.SCATTER, est.Level.FREE)
    assert arc.condition > 1e3 * full.condition


def test_dilution_of_known_geometries():
    # two orthogonal unit observations per parameter: N = I, dop 1 for each
    dop, cond = est.dilution(np.eye(2).repeat(2, axis=0), 2)
    np.testing.assert_allclose(dop, [1.0, 1.0])
    assert cond == pytest.approx(1.0)
    # a column that is a copy of another: a gauge nobody fixed, everything free
    j = np.random.default_rng(0).normal(size=(20, 3))
    j[:, 2] = j[:, 0]
    dop, cond = est.dilution(j, 20)
    assert np.all(np.isinf(dop)) and cond > 1e12
    verdict = est.identifiability(("a", "b", "c"), j, 20, fix="add poses")
    assert verdict.free == ("a", "b", "c") and verdict.fix == "add poses"
    assert set(verdict.levels().values()) == {est.Level.FREE}


@pytest.mark.parametrize(("dop", "level"), [(3.0, "firm"), (10.0, "firm"), (10.5, "weak"),
                                            (30.0, "weak"), (45.0, "scatter"),
                                            (100.0, "scatter"), (101.0, "free"),
                                            (np.inf, "free")])
def test_the_levels_follow_the_limits(dop, level):
    verdict = est.Identifiability(("p",), np.array([dop]), 1.0)
    assert verdict.levels()["p"].value == level
    assert (verdict.weak == ("p",)) == (dop > est.DOP_WEAK)
    assert verdict.by_geometry == (dop <= est.DOP_GEOMETRY)
    assert (verdict.free == ("p",)) == (not dop <= est.DOP_REFUSED)


def test_the_median_rule_is_robust_to_a_few_outliers():
    gen = np.random.default_rng(3)
    var = gen.uniform(0.5, 2.0, 2000)
    noise = est.DiagonalNoise(var)
    white = gen.normal(size=2000) * np.sqrt(var)
    assert est.extra_scatter(white, noise, 9) < 0.15  # of a mean variance of 1.25
    scattered = gen.normal(size=2000) * np.sqrt(var + 4.0)
    assert est.extra_scatter(scattered, noise, 9) == pytest.approx(4.0, rel=0.15)
    scattered[:40] = 1e3  # motion in a few periods: the mean square would be 2e4
    assert est.extra_scatter(scattered, noise, 9) == pytest.approx(4.0, rel=0.2)


def _banded(gen: np.random.Generator, m: int, b: int) -> tuple[np.ndarray, np.ndarray,
                                                              np.ndarray]:
    """A block-tridiagonal covariance of m blocks of b: its blocks and the full matrix."""
    a = gen.normal(size=(b * m, b * m))
    full = np.zeros((b * m, b * m))
    for i in range(m):
        for j in range(max(0, i - 1), min(m, i + 2)):
            full[b * i: b * i + b, b * j: b * j + b] = (a @ a.T)[b * i: b * i + b,
                                                                  b * j: b * j + b]
    full += 2 * b * m * np.eye(b * m)
    diag = np.array([full[b * i: b * i + b, b * i: b * i + b] for i in range(m)])
    lower = np.array([np.zeros((b, b))] + [full[b * i: b * i + b, b * i - b: b * i]
                                           for i in range(1, m)])
    return diag, lower, full


@pytest.mark.parametrize("b", [1, 2, 3])
def test_whitening_inverts_a_block_tridiagonal_covariance(b):
    gen = np.random.default_rng(b)
    diag, lower, full = _banded(gen, 6, b)
    r = gen.normal(size=6 * b)
    w = est.BandedNoise(diag, lower).whitener(0.5)
    s = full + 0.5 * np.eye(6 * b)
    np.testing.assert_allclose(w(r), np.linalg.solve(np.linalg.cholesky(s), r), atol=1e-12)
    assert w.quadratic(r) == pytest.approx(r @ np.linalg.solve(s, r), rel=1e-10)


def test_the_chi2_rule_adds_a_scatter_only_when_it_is_significant():
    gen = np.random.default_rng(5)
    diag, lower, full = _banded(gen, 150, 2)
    noise = est.BandedNoise(diag, lower)
    low = np.linalg.cholesky(full)
    zero = [est.extra_scatter(low @ gen.normal(size=300), noise, 9) for _ in range(20)]
    assert sum(t > 0 for t in zero) <= 2  # two sigma of margin: rarely a scatter by chance
    t2 = float(np.mean(np.diag(full)))  # an extra scatter as large as the noise itself
    more = [est.extra_scatter(low @ gen.normal(size=300) + gen.normal(0, np.sqrt(t2), 300),
                              noise, 9) for _ in range(20)]
    assert np.median(more) == pytest.approx(t2, rel=0.3)


def test_covariance_and_its_propagation_match_a_linear_regression():
    gen = np.random.default_rng(7)
    x = gen.normal(size=(50, 3))
    cov = est.covariance(x, gen.normal(size=50), 3)  # residuals of unit variance, roughly
    np.testing.assert_allclose(cov, np.linalg.inv(x.T @ x), rtol=0.5)
    lin = np.array([1.0, -2.0, 0.5])
    assert est.propagate(cov, lin) == pytest.approx(lin @ cov @ lin)
    two = np.vstack([lin, np.eye(3)[0]])
    np.testing.assert_allclose(est.propagate(cov, two)[1, 1], cov[0, 0])
    # an outlier's share is capped at 3 sigma
    z = np.ones(50)
    z[0] = 1e6
    assert np.all(np.isfinite(est.covariance(x, z, 3)))
    assert est.covariance(x, z, 3)[0, 0] < 10 * est.covariance(x, np.ones(50), 3)[0, 0]


def test_the_driver_weights_as_the_sensor_whitens():
    """Weights given as `sw` fit as residuals whitened by the sensor itself."""
    circle = _circle(2)
    sw = np.linspace(0.5, 2.0, 40)

    def evaluate(t):
        r, j = circle.residual(t)
        return r * sw, j * sw[:, None]

    a = est.least_squares(lambda t: circle.residual(t), np.array([0.8, 2.2, 2.7]), sw=sw,
                          tol=1e-12)
    b = est.least_squares(evaluate, np.array([0.8, 2.2, 2.7]), tol=1e-12)
    np.testing.assert_allclose(a.x, b.x, rtol=1e-10)
    assert a.converged and b.converged


def test_the_scatter_loop_stops_when_settled_and_after_its_rounds():
    calls = []

    def step(state, tau2):
        calls.append(tau2)
        return state + 1, est.LsqFit(np.zeros(1), 3, True), tau2 / 2 + 1.0

    done = est.settle_scatter(step, 0, 0.0, lambda old, new, _s: abs(new - old) < 0.3)
    assert calls == [0.0, 1.0, 1.5] and done.tau2 == 1.75 and done.nfev == 9
    done = est.settle_scatter(step, 0, 0.0, lambda *a: False, rounds=2)
    assert done.state == 2 and done.tau2 == 1.5


def test_an_accelerometer_refusal_carries_the_verdict_and_its_fix():
    gen = np.random.default_rng(5)
    k = 12  # poses within 40 degrees of +z: the cross-axis and x/y terms are free
    tilt = np.deg2rad(gen.uniform(0.0, 40.0, k))
    az = gen.uniform(0.0, 2 * np.pi, k)
    u = np.c_[np.sin(tilt) * np.cos(az), np.sin(tilt) * np.sin(az), np.cos(tilt)]
    per = still_from_points(u * 1.01 + 0.02 + gen.normal(0, 1e-4, (k, 3)), units="g",
                            n=np.full(k, 500), std=np.full((k, 3), 2e-3))
    with pytest.raises(accelcal.InsufficientDataError) as err:
        fit(per)
    verdict = err.value.identifiability
    assert isinstance(verdict, est.Identifiability)
    assert verdict.names == ("M_xx", "M_xy", "M_xz", "M_yy", "M_yz", "M_zz", "B_x", "B_y",
                             "B_z")
    assert verdict.free and verdict.fix and verdict.fix in str(err.value)


def test_a_fit_records_its_verdict_beside_the_dilutions():
    res = fit(accelcal.find_still(accelcal.simulate.lab_session(rng=3).recording))
    verdict = res.diagnostics.identifiability
    assert verdict.by_geometry and verdict.fix == ""
    assert dict(zip(verdict.names, verdict.dop, strict=True)) == res.diagnostics.dop


def test_a_gyroscope_refusal_carries_the_verdict_and_the_turns_to_add():
    sim = imu_session(rng=1, turn_axis="z", n_poses=16)
    acc = sim.accel.truth.canonical()
    with pytest.raises(accelcal.InsufficientDataError) as err:
        calibrate_gyro(sim.recording, sim.gyro, acc)
    verdict = err.value.identifiability
    assert verdict.fix.startswith("turn about x and y as well") and verdict.fix in str(err.value)
    assert not verdict.by_geometry and len(verdict.names) == 9
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", accelcal.AccelcalWarning)
        good = imu_session(rng=3)
        res = calibrate_gyro(good.recording, good.gyro, accelcal.calibrate(good.recording))
    assert res.diagnostics.identifiability.by_geometry
    assert list(res.diagnostics.dop.values()) == list(res.diagnostics.identifiability.dop)
