"""The default choice of temperature terms: fitted where the periods can tell and the terms
predict left-out periods clearly better."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from .._errors import ConvergenceError, InsufficientDataError
from ..options import FitOptions
from ..still import StillPeriods
from ._checks import HELD_OUT_GAIN, MIN_TEMP_RANGE
from ._kernel import fit_checked
from ._results import CalibrationResult, TemperatureChoice

_AUTO_TEMP_SHARE = 0.75  # and the periods with a temperature be this share of all


def fit_auto_temperature(periods: StillPeriods, opts: FitOptions,
                         raw_units: str) -> CalibrationResult:
    """The fit without temperature terms, or with them where the periods can tell (most of
    them with a temperature, over 3 degC or more) and the terms predict left-out periods
    clearly better (cross-validated, so extra parameters alone do not win). Both fits are
    compared on the periods with a temperature; the result's `temperature_choice` records
    what was decided and why (its message states it)."""
    cold = replace(opts, temperature=False)
    plain = fit_checked(periods, cold, raw_units)
    temp = plain.still.temperature
    known = np.isfinite(temp)
    if not known.any():  # no temperature at all: nothing to decide, the message says nothing
        return replace(plain, temperature_choice=TemperatureChoice(
            False, "the still periods have no temperature reading", stated=False))

    def without(why: str, choice: TemperatureChoice | None = None) -> CalibrationResult:
        return replace(plain, temperature_choice=choice or TemperatureChoice(False, why))

    span = float(np.ptp(temp[known]))
    if opts.solver != "lm":
        return without(f"solver {opts.solver!r} fits none")
    if known.mean() < _AUTO_TEMP_SHARE:
        return without(f"only {int(known.sum())} of {len(temp)} still periods have a "
                       "temperature")
    if not span >= MIN_TEMP_RANGE:
        return without(f"the still periods span {span:.1f} degC, under "
                       f"{MIN_TEMP_RANGE:.0f} degC")
    try:
        warm = fit_checked(periods, replace(opts, temperature=True), raw_units)
        same = plain if known.all() else fit_checked(plain.still.select(known), cold, raw_units)
    except (InsufficientDataError, ConvergenceError):
        return without("these still periods cannot determine them")
    h0, h1 = same.diagnostics.held_out_mg, warm.diagnostics.held_out_mg
    if not (np.isfinite(h0) and np.isfinite(h1)):
        return without("too few still periods for a held-out error")
    choice = TemperatureChoice.by_held_out(h1 < HELD_OUT_GAIN * h0, h1, h0)
    if choice.fitted:
        return replace(warm, temperature_choice=choice)
    return without(choice.reason, choice)
