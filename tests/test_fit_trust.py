"""The fit's verdict on weak data: the same whatever the units, hints that hold, no crash."""

from __future__ import annotations

import re
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import accelcal
from accelcal import InsufficientDataError, simulate
from accelcal.cli import run
from accelcal.fit import fit
from accelcal.fit._solvers import _extra_scatter
from accelcal.still import still_from_points
from helpers import real

_TO_RAW = {"g": 1.0, "m/s^2": 9.80665}


def _session(cap_deg: float, k: int, noise: float, rng: int) -> tuple[np.ndarray, np.ndarray]:
    """Directions within `cap_deg` of +z or -z and through a sensor with a true calibration:
    raw means in g (k, 3) and their per-axis sample std (g)."""
    gen = np.random.default_rng(rng)
    theta = np.deg2rad(cap_deg) * np.sqrt(gen.uniform(size=k))
    phi = gen.uniform(0, 2 * np.pi, k)
    u = np.column_stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi),
                         np.cos(theta) * np.where(np.arange(k) % 2, 1.0, -1.0)])
    m = np.array([[1.02, 0.01, -0.02], [0.0, 0.98, 0.015], [0.0, 0.0, 1.01]])
    b = np.array([0.03, -0.05, 0.02])
    raw = np.linalg.solve(m, (u - b).T).T + gen.normal(scale=noise / np.sqrt(500), size=(k, 3))
    return raw, np.full((k, 3), noise)


def _verdict(means: np.ndarray, std: np.ndarray, raw_units: str, units: str, model: str):
    per = still_from_points(means, units=raw_units, n=np.full(len(means), 500), std=std)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", accelcal.AccelcalWarning)
            res = fit(per, model=model, units=units)
    except InsufficientDataError as exc:
        return "refused", exc.reason, None
    return res.status.value, None, np.array(list(res.diagnostics.dop.values()))


@pytest.mark.parametrize("model", ["sphere", "gain", "triangular"])
@pytest.mark.parametrize(("cap_deg", "noise"), [(8.0, 2e-3), (25.0, 2e-3), (25.0, 5e-2),
                                                (50.0, 2e-3), (90.0, 2e-3)])
def test_verdict_and_dilution_do_not_depend_on_units(model, cap_deg, noise):
    """The same poses give the same verdict and the same dilution of precision for every
    pair of raw units (g, m/s^2, counts with a large offset) and output units (g, m/s^2);
    the cases span refused, weak (poor) and clean fits."""
    means_g, std_g = _session(cap_deg, 24, noise, rng=int(cap_deg))
    counts = 4096.0 * means_g + 32768.0
    inputs = [(means_g * _TO_RAW[r], std_g * _TO_RAW[r], r) for r in ("g", "m/s^2")]
    inputs.append((counts, 4096.0 * std_g, "counts"))
    verdicts = [_verdict(m, s, r, out, model) for m, s, r in inputs for out in ("g", "m/s^2")]
    first = verdicts[0]
    for v in verdicts[1:]:
        assert v[:2] == first[:2], (verdicts, cap_deg)
        if first[2] is not None:
            np.testing.assert_allclose(v[2], first[2], rtol=1e-4)


def test_xsens_session_fits_in_every_output_unit():
    """imu_tk's Xsens session (raw counts, 33,000-count offsets): one verdict, the same
    dilution of precision, in g and in m/s^2."""
    path = real("imu_tk/xsens_acc.mat")
    per = accelcal.find_still(accelcal.read(path))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", accelcal.AccelcalWarning)
        res = {u: fit(per, units=u) for u in ("g", "m/s^2")}
    assert {r.status.value for r in res.values()} == {"ok"}
    dg, dm = (np.array(list(r.diagnostics.dop.values())) for r in res.values())
    np.testing.assert_allclose(dg, dm, rtol=1e-3)
    assert res["g"].diagnostics.rms_after_mg < 0.2
    assert np.allclose(res["g"].calibration.centre, [33123.8, 33275.2, 32364.5], atol=1.0)


def test_gyroscope_file_given_as_accelerometer_is_refused_in_one_line(capsys):
    path = real("imu_tk/xsens_gyro.mat")
    for units in ("g", "m/s^2"):
        code = run(["calibrate", str(path), "--units", units])
        err = capsys.readouterr().err.strip().splitlines()
        assert code == 3
        assert len(err) == 1 and "is this an accelerometer?" in err[0], err


