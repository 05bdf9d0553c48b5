"""The gyroscope at its Cramer-Rao bound: the residuals' noise model, the bound, the
trimming of still periods where the gyroscope already turns, and the fit's efficiency on
sessions shaped as people record them (slow starts of hand-held turns)."""

from __future__ import annotations

import functools
import warnings

import numpy as np
import pytest

import accelcal
from accelcal._errors import InputError
from accelcal.bounds import (
    GYRO_GROUPS,
    gyro_cramer_rao_bound,
    gyro_errors,
    gyro_sigmas,
    imu_cramer_rao_bound,
)
from accelcal.gyro import calibrate_gyro, imu_session, random_gyro
from accelcal.gyro.fit import Whitener
from accelcal.gyro.moves import build_moves, quiet_ranges


def _session(seed: int, *, n_poses: int = 30, raw_units: str = "deg/s"):
    """As the README's benchmark: 4-s poses, 2-s sin^2 turns, a 10-cm lever arm."""
    gen = np.random.default_rng(seed)
    gyro = random_gyro(raw_units, rng=gen, gain_error=0.01, misalignment_deg=0.35,
                       bias_dps=0.5)
    return imu_session(n_poses=n_poses, fs=100.0, pose_seconds=(4.0, 4.0),
                       move_seconds=(2.0, 2.0), raw_units=raw_units, gyro=gyro,
                       gyro_noise_dps=0.05, profile="sin2", lever_arm_m=0.1, rng=gen)


def _truth(sim):
    t = sim.gyro_truth
    c = -np.linalg.solve(t.matrix, t.offset)
    raw = np.linalg.solve(t.matrix, sim.rates.T).T + c  # noiseless
    n = sim.still[:, 1] - sim.still[:, 0]
    acc_noise = sim.accel.noise * float(np.mean(np.diag(sim.accel.truth.matrix)))
    return t.matrix, c, raw, sim.poses[:, 2, :], acc_noise**2 / n


def test_the_residuals_carry_the_noise_their_covariance_states():
    """Monte Carlo of the moves' residuals under both sensors' white noise against
    `Moves.covariance`: each move's block and the block consecutive moves share."""
    sim = _session(3, n_poses=8)
    mg, c, raw, u, var_u = _truth(sim)
    noise = np.full(3, sim.gyro_noise)
    base = build_moves(raw, sim.recording.time, sim.still[:, 0], sim.still[:, 1], u, var_u)
    diag, lower = base.covariance(mg, c, noise)
    rng = np.random.default_rng(0)
    draws = []
    for _ in range(600):
        du = rng.normal(size=u.shape)
        du -= np.sum(du * u, axis=1, keepdims=True) * u  # tangent, var_u per component
        un = u + du * np.sqrt(var_u)[:, None]
        un /= np.linalg.norm(un, axis=1, keepdims=True)
        moves = build_moves(raw + rng.normal(0.0, sim.gyro_noise, raw.shape),
                            sim.recording.time, sim.still[:, 0], sim.still[:, 1], un, var_u)
        r = moves.residual(mg, c)
        # the tangent bases turn with the measured directions: project on the true ones
        v = np.einsum("mka,mk->ma", moves.basis, r)
        draws.append(np.einsum("mka,ma->mk", base.basis, v).ravel())
    emp = np.cov(np.array(draws).T)
    m = len(base)
    for i in range(m):
        blk = emp[2 * i: 2 * i + 2, 2 * i: 2 * i + 2]
        np.testing.assert_allclose(np.trace(blk), np.trace(diag[i]), rtol=0.15)
        if i:
            cross = emp[2 * i: 2 * i + 2, 2 * i - 2: 2 * i]
            scale = np.sqrt(np.trace(diag[i]) * np.trace(diag[i - 1])) / 2
            assert np.abs(cross - lower[i]).max() < 0.25 * scale
            assert np.abs(lower[i]).max() > 0.2 * scale  # the shared direction matters


