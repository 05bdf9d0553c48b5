r"""Cramér-Rao bounds: of a still-period calibration (DESIGN section 4), of a gyroscope
fitted on the moves between still periods (DESIGN section 10, `gyro_cramer_rao_bound`), and
of that gyroscope on top of an accelerometer calibrated from the same session
(`imu_cramer_rao_bound`: sequentially, as accelcal fits them, or jointly).

The mean of still period i is :math:`m_i = U^{-1}(g u_i - b) + e_i` with
:math:`e_i \sim N(0, s^2/n_i\, I)` (raw units), U upper-triangular; the unknowns are the 9
calibration parameters and the two angles of every direction :math:`u_i`. Eliminating the
angles (Schur complement of the Fisher information) leaves, per period,

.. math::

    F_i = \frac{n_i}{s^2} J_{\theta,i}^\top \left(I - P_i\right) J_{\theta,i},

where :math:`P_i` projects onto the image of the tangent directions,
:math:`J_{a,i} = g\, U^{-1} T_i`. The bound is :math:`(\sum_i F_i)^{-1}`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._errors import InputError
from .gyro.model import GyroCalibration
from .model import Calibration

__all__ = ["GYRO_GROUPS", "TRIANGULAR_NAMES", "ImuBound", "cramer_rao_bound",
           "gyro_cramer_rao_bound", "gyro_errors", "gyro_sigmas", "imu_cramer_rao_bound"]

TRIANGULAR_NAMES = ("M_xx", "M_xy", "M_xz", "M_yy", "M_yz", "M_zz", "B_x", "B_y", "B_z")
_IDX = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))


def cramer_rao_bound(
    cal: Calibration, directions: np.ndarray, n: np.ndarray, sigma: float, gravity: float = 1.0
) -> np.ndarray:
    """Lower bound on the covariance of the triangular parameters.

    Parameters
    ----------
    cal : Calibration
        The true calibration in canonical (triangular) form.
    directions : (k, 3) array
        True gravity directions of the still periods (sensor frame, unit vectors).
    n : (k,) array
        Samples per period.
    sigma : float
        White noise per sample and axis, raw units.
    gravity : float
        g in output units.

    Returns
    -------
    (9, 9) array
        Covariance bound of (M_xx, M_xy, M_xz, M_yy, M_yz, M_zz, B_x, B_y, B_z).

    Raises
    ------
    InputError
        When the shapes do not match or `sigma` is not positive.
    """
    dirs, counts = np.asarray(directions, float), np.asarray(n, float)
    if dirs.ndim != 2 or dirs.shape[1] != 3 or counts.shape != dirs.shape[:1]:
        raise InputError(f"`directions` must be (k, 3) and `n` (k,), got shapes {dirs.shape} "
                         f"and {counts.shape}")
    if not sigma > 0:
        raise InputError(f"`sigma` must be positive, got {sigma!r}")
    info = np.zeros((9, 9))
    for d, ni in zip(dirs, counts, strict=True):
        jt, ja = _still_jacobians(cal, d / np.linalg.norm(d), gravity)
        proj = ja @ np.linalg.solve(ja.T @ ja, ja.T)
        info += ni / sigma**2 * jt.T @ (np.eye(3) - proj) @ jt
    return np.linalg.inv(info)


def _still_jacobians(cal: Calibration, d: np.ndarray, gravity: float
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Derivatives of a still period's mean raw reading :math:`U^{-1}(g d - b)`: (3, 9) by
    the triangular parameters (`TRIANGULAR_NAMES`) and (3, 2) by the direction's two tangent
    angles (along `_tangent(d)`)."""
    uinv = np.linalg.inv(cal.matrix)
    m = uinv @ (gravity * d - cal.offset)
    jt = np.zeros((3, 9))
    for col, (j, k) in enumerate(_IDX):
        e = np.zeros((3, 3))
        e[j, k] = 1.0
        jt[:, col] = -uinv @ e @ m
    jt[:, 6:] = -uinv
    return jt, gravity * uinv @ _tangent(d)


