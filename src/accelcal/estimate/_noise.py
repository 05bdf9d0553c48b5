r"""The residuals' noise: its whitening, and the extra scatter it lacks.

A sensor states the covariance :math:`S` of its residuals from its own noise: diagonal
(`DiagonalNoise`, one variance per residual: the accelerometer's still periods are
independent) or block tridiagonal (`BandedNoise`: the gyroscope's consecutive moves share
the still period between them). What the noise does not explain (model error, drift) is an
extra scatter :math:`\tau^2` added to every residual, :math:`S + \tau^2 I`.

**The extra-scatter rule** (`extra_scatter`): :math:`\tau^2` is the smallest variance that
makes the whitened residuals :math:`z = L^{-1} r` (:math:`S + \tau^2 I = L L^\top`) as
large as unit white noise, and zero when the sensor's noise already explains them. How
"as large" is measured depends on what the residuals are:

- independent residuals (`DiagonalNoise`): the median of :math:`z_i^2` equals the median of
  :math:`\chi^2_1`, corrected for the p fitted parameters by :math:`(k - p)/k`. The median
  is robust: a few still periods with motion in them do not inflate :math:`\tau`, and
  white-noise data keep the optimal weights :math:`n_i / s_i^2`;
- correlated residuals (`BandedNoise`): :math:`z^\top z` equals its degrees of freedom,
  and :math:`\tau^2 = 0` while :math:`z^\top z` lies within two of its standard deviations,
  :math:`\sqrt{2\,\mathrm{dof}}`, of its mean (half of all sessions exceed the mean by
  chance alone; a scatter added then costs efficiency against the Cramér-Rao bound).

Both are kept because each sensor's efficiency against its bound was measured with its
own (tests/test_bounds.py, tests/test_gyro_bound.py).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["CHI2_1_MEDIAN", "BandedNoise", "DiagonalNoise", "Whitener", "extra_scatter"]

CHI2_1_MEDIAN = 0.454936423119572  # median of chi^2 with 1 degree of freedom


@dataclass(frozen=True, eq=False)
class DiagonalNoise:
    """Independent residuals, each with its variance from the sensor's noise.

    Attributes
    ----------
    var : (k,) array
        Variance of every residual (0 where the sensor states none, as for a noiseless
        point), in the residuals' units squared.
    """

    var: np.ndarray

    def weights(self, tau2: float, floor: float) -> np.ndarray:
        """Weights 1 / (var + tau2), each variance at least `floor`."""
        return 1.0 / np.maximum(self.var + tau2, floor)


class Whitener:
    r"""Whitening by a block-tridiagonal covariance :math:`S` plus :math:`\tau^2 I`:
    ``white(x)`` is :math:`L^{-1} x` with :math:`S + \tau^2 I = L L^\top` (a banded
    Cholesky factor), so that least squares on the whitened residuals is generalised least
    squares.

    Parameters
    ----------
    diag, lower : (m, b, b) arrays
        The diagonal blocks of S, and the block each row of blocks shares with the one
        before it (``lower[i] = S[i, i - 1]``; ``lower[0]`` is not read).
    tau2 : float
        Extra scatter per component.
    """

    def __init__(self, diag: np.ndarray, lower: np.ndarray, tau2: float = 0.0) -> None:
        from scipy.linalg import cholesky_banded

        m, b = len(diag), (diag.shape[1] if diag.ndim == 3 else 1)
        self._width = 2 * b - 1
        band = np.zeros((2 * b, b * m))  # S in banded form: band[k, j] = S[j + k, j]
        for i in range(m):
            for r in range(b):
                for q in range(r + 1):
                    band[r - q, b * i + q] = diag[i, r, q]
                for q in range(b):
                    if i:
                        band[b + r - q, b * (i - 1) + q] = lower[i, r, q]
        band[0] += tau2
        self._factor = cholesky_banded(band, lower=True)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        from scipy.linalg import solve_banded

        return solve_banded((self._width, 0), self._factor, x)

    def quadratic(self, r: np.ndarray) -> float:
        r""":math:`r^\top (S + \tau^2 I)^{-1} r`."""
        z = self(r)
        return float(z @ z)


@dataclass(frozen=True, eq=False)
class BandedNoise:
    """Residuals in blocks of b, correlated with the block before and after: a
    block-tridiagonal covariance (`Whitener`'s `diag` and `lower`)."""

    diag: np.ndarray
    lower: np.ndarray

    def whitener(self, tau2: float = 0.0) -> Whitener:
        """The whitening of S + tau2 I."""
        return Whitener(self.diag, self.lower, tau2)


def extra_scatter(r: np.ndarray, noise: DiagonalNoise | BandedNoise, n_params: int) -> float:
    """The extra scatter tau^2 the residuals `r` show beyond `noise` (the module's rule).

    Parameters
    ----------
    r : (k,) array
        Residuals of a fit of `n_params` parameters.
    noise : DiagonalNoise or BandedNoise
        Their covariance from the sensor's noise.
    n_params : int

    Returns
    -------
    float
        tau^2, in the residuals' units squared (0 when the noise explains them).
    """
    if isinstance(noise, DiagonalNoise):
        return _median_rule(r, noise.var, n_params)
    return _chi2_rule(r, noise, r.shape[0] - n_params)


def _median_rule(r: np.ndarray, var: np.ndarray, n_params: int) -> float:
    """tau^2 such that the median of r^2 / (var + tau^2) is the chi^2(1) median."""
    k = r.shape[0]
    if k <= n_params:
        return 0.0
    # residuals of a fit of p parameters have variance (1 - p/k) of the errors' on average
    med = CHI2_1_MEDIAN * (k - n_params) / k
    r2 = r * r
    if not np.any(var > 0):  # points without their noise: the scatter is all there is
        return float(np.median(r2) / med)
    if _median_ratio(r2, var) <= med:
        return 0.0
    hi = float(np.max(r2)) / med + 1e-30  # there every ratio is <= med
    lo = 0.0 if np.isfinite(_median_ratio(r2, var)) else hi * 1e-15  # most periods noiseless
    from scipy import optimize

    return float(optimize.brentq(lambda t2: _median_ratio(r2, var + t2) - med, lo, hi,
                                 xtol=1e-30, rtol=1e-10))


def _median_ratio(r2: np.ndarray, d: np.ndarray) -> float:
    """Median of r2 / d, with 0 / 0 read as 0 (a noiseless period the fit meets exactly)
    and x / 0 as infinity."""
    out = np.where(r2 > 0, np.inf, 0.0)
    np.divide(r2, d, out=out, where=d > 0)
    return float(np.median(out))


def _chi2_rule(r: np.ndarray, noise: BandedNoise, dof: int) -> float:
    """tau^2 with r^T (S + tau^2 I)^-1 r = dof, or 0 when that chi^2 lies within two of
    its standard deviations of its mean."""
    if dof <= 0 or noise.whitener().quadratic(r) <= dof + 2.0 * math.sqrt(2.0 * dof):
        return 0.0
    from scipy.optimize import brentq

    hi = float(np.sum(r * r)) / dof + 1e-30
    return float(brentq(lambda t2: noise.whitener(t2).quadratic(r) - dof, 0.0, hi,
                        xtol=1e-30, rtol=1e-6))
