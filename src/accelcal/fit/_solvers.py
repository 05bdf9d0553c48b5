r"""The solvers: Levenberg-Marquardt on the geometric residual (robust loss), Newton's
method on the seed's cost, and the loop that estimates the extra scatter between them.

Weights are :math:`w_i = 1/(\sigma_i^2 + \tau^2)` with :math:`\sigma_i^2` the variance of
period i's mean along gravity and :math:`\tau^2` an extra scatter (model error, drift)
estimated from the residuals, robustly, so that white-noise data keep the optimal weights
n_i / s_i^2 and real data are not dominated by their longest period.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..estimate import (
    HUBER_SCALE,
    DiagonalNoise,
    LsqFit,
    extra_scatter,
    least_squares,
    settle_scatter,
)
from ._problem import _Problem, newton_parts


class Solution(NamedTuple):
    """Where a solver ended: the parameters, its effort, and the weights at the end
    (`tau2` the extra scatter they include, output units squared)."""

    theta: np.ndarray
    iterations: int
    converged: bool
    tau2: float
    w: np.ndarray


def solve(prob: _Problem, theta: np.ndarray, solver: str, loss: str) -> Solution:
    """Iterate fit and weights: extra scatter tau^2 from the residuals, then refit (at
    most 4 fits, until tau^2 moves by under 5 % of itself or of the median variance)."""
    floor = 1e-30 * prob.g**2

    def step(state, tau2):
        theta, var = state
        w = DiagonalNoise(var).weights(tau2, floor)
        theta, it, converged = refit(prob, theta, w, solver, loss)
        r, _, u = prob.residual(theta)
        var = _radial_var(prob, u, theta)
        return (theta, var), LsqFit(theta, it, converged), extra_scatter(
            r, DiagonalNoise(var), prob.n_params)

    def settled(tau2, new, state):
        return abs(new - tau2) <= 0.05 * max(tau2, np.median(state[1]))

    _, _, u = prob.residual(theta)
    done = settle_scatter(step, (theta, _radial_var(prob, u, theta)), 0.0, settled)
    theta, var = done.state
    w = DiagonalNoise(var).weights(done.tau2, floor)
    return Solution(theta, done.nfev, done.converged, done.tau2, w)


def solve_with_knee(prob: _Problem, theta: np.ndarray, knee: float) -> Solution:
    """Every period weighs the same; Huber's loss with its knee at `knee` (output units)."""
    sw = np.full(prob.y.shape[0], HUBER_SCALE / knee)  # residual knee / knee = loss's knee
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
    return tuple(least_squares(lambda t: prob.residual(t)[:2], theta, loss=loss, sw=sw,
                               tol=1e-12))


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
    """The extra scatter of independent residuals `r` with variances `var`
    (`accelcal.estimate.extra_scatter`'s median rule)."""
    return extra_scatter(r, DiagonalNoise(var), n_params)
