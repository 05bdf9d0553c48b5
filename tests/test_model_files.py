"""Calibration files checked strictly: every malformed field is one `InputError` line that
names the field and the rule (or says "not a calibration file"), never a traceback and
never silently accepted; what the writer produces always reads back (DESIGN sections 6, 9)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from accelcal import Calibration, InputError, TemperatureTerms
from accelcal.model import FORMAT_NAME, FORMAT_VERSION, RAW_UNITS, UNITS, calibration_document

_EYE = [[1, 0, 0], [0, 1, 0], [0, 0, 1]]


def _doc(**fields: object) -> str:
    """A calibration file's text: identity matrix, zero offset, then `fields`."""
    return json.dumps({"matrix": _EYE, "offset": [0, 0, 0], **fields})


def _refused(text: str, *fragments: str, tmp_path: Path | None = None) -> str:
    """Refused by from_json with one line holding `fragments`; load prefixes the path."""
    with pytest.raises(InputError) as info:
        Calibration.from_json(text)
    message = str(info.value)
    assert "\n" not in message
    for fragment in fragments:
        assert fragment in message, message
    if tmp_path is not None:
        path = tmp_path / "cal.json"
        path.write_text(text)
        with pytest.raises(InputError) as loaded:
            Calibration.load(path)
        assert str(loaded.value) == f"{path}: {message}"
        assert path.read_text() == text  # the input is never modified
    return message


# -- JSON that Python cannot hold ----------------------------------------------------------


def test_an_integer_beyond_the_digit_limit_is_not_a_calibration_file(tmp_path: Path) -> None:
    text = '{"matrix": [[1, 0, 0], [0, 1, 0], [0, 0, 1]], "offset": [0, 0, ' + "1" * 5000 + "]}"
    message = _refused(text, tmp_path=tmp_path)
    assert message == "not a calibration file: its JSON holds a number with too many digits"


def test_arrays_nested_ten_thousand_deep_are_not_a_calibration_file(tmp_path: Path) -> None:
    message = _refused("[" * 10_000 + "]" * 10_000, tmp_path=tmp_path)
    assert message == "not a calibration file: its JSON is nested too deeply"


def test_a_number_too_large_for_a_float_is_refused() -> None:
    big = "1" * 400  # within the digit limit, beyond float64
    _refused('{"matrix": [[1, 0, 0], [0, 1, 0], [0, 0, ' + big + ']], "offset": [0, 0, 0]}',
             "`matrix`", "too large for a float")
    _refused(_doc()[:-1] + ', "gravity": ' + big + "}", "`gravity`", "too large for a float")


def test_a_matrix_nested_too_deep_is_refused() -> None:
    deep = "[" * 900 + "]" * 900
    _refused('{"matrix": ' + deep + ', "offset": [0, 0, 0]}', "`matrix` must be a 3x3",
             "nested too deep")


# -- gravity -------------------------------------------------------------------------------


@pytest.mark.parametrize("gravity", ["0", "-9.8", "NaN", "Infinity", "-Infinity", "true",
                                     '"9.8"', "[9.8]"])
def test_gravity_must_be_a_positive_finite_number(gravity: str, tmp_path: Path) -> None:
    text = _doc()[:-1] + f', "units": "m/s^2", "gravity": {gravity}}}'
    _refused(text, "`gravity` must be a positive number (output units)", tmp_path=tmp_path)


def test_gravity_is_checked_by_the_constructor_too() -> None:
    for bad in (0.0, -1.0, float("nan"), float("inf"), True, "1.0"):
        with pytest.raises(InputError, match="`gravity` must be a positive number"):
            Calibration(np.eye(3), np.zeros(3), units="g", gravity=bad)  # type: ignore[arg-type]
    assert Calibration(np.eye(3), np.zeros(3), gravity=np.float32(0.5)).gravity == 0.5


# -- format and version --------------------------------------------------------------------


@pytest.mark.parametrize("fmt", ["geojson", "accelcal-noise", "", None, 1])
def test_a_foreign_format_field_is_refused(fmt: object, tmp_path: Path) -> None:
    message = _refused(_doc(format=fmt), "not a calibration file: its `format` is",
                       repr(FORMAT_NAME), tmp_path=tmp_path)
    assert repr(fmt) in message


