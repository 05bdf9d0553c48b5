"""The registry of export targets (`accelcal.export._targets`): every record writes what its
parser reads back, the front doors take their lists and their warnings from the records,
and the module's table documents every target."""

from __future__ import annotations

import re

import numpy as np
import pytest

import accelcal.export as ex
from accelcal import Calibration
from accelcal.export import FORMATS, GYRO_FORMATS, export, export_gyro, parse, parse_gyro
from accelcal.export._targets import TARGETS, target
from accelcal.gyro import GyroCalibration
from helpers import kalibr_noise_arg

# a calibration every target holds exactly: diagonal, raw and output in g
CAL = Calibration(np.diag([1.02, 0.98, 1.01]), np.array([0.01, -0.02, 0.005]), model="gain",
                  units="g", raw_units="g", gravity=1.0)
GYRO = GyroCalibration(np.diag([1.1e-3, 0.9e-3, 1.0e-3]), np.array([0.01, -0.02, 0.03]),
                       "rad/s", "counts")


def _given(tgt) -> dict:
    """The keywords `tgt` takes, with values it can write."""
    values = {"noise": kalibr_noise_arg(), "source": "/data/rec.cwa"}
    return {k: values[k] for k in tgt.takes}


ACCELEROMETER_TARGETS = [t for t in TARGETS if "accelerometer" in t.holds]


def test_the_format_lists_are_the_records_names_in_order():
    assert FORMATS == tuple(t.name for t in ACCELEROMETER_TARGETS) == (
        "c", "ardupilot", "px4", "kalibr", "imu_tk", "ggir", "json")
    assert tuple(t.name for t in TARGETS) == (*FORMATS, "magneto")
    assert ex.IMU_FORMATS == tuple(t.name for t in TARGETS if t.write_imu is not None) == (
        "c", "ardupilot", "px4", "json", "magneto")
    assert all((t.write_imu is None) == (t.parse_imu is None) for t in TARGETS)
    assert GYRO_FORMATS == ("c", "kalibr", "imu_tk", "json")
    assert all((t.write_gyro is None) == (t.parse_gyro is None) for t in TARGETS)
    assert all(target(t.name) is t for t in TARGETS)


@pytest.mark.parametrize("tgt", ACCELEROMETER_TARGETS, ids=lambda t: t.name)
def test_every_target_reads_back_what_it_writes(tgt):
    res = export(CAL, tgt.name, **_given(tgt))
    assert res.format == tgt.name and not res.lossy and res.loss_mg is None
    back = parse(res.text, tgt.name)
    assert back.allclose(CAL, rtol=1e-6, atol=1e-7)
    assert tgt.parse(res.text).allclose(back)


@pytest.mark.parametrize("tgt", [t for t in TARGETS if t.write_gyro is not None],
                         ids=lambda t: t.name)
def test_every_gyroscope_target_reads_back_what_it_writes(tgt):
    kw = {"noise": kalibr_noise_arg()} if "noise" in tgt.gyro_takes else {}
    res = export_gyro(GYRO, tgt.name, **kw)
    back = parse_gyro(res.text, tgt.name)
    assert np.allclose(back.matrix, GYRO.matrix, rtol=1e-6)
    assert np.allclose(back.offset, GYRO.offset, rtol=1e-6, atol=1e-9)


@pytest.mark.parametrize("tgt", ACCELEROMETER_TARGETS, ids=lambda t: t.name)
def test_what_a_target_does_not_write_is_ignored_with_a_warning_that_names_who_does(tgt):
    given = {"noise": kalibr_noise_arg(), "source": "/data/rec.cwa", "gyro": GYRO}
    kw = {**given, **({} if "noise" in tgt.takes else {"noise": {"any": 1}})}
    res = export(CAL, tgt.name, **kw)
    ignored = [w for w in res.warnings if w.kind == "ignored"]
    expected = [k for k in ("noise", "source") if k not in tgt.takes]
    expected += [] if tgt.both_sensors else ["gyro"]
    assert [re.match(r"`(\w+)`", w).group(1) for w in ignored] == expected
    for w in ignored:
        key = re.match(r"`(\w+)`", w).group(1)
        if key != "gyro":
            users = " and ".join(t.name for t in TARGETS if key in t.takes)
            assert w == f"`{key}` is written only by the {users} format; ignored"
        else:
            assert w.startswith(f"`gyro` ignored: a {tgt.title} file holds the accelerometer")


def test_a_target_without_a_gyroscope_form_says_so_by_its_title():
    for tgt in TARGETS:
        if tgt.write_gyro is None:
            with pytest.raises(ex.InputError, match=f"the {tgt.title} format has no gyroscope"):
                export_gyro(GYRO, tgt.name)
            with pytest.raises(ex.InputError, match=f"the {tgt.title} format has no gyroscope"):
                parse_gyro("", tgt.name)


def test_the_firmware_titles_are_the_records():
    from accelcal.export.firmware import _title

    assert [_title(n) for n in ("ardupilot", "px4")] == [target("ardupilot").title,
                                                          target("px4").title]


def test_the_module_table_documents_every_target_and_what_it_holds():
    table = ex.__doc__.split("The gyroscope\n")[0]
    rows = re.findall(r"^``(\w+)``\s", table, re.M)
    assert rows == [t.name for t in TARGETS]
    for tgt in TARGETS:
        assert tgt.convention and tgt.lost and set(tgt.holds) <= {"accelerometer", "gyroscope",
                                                                  "magnetometer"}
        assert tgt.both_sensors == (tgt.name in ("c", "json", "kalibr"))
        assert (tgt.comments is None) == (tgt.name in ("ggir", "json"))
