"""The fit: truth recovery, solver agreement, derivatives, robustness, refusals."""

from __future__ import annotations

import warnings
from dataclasses import replace

import numpy as np
import pytest
from scipy.optimize import approx_fprime

import accelcal
from accelcal import InputError, InsufficientDataError, simulate
from accelcal.bounds import _IDX, cramer_rao_bound
from accelcal.fit import build_problem, fit, newton_parts
from accelcal.still import still_from_points
from accelcal.summary import format_result
from helpers import params, sensor_in_model, sigmas


def _quiet_fit(periods, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", accelcal.AccelcalWarning)
        return fit(periods, **kw)


@pytest.mark.parametrize("units", ["g", "m/s^2", "counts"])
@pytest.mark.parametrize("model", ["sphere", "gain", "triangular"])
@pytest.mark.parametrize("solver", ["lm", "newton"])
def test_recovers_truth_within_noise(model, solver, units):
    sensor = sensor_in_model(model, units, rng=11)
    sim = simulate.lab_session(sensor, n_poses=24, rng=12)
    res = _quiet_fit(accelcal.find_still(sim.recording), model=model, solver=solver)
    assert res.status is accelcal.Status.OK
    est, truth = res.calibration, sim.truth
    if model == "triangular":  # compare in the gauge still data can see
        est, truth = est.canonical(), truth.canonical()
    z = (params(est) - params(truth)) / np.where(sigmas(res) > 0, sigmas(res), np.inf)
    assert np.all(np.abs(z) < 4.5), z
    assert res.diagnostics.rms_after_mg < 0.5  # noise 4 mg averaged over ~500 samples


def test_full_model_recovers_rotation_with_pose_labels():
    sensor = sensor_in_model("full", rng=3)
    sim = simulate.tumble(sensor, tilt_deg=0.0, repeats=2, rng=4)
    res = _quiet_fit(accelcal.find_still(sim.recording), model="full")
    z = (params(res.calibration) - params(sim.truth)) / sigmas(res)
    assert np.all(np.abs(z) < 4.5), z
    # the full model keeps the mounting rotation that the truth has (~3 degrees)
    q = sim.truth.canonical().rotation_to(sim.truth)
    assert np.rad2deg(np.arccos((np.trace(q) - 1) / 2)) > 0.5
    assert np.allclose(res.calibration.matrix, sim.truth.matrix, atol=1e-3)


def test_full_model_reports_the_vector_error_before_calibration():
    sensor = sensor_in_model("full", rng=3)
    sim = simulate.tumble(sensor, tilt_deg=0.0, repeats=2, rng=4)
    per = accelcal.find_still(sim.recording)
    res = _quiet_fit(per, model="full")
    faces = np.zeros((len(per), 3))  # the labelled faces, +x..-z up
    faces[np.arange(len(per)), per.pose // 2] = np.where(per.pose % 2 == 0, 1.0, -1.0)
    want = np.linalg.norm(per.mean - faces, axis=1) * 1000.0  # raw in g, so g = 1
    np.testing.assert_allclose(res.diagnostics.residuals_before_mg, want, rtol=1e-9)
    assert res.diagnostics.rms_before_mg > 10 * res.diagnostics.rms_after_mg


def test_full_without_pose_labels_is_refused():
    sim = simulate.lab_session(rng=1)
    with pytest.raises(InsufficientDataError, match="pose"):
        fit(accelcal.find_still(sim.recording), model="full")


def test_newton_and_lm_agree():
    sim = simulate.lab_session(sensor_in_model("triangular", rng=5), rng=6)
    p = accelcal.find_still(sim.recording)
    lm = fit(p, solver="lm", loss="linear")
    nm = fit(p, solver="newton")
    z = (params(lm.calibration) - params(nm.calibration)) / np.where(
        sigmas(lm) > 0, sigmas(lm), np.inf)
    assert np.all(np.abs(z) < 0.1), z  # same data, nearly the same cost: far inside noise
    assert nm.diagnostics.iterations <= 10
    assert nm.diagnostics.converged


def test_uncertainty_is_honest_and_efficient():
    """Errors / reported sigma have unit spread; the variance reaches the Cramer-Rao bound."""
    rng = np.random.default_rng(21)
    sensor = sensor_in_model("triangular", rng=21)
    dirs = simulate.random_directions(16, rng)
    errs, sig = [], []
    crb = None
    for _ in range(60):
        sim = simulate.lab_session(sensor, directions=dirs, rng=rng)
        res = fit(accelcal.find_still(sim.recording))
        c, t = res.calibration.canonical(), sim.truth.canonical()
        errs.append([c.matrix[i, j] - t.matrix[i, j] for i, j in _IDX] + list(c.offset - t.offset))
        sig.append([res.uncertainty.matrix[i, j] for i, j in _IDX] + list(res.uncertainty.offset))
        if crb is None:
            crb = cramer_rao_bound(t, sim.directions, np.diff(sim.still, axis=1).ravel(),
                                   sensor.noise)
    errs, sig = np.array(errs), np.array(sig)
    z = errs / sig
    spread = z.std(axis=0)
    assert np.all((spread > 0.6) & (spread < 1.5)), spread
    efficiency = np.diag(crb) / np.mean(errs**2, axis=0)
    # 60 repeats: the ratio's own spread is ~0.2; a window-mean fit sits near 0.7
    assert np.mean(efficiency) > 0.85, efficiency
    assert np.all(efficiency > 0.5), efficiency


def test_robust_loss_beats_least_squares_with_outliers():
    sim = simulate.lab_session(sensor_in_model("triangular", rng=8), n_poses=30, rng=9)
    p = accelcal.find_still(sim.recording)
    mean = p.mean.copy()
    mean[[3, 17]] *= 1.03  # two periods 30 mg off (a bump during the pose)
    bad = replace(p, mean=mean)
    truth = sim.truth.canonical()
    err = {}
    for loss in ("linear", "huber", "cauchy"):
        c = _quiet_fit(bad, loss=loss).calibration.canonical()
        err[loss] = np.linalg.norm(params(c) - params(truth))
    assert err["huber"] < 0.5 * err["linear"]
    assert err["cauchy"] < 0.5 * err["linear"]


@pytest.mark.parametrize("model", ["sphere", "gain", "triangular", "full"])
@pytest.mark.parametrize("temperature", [False, True])
def test_jacobian_matches_finite_differences(model, temperature):
    sensor = sensor_in_model("full", rng=2, temperature=True)
    sim = (simulate.tumble(sensor, repeats=3, rng=2) if model == "full" else
           simulate.lab_session(sensor, n_poses=30, temperature=(10, 40), rng=2))
    rec = sim.recording
    if model == "full":
        rec = replace(rec, temperature=np.linspace(10, 40, len(rec)))
    p = accelcal.find_still(rec)
    prob, *_ = build_problem(p, model, 1.0, "g", temperature)
    theta = prob.theta0() + np.random.default_rng(0).normal(0, 1e-3, prob.n_params)
    _, jac, _ = prob.residual(theta)
    for k in range(0, jac.shape[0], 7):
        num = approx_fprime(theta, lambda t, k=k: prob.residual(t)[0][k], 1e-7)
        assert np.allclose(jac[k], num, atol=1e-6), (k, jac[k] - num)


def test_newton_gradient_and_hessian_are_exact():
    sim = simulate.lab_session(rng=3)
    p = accelcal.find_still(sim.recording)
    prob, *_ = build_problem(p, "triangular", 1.0, "g")
    w = np.random.default_rng(1).uniform(0.5, 2.0, len(p))
    theta = prob.theta0() + np.random.default_rng(2).normal(0, 1e-2, prob.n_params)
    _, grad, hess = newton_parts(prob, theta, w)
    num_g = approx_fprime(theta, lambda t: newton_parts(prob, t, w)[0], 1e-7)
    assert np.allclose(grad, num_g, rtol=1e-4, atol=1e-6)
    num_h = np.array([approx_fprime(theta, lambda t, i=i: newton_parts(prob, t, w)[1][i], 1e-7)
                      for i in range(len(theta))])
    assert np.allclose(hess, num_h, rtol=1e-4, atol=1e-4)


def test_seed_rows_are_refused():
    rows = np.array([[0.686143985, 9.693013241, 0.146230973],
                     [0.307313184, -9.555131822, 0.121707371],
                     [10.20588166, 0.146627372, 0.293913142],
                     [-9.235730337, 0.149835656, -0.153514714]])
    with pytest.raises(InsufficientDataError, match="4 still periods cannot determine the 9"):
        fit(still_from_points(rows, units="m/s^2"), units="m/s^2")


@pytest.mark.parametrize("cap_deg", [0.0, 15.0])
def test_z_only_orientations_are_refused(cap_deg):
    rng = np.random.default_rng(4)
    th = np.deg2rad(rng.uniform(0, cap_deg, 20))
    ph = rng.uniform(0, 2 * np.pi, 20)
    up = np.where(np.arange(20) % 2, 1.0, -1.0)
    d = np.column_stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), up * np.cos(th)])
    sim = simulate.lab_session(directions=d, rng=5)
    p = accelcal.find_still(sim.recording)
    for model in ("triangular", "gain"):
        with pytest.raises(InsufficientDataError, match=r"\+Z/-Z.*X and Y up and down"):
            fit(p, model=model)


