"""Which model and why: the text summary (`accelcal.summary.format_result`) says what the
model fits, whether the still periods determine each parameter, how well the cross-axis
terms are known and the temperature decision, with the offsets' 1-sigma beside them."""

from __future__ import annotations

import re
import warnings
from dataclasses import replace

import numpy as np
import pytest

import accelcal
from accelcal import simulate
from accelcal._explain import DOP_GEOMETRY, DOP_REFUSED, model_choice, parameter_word
from accelcal._format import describe, describe_sigma
from accelcal.fit import TemperatureChoice
from accelcal.summary import format_result

PM = r"([-+]?[0-9.]+) \+- ([0-9.]+)"


def _quiet(data, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", accelcal.AccelcalWarning)
        return accelcal.calibrate(data, **kw)


@pytest.fixture(scope="module")
def wrist(tmp_path_factory):
    """3 h of simulated wrist wear written as an AX3 .cwa file, and its calibration."""
    sim = simulate.free_living(simulate.random_sensor("g", rng=11), hours=3.0, fs=25.0,
                               temperature=(22.0, 30.0), rng=11)
    path = simulate.write_cwa(tmp_path_factory.mktemp("wrist") / "wrist.cwa", sim.recording)
    return sim, path, _quiet(str(path))


def _row(text: str, label: str) -> str:
    return next(ln for ln in text.splitlines() if ln.startswith(f"  {label}: "))[
        len(label) + 4:]


def test_the_summary_says_which_model_and_why(wrist):
    sim, _path, res = wrist
    d = res.diagnostics
    text = format_result(res)
    lines = text.splitlines()
    assert lines[0].startswith("model triangular (lm, loss huber): ok - ")
    assert lines[1] == ("  model: triangular, which fits offsets, gains and cross-axis terms "
                        "(9 parameters)")
    worst = max(d.dop, key=d.dop.get)
    assert max(d.dop.values()) <= DOP_GEOMETRY  # every parameter by the geometry alone
    assert _row(text, "determined").startswith(
        f"all 9 parameters, by the geometry of the {d.n_periods} still periods in "
        f"{d.coverage.distinct} distinct orientations (worst dilution of precision "
        f"{d.dop[worst]:.1f}, {parameter_word(worst)}; ")
    # each parameter's dilution of precision, by name
    dop = _row(text, "dilution of precision")
    for kind, names in (("offset", ("B_x", "B_y", "B_z")), ("gain", ("M_xx", "M_yy", "M_zz")),
                        ("cross-axis", ("M_xy", "M_xz", "M_yz"))):
        axes = ", ".join(f"{parameter_word(n).split()[-1]} {d.dop[n]:.1f}" for n in names)
        assert f"{kind} {axes}" in dop
    # the cross-axis terms to their 1 sigma in degrees: the truth lies within it
    sigma = float(re.search(r"determined to ([0-9.e-]+) degree \(1 sigma",
                            _row(text, "cross-axis terms")).group(1))
    est, sd = describe_sigma(res.calibration, res.uncertainty.matrix, res.uncertainty.offset)
    assert sigma == pytest.approx(np.max(sd["non_orthogonality_deg"]), rel=0.05)
    true = describe(sim.truth)
    assert np.all(np.abs(est["non_orthogonality_deg"] - true["non_orthogonality_deg"])
                  < 5 * sigma)
    assert _row(text, "temperature") == f"no temperature terms: {res.temperature_choice.reason}"


def test_the_offsets_are_given_in_mg_with_their_sigma_beside_them(wrist):
    sim, _path, res = wrist
    line = next(ln for ln in format_result(res).splitlines() if ln.startswith("offsets ("))
    assert line.startswith("offsets (mg, canonical): x ")
    cells = [(float(v), float(s)) for v, s in re.findall(PM, line)]
    assert len(cells) == 3
    est, sd = describe_sigma(res.calibration, res.uncertainty.matrix, res.uncertainty.offset)
    true = describe(sim.truth)["offset_mg"]
    for (value, sigma), e, s, t in zip(cells, est["offset_mg"], sd["offset_mg"], true,
                                       strict=True):
        assert value == pytest.approx(e, abs=sigma) and sigma == pytest.approx(s, rel=0.05)
        assert abs(value - t) < 5 * sigma  # the simulated truth, within the stated 1 sigma
    angles = next(ln for ln in format_result(res).splitlines()
                  if ln.startswith("non-orthogonality (deg): "))
    assert len(re.findall(PM, angles)) == 3


def test_in_m_s2_the_offsets_are_in_mm_s2():
    res = _quiet(simulate.lab_session(rng=3).recording, units="m/s^2")
    text = format_result(res)
    assert "offsets (mm/s^2, canonical): x " in text and " mg" not in text


def test_weakly_constrained_parameters_are_named_with_their_dilution(wrist):
    _sim, _path, res = wrist
    dop = {**res.diagnostics.dop, "M_xz": 45.0}
    weak = replace(res, diagnostics=replace(res.diagnostics, dop=dop))
    why = dict(model_choice(weak))
    assert why["determined"].startswith(
        f"8 of 9 parameters by the geometry of the {res.diagnostics.n_periods} still periods")
    assert ("cross-axis x-z (45) only through the periods' low scatter (dilution of precision "
            f"over {DOP_GEOMETRY:.0f}: the poses leave it weakly constrained)") in why["determined"]
    assert f"over {DOP_REFUSED:.0f} refused" in why["dilution of precision"]


def test_a_reduced_model_says_it_leaves_the_cross_axis_terms_out():
    res = _quiet(simulate.lab_session(rng=3).recording, model="gain")
    why = dict(model_choice(res))
    assert why["model"] == "gain, which fits offsets and a gain per axis (6 parameters)"
    assert why["cross-axis terms"].startswith("not fitted: the gain model takes the axes as "
                                              "orthogonal")
    assert "cross-axis" not in why["dilution of precision"]
    assert "non-orthogonality (deg): not fitted by the gain model" in format_result(res)


def test_the_temperature_decision_is_a_record():
    lab = simulate.lab_session(rng=3).recording  # no temperature column
    res = _quiet(lab)
    assert res.temperature_choice == TemperatureChoice(
        False, "the still periods have no temperature reading", stated=False)
    assert dict(model_choice(res))["temperature"] == (
        "no temperature terms: the still periods have no temperature reading")
    assert res.message == "calibration fitted"  # the message says nothing where nothing was
    asked = _quiet(lab, temperature=False)
    assert asked.temperature_choice == TemperatureChoice(False, "as asked", stated=False)
    sensor = simulate.random_sensor("g", rng=4, temperature=True)
    warm = simulate.lab_session(sensor, n_poses=40, temperature=(5.0, 45.0), rng=4).recording
    auto = _quiet(warm)
    assert auto.calibration.temperature is not None
    choice = auto.temperature_choice
    assert choice.fitted and choice.reason.startswith("held-out error ")
    assert f"temperature terms fitted ({choice.reason})" in auto.message  # the same words
    assert str(choice) == f"temperature terms fitted ({choice.reason})"
    assert auto.to_dict()["fit"]["temperature_choice"] == {"fitted": True,
                                                           "reason": choice.reason}
    text = format_result(auto)
    assert "  model: triangular, which fits offsets, gains and cross-axis terms (9 parameters, "\
           "+ 6 temperature terms)" in text
    assert f"  temperature: temperature terms fitted: {choice.reason}" in text
    assert "offset drift x " in _row(text, "dilution of precision")


def test_the_temperature_decision_speaks_the_output_units():
    """The decision keeps its held-out errors as numbers (mg) and renders them in the
    output units: in m/s^2 the message and the account say mm/s^2, never mg."""
    sensor = simulate.random_sensor("g", rng=4, temperature=True)
    warm = simulate.lab_session(sensor, n_poses=40, temperature=(5.0, 45.0), rng=4).recording
    g, si = _quiet(warm), _quiet(warm, units="m/s^2")
    cg, cs = g.temperature_choice, si.temperature_choice
    assert cg.fitted and cs.fitted and cg.held_out_with_mg < 0.85 * cg.held_out_without_mg
    assert cs.held_out_with_mg == pytest.approx(cg.held_out_with_mg, rel=1e-6)
    assert cg.text("g") == cg.reason and " mg " in cg.reason
    assert f"temperature terms fitted ({cs.text('m/s^2')})" in si.message
    assert " mg" not in si.message and "mm/s^2 with temperature terms" in si.message
    assert " mg" not in dict(model_choice(si))["temperature"]


def test_calibrate_prints_the_summary(wrist, capsys):
    from accelcal.cli import run

    _sim, path, res = wrist
    assert run(["calibrate", str(path)]) == 0
    out = capsys.readouterr().out
    assert out == format_result(res) + "\n"
    assert "  determined: all 9 parameters" in out
