"""Exports of the whole IMU (the gyroscope beside the accelerometer) and GGIR's CSV.

Round trips of every gyroscope format; imu_tk's gyroscope file read the imu_tk way,
``T K (raw - b)``; the C header's ``accelcal_apply_gyro`` compiled and run against
`GyroCalibration.apply`; kalibr's gyroscope noise fields; GGIR's table read back equal; the
command's refusals.
"""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from accelcal import Calibration, InputError, InsufficientDataError, TemperatureTerms
from accelcal.cli import run
from accelcal.export import GYRO_FORMATS, export, export_gyro, kalibr_noise_yaml, parse, parse_gyro
from accelcal.ggir import from_ggir, parse_csv
from accelcal.gyro import GyroCalibration
from accelcal.simulate import random_directions
from helpers import kalibr_load, kalibr_noise_arg

small = st.floats(-0.02, 0.02, allow_nan=False)
gain = st.floats(0.5, 2.0, allow_nan=False)
bias = st.floats(-50, 50, allow_nan=False)


@st.composite
def gyros(draw: st.DrawFn, *, g_sensitivity: bool | None = None) -> GyroCalibration:
    """Gyroscopes of counts to rad/s (or deg/s): gains ~1e-3, full misalignment, a bias."""
    k = np.diag(draw(st.tuples(gain, gain, gain))) * 1e-3
    t = np.eye(3)
    t[~np.eye(3, dtype=bool)] = draw(st.tuples(*[small] * 6))
    m = t @ k
    b = np.array(draw(st.tuples(bias, bias, bias)))
    with_g = draw(st.booleans()) if g_sensitivity is None else g_sensitivity
    g = np.array(draw(st.tuples(*[small] * 9))).reshape(3, 3) if with_g else None
    units = draw(st.sampled_from(["rad/s", "deg/s"]))
    return GyroCalibration(m, -m @ b, "rad/s", "counts", g).to_units(units)


def rates_and_force(n: int = 40, seed: int = 3) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    return rng.normal(0, 2000, (n, 3)), rng.normal(0, 1, (n, 3))


ACC = Calibration(np.array([[1.01, 0.01, -0.02], [0.0, 0.99, 0.01], [0.0, 0.0, 1.02]]),
                  np.array([0.01, -0.02, 0.03]), model="triangular", units="g",
                  raw_units="g", gravity=1.0)


# -- round trips ---------------------------------------------------------------------------
@pytest.mark.parametrize("fmt", GYRO_FORMATS)
@settings(max_examples=30, deadline=None)
@given(gyro=gyros())
def test_gyro_formats_round_trip(fmt: str, gyro: GyroCalibration) -> None:
    res = export_gyro(gyro, fmt, noise=kalibr_noise_arg() if fmt == "kalibr" else None)
    back = parse_gyro(res.text, fmt)
    raw, force = rates_and_force()
    assert (back.units, back.raw_units) == (gyro.units, gyro.raw_units)
    dropped = fmt == "imu_tk" and gyro.g_sensitivity is not None
    assert res.lossy == dropped and res.loss_mg is None
    if dropped:
        assert back.g_sensitivity is None
        assert any("g-sensitivity terms dropped" in w for w in res.warnings)
        force = np.zeros_like(force)
    want = gyro.apply(raw, force if gyro.g_sensitivity is not None else None)
    got = back.apply(raw, force if back.g_sensitivity is not None else None)
    tol = 1e-6 if fmt == "c" else 1e-12  # float32 literals in the C header
    np.testing.assert_allclose(got, want, rtol=0, atol=tol * np.abs(want).max())


def test_imu_tk_gyro_file_is_t_k_raw_minus_bias() -> None:
    m = np.array([[0.0102, 0.0001, -0.0002], [0.00015, 0.0098, 0.0001],
                  [-0.0001, 0.0002, 0.0101]])
    gyro = GyroCalibration(m, np.array([0.01, -0.02, 0.005]), "rad/s", "counts")
    res = export_gyro(gyro, "imu_tk")
    numbers = [float(x) for x in res.text.split()[:21]]
    t, k = np.reshape(numbers[:9], (3, 3)), np.reshape(numbers[9:18], (3, 3))
    b = np.array(numbers[18:21])
    np.testing.assert_allclose(np.diag(t), 1.0)
    np.testing.assert_allclose(k, np.diag(np.diag(m)))
    np.testing.assert_allclose(t, m / np.diag(m))  # full T: gyro axes tilted both ways
    np.testing.assert_allclose(b, gyro.bias)  # raw units: the zero-rate reading
    raw, _ = rates_and_force()
    np.testing.assert_allclose((raw - b) @ (t @ k).T, gyro.apply(raw), rtol=1e-12, atol=1e-15)
    assert res.warnings == () and not res.lossy
    assert "BEFORE the matrix" in res.text