def test_six_position_tumble_refuses_triangular_and_fits_gain():
    sensor = sensor_in_model("gain", rng=6)
    sim = simulate.tumble(sensor, tilt_deg=1.0, repeats=2, rng=7)
    p = accelcal.find_still(sim.recording)
    with pytest.raises(InsufficientDataError, match=r"six-position.*model='gain'"):
        fit(p)
    res = fit(p, model="gain")
    z = (params(res.calibration) - params(sim.truth)) / np.where(
        sigmas(res) > 0, sigmas(res), np.inf)
    assert np.all(np.abs(z) < 4.5)


def test_single_tumble_pass_gain_is_exactly_determined():
    sim = simulate.tumble(sensor_in_model("gain", rng=9), tilt_deg=0.5, rng=9)
    with pytest.warns(accelcal.AccelcalWarning, match="redundancy"):
        res = fit(accelcal.find_still(sim.recording), model="gain")
    assert res.status is accelcal.Status.POOR
    assert np.allclose(res.calibration.offset, sim.truth.offset, atol=2e-3)


def test_temperature_terms_are_recovered():
    sensor = sensor_in_model("triangular", rng=4, temperature=True)
    sim = simulate.lab_session(sensor, n_poses=60, temperature=(5, 45), rng=4)
    p = accelcal.find_still(sim.recording)
    res = fit(p, temperature=True)
    t, tt, u = res.calibration.temperature, sim.truth.temperature, res.uncertainty
    assert np.all(np.abs(t.offset_tc - tt.offset_tc) < 4.5 * u.offset_tc)
    assert np.all(np.abs(t.gain_tc - tt.gain_tc) < 4.5 * u.gain_tc)
    # without the terms the residual keeps what temperature did; with them it is gone
    plain = _quiet_fit(p, temperature=False)
    assert plain.diagnostics.rms_after_mg > 5 * res.diagnostics.rms_after_mg
    cal_t = res.calibration
    f = cal_t.apply(p.mean, p.temperature)
    assert np.sqrt(np.mean((np.linalg.norm(f, axis=1) - 1) ** 2)) * 1000 < 0.5


