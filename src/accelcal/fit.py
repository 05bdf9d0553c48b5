r"""Fitting a calibration to still periods.

Every still period i has a mean raw reading :math:`m_i`. At rest the calibrated reading has
the norm of gravity, so the fit solves

.. math::

    \min_{M, B} \sum_i w_i\, \rho\!\left(\big(|M m_i + B| - g\big)^2\right)

(solver ``lm``: Levenberg-Marquardt on the geometric residual, robust loss ρ) or the seed
document's cost :math:`\sum_i w_i (|M m_i + B|^2 - g^2)^2` by Newton's method with the exact
gradient and Hessian (solver ``newton``). Both run in the gauge-fixed parameters of the
model (``sphere`` 4, ``gain`` 6, ``triangular`` 9; ``full`` 12 with labelled poses, where
the residual is the vector :math:`M m_i + B - g u_i`).

The parameters are fitted in *normalised* coordinates: the closed-form ellipsoid start
:math:`(M_0, B_0)` maps the raw means to :math:`y_i = M_0 m_i + B_0`, near the sphere of
radius g, and the solvers fit :math:`f = A y + c` with A near the identity. Each model's
family of matrices is closed under products, so :math:`M = A M_0`, :math:`B = A B_0 + c`
belongs to it again; the covariance maps through the same linear relation.

Weights are :math:`w_i = 1/(\sigma_i^2 + \tau^2)` with :math:`\sigma_i^2 = u_i^\top M S_i M^\top
u_i / n_i` the variance of the period mean along gravity and :math:`\tau^2` an extra scatter
(model error, drift) estimated from the residuals, robustly, so that white-noise data keep
the optimal weights n_i / s_i^2 and real data are not dominated by their longest period.
"""

from __future__ import annotations

import enum
import functools
import warnings
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from ._errors import AccelcalWarning, ConvergenceError, InputError, InsufficientDataError
from ._format import details, raw_name, short
from ._units import POSE_NAMES, POSE_VECTORS, STANDARD_GRAVITY, convert, gravity_for_units, to_mg
from ._units import pose_name as pose_name
from .model import Calibration, TemperatureTerms
from .still import StillPeriods

__all__ = [
    "FIT_MODELS",
    "SOLVERS",
    "CalibrationResult",
    "Coverage",
    "Diagnostics",
    "Status",
    "Uncertainty",
    "fit",
    "fit_ggir",
]

FIT_MODELS: tuple[str, ...] = ("sphere", "gain", "triangular", "full")
SOLVERS: tuple[str, ...] = ("lm", "newton")
LOSSES: tuple[str, ...] = ("huber", "cauchy", "soft_l1", "linear")
_N_BASE = {"sphere": 4, "gain": 6, "triangular": 9, "full": 12}
_DOP_MAX = 30.0  # dilution of precision up to which the geometry alone determines a parameter
_DOP_HARD = 100.0  # beyond it a parameter is unobservable whatever the noise (faces ~1 deg
#                    off the axes in a six-position test)
_MIN_SPREAD = 3.0  # still means closer than this many detector thresholds show one pose
_CHI2_1_MEDIAN = 0.454936423119572  # median of chi^2 with 1 degree of freedom
_MIN_TEMP_RANGE = 3.0  # degC
_HUBER_SCALE = 2.0  # robust loss knee, in standard deviations
_WEAK_SIGMA = 2e-3  # a parameter known worse than 0.2 % (2 mg, 0.1 degree) deserves a warning


class Status(enum.Enum):
    """Verdict of a fit."""

    OK = "ok"
    POOR = "poor"  # a calibration was found, but see the warnings


@dataclass(frozen=True)
class Uncertainty:
    """1-sigma uncertainties of a calibration.

    Attributes
    ----------
    matrix : (3, 3) array
        Standard error of every matrix entry (0 for entries the model fixes).
    offset : (3,) array, output units
    offset_tc, gain_tc : (3,) arrays or None
        Of the temperature terms, when fitted.
    covariance : (p, p) array
        Of the model parameters `names`, in the fit's normalised coordinates.
    names : tuple of str
    """

    matrix: np.ndarray
    offset: np.ndarray
    covariance: np.ndarray
    names: tuple[str, ...]
    offset_tc: np.ndarray | None = None
    gain_tc: np.ndarray | None = None


@dataclass(frozen=True)
class Coverage:
    """How well the still periods cover the sphere of orientations.

    Attributes
    ----------
    reach : (3, 2) array
        Per axis, the largest component of the gravity direction along +axis and -axis
        (1 means a period had that axis straight up / down).
    octants : (8,) int array
        Periods per octant of the sphere.
    distinct : int
        Number of distinct orientations (directions more than 10 degrees apart).
    """

    reach: np.ndarray
    octants: np.ndarray
    distinct: int

    def missing(self, level: float = 0.7) -> list[str]:
        """Axis directions no period points within ~45 degrees of (e.g. ["+x", "-y"])."""
        out = []
        for k, ax in enumerate("xyz"):
            if self.reach[k, 0] < level:
                out.append(f"+{ax}")
            if self.reach[k, 1] < level:
                out.append(f"-{ax}")
        return out


@dataclass(frozen=True)
class Diagnostics:
    """How the fit went.

    Attributes
    ----------
    n_periods, n_samples : int
        Still periods and samples used.
    residuals_mg : (k,) array
        |f| - g of every period after calibration, mg (vector norm of the error for `full`).
    residuals_before_mg : (k,) array or None
        The same before calibration, when the raw units are g or m/s^2 (None for counts).
    rms_before_mg, rms_after_mg : float
        Weighted RMS of the above (before is NaN for counts).
    scatter_mg : float
        Extra per-period scatter tau beyond the sample noise, mg.
    inliers : (k,) bool array
        Periods within 3 sigma after the fit.
    dop : dict of str to float
        Geometric dilution of precision per parameter (1-3 is good, > 30 unobservable).
    condition : float
        Condition number of the normal matrix (normalised coordinates).
    iterations : int
    converged : bool
    coverage : Coverage
    mean_abs_before_mg, mean_abs_after_mg : float
        GGIR's figure: mean of | |f| - g | over the still periods, mg.
    held_out_mg : float
        RMS norm error on still periods left out of the fit (5-fold cross-validation,
        periods interleaved in time), mg: what the calibration does on data it has not seen.
    hours_still : float
        Total length of the still periods used, hours.
    """

    n_periods: int
    n_samples: int
    residuals_mg: np.ndarray
    residuals_before_mg: np.ndarray | None
    rms_before_mg: float
    rms_after_mg: float
    scatter_mg: float
    inliers: np.ndarray
    dop: dict[str, float]
    condition: float
    iterations: int
    converged: bool
    coverage: Coverage
    solver: str
    loss: str
    mean_abs_before_mg: float = float("nan")
    mean_abs_after_mg: float = float("nan")
    held_out_mg: float = float("nan")
    hours_still: float = float("nan")