def test_whitening_is_the_covariance_inverse():
    rng = np.random.default_rng(1)
    m = 7
    a = rng.normal(size=(2 * m, 2 * m))
    full = np.zeros((2 * m, 2 * m))
    for i in range(m):  # a block-tridiagonal covariance
        for j in range(max(0, i - 1), min(m, i + 2)):
            full[2 * i: 2 * i + 2, 2 * j: 2 * j + 2] = (a @ a.T)[2 * i: 2 * i + 2,
                                                              2 * j: 2 * j + 2]
    full += 2 * m * np.eye(2 * m)  # diagonally dominant: positive definite
    diag = np.array([full[2 * i: 2 * i + 2, 2 * i: 2 * i + 2] for i in range(m)])
    lower = np.array([np.zeros((2, 2))] + [full[2 * i: 2 * i + 2, 2 * i - 2: 2 * i]
                                           for i in range(1, m)])
    r = rng.normal(size=2 * m)
    w = Whitener(diag, lower, tau2=0.3)
    s = full + 0.3 * np.eye(2 * m)
    assert w.quadratic(r) == pytest.approx(r @ np.linalg.solve(s, r), rel=1e-10)
    np.testing.assert_allclose(w(r), np.linalg.solve(np.linalg.cholesky(s), r), atol=1e-12)


def test_the_bound_refuses_mismatched_inputs():
    sim = _session(0, n_poses=6)
    _, _, raw, u, var_u = _truth(sim)
    with pytest.raises(InputError, match="`still` must be"):
        gyro_cramer_rao_bound(sim.gyro_truth, raw, sim.recording.time, sim.still, u[:-1],
                              var_u, sim.gyro_noise)
    with pytest.raises(InputError, match="`noise` must be positive"):
        gyro_cramer_rao_bound(sim.gyro_truth, raw, sim.recording.time, sim.still, u, var_u, 0)


def test_still_periods_that_swallow_a_slow_start_are_trimmed_back():
    """A still detector that ran 0.3 s into every turn (its slow start and end are far
    below what the accelerometer can see) is trimmed back to where the gyroscope turns, and
    never trims a true still period's edges."""
    sim = _session(5, n_poses=10)
    start, stop = sim.still[:, 0].copy(), sim.still[:, 1].copy()
    gyro = np.asarray(sim.gyro, float)
    c = np.median(gyro[np.concatenate([np.arange(a, b) for a, b in sim.still])], axis=0)
    noise = np.full(3, sim.gyro_noise)
    a, b = quiet_ranges(gyro, 100.0, start, stop, c, noise)
    assert np.all(a - start <= 2) and np.all(stop - b <= 2)  # true edges: (almost) kept
    wide_start, wide_stop = start.copy(), stop.copy()
    wide_start[1:] -= 30
    wide_stop[:-1] += 30
    a, b = quiet_ranges(gyro, 100.0, wide_start, wide_stop, c, noise)
    assert np.all(a[1:] >= start[1:] - 12) and np.all(b[:-1] <= stop[:-1] + 12)
    assert np.all(a[1:] > wide_start[1:] + 15) and np.all(b[:-1] < wide_stop[:-1] - 15)


@functools.cache
def _fitted(seed: int):
    """A `_session` fitted as users do (`accelcal.calibrate`, then `calibrate_gyro` on its
    result), and its gyroscope fitted on the true accelerometer over the same still
    periods, with the bounds at the session's truth."""
    sim = _session(seed)
    _, _, raw, u, var_u = _truth(sim)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", accelcal.AccelcalWarning)
        acc = accelcal.calibrate(sim.recording)
        known = calibrate_gyro(sim.recording, sim.gyro, sim.accel.truth, still=acc.still,
                               raw_units="deg/s")
        end = calibrate_gyro(sim.recording, sim.gyro, acc, raw_units="deg/s")
    gyro_only = gyro_cramer_rao_bound(sim.gyro_truth, raw, sim.recording.time, sim.still, u,
                                      var_u, sim.gyro_noise)
    imu = imu_cramer_rao_bound(sim.accel.truth, sim.gyro_truth, raw, sim.recording.time,
                               sim.still, u, sim.accel.noise, sim.gyro_noise)
    return sim, acc, known, end, gyro_only, imu


