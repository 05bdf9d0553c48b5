r"""Covariance of fitted parameters and its propagation to derived quantities.

From whitened residuals :math:`z` and their Jacobian :math:`J` at the optimum, the
Gauss-Newton information is :math:`J^\top J`; the covariance is its inverse scaled by the
residual variance :math:`s^2 = \sum_i \min(z_i^2, 9) / (m - p)` (each residual's share
capped at 3 sigma, so that an outlier the robust loss set aside does not inflate it).
"""

from __future__ import annotations

import numpy as np

__all__ = ["covariance", "propagate"]


def covariance(jw: np.ndarray, z: np.ndarray, n_params: int, *,
               cap: float | None = 3.0) -> np.ndarray:
    """Covariance of the parameters from the whitened Jacobian `jw` ((m, p)) and residuals
    `z` ((m,)), scaled by the residual variance (1 when there are no degrees of freedom).

    `cap` (whitened residuals) limits each residual's share of that variance; None for
    residuals whose outliers were taken out before (the magnetometer's interference)."""
    dof = max(len(z) - n_params, 1)
    z2 = z * z if cap is None else np.minimum(z * z, cap * cap)
    s2 = float(np.sum(z2) / dof) if len(z) > n_params else 1.0
    return np.linalg.pinv(jw.T @ jw) * max(s2, 1e-300)


def propagate(cov: np.ndarray, jac: np.ndarray) -> np.ndarray:
    """Covariance of derived quantities, ``jac @ cov @ jac.T`` (`jac` (q, p); for one
    quantity (p,), its variance)."""
    return jac @ cov @ jac.T
