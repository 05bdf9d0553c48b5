"""Tests of `accelcal.export`.

Round trips for every format on random well-conditioned calibrations; the per-axis formats'
stated loss against the loss of the firmware's own equation applied to the file; imu_tk's file
read the way ``CalibratedTriad_::load`` reads it; refusals; and the C header compiled and run.
"""

from __future__ import annotations

import dataclasses
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from accelcal import Calibration, InputError, InsufficientDataError, TemperatureTerms
from accelcal.export import FORMATS, ExportResult, export, parse
from accelcal.model import STANDARD_GRAVITY
from accelcal.simulate import random_directions
from helpers import kalibr_load, kalibr_noise_arg

RAW_PER_G = {"g": 1.0, "m/s^2": STANDARD_GRAVITY, "counts": 4096.0}
OUT_PER_G = {"g": 1.0, "m/s^2": STANDARD_GRAVITY}
SI = {"g": STANDARD_GRAVITY, "m/s^2": 1.0}


# -- helpers -------------------------------------------------------------------------------
def make_cal(
    *,
    units: str = "g",
    raw_units: str = "g",
    gains: tuple[float, float, float] = (1.0, 1.0, 1.0),
    cross: tuple[float, ...] = (0.0,) * 6,
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0),
    temperature: TemperatureTerms | None = None,
) -> Calibration:
    """M = (out/raw per g) diag(gains) (I + E): E's upper triangle from cross[:3], lower [3:]."""
    e = np.zeros((3, 3))
    e[np.triu_indices(3, 1)] = cross[:3]
    e[np.tril_indices(3, -1)] = cross[3:]
    m = OUT_PER_G[units] / RAW_PER_G[raw_units] * np.diag(gains) @ (np.eye(3) + e)
    model = "gain" if not any(cross) else ("triangular" if not any(cross[3:]) else "full")
    return Calibration(
        m,
        OUT_PER_G[units] * np.asarray(offset),
        model=model,
        units=units,
        gravity=OUT_PER_G[units],
        raw_units=raw_units,
        temperature=temperature,
    )


def sphere(n: int, rng: np.random.Generator | None = None) -> np.ndarray:
    """(n, 3) unit vectors: random when `rng` is given, else a Fibonacci lattice."""
    if rng is not None:
        v = rng.standard_normal((n, 3))
        return v / np.linalg.norm(v, axis=1, keepdims=True)
    i = np.arange(n) + 0.5
    z = 1 - 2 * i / n
    phi = np.pi * (3 - np.sqrt(5)) * i
    r = np.sqrt(1 - z * z)
    return np.column_stack([r * np.cos(phi), r * np.sin(phi), z])


def still_means(cal: Calibration, n: int = 24, seed: int = 1) -> np.ndarray:
    """Raw means of `n` still periods in random orientations (plain matrix and offset)."""
    plain = Calibration(cal.matrix, cal.offset)
    return plain.invert(cal.gravity * sphere(n, np.random.default_rng(seed)))


def norm_rms_mg(cal: Calibration, f_other: np.ndarray, raw: np.ndarray) -> float:
    d = np.linalg.norm(f_other, axis=1) - np.linalg.norm(cal.apply(raw), axis=1)
    return float(np.sqrt(np.mean(d**2))) * 1000.0 / OUT_PER_G[cal.units]


def firmware_apply(text: str, fmt: str, cal: Calibration, raw: np.ndarray) -> np.ndarray:
    """The firmware's own correction (raw_fw - offset) * scale, read from the file's lines."""
    if fmt == "ardupilot":
        params = dict(
            line.split(",") for line in text.splitlines() if line and not line.startswith("#")
        )
        names = [f"INS_ACCOFFS_{a}" for a in "XYZ"], [f"INS_ACCSCAL_{a}" for a in "XYZ"]
    else:
        params = {
            line.split("\t")[2]: line.split("\t")[3]
            for line in text.splitlines()
            if line and not line.startswith("#")
        }
        names = [f"CAL_ACC0_{a}OFF" for a in "XYZ"], [f"CAL_ACC0_{a}SCALE" for a in "XYZ"]
    offset = np.array([float(params[n]) for n in names[0]], dtype=np.float32)
    scale = np.array([float(params[n]) for n in names[1]], dtype=np.float32)
    raw_fw = raw * SI[cal.raw_units]  # what the driver reports, m/s^2
    corrected = (raw_fw - offset.astype(float)) * scale.astype(float)  # m/s^2
    return corrected / SI[cal.units]