def test_periods_in_one_pose_are_refused_whatever_the_units():
    """Means that differ by less than a few detector thresholds are one orientation."""
    gen = np.random.default_rng(3)
    means = 32768.0 + gen.normal(scale=5.0, size=(30, 3))
    per = still_from_points(means, units="counts", n=np.full(30, 500),
                            std=np.full((30, 3), 25.0))
    per = type(per)(**{**per.__dict__, "threshold": 100.0})
    with pytest.raises(InsufficientDataError, match="not turned between them") as err:
        fit(per)
    assert err.value.reason == "one_pose" and err.value.periods == 30


def test_a_refusal_is_a_record_of_declared_fields_that_pickles_whole():
    """The fields of a refusal are set where it is made, read as attributes (no getattr
    with a default), and survive the trip to and from a batch worker (pickle)."""
    import pickle

    means, std = _session(12.0, 16, 2e-3, rng=5)  # every pose within 12 degrees of +-z
    per = still_from_points(means, units="g", n=np.full(16, 500), std=std)
    with pytest.raises(InsufficientDataError) as err:
        fit(per)
    exc = err.value
    assert exc.reason == "one_axis" and exc.periods == 16 and exc.sensor is None
    assert exc.alternatives and all(isinstance(m, str) for m in exc.alternatives)
    assert exc.identifiability is not None and not exc.identifiability.by_geometry
    back = pickle.loads(pickle.dumps(exc))
    assert type(back) is InsufficientDataError and str(back) == str(exc)
    assert {k: v for k, v in back.fields().items() if k != "identifiability"} == {
        k: v for k, v in exc.fields().items() if k != "identifiability"}
    plain = InsufficientDataError("no still periods: record longer")
    assert (plain.reason, plain.periods, plain.still, plain.alternatives) == (None, None,
                                                                               None, ())


@pytest.mark.parametrize("kind", ["cap", "one_axis", "tumble", "tumble_labelled", "few"])
def test_every_suggested_model_fits(kind):
    """A refusal names only models that fit the very same periods."""
    if kind.startswith("tumble"):
        sim = simulate.tumble(tilt_deg=1.0, repeats=2, rng=7)
        per = accelcal.find_still(sim.recording)
        if kind == "tumble":
            per = type(per)(**{**per.__dict__, "pose": np.full(len(per), -1, np.int8)})
    else:
        cap, k = {"cap": (40.0, 12), "one_axis": (12.0, 16), "few": (80.0, 5)}[kind]
        means, std = _session(cap, k, 2e-3, rng=5)
        if kind == "cap":  # one hemisphere only, as in ../shared's AX3 test file
            means[:, 2] = np.abs(means[:, 2])
        per = still_from_points(means, units="g", n=np.full(k, 500), std=std)
    for model in ("triangular", "gain", "sphere", "full"):
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", accelcal.AccelcalWarning)
                fit(per, model=model)
        except InsufficientDataError as exc:
            # models to use on these periods (not "label each pose ... for model='full'")
            for alt in re.findall(r"(?:use|\(or|so) model='(\w+)'", str(exc)):
                assert alt in getattr(exc, "alternatives", ()), str(exc)
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", accelcal.AccelcalWarning)
                    fit(per, model=alt)  # must not raise
            assert "1 still periods" not in str(exc)


def test_warnings_are_records_with_their_kind_and_fix():
    """Each warning of a fit is a `Notice`: its text as printed, a kind a program can act on
    and the fix; the AccelcalWarning issued carries the same, the JSON keeps the text."""
    means, std = _session(12.0, 5, 2e-4, rng=12)
    per = still_from_points(means, units="g", n=np.full(5, 500), std=std)
    with pytest.warns(accelcal.AccelcalWarning) as caught:
        res = fit(per, model="sphere")
    expected = [("weak", "add poses between the axes"), ("redundancy", "add poses")]
    assert [(w.kind, w.fix) for w in res.warnings] == expected
    assert [(w.message.kind, w.message.fix) for w in caught] == expected
    assert res.warnings[1] == ("only 5 still periods for 4 parameters: too little redundancy "
                               "for the residuals to reveal a bad period; add poses")
    assert [str(w.message) for w in caught] == list(res.warnings)
    listed = res.to_dict()["fit"]["warnings"]
    assert listed == list(res.warnings) and {type(w) for w in listed} == {str}
    d = simulate.random_directions(60, rng=7)
    sim = simulate.lab_session(rng=5, directions=d[d[:, 2] > -0.4][:20])
    with pytest.warns(accelcal.AccelcalWarning):
        res = fit(accelcal.find_still(sim.recording))
    assert [(w.kind, w.fix) for w in res.warnings] == [
        ("coverage", "add still poses with -z up (within 45 degrees)")]
    sim = simulate.tumble(simulate.random_sensor("g", rng=4), tilt_deg=0.0, repeats=2, rng=4)
    with pytest.warns(accelcal.AccelcalWarning):
        res = fit(accelcal.find_still(sim.recording), model="sphere")
    assert [(w.kind, w.fix) for w in res.warnings] == [("outliers", "see `accelcal still`")]