def test_the_whole_imu_file_in_json_and_kalibr() -> None:
    gyro = GyroCalibration(np.eye(3) * 0.01, np.array([0.1, 0.0, -0.1]), "rad/s", "counts")
    text = export(ACC, "json", gyro=gyro).text
    assert parse(text, "json").allclose(ACC)
    assert json.loads(text)["gyroscope"]["matrix"] == gyro.matrix.tolist()
    np.testing.assert_array_equal(parse_gyro(text, "json").offset, gyro.offset)
    k = export(ACC, "kalibr", gyro=gyro, noise=kalibr_noise_arg())
    kalibr_load(k.text)
    assert parse(k.text, "kalibr").allclose(ACC)
    np.testing.assert_array_equal(parse_gyro(k.text, "kalibr").matrix, gyro.matrix)
    assert [w.kind for w in k.warnings].count("calibration_not_applied") == 2


# -- the C header, compiled ----------------------------------------------------------------
MAIN_C = """\
#include <stdio.h>
#include "calibration.h"

int main(void)
{
    float raw[3], f[3], out[3], acc[3];
    while (scanf("%f %f %f %f %f %f", &raw[0], &raw[1], &raw[2], &f[0], &f[1], &f[2]) == 6) {
        accelcal_apply(f, acc);
        GYRO;
        printf("%.9g %.9g %.9g %.9g %.9g %.9g\\n", out[0], out[1], out[2],
               acc[0], acc[1], acc[2]);
    }
    return 0;
}
"""


def compile_and_run(header: str, raw: np.ndarray, acc_raw: np.ndarray, tmp: Path,
                    with_g: bool) -> np.ndarray:
    cc = shutil.which("cc")
    if cc is None:
        pytest.skip("no C compiler (cc) on PATH")
    (tmp / "calibration.h").write_text(header)
    call = ("accelcal_apply_gyro(raw, acc, out)" if with_g
            else "accelcal_apply_gyro(raw, out)")
    (tmp / "main.c").write_text(MAIN_C.replace("GYRO", call))
    flags = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-O2"]
    subprocess.run([cc, *flags, "main.c", "-o", "main"], cwd=tmp, check=True,
                   capture_output=True)
    lines = "".join(" ".join(f"{float(x):.9g}" for x in row) + "\n"
                    for row in np.hstack([raw, acc_raw]).astype(np.float32))
    out = subprocess.run([str(tmp / "main")], input=lines, capture_output=True, text=True,
                         check=True)
    return np.loadtxt(out.stdout.splitlines(), ndmin=2)


@pytest.mark.parametrize("with_g", [False, True])
def test_c_header_gyro_compiles_and_matches_apply(with_g: bool, tmp_path: Path) -> None:
    m = np.array([[0.0102, 0.0001, -0.0002], [0.00015, 0.0098, 0.0001],
                  [-0.0001, 0.0002, 0.0101]])
    g = np.array([[0.002, -0.001, 0.0], [0.0, 0.003, 0.001], [-0.002, 0.0, 0.001]])
    gyro = GyroCalibration(m, np.array([0.01, -0.02, 0.005]), "rad/s", "counts",
                           g if with_g else None)
    res = export(ACC, "c", gyro=gyro)
    assert "static inline void accelcal_apply(const float raw[3], float out[3])" in res.text
    head = ("accelcal_apply_gyro(const float raw[3], const float force_g[3],"
            if with_g else "accelcal_apply_gyro(const float raw[3], float out[3])")
    assert head in res.text
    assert export_gyro(gyro, "c", accel=ACC).text == res.text
    raw, force = rates_and_force(60)
    acc_raw = Calibration(ACC.matrix, ACC.offset).invert(force)
    out = compile_and_run(res.text, raw, acc_raw, tmp_path, with_g)
    raw32 = raw.astype(np.float32).astype(float)
    acc32 = ACC.apply(acc_raw.astype(np.float32).astype(float))  # in g: gravity 1
    np.testing.assert_allclose(out[:, 3:], acc32, rtol=0, atol=1e-5)
    want = gyro.apply(raw32, out[:, 3:] if with_g else None)
    assert np.all(np.abs(out[:, :3] - want) <= 1e-6 * np.abs(want).max(axis=1, keepdims=True))