def imu_tk_apply(text: str, raw: np.ndarray) -> np.ndarray:
    """imu_tk's load (21 numbers, row-major) and unbiasNormalize, T K (X - b)."""
    numbers = [float(t) for t in text.split()[:21]]
    t = np.reshape(numbers[:9], (3, 3))
    k = np.reshape(numbers[9:18], (3, 3))
    b = np.array(numbers[18:21])
    return (raw - b) @ (t @ k).T


# -- strategies ----------------------------------------------------------------------------
small = st.floats(-0.05, 0.05, allow_nan=False)
gain = st.floats(0.8, 1.25, allow_nan=False)
off = st.floats(-0.2, 0.2, allow_nan=False)


@st.composite
def calibrations(draw: st.DrawFn, *, shape: str = "any", firmware: bool = False) -> Calibration:
    """Well-conditioned calibrations (cross terms <= 0.05, gains 0.8..1.25, |B| <= 0.2 g)."""
    raw_units = draw(st.sampled_from(["g", "m/s^2"] if firmware else ["g", "m/s^2", "counts"]))
    units = draw(st.sampled_from(["g", "m/s^2"]))
    signs = draw(st.tuples(*[st.sampled_from([1.0, -1.0])] * 3)) if not firmware else (1, 1, 1)
    gains = tuple(s * g for s, g in zip(signs, draw(st.tuples(gain, gain, gain)), strict=True))
    if shape == "diagonal":
        cross: tuple[float, ...] = (0.0,) * 6
    elif shape == "triangular":
        cross = (*draw(st.tuples(small, small, small)), 0.0, 0.0, 0.0)
    else:
        cross = draw(st.tuples(*[small] * 6))
    return make_cal(
        units=units,
        raw_units=raw_units,
        gains=gains,
        cross=cross,
        offset=draw(st.tuples(off, off, off)),
    )


def assert_same_output(back: Calibration, cal: Calibration, raw: np.ndarray) -> None:
    """Same calibrated values within float32 precision (1e-6 of gravity)."""
    np.testing.assert_allclose(back.apply(raw), cal.apply(raw), rtol=0, atol=1e-6 * cal.gravity)


# -- round trips ---------------------------------------------------------------------------
def test_formats_listed() -> None:
    assert FORMATS == ("c", "ardupilot", "px4", "kalibr", "imu_tk", "ggir", "json")


@pytest.mark.parametrize("fmt", ["c", "kalibr", "imu_tk", "json"])
@settings(max_examples=40, deadline=None)
@given(cal=calibrations())
def test_exact_formats_round_trip(fmt: str, cal: Calibration) -> None:
    res = export(cal, fmt, noise=kalibr_noise_arg() if fmt == "kalibr" else None)
    assert isinstance(res, ExportResult) and res.format == fmt
    assert not res.lossy and res.loss_mg is None
    back = parse(res.text, fmt)
    assert_same_output(back, cal, still_means(cal))
    assert (back.units, back.raw_units, back.model, back.gravity) == (
        cal.units,
        cal.raw_units,
        cal.model,
        cal.gravity,
    )


@pytest.mark.parametrize("fmt", ["ardupilot", "px4"])
@settings(max_examples=40, deadline=None)
@given(cal=calibrations(shape="diagonal", firmware=True))
def test_per_axis_formats_are_exact_for_diagonal_matrices(fmt: str, cal: Calibration) -> None:
    res = export(cal, fmt)
    assert not res.lossy and res.loss_mg is None
    raw = still_means(cal)
    assert_same_output(parse(res.text, fmt), cal, raw)
    # the firmware's own equation on the file gives the same values
    np.testing.assert_allclose(
        firmware_apply(res.text, fmt, cal, raw), cal.apply(raw), atol=1e-6 * cal.gravity
    )


