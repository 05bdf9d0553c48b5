"""kalibr's imu.yaml from a noise report (its six keys, loaded as kalibr loads them), and
export warnings as records (Notice)."""

from __future__ import annotations

import numpy as np
import pytest

from accelcal import Calibration, InputError, InsufficientDataError, TemperatureTerms
from accelcal._errors import Notice
from accelcal.export import FORMATS, export, kalibr_noise, kalibr_noise_yaml, parse
from accelcal.model import STANDARD_GRAVITY
from accelcal.noise import characterise, simulate_noise
from accelcal.simulate import random_directions
from helpers import kalibr_load, kalibr_noise_arg


def _report(units: str = "g", gyro: dict | None = None, **axes: dict) -> dict:
    """A noise report (what `accelcal noise --json` prints) at 200 Hz, with the gyroscope's
    part (by default rad/s readings determined on every axis)."""
    if gyro is None:
        gyro = {"units": "rad/s", "axes": {a: _axis(2e-4, 3e-6) for a in "xyz"}}
    return {"units": units, "fs": 200.0, "axes": axes, "gyroscope": gyro}


def _axis(nd, rw, why: str = "", bound: float | None = None, tau: float = 81.92) -> dict:
    readings = {"random_walk": {"value": rw, "reason": why or None},
                "random_walk_bound": {"value": bound, "tau_max": tau}}
    return {"noise_density": nd, "random_walk": rw, "random_walk_bound": bound,
            "readings": readings}


def test_the_file_holds_the_worst_axis_in_si_units_and_kalibr_loads_it():
    rep = _report("g", x=_axis(1e-4, 2e-6), y=_axis(3e-4, 1e-6), z=_axis(2e-4, 5e-6))
    res = kalibr_noise_yaml(rep, rostopic="/imu")
    lines = [ln for ln in res.text.splitlines() if not ln.startswith("#")]
    assert lines == [
        'rostopic: "/imu"  # the Imu topic kalibr reads',
        "update_rate: 200.0  # Hz, the recording's sample rate",
        f"accelerometer_noise_density: {3e-4 * STANDARD_GRAVITY!r}  # m/s^2/sqrt(Hz), worst axis",
        f"accelerometer_random_walk: {5e-6 * STANDARD_GRAVITY!r}  # m/s^3/sqrt(Hz), worst axis",
        "gyroscope_noise_density: 0.0002  # rad/s/sqrt(Hz), worst axis",
        "gyroscope_random_walk: 3.0e-06  # rad/s^2/sqrt(Hz), worst axis",
    ]
    assert res.format == "kalibr" and res.warnings == () and not res.lossy
    assert res.text.startswith("# kalibr imu.yaml from `accelcal noise`")
    d = kalibr_load(res.text)
    assert (d["rostopic"], d["update_rate"]) == ("/imu", 200.0)
    # the same numbers as the full kalibr export given the report's worst axes
    full = export(Calibration(np.eye(3), np.zeros(3), units="g", raw_units="g"), "kalibr",
                  noise=kalibr_noise(rep, rostopic="/imu"))
    for line in lines:
        assert line.removesuffix(", worst axis") in full.text
    assert kalibr_load(full.text) == d


def test_the_reports_topic_and_the_default_topic():
    rep = {**_report("g", x=_axis(1e-4, 2e-6)), "rostopic": "/mavros/imu/data_raw"}
    assert kalibr_load(kalibr_noise_yaml(rep).text)["rostopic"] == "/mavros/imu/data_raw"
    assert kalibr_load(kalibr_noise_yaml(rep, rostopic="/a").text)["rostopic"] == "/a"
    del rep["rostopic"]
    res = kalibr_noise_yaml(rep)
    assert kalibr_load(res.text)["rostopic"] == "/imu0"
    assert [w.kind for w in res.warnings] == ["rostopic_default"]


