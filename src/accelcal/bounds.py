r"""The Cramér-Rao bound of a still-period calibration (DESIGN section 4).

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
from .model import Calibration

__all__ = ["TRIANGULAR_NAMES", "cramer_rao_bound"]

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