@pytest.mark.parametrize("fmt", ["ardupilot", "px4"])
@settings(max_examples=40, deadline=None)
@given(cal=calibrations(shape="triangular", firmware=True))
def test_stated_loss_equals_measured_loss(fmt: str, cal: Calibration) -> None:
    means = still_means(cal)
    res = export(cal, fmt, still_means=means)
    m = cal.matrix
    off = np.abs(m - np.diag(np.diag(m)))
    if np.all(off <= 1e-9 * np.linalg.norm(m, axis=0)):  # each term against its column
        assert not res.lossy and res.loss_mg is None  # cross terms below float32 resolution
        return
    assert res.lossy and res.loss_mg is not None
    assert (
        "cross-axis terms" in res.warnings[0] and "24 given still-period means" in res.warnings[0]
    )
    assert f"norm error {res.loss_mg:.3g} mg RMS" in res.text.replace("\n#  ", "")
    measured = norm_rms_mg(cal, firmware_apply(res.text, fmt, cal, means), means)
    assert measured == pytest.approx(res.loss_mg, rel=1e-4, abs=1e-3)  # float32: 1 ug
    measured_parsed = norm_rms_mg(cal, parse(res.text, fmt).apply(means), means)
    assert measured_parsed == pytest.approx(res.loss_mg, rel=1e-9, abs=1e-9)


def test_loss_without_still_means_is_a_sphere_estimate() -> None:
    cal = make_cal(units="m/s^2", raw_units="g", cross=(0.02, -0.01, 0.015, 0, 0, 0))
    res = export(cal, "ardupilot")
    assert res.lossy and res.loss_mg is not None and "orientations spread" in res.warnings[0]
    raw = Calibration(cal.matrix, cal.offset).invert(
        cal.gravity * sphere(4000, np.random.default_rng(7))
    )
    measured = norm_rms_mg(cal, firmware_apply(res.text, "ardupilot", cal, raw), raw)
    assert measured == pytest.approx(res.loss_mg, rel=0.1)


def test_per_axis_keeps_centre_and_axis_gains() -> None:
    """Offset = centre (raw reading at zero force), scale = column norm with its sign."""
    cal = make_cal(gains=(1.02, -0.97, 1.01), cross=(0.03, 0, 0, 0, 0, 0), offset=(0.05, 0, 0))
    back = parse(export(cal, "px4").text, "px4")
    np.testing.assert_allclose(back.centre, cal.centre, rtol=1e-6)
    np.testing.assert_allclose(
        np.diag(back.matrix),
        np.sign(np.diag(cal.matrix)) * np.linalg.norm(cal.matrix, axis=0),
        rtol=1e-6,
    )


def test_c_header_holds_float32_values() -> None:
    cal = make_cal(raw_units="counts", cross=(0.01, 0.02, -0.03, 0, 0, 0), offset=(0.1, 0, 0))
    res = export(cal, "c")
    back = parse(res.text, "c")
    np.testing.assert_array_equal(back.matrix, cal.matrix.astype(np.float32))
    np.testing.assert_array_equal(back.offset, cal.offset.astype(np.float32))
    for word in (
        "#ifndef ACCELCAL_CALIBRATION_H",
        "static const float ACCELCAL_MATRIX[3][3]",
        "static inline void accelcal_apply(const float raw[3], float out[3])",
        "AFTER the matrix",
        "raw in counts, output in g",
        "model: triangular",
    ):
        assert word in res.text


def test_imu_tk_file_read_the_imu_tk_way() -> None:
    cal = make_cal(
        raw_units="counts",
        units="m/s^2",
        cross=(0.01, -0.02, 0.03, 0, 0, 0),
        gains=(1.01, 0.99, 1.02),
        offset=(0.05, -0.1, 0.02),
    )
    res = export(cal, "imu_tk")
    numbers = [float(t) for t in res.text.split()[:21]]
    t = np.reshape(numbers[:9], (3, 3))
    assert np.allclose(np.diag(t), 1) and np.allclose(np.tril(t, -1), 0)
    np.testing.assert_allclose(numbers[18:], cal.centre)  # bias in raw units
    raw = still_means(cal)
    np.testing.assert_allclose(imu_tk_apply(res.text, raw), cal.apply(raw), atol=1e-9)
    assert res.warnings == ()