def _tangent(d: np.ndarray) -> np.ndarray:
    """(3, 2) orthonormal basis of the plane perpendicular to d."""
    a = np.array([1.0, 0.0, 0.0]) if abs(d[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    t1 = np.cross(d, a)
    t1 /= np.linalg.norm(t1)
    return np.column_stack([t1, np.cross(d, t1)])


# ---------------------------------------------------------------------------------------
# The gyroscope
# ---------------------------------------------------------------------------------------
GYRO_GROUPS = ("gain", "axis", "bias")
_DIAG, _OFF = [0, 4, 8], [1, 2, 3, 5, 6, 7]


def gyro_cramer_rao_bound(
    gyro: GyroCalibration,
    raw: np.ndarray,
    time: np.ndarray,
    still: np.ndarray,
    directions: np.ndarray,
    direction_var: np.ndarray,
    noise: float | np.ndarray,
) -> np.ndarray:
    r"""Lower bound on the covariance of a gyroscope fitted on moves between still periods.

    The data are the gyroscope's samples, with white noise `noise` per sample and axis,
    and the gravity directions of the still periods, measured by the accelerometer with
    variance `direction_var` per tangent component; the parameters are the 9 terms of
    :math:`M_g` and the raw zero-rate reading :math:`c` (``w = M_g (raw - c)``). Each move's
    residual (`accelcal.gyro.moves`: the gravity direction carried from one period onto
    the next, less the one seen there) has, to first order, the covariance
    `accelcal.gyro.moves.Moves.covariance` (the gyro noise integrated over the move, the
    directions at both ends, the end's shared with the next move), block tridiagonal
    :math:`S`; the still periods' samples measure :math:`c` directly, with information
    :math:`N / \sigma^2` per axis (N still samples). The bound is

    .. math::

        \left(J^\top S^{-1} J + \mathrm{diag}(0_9, N/\sigma^2)\right)^{-1},

    J the residuals' Jacobian at the truth (`Moves.jacobian`).

    Parameters
    ----------
    gyro : GyroCalibration
        The true calibration (any output units; the bound is in rad/s).
    raw : (n, 3) array, raw units
        The gyroscope's samples (noiseless, or as recorded: the bound is evaluated there).
    time : (n,) array, s
    still : (k, 2) int array
        Sample ranges ``[start, stop)`` of the still periods, in time order.
    directions : (k, 3) array
        True gravity direction of each still period, in the calibration's frame.
    direction_var : (k,) array, rad^2
        Variance of one tangent component of each measured direction (for an
        accelerometer of noise s per sample, in units of its gravity, held n samples:
        s^2 / n).
    noise : float or (3,) array, raw units
        The gyroscope's white noise per sample.

    Returns
    -------
    (12, 12) array
        Covariance bound of (M_g row by row, rad/s per raw unit; c, raw units).

    Raises
    ------
    InputError
        When the shapes do not match or the noise is not positive.
    """
    from .gyro.moves import build_moves

    cal = gyro.to_units("rad/s")
    mg = cal.matrix
    c = -np.linalg.solve(mg, cal.offset)
    rng = np.asarray(still, dtype=np.int64)
    u = np.asarray(directions, float)
    var_u = np.asarray(direction_var, float)
    sig = np.broadcast_to(np.asarray(noise, float), (3,))
    if rng.ndim != 2 or rng.shape[1] != 2 or u.shape != (len(rng), 3) \
            or var_u.shape != (len(rng),):
        raise InputError(f"`still` must be (k, 2), `directions` (k, 3) and `direction_var` "
                         f"(k,), got shapes {rng.shape}, {u.shape} and {var_u.shape}")
    if not np.all(sig > 0):
        raise InputError(f"`noise` must be positive, got {noise!r}")
    u = u / np.linalg.norm(u, axis=1, keepdims=True)
    moves = build_moves(np.asarray(raw, float), np.asarray(time, float), rng[:, 0], rng[:, 1],
                        u, var_u)
    _, jac = moves.jacobian(mg, c)
    j = jac.reshape(2 * len(moves), 12)
    diag, lower = moves.covariance(mg, c, sig)
    cov = np.zeros((2 * len(moves),) * 2)
    for i in range(len(moves)):
        cov[2 * i: 2 * i + 2, 2 * i: 2 * i + 2] = diag[i]
        if i:
            cov[2 * i: 2 * i + 2, 2 * i - 2: 2 * i] = lower[i]
            cov[2 * i - 2: 2 * i, 2 * i: 2 * i + 2] = lower[i].T
    info = j.T @ np.linalg.solve(cov, j)
    info[9:, 9:] += np.diag(float(np.sum(rng[:, 1] - rng[:, 0])) / sig**2)
    return np.linalg.inv(info)


def gyro_sigmas(gyro: GyroCalibration, cov: np.ndarray) -> dict[str, np.ndarray]:
    """The 1-sigma of a gyroscope's relative errors from the covariance of (M_g row by row,
    c) (`gyro_cramer_rao_bound`): ``gain`` (3,) relative gains, ``axis`` (6,) axis errors
    (rad; the off-diagonal terms of ``T^-1 M``, T the true matrix, row by row), ``bias``
    (3,) the rate a still gyroscope reads, rad/s."""
    cal = gyro.to_units("rad/s")
    tinv = np.linalg.inv(cal.matrix)
    lin = np.kron(tinv, np.eye(3))  # vec(T^-1 dM), row by row
    cov_e = lin @ cov[:9, :9] @ lin.T
    sd_e = np.sqrt(np.diag(cov_e))
    cov_b = cal.matrix @ cov[9:, 9:] @ cal.matrix.T
    return {"gain": sd_e[_DIAG], "axis": sd_e[_OFF], "bias": np.sqrt(np.diag(cov_b))}


def gyro_errors(truth: GyroCalibration, fitted: GyroCalibration) -> dict[str, np.ndarray]:
    """The errors `gyro_sigmas` bounds, of a fitted calibration against the truth (both in
    the same frame): relative gains, axis errors (rad) and the rate read at rest (rad/s)."""
    t, f = truth.to_units("rad/s"), fitted.to_units("rad/s")
    e = (np.linalg.solve(t.matrix, f.matrix) - np.eye(3)).ravel()
    c = -np.linalg.solve(t.matrix, t.offset)
    bias = f.matrix @ c + f.offset  # what the fitted gyroscope reads at rest
    return {"gain": e[_DIAG], "axis": e[_OFF], "bias": bias}


# ---------------------------------------------------------------------------------------
# The gyroscope on top of a fitted accelerometer
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class ImuBound:
    """The bounds of `imu_cramer_rao_bound`, all in the accelerometer's triangular frame.

    Attributes
    ----------
    gyro : GyroCalibration
        The true gyroscope in that frame (rad/s): what `gyro_sigmas` and `gyro_errors`
        take beside the covariances below.
    accel : (9, 9) array
        The accelerometer's bound from its still periods alone (`cramer_rao_bound`), of
        `TRIANGULAR_NAMES`.
    gyro_given_accel : (12, 12) array
        The gyroscope's bound with the accelerometer known (as `gyro_cramer_rao_bound`,
        with the direction noise through the exact raw-space model).
    sequential : (12, 12) array
        The covariance of the sequential estimate at its best: the accelerometer at its
        bound from its still periods, then the gyroscope at its bound holding that
        accelerometer fixed.
    joint : (12, 12) array
        The gyroscope's bound when both sensors are estimated together (the moves inform
        the accelerometer too).
    joint_accel : (9, 9) array
        The accelerometer's bound in that joint estimate.
    sensitivity : (12, 9) array
        The sequential gyroscope error per error of the accelerometer's parameters,
        ``J - D`` (see `imu_cramer_rao_bound`).
    """

    gyro: GyroCalibration
    accel: np.ndarray
    gyro_given_accel: np.ndarray
    sequential: np.ndarray
    joint: np.ndarray
    joint_accel: np.ndarray
    sensitivity: np.ndarray


def imu_cramer_rao_bound(
    accel: Calibration,
    gyro: GyroCalibration,
    raw: np.ndarray,
    time: np.ndarray,
    still: np.ndarray,
    directions: np.ndarray,
    acc_noise: float,
    gyro_noise: float | np.ndarray,
    gravity: float = 1.0,
) -> ImuBound:
    r"""Bounds on a gyroscope fitted on top of an accelerometer calibrated from the same
    session's still periods.

    The data: the mean raw accelerometer reading of each still period,
    :math:`m_i = U^{-1}(g u_i - b) + e_i`, :math:`e_i \sim N(0, s^2/n_i\, I)`, and the
    gyroscope's samples, white noise :math:`\sigma` per sample and axis. The parameters:
    the 9 triangular accelerometer terms `a` (U upper-triangular, b), the 12 gyroscope
    terms `g` (:math:`M_g` row by row and the raw zero-rate reading c, as in
    `gyro_cramer_rao_bound`) and two tangent angles :math:`\phi_i` of every direction
    :math:`u_i`. Each move (`accelcal.gyro.moves`) gives the residual
    :math:`h_i = B_i R_i(g)^\top u_i`, zero up to the gyroscope's noise
    (covariance :math:`C_i`, `Moves.covariance` without direction noise; :math:`B_i` the
    basis normal to :math:`u_{i+1}`), so with :math:`K_i` the Jacobian of :math:`m_i`
    by (a, phi) and :math:`H_i` that of :math:`h_i` by (g, phi) the Fisher information is

    .. math::

        F = \sum_i \frac{n_i}{s^2} K_i^\top K_i + \sum_i H_i^\top C_i^{-1} H_i
            + \mathrm{diag}(0, N/\sigma^2 \text{ on } c, 0),

    N the still samples. Eliminating the angles (Schur complement) and inverting gives the
    **joint** bound on (a, g). With `a` known, the (g, phi) block alone gives the gyroscope's
    bound :math:`F_{gg}^{-1}` (the g block of :math:`F_{(g\phi)(g\phi)}^{-1}`). The
    **sequential** estimate (the accelerometer from its still periods, covariance
    :math:`\Sigma_a` = `cramer_rao_bound`, then the gyroscope holding it fixed) has, to
    first order,

    .. math::

        \mathrm{Cov}(\hat g) = F_{gg}^{-1} + (J - D)\, \Sigma_a\, (J - D)^\top, \qquad
        J = -\big[F_{(g\phi)(g\phi)}^{-1} F_{(g\phi)a}\big]_g,

    exactly so in the linear model (the still means' part that sets the accelerometer is
    orthogonal to the part that sets the directions). `D` is how the truth the gyroscope
    is compared with moves with the accelerometer: the true gyroscope in the frame of an
    accelerometer fit :math:`\hat U` is the truth turned by the least-squares rotation
    from the true accelerometer to the fitted one (`Calibration.rotation_to`,
    `ImuSimulation.gyro_truth_in`), to first order :math:`I + \mathrm{skew}(dU\, U^{-1})`,
    so :math:`D\, da = \mathrm{vec}(\mathrm{skew}(dU\, U^{-1})\, M_g)`. The joint bound on
    the gyroscope against that truth is :math:`[-D, I]\, F_{\mathrm{joint}}^{-1}\,
    [-D, I]^\top`.

    Parameters
    ----------
    accel : Calibration
        The true accelerometer (any gauge; the bounds refer to its triangular frame,
        `Calibration.canonical`).
    gyro : GyroCalibration
        The true gyroscope, in `accel`'s frame.
    raw : (n, 3) array, raw units
        The gyroscope's samples (noiseless, or as recorded).
    time : (n,) array, s
    still : (k, 2) int array
        Still periods ``[start, stop)``, in time order.
    directions : (k, 3) array
        True gravity direction of each still period, in `accel`'s frame.
    acc_noise : float
        The accelerometer's white noise per sample and axis, raw units.
    gyro_noise : float or (3,) array
        The gyroscope's white noise per sample, raw units.
    gravity : float
        g in the accelerometer's output units.

    Returns
    -------
    ImuBound

    Raises
    ------
    InputError
        When the shapes do not match or a noise is not positive.
    """
    from .gyro.moves import build_moves

    rng = np.asarray(still, dtype=np.int64)
    u = np.asarray(directions, float)
    sig = np.broadcast_to(np.asarray(gyro_noise, float), (3,))
    if rng.ndim != 2 or rng.shape[1] != 2 or u.shape != (len(rng), 3):
        raise InputError(f"`still` must be (k, 2) and `directions` (k, 3), got shapes "
                         f"{rng.shape} and {u.shape}")
    if not (np.all(sig > 0) and acc_noise > 0):
        raise InputError(f"the noises must be positive, got {acc_noise!r} and {gyro_noise!r}")
    can = accel.canonical()
    q0 = accel.matrix @ np.linalg.inv(can.matrix)  # accel = q0 @ canonical
    u = (u / np.linalg.norm(u, axis=1, keepdims=True)) @ q0  # q0^T u, row by row
    t = gyro.to_units("rad/s")
    truth = GyroCalibration(q0.T @ t.matrix, q0.T @ t.offset, "rad/s", t.raw_units)
    mg = truth.matrix
    c = -np.linalg.solve(mg, truth.offset)
    k = len(rng)
    n = (rng[:, 1] - rng[:, 0]).astype(float)
    moves = build_moves(np.asarray(raw, float), np.asarray(time, float), rng[:, 0],
                        rng[:, 1], u, np.zeros(k))
    _, jac = moves.jacobian(mg, c)
    cov_g, _ = moves.covariance(mg, c, sig)  # the gyroscope's noise alone
    rot, _ = moves.rotations(mg, c)
    before = np.searchsorted(rng[:-1, 1] - 1, moves.ranges[:, 0])  # period each move leaves
    tan = np.array([_tangent(d) for d in u])
    na, ng = 9, 12
    p = na + ng + 2 * k
    info = np.zeros((p, p))
    for i in range(k):  # the still means: accelerometer and directions
        jt, ja = _still_jacobians(can, u[i], gravity)
        row = np.zeros((3, p))
        row[:, :na] = jt
        row[:, na + ng + 2 * i: na + ng + 2 * i + 2] = ja
        info += n[i] / acc_noise**2 * row.T @ row
    for i, j in enumerate(before):  # the moves: gyroscope and directions
        row = np.zeros((2, p))
        row[:, na: na + ng] = jac[i]
        row[:, na + ng + 2 * j: na + ng + 2 * j + 2] = moves.basis[i] @ rot[i].T @ tan[j]
        row[:, na + ng + 2 * j + 2: na + ng + 2 * j + 4] = -moves.basis[i] @ tan[j + 1]
        info += row.T @ np.linalg.solve(cov_g[i], row)
    info[na + 9: na + 12, na + 9: na + 12] += np.diag(float(np.sum(n)) / sig**2)
    a, ph = slice(0, na), slice(na + ng, p)
    ab = slice(0, na + ng)
    schur = info[ab, ab] - info[ab, ph] @ np.linalg.solve(info[ph, ph], info[ph, ab])
    joint = np.linalg.inv(schur)
    rest = slice(na, p)  # (g, phi): the gyroscope's step, the accelerometer held
    inv_rest = np.linalg.inv(info[rest, rest])
    given = inv_rest[:ng, :ng]
    j_seq = -(inv_rest @ info[rest, a])[:ng]
    d = np.zeros((ng, na))
    uinv = np.linalg.inv(can.matrix)
    for col, (r, s) in enumerate(_IDX):
        e = np.zeros((3, 3))
        e[r, s] = 1.0
        e = e @ uinv
        d[:9, col] = (0.5 * (e - e.T) @ mg).ravel()
    acc = cramer_rao_bound(can, u, n, acc_noise, gravity)
    sens = j_seq - d
    lin = np.hstack([-d, np.eye(ng)])
    return ImuBound(gyro=truth, accel=acc, gyro_given_accel=given,
                    sequential=given + sens @ acc @ sens.T, joint=lin @ joint @ lin.T,
                    joint_accel=joint[a, a], sensitivity=sens)
