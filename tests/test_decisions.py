"""The decisions on the way to a calibration are typed fields of its result, and its message
is rendered from them by one formatter (`accelcal.fit.stated`), not prose appended on the
way (issue 23): the threshold raised, the windows shortened, the temperature terms and the
cross-axis terms."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

import accelcal
from accelcal import simulate
from accelcal.cli._flags import flagged
from accelcal.fit import (
    CrossAxisChoice,
    TemperatureChoice,
    ThresholdRaised,
    WindowsShortened,
    fit,
    stated,
)
from sessions import hand_held
from test_still_short_pauses import _short_pauses


def _said(res) -> str:
    """The message a plain reading of the decisions gives: the verdict, then each stated
    decision's sentence in order."""
    u = res.calibration.units
    return "; ".join([res.verdict] + [d.sentence(u) for d in res.decisions if d.sentence(u)])


def test_a_raised_threshold_is_a_typed_decision_and_its_warning() -> None:
    with pytest.warns(accelcal.AccelcalWarning, match="held by hand") as seen:
        res = accelcal.calibrate(hand_held("counts"))
    (choice,) = res.still_choices
    assert isinstance(choice, ThresholdRaised)
    assert choice.threshold == res.provenance["threshold_raised"] == res.still.threshold
    assert choice.threshold >= 2 * choice.floor and choice.units == res.still.units
    notice = next(w.message.args[0] for w in seen if w.message.kind == "threshold_raised")
    assert notice == choice.notice() and notice.fix == choice.fix
    assert res.message == _said(res) and res.message.endswith(choice.sentence())
    assert choice.sentence() not in res.verdict
    doc = res.to_dict()["fit"]
    assert doc["still_choices"] == [choice.to_dict()] and doc["message"] == res.message
    json.dumps(res.to_dict())


def test_shortened_windows_are_a_typed_decision_whose_fix_names_flags() -> None:
    rec = _short_pauses(0, "g", 1.0).recording
    with pytest.warns(accelcal.AccelcalWarning, match=r"0\.25-s windows"):
        res = accelcal.calibrate(rec)
    choice = res.still_choices[-1]
    assert isinstance(choice, WindowsShortened)
    assert (choice.default_window, choice.default_min_duration) == (1.0, 2.0)
    assert (choice.window, choice.min_duration, choice.periods) == (0.25, 0.5, len(res.still))
    assert choice.periods > choice.default_periods
    assert "window=0.25 min_duration=0.5" in choice.fix
    assert "--window 0.25 --min-duration 0.5" in flagged(choice.fix)
    assert res.message == _said(res) and choice.sentence() in res.message


def test_the_temperature_and_cross_axis_choices_state_themselves_through_the_formatter():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", accelcal.AccelcalWarning)
        lab = accelcal.calibrate(simulate.lab_session(n_poses=16, rng=2).recording)
        asked = accelcal.calibrate(simulate.lab_session(n_poses=16, rng=2).recording,
                                   temperature=False)
    assert isinstance(lab.temperature_choice, TemperatureChoice)
    assert isinstance(lab.cross_axis_choice, CrossAxisChoice)
    for res in (lab, asked):
        assert res.message == _said(res)
    # asked for, or nothing to decide: the message does not state it
    assert asked.temperature_choice.sentence() is None
    assert not asked.temperature_choice.stated
    # a decision stated is its sentence in the message, after the verdict
    t = TemperatureChoice.by_held_out(False, 1.2, 1.0)
    assert t.sentence("g") == "no temperature terms (held-out error 1.2 mg with " \
                              "temperature terms, 1 mg without)"
    assert stated("fitted", (t,), "g") == f"fitted; {t.sentence('g')}"
    assert stated("fitted", (), "g") == "fitted"


def test_the_gain_model_chosen_is_stated_once_with_the_temperature_decision() -> None:
    """Wrist postures that determine the cross-axis terms only weakly, with temperatures
    over 10 degC that do not drift the sensor: the gain model is fitted and no temperature
    terms; the message states both decisions, each once, in the order they were made."""
    from dataclasses import replace

    from test_crossaxis import wrist_periods

    per = wrist_periods(1, 1500, 10.0, (0.0, 0.0, 0.0))
    per = replace(per, temperature=np.linspace(20.0, 30.0, len(per)))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", accelcal.AccelcalWarning)
        res = fit(per)
    assert res.calibration.model == "gain" and not res.cross_axis_choice.fitted
    assert not res.temperature_choice.fitted and res.temperature_choice.stated
    assert res.message == _said(res)
    assert res.message.count("cross-axis terms not fitted") == 1
    assert res.message.count("no temperature terms (held-out error") == 1
    assert res.message.index("no temperature terms") < res.message.index("cross-axis")
