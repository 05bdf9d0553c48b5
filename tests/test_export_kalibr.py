"""kalibr's noise block from a noise report, and export warnings as records (Notice)."""

from __future__ import annotations

import numpy as np
import pytest

from accelcal import Calibration, InputError, InsufficientDataError, TemperatureTerms
from accelcal._errors import Notice
from accelcal.export import FORMATS, export, kalibr_noise, kalibr_noise_yaml, parse
from accelcal.model import STANDARD_GRAVITY
from accelcal.simulate import random_directions


def _report(units: str = "g", **axes: dict) -> dict:
    return {"units": units, "axes": axes}


def _axis(nd, rw, why: str = "") -> dict:
    readings = {"random_walk": {"value": rw, "reason": why or None}}
    return {"noise_density": nd, "random_walk": rw, "readings": readings}


def test_the_noise_block_holds_the_worst_axis_in_si_units():
    rep = _report("g", x=_axis(1e-4, 2e-6), y=_axis(3e-4, 1e-6), z=_axis(2e-4, 5e-6))
    res = kalibr_noise_yaml(rep)
    lines = [ln for ln in res.text.splitlines() if not ln.startswith("#")]
    assert lines == [
        f"accelerometer_noise_density: {3e-4 * STANDARD_GRAVITY!r}  # m/s^2/sqrt(Hz), worst axis",
        f"accelerometer_random_walk: {5e-6 * STANDARD_GRAVITY!r}  # m/s^3/sqrt(Hz), worst axis",
    ]
    assert res.format == "kalibr" and res.warnings == () and not res.lossy
    assert res.text.startswith("# accelerometer noise from `accelcal noise`")
    # the same numbers as the full kalibr export given the report's worst axes
    full = export(Calibration(np.eye(3), np.zeros(3), units="g", raw_units="g"), "kalibr",
                  noise=kalibr_noise(rep))
    for line in lines:
        assert line.removesuffix(", worst axis") in full.text


def test_a_reading_no_axis_determined_is_left_out_with_a_notice():
    why = "the Allan curve has no +1/2 slope"
    rep = _report("m/s^2", x=_axis(1e-3, None, why), y=_axis(2e-3, None, why))
    res = kalibr_noise_yaml(rep)
    assert not any(ln.startswith("accelerometer_random_walk") for ln in res.text.splitlines())
    (w,) = res.warnings
    assert w == (f"accelerometer_random_walk left out: not determined on any axis ({why}); "
                 "kalibr needs it: add it by hand")
    assert isinstance(w, Notice) and w.kind == "noise_missing" and w.fix
    assert kalibr_noise(rep)["reasons"] == {"random_walk": why}


def test_a_reading_missing_on_some_axes_says_which():
    rep = _report("g", x=_axis(1e-4, 2e-6), y=_axis(None, 1e-6))
    (w,) = kalibr_noise_yaml(rep).warnings
    assert w == "accelerometer_noise_density is the largest of the other axes: not determined on y"
    assert w.kind == "noise_partial"


def test_nothing_to_write_and_bad_reports_are_refused():
    with pytest.raises(InsufficientDataError, match="nothing to write"):
        kalibr_noise_yaml(_report("g", x=_axis(None, None)))
    with pytest.raises(InputError, match="raw units; kalibr needs g or m/s"):
        kalibr_noise_yaml(_report("unknown", x=_axis(1e-4, 1e-6)))
    with pytest.raises(InputError, match="not a noise report"):
        kalibr_noise({"units": "g", "axes": {}})
    with pytest.raises(InputError, match="is not a number"):
        kalibr_noise(_report("g", x=_axis("a", 1e-6), y=_axis(1.0, 1e-6)))


@pytest.mark.parametrize("fmt", [f for f in FORMATS if f != "json"])
def test_every_export_warning_is_a_notice_with_a_kind(fmt):
    temp = TemperatureTerms(20.0, np.array([1e-4, 0.0, 0.0]), np.zeros(3))
    cal = Calibration(np.array([[1.01, 0.02, 0.0], [0.01, 0.99, 0.0], [0.0, 0.0, 1.0]]),
                      np.array([0.01, 0.0, -0.02]), model="full", units="g", raw_units="g",
                      gravity=1.0, temperature=temp)
    means = Calibration(cal.matrix, cal.offset).invert(random_directions(20, rng=1))
    res = export(cal, fmt, noise={"noise_density": 1e-4, "random_walk": None},
                 still_means=means if fmt == "ggir" else None)
    assert res.warnings
    for w in res.warnings:
        assert isinstance(w, Notice) and w.kind != "other", w
    assert parse(res.text, fmt).units == "g"