def test_imu_tk_full_matrix_is_written_in_full_with_a_warning() -> None:
    cal = make_cal(cross=(0.01, 0.02, 0.03, -0.02, 0.01, 0.04))
    res = export(cal, "imu_tk")
    assert any("not upper-triangular" in w for w in res.warnings)
    raw = still_means(cal)
    np.testing.assert_allclose(imu_tk_apply(res.text, raw), cal.apply(raw), atol=1e-9)


def test_kalibr_noise_is_converted_to_si_and_kalibr_loads_it() -> None:
    cal = make_cal(units="g")
    noise = kalibr_noise_arg(units="g", noise_density=100e-6, random_walk=2e-6,
                             update_rate=250.0, rostopic="/vi_sensor/imu")
    res = export(cal, "kalibr", noise=noise)
    d = kalibr_load(res.text)
    assert d["rostopic"] == "/vi_sensor/imu" and d["update_rate"] == 250.0
    assert d["accelerometer_noise_density"] == pytest.approx(100e-6 * STANDARD_GRAVITY)
    assert d["accelerometer_random_walk"] == pytest.approx(2e-6 * STANDARD_GRAVITY)
    assert d["gyroscope_noise_density"] == 2e-4 and d["gyroscope_random_walk"] == 3e-6
    assert d["accelerometer_discrete"] == pytest.approx(100e-6 * STANDARD_GRAVITY * 250**0.5)
    assert [w.kind for w in res.warnings] == ["calibration_not_applied"]
    res = export(cal, "kalibr", noise=kalibr_noise_arg(units="m/s^2", noise_density=1e-3))
    assert kalibr_load(res.text)["accelerometer_noise_density"] == pytest.approx(1e-3)


def test_kalibr_without_noise_or_a_topic() -> None:
    """No noise: refused (kalibr loads no file without it); no topic: /imu0, with a warning."""
    with pytest.raises(InsufficientDataError, match=r"^kalibr's imu.yaml needs the IMU's "
                       r"noise .* and none was given: run `accelcal noise --json`"):
        export(make_cal(), "kalibr")
    res = export(make_cal(), "kalibr", noise=kalibr_noise_arg())
    assert kalibr_load(res.text)["rostopic"] == "/imu0"
    (w,) = [w for w in res.warnings if w.kind == "rostopic_default"]
    assert "give rostopic=... the Imu topic kalibr reads" in w and f"WARNING: {w[:40]}" in res.text


def test_every_export_states_its_convention() -> None:
    cal = make_cal(cross=(0.01, 0, 0, 0, 0, 0))
    u = random_directions(30, rng=0)  # GGIR's form is refitted on still periods
    means = np.linalg.solve(cal.matrix, (u * cal.gravity - cal.offset).T).T
    for fmt in FORMATS:
        text = export(cal, fmt, noise=kalibr_noise_arg() if fmt == "kalibr" else None,
                      still_means=means if fmt == "ggir" else None).text
        assert re.search(r"convention", text), fmt
        if fmt != "json":
            assert re.search(r"(BEFORE|AFTER) the", text), fmt


def test_result_is_frozen() -> None:
    res = export(make_cal(), "json")
    with pytest.raises(dataclasses.FrozenInstanceError):
        res.text = ""  # type: ignore[misc]


def test_parse_reads_a_whole_parameter_dump_without_meta() -> None:
    text = (
        "#NOTE: 1.1.2024\nFRAME_CLASS,1\nINS_ACCOFFS_X,0.5\nINS_ACCOFFS_Y,-0.25\n"
        "INS_ACCOFFS_Z,0.0\nINS_ACCSCAL_X,1.01\nINS_ACCSCAL_Y,0.99\nINS_ACCSCAL_Z,1.0\n"
    )
    cal = parse(text, "ardupilot")
    assert (cal.units, cal.raw_units) == ("m/s^2", "m/s^2")
    np.testing.assert_allclose(cal.apply(np.array([[0.5, -0.25, 9.8]])), [[0, 0, 9.8]])


# -- temperature ---------------------------------------------------------------------------
TEMP = TemperatureTerms(25.0, np.array([1e-4, -2e-4, 3e-4]), np.array([1e-5, 0.0, -2e-5]))