@pytest.mark.slow
def test_the_gyroscope_fit_is_efficient_against_its_bound():
    """Over 40 sessions shaped as hand-held ones (`_session`), the gyroscope fitted on the
    true accelerometer calibration: efficiency 1 / mean((error / bound sigma)^2) of the
    relative gains, the axes and the bias each above 0.85 (the bound:
    `gyro_cramer_rao_bound`, at the session's truth)."""
    z = {k: [] for k in GYRO_GROUPS}
    for seed in range(40):
        sim, _, res, _, bound, _ = _fitted(seed)  # the detector's still periods, not the truth
        sig = gyro_sigmas(sim.gyro_truth, bound)
        err = gyro_errors(sim.gyro_truth, res.calibration)
        for k in GYRO_GROUPS:
            z[k].append(err[k] / sig[k])
    efficiency = {k: 1.0 / float(np.mean(np.concatenate(v) ** 2)) for k, v in z.items()}
    assert all(e > 0.85 for e in efficiency.values()), efficiency


@pytest.mark.slow
def test_end_to_end_the_gyroscope_is_efficient_and_states_its_error():
    """The same 40 sessions end to end, the gyroscope on accelcal's own accelerometer
    calibration and judged against the truth in that calibration's frame: efficiency above
    0.85 for the gains, the axes and the bias against the bound of that sequential
    estimate (`imu_cramer_rao_bound`: the accelerometer's own error carried in), and the
    stated 1-sigma honest: the mean squared error over it within 2/3 and 3/2 per group."""
    z = {k: [] for k in GYRO_GROUPS}
    stated = {k: [] for k in GYRO_GROUPS}
    for seed in range(40):
        sim, acc, _, res, _, imu = _fitted(seed)
        err = gyro_errors(sim.gyro_truth_in(acc), res.calibration)
        sig = gyro_sigmas(imu.gyro, imu.sequential)
        unc = res.uncertainty
        said = {"gain": unc.gain_pct / 100.0, "axis": np.radians(unc.misalignment_deg.ravel()
                                                                 [[1, 2, 3, 5, 6, 7]]),
                "bias": np.radians(unc.bias_dps)}
        for k in GYRO_GROUPS:
            z[k].append(err[k] / sig[k])
            stated[k].append(err[k] / said[k])
    efficiency = {k: 1.0 / float(np.mean(np.concatenate(v) ** 2)) for k, v in z.items()}
    spread = {k: float(np.mean(np.concatenate(v) ** 2)) for k, v in stated.items()}
    assert all(e > 0.85 for e in efficiency.values()), efficiency
    assert all(2 / 3 < s < 3 / 2 for s in spread.values()), spread


