"""One fit with its temperature choice made: the periods it can use, the checks before it,
the solve, and the refusal that names another model only after fitting it."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from .._errors import ConvergenceError, InsufficientDataError
from .._hints import Hint, hinted, message_of
from ..options import FitOptions
from ..still import StillPeriods
from ._assemble import result_of
from ._checks import (
    DOP_HARD,
    DOP_MAX,
    WEAK_SIGMA,
    check_spread,
    check_temperature,
    geometry,
    insufficient,
    labelled,
    periods_phrase,
    refusal,
    unit_free_sigma,
)
from ._problem import N_BASE, build_problem
from ._results import CalibrationResult
from ._solvers import solve, solve_with_knee

# Models to suggest instead of each, richest first: only one that fits the periods is named.
_ALTERNATIVES = {"full": ("triangular", "gain", "sphere"),
                 "triangular": ("full", "gain", "sphere"), "gain": ("sphere",), "sphere": ()}


def fit_checked(periods: StillPeriods, opts: FitOptions, raw_units: str) -> CalibrationResult:
    """The fit of the periods `opts` can use (`opts.temperature` decided; warnings not yet
    issued), refused with the models these periods support instead."""
    temperature = bool(opts.temperature)
    keep = np.all(np.isfinite(np.asarray(periods.mean, dtype=float)), axis=1)
    if opts.model == "full":
        if not np.any(periods.pose >= 0):
            exc = insufficient(
                "model 'full' needs the reference direction of every still period (still "
                "data alone cannot see a rotation): give a `pose` column (+x/-x/+y/-y/+z/-z "
                "up, as in a tumble test)", "no_pose_labels", len(periods))
            if temperature:  # the alternatives are checked as asked, on what they could use
                keep &= np.isfinite(periods.temperature)
            raise with_alternative(exc, periods.select(keep), opts, raw_units) from None
        keep &= periods.pose >= 0
    if temperature:
        if not np.any(np.isfinite(periods.temperature)):
            raise insufficient(
                hinted("no still period has a temperature (the input has no temperature "
                       "column, or it is empty): drop ", Hint("temperature", True),
                       ", or give a recording with temperatures"),
                "no_temperature", len(periods))
        keep &= np.isfinite(periods.temperature)
    per = periods.select(keep)
    if len(per) < 4:
        p = N_BASE[opts.model] + (6 if temperature else 0)
        raise insufficient(
            f"{periods_phrase(len(per))} cannot determine the {p} parameters of the "
            f"{opts.model} model: hold the sensor still in more orientations",
            "too_few_periods", len(per))
    check_spread(per)
    if temperature:
        check_temperature(per.temperature)
    try:
        return fit_kernel(per, opts, raw_units)
    except InsufficientDataError as exc:
        raise with_alternative(exc, per, opts, raw_units) from None


def fit_kernel(per: StillPeriods, opts: FitOptions, raw_units: str, *,
               gain_drift: bool = True, knee: float | None = None) -> CalibrationResult:
    """The fit of `per`; with `knee` (output units), every period weighs the same and the
    loss is Huber's with its knee there, instead of weights from the periods' noise and the
    extra scatter (`fit_ggir`)."""
    start = build_problem(per, opts.model, opts.g, raw_units, bool(opts.temperature),
                          gain_drift)
    prob, theta0 = start.prob, start.prob.theta0()
    at = geometry(prob, theta0)
    if not np.all(at.dop <= DOP_HARD):
        raise refusal(prob, at, per)
    sol = (solve(prob, theta0, opts.solver, opts.loss) if knee is None
           else solve_with_knee(prob, theta0, knee))
    at = geometry(prob, sol.theta)
    if not np.all(at.dop <= DOP_HARD):
        raise refusal(prob, at, per)
    if not sol.converged:
        raise ConvergenceError(
            hinted(f"the {opts.solver} solver did not converge in {sol.iterations} "
                   "iterations; try ", Hint("solver", "lm"),
                   " or check the still periods (`accelcal still`)"))
    res = result_of(per, start, sol, at, opts, raw_units)
    weak = at.dop > DOP_MAX
    if not weak.any():
        return res
    sd = unit_free_sigma(res.uncertainty, prob, sol.theta)
    if len(per) < 2 * prob.n_params or np.any(sd[weak] > WEAK_SIGMA):
        raise refusal(prob, at, per)
    note = ", ".join(f"{nm} (dilution of precision {d:.0f}, 1 sigma {s:.2g})"
                     for nm, d, s, w_ in zip(prob.names, at.dop, sd, weak, strict=True) if w_)
    return replace(res, verdict=f"{res.verdict}; the poses leave {note} weakly constrained, "
                                "and the periods' low scatter determines them all the same")


def with_alternative(exc: InsufficientDataError, per: StillPeriods, opts: FitOptions,
                     raw_units: str) -> InsufficientDataError:
    """`exc` with the other models that these very periods support, checked by fitting them
    (a hint that would be refused in turn is never given): `full` where the periods carry
    pose labels, and the richest of the reduced models that fits."""
    fits: list[str] = []
    for alt in _ALTERNATIVES[opts.model]:
        if alt != "full" and any(m != "full" for m in fits):
            break  # the richest reduced model that fits is named, no other
        sub = per.select(per.pose >= 0) if alt == "full" else per
        if alt == "full" and (not labelled(sub) or opts.solver == "newton"):
            continue
        if len(sub) < 4:
            continue
        try:
            fit_kernel(sub, replace(opts, model=alt), raw_units)
        except (InsufficientDataError, ConvergenceError):
            continue
        fits.append(alt)
    if not fits:
        return exc
    text = message_of(exc)
    if "full" in fits:
        text += hinted("; these periods carry pose labels, so ", Hint("model", "full"),
                       " applies")
    reduced = [m for m in fits if m != "full"]
    if reduced:
        text += (hinted(" (or ", Hint("model", reduced[0]), ")") if "full" in fits
                 else hinted(", or use ", Hint("model", reduced[0]), " (it fits these periods)"))
    return insufficient(text, exc.reason or "undetermined", len(per), alternatives=tuple(fits),
                        identifiability=exc.identifiability)