def test_an_undetermined_random_walk_is_its_largest_bound_with_a_notice():
    why = "the Allan curve has no +1/2 slope"
    rep = _report("m/s^2", x=_axis(1e-3, None, why, bound=4e-5),
                  y=_axis(2e-3, None, why, bound=6e-5), z=_axis(2e-3, 1e-5))
    res = kalibr_noise_yaml(rep, rostopic="/imu")
    assert kalibr_load(res.text)["accelerometer_random_walk"] == 6e-5
    (w,) = res.warnings
    assert w.kind == "noise_bound" and w.fix
    assert w.startswith(f"accelerometer_random_walk is an upper bound, 6e-05 m/s^3/sqrt(Hz): "
                        f"the random walk could not be determined ({why}); the Allan "
                        "deviation at the longest cluster time (81.92 s) bounds it")
    k = kalibr_noise(rep)
    assert (k["random_walk"], k["random_walk_bound"], k["random_walk_bound_tau"]) == (
        1e-5, 6e-5, 81.92)
    assert k["reasons"] == {"random_walk": why}  # from the axes that did not read it


def test_a_reading_missing_on_some_axes_says_which():
    rep = _report("g", x=_axis(1e-4, 2e-6), y=_axis(None, 1e-6))
    (w,) = kalibr_noise_yaml(rep, rostopic="/imu").warnings
    assert w == "accelerometer_noise_density is the largest of the other axes: not determined on y"
    assert w.kind == "noise_partial"


def test_what_kalibr_could_not_load_and_bad_reports_are_refused():
    with pytest.raises(InsufficientDataError, match="accelerometer_noise_density cannot be "
                                                    "written"):
        kalibr_noise_yaml(_report("g", x=_axis(None, None, bound=1e-5)))
    with pytest.raises(InsufficientDataError, match="needs the gyroscope's noise too"):
        rep = _report("g", x=_axis(1e-4, 1e-6))
        del rep["gyroscope"]
        kalibr_noise_yaml(rep)
    with pytest.raises(InputError, match="raw units; kalibr needs g or m/s"):
        kalibr_noise_yaml(_report("unknown", x=_axis(1e-4, 1e-6)))
    with pytest.raises(InputError, match="not a noise report"):
        kalibr_noise({"units": "g", "axes": {}})
    with pytest.raises(InputError, match="is not a number"):
        kalibr_noise(_report("g", x=_axis("a", 1e-6), y=_axis(1.0, 1e-6)))
    with pytest.raises(InputError, match="lacks 'update_rate'"):
        kalibr_noise_yaml({**_report("g", x=_axis(1e-4, 1e-6)), "fs": None})


def test_a_real_noise_report_gives_a_file_kalibr_loads():
    """`characterise` of 10 simulated minutes (too short for K): the bound of each sensor
    is written, above the random walk of the simulation, and kalibr loads the file."""
    acc = simulate_noise(60_000, 100.0, white=1e-4, random_walk=1e-6, n_axes=3, rng=11)
    rates = simulate_noise(60_000, 100.0, white=2e-4, random_walk=1e-6, n_axes=3, rng=12)
    rep = characterise(acc, 100.0, units="g").to_dict()
    rep["gyroscope"] = characterise(rates, 100.0, units="rad/s").to_dict()
    res = kalibr_noise_yaml(rep, rostopic="/imu")
    d = kalibr_load(res.text)
    assert d["update_rate"] == 100.0
    assert d["accelerometer_noise_density"] == pytest.approx(1e-4 * STANDARD_GRAVITY, rel=0.05)
    assert d["gyroscope_noise_density"] == pytest.approx(2e-4, rel=0.05)
    assert d["accelerometer_random_walk"] > 1e-6 * STANDARD_GRAVITY
    assert d["gyroscope_random_walk"] > 1e-6
    assert sorted(w.kind for w in res.warnings) == ["noise_bound", "noise_bound"]


@pytest.mark.parametrize("fmt", [f for f in FORMATS if f != "json"])
def test_every_export_warning_is_a_notice_with_a_kind(fmt):
    temp = TemperatureTerms(20.0, np.array([1e-4, 0.0, 0.0]), np.zeros(3))
    cal = Calibration(np.array([[1.01, 0.02, 0.0], [0.01, 0.99, 0.0], [0.0, 0.0, 1.0]]),
                      np.array([0.01, 0.0, -0.02]), model="full", units="g", raw_units="g",
                      gravity=1.0, temperature=temp)
    means = Calibration(cal.matrix, cal.offset).invert(random_directions(20, rng=1))
    res = export(cal, fmt, noise=kalibr_noise_arg(random_walk=None, random_walk_bound=1e-5),
                 still_means=means if fmt == "ggir" else None)
    assert res.warnings
    for w in res.warnings:
        assert isinstance(w, Notice) and w.kind != "other", w
    assert parse(res.text, fmt).units == "g"
