"""The whole IMU out to the flight stacks (`accelcal.export.export_imu`): ArduPilot's and PX4's
own formulas, evaluated on the parameter files as the firmware reads them, reproduce what
`apply` gives on simulated raw data (to the loss each export states); the C header, Magneto's
form and JSON round trip; kalibr says it has no magnetometer."""

from __future__ import annotations

import json
import math
import re

import numpy as np
import pytest

from accelcal import Calibration, ImuCalibration, InputError
from accelcal.cli import run
from accelcal.export import IMU_FORMATS, export, export_imu, parse_imu
from accelcal.gyro import GyroCalibration
from accelcal.mag import MagCalibration, mag_session, random_mag
from accelcal.mag.model import per_ut

FIRMWARES = ("ardupilot", "px4")
FIELD_UNIT = {"ardupilot": "mG", "px4": "G"}


def _params(text: str, fmt: str) -> dict[str, float]:
    """A parameter file's NAME -> value, read as Mission Planner / QGroundControl lay it out
    (independently of accelcal's parser)."""
    out = {}
    for line in text.splitlines():
        if not line.strip() or line.startswith("#"):
            continue
        if fmt == "ardupilot":
            name, value = line.split(",")
        else:
            _, _, name, value, kind = line.split("\t")
            assert kind == "9"
        out[name] = float(value)
    return out


def _suffix(fmt: str, instance: int) -> dict[str, str]:
    if fmt == "ardupilot":
        n = "" if instance == 0 else str(instance + 1)
        return {"ofs": f"COMPASS_OFS{n}_{{}}", "dia": f"COMPASS_DIA{n}_{{}}",
                "odi": f"COMPASS_ODI{n}_{{}}", "gyr": f"INS_GYR{n}OFFS_{{}}"}
    return {"ofs": f"CAL_MAG{instance}_{{}}OFF", "dia": f"CAL_MAG{instance}_{{}}SCALE",
            "odi": f"CAL_MAG{instance}_{{}}ODIAG", "gyr": f"CAL_GYRO{instance}_{{}}OFF"}


def _firmware_field(text: str, fmt: str, instance: int, raw_fw: np.ndarray) -> np.ndarray:
    """The firmware's corrected field of raw readings in its units: ArduPilot
    ``[DIA/ODI] @ (raw + OFS)`` (AP_Compass_Backend::correct_field), PX4
    ``[SCALE/ODIAG] @ (raw - OFF)`` (calibration::Magnetometer::Correct)."""
    p, s = _params(text, fmt), _suffix(fmt, instance)
    ofs = np.array([p[s["ofs"].format(a)] for a in "XYZ"])
    d = [p[s["dia"].format(a)] for a in "XYZ"]
    o = [p[s["odi"].format(a)] for a in "XYZ"]
    mat = np.array([[d[0], o[0], o[1]], [o[0], d[1], o[2]], [o[1], o[2], d[2]]])
    sign = 1.0 if fmt == "ardupilot" else -1.0
    return (raw_fw + sign * ofs) @ mat.T


def _symmetric(mag: MagCalibration) -> MagCalibration:
    """`mag` with its rotation taken out: the symmetric calibration of the same sensor."""
    s = mag.soft_iron
    return MagCalibration(s, -s @ mag.hard_iron, mag.units, mag.raw_units, mag.field)


@pytest.mark.parametrize("fmt", FIRMWARES)
@pytest.mark.parametrize("instance", [0, 1, 2])
@pytest.mark.parametrize("raw_units", ["uT", "G", "mG"])
def test_the_firmwares_compass_formula_reproduces_apply(fmt, instance, raw_units):
    """A symmetric magnetometer calibration is carried exactly (float32): the firmware's
    formula on the parsed parameters gives `apply`'s field, in the firmware's units."""
    sim = mag_session(n=600, raw_units=raw_units, truth=_symmetric(random_mag(raw_units, rng=5)),
                      rng=instance)
    mag = sim.truth
    res = export_imu(ImuCalibration(None, magnetometer=mag), fmt, instance=instance)
    assert not res.lossy and not any(w.kind == "rotation_dropped" for w in res.warnings)
    to_fw = per_ut(FIELD_UNIT[fmt]) / per_ut(raw_units)
    got = _firmware_field(res.text, fmt, instance, sim.raw * to_fw)
    want = mag.apply(sim.raw) * per_ut(FIELD_UNIT[fmt]) / per_ut("uT")
    np.testing.assert_allclose(got, want, rtol=0, atol=2e-6 * np.abs(want).max())
    back = parse_imu(res.text, fmt, instance=instance).magnetometer
    np.testing.assert_allclose(back.apply(sim.raw), mag.apply(sim.raw), rtol=0,
                               atol=2e-6 * mag.field)
    assert (back.units, back.raw_units, back.field) == (mag.units, mag.raw_units, mag.field)


