r"""The default choice of the cross-axis terms: the triangular model where the still periods
determine them, the gain model where they do not and the terms predict no better.

The triangular model's cross-axis terms :math:`M_{xy}, M_{xz}, M_{yz}` change the norm of a
calibrated reading by about :math:`M_{xy} u_x u_y + \dots` (u the gravity direction). Over
still periods spread evenly on the sphere that term is orthogonal to what offsets and gains
do (:math:`B \cdot u`, :math:`u_x^2`...), and leaving it out costs only residual. Over the
few postures of a wrist it is not: a model without the terms takes them up in its offsets
and gains.

On a day of a GT9X Link at the wrist (the pygt3x repository's ``small.gt3x``, 1545 still
periods in 90 orientations) the data determine the terms: the worst dilution of precision
is 10 (the geometry alone determines every parameter); the x-y term is -3.08 degree
(1-sigma 0.031 from the periods' scatter), and each half of the day fitted alone finds it
again (-3.28 and -2.89 degree: the scatter that drifts over hours makes the honest 1 sigma
about 0.2 degree, several times the stated one); the terms cut the held-out error from
6.6 mg to 2.5 mg (interleaved folds) and from 7.5 mg to 3.0 mg with five folds of
consecutive hours. Over those periods' directions the x-y term correlates with the
offsets (+0.85 with B_y, -0.70 with B_x), so the gain model, which holds the terms at
zero, moves its offsets by (-26, +35, +1) mg (restricted least squares predicts (-24, +33,
0) mg from the triangular fit's covariance) and its gains by 2-3 %: that is why
offset-and-gain methods (GGIR, actipy, scikit-digital-health) agree with each other there
and not with the triangular fit, whose offsets stay the same in each half of the day
((-5.9, 11.1) and (-6.9, 13.8) mg against the gain model's (-41.5, 48.9) and (-31.3, 46.9)).

**The rule** (`choose_cross_axis`), on the triangular fit of the periods and the gain fit of
the same periods:

- where the geometry of the periods determines every parameter of the triangular model
  (dilution of precision up to `accelcal.estimate.DOP_GEOMETRY`), its cross-axis terms are
  kept: the fit determines them, near zero for a sensor without them, and their 1-sigma
  says how well;
- where it determines them only weakly (some dilution over that, which the fit accepts on
  the periods' low scatter alone; a scatter that drifts over hours, as free-living data's
  does, makes that 1-sigma several times too small), the terms are kept only when they cut
  the held-out error by `HELD_OUT_GAIN` (15 %, as temperature terms must) or more; otherwise
  the gain model is fitted, and the message says so.

Whichever is fitted, the result's `cross_axis_choice` records the figures (both held-out
errors, and how far the offsets move without the terms); the message says the choice when
it moves an offset by more than `SHIFT_MG` (10 mg, the error GGIR accepts after
calibration) and the terms' correlation with the offsets explains the move (a gain model
that merely misfits a lab session's poses moves its offsets too, and says nothing about
them), or when the gain model is fitted.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from .._errors import ConvergenceError, InsufficientDataError
from .._format import describe_sigma
from .._units import to_mg
from ..estimate import DOP_GEOMETRY
from ..options import FitOptions
from ..still import StillPeriods
from ._checks import HELD_OUT_GAIN
from ._kernel import fit_checked
from ._results import CalibrationResult, CrossAxisChoice

__all__ = ["choose_cross_axis"]


def choose_cross_axis(periods: StillPeriods, opts: FitOptions, raw_units: str,
                      tri: CalibrationResult) -> CalibrationResult:
    """`tri` (the triangular fit of `periods`) or the gain fit of the same periods, by the
    module's rule, with the `cross_axis_choice` that says which and why."""
    base = _base_dop(tri)
    worst = max(base, key=base.get)
    gain_opts = replace(opts, model="gain", temperature=tri.calibration.temperature is not None)
    h1, mg = tri.diagnostics.held_out_mg, to_mg(opts.units)
    facts = {"dop": base[worst], "worst": worst, "held_out_mg": h1,
             "predicted_shift_mg": _predicted_shift(tri) * mg,
             **_correlation(tri), "largest": _largest(tri)}
    try:
        gain = fit_checked(periods, gain_opts, raw_units)
    except (InsufficientDataError, ConvergenceError):
        choice = CrossAxisChoice(True, "no_gain_fit", held_out_gain_mg=float("nan"),
                                 offset_shift_mg=np.full(3, np.nan), **facts)
        return replace(tri, cross_axis_choice=choice)
    h0 = gain.diagnostics.held_out_mg
    if base[worst] <= DOP_GEOMETRY:
        basis = "geometry"
    elif np.isfinite(h1) and np.isfinite(h0) and h1 < HELD_OUT_GAIN * h0:
        basis = "held_out"
    else:
        basis = "weak"
    choice = CrossAxisChoice(basis != "weak", basis, held_out_gain_mg=h0,
                             offset_shift_mg=(gain.calibration.offset
                                              - tri.calibration.offset) * mg, **facts)
    if not choice.fitted:
        return replace(gain, temperature_choice=tri.temperature_choice, cross_axis_choice=choice)
    return replace(tri, cross_axis_choice=choice)


