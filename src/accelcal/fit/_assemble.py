"""A solved fit made into its result: the calibration, its uncertainty from the Jacobian at
the optimum, the diagnostics (with the held-out error) and the warnings."""

from __future__ import annotations

import numpy as np

from .._errors import InputError
from .._units import convert, to_mg
from ..estimate import covariance, propagate
from ..model import Calibration, TemperatureTerms
from ..options import FitOptions
from ..still import StillPeriods
from ._checks import Geometry, fit_warnings, insufficient, periods_phrase, unit_free_sigma
from ._problem import T_SCALE, Start, _Problem, subset
from ._results import CalibrationResult, Diagnostics, Status, Uncertainty
from ._solvers import Solution, refit


def result_of(per: StillPeriods, start: Start, sol: Solution, at: Geometry, opts: FitOptions,
              raw_units: str) -> CalibrationResult:
    """The result of the fit `sol` of `per` (`at`: its geometry at the solution)."""
    prob = start.prob
    cal = _calibration(start, sol.theta, opts, raw_units, len(per))
    sw = np.sqrt(sol.w)
    z = at.r * sw
    unc = _map_uncertainty(covariance(at.jac * sw[:, None], z, prob.n_params), start)
    diag = _diagnostics(per, start, sol, at, opts, raw_units, z)
    warn = fit_warnings(prob, at, diag.inliers, unit_free_sigma(unc, prob, sol.theta))
    status = Status.POOR if warn else Status.OK
    msg = "calibration fitted" if not warn else f"calibration fitted with {len(warn)} warning(s)"
    return CalibrationResult(cal, unc, diag, status, msg, tuple(warn), per)


def _calibration(start: Start, theta: np.ndarray, opts: FitOptions, raw_units: str,
                 n: int) -> Calibration:
    """The calibration of the normalised parameters `theta` (refused when singular)."""
    prob = start.prob
    na = prob.n_a
    a = np.tensordot(theta[:na], prob.basis, 1)
    c = theta[na: na + 3]
    matrix, offset = a @ start.m0, a @ start.b0 + c
    temp = None
    if start.t0 is not None:
        gain_tc = theta[na + 6: na + 9] / T_SCALE if prob.gain_drift else np.zeros(3)
        temp = TemperatureTerms(t0=start.t0, offset_tc=theta[na + 3: na + 6] / T_SCALE,
                                gain_tc=gain_tc)
    try:
        return Calibration(matrix, offset, model=opts.model, units=opts.units, gravity=prob.g,
                           raw_units=raw_units, temperature=temp)
    except InputError:  # the fit collapsed (a singular matrix): the data's fault, not the input's
        raise insufficient(
            f"the {opts.model} fit of these {periods_phrase(n)} collapses to a singular matrix: "
            "the poses cannot determine it; hold the sensor still in more, well-spread "
            "orientations", "singular", n) from None


def _diagnostics(per: StillPeriods, start: Start, sol: Solution, at: Geometry,
                 opts: FitOptions, raw_units: str, z: np.ndarray) -> Diagnostics:
    """How the fit went (`z`: the weighted residuals)."""
    prob, r, w = start.prob, at.r, sol.w
    mg = to_mg(opts.units)
    resid = r.reshape(-1, 3) if prob.u_ref is not None else r
    resid_mg = (np.linalg.norm(resid, axis=1) if resid.ndim == 2 else resid) * mg
    pw = w.reshape(-1, 3).mean(axis=1) if prob.u_ref is not None else w
    before = _before(per, raw_units, opts.units, prob.g, prob.u_ref)
    return Diagnostics(
        n_periods=len(per), n_samples=int(np.sum(per.n)), residuals_mg=resid_mg,
        residuals_before_mg=None if before is None else before * mg,
        rms_before_mg=_wrms(before * mg, pw) if before is not None else float("nan"),
        rms_after_mg=_wrms(resid_mg, pw), scatter_mg=float(np.sqrt(sol.tau2)) * mg,
        inliers=np.abs(z.reshape(len(resid_mg), -1)).max(axis=1) < 3.0,
        dop=dict(zip(prob.names, map(float, at.dop), strict=True)), condition=at.condition,
        iterations=sol.iterations, converged=sol.converged, coverage=at.cover,
        solver=opts.solver, loss=opts.loss,
        mean_abs_before_mg=float(np.mean(np.abs(before))) * mg if before is not None
        else float("nan"),
        mean_abs_after_mg=float(np.mean(np.abs(resid_mg))),
        held_out_mg=_held_out(prob, sol.theta, w, opts.solver, opts.loss) * mg,
        hours_still=float(np.sum(per.duration)) / 3600.0,
        identifiability=at.ident,
    )


def _held_out(prob: _Problem, theta: np.ndarray, w: np.ndarray, solver: str, loss: str,
              folds: int = 5) -> float:
    """RMS residual of each period under a fit that did not see it (k-fold, interleaved).

    Each fold keeps the full fit's weights (the extra scatter is not re-estimated), so the
    figure measures the calibration, not the weighting.
    """
    k = prob.y.shape[0]
    if k < 2 * prob.n_params:
        return float("nan")
    w_rows = w.reshape(k, -1)
    fold = np.arange(k) % folds
    out = []
    for f in range(folds):
        tr, te = np.flatnonzero(fold != f), np.flatnonzero(fold == f)
        train, test = subset(prob, tr), subset(prob, te)
        try:
            t_f = refit(train, theta, w_rows[tr].ravel(), solver, loss)[0]
        except (ValueError, np.linalg.LinAlgError):
            return float("nan")
        out.append(test.residual(t_f)[0].reshape(te.size, -1))
    r_all = np.concatenate(out)
    return float(np.sqrt(np.mean(np.sum(r_all**2, axis=1))))


def _wrms(x: np.ndarray, w: np.ndarray) -> float:
    return float(np.sqrt(np.sum(w * x * x) / np.sum(w)))


def _before(per: StillPeriods, raw_units: str, units: str, g: float,
            u_ref: np.ndarray | None = None) -> np.ndarray | None:
    """Residuals of the raw means, as the fit's (the norm error; for `full`, the length of
    the vector error against the labelled direction); None for raw counts."""
    to_out = convert(raw_units, units)
    if to_out is None:
        return None
    f = per.mean * to_out
    if u_ref is not None:
        return np.linalg.norm(f - g * u_ref, axis=1)
    return np.linalg.norm(f, axis=1) - g


def _map_uncertainty(cov: np.ndarray, start: Start) -> Uncertainty:
    """Covariance of (M, B, temperature terms) from that of theta (linear map)."""
    prob, m0, b0 = start.prob, start.m0, start.b0
    na, p = prob.n_a, prob.n_params
    t = np.zeros((12, p))
    for j in range(na):
        e = prob.basis[j]
        t[:9, j] = (e @ m0).ravel()
        t[9:, j] = e @ b0
    t[9:, na: na + 3] = np.eye(3)
    c12 = propagate(cov, t)
    sd = np.sqrt(np.maximum(np.diag(c12), 0.0))
    otc = gtc = None
    if prob.dtemp is not None:
        sdt = np.sqrt(np.maximum(np.diag(cov)[na + 3:], 0.0)) / T_SCALE
        otc, gtc = sdt[:3], (sdt[3:] if prob.gain_drift else None)
    return Uncertainty(matrix=sd[:9].reshape(3, 3), offset=sd[9:], covariance=cov,
                       names=prob.names,
                       offset_tc=otc, gain_tc=gtc, calibration_covariance=c12)