@pytest.mark.parametrize(("version", "fragment"), [
    (FORMAT_VERSION + 1, f"version {FORMAT_VERSION + 1} is newer than this accelcal reads"),
    (0, "`version` must be a whole number >= 1, got 0"),
    (1.5, "`version` must be a whole number >= 1, got 1.5"),
    (0.0, "`version` must be a whole number >= 1, got 0"),
    (True, "`version` must be a whole number >= 1, got True"),
    ("1", "`version` must be a whole number >= 1, got '1'"),
])
def test_a_version_this_code_does_not_know_is_refused(version: object, fragment: str) -> None:
    _refused(_doc(format=FORMAT_NAME, version=version), fragment)


def test_another_programs_json_is_not_a_calibration_file(tmp_path: Path) -> None:
    noise = json.dumps({"fs": 100.0, "units": "g", "axes": {"x": {}}})
    message = _refused(noise, tmp_path=tmp_path)
    assert message == "not a calibration file: lacks matrix and offset (both are required)"
    _refused("[1, 2, 3]", "not a calibration file", "JSON object", "got a list")
    _refused('"matrix"', "not a calibration file", "got a str")


def test_matrix_and_offset_alone_stay_a_valid_file() -> None:
    cal = Calibration.from_json('{"matrix": [[2, 0, 0], [0, 2, 0], [0, 0, 2]], '
                                '"offset": [0, 0, -1]}')
    np.testing.assert_array_equal(cal.matrix, 2 * np.eye(3))
    assert (cal.model, cal.units, cal.gravity, cal.raw_units) == (
        "custom", "unknown", None, "unknown")
    # and with the format written in full
    full = _doc(format=FORMAT_NAME, version=FORMAT_VERSION)
    assert Calibration.from_json(full).allclose(Calibration(np.eye(3), np.zeros(3)))


def test_null_names_mean_unknown() -> None:
    cal = Calibration.from_json(_doc(units=None, raw_units=None, model=None, gravity=None))
    assert (cal.model, cal.units, cal.gravity, cal.raw_units) == (
        "custom", "unknown", None, "unknown")


# -- matrix and offset ---------------------------------------------------------------------


@pytest.mark.parametrize(("matrix", "fragment"), [
    ([["1", 0, 0], [0, 1, 0], [0, 0, 1]], "`matrix` must hold numbers only, got '1'"),
    ([[True, 0, 0], [0, 1, 0], [0, 0, 1]], "`matrix` must hold numbers only, got True"),
    ([[1, 0, 0], [0, 1, 0], [0, 0, None]], "`matrix` must hold numbers only, got None"),
    ([[[1], 0, 0], [0, 1, 0], [0, 0, 1]], "`matrix` must hold numbers only, got [1]"),
    ([[1, 0, 0], [0, 1, 0]], "`matrix` must be a 3x3 array of numbers (three rows of three), "
                             "got shape (2, 3)"),
    ([[1, 0, 0], [0, 1, 0], [0, 1]], "got rows of unequal lengths"),
    ([1, 0, 0, 0, 1, 0, 0, 0, 1], "got shape (9,)"),
    ("identity", "`matrix` must be a 3x3 array of numbers (three rows of three), "
                 "got 'identity'"),
    ({"x": [1, 0, 0]}, "`matrix` must be a 3x3 array"),
    (1.0, "`matrix` must be a 3x3 array"),
])
def test_matrix_must_be_three_rows_of_three_numbers(matrix: object, fragment: str) -> None:
    _refused(json.dumps({"matrix": matrix, "offset": [0, 0, 0]}), fragment)


@pytest.mark.parametrize(("offset", "fragment"), [
    (["0", "0", "0"], "`offset` must hold numbers only, got '0'"),
    ([0, False, 0], "`offset` must hold numbers only, got False"),
    ("0 0 0", "`offset` must be three numbers, got '0 0 0'"),
    ([0, 0], "`offset` must be three numbers, got shape (2,)"),
    ([[0, 0, 0]], "`offset` must be three numbers, got shape (1, 3)"),
    ([], "`offset` must be three numbers, got shape (0,)"),
])
def test_offset_must_be_three_numbers(offset: object, fragment: str) -> None:
    _refused(json.dumps({"matrix": _EYE, "offset": offset}), fragment)


