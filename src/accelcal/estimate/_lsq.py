r"""The robust least-squares driver and the loop that settles the extra scatter.

`least_squares` is Levenberg-Marquardt (scipy's trust-region reflective method, which is
Levenberg-Marquardt with bounds it is not given here) on whitened residuals with a robust
loss; the residuals and their Jacobian come from one evaluation, cached, since the solver
asks for the Jacobian where it has just evaluated the residuals. `settle_scatter` iterates
"weights, fit, extra scatter" until the scatter the fit leaves is the one it was weighted
with (iteratively reweighted least squares in the scatter only).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple, TypeVar

import numpy as np

from .._blas import one_thread

__all__ = ["HUBER_SCALE", "LsqFit", "Settled", "least_squares", "settle_scatter"]

HUBER_SCALE = 2.0  # robust loss knee, in standard deviations of the whitened residuals

Evaluate = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]
State = TypeVar("State")


class LsqFit(NamedTuple):
    """Where the solver ended: the parameters, its effort (residual evaluations) and
    whether it met a tolerance (False: it ran out of evaluations)."""

    x: np.ndarray
    nfev: int
    converged: bool


def least_squares(evaluate: Evaluate, x0: np.ndarray, *, loss: str = "huber",
                  sw: np.ndarray | None = None, tol: float | None = None,
                  max_nfev: int = 200, iterative: bool = False) -> LsqFit:
    r"""Minimise :math:`\sum_i \rho\big((s_i r_i(x))^2\big)` from `x0`.

    Parameters
    ----------
    evaluate : callable
        ``evaluate(x) -> (r, J)``: the residuals (m,) and their Jacobian (m, p) at `x`,
        whitened already unless `sw` is given. Called once per point; the solver's request
        for the Jacobian at a point it has just evaluated is served from that call.
    x0 : (p,) array
    loss : {"huber", "cauchy", "soft_l1", "linear"}
        Robust loss, with its knee at `HUBER_SCALE` whitened residuals.
    sw : (m,) array, optional
        Square roots of diagonal weights: the residuals are whitened as ``sw * r``.
    tol : float, optional
        xtol, ftol and gtol of the solver (default scipy's, 1e-8).
    max_nfev : int
    iterative : bool
        Solve each trust-region step by LSMR (to 1e-12) instead of a factorisation: for
        many residuals (the magnetometer's one per sample).

    Returns
    -------
    LsqFit
    """
    last: dict[str, Any] = {}

    def parts(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if "x" not in last or not np.array_equal(last["x"], x):
            last["x"], last["rj"] = x.copy(), evaluate(x)
        return last["rj"]

    if sw is None:
        def fun(x):
            return parts(x)[0]

        def jac(x):
            return parts(x)[1]
    else:  # fresh weighted copies: the solver scales what it is given in place
        def fun(x):
            return parts(x)[0] * sw

        def jac(x):
            return parts(x)[1] * sw[:, None]

    from scipy import optimize  # here, not at import: `accelcal --help` stays fast

    tols = {} if tol is None else {"xtol": tol, "ftol": tol, "gtol": tol}
    if iterative:
        tols.update(tr_solver="lsmr", tr_options={"atol": 1e-12, "btol": 1e-12})
    with one_thread():  # tall, narrow factorisations: threads cost more than they bring
        res = optimize.least_squares(fun, x0, jac=jac, method="trf", loss=loss,
                                     f_scale=HUBER_SCALE, x_scale="jac", max_nfev=max_nfev,
                                     **tols)
    return LsqFit(res.x, int(res.nfev), bool(res.status > 0))


class Settled(NamedTuple):
    """The end of `settle_scatter`: the sensor's state after the last fit, the extra
    scatter it left, the solver's effort over all rounds and whether the last fit
    converged."""

    state: Any
    tau2: float
    nfev: int
    converged: bool


def settle_scatter(step: Callable[[Any, float], tuple[Any, LsqFit, float]], state: Any,
                   tau2: float, settled: Callable[[float, float, Any], bool], *,
                   rounds: int = 4) -> Settled:
    """Fit with the extra scatter `tau2`, estimate it again from the fit, and repeat until
    `settled` (at most `rounds` fits).

    Parameters
    ----------
    step : callable
        ``step(state, tau2) -> (state, fit, new_tau2)``: one weighted fit from `state`
        (the sensor's parameters and whatever it keeps beside them) and the extra scatter
        its residuals show.
    state : object
        The start.
    tau2 : float
        The extra scatter of the first weights.
    settled : callable
        ``settled(tau2, new_tau2, state) -> bool``: whether the scatter has settled (each
        sensor's tolerance, on the variance or on its root).
    rounds : int

    Returns
    -------
    Settled
    """
    nfev, converged = 0, True
    for _ in range(rounds):
        state, fit, new = step(state, tau2)
        nfev += fit.nfev
        converged = fit.converged
        done = settled(tau2, new, state)
        tau2 = new
        if done:
            break
    return Settled(state, tau2, nfev, converged)
