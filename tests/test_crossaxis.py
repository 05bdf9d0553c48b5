"""The default choice of the cross-axis terms (`accelcal.fit._crossaxis`): kept where the still
periods determine them, the gain model where they determine them weakly and predict no
better; on simulated wrist postures with and without true terms, and on pygt3x's small.gt3x."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

import accelcal
from accelcal._format import describe
from accelcal.fit import fit
from accelcal.fit._kernel import fit_checked
from accelcal.options import FitOptions
from accelcal.still import still_from_points
from helpers import real

# A wrist's usual postures (gravity in the sensor frame): the periods cluster around them.
POSTURES = np.array([(-1, 0.3, 0.3), (-0.3, 0.5, 0.8), (0.2, 0.9, 0.2), (-0.5, -0.2, 0.85)])
OFFSET = np.array([0.012, -0.020, 0.008])  # g


def wrist_periods(seed: int, k: int, spread_deg: float, cross_deg: tuple[float, float, float]):
    """`k` still periods of 300 samples (3 mg noise) around `POSTURES`, each posture's
    periods spread by `spread_deg`, with 1.5 mg of extra scatter per period (a level that
    wanders over a day), from a sensor with the given x-y, x-z, y-z cross-axis terms."""
    gen = np.random.default_rng(seed)
    p = POSTURES / np.linalg.norm(POSTURES, axis=1, keepdims=True)
    d = p[gen.integers(len(p), size=k)] + gen.normal(0, np.deg2rad(spread_deg), (k, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    s = np.sin(np.deg2rad(cross_deg))
    truth = np.array([[1.004, s[0], s[1]], [0, 0.997, s[2]], [0, 0, 1.006]])
    f = d + gen.normal(0, 0.0015, (k, 3))
    raw = np.linalg.solve(truth, (f - OFFSET).T).T + gen.normal(0, 0.003 / np.sqrt(300), (k, 3))
    return still_from_points(raw, units="g", n=np.full(k, 300), std=np.full((k, 3), 0.003))


def _fit(per, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", accelcal.AccelcalWarning)
        return fit(per, **kw)


def test_weakly_determined_true_terms_are_kept_as_they_cut_the_held_out_error():
    res = _fit(wrist_periods(1, 1500, 10.0, (3.0, 0.0, -0.5)))
    ch = res.cross_axis_choice
    assert res.calibration.model == "triangular" and ch.fitted and ch.basis == "held_out"
    assert 30 < ch.dop <= 100  # weak: beyond what the geometry alone determines
    assert ch.held_out_mg < 0.85 * ch.held_out_gain_mg
    est = describe(res.calibration)
    assert est["non_orthogonality_deg"][0] == pytest.approx(3.0, abs=0.15)
    assert np.all(np.abs(res.calibration.offset - OFFSET) * 1000 < 5.0)
    # without the terms the offsets move by tens of mg, as the covariance predicts
    assert np.max(np.abs(ch.offset_shift_mg)) > 30 and ch.moves_offsets
    np.testing.assert_allclose(ch.predicted_shift_mg, ch.offset_shift_mg, atol=6.0)
    assert "cross-axis terms fitted" in res.message and "correlate with the offsets" in res.message


def test_weakly_determined_absent_terms_give_the_gain_model_and_say_so():
    per = wrist_periods(1, 1500, 10.0, (0.0, 0.0, 0.0))
    res = _fit(per)
    ch = res.cross_axis_choice
    assert res.calibration.model == "gain" and not ch.fitted and ch.basis == "weak"
    assert "cross-axis terms not fitted" in res.message
    assert "the gain model is fitted" in res.message
    tri = fit_checked(per, FitOptions(temperature=False), "g")
    err_gain = np.abs(res.calibration.offset - OFFSET) * 1000
    err_tri = np.abs(tri.calibration.offset - OFFSET) * 1000
    assert np.all(err_gain < 1.0) and err_gain.max() < err_tri.max()
    assert json.loads(json.dumps(res.to_dict()))["fit"]["cross_axis_choice"]["basis"] == "weak"


def test_well_spread_periods_keep_the_triangular_fit_unchanged():
    per = wrist_periods(2, 400, 30.0, (0.0, 0.0, 0.0))
    res = _fit(per)
    ch = res.cross_axis_choice
    assert ch.fitted and ch.basis == "geometry" and ch.dop <= 30
    tri = fit_checked(per, FitOptions(temperature=False), "g")
    assert np.array_equal(res.calibration.matrix, tri.calibration.matrix)
    assert np.array_equal(res.calibration.offset, tri.calibration.offset)
    assert res.message == tri.message  # the offsets barely move: nothing to add
    assert not ch.moves_offsets and np.all(np.abs(ch.offset_shift_mg) < 2.0)
    _name, angle, sigma = ch.largest
    assert abs(angle) < 4 * sigma  # no true terms: the fit finds none


def test_the_choice_speaks_the_output_units():
    per = wrist_periods(1, 1500, 10.0, (3.0, 0.0, -0.5))
    res = _fit(per, units="m/s^2")
    text = res.cross_axis_choice.text("m/s^2")
    assert "mm/s^2" in text and " mg" not in text and " mg" not in res.message


def test_small_gt3x_cross_axis_terms_are_determined():
    """A day at the wrist (GT9X Link): the periods' geometry determines the terms (dilution
    of precision 10), each half of the day finds the same x-y term, and without them the
    offsets move by the amount the covariance predicts."""
    rec = accelcal.read(real("pygt3x/small.gt3x"))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", accelcal.AccelcalWarning)
        res = accelcal.calibrate(rec)
    ch = res.cross_axis_choice
    assert res.calibration.model == "triangular" and ch.basis == "geometry" and ch.dop < 15
    name, angle, _sigma = ch.largest
    assert name == "x-y" and -3.3 < angle < -2.9
    assert ch.held_out_mg < 0.5 * ch.held_out_gain_mg
    assert ch.offset_shift_mg[0] < -20 and ch.offset_shift_mg[1] > 30
    np.testing.assert_allclose(ch.predicted_shift_mg, ch.offset_shift_mg, atol=4.0)
    assert ch.pair == ("M_xy", "B_y") and ch.correlation > 0.8
    per = res.still
    order = np.argsort(per.t_start)
    halves = []
    for idx in np.array_split(order, 2):
        half = _fit(per.select(np.isin(np.arange(len(per)), idx)), temperature=False)
        halves.append(describe(half.calibration)["non_orthogonality_deg"][0])
    assert all(-3.5 < a < -2.7 for a in halves) and abs(halves[0] - halves[1]) < 0.6