# -- the gyroscope on top of an accelerometer fitted from the same session -----------------
def _plain_imu_bound(sim, raw, step=1e-6):
    """`imu_cramer_rao_bound` written plainly on the linear-Gaussian model it states: every
    Jacobian by central differences (rotations by scipy), the moves' noise by differences
    over every raw gyroscope sample, the sequential estimate as the two weighted
    least-squares steps themselves (not the formula), and the frame by
    `Calibration.rotation_to`."""
    from scipy.spatial.transform import Rotation

    from accelcal.bounds import _IDX
    from accelcal.model import Calibration

    acc = sim.accel.truth
    can = acc.canonical()
    q0 = acc.matrix @ np.linalg.inv(can.matrix)
    u = sim.poses[:, 2, :] @ q0  # the true directions in the triangular frame
    mg = q0.T @ sim.gyro_truth.matrix
    c = -np.linalg.solve(sim.gyro_truth.matrix, sim.gyro_truth.offset)
    time, rng = sim.recording.time, sim.still
    k, s2, sg2 = len(u), sim.accel.noise ** 2, sim.gyro_noise ** 2
    n = (rng[:, 1] - rng[:, 0]).astype(float)
    tan = [np.linalg.svd(d[None, :])[2][1:] for d in u]  # (2, 3) rows normal to d
    na, ng, p = 9, 12, 21 + 2 * k

    def acc_of(x):
        m = can.matrix.copy()
        for col, (i, j) in enumerate(_IDX):
            m[i, j] += x[col]
        return m, can.offset + x[6:9]

    def direction(x, i):
        d = u[i] + tan[i].T @ x[21 + 2 * i: 23 + 2 * i]
        return d / np.linalg.norm(d)

    def still_mean(x, i):
        m, b = acc_of(x)
        return np.linalg.solve(m, direction(x, i) - b)

    def move(x, i, samples):
        g = mg + x[9:18].reshape(3, 3)
        cc = c + x[18:21]
        a, b = rng[i, 1] - 1, rng[i + 1, 0]
        rho = 0.5 * (samples[a:b] + samples[a + 1: b + 1]) - cc
        rot = np.eye(3)
        for r in Rotation.from_rotvec((rho @ g.T) * np.diff(time[a: b + 1])[:, None]):
            rot = rot @ r.as_matrix()
        return tan[i + 1] @ (rot.T @ direction(x, i) - direction(x, i + 1))

    def jac(f, size):
        cols = []
        for q in range(size):
            e = np.zeros(size)
            e[q] = step
            cols.append((f(e) - f(-e)) / (2 * step))
        return np.array(cols).T

    zero = np.zeros(p)
    still_rows = [jac(lambda e, i=i: still_mean(zero + e, i), p) for i in range(k)]
    move_rows, move_cov = [], []
    for i in range(k - 1):
        move_rows.append(jac(lambda e, i=i: move(zero + e, i, raw), p))
        a, b = rng[i, 1] - 1, rng[i + 1, 0]
        d_raw = jac(lambda e, i=i, a=a, b=b: move(zero, i, raw + np.pad(
            e.reshape(-1, 3), ((a, len(raw) - b - 1), (0, 0)))), 3 * (b - a + 1))
        move_cov.append(sg2 * d_raw @ d_raw.T)
    rest_c = np.zeros((3, p))
    rest_c[:, 18:21] = np.eye(3)  # the still samples' mean measures c
    # the whole model, linear: y = X dx + noise, noise covariance V (block diagonal)
    x_all = np.vstack(still_rows + move_rows + [rest_c])
    v = np.zeros((len(x_all),) * 2)
    for i in range(k):
        v[3 * i: 3 * i + 3, 3 * i: 3 * i + 3] = s2 / n[i] * np.eye(3)
    for i, cv in enumerate(move_cov):
        v[3 * k + 2 * i: 3 * k + 2 * i + 2, 3 * k + 2 * i: 3 * k + 2 * i + 2] = cv
    v[-3:, -3:] = sg2 / np.sum(n) * np.eye(3)
    vinv = np.linalg.inv(v)
    info = x_all.T @ vinv @ x_all
    aa, gg, ph = np.r_[:na], np.r_[na:na + ng], np.r_[na + ng:p]
    # the frame: the truth turns with the least-squares rotation to the fitted accelerometer
    d = jac(lambda e: (can.rotation_to(Calibration(*acc_of(np.pad(e, (0, p - 9)))))
                       @ mg).ravel(), 9)
    d = np.vstack([d, np.zeros((3, 9))])
    joint = np.linalg.inv(info)[:na + ng, :na + ng]
    lin = np.hstack([-d, np.eye(ng)])
    # the sequential estimate: (a, phi) from the still means, then (g, phi) holding a
    ys = np.r_[:3 * k]
    xs = x_all[ys][:, np.r_[aa, ph]]
    step1 = np.linalg.solve(xs.T @ vinv[np.ix_(ys, ys)] @ xs, xs.T @ vinv[np.ix_(ys, ys)])
    a_of_y = np.zeros((na, len(x_all)))
    a_of_y[:, ys] = step1[:na]
    rest = np.r_[gg, ph]
    xr = x_all[:, rest]
    h = np.linalg.solve(xr.T @ vinv @ xr, xr.T @ vinv)
    g_of_y = (h @ (np.eye(len(x_all)) - x_all[:, aa] @ a_of_y))[:ng]
    err = g_of_y - d @ a_of_y  # against the truth in the fitted accelerometer's frame
    return {"joint": lin @ joint @ lin.T, "joint_accel": joint[:na, :na],
            "gyro_given_accel": np.linalg.inv(info[np.ix_(rest, rest)])[:ng, :ng],
            "sequential": err @ v @ err.T, "accel": (a_of_y @ v @ a_of_y.T)}