@pytest.mark.parametrize("fmt", ["json", "c", "kalibr"])
def test_temperature_kept(fmt: str) -> None:
    cal = make_cal(cross=(0.01, 0, 0.02, 0, 0, 0), temperature=TEMP)
    res = export(cal, fmt, noise=kalibr_noise_arg() if fmt == "kalibr" else None)
    assert not res.lossy
    back = parse(res.text, fmt)
    raw = still_means(cal)
    temps = np.linspace(-10, 60, len(raw))
    np.testing.assert_allclose(back.apply(raw, temps), cal.apply(raw, temps), atol=1e-6)


@pytest.mark.parametrize("fmt", ["ardupilot", "px4", "imu_tk"])
def test_temperature_dropped_with_a_warning(fmt: str) -> None:
    cal = make_cal(temperature=TEMP)
    res = export(cal, fmt)
    assert res.lossy and res.loss_mg is None
    assert any("temperature terms dropped" in w for w in res.warnings)
    assert "temperature terms dropped" in res.text
    back = parse(res.text, fmt)
    assert back.temperature is None
    raw = still_means(cal)
    at_t0 = cal.apply(raw, np.full(len(raw), TEMP.t0))
    np.testing.assert_allclose(back.apply(raw), at_t0, atol=1e-6 * cal.gravity)


# -- refusals ------------------------------------------------------------------------------
def one_line_error(call, *fragments: str) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(InputError) as info:
        call()
    message = str(info.value)
    assert "\n" not in message
    for fragment in fragments:
        assert fragment in message, message


@pytest.mark.parametrize("fmt", ["ardupilot", "px4"])
def test_firmware_refuses_counts_and_unknown_units(fmt: str) -> None:
    one_line_error(lambda: export(make_cal(raw_units="counts"), fmt), "counts", "g or m/s^2")
    unknown = Calibration(np.eye(3), np.zeros(3))
    one_line_error(lambda: export(unknown, fmt), "'unknown'", "g or m/s^2")
    raw_g = dataclasses.replace(make_cal(), units="unknown")
    one_line_error(lambda: export(raw_g, fmt), "units", "units='g'")


def test_firmware_refuses_a_rotated_calibration() -> None:
    c, s = np.cos(np.radians(90)), np.sin(np.radians(90))
    rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    cal = Calibration(rot, np.zeros(3), units="g", raw_units="g")
    one_line_error(lambda: export(cal, "ardupilot"), "90 deg", "canonical")
    # its canonical form exports fine
    assert export(cal.canonical(), "ardupilot").loss_mg is None


def test_imu_tk_refuses_a_zero_gain() -> None:
    perm = np.array([[0.0, 1, 0], [1, 0, 0], [0, 0, 1]])
    one_line_error(lambda: export(Calibration(perm, np.zeros(3)), "imu_tk"), "non-zero gain")


def test_bad_arguments_are_refused() -> None:
    cal = make_cal()
    one_line_error(lambda: export(cal, "matlab"), "`fmt` must be one of", "imu_tk")
    one_line_error(lambda: export(cal, "px4", still_means=np.zeros((4, 2))), "(k, 3)")
    one_line_error(lambda: export(cal, "px4", still_means=[[np.nan, 0, 1]]), "NaN")
    one_line_error(lambda: export(cal, "kalibr", noise={"random_walk": 1.0}), "noise_density")
    one_line_error(
        lambda: export(cal, "kalibr", noise={"noise_density": -1, "random_walk": 0}),
        "must be a positive finite number, or None (kalibr refuses 0), got -1.0"
    )
    one_line_error(lambda: export(cal, "kalibr", noise=kalibr_noise_arg(random_walk=0)),
                   "`noise['random_walk']` must be a positive")
    one_line_error(lambda: export(cal, "kalibr", noise=kalibr_noise_arg(update_rate=None)),
                   "`noise` lacks 'update_rate'")
    one_line_error(lambda: export(cal, "kalibr", noise=kalibr_noise_arg(update_rate=-5)),
                   "`noise['update_rate']` must be a positive")
    for topic in ("", "a\nb: 1", 3):
        one_line_error(lambda t=topic: export(cal, "kalibr", noise=kalibr_noise_arg(rostopic=t)),
                       "`noise['rostopic']` must be a ROS topic name")
    one_line_error(
        lambda: export(cal, "kalibr", noise={"noise_density": 1, "random_walk": 0, "x": 1}),
        "unknown keys",
    )
    unknown = dataclasses.replace(cal, units="unknown")
    one_line_error(
        lambda: export(unknown, "kalibr", noise={"noise_density": 1, "random_walk": 0}), "units"
    )
    one_line_error(lambda: export("cal", "json"), "Calibration")  # type: ignore[arg-type]