@dataclass(frozen=True, eq=False)
class CalibrationResult:
    """A calibration with its uncertainty, diagnostics and provenance."""

    calibration: Calibration
    uncertainty: Uncertainty
    diagnostics: Diagnostics
    status: Status
    message: str
    warnings: tuple[str, ...]
    still: StillPeriods
    provenance: dict[str, Any] = field(default_factory=dict)

    def __str__(self) -> str:
        """A short summary: the verdict, the error after, M and B (`details` has the rest)."""
        return short(self)

    def details(self) -> str:
        """Every figure of the fit as aligned lines, 1-sigma beside each parameter (what
        `accelcal calibrate` prints)."""
        return details(self)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary (the calibration file's contents plus the fit's facts)."""
        d = self.diagnostics
        u = self.uncertainty
        out = self.calibration.to_dict()
        out["uncertainty"] = {"matrix": u.matrix.tolist(), "offset": u.offset.tolist()}
        if u.offset_tc is not None:
            out["uncertainty"]["offset_tc"] = u.offset_tc.tolist()
            out["uncertainty"]["gain_tc"] = u.gain_tc.tolist() if u.gain_tc is not None else None
        out["fit"] = {
            "status": self.status.value,
            "message": self.message,
            "warnings": list(self.warnings),
            "solver": d.solver,
            "loss": d.loss,
            "n_periods": d.n_periods,
            "n_samples": d.n_samples,
            "rms_before_mg": _num(d.rms_before_mg),
            "rms_after_mg": _num(d.rms_after_mg),
            "scatter_mg": _num(d.scatter_mg),
            "mean_abs_before_mg": _num(d.mean_abs_before_mg),
            "mean_abs_after_mg": _num(d.mean_abs_after_mg),
            "held_out_mg": _num(d.held_out_mg),
            "hours_still": _num(d.hours_still),
            "iterations": d.iterations,
            "converged": d.converged,
            "condition": _num(d.condition),
            "dop": {k: _num(v) for k, v in d.dop.items()},
            "coverage": {"reach": d.coverage.reach.tolist(),
                         "octants": d.coverage.octants.tolist(),
                         "distinct": d.coverage.distinct},
        }
        out["still"] = {"units": self.still.units, "n": self.still.n.tolist(),
                        "mean": self.still.mean.tolist(),
                        "temperature": [_num(t) for t in self.still.temperature]}
        out["provenance"] = dict(self.provenance)
        return out


def _num(x: float) -> float | None:
    return None if x is None or not np.isfinite(x) else float(x)


# ---------------------------------------------------------------------------------------
# Parametrisation
# ---------------------------------------------------------------------------------------
def _basis(model: str) -> np.ndarray:
    """(nA, 3, 3) basis matrices E_j of the model's A = sum_j theta_j E_j."""
    e = np.zeros((3, 3, 3, 3))
    for a in range(3):
        for b in range(3):
            e[a, b, a, b] = 1.0
    if model == "sphere":
        return np.eye(3)[None]
    if model == "gain":
        return np.stack([e[0, 0], e[1, 1], e[2, 2]])
    if model == "triangular":
        return np.stack([e[0, 0], e[0, 1], e[0, 2], e[1, 1], e[1, 2], e[2, 2]])
    return e.reshape(9, 3, 3)


def _names(model: str, temperature: bool, gain_drift: bool = True) -> tuple[str, ...]:
    a = {"sphere": ["M_s"], "gain": ["M_xx", "M_yy", "M_zz"],
         "triangular": ["M_xx", "M_xy", "M_xz", "M_yy", "M_yz", "M_zz"],
         "full": [f"M_{i}{j}" for i in "xyz" for j in "xyz"]}[model]
    names = [*a, "B_x", "B_y", "B_z"]
    if temperature:
        names += ["Bt_x", "Bt_y", "Bt_z"] + (["kt_x", "kt_y", "kt_z"] if gain_drift else [])
    return tuple(names)