@pytest.mark.parametrize("value", ["NaN", "Infinity", "-Infinity"])
def test_non_finite_values_are_refused_everywhere(value: str) -> None:
    m = f'[[1, 0, 0], [0, {value}, 0], [0, 0, 1]]'
    _refused('{"matrix": ' + m + ', "offset": [0, 0, 0]}', "`matrix` holds a NaN or infinite")
    _refused('{"matrix": [[1, 0, 0], [0, 1, 0], [0, 0, 1]], "offset": [0, 0, ' + value + "]}",
             "`offset` holds a NaN or infinite")
    temp = '{"t0": 20, "offset_tc": [0, ' + value + ", 0]}"
    _refused(_doc()[:-1] + ', "temperature": ' + temp + "}",
             "`temperature.offset_tc` holds a NaN or infinite")
    _refused(_doc()[:-1] + ', "temperature": {"t0": ' + value + "}}",
             "`temperature.t0` must be a finite number (degC)")


def test_numpy_inputs_of_other_kinds_are_refused() -> None:
    with pytest.raises(InputError, match="`matrix` must hold numbers only, got an array of bool"):
        Calibration(np.eye(3, dtype=bool), np.zeros(3))
    with pytest.raises(InputError, match="`offset` must hold numbers only, got an array of <U1"):
        Calibration(np.eye(3), np.array(["0", "0", "0"]))
    cal = Calibration(np.eye(3, dtype=np.int64) * 2, np.zeros(3, dtype=np.float32))
    assert cal.matrix.dtype == cal.offset.dtype == np.float64


# -- invertibility -------------------------------------------------------------------------


@pytest.mark.parametrize("scale", [1e-320, 1e-300, 1e-13, 1e13, 1e300])
def test_a_matrix_outside_the_float_range_is_refused(scale: float) -> None:
    """A multiple of the identity has condition number 1, whatever its scale; a scale far
    from any sensor's has an inverse (or applied values) beyond float64."""
    with pytest.raises(InputError, match=r"`matrix` gains .* lie outside 1e-12\.\.1e\+12"):
        Calibration(scale * np.eye(3), np.zeros(3))
    text = json.dumps({"matrix": (scale * np.eye(3)).tolist(), "offset": [0, 0, 0]})
    _refused(text, "`matrix` gains", "outside")


def test_gains_of_real_sensors_pass() -> None:
    # 16-bit counts of a +-2 g part to m/s^2 (6e-4), g to m/s^2 (9.8), a 24-bit ADC (1e-7)
    for gain in (9.80665 / 16384, 9.80665, 1.2e-7):
        cal = Calibration(gain * np.eye(3), np.zeros(3))
        np.testing.assert_allclose(cal.invert(cal.apply(np.ones((1, 3)))), np.ones((1, 3)))


def test_ill_conditioned_matrix_is_singular() -> None:
    with pytest.raises(InputError, match=r"singular .*condition number above 1e\+12"):
        Calibration(np.diag([1.0, 1.0, 1e-13 * 1.0]) + 0.0, np.zeros(3))


# -- names ---------------------------------------------------------------------------------


@pytest.mark.parametrize(("field", "allowed"), [("units", UNITS), ("raw_units", RAW_UNITS)])
@pytest.mark.parametrize("value", ["mg", "G", "m/s2", "volts", 9.8, True, ["g"]])
def test_unit_names_must_be_known(field: str, allowed: tuple[str, ...], value: object) -> None:
    names = ", ".join(repr(a) for a in allowed)
    _refused(_doc(**{field: value}), f"`{field}` must be one of {names}, got {value!r}")


@pytest.mark.parametrize("units", UNITS)
@pytest.mark.parametrize("raw_units", RAW_UNITS)
def test_every_known_unit_name_reads_back(units: str, raw_units: str) -> None:
    cal = Calibration.from_json(_doc(units=units, raw_units=raw_units, gravity=0.99))
    assert (cal.units, cal.raw_units) == (units, raw_units)
    assert Calibration.from_json(cal.to_json()).raw_units == raw_units