def _base_dop(res: CalibrationResult) -> dict[str, float]:
    """The dilution of precision of the model's own parameters (not its temperature terms)."""
    return {k: float(v) for k, v in res.diagnostics.dop.items()
            if not k.startswith(("Bt_", "kt_"))}


def _predicted_shift(res: CalibrationResult) -> np.ndarray:
    r"""The offsets' shift, output units, when the cross-axis terms are held at zero, as the
    triangular fit's covariance predicts it (restricted least squares, to first order):

    .. math:: \Delta B = -\Sigma_{Bc} \Sigma_{cc}^{-1} \hat c,

    :math:`\hat c` the cross-axis terms relative to the gains
    (:math:`M_{xy}/M_{yy}, M_{xz}/M_{zz}, M_{yz}/M_{zz}`, the fit's own parameters to first
    order)."""
    cov, names = res.uncertainty.covariance, list(res.uncertainty.names)
    ci = [names.index(n) for n in _CROSS]
    bi = [names.index(n) for n in _OFFSETS]
    m = res.calibration.matrix
    c_hat = np.array([m[0, 1] / m[1, 1], m[0, 2] / m[2, 2], m[1, 2] / m[2, 2]])
    try:
        return -cov[np.ix_(bi, ci)] @ np.linalg.solve(cov[np.ix_(ci, ci)], c_hat)
    except np.linalg.LinAlgError:
        return np.full(3, np.nan)


def _correlation(res: CalibrationResult) -> dict:
    """The largest correlation of a cross-axis term with an offset, and between which."""
    cov, names = res.uncertainty.covariance, list(res.uncertainty.names)
    sd = np.sqrt(np.maximum(np.diag(cov), 0.0))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(sd, sd)
    block = np.array([[corr[names.index(c), names.index(b)] for b in _OFFSETS]
                      for c in _CROSS])
    if not np.all(np.isfinite(block)):
        return {"correlation": float("nan"), "pair": ("", "")}
    i, j = np.unravel_index(int(np.argmax(np.abs(block))), block.shape)
    return {"correlation": float(block[i, j]), "pair": (_CROSS[i], _OFFSETS[j])}


def _largest(res: CalibrationResult) -> tuple[str, float, float]:
    """The largest cross-axis angle of `res`: its axes, degrees and 1 sigma."""
    est, sd = describe_sigma(res.calibration, res.uncertainty.matrix, res.uncertainty.offset)
    angles, sigmas = est["non_orthogonality_deg"], sd["non_orthogonality_deg"]
    k = int(np.argmax(np.abs(angles)))
    return ("x-y", "x-z", "y-z")[k], float(angles[k]), float(sigmas[k])


_CROSS = ("M_xy", "M_xz", "M_yz")
_OFFSETS = ("B_x", "B_y", "B_z")