def test_temperature_terms_are_chosen_when_they_predict_left_out_periods_better():
    """By default the terms are fitted where temperature moved the readings (and said so),
    and left out where it did not or could not tell."""
    sensor = sensor_in_model("triangular", rng=4, temperature=True)
    drifting = accelcal.find_still(
        simulate.lab_session(sensor, n_poses=60, temperature=(5, 45), rng=4).recording)
    auto = _quiet_fit(drifting)
    assert auto.calibration.temperature is not None
    assert "temperature terms fitted (held-out error" in auto.message
    forced = _quiet_fit(drifting, temperature=True)
    np.testing.assert_array_equal(auto.calibration.matrix, forced.calibration.matrix)
    # the same poses and temperatures from a sensor that does not drift
    steady = accelcal.find_still(simulate.lab_session(
        sensor_in_model("triangular", rng=4), n_poses=60, temperature=(5, 45),
        rng=4).recording)
    plain = _quiet_fit(steady)
    assert plain.calibration.temperature is None
    assert "no temperature terms (held-out error" in plain.message
    narrow = accelcal.find_still(simulate.lab_session(temperature=(25.0, 26.0), rng=1).recording)
    res = _quiet_fit(narrow)  # 1 degC cannot tell
    assert res.calibration.temperature is None and "span 1.0 degC, under 3 degC" in res.message
    res = _quiet_fit(drifting, solver="newton")
    assert res.calibration.temperature is None and "solver 'newton' fits none" in res.message
    # a period without a temperature does not stop the choice: it is made on the others
    gap = replace(drifting, temperature=np.where(np.arange(len(drifting)) == 3, np.nan,
                                                 drifting.temperature))
    res = _quiet_fit(gap)
    assert res.calibration.temperature is not None and res.diagnostics.n_periods == 59
    sparse = replace(drifting, temperature=np.where(np.arange(len(drifting)) % 2 == 0, np.nan,
                                                    drifting.temperature))
    res = _quiet_fit(sparse)
    assert res.calibration.temperature is None
    assert "only 30 of 60 still periods have a temperature" in res.message
    lab = accelcal.find_still(simulate.lab_session(rng=2).recording)  # no temperature at all
    assert _quiet_fit(lab).message == "calibration fitted"