# -- kalibr's gyroscope noise --------------------------------------------------------------
def _axes(nd, rw):
    return {a: {"noise_density": nd, "random_walk": rw} for a in "xyz"}


def test_kalibr_writes_both_sensors_noise_fields() -> None:
    rep = {"units": "m/s^2", "fs": 400.0, "axes": _axes(1e-3, 2e-5),
           "gyroscope": {"units": "rad/s", "axes": _axes(2e-4, 3e-6)}}
    d = kalibr_load(kalibr_noise_yaml(rep).text)
    assert {k: d[k] for k in ("update_rate", "accelerometer_noise_density",
                              "accelerometer_random_walk", "gyroscope_noise_density",
                              "gyroscope_random_walk")} == {
        "update_rate": 400.0, "accelerometer_noise_density": 1e-3,
        "accelerometer_random_walk": 2e-5, "gyroscope_noise_density": 2e-4,
        "gyroscope_random_walk": 3e-6}
    assert d["gyroscope_discrete"] == pytest.approx(2e-4 * 20.0)  # N sqrt(fs), as kalibr
    rep["gyroscope"]["units"] = "deg/s"
    d = kalibr_load(kalibr_noise_yaml(rep).text)
    assert d["gyroscope_noise_density"] == pytest.approx(np.radians(2e-4), rel=1e-15)
    from accelcal.export import kalibr_noise

    assert kalibr_load(export(ACC, "kalibr", noise=kalibr_noise(rep)).text) == d


def test_an_undetermined_or_raw_gyro_reading_is_bounded_or_refused_never_zero() -> None:
    rep = {"units": "g", "fs": 100.0, "axes": _axes(1e-4, 1e-6),
           "gyroscope": {"units": "rad/s", "axes": _axes(2e-4, None)}}
    with pytest.raises(InsufficientDataError, match=r"^gyroscope_random_walk cannot be written"):
        kalibr_noise_yaml(rep)  # no bound in this report
    for ax in rep["gyroscope"]["axes"].values():
        ax["random_walk_bound"] = 7e-6
    res = kalibr_noise_yaml(rep)
    assert kalibr_load(res.text)["gyroscope_random_walk"] == 7e-6
    assert [w.split(" ")[0] for w in res.warnings if w.kind == "noise_bound"] == [
        "gyroscope_random_walk"]
    rep["gyroscope"]["units"] = "counts"
    with pytest.raises(InsufficientDataError, match=r"^gyroscope_noise_density cannot be "
                       r"written: .*the gyroscope's readings are in counts, not rad/s"):
        kalibr_noise_yaml(rep)
    gyro = GyroCalibration(np.eye(3) * 0.01, np.zeros(3))
    with pytest.raises(InsufficientDataError, match="needs the IMU's noise"):
        export_gyro(gyro, "kalibr")
    res = export_gyro(gyro, "kalibr", noise=kalibr_noise_arg())
    kalibr_load(res.text)
    np.testing.assert_array_equal(parse_gyro(res.text, "kalibr").matrix, gyro.matrix)


# -- GGIR ----------------------------------------------------------------------------------
def test_ggir_csv_reads_back_equal() -> None:
    cal = Calibration(np.diag([1.01, 0.98, 1.02]), np.array([0.01, -0.02, 0.005]),
                      model="gain", units="g", raw_units="g",
                      temperature=TemperatureTerms(24.0, np.array([1e-3, 0.0, -2e-3])))
    res = export(cal, "ggir", source="/data/p01.bin")
    assert not res.lossy and res.loss_mg is None and res.warnings == ()
    row = parse_csv(res.text)["p01.bin"]
    assert row["meantempcal"] == row["mean.temp"] == "24.0"
    back = parse(res.text, "ggir")
    raw, temps = np.random.default_rng(5).normal(0, 1, (30, 3)), np.linspace(10, 40, 30)
    np.testing.assert_allclose(back.apply(raw, temps), cal.apply(raw, temps), atol=1e-15)
    assert from_ggir(row).allclose(back)