def test_model_name_must_be_known() -> None:
    _refused(_doc(model="cubic"), "`model` must be one of 'sphere', 'gain', 'triangular', "
                                  "'full', 'custom', got 'cubic'")
    _refused(_doc(model=5), "`model` must be one of", "got 5")


def test_temperature_block_must_be_an_object_with_t0() -> None:
    _refused(_doc(temperature=[20, 0, 0]), "`temperature` must be null or an object with t0")
    _refused(_doc(temperature={"offset_tc": [0, 0, 0]}), "`temperature.t0` is missing")
    _refused(_doc(temperature={"t0": "20"}), "`temperature.t0` must be a finite number (degC)")
    _refused(_doc(temperature={"t0": 20, "gain_tc": [0, 0, True]}),
             "`temperature.gain_tc` must hold numbers only, got True")
    with pytest.raises(InputError, match="`temperature` must be a TemperatureTerms"):
        Calibration(np.eye(3), np.zeros(3), temperature={"t0": 20})  # type: ignore[arg-type]


# -- the writer's files always read back, never with NaN -----------------------------------

_finite = st.floats(-1e3, 1e3, allow_nan=False, allow_infinity=False)


@settings(max_examples=40, deadline=None)
@given(diag=st.lists(st.floats(1e-5, 1e5), min_size=3, max_size=3),  # condition < 1e12
       off=st.lists(_finite, min_size=3, max_size=3),
       t0=st.one_of(st.none(), _finite),
       units=st.sampled_from(UNITS), raw_units=st.sampled_from(RAW_UNITS),
       gravity=st.one_of(st.none(), st.floats(1e-3, 1e3)))
def test_every_valid_calibration_round_trips_as_strict_json(
    diag: list[float], off: list[float], t0: float | None, units: str, raw_units: str,
    gravity: float | None,
) -> None:
    temp = None if t0 is None else TemperatureTerms(t0, np.array(off) * 1e-3)
    cal = Calibration(np.diag(diag), np.array(off), model="gain", units=units,
                      gravity=gravity, raw_units=raw_units, temperature=temp)
    text = cal.to_json()
    json.loads(text, parse_constant=lambda c: pytest.fail(f"{c} in the file"))
    back = Calibration.from_json(text)
    np.testing.assert_array_equal(back.matrix, cal.matrix)
    np.testing.assert_array_equal(back.offset, cal.offset)
    expected_g = gravity if gravity is not None or units == "unknown" else (
        1.0 if units == "g" else 9.80665)
    assert (back.units, back.raw_units, back.gravity) == (units, raw_units, expected_g)


def test_calibration_document_is_the_json_object() -> None:
    d = calibration_document(_doc(still={"mean": [[0, 0, 1]]}))
    assert d["still"] == {"mean": [[0, 0, 1]]}
    with pytest.raises(InputError, match=r"^not a calibration file: not valid JSON"):
        calibration_document("{matrix")


@pytest.mark.parametrize(("field", "value"), [("units", ""), ("raw_units", ""), ("model", ""),
                                              ("model", 0), ("units", [])])
def test_empty_names_are_refused_not_taken_for_the_default(field: str, value: object) -> None:
    _refused(_doc(**{field: value}), f"`{field}` must be one of", f"got {value!r}")


def test_text_must_be_a_str() -> None:
    with pytest.raises(InputError, match="text must be a str, got NoneType"):
        Calibration.from_json(None)  # type: ignore[arg-type]


def test_a_whole_float_version_reads_as_that_version() -> None:
    doc = '{"matrix": [[1, 0, 0], [0, 1, 0], [0, 0, 1]], "offset": [0, 0, 0], "version": 1.0}'
    assert Calibration.from_json(doc).allclose(Calibration(np.eye(3), np.zeros(3)))
    with pytest.raises(InputError, match=r"whole number >= 1, got 1\.5"):
        Calibration.from_json(doc.replace("1.0}", "1.5}"))