def test_temperature_range_too_narrow_is_refused():
    sim = simulate.lab_session(temperature=(25.0, 26.0), rng=1)
    with pytest.raises(InsufficientDataError, match="too narrow"):
        fit(accelcal.find_still(sim.recording), temperature=True)


@pytest.mark.parametrize(("kw", "word"), [
    ({"model": "ellipse"}, "`model`"), ({"solver": "bfgs"}, "`solver`"),
    ({"loss": "l3"}, "`loss`"), ({"gravity": -1.0}, "`gravity`"),
    ({"units": "ft/s^2"}, "`units`"), ({"solver": "newton", "model": "full"}, "newton"),
    ({"gravity": 9.81}, "not a local gravity in g"),
])
def test_bad_arguments_name_the_argument(kw, word):
    p = accelcal.find_still(simulate.lab_session(n_poses=12, rng=0).recording)
    with pytest.raises(InputError, match=word):
        fit(p, **kw)


def test_local_gravity_and_output_units():
    sim = simulate.lab_session(rng=2)
    p = accelcal.find_still(sim.recording)
    res = fit(p, units="m/s^2", gravity=9.81)
    f = res.calibration.apply(p.mean)
    assert np.allclose(np.linalg.norm(f, axis=1), 9.81, atol=5e-3)
    assert res.calibration.units == "m/s^2" and res.calibration.gravity == 9.81


def test_result_to_dict_is_json_ready():
    import json

    res = fit(accelcal.find_still(simulate.lab_session(rng=3).recording))
    d = json.loads(json.dumps(res.to_dict()))
    assert d["fit"]["status"] == "ok"
    assert accelcal.Calibration.from_dict(d).allclose(res.calibration)


def test_free_living_day_beats_ggir_method_on_the_same_day():
    sim = simulate.free_living(hours=12, fs=50, rng=13)
    ours = accelcal.calibrate(sim.recording)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", accelcal.AccelcalWarning)
        ggir = accelcal.calibrate(sim.recording, method="ggir")
    assert ggir.calibration.model == "gain"
    means = np.array([sim.recording.acc[a:b].mean(axis=0) for a, b in sim.still])

    def err(cal):
        return np.mean(np.abs(np.linalg.norm(cal.apply(means), axis=1) - 1.0)) * 1000

    assert err(ours.calibration) < 0.5 * err(ggir.calibration)
    z = (params(ours.calibration.canonical()) - params(sim.truth.canonical())) / np.where(
        sigmas(ours) > 0, sigmas(ours), np.inf)
    assert np.all(np.abs(z) < 4.5), z
    d = ours.diagnostics
    assert d.hours_still > 1.0 and np.isfinite(d.held_out_mg)
    assert d.mean_abs_after_mg < 0.2 * d.mean_abs_before_mg


def test_ggir_sphere_criterion():
    d = np.array([[0, 0, 1.0], [0, 0, -1.0], [0.2, 0, 0.98], [0, 0.2, -0.98]] * 3)
    sim = simulate.lab_session(directions=d, pose_seconds=(20, 30), rng=1)
    with pytest.raises(InsufficientDataError, match="sphere criterion"):
        accelcal.calibrate(sim.recording, method="ggir")


def test_points_without_noise_estimates_use_the_scatter():
    """A Magneto-style table of averaged readings: weights and sigma come from the scatter."""
    sensor = sensor_in_model("triangular", rng=1)
    rng = np.random.default_rng(3)
    zs = []
    for _ in range(30):
        d = simulate.random_directions(30, rng)
        raw = sensor.truth.invert(d) + rng.normal(0, 0.0005, (30, 3))
        res = accelcal.calibrate(raw, points=True)
        c, t = res.calibration.canonical(), sensor.truth.canonical()
        zs.append((c.offset - t.offset) / res.uncertainty.offset)
    spread = np.std(zs)
    assert 0.6 < spread < 1.5, spread


def test_refusal_points_to_the_pose_labels_when_there_are_some():
    sim = simulate.tumble(tilt_deg=0.2, rng=5)
    with pytest.raises(InsufficientDataError, match="carry pose labels, so model='full' applies"):
        fit(accelcal.find_still(sim.recording))