def test_noise_for_other_formats_is_ignored_with_a_warning() -> None:
    res = export(make_cal(), "c", noise={"noise_density": 1.0, "random_walk": 0.0})
    assert res.warnings == ("`noise` is written only by the kalibr format; ignored",)


def test_parse_refuses_broken_files() -> None:
    good = export(make_cal(), "ardupilot").text
    broken = "\n".join(line for line in good.splitlines() if "ACCSCAL_Z" not in line)
    one_line_error(lambda: parse(broken, "ardupilot"), "INS_ACCSCAL_Z")
    one_line_error(lambda: parse("INS_ACCOFFS_X,abc\n", "ardupilot"), "non-numeric")
    one_line_error(lambda: parse("1\t1\tCAL_ACC0_XOFF\n", "px4"), "5 tab-separated")
    one_line_error(lambda: parse("1 0 0\n0 1 0\n", "imu_tk"), "21 numbers")
    one_line_error(lambda: parse("accelerometer_noise_density: 0.1\n", "kalibr"), "matrix")
    one_line_error(lambda: parse("static const float X[3] = {1, 2, 3};", "c"), "ACCELCAL_MATRIX")
    one_line_error(lambda: parse("{}", "json"), "matrix")


# -- the C header, compiled ----------------------------------------------------------------
MAIN_C = """\
#include <stdio.h>
#include "calibration.h"

int main(void)
{
    float raw[3], out[3], t;
    while (scanf("%f %f %f %f", &raw[0], &raw[1], &raw[2], &t) == 4) {
        APPLY;
        printf("%.9g %.9g %.9g", out[0], out[1], out[2]);
        APPLY_IN_PLACE;
        printf(" %.9g %.9g %.9g\\n", raw[0], raw[1], raw[2]);
    }
    return 0;
}
"""


def compile_and_run(header: str, raw: np.ndarray, temps: np.ndarray, tmp: Path, temp: bool):
    cc = shutil.which("cc")
    if cc is None:
        pytest.skip("no C compiler (cc) on PATH")
    (tmp / "calibration.h").write_text(header)
    if temp:
        apply, in_place = "accelcal_apply_temp(raw, t, out)", "accelcal_apply_temp(raw, t, raw)"
    else:
        apply, in_place = "accelcal_apply(raw, out); (void)t", "accelcal_apply(raw, raw)"
    main = MAIN_C.replace("APPLY_IN_PLACE", in_place).replace("APPLY", apply)
    (tmp / "main.c").write_text(main)
    flags = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-O2"]
    subprocess.run([cc, *flags, "main.c", "-o", "main"], cwd=tmp, check=True, capture_output=True)
    lines = "".join(
        f"{float(a):.9g} {float(b):.9g} {float(c):.9g} {float(t):.9g}\n"
        for (a, b, c), t in zip(raw.astype(np.float32), temps.astype(np.float32), strict=True)
    )
    run = subprocess.run(
        [str(tmp / "main")], input=lines, capture_output=True, text=True, check=True
    )
    return np.loadtxt(run.stdout.splitlines(), ndmin=2)


@pytest.mark.parametrize("raw_units", ["counts", "g", "m/s^2"])
def test_c_header_compiles_and_matches_apply(raw_units: str, tmp_path: Path) -> None:
    cal = make_cal(
        raw_units=raw_units,
        units="m/s^2",
        gains=(1.02, -0.98, 1.01),
        cross=(0.01, -0.02, 0.03, 0, 0, 0),
        offset=(0.05, -0.1, 0.02),
    )
    raw = still_means(cal, n=50)
    raw32 = raw.astype(np.float32).astype(float)
    out = compile_and_run(export(cal, "c").text, raw, np.zeros(len(raw)), tmp_path, temp=False)
    expected = cal.apply(raw32)
    scale = np.linalg.norm(expected, axis=1, keepdims=True)
    assert np.all(np.abs(out[:, :3] - expected) <= 1e-6 * scale)
    np.testing.assert_array_equal(out[:, 3:], out[:, :3])  # in place gives the same