@pytest.mark.parametrize("fmt", FIRMWARES)
def test_a_magnetometer_in_the_accelerometers_axes_keeps_its_norm_and_states_its_rotation(fmt):
    """ArduPilot and PX4 take a symmetric matrix: the rotation into the accelerometer's axes
    is dropped, |m| is kept exactly and the directions are off by the stated angle."""
    sim = mag_session(n=800, raw_units="uT", truth=random_mag("uT", rng=2, rotation_deg=6.0),
                      rng=2)
    mag = sim.truth
    res = export_imu(ImuCalibration(None, magnetometer=mag), fmt)
    (note,) = [w for w in res.warnings if w.kind == "rotation_dropped"]
    angle = float(re.search(r"axes \(([\d.]+) deg\)", note).group(1))
    assert res.lossy and angle == pytest.approx(6.0, abs=0.01)
    got = _firmware_field(res.text, fmt, 0, sim.raw * per_ut(FIELD_UNIT[fmt]))
    want = mag.apply(sim.raw) * per_ut(FIELD_UNIT[fmt])
    np.testing.assert_allclose(np.linalg.norm(got, axis=1), np.linalg.norm(want, axis=1),
                               rtol=2e-6)
    cos = np.einsum("ij,ij->i", got, want) / np.linalg.norm(got, axis=1) \
        / np.linalg.norm(want, axis=1)
    worst = math.degrees(math.acos(min(1.0, cos.min())))
    assert worst <= angle + 0.01 and worst > 0.5 * angle  # the stated loss, and no less


def _imu(gyro_raw: str = "deg/s") -> ImuCalibration:
    acc = Calibration(np.array([[1.01, 0.002, -0.001], [0.0, 0.99, 0.003], [0.0, 0.0, 1.005]]),
                      np.array([0.02, -0.01, 0.03]), model="triangular", units="g",
                      raw_units="g")
    per = math.pi / 180.0 if gyro_raw == "deg/s" else 1.0
    gm = np.array([[1.02, 0.01, -0.004], [-0.006, 0.985, 0.002], [0.003, 0.008, 1.01]]) * per
    gyro = GyroCalibration(gm, np.array([0.01, -0.02, 0.005]), "rad/s", gyro_raw)
    return ImuCalibration(acc, gyro, random_mag("uT", rng=9))


@pytest.mark.parametrize("fmt", FIRMWARES)
@pytest.mark.parametrize("instance", [0, 1])
def test_the_gyroscopes_offsets_are_its_rate_at_rest_and_its_dropped_scale_is_stated(
        fmt, instance):
    imu = _imu()
    res = export_imu(imu, fmt, instance=instance)
    p, s = _params(res.text, fmt), _suffix(fmt, instance)
    offs = np.array([p[s["gyr"].format(a)] for a in "XYZ"])  # rad/s, subtracted by the firmware
    np.testing.assert_allclose(imu.gyroscope.apply(np.degrees(offs)[None]), 0.0, atol=1e-7)
    (note,) = [w for w in res.warnings if w.kind == "gyro_terms_dropped"]
    stated = float(re.search(r"up to ([\d.]+) %", note).group(1))
    rng = np.random.default_rng(1)
    rates = rng.normal(0.0, 2.0, (500, 3))  # rad/s, what the firmware's driver reports
    truth = imu.gyroscope.apply(np.degrees(rates))
    firmware = rates - offs
    err = np.linalg.norm(firmware - truth, axis=1) / np.linalg.norm(truth, axis=1)
    assert 100 * err.max() <= stated * 1.01 + 1e-3
    back = parse_imu(res.text, fmt, instance=instance).gyroscope
    np.testing.assert_allclose(back.apply(rates), firmware, atol=1e-6)


@pytest.mark.parametrize("fmt", FIRMWARES)
@pytest.mark.parametrize("instance", [0, 1, 2])
def test_the_accelerometers_part_is_its_own_export_under_the_instances_names(fmt, instance):
    imu = _imu()
    whole = _params(export_imu(imu, fmt, instance=instance).text, fmt)
    alone = _params(export(imu.accelerometer, fmt).text, fmt)
    if fmt == "ardupilot":
        n = "" if instance == 0 else str(instance + 1)
        rename = {k: k.replace("INS_ACC", f"INS_ACC{n}") for k in alone}
    else:
        rename = {k: k.replace("CAL_ACC0", f"CAL_ACC{instance}") for k in alone}
    assert {rename[k]: v for k, v in alone.items()} == {k: v for k, v in whole.items()
                                                        if k.startswith(("INS_ACC", "CAL_ACC"))}
    back = parse_imu(export_imu(imu, fmt, instance=instance).text, fmt, instance=instance)
    assert back.accelerometer.allclose(
        parse_imu(export_imu(imu, fmt).text, fmt).accelerometer, rtol=0, atol=0)