@pytest.mark.parametrize("n, clustered", [(1, False), (40, False), (700, True), (3000, True)])
def test_distinct_directions_are_the_greedy_count(n, clustered):
    """Directions more than 10 degrees from every earlier kept one, counted a block at a
    time, are those the one-by-one greedy rule keeps."""
    from accelcal.fit import coverage_of

    rng = np.random.default_rng(n)
    u = rng.normal(size=(n, 3))
    if clustered:  # most periods in a few poses, as in free-living data
        u[: n // 2] = u[0] + rng.normal(0.0, 0.05, (n // 2, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    kept: list[np.ndarray] = []
    for v in u:
        if not any(k @ v >= np.cos(np.deg2rad(10.0)) for k in kept):
            kept.append(v)
    assert coverage_of(u).distinct == len(kept)
    assert coverage_of(u[:0]).distinct == 0


def _closest_point_fit(x, temp, iterations=20000):
    """GGIR's calibration as its paper and code describe it: calibrated windows
    (x + offset) * scale + temp * tempoffset, refined by per-axis weighted regressions on
    their closest points on the unit sphere, each window weighted by 1 / its distance to
    the sphere (at most 100), until nothing changes."""
    k = len(x)
    offset, scale, toff = np.zeros(3), np.ones(3), np.zeros(3)
    w = np.ones(k)
    for _ in range(iterations):
        curr = (x + offset) * scale + temp[:, None] * toff
        closest = curr / np.linalg.norm(curr, axis=1, keepdims=True)
        before = np.concatenate([offset, scale, toff])
        for a in range(3):
            design = np.column_stack([np.ones(k), curr[:, a], temp])
            c = np.linalg.lstsq(design * np.sqrt(w)[:, None], closest[:, a] * np.sqrt(w),
                                rcond=None)[0]
            offset[a] += c[0] / (scale[a] * c[1])
            toff[a] = toff[a] * c[1] + c[2]
            scale[a] *= c[1]
            curr[:, a] = design @ c
        w = np.minimum(1.0 / np.linalg.norm(curr - closest, axis=1), 100.0)
        if np.max(np.abs(np.concatenate([offset, scale, toff]) - before)) < 1e-13:
            break
    return lambda xs, ts: (xs + offset) * scale + ts[:, None] * toff


@pytest.mark.parametrize("drift", [False, True])
def test_ggir_method_is_ggirs_closest_point_fit(drift):
    """--ggir calibrates GGIR's windows as GGIR's own iterations do: its robust weights
    matter for a misaligned sensor the gain model cannot fit (norm errors beyond 10 mg),
    and with temperatures it fits GGIR's offset drift and recovers the sensor's."""
    sensor = sensor_in_model("gain", rng=6, temperature=True) if drift else \
        simulate.random_sensor("g", rng=6, misalignment_deg=4.0)
    if drift:  # GGIR's model drifts offsets only
        t = sensor.truth.temperature
        sensor = replace(sensor, truth=replace(sensor.truth, temperature=replace(
            t, gain_tc=np.zeros(3), offset_tc=np.array([1.5e-3, -1.0e-3, 0.8e-3]))))
    sim = simulate.free_living(sensor, hours=12, fs=50, temperature=(20, 34) if drift
                               else None, rng=6)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", accelcal.AccelcalWarning)
        res = accelcal.calibrate(sim.recording, method="ggir")
    cal, windows = res.calibration, res.still
    assert (cal.temperature is not None) == drift
    temp = windows.temperature - windows.temperature.mean() if drift else np.zeros(len(windows))
    ref = _closest_point_fit(windows.mean, temp)(windows.mean, temp)
    ours = cal.apply(windows.mean, windows.temperature) if drift else cal.apply(windows.mean)
    assert np.max(np.abs(ours - ref)) < 2e-6  # g, on every window
    if not drift:  # many windows past the knee, so the weights decide the fit
        assert np.mean(np.abs(np.linalg.norm(ref, axis=1) - 1.0) > 0.01) > 0.05
    if drift:
        assert "temperature offsets fitted" in res.message
        assert "no gain drift fitted" in format_result(res) and res.uncertainty.gain_tc is None
        np.testing.assert_array_equal(cal.temperature.gain_tc, 0.0)
        np.testing.assert_allclose(cal.temperature.offset_tc,
                                   sensor.truth.temperature.offset_tc, atol=5e-5)


@pytest.mark.parametrize("temp", [25.0, (45.0, 50.0)])
def test_ggir_method_leaves_out_temperatures_it_cannot_use(temp):
    """A constant temperature cannot separate drift from offsets, and one above 40 degC is
    not worn on skin (GGIR ignores it): the plain offset + gain fit."""
    sim = simulate.free_living(hours=6, fs=50, rng=2)
    n = len(sim.recording)
    t = np.full(n, temp) if np.isscalar(temp) else np.linspace(*temp, n)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", accelcal.AccelcalWarning)
        res = accelcal.calibrate(replace(sim.recording, temperature=t), method="ggir")
        plain = accelcal.calibrate(sim.recording, method="ggir")
    assert res.calibration.temperature is None
    np.testing.assert_array_equal(res.calibration.matrix, plain.calibration.matrix)