def test_the_imu_bound_is_the_plain_models_fisher_information():
    """On a small session (12 poses, 25 Hz) every bound of `imu_cramer_rao_bound` agrees
    with the plainly written model (`_plain_imu_bound`), and they order as they must:
    gyroscope given the accelerometer <= joint <= sequential."""
    gen = np.random.default_rng(11)
    gyro = random_gyro("deg/s", rng=gen, gain_error=0.01, misalignment_deg=0.35, bias_dps=0.5)
    sim = imu_session(n_poses=12, fs=25.0, pose_seconds=(1.0, 1.0), move_seconds=(1.0, 1.0),
                      raw_units="deg/s", gyro=gyro, gyro_noise_dps=0.05, profile="sin2",
                      rng=gen)
    _, _, raw, u, _ = _truth(sim)
    got = imu_cramer_rao_bound(sim.accel.truth, sim.gyro_truth, raw, sim.recording.time,
                               sim.still, u, sim.accel.noise, sim.gyro_noise)
    ref = _plain_imu_bound(sim, raw)
    for name, want in ref.items():
        have = getattr(got, name)
        sd = np.sqrt(np.diag(want))
        np.testing.assert_allclose(np.sqrt(np.diag(have)), sd, rtol=1e-3, err_msg=name)
        np.testing.assert_allclose(have / np.outer(sd, sd), want / np.outer(sd, sd),
                                   atol=1e-3, err_msg=name)
    given, joint, seq = got.gyro_given_accel, got.joint, got.sequential
    assert np.linalg.eigvalsh(joint - given).min() > -1e-9 * np.abs(given).max()
    assert np.linalg.eigvalsh(seq - joint).min() > -1e-9 * np.abs(given).max()


def test_the_imu_bound_with_the_accelerometer_known_is_the_gyroscopes():
    """With the accelerometer known the bound is `gyro_cramer_rao_bound`'s (that one
    takes the direction noise as isotropic, an accelerometer gain of a few percent from
    exact)."""
    sim = _session(2)
    _, _, raw, u, var_u = _truth(sim)
    got = imu_cramer_rao_bound(sim.accel.truth, sim.gyro_truth, raw, sim.recording.time,
                               sim.still, u, sim.accel.noise, sim.gyro_noise)
    old = gyro_cramer_rao_bound(sim.gyro_truth, raw, sim.recording.time, sim.still, u, var_u,
                                sim.gyro_noise)
    new, ref = gyro_sigmas(got.gyro, got.gyro_given_accel), gyro_sigmas(sim.gyro_truth, old)
    for k in GYRO_GROUPS:
        np.testing.assert_allclose(new[k], ref[k], rtol=0.02, err_msg=k)


def test_the_stated_uncertainty_carries_the_accelerometers():
    """Fitted on a CalibrationResult, the gyroscope's stated covariance adds the
    accelerometer's: how the fit moves when the accelerometer moves (less the turn of the
    frame it is expressed in), checked here by refitting on the accelerometer moved by one
    covariance direction each way; on a bare Calibration nothing is added."""
    from dataclasses import replace

    from accelcal.model import Calibration

    sim = _session(4)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", accelcal.AccelcalWarning)
        acc = accelcal.calibrate(sim.recording)
        cov_a = acc.uncertainty.calibration_covariance
        delta = cov_a[:, 0] / np.sqrt(cov_a[0, 0])  # M_xx by 1 sigma, the rest with it
        one = replace(acc, uncertainty=replace(acc.uncertainty,
                                               calibration_covariance=np.outer(delta, delta)))
        kw = {"still": acc.still, "raw_units": "deg/s", "loss": "linear"}
        with_acc = calibrate_gyro(sim.recording, sim.gyro, one, **kw)
        bare = calibrate_gyro(sim.recording, sim.gyro, acc.calibration, **kw)
        fits = {}
        for sign in (1.0, -1.0):
            moved = Calibration(acc.calibration.matrix + sign * delta[:9].reshape(3, 3),
                                acc.calibration.offset + sign * delta[9:])
            fits[sign] = (calibrate_gyro(sim.recording, sim.gyro, moved, **kw).calibration,
                          acc.calibration.rotation_to(moved))
    share = with_acc.uncertainty.covariance - bare.uncertainty.covariance
    (cp, qp), (cm, qm) = fits[1.0], fits[-1.0]
    mg, bg = bare.calibration.matrix, bare.calibration.offset
    change = 0.5 * np.concatenate([(cp.matrix - cm.matrix).ravel(), cp.offset - cm.offset])
    turn = 0.5 * np.concatenate([((qp - qm) @ mg).ravel(), (qp - qm) @ bg])
    err = change - turn  # the error's change against the truth in the moved frame
    np.testing.assert_allclose(share, np.outer(err, err), atol=0.05 * float(err @ err))
    gain = np.array([0, 4, 8])  # a move of the gyroscope's gains of some size
    assert np.max(np.abs(err[gain]) / np.sqrt(np.diag(bare.uncertainty.covariance))[gain]) > 0.1