def test_messages_name_keywords_not_flags():
    """The library's hints name its keyword arguments (the command line shows them as
    flags)."""
    sim = simulate.lab_session(rng=3)
    per = accelcal.find_still(sim.recording)
    messages = []
    for kw, cls, rule in [
        ({"temperature": True}, InsufficientDataError, r"drop temperature=True, or give"),
        ({"solver": "newton", "temperature": True}, accelcal.InputError, r"use solver='lm'$"),
        ({"gravity": 9.81}, accelcal.InputError, r"output units \(units=\.\.\.\)$"),
        ({"model": "full"}, InsufficientDataError, r"or use model='triangular' \(it fits"),
    ]:
        with pytest.raises(cls, match=rule) as err:
            fit(per, **kw)
        messages.append(str(err.value))
    assert not any("--" in m for m in messages), messages


@settings(max_examples=60, deadline=None)
@given(st.integers(5, 40), st.floats(0.0, 0.9), st.floats(0.0, 0.9), st.integers(0, 2**31))
def test_extra_scatter_is_finite_with_noiseless_periods(k, share_zero_var, share_exact, seed):
    """Periods with no sample noise (var 0), some met exactly (r 0), never make the scatter
    estimate fail (0 / 0 was NaN, and the root finder stopped)."""
    gen = np.random.default_rng(seed)
    var = gen.uniform(1e-8, 1e-6, k)
    var[gen.uniform(size=k) < share_zero_var] = 0.0
    r = gen.normal(scale=1e-3, size=k)
    r[gen.uniform(size=k) < share_exact] = 0.0
    tau2 = _extra_scatter(r, var, 4)
    assert np.isfinite(tau2) and tau2 >= 0.0


def test_a_fit_that_collapses_is_a_refusal_not_an_input_error():
    """Four labelled periods can drive the full model to a singular matrix: that is what the
    data cannot support (exit 3), not a malformed input (exit 2)."""
    m = np.array([[-0.752112, 0.634581, -0.39834], [0.335051, -0.564794, -0.748147],
                  [-0.206283, -0.7915, 0.630222], [0.216445, -0.410169, -0.908114]])
    per = still_from_points(m, units="g", n=np.full(4, 500), std=np.full((4, 3), 2e-3),
                            pose=np.array([1, 5, 3, 5]))
    with pytest.raises(InsufficientDataError, match="singular") as err:
        fit(per, model="full")
    assert err.value.reason == "singular"


def test_no_labels_hint_is_checked_with_the_temperature_terms_asked_for():
    sim = simulate.lab_session(rng=3)  # no temperature column
    per = accelcal.find_still(sim.recording)
    with pytest.raises(InsufficientDataError) as plain:
        fit(per, model="full")
    assert "or use model='triangular'" in str(plain.value)
    with pytest.raises(InsufficientDataError) as warm:
        fit(per, model="full", temperature=True)
    assert "model='triangular'" not in str(warm.value)  # it would be refused in turn


@pytest.mark.parametrize("model", ["gain", "triangular"])
def test_temperature_verdict_does_not_depend_on_the_raw_offset(model):
    """With gain drift, a raw offset of 32768 counts made gain and offset drift look alike
    (the gain drift scales the raw reading): identifiability is judged at the zero-g point,
    so g, m/s^2 and counts with any offset give one verdict and one dilution."""
    sim = simulate.lab_session(rng=8, n_poses=20, temperature=(10, 40))
    p = accelcal.find_still(sim.recording)
    seen = []
    for scale, offset, raw in [(1.0, 0.0, "g"), (9.80665, 0.0, "m/s^2"), (4096.0, 0.0, "counts"),
                               (4096.0, 32768.0, "counts")]:
        q = still_from_points(p.mean * scale + offset, units=raw, n=p.n, std=p.std * scale,
                              temperature=p.temperature)
        for units in ("g", "m/s^2"):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", accelcal.AccelcalWarning)
                res = fit(q, model=model, units=units, temperature=True)
            seen.append((res.status.value, np.array(list(res.diagnostics.dop.values()))))
    for status, dop in seen[1:]:
        assert status == seen[0][0]
        np.testing.assert_allclose(dop, seen[0][1], rtol=1e-4)
