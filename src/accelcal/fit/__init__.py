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

The package: `fit` and `fit_ggir` here, the front doors that validate their options (as a
frozen `accelcal.options.FitOptions`) and issue the warnings; behind them `_kernel` (one fit,
its checks and refusals), `_temperature` (the default choice of temperature terms),
`_problem` (parameters, derivatives, `build_problem`), `_start` (the closed-form start),
`_solvers` (the weights and Newton's method), `_checks` (coverage, refusals, warnings),
`_assemble` (the result) and `_results` (its types). The least-squares driver, the extra
scatter, the covariance and the dilution of precision are the estimation core's
(`accelcal.estimate`), shared with the gyroscope.
"""

from __future__ import annotations

import warnings
from dataclasses import replace

import numpy as np

from .._blas import single_threaded
from .._errors import AccelcalWarning, InsufficientDataError
from .._units import pose_name as pose_name
from ..options import FIT_MODELS, LOSSES, SOLVERS, FitOptions
from ..still import StillPeriods
from ._checks import coverage_of
from ._crossaxis import choose_cross_axis
from ._kernel import fit_checked, fit_kernel
from ._problem import build_problem, newton_parts
from ._results import (
    CalibrationResult,
    Coverage,
    CrossAxisChoice,
    Diagnostics,
    Status,
    StillChoice,
    TemperatureChoice,
    ThresholdRaised,
    Uncertainty,
    WindowsShortened,
    stated,
)
from ._start import ellipsoid_start
from ._temperature import fit_auto_temperature

__all__ = [
    "FIT_MODELS",
    "LOSSES",
    "SOLVERS",
    "CalibrationResult",
    "Coverage",
    "CrossAxisChoice",
    "Diagnostics",
    "Status",
    "StillChoice",
    "TemperatureChoice",
    "ThresholdRaised",
    "Uncertainty",
    "WindowsShortened",
    "build_problem",
    "coverage_of",
    "ellipsoid_start",
    "fit",
    "fit_ggir",
    "newton_parts",
    "stated",
]

_GGIR_KNEE_G = 0.01  # GGIR weighs a window 1 / (its distance to the sphere), at most 100/g


@single_threaded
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
        carry temperatures, and its `temperature_choice` records it.

    Returns
    -------
    CalibrationResult

    Raises
    ------
    InputError
        When an option is not one of its choices (`accelcal.options.FitOptions`).
    InsufficientDataError
        When the periods cannot determine the model (too few or badly spread poses).

    Warns
    -----
    AccelcalWarning
        One per entry of the result's `warnings`, each carrying its `Notice` (``.kind``,
        ``.fix``).

    Notes
    -----
    With the triangular model the gain model is fitted to the same periods too: where the
    periods' geometry determines the triangular model only weakly and its cross-axis terms
    do not cut the held-out error by 15 %, the gain model is the result (the message says
    so); its `cross_axis_choice` records the choice, both held-out errors and how far the
    offsets move without the terms (`accelcal.fit._crossaxis`).
    """
    opts = _options(model=model, solver=solver, units=units, gravity=gravity, loss=loss,
                    temperature=temperature)
    raw_units = raw_units or periods.units
    if opts.temperature is None:
        result = fit_auto_temperature(periods, opts, raw_units)
    else:
        result = replace(fit_checked(periods, opts, raw_units),
                         temperature_choice=TemperatureChoice(opts.temperature, "as asked",
                                                              stated=False))
    if opts.model == "triangular":
        result = choose_cross_axis(periods, opts, raw_units, result)
    _warn(result)
    return result


@single_threaded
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
    opts = _options(model="gain", solver="lm", units=units, gravity=gravity, loss="huber",
                    temperature=bool(temperature))
    keep = np.all(np.isfinite(periods.mean), axis=1)
    if temperature:
        keep &= np.isfinite(periods.temperature)
    per = periods.select(keep)
    if len(per) < 4:
        raise InsufficientDataError(
            f"{len(per)} still windows cannot determine the offset + gain model")
    result = fit_kernel(per, opts, raw_units or periods.units, gain_drift=False,
                        knee=_GGIR_KNEE_G * opts.g)
    _warn(result)
    return result


def _options(*, model: str, solver: str, units: str, gravity: float | None, loss: str,
             temperature: bool | None) -> FitOptions:
    """The `FitOptions` of a front door's keywords (a gravity given as a numpy scalar or a
    numeric string is taken as its float, as `fit` has always taken it)."""
    if gravity is not None and not isinstance(gravity, (int, float)):
        gravity = float(gravity)
    return FitOptions(model=model, solver=solver, units=units, gravity=gravity, loss=loss,
                      temperature=temperature)


def _warn(result: CalibrationResult) -> None:
    """Issue the result's warnings, each an `AccelcalWarning` carrying its `Notice`, at the
    front door's caller."""
    for notice in result.warnings:
        warnings.warn(AccelcalWarning(notice), stacklevel=3)