def test_the_c_header_json_and_magneto_round_trip():
    imu = _imu()
    c = parse_imu(export_imu(imu, "c").text, "c")
    assert c.allclose(imu, rtol=1e-6, atol=1e-7)
    m = c.magnetometer
    assert (m.units, m.raw_units, m.field, m.frame) == ("uT", "uT", 48.0, "accelerometer")
    assert "accelcal_apply_mag" in export_imu(imu, "c").text
    j = parse_imu(export_imu(imu, "json").text, "json")
    assert j.allclose(imu, rtol=0, atol=0)
    mg = parse_imu(export_imu(imu, "magneto").text, "magneto").magnetometer
    np.testing.assert_allclose(mg.matrix, imu.magnetometer.matrix, rtol=1e-11)
    np.testing.assert_allclose(mg.hard_iron, imu.magnetometer.hard_iron, rtol=1e-11)
    text = export_imu(ImuCalibration(None, magnetometer=imu.magnetometer), "magneto").text
    assert "Combined bias (b):" in text and "(A^-1):" in text


def test_kalibr_has_no_magnetometer_and_says_so_in_one_line():
    from helpers import kalibr_noise_arg

    imu = _imu()
    res = export_imu(imu, "kalibr", noise=kalibr_noise_arg())
    (note,) = [w for w in res.warnings if "no magnetometer" in w]
    assert note.startswith("kalibr has no magnetometer") and "\n" not in note
    assert "# WARNING: kalibr has no magnetometer" in res.text
    with pytest.raises(InputError, match=r"^kalibr has no magnetometer .*: export the "
                                         r"magnetometer as one of c, ardupilot, px4"):
        export_imu(ImuCalibration(None, magnetometer=imu.magnetometer), "kalibr")


def test_a_target_of_the_accelerometer_alone_says_what_it_leaves_out():
    res = export_imu(_imu(), "imu_tk")
    kinds = [w.split(":")[0] for w in res.warnings]
    assert kinds == ["`gyro` ignored", "imu_tk has no magnetometer"]
    assert export_imu(_imu(), "imu_tk").text.count("# WARNING:") == 2


def test_bad_instances_and_units_are_refused_with_the_reason():
    imu = _imu()
    with pytest.raises(InputError, match=r"`instance` must be a whole number 0\.\.2 for "
                                         "ArduPilot"):
        export_imu(imu, "ardupilot", instance=3)
    with pytest.raises(InputError, match="the C format has none: leave it out"):
        export_imu(imu, "c", instance=1)
    raw = MagCalibration(np.eye(3), np.zeros(3), raw_units="uT")  # no field strength known
    with pytest.raises(InputError, match=r"magnetometer's units in uT, nT, G or mG .*--field"):
        export_imu(ImuCalibration(None, magnetometer=raw), "px4")
    counts = MagCalibration(np.eye(3), np.zeros(3), units="uT", raw_units="counts")
    with pytest.raises(InputError, match=r"raw units in uT, nT, G or mG .*--mag-raw-units"):
        export_imu(ImuCalibration(None, magnetometer=counts), "ardupilot")
    counts = ImuCalibration(imu.accelerometer, GyroCalibration(np.eye(3), np.zeros(3),
                                                               "rad/s", "counts"))
    with pytest.raises(InputError, match="gyroscope needs its raw units rad/s or deg/s"):
        export_imu(counts, "ardupilot")
    assert set(IMU_FORMATS) == {"c", "ardupilot", "px4", "json", "magneto"}


def test_the_command_line_exports_the_whole_imu_per_instance(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    path = tmp_path / "imu.json"
    _imu().save(path)
    assert run(["export", str(path), "--format", "ardupilot", "--sensor", "imu",
                "--instance", "1", "-o", "ap.param"]) == 0
    names = set(_params((tmp_path / "ap.param").read_text(), "ardupilot"))
    assert {"INS_ACC2OFFS_X", "INS_ACC2SCAL_Z", "INS_GYR2OFFS_Y", "COMPASS_OFS2_Z",
            "COMPASS_DIA2_X", "COMPASS_ODI2_Y"} <= names
    capsys.readouterr()
    assert run(["export", str(path), "--format", "kalibr", "--sensor", "mag"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("accelcal: error: kalibr has no magnetometer") and "\n" not in err
    assert run(["export", str(path), "--format", "px4", "--instance", "1"]) == 2
    assert "use it with --sensor imu" in capsys.readouterr().err
    alone = tmp_path / "mag.json"
    alone.write_text(json.dumps({"magnetometer": _imu().magnetometer.to_dict()}))
    assert run(["export", str(alone), "--format", "px4"]) == 2
    assert "export it with --sensor mag" in capsys.readouterr().err
    assert run(["export", str(alone), "--format", "px4", "--sensor", "mag", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert "CAL_MAG0_XODIAG" in out["text"] and out["lossy"]