def test_c_header_with_temperature_compiles_and_matches_apply(tmp_path: Path) -> None:
    cal = make_cal(raw_units="counts", cross=(0.01, 0.0, 0.02, 0, 0, 0), temperature=TEMP)
    raw = still_means(cal, n=50)
    temps = np.linspace(-20, 70, len(raw))
    out = compile_and_run(export(cal, "c").text, raw, temps, tmp_path, temp=True)
    expected = cal.apply(raw.astype(np.float32).astype(float), temps.astype(np.float32))
    scale = np.linalg.norm(expected, axis=1, keepdims=True)
    assert np.all(np.abs(out[:, :3] - expected) <= 1e-6 * scale)
    np.testing.assert_array_equal(out[:, 3:], out[:, :3])


# -- exports never invent a value ----------------------------------------------------------
def test_kalibr_writes_the_bound_of_an_undetermined_random_walk() -> None:
    """A random walk the recording cannot show: its upper bound, said in the line's
    comment and a warning; kalibr loads the file."""
    cal = make_cal(units="g")
    why = "no range of at least two cluster times where the slope is +0.5"
    noise = kalibr_noise_arg(random_walk=None, random_walk_bound=4e-5,
                             random_walk_bound_tau=81.92, reasons={"random_walk": why})
    res = export(cal, "kalibr", noise=noise)
    d = kalibr_load(res.text)
    assert d["accelerometer_random_walk"] == pytest.approx(4e-5 * STANDARD_GRAVITY, rel=1e-15)
    (line,) = [ln for ln in res.text.splitlines() if ln.startswith("accelerometer_random_walk")]
    assert line.endswith("# m/s^3/sqrt(Hz), upper bound (not determined): sigma95(tau) * "
                         "sqrt(3 / tau) at tau_max (81.92 s)")
    (w,) = [w for w in res.warnings if w.kind == "noise_bound"]
    assert w.startswith(f"accelerometer_random_walk is an upper bound, 0.000392 m/s^3/sqrt(Hz): "
                        f"the random walk could not be determined ({why}); the Allan deviation "
                        "at the longest cluster time (81.92 s) bounds it")
    assert parse(res.text, "kalibr").allclose(cal)  # the calibration comments still read back
    # a determined reading above the bound of another axis is the one written
    res = export(cal, "kalibr", noise=kalibr_noise_arg(random_walk=1e-4, random_walk_bound=4e-5))
    assert kalibr_load(res.text)["accelerometer_random_walk"] == pytest.approx(
        1e-4 * STANDARD_GRAVITY)
    assert not any(w.kind == "noise_bound" for w in res.warnings)


@pytest.mark.parametrize(("noise", "message"), [
    (kalibr_noise_arg(noise_density=None, reasons={"noise_density": "a constant signal"}),
     "accelerometer_noise_density cannot be written: the noise analysis could not determine "
     "it (a constant signal); kalibr cannot load imu.yaml without it"),
    (kalibr_noise_arg(random_walk=None),
     "accelerometer_random_walk cannot be written: the noise analysis could not determine it "
     "(the recording is too short or its Allan curve has no such slope) and gives no upper "
     "bound for it"),
    (kalibr_noise_arg(gyroscope=None),
     "kalibr's imu.yaml needs the gyroscope's noise too (gyroscope_noise_density, "
     "gyroscope_random_walk) and the noise given has none (an accelerometer-only analysis)"),
    (kalibr_noise_arg(gyroscope={"noise_density": None, "random_walk": None, "units": "rad/s",
                                 "reasons": {"noise_density": "raw counts"}}),
     "gyroscope_noise_density cannot be written: the noise analysis could not determine it "
     "(raw counts)"),
])
def test_kalibr_refuses_a_file_kalibr_could_not_load(noise: dict, message: str) -> None:
    with pytest.raises(InsufficientDataError) as info:
        export(make_cal(), "kalibr", noise=noise)
    assert str(info.value).startswith(message) and "\n" not in str(info.value)