def test_ggir_of_cross_terms_is_lossy_with_the_hint() -> None:
    means = Calibration(ACC.matrix, ACC.offset).invert(random_directions(12, rng=2))
    res = export(ACC, "ggir", still_means=means)
    assert res.lossy and res.loss_mg > 0.01
    (w, unknown) = res.warnings
    assert "cross-axis terms cannot be held" in w and "calibration's 12 still periods" in w
    assert w.fix == "fit with ggir=True or model='gain' for an exact GGIR file"
    assert unknown.kind == "filename_unknown"
    assert parse_csv(res.text)["unknown"]["filename"] == "unknown"


# -- refusals ------------------------------------------------------------------------------
def test_formats_without_a_gyroscope_form_are_refused() -> None:
    gyro = GyroCalibration(np.eye(3) * 0.01, np.zeros(3))
    for fmt in ("ardupilot", "px4", "ggir"):
        with pytest.raises(InputError, match="format has no gyroscope form: export the "
                                             "gyroscope as one of c, kalibr, imu_tk, json"):
            export_gyro(gyro, fmt)
    with pytest.raises(InputError, match="holds no gyroscope calibration"):
        parse_gyro(export(ACC, "c").text, "c")
    with pytest.raises(InputError, match="no accelcal `gyro_matrix` comment"):
        parse_gyro(export(ACC, "kalibr", noise=kalibr_noise_arg()).text, "kalibr")
    assert [w.kind for w in export(ACC, "imu_tk", gyro=gyro).warnings] == ["ignored"]


def _imu_file(tmp_path: Path, gyro: bool = True) -> Path:
    d = json.loads(ACC.to_json())
    if gyro:
        d["gyroscope"] = GyroCalibration(np.eye(3) * 0.01, np.array([0.1, 0, 0]),
                                         "rad/s", "counts").to_dict()
    d["provenance"] = {"input": "/data/sub-01/p01.cwa"}
    path = tmp_path / "imu.json"
    path.write_text(json.dumps(d))
    return path


def test_cli_sensor_gyro(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = _imu_file(tmp_path)
    out = tmp_path / "gyro.txt"
    assert run(["export", str(path), "--format", "imu_tk", "--sensor", "gyro",
                "-o", str(out)]) == 0
    np.testing.assert_allclose(parse_gyro(out.read_text(), "imu_tk").matrix, np.eye(3) * 0.01)
    assert run(["export", str(path), "--format", "c"]) == 0
    assert "accelcal_apply_gyro" in capsys.readouterr().out
    assert run(["export", str(path), "--format", "ardupilot", "--sensor", "gyro"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].endswith("--format ardupilot has no gyroscope form: use one of c, kalibr, "
                            "imu_tk, json with --sensor gyro")
    bare = _imu_file(tmp_path / ".." / tmp_path.name, gyro=False)
    assert run(["export", str(bare), "--format", "imu_tk", "--sensor", "gyro"]) == 2
    assert capsys.readouterr().err.strip().endswith(
        "has no gyroscope section: calibrate the IMU with --gyro, or export --sensor acc")


def test_cli_ggir_names_the_row_after_the_input(tmp_path: Path,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    path = _imu_file(tmp_path)
    assert run(["export", str(path), "--format", "ggir"]) == 3  # no still periods to refit
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "GGIR cannot hold, and no still periods" in err[0]
    assert "--ggir" in err[0]
    d = json.loads(path.read_text())
    means = ACC.invert(random_directions(12, rng=3))
    d["still"] = {"units": "g", "n": [100] * 12, "mean": means.tolist(),
                  "temperature": [None] * 12}
    path.write_text(json.dumps(d))
    assert run(["export", str(path), "--format", "ggir"]) == 0
    assert "p01.cwa" in parse_csv(capsys.readouterr().out)
    assert run(["export", str(path), "--format", "ggir", "--filename", "other.cwa"]) == 0
    assert "other.cwa" in parse_csv(capsys.readouterr().out)