@dataclass(frozen=True)
class _Problem:
    """Clean arrays for the kernels (normalised coordinates)."""

    y: np.ndarray  # (k, 3) normalised means
    var_y: np.ndarray  # (k, 3, 3) covariance of each normalised mean (per sample / n)
    dtemp: np.ndarray | None  # (k,) temperature - t0, in units of _T_SCALE
    u_ref: np.ndarray | None  # (k, 3) reference directions (full)
    b0: np.ndarray  # (3,) offset of the start, output units (temperature terms need it)
    g: float
    basis: np.ndarray
    model: str
    gain_drift: bool = True  # with temperature terms: the gains drift too, not only offsets

    @property
    def n_a(self) -> int:
        return self.basis.shape[0]

    @property
    def n_params(self) -> int:
        return self.n_a + 3 + (0 if self.dtemp is None else 6 if self.gain_drift else 3)

    def theta0(self) -> np.ndarray:
        """The start in normalised coordinates: A = I, c = 0, no temperature drift."""
        t = np.zeros(self.n_params)
        t[: self.n_a] = [float(np.trace(e) > 0) for e in self.basis]  # the diagonal basis
        return t

    def force(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Calibrated means f (k, 3) and df/dtheta (k, 3, p).

        With temperature terms the gain drift scales the matrix part only, as in
        `Calibration.apply`: ``f = s * (A (y - b0)) + A b0 + c + bt dT``, s = 1 + kt dT.
        """
        na = self.n_a
        a = np.tensordot(theta[:na], self.basis, 1)
        if self.dtemp is None:  # f is linear in theta: one Jacobian for every theta
            return self.y @ a.T + theta[na: na + 3], self._linear_jac
        k = self.y.shape[0]
        jac = np.zeros((k, 3, self.n_params))
        jac[:, :, na: na + 3] = np.eye(3)
        ym = self.y - self.b0
        lin = ym @ a.T
        bt = theta[na + 3: na + 6]
        kt = theta[na + 6: na + 9] if self.gain_drift else np.zeros(3)
        dt = self.dtemp[:, None]
        s = 1.0 + kt * dt
        f = s * lin + a @ self.b0 + theta[na: na + 3] + bt * dt
        jac[:, :, :na] = (s[:, :, None] * np.einsum("jab,kb->kaj", self.basis, ym)
                          + np.einsum("jab,b->aj", self.basis, self.b0)[None])
        idx = np.arange(3)
        jac[:, idx, na + 3 + idx] = dt
        if self.gain_drift:
            jac[:, idx, na + 6 + idx] = lin * dt
        return f, jac

    @functools.cached_property
    def _linear_jac(self) -> np.ndarray:
        """df/dtheta without temperature terms ((k, 3, p), read-only)."""
        na = self.n_a
        jac = np.zeros((self.y.shape[0], 3, self.n_params))
        jac[:, :, na: na + 3] = np.eye(3)
        jac[:, :, :na] = np.einsum("jab,kb->kaj", self.basis, self.y)
        jac.setflags(write=False)
        return jac

    def residual(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Residuals r (k,) or (3k,), their Jacobian, and the gravity directions (k, 3)."""
        f, jac = self.force(theta)
        norm = np.linalg.norm(f, axis=1)
        u = f / norm[:, None]
        if self.u_ref is not None:
            return (f - self.g * self.u_ref).ravel(), jac.reshape(-1, jac.shape[2]), u
        return norm - self.g, np.einsum("ka,kap->kp", u, jac), u


_T_SCALE = 10.0  # degC: temperature enters the kernels as (T - t0) / 10 for conditioning


# ---------------------------------------------------------------------------------------
# Closed-form start: algebraic ellipsoid fit
# ---------------------------------------------------------------------------------------
def ellipsoid_start(means: np.ndarray, model: str, g: float) -> tuple[np.ndarray, np.ndarray]:
    """Closed-form (M0, B0) with |M0 m + B0| ~ g, from a linear fit of the quadric.

    The quadric :math:`m^\\top A m + b^\\top m + c = 0` is fitted by linear least squares on
    standardised points (any raw units); its centre and shape give `M0` by Cholesky
    (upper-triangular, positive diagonal), a diagonal, or a multiple of the identity for
    the reduced models.
    """
    shift = means.mean(axis=0)
    scale = float(np.sqrt(np.mean(np.sum((means - shift) ** 2, axis=1))))
    if not scale > 0:
        raise InsufficientDataError("all still periods have the same mean: add other poses")
    p = (means - shift) / scale
    x, y, z = p.T
    one = np.ones_like(x)
    if model == "sphere":
        cols = [x * x + y * y + z * z, x, y, z, one]
    elif model == "gain":
        cols = [x * x, y * y, z * z, x, y, z, one]
    else:
        cols = [x * x, y * y, z * z, 2 * x * y, 2 * x * z, 2 * y * z, x, y, z, one]
    d = np.column_stack(cols)
    _, sv, vt = np.linalg.svd(d, full_matrices=False)
    if d.shape[0] < d.shape[1] or sv[-2] < 1e-9 * sv[0]:
        raise _degenerate(model)  # more than one quadric passes through the points
    v = vt[-1]
    if model == "sphere":
        a = v[0] * np.eye(3)
        b = v[1:4]
    elif model == "gain":
        a = np.diag(v[:3])
        b = v[3:6]
    else:
        a = np.array([[v[0], v[3], v[4]], [v[3], v[1], v[5]], [v[4], v[5], v[2]]])
        b = v[6:9]
    c = v[-1]
    if np.trace(a) < 0:
        a, b, c = -a, -b, -c
    try:
        centre = -0.5 * np.linalg.solve(a, b)
    except np.linalg.LinAlgError:
        raise _degenerate(model) from None
    k = centre @ a @ centre - c
    shape = a / k if k != 0 else a
    try:
        low = np.linalg.cholesky(shape)
    except np.linalg.LinAlgError:
        raise _degenerate(model) from None
    m0 = g * low.T / scale
    if model == "gain":
        m0 = np.diag(np.diag(m0))
    centre_raw = shift + scale * centre
    return m0, -m0 @ centre_raw


def _start(means: np.ndarray, model: str, g: float, raw_units: str):
    """The ellipsoid start of `model`, else of the sphere, else a nominal scale.

    The start only has to be near; whether the data determine the model is judged from
    the dilution of precision at the start and at the solution, not here.
    """
    n_coef = {"sphere": 5, "gain": 7}
    for m in (model, "sphere"):
        if len(means) <= n_coef.get(m, 10):  # a quadric needs more points than coefficients
            continue
        try:
            m0, b0 = ellipsoid_start(means, m, g)
        except InsufficientDataError:
            continue
        if np.all(np.isfinite(m0)) and np.all(np.isfinite(b0)) and _plausible(means, m0, b0):
            return m0, b0
    nominal = {"g": 1.0, "m/s^2": STANDARD_GRAVITY}.get(raw_units)
    if nominal is not None:
        return np.eye(3) * (g / nominal), np.zeros(3)
    centre = means.mean(axis=0)
    radius = float(np.median(np.linalg.norm(means - centre, axis=1))) or 1.0
    m0 = np.eye(3) * (g / radius)
    return m0, -m0 @ centre


def _plausible(means: np.ndarray, m0: np.ndarray, b0: np.ndarray) -> bool:
    """A start is kept when the points span at least a radius of its ellipsoid (~60 deg of
    arc); through a small cap or two clusters, any ellipsoid fits and none means much."""
    try:
        centre = -np.linalg.solve(m0, b0)
    except np.linalg.LinAlgError:
        return False
    radius = float(np.median(np.linalg.norm(means - centre, axis=1)))
    span = float(np.linalg.norm(means.max(axis=0) - means.min(axis=0)))
    return span >= radius


def _degenerate(model: str) -> InsufficientDataError:
    return InsufficientDataError(
        f"the still periods do not determine an ellipsoid for the {model} model: they lie "
        "in too few orientations; add poses with every axis up and down"
    )


# ---------------------------------------------------------------------------------------
# Solvers
# ---------------------------------------------------------------------------------------
def _solve_lm(prob: _Problem, theta: np.ndarray, sw: np.ndarray, loss: str):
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


def newton_parts(prob: _Problem, theta: np.ndarray, w: np.ndarray):
    r"""Cost, exact gradient and exact Hessian of the seed's cost at `theta`.

    .. math::

        C = \sum_i w_i e_i^2, \qquad e_i = |f_i|^2 - g^2 .

    f is linear in theta (:math:`f_i = G_i \theta`), so :math:`\nabla e_i = 2 G_i^\top f_i`
    and :math:`\nabla^2 e_i = 2 G_i^\top G_i`; hence
    :math:`\nabla C = \sum 2 w_i e_i \nabla e_i` and
    :math:`\nabla^2 C = \sum 2 w_i (\nabla e_i \nabla e_i^\top + e_i \nabla^2 e_i)`.
    """
    f, gmat = prob.force(theta)
    e = np.sum(f * f, axis=1) - prob.g**2
    grad_e = 2.0 * np.einsum("kap,ka->kp", gmat, f)
    cost = float(np.sum(w * e * e))
    grad = 2.0 * (w * e) @ grad_e
    hess = 2.0 * (np.einsum("k,kp,kq->pq", w, grad_e, grad_e)
                  + 2.0 * np.einsum("k,kap,kaq->pq", w * e, gmat, gmat))
    return cost, grad, hess


def _solve_newton(prob: _Problem, theta: np.ndarray, w: np.ndarray, max_iter: int = 50):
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


# ---------------------------------------------------------------------------------------
# Weights, uncertainty and identifiability
# ---------------------------------------------------------------------------------------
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


def _dop(jac_geom: np.ndarray, prob: _Problem, theta: np.ndarray) -> tuple[np.ndarray, float]:
    """Per-parameter geometric dilution of precision and the condition number, free of units.

    The Jacobian is taken of the residual in units of g with respect to dimensionless
    parameters (matrix terms and gain drifts as they are, offsets and offset drifts in units
    of g; the offset drift at the sensor's zero-g point, `_drift_map`), so the verdict is the
    same whatever the output units and the raw units.
    """
    k = jac_geom.shape[0]
    j = jac_geom @ _drift_map(prob, theta)
    scale = np.ones(j.shape[1])
    scale[: prob.n_a] = 1.0 / prob.g  # d(r/g)/dA = (dr/dA) / g
    if prob.dtemp is not None and prob.gain_drift:
        scale[prob.n_a + 6: prob.n_a + 9] = 1.0 / prob.g
    j = j * scale
    normal = j.T @ j / k
    ev = np.linalg.eigvalsh(normal)
    cond = float(ev[-1] / ev[0]) if ev[0] > 0 else np.inf
    if not ev[0] > 1e-12 * ev[-1]:
        return np.full(normal.shape[0], np.inf), cond
    return np.sqrt(np.diag(np.linalg.inv(normal))), cond


def _drift_map(prob: _Problem, theta: np.ndarray) -> np.ndarray:
    r"""d(parameters)/d(judged parameters): the identity, except with gain drift.

    The gain drift scales the matrix part of the reading, :math:`A (y - b_0)`, and for raw
    counts with a large zero-g offset that part holds the offset too, so gain and offset
    drift move nearly alike and their dilution would follow the raw offset. Identifiability
    is judged in :math:`b_t' = b_t - k_t \odot A b_0`, the offset drift at the zero-g point
    (then the gain drift's column is :math:`(A y)\, dT`): the same model, parametrised free
    of the raw units.
    """
    p = prob.n_params
    t = np.eye(p)
    if prob.dtemp is None or not prob.gain_drift:
        return t
    na = prob.n_a
    a_b0 = np.tensordot(theta[:na], prob.basis, 1) @ prob.b0
    kt = theta[na + 6: na + 9]
    idx = np.arange(3)
    t[na + 3 + idx, na + 6 + idx] = a_b0  # b_t = b_t' + k_t * (A b0)
    t[na + 3: na + 6, :na] = kt[:, None] * np.einsum("jab,b->aj", prob.basis, prob.b0)
    return t


def coverage_of(u: np.ndarray) -> Coverage:
    """Orientation coverage of unit gravity directions u ((k, 3))."""
    reach = np.column_stack([u.max(axis=0), -u.min(axis=0)]) if len(u) else np.zeros((3, 2))
    oct_idx = (u[:, 0] > 0) * 4 + (u[:, 1] > 0) * 2 + (u[:, 2] > 0)
    octants = np.bincount(oct_idx.astype(int), minlength=8)
    return Coverage(reach=reach, octants=octants, distinct=_distinct(u))


def _distinct(u: np.ndarray, block: int = 256) -> int:
    """Directions, in order, more than 10 degrees from every direction kept before them
    (greedy). Each block of directions is first tested against those kept already, all at
    once; only the ones left are tested one by one."""
    cos10 = np.cos(np.deg2rad(10.0))
    kept = np.empty_like(u)
    m = 0
    for a in range(0, len(u), block):
        part = u[a:a + block]
        new = ~np.any(part @ kept[:m].T >= cos10, axis=1) if m else np.ones(len(part), bool)
        for v in part[new]:
            if m == 0 or not np.any(kept[:m] @ v >= cos10):
                kept[m] = v
                m += 1
    return m


def _refusal(model: str, names, dop, cov: Coverage, n: int, p: int,
             labelled: bool = False) -> InsufficientDataError:
    """The reason a model cannot be fitted, with the poses that would help. Another model
    that fits these periods is added by the caller, after checking that it does."""
    bad = [nm for nm, d in zip(names, dop, strict=True) if not d <= _DOP_MAX]
    missing = cov.missing()
    fix = {
        "sphere": "add still poses in other orientations",
        "gain": "add poses with every axis up and down",
        "triangular": "add poses between the axes (at least 9 well-spread orientations)",
        "full": "add labelled poses with every axis up and down",
    }[model]
    axis = _single_axis(cov)
    if n < p:
        reason = "too_few_periods"
        why = f"{_periods(n)} cannot determine the {p} parameters of the {model} model"
    elif axis is not None:
        reason = "one_axis"
        k = "XYZ".index(axis)
        others = [a for a in "XYZ" if a != axis]
        side = float(max(cov.reach[j].max() for j in range(3) if j != k))
        ang = np.rad2deg(np.arcsin(min(1.0, side)))
        why = f"all still periods lie within {ang:.0f} degrees of +{axis}/-{axis}"
        fix = f"add poses with {others[0]} and {others[1]} up and down"
        missing = []
    elif cov.distinct <= 6 and model in ("triangular", "full"):
        reason = "few_directions"
        why = (f"the still periods point in only {cov.distinct} distinct "
               f"direction{'s' if cov.distinct != 1 else ''} (as in a six-position test): the "
               "cross-axis terms are not observable")
        if model == "triangular" and not missing and not labelled:  # faces, as labels need
            fix += ", or label each pose (a pose column) for --model full"
    else:
        reason = "undetermined"
        why = f"the still periods leave {', '.join(bad) or 'some parameters'} undetermined"
    if missing:
        why += f" (no pose has {'/'.join(missing)} up)"
    return _insufficient(f"{why}: {fix}", reason, n)


def _insufficient(text: str, reason: str, n: int) -> InsufficientDataError:
    """An InsufficientDataError with its machine-readable `reason` and the number of still
    `periods` it judged."""
    exc = InsufficientDataError(text)
    exc.reason, exc.periods = reason, n
    return exc


def _periods(n: int) -> str:
    return f"{n} still period{'' if n == 1 else 's'}"


def _single_axis(cov: Coverage) -> str | None:
    """The axis all periods lie near (the other two components below 0.5), if any."""
    for k, axis in enumerate("XYZ"):
        others = [j for j in range(3) if j != k]
        if all(cov.reach[j].max() < 0.5 for j in others):
            return axis
    return None


# ---------------------------------------------------------------------------------------
# Front door
# ---------------------------------------------------------------------------------------
def fit(
    periods: StillPeriods,
    *,
    model: str = "triangular",
    solver: str = "lm",
    units: str = "g",
    gravity: float | None = None,
    loss: str = "huber",
    temperature: bool | None = None,
    raw_units: str | None = None,
) -> CalibrationResult:
    """Fit a calibration to still periods.

    Parameters
    ----------
    periods : StillPeriods
        From `accelcal.find_still` or `accelcal.still.still_from_points`.
    model : {"sphere", "gain", "triangular", "full"}
        Parameters fitted: 4, 6, 9 (upper-triangular M, the default) or 12 (needs the
        periods' `pose` labels).
    solver : {"lm", "newton"}
        Levenberg-Marquardt on |f| - g with a robust loss, or Newton's method on the seed
        document's cost sum((|f|^2 - g^2)^2) (models sphere, gain, triangular).
    units : {"g", "m/s^2"}
        Output units.
    gravity : float, optional
        Local gravity in output units (default: standard gravity).
    loss : {"huber", "cauchy", "soft_l1", "linear"}
        Robust loss of the ``lm`` solver, on residuals in standard deviations.
    temperature : bool, optional
        Also fit linear temperature drift of offsets and gains (True), or not (False).
        Default: fit them when at least 3/4 of the periods have a temperature, those span
        at least 3 degC and the terms lower their held-out error by 15 % or more (solver
        ``lm``); the result's message says which was chosen and why, whenever the periods
        carry temperatures.

    Returns
    -------
    CalibrationResult

    Raises
    ------
    InsufficientDataError
        When the periods cannot determine the model (too few or badly spread poses).
    """
    if model not in FIT_MODELS:
        raise InputError(f"`model` must be one of {', '.join(FIT_MODELS)}, got {model!r}")
    if solver not in SOLVERS:
        raise InputError(f"`solver` must be one of {', '.join(SOLVERS)}, got {solver!r}")
    if loss not in LOSSES:
        raise InputError(f"`loss` must be one of {', '.join(LOSSES)}, got {loss!r}")
    g = gravity_for_units(units) if gravity is None else float(gravity)
    if not g > 0:
        raise InputError(f"`gravity` must be positive, got {gravity}")
    if not 0.95 < g / gravity_for_units(units) < 1.05:  # Earth's gravity varies by 0.5 %
        raise InputError(
            f"`gravity` {g:g} is not a local gravity in {units} (standard: "
            f"{gravity_for_units(units):g}); give it in the output units (--units)")
    if solver == "newton" and (model == "full" or temperature):
        raise InputError("solver 'newton' fits the sphere, gain and triangular models without "
                         "temperature terms; use --solver lm")
    raw_units = raw_units or periods.units
    if temperature is None:
        result = _fit_auto_temperature(periods, model, solver, units, g, loss, raw_units)
    else:
        result = _fit_checked(periods, model, solver, units, g, loss, temperature, raw_units)
    for text in result.warnings:
        warnings.warn(text, AccelcalWarning, stacklevel=2)
    return result


_AUTO_TEMP_GAIN = 0.85  # temperature terms must cut the held-out error by 15 % to be chosen
_AUTO_TEMP_SHARE = 0.75  # and the periods with a temperature be this share of all


def _fit_auto_temperature(periods, model, solver, units, g, loss, raw_units):
    """The fit without temperature terms, or with them where the periods can tell (most of
    them with a temperature, over 3 degC or more) and the terms predict left-out periods
    clearly better (cross-validated, so extra parameters alone do not win). Both fits are
    compared on the periods with a temperature; the message says what was decided."""
    plain = _fit_checked(periods, model, solver, units, g, loss, False, raw_units)
    temp = plain.still.temperature
    known = np.isfinite(temp)
    if not known.any():  # no temperature at all: nothing to decide, nothing to say
        return plain

    def without(why: str) -> CalibrationResult:
        return replace(plain, message=f"{plain.message}; no temperature terms ({why})")

    span = float(np.ptp(temp[known]))
    if solver != "lm":
        return without(f"solver {solver!r} fits none")
    if known.mean() < _AUTO_TEMP_SHARE:
        return without(f"only {int(known.sum())} of {len(temp)} still periods have a "
                       "temperature")
    if not span >= _MIN_TEMP_RANGE:
        return without(f"the still periods span {span:.1f} degC, under "
                       f"{_MIN_TEMP_RANGE:.0f} degC")
    try:
        warm = _fit_checked(periods, model, solver, units, g, loss, True, raw_units)
        same = plain if known.all() else _fit_checked(
            plain.still.select(known), model, solver, units, g, loss, False, raw_units)
    except (InsufficientDataError, ConvergenceError):
        return without("these still periods cannot determine them")
    h0, h1 = same.diagnostics.held_out_mg, warm.diagnostics.held_out_mg
    if not (np.isfinite(h0) and np.isfinite(h1)):
        return without("too few still periods for a held-out error")
    why = f"held-out error {h1:.3g} mg with temperature terms, {h0:.3g} mg without"
    if h1 < _AUTO_TEMP_GAIN * h0:
        return replace(warm, message=f"{warm.message}; temperature terms fitted ({why})")
    return without(why)


def _fit_checked(periods, model, solver, units, g, loss, temperature: bool, raw_units):
    """`fit` with checked settings and `temperature` decided (warnings not yet issued)."""
    means = np.asarray(periods.mean, dtype=float)
    keep = np.all(np.isfinite(means), axis=1)
    if model == "full":
        if not np.any(periods.pose >= 0):
            exc = _insufficient(
                "model 'full' needs the reference direction of every still period (still "
                "data alone cannot see a rotation): give a `pose` column (+x/-x/+y/-y/+z/-z "
                "up, as in a tumble test)", "no_pose_labels", len(periods))
            if temperature:  # the alternatives are checked as asked, on what they could use
                keep &= np.isfinite(periods.temperature)
            raise _with_alternative(exc, periods.select(keep), model, solver, units, g, loss,
                                    temperature, raw_units) from None
        keep &= periods.pose >= 0
    if temperature:
        if not np.any(np.isfinite(periods.temperature)):
            raise _insufficient(
                "no still period has a temperature (the input has no temperature column, or "
                "it is empty): drop --temperature, or give a recording with temperatures",
                "no_temperature", len(periods))
        keep &= np.isfinite(periods.temperature)
    per = periods.select(keep)
    p = _N_BASE[model] + (6 if temperature else 0)
    if len(per) < 4:
        raise _insufficient(
            f"{_periods(len(per))} cannot determine the {p} parameters of the {model} "
            "model: hold the sensor still in more orientations", "too_few_periods", len(per))
    _check_spread(per)
    if temperature:
        _check_temperature(per.temperature)
    try:
        return _fit_kernel(per, model, solver, units, g, loss, temperature, raw_units)
    except InsufficientDataError as exc:
        raise _with_alternative(exc, per, model, solver, units, g, loss, temperature,
                                raw_units) from None


def _check_spread(per: StillPeriods) -> None:
    """Refuse periods whose means all lie within a few detector thresholds of each other:
    they show the sensor in one orientation, whatever the units (a gyroscope at rest, given
    as an accelerometer, looks like this too)."""
    spread = float(np.max(np.ptp(per.mean, axis=0)))
    if np.isfinite(per.threshold) and spread < _MIN_SPREAD * per.threshold:
        raise _insufficient(
            f"the {len(per)} still periods read the same within {spread:.3g} "
            f"{raw_name(per.units)} (under {_MIN_SPREAD:g} times the detector's threshold, "
            f"{per.threshold:.3g}): the sensor was not turned between them; hold the "
            "accelerometer still in other orientations (a gyroscope at rest reads the same "
            "in every pose: is this an accelerometer?)", "one_pose", len(per))


# Models to suggest instead of each, richest first: only one that fits the periods is named.
_ALTERNATIVES = {"full": ("triangular", "gain", "sphere"),
                 "triangular": ("full", "gain", "sphere"), "gain": ("sphere",), "sphere": ()}


def _labelled(per: StillPeriods) -> bool:
    return int(np.sum(per.pose >= 0)) >= 6


def _with_alternative(exc: InsufficientDataError, per: StillPeriods, model, solver, units,
                      g, loss, temperature, raw_units) -> InsufficientDataError:
    """`exc` with the other models that these very periods support, checked by fitting them
    (a hint that would be refused in turn is never given): `full` where the periods carry
    pose labels, and the richest of the reduced models that fits."""
    fits: list[str] = []
    for alt in _ALTERNATIVES[model]:
        if alt != "full" and any(m != "full" for m in fits):
            break  # the richest reduced model that fits is named, no other
        sub = per.select(per.pose >= 0) if alt == "full" else per
        if alt == "full" and (not _labelled(sub) or solver == "newton"):
            continue
        if len(sub) < 4:
            continue
        try:
            _fit_kernel(sub, alt, solver, units, g, loss, temperature, raw_units)
        except (InsufficientDataError, ConvergenceError):
            continue
        fits.append(alt)
    if not fits:
        return exc
    text = str(exc)
    if "full" in fits:
        text += "; these periods carry pose labels, so --model full applies"
    reduced = [m for m in fits if m != "full"]
    if reduced:
        text += (f" (or --model {reduced[0]})" if "full" in fits
                 else f", or use --model {reduced[0]} (it fits these periods)")
    out = _insufficient(text, getattr(exc, "reason", "undetermined"), len(per))
    out.alternatives = tuple(fits)
    return out


_GGIR_KNEE_G = 0.01  # GGIR weighs a window 1 / (its distance to the sphere), at most 100/g


def fit_ggir(periods: StillPeriods, *, units: str = "g", gravity: float | None = None,
             temperature: bool = False, raw_units: str | None = None) -> CalibrationResult:
    """GGIR's fit (van Hees et al. 2014, as in GGIR's g.calibrate) of still windows.

    The offset + gain model, with an offset drift per axis linear in temperature when
    `temperature` (GGIR's ``use.temp``; no gain drift). GGIR iterates closest points on the
    sphere with per-axis weighted regressions, each window weighted by 1 / (its distance to
    the sphere) capped at 100 per g; that is Huber's loss with its knee at 10 mg on the
    windows' norm errors, which this fits directly (Levenberg-Marquardt; the windows weigh
    the same otherwise). The result has the same diagnostics as `fit`.
    """
    g = gravity_for_units(units) if gravity is None else float(gravity)
    keep = np.all(np.isfinite(periods.mean), axis=1)
    if temperature:
        keep &= np.isfinite(periods.temperature)
    per = periods.select(keep)
    if len(per) < 4:
        raise InsufficientDataError(
            f"{len(per)} still windows cannot determine the offset + gain model")
    raw_units = raw_units or periods.units
    result = _fit_kernel(per, "gain", "lm", units, g, "huber", temperature, raw_units,
                         gain_drift=False, knee=_GGIR_KNEE_G * g)
    for text in result.warnings:
        warnings.warn(text, AccelcalWarning, stacklevel=2)
    return result


def _check_temperature(temp: np.ndarray) -> None:
    span = float(np.max(temp) - np.min(temp)) if temp.size else 0.0
    if not span >= _MIN_TEMP_RANGE:
        raise InsufficientDataError(
            f"the still periods span {span:.1f} degC of temperature: too narrow to determine "
            f"temperature terms (need {_MIN_TEMP_RANGE:.0f} degC or more); record still poses "
            "over a wider temperature range, or drop --temperature")


def build_problem(per: StillPeriods, model: str, g: float, raw_units: str,
                  temperature: bool = False, gain_drift: bool = True):
    """The normalised problem of `per` for `model`, with its start (M0, B0) and T0 (with
    `temperature`, offsets drift, and gains too unless `gain_drift` is False)."""
    means = per.mean
    m0, b0 = _start(means, "triangular" if model == "full" else model, g, raw_units)
    u_ref = None
    if model == "full":
        u_ref = POSE_VECTORS[per.pose]
        q = _kabsch(means @ m0.T + b0, g * u_ref)
        m0, b0 = q @ m0, q @ b0
        _check_labels(means @ m0.T + b0, u_ref, per.pose)
    y = means @ m0.T + b0
    std = np.where(np.isfinite(per.std), per.std, 0.0)
    var_raw = std**2 / np.maximum(per.n, 1)[:, None]
    var_y = np.einsum("ab,kb,cb->kac", m0, var_raw, m0)
    t0 = float(np.mean(per.temperature)) if temperature else None
    dtemp = (per.temperature - t0) / _T_SCALE if temperature else None
    prob = _Problem(y, var_y, dtemp, u_ref, b0, g, _basis(model), model, gain_drift)
    return prob, m0, b0, t0


def _fit_kernel(per, model, solver, units, g, loss, temperature, raw_units, *,
                gain_drift=True, knee=None):
    """The fit of `per`; with `knee` (output units), every period weighs the same and the
    loss is Huber's with its knee there, instead of weights from the periods' noise and the
    extra scatter (`fit_ggir`)."""
    prob, m0, b0, t0 = build_problem(per, model, g, raw_units, temperature, gain_drift)
    names = _names(model, temperature, gain_drift)
    theta = prob.theta0()

    r, jgeom, u = prob.residual(theta)
    dop, cond = _dop(jgeom, prob, theta)
    cov0 = coverage_of(u)
    if not np.all(dop <= _DOP_HARD):
        raise _refusal(model, names, dop, cov0, len(per), prob.n_params, _labelled(per))

    if knee is None:
        theta, iters, converged, tau2, var, w = _solve(prob, theta, solver, loss)
    else:
        sw = np.full(len(per), _HUBER_SCALE / knee)  # residual knee / knee = the loss's knee
        theta, iters, converged = _solve_lm(prob, theta, sw, "huber")
        tau2, var, w = 0.0, np.zeros(len(per)), sw**2
    r, jgeom, u = prob.residual(theta)
    dop, cond = _dop(jgeom, prob, theta)
    cover = coverage_of(u)
    if not np.all(dop <= _DOP_HARD):
        raise _refusal(model, names, dop, cover, len(per), prob.n_params, _labelled(per))
    if not converged:
        raise ConvergenceError(
            f"the {solver} solver did not converge in {iters} iterations; try --solver lm "
            "or check the still periods (`accelcal still`)")
    res = _result(per, prob, theta, m0, b0, r, jgeom, w, tau2, var, dop, cond, cover,
                  iters, converged, model, solver, loss, units, raw_units, names, t0)
    weak = dop > _DOP_MAX
    if not weak.any():
        return res
    sd = _unit_free_sigma(res.uncertainty, prob, theta)
    if len(per) < 2 * prob.n_params or np.any(sd[weak] > _WEAK_SIGMA):
        raise _refusal(model, names, dop, cover, len(per), prob.n_params, _labelled(per))
    note = ", ".join(f"{nm} (dilution of precision {d:.0f}, 1 sigma {s:.2g})"
                     for nm, d, s, w_ in zip(names, dop, sd, weak, strict=True) if w_)
    return replace(res, message=f"{res.message}; the poses leave {note} weakly constrained, "
                                "and the periods' low scatter determines them all the same")


def _solve(prob, theta, solver, loss):
    """Iterate fit and weights: extra scatter tau^2 from the residuals, then refit."""
    tau2 = 0.0
    iters = 0
    converged = True
    for _ in range(4):
        r, _, u = prob.residual(theta)
        var = _radial_var(prob, u, theta)
        w = 1.0 / np.maximum(var + tau2, 1e-30 * prob.g**2)
        if solver == "lm":
            theta, it, converged = _solve_lm(prob, theta, np.sqrt(w), loss)
        else:
            theta, it, converged = _solve_newton(prob, theta, w / (4.0 * prob.g**2))
        iters += it
        r, _, u = prob.residual(theta)
        var = _radial_var(prob, u, theta)
        tau2_new = _extra_scatter(r, var, prob.n_params)
        if abs(tau2_new - tau2) <= 0.05 * max(tau2, np.median(var)):
            tau2 = tau2_new
            break
        tau2 = tau2_new
    w = 1.0 / np.maximum(var + tau2, 1e-30 * prob.g**2)
    return theta, iters, converged, tau2, var, w


_MAX_LABEL_DEG = 30.0  # a labelled pose this far from its label is a labelling error


def _check_labels(f: np.ndarray, u_ref: np.ndarray, pose: np.ndarray) -> None:
    """Refuse pose labels that no rotation reconciles with the data (a swapped or repeated
    label would otherwise give a mirrored or collapsed calibration)."""
    u = f / np.linalg.norm(f, axis=1, keepdims=True)
    ang = np.rad2deg(np.arccos(np.clip(np.sum(u * u_ref, axis=1), -1.0, 1.0)))
    bad = np.flatnonzero(ang > _MAX_LABEL_DEG)
    if bad.size:
        names = sorted({POSE_NAMES[p] for p in pose[bad]})
        raise InsufficientDataError(
            f"{bad.size} of {len(pose)} labelled periods point more than {_MAX_LABEL_DEG:.0f} "
            f"degrees away from their label ({', '.join(names)}) after the best rotation: "
            "check the pose column (swapped or repeated labels?)")
    used = set(pose.tolist())
    if len({p // 2 for p in used}) < 3:
        raise InsufficientDataError(
            f"the pose labels name only {', '.join(sorted(POSE_NAMES[p] for p in used))}: "
            "model 'full' needs labelled poses along all three axes")


def _kabsch(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotation Q minimising sum |Q a_i - b_i|^2."""
    u, _, vt = np.linalg.svd(b.T @ a)
    d = np.sign(np.linalg.det(u @ vt))
    return u @ np.diag([1.0, 1.0, d]) @ vt


def _result(per, prob, theta, m0, b0, r, jgeom, w, tau2, var, dop, cond, cover, iters,
            converged, model, solver, loss, units, raw_units, names, t0):
    na = prob.n_a
    a = np.tensordot(theta[:na], prob.basis, 1)
    c = theta[na: na + 3]
    matrix, offset = a @ m0, a @ b0 + c
    temp = None
    if t0 is not None:
        gain_tc = theta[na + 6: na + 9] / _T_SCALE if prob.gain_drift else np.zeros(3)
        temp = TemperatureTerms(t0=t0, offset_tc=theta[na + 3: na + 6] / _T_SCALE,
                                gain_tc=gain_tc)
    try:
        cal = Calibration(matrix, offset, model=model, units=units, gravity=prob.g,
                          raw_units=raw_units, temperature=temp)
    except InputError:  # the fit collapsed (a singular matrix): the data's fault, not the input's
        raise _insufficient(
            f"the {model} fit of these {_periods(len(per))} collapses to a singular matrix: "
            "the poses cannot determine it; hold the sensor still in more, well-spread "
            "orientations", "singular", len(per)) from None
    sw = np.sqrt(w)
    jw = jgeom * sw[:, None]
    z = r * sw
    dof = max(len(z) - prob.n_params, 1)
    s2 = float(np.sum(np.minimum(z * z, 9.0)) / dof) if len(z) > prob.n_params else 1.0
    cov = np.linalg.pinv(jw.T @ jw) * max(s2, 1e-300)
    unc = _map_uncertainty(cov, prob, m0, b0)
    mg = to_mg(units)
    resid = r.reshape(-1, 3) if prob.u_ref is not None else r
    resid_mg = (np.linalg.norm(resid, axis=1) if resid.ndim == 2 else resid) * mg
    pw = w.reshape(-1, 3).mean(axis=1) if prob.u_ref is not None else w
    before = _before(per, raw_units, units, prob.g, prob.u_ref)
    inliers = np.abs(z.reshape(len(resid_mg), -1)).max(axis=1) < 3.0
    warn = _warnings(cover, dop, names, inliers, model, _unit_free_sigma(unc, prob, theta))
    diag = Diagnostics(
        n_periods=len(per), n_samples=int(np.sum(per.n)), residuals_mg=resid_mg,
        residuals_before_mg=None if before is None else before * mg,
        rms_before_mg=_wrms(before * mg, pw) if before is not None else float("nan"),
        rms_after_mg=_wrms(resid_mg, pw), scatter_mg=float(np.sqrt(tau2)) * mg,
        inliers=inliers, dop=dict(zip(names, map(float, dop), strict=True)), condition=cond,
        iterations=iters, converged=converged, coverage=cover, solver=solver, loss=loss,
        mean_abs_before_mg=float(np.mean(np.abs(before))) * mg if before is not None
        else float("nan"),
        mean_abs_after_mg=float(np.mean(np.abs(resid_mg))),
        held_out_mg=_held_out(prob, theta, w, solver, loss) * mg,
        hours_still=float(np.sum(per.duration)) / 3600.0,
    )
    status = Status.POOR if warn else Status.OK
    msg = "calibration fitted" if not warn else f"calibration fitted with {len(warn)} warning(s)"
    return CalibrationResult(cal, unc, diag, status, msg, tuple(warn), per)


def _subset(prob: _Problem, idx: np.ndarray) -> _Problem:
    pick = (lambda a: None if a is None else a[idx])  # noqa: E731
    return replace(prob, y=prob.y[idx], var_y=prob.var_y[idx], dtemp=pick(prob.dtemp),
                   u_ref=pick(prob.u_ref))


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
        train, test = _subset(prob, tr), _subset(prob, te)
        try:
            if solver == "lm":
                t_f = _solve_lm(train, theta, np.sqrt(w_rows[tr].ravel()), loss)[0]
            else:
                t_f = _solve_newton(train, theta, w_rows[tr].ravel() / (4.0 * prob.g**2))[0]
        except (ValueError, np.linalg.LinAlgError):
            return float("nan")
        out.append(test.residual(t_f)[0].reshape(te.size, -1))
    r_all = np.concatenate(out)
    return float(np.sqrt(np.mean(np.sum(r_all**2, axis=1))))


def _wrms(x: np.ndarray, w: np.ndarray) -> float:
    return float(np.sqrt(np.sum(w * x * x) / np.sum(w)))


def _before(per, raw_units, units, g, u_ref=None) -> np.ndarray | None:
    """Residuals of the raw means, as the fit's (the norm error; for `full`, the length of
    the vector error against the labelled direction); None for raw counts."""
    to_out = convert(raw_units, units)
    if to_out is None:
        return None
    f = per.mean * to_out
    if u_ref is not None:
        return np.linalg.norm(f - g * u_ref, axis=1)
    return np.linalg.norm(f, axis=1) - g


def _map_uncertainty(cov, prob, m0, b0) -> Uncertainty:
    """Covariance of (M, B, temperature terms) from that of theta (linear map)."""
    na, p = prob.n_a, prob.n_params
    t = np.zeros((12, p))
    for j in range(na):
        e = prob.basis[j]
        t[:9, j] = (e @ m0).ravel()
        t[9:, j] = e @ b0
    t[9:, na: na + 3] = np.eye(3)
    c12 = t @ cov @ t.T
    sd = np.sqrt(np.maximum(np.diag(c12), 0.0))
    otc = gtc = None
    if prob.dtemp is not None:
        sdt = np.sqrt(np.maximum(np.diag(cov)[na + 3:], 0.0)) / _T_SCALE
        otc, gtc = sdt[:3], (sdt[3:] if prob.gain_drift else None)
    return Uncertainty(matrix=sd[:9].reshape(3, 3), offset=sd[9:], covariance=cov,
                       names=_names(prob.model, prob.dtemp is not None, prob.gain_drift),
                       offset_tc=otc, gain_tc=gtc)


def _unit_free_sigma(unc: Uncertainty, prob: _Problem, theta: np.ndarray) -> np.ndarray:
    """1-sigma of the fitted parameters without units: matrix terms and gain drifts as they
    are (normalised coordinates), offsets and offset drifts in units of g, the offset drift
    at the zero-g point (`_drift_map`)."""
    inv = np.linalg.inv(_drift_map(prob, theta))
    sd = np.sqrt(np.maximum(np.diag(inv @ unc.covariance @ inv.T), 0.0))
    for k, nm in enumerate(unc.names):
        if nm.startswith(("B_", "Bt_")):
            sd[k] /= prob.g
    return sd


def _warnings(cover, dop, names, inliers, model, sd) -> list[str]:
    out = []
    missing = cover.missing()
    if missing and model != "sphere":
        out.append(f"no still period has {'/'.join(missing)} within 45 degrees of up: "
                   "the fit extrapolates there")
    weak = [f"{nm} (+-{s:.2g})" for nm, d, s in zip(names, dop, sd, strict=True)
            if d > _DOP_MAX / 3 and s > _WEAK_SIGMA and not nm.startswith(("Bt", "kt"))]
    if weak:
        out.append(f"weakly determined: {', '.join(weak)}: the poses leave these poorly "
                   "constrained (dilution of precision > 10); add poses between the axes")
    if len(inliers) < len(names) + 3:
        out.append(f"only {len(inliers)} still periods for {len(names)} parameters: too little "
                   "redundancy for the residuals to reveal a bad period; add poses")
    n_out = int(np.sum(~inliers))
    if n_out > max(1, 0.1 * len(inliers)):
        out.append(f"{n_out} of {len(inliers)} still periods disagree with the fit by more "
                   "than 3 sigma (motion or drift?); see `accelcal still`")
    return out


