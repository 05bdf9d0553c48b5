r"""The solvers: Levenberg-Marquardt on the geometric residual (robust loss), Newton's
method on the seed's cost, and the loop that estimates the extra scatter between them.

Weights are :math:`w_i = 1/(\sigma_i^2 + \tau^2)` with :math:`\sigma_i^2` the variance of
period i's mean along gravity and :math:`\tau^2` an extra scatter (model error, drift)
estimated from the residuals, robustly, so that white-noise data keep the optimal weights
n_i / s_i^2 and real data are not dominated by their longest period.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from ._problem import _Problem, newton_parts

_CHI2_1_MEDIAN = 0.454936423119572  # median of chi^2 with 1 degree of freedom
_HUBER_SCALE = 2.0  # robust loss knee, in standard deviations


class Solution(NamedTuple):
    """Where a solver ended: the parameters, its effort, and the weights at the end
    (`tau2` the extra scatter they include, output units squared)."""

    theta: np.ndarray
    iterations: int
    converged: bool
    tau2: float
    w: np.ndarray


def solve(prob: _Problem, theta: np.ndarray, solver: str, loss: str) -> Solution:
    """Iterate fit and weights: extra scatter tau^2 from the residuals, then refit."""
    tau2 = 0.0
    iters = 0
    converged = True
    for _ in range(4):
        r, _, u = prob.residual(theta)
        var = _radial_var(prob, u, theta)
        w = 1.0 / np.maximum(var + tau2, 1e-30 * prob.g**2)
        theta, it, converged = refit(prob, theta, w, solver, loss)
        iters += it
        r, _, u = prob.residual(theta)
        var = _radial_var(prob, u, theta)
        tau2_new = _extra_scatter(r, var, prob.n_params)
        if abs(tau2_new - tau2) <= 0.05 * max(tau2, np.median(var)):
            tau2 = tau2_new
            break
        tau2 = tau2_new
    w = 1.0 / np.maximum(var + tau2, 1e-30 * prob.g**2)
    return Solution(theta, iters, converged, tau2, w)


def solve_with_knee(prob: _Problem, theta: np.ndarray, knee: float) -> Solution:
    """Every period weighs the same; Huber's loss with its knee at `knee` (output units)."""
    sw = np.full(prob.y.shape[0], _HUBER_SCALE / knee)  # residual knee / knee = loss's knee
    theta, iters, converged = _solve_lm(prob, theta, sw, "huber")
    return Solution(theta, iters, converged, 0.0, sw**2)


def refit(prob: _Problem, theta: np.ndarray, w: np.ndarray, solver: str,
          loss: str) -> tuple[np.ndarray, int, bool]:
    """One run of `solver` from `theta` with the weights `w`: (theta, iterations, converged)."""
    if solver == "lm":
        return _solve_lm(prob, theta, np.sqrt(w), loss)
    return _solve_newton(prob, theta, w / (4.0 * prob.g**2))


def _solve_lm(prob: _Problem, theta: np.ndarray, sw: np.ndarray,
              loss: str) -> tuple[np.ndarray, int, bool]:
    last: dict[str, Any] = {}  # the solver asks for the Jacobian where it just evaluated

    def residual(t):
        if "t" not in last or not np.array_equal(last["t"], t):
            last["t"], last["r"] = t.copy(), prob.residual(t)
        return last["r"]

    def fun(t):
        return residual(t)[0] * sw

    def jac(t):
        return residual(t)[1] * sw[:, None]

    from scipy import optimize  # here, not at import: `accelcal --help` stays fast

    res = optimize.least_squares(
        fun, theta, jac=jac, method="trf", loss=loss, f_scale=_HUBER_SCALE,
        x_scale="jac", xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=200,
    )
    return res.x, int(res.nfev), bool(res.status > 0)


def _solve_newton(prob: _Problem, theta: np.ndarray, w: np.ndarray,
                  max_iter: int = 50) -> tuple[np.ndarray, int, bool]:
    """Newton's method on the seed's cost (`newton_parts`), in the gauge-fixed parameters.

    Steps are damped (Levenberg) only when the Hessian is not positive definite, and
    halved until the cost falls.
    """
    c_now = newton_parts(prob, theta, w)[0]
    for it in range(1, max_iter + 1):
        _, grad, hess = newton_parts(prob, theta, w)
        step = _newton_step(hess, grad)
        c_new = newton_parts(prob, theta - step, w)[0]
        halvings = 0
        while c_new > c_now and halvings < 30:
            step *= 0.5
            c_new = newton_parts(prob, theta - step, w)[0]
            halvings += 1
        if c_new > c_now:
            return theta, it, True  # no descent left: at the minimum to rounding
        small = np.max(np.abs(step)) < 1e-13 * max(1.0, np.max(np.abs(theta)))
        theta, c_now = theta - step, c_new
        if small or c_now == 0.0:
            return theta, it, True
    return theta, max_iter, False


def _newton_step(hess: np.ndarray, grad: np.ndarray) -> np.ndarray:
    lam = 0.0
    scale = np.max(np.abs(np.diag(hess))) or 1.0
    for _ in range(40):
        try:
            low = np.linalg.cholesky(hess + lam * scale * np.eye(len(grad)))
            return np.linalg.solve(low.T, np.linalg.solve(low, grad))
        except np.linalg.LinAlgError:
            lam = 1e-10 if lam == 0 else lam * 10
    return grad / scale


def _radial_var(prob: _Problem, u: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """Variance of each calibrated mean along its gravity direction (k,) or per axis (3k,)."""
    a = np.tensordot(theta[: prob.n_a], prob.basis, 1)
    cov = np.einsum("ab,kbc,dc->kad", a, prob.var_y, a)
    if prob.u_ref is not None:
        return np.einsum("kaa->ka", cov).ravel()
    return np.einsum("ka,kab,kb->k", u, cov, u)


def _extra_scatter(r: np.ndarray, var: np.ndarray, n_params: int) -> float:
    """tau^2 such that the median of r^2 / (var + tau^2) is the chi^2(1) median (robust)."""
    k = r.shape[0]
    if k <= n_params:
        return 0.0
    # residuals of a fit of p parameters have variance (1 - p/k) of the errors' on average
    med = _CHI2_1_MEDIAN * (k - n_params) / k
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
