"""Gyroscope columns in tables: found by name beside the accelerometer's, kept in chunks,
written back by the writers."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv
import pyarrow.parquet as pq
import pytest

import accelcal
from accelcal._errors import InputError
from accelcal.io._columns import column_role
from accelcal.io.writers import write_table
from accelcal.recording import Recording


def _table(n=500, seed=0, names=("gx", "gy", "gz")):
    rng = np.random.default_rng(seed)
    acc, gyro = rng.normal(0, 1, (n, 3)), rng.normal(0, 0.1, (n, 3))
    cols = {"time": np.arange(n) / 100.0, "ax": acc[:, 0], "ay": acc[:, 1], "az": acc[:, 2]}
    cols.update({name: gyro[:, i] for i, name in enumerate(names)})
    return pa.table(cols), acc, gyro


@pytest.mark.parametrize("names, units", [
    (("gx", "gy", "gz"), "unknown"),
    (("gyro_x", "gyro_y", "gyro_z"), "unknown"),
    (("gyr_x (deg/s)", "gyr_y (deg/s)", "gyr_z (deg/s)"), "deg/s"),
    (("wx_rad_s", "wy_rad_s", "wz_rad_s"), "rad/s"),
    (("angular_velocity_x", "angular_velocity_y", "angular_velocity_z"), "unknown"),
])
@pytest.mark.parametrize("fmt", ["csv", "parquet"])
def test_gyro_columns_are_found_by_name(tmp_path, names, units, fmt):
    tbl, acc, gyro = _table(names=names)
    path = tmp_path / f"imu.{fmt}"
    (pacsv.write_csv if fmt == "csv" else pq.write_table)(tbl, path)
    rec = accelcal.read(path)
    np.testing.assert_array_equal(rec.acc, acc)
    np.testing.assert_array_equal(rec.gyro, gyro)
    assert rec.metadata["gyro_units"] == units
    chunks = list(accelcal.scan(path, chunk_size=64))
    np.testing.assert_array_equal(np.concatenate([c.gyro for c in chunks]), gyro)


def test_a_table_without_gyro_columns_has_none(tmp_path):
    tbl, *_ = _table()
    path = tmp_path / "acc.csv"
    pacsv.write_csv(tbl.drop(["gx", "gy", "gz"]), path)
    rec = accelcal.read(path)
    assert rec.gyro is None and "gyro_units" not in rec.metadata


def test_two_of_three_gyro_columns_are_no_gyroscope(tmp_path):
    tbl, acc, _ = _table()
    path = tmp_path / "imu.csv"
    pacsv.write_csv(tbl.drop(["gz"]), path)
    rec = accelcal.read(path)
    assert rec.gyro is None
    np.testing.assert_array_equal(rec.acc, acc)


def test_a_missing_gyro_value_is_refused_naming_the_row(tmp_path):
    path = tmp_path / "imu.csv"
    path.write_text("time,x,y,z,gx,gy,gz\n0,0,0,1,0,0,0\n0.01,0,0,1,0,,0\n")
    with pytest.raises(InputError, match="empty, NaN or infinite"):
        accelcal.read(path, fs=100)


@pytest.mark.parametrize("fmt", ["csv", "parquet"])
def test_the_writers_write_the_gyro_and_read_it_back(tmp_path, fmt):
    rng = np.random.default_rng(3)
    rec = Recording(acc=rng.normal(0, 1, (300, 3)), fs=50.0, time=np.arange(300) / 50.0,
                    gyro=rng.normal(0, 1, (300, 3)))
    path = tmp_path / f"out.{fmt}"
    write_table(path, rec)
    back = accelcal.read(path)
    np.testing.assert_array_equal(back.gyro, rec.gyro)


def test_column_role_names_gyro_axes_and_nothing_else():
    assert [column_role(n) for n in ("gx", "gyro_y_dps", "omega_z", "gravity", "g")] == [
        "gx", "gy", "gz", None, None]


AX6 = Path(__file__).resolve().parents[2] / "shared" / "realdata" / "GGIRread" / "ax6_testfile.cwa"


@pytest.mark.skipif(not AX6.exists(), reason="../shared/realdata is absent")
def test_an_ax6_delivers_its_gyroscope_in_deg_per_s_on_both_paths():
    pytest.importorskip("actfast")
    whole = accelcal.read(AX6)  # actfast
    chunks = list(accelcal.scan(AX6, chunk_size=4000))  # accelcal's own decoder
    gyro = np.concatenate([c.gyro for c in chunks])
    assert whole.metadata["gyro_units"] == chunks[0].metadata["gyro_units"] == "deg/s"
    assert chunks[0].metadata["gyro_range_dps"] == 250.0  # the header's sensor byte
    np.testing.assert_array_equal(gyro, whole.gyro)
    assert gyro.shape == (11320, 3)
    # the first sample's x rate as actfast decodes it: 36 counts x 250/32768 deg/s
    assert whole.gyro[0, 0] == pytest.approx(0.2746582, abs=1e-6)