def test_kalibr_refuses_bad_noise_values_and_reasons() -> None:
    cal = make_cal()
    for bad in (float("nan"), float("inf"), "1e-4", True):
        one_line_error(lambda bad=bad: export(cal, "kalibr", noise={"noise_density": bad,
                                                                   "random_walk": None}),
                       "`noise['noise_density']` must be a positive finite number, or None")
    one_line_error(lambda: export(cal, "kalibr", noise={"noise_density": None,
                                                        "random_walk": None,
                                                        "reasons": {"random_walk": 3}}),
                   "`noise['reasons']` must map")


@pytest.mark.parametrize("fmt", FORMATS)
def test_no_export_holds_nan_or_infinity(fmt: str) -> None:
    temp = TemperatureTerms(21.0, np.array([1e-3, -2e-3, 0.0]), np.array([1e-4, 0.0, 0.0]))
    cal = make_cal(gains=(1.01, 0.99, 1.02), cross=(0.01, 0.0, 0.0, 0.0, 0.0, 0.0),
                   offset=(0.01, -0.02, 0.03), temperature=temp)
    noise = kalibr_noise_arg(random_walk=None, random_walk_bound=1e-5) if fmt == "kalibr" \
        else None
    res = export(cal, fmt, noise=noise, still_means=still_means(cal))
    assert not re.search(r"\b(nan|inf|infinity)\b", res.text, re.I), res.text
    assert res.loss_mg is None or np.isfinite(res.loss_mg)


def test_imu_tk_refuses_a_diagonal_gain_that_overflows_t() -> None:
    m = np.array([[1e-310, 1.0, 0.0], [1.0, 1e-310, 0.0], [0.0, 0.0, 1.0]])  # 1/M_xx = inf
    one_line_error(lambda: export(Calibration(m, np.zeros(3)), "imu_tk"), "overflows",
                   "cal.canonical()")


def test_per_axis_loss_refuses_means_that_overflow() -> None:
    cal = make_cal(cross=(0.01, 0.0, 0.0, 0.0, 0.0, 0.0))
    one_line_error(lambda: export(cal, "px4", still_means=[[1e300, 1e300, 1e300]]),
                   "cannot be measured", "overflow")


def test_still_means_must_be_numbers() -> None:
    cal = make_cal(cross=(0.01, 0.0, 0.0, 0.0, 0.0, 0.0))
    one_line_error(lambda: export(cal, "px4", still_means=[["0", 0, 1]]),
                   "`still_means` must hold numbers only, got '0'")
    one_line_error(lambda: export(cal, "px4", still_means=[[True, 0, 1]]),
                   "`still_means` must hold numbers only, got True")


# -- still.mean of a calibration file ------------------------------------------------------
def test_still_means_of_a_calibration_file() -> None:
    from accelcal.export import still_means as file_means

    means = [[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, -1.0, 0.0]]
    np.testing.assert_array_equal(file_means({"still": {"mean": means, "n": [1, 2, 3]}}),
                                  np.array(means))
    assert file_means({"matrix": [], "offset": []}) is None
    assert file_means({"still": None}) is None
    for still, got in [({"n": [3]}, ""), ([1, 2], ""), ({"mean": None}, "None"),
                       ({"mean": [[0, 0]]}, "shape (1, 2)"), ({"mean": []}, "shape (0,)"),
                       ({"mean": [[0, 0, "1"]]}, "'1'"), ({"mean": [[0, 0, None]]}, "None")]:
        with pytest.raises(InputError) as info:
            file_means({"still": still})
        assert str(info.value).startswith("`still.mean`"), str(info.value)
        assert got in str(info.value)
    np.testing.assert_array_equal(file_means(json_doc_with_still()), [[0.0, 0.0, 1.0]])


def json_doc_with_still() -> dict:
    """The JSON object `calibrate` writes, reduced to the calibration and its still block."""
    import json

    d = json.loads(make_cal().to_json())
    d["still"] = {"units": "g", "n": [100], "mean": [[0.0, 0.0, 1.0]], "temperature": [None]}
    return d
