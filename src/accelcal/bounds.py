r"""Cramér-Rao bounds: of a still-period calibration (DESIGN section 4), and of a gyroscope
fitted on the moves between still periods (DESIGN section 10, `gyro_cramer_rao_bound`).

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

import numpy as np

from ._errors import InputError
from .gyro.model import GyroCalibration
from .model import Calibration

__all__ = ["GYRO_GROUPS", "TRIANGULAR_NAMES", "cramer_rao_bound", "gyro_cramer_rao_bound",
           "gyro_errors", "gyro_sigmas"]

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
    u_mat, b = cal.matrix, cal.offset
    uinv = np.linalg.inv(u_mat)
    info = np.zeros((9, 9))
    for d, ni in zip(dirs, counts, strict=True):
        d = d / np.linalg.norm(d)
        m = uinv @ (gravity * d - b)
        jt = np.zeros((3, 9))
        for col, (j, k) in enumerate(_IDX):
            e = np.zeros((3, 3))
            e[j, k] = 1.0
            jt[:, col] = -uinv @ e @ m
        jt[:, 6:] = -uinv
        t = _tangent(d)
        ja = gravity * uinv @ t
        proj = ja @ np.linalg.solve(ja.T @ ja, ja.T)
        info += ni / sigma**2 * jt.T @ (np.eye(3) - proj) @ jt
    return np.linalg.inv(info)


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
