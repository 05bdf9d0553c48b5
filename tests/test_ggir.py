"""GGIR's coefficients: exact for GGIR's own form, the stated closest form otherwise."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import accelcal
from accelcal import simulate as sim
from accelcal._errors import InputError
from accelcal.ggir import COLUMNS, from_ggir, parse_csv, to_csv, to_ggir
from accelcal.model import Calibration, TemperatureTerms


def _ggir_apply(c, x, temp):
    """GGIR's correction as g.getmeta writes it: (x + offset) * scale + (T - mean) * t."""
    out = (x + c.offset) * c.scale
    if np.isfinite(c.mean_temp):
        out = out + (temp[:, None] - c.mean_temp) * c.temperature_offset
    return out


vec = st.lists(st.floats(-0.1, 0.1), min_size=3, max_size=3).map(np.array)


@settings(max_examples=100, deadline=None)
@given(gain=vec, offset=vec, tc=vec.map(lambda v: v / 100), t0=st.floats(10, 35))
def test_a_gain_calibration_is_exactly_ggirs_and_reads_back(gain, offset, tc, t0):
    cal = Calibration(matrix=np.diag(1 + gain), offset=offset, units="g", raw_units="g",
                      model="gain", temperature=TemperatureTerms(t0=t0, offset_tc=tc))
    c = to_ggir(cal)
    assert c.exact and c.loss_mg == 0.0
    rng = np.random.default_rng(0)
    x, temp = rng.normal(0, 1, (50, 3)), rng.uniform(0, 40, 50)
    np.testing.assert_allclose(_ggir_apply(c, x, temp), cal.apply(x, temp), atol=1e-12)
    back = Calibration.from_ggir(c.row("f.gt3x"))
    np.testing.assert_allclose(back.apply(x, temp), cal.apply(x, temp), atol=1e-12)
    assert from_ggir(c.row("f.gt3x")).allclose(back, rtol=0, atol=0)


def test_output_in_metres_per_second_squared_is_written_in_g():
    cal = Calibration(matrix=np.diag([9.7, 9.8, 9.9]), offset=[0.1, -0.2, 0.05],
                      units="m/s^2", raw_units="g", model="gain")
    c = to_ggir(cal)
    x = np.random.default_rng(1).normal(0, 1, (20, 3))
    np.testing.assert_allclose(_ggir_apply(c, x, None), cal.apply(x) / 9.80665, atol=1e-12)


def _mean_abs_mg(f):
    return 1000 * np.mean(np.abs(np.linalg.norm(f, axis=1) - 1))


def _projection(cal, means):
    """The closest per-axis map to `cal` at `means` (least squares of each calibrated axis
    on the raw axis and 1): what a GGIR row made by projection would hold."""
    f = cal.apply(means)
    coef = [np.linalg.lstsq(np.column_stack([means[:, i], np.ones(len(means))]), f[:, i],
                            rcond=None)[0] for i in range(3)]
    return lambda x: np.column_stack([x[:, i] * c[0] + c[1] for i, c in enumerate(coef)])


def test_a_triangular_fit_gets_ggirs_form_fitted_anew_and_its_true_errors():
    """No projection: GGIR's form is fitted by GGIR's method on the calibration's still
    periods; it leaves less error there than the projection, and the row states the
    errors it really leaves (before, after, and beyond the calibration's own)."""
    rng = np.random.default_rng(4)
    sensor = sim.random_sensor("g", rng=rng, misalignment_deg=3.0)
    s = sim.free_living(sensor, hours=12, fs=25, rng=rng)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = accelcal.calibrate(s.recording)
        ggir = accelcal.fit.fit_ggir(res.still, raw_units="g")
    cal, means = res.calibration, res.still.mean
    c = to_ggir(cal, means)
    assert not c.exact and c.periods == len(means)
    ours = _ggir_apply(c, means, None)
    np.testing.assert_allclose(ours, ggir.calibration.apply(means), atol=1e-9)
    assert c.error_start_mg == pytest.approx(_mean_abs_mg(means), rel=1e-12)
    assert c.error_end_mg == pytest.approx(_mean_abs_mg(ours), rel=1e-12)
    assert c.reference_mg == pytest.approx(_mean_abs_mg(cal.apply(means)), rel=1e-12)
    assert c.loss_mg == pytest.approx(c.error_end_mg - c.reference_mg, rel=1e-12)
    assert c.error_end_mg < _mean_abs_mg(_projection(cal, means)(means))
    row = c.row("f.cwa", {"cal.error.end": c.error_end_mg / 1000})
    assert float(row["cal.error.end"]) == pytest.approx(_mean_abs_mg(ours) / 1000)


def test_a_calibration_ggir_cannot_hold_without_still_periods_is_refused():
    cal = Calibration(matrix=[[1.0, 0.02, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
                      offset=[0.0, 0.0, 0.0], units="g", raw_units="g")
    with pytest.raises(accelcal.InsufficientDataError,
                       match="terms GGIR cannot hold, and no still periods"):
        to_ggir(cal)


def test_ggirs_own_method_exports_exactly():
    rng = np.random.default_rng(2)
    s = sim.free_living(sim.random_sensor("g", rng=rng), hours=6, fs=25, rng=rng)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = accelcal.calibrate(s.recording, method="ggir")
    assert to_ggir(res.calibration).exact


def test_the_csv_has_ggirs_columns_and_reads_back_by_name():
    cal = Calibration(matrix=np.diag([1.01, 0.99, 1.0]), offset=[0.01, 0.0, -0.02],
                      units="g", raw_units="g", model="gain")
    text = to_csv([to_ggir(cal).row("/data/p01.gt3x", {"QCmessage": "ok, by accelcal"})])
    assert text.splitlines()[0].split(",") == list(COLUMNS)
    table = parse_csv(text)
    for key in ("/data/p01.gt3x", "p01.gt3x", "p01"):
        assert table[key]["QCmessage"] == "ok, by accelcal"
    np.testing.assert_allclose(from_ggir(table["p01"]).apply([[0, 0, 1.0]]),
                               cal.apply([[0, 0, 1.0]]), atol=1e-15)


@pytest.mark.parametrize("row, message", [
    ({"scale.x": 1, "scale.y": 1, "offset.x": 0, "offset.y": 0, "offset.z": 0},
     "needs `scale.z`"),
    ({"scale.x": 1, "scale.y": 1, "scale.z": "abc", "offset.x": 0, "offset.y": 0,
      "offset.z": 0}, "`scale.z` must be a number"),
    ({"scale.x": 1, "scale.y": 1, "scale.z": 1, "offset.x": 0, "offset.y": 0,
      "offset.z": 0, "temperature.offset.x": 0.001}, "needs `mean.temp`"),
    ({"scale.x": "NA", "scale.y": 1, "scale.z": 1, "offset.x": 0, "offset.y": 0,
      "offset.z": 0}, r"^GGIR column `scale.x` is NA \(no value\): a coefficient row needs "
                      "the scale and offset of every axis$"),
    ({"scale.x": 1, "scale.y": 1, "scale.z": 1, "offset.x": 0, "offset.y": "",
      "offset.z": 0}, r"^GGIR column `offset.y` is empty \(no value\)"),
    ({"scale.x": "0", "scale.y": 1, "scale.z": 1, "offset.x": 0, "offset.y": 0,
      "offset.z": 0}, r"^GGIR column `scale.x` must be positive, got 0$"),
    ({"scale.x": 1, "scale.y": "-1.01", "scale.z": 1, "offset.x": 0, "offset.y": 0,
      "offset.z": 0}, r"^GGIR column `scale.y` must be positive, got -1.01$"),
    ({"scale.x": 1, "scale.y": 1, "scale.z": "Inf", "offset.x": 0, "offset.y": 0,
      "offset.z": 0}, r"^GGIR column `scale.z` must be positive, got Inf$"),
    ({"scale.x": 1, "scale.y": 1, "scale.z": 1, "offset.x": 0, "offset.y": 0,
      "offset.z": 0, "temperature.offset.z": "inf", "mean.temp": 25},
     r"^GGIR column `temperature.offset.z` must be finite, got inf$"),
])
def test_bad_rows_are_refused(row, message):
    with pytest.raises(InputError, match=message):
        from_ggir(row)


def _table(*names):
    cal = Calibration(matrix=np.diag([1.01, 0.99, 1.0]), offset=[0.01, 0.0, -0.02],
                      units="g", raw_units="g", model="gain")
    return to_csv([to_ggir(cal).row(n, {"QCmessage": f"row {n}"}) for n in names])


def test_two_rows_for_one_file_are_refused():
    with pytest.raises(InputError, match=r"^GGIR's table has two rows for p01.cwa; keep one$"):
        parse_csv(_table("p01.cwa", "p02.cwa", " p01.cwa"))


def test_a_stem_two_files_share_names_neither():
    table = parse_csv(_table("/a/p01.cwa", "/b/p01.cwa", "p01.bin", "p02.cwa"))
    assert table["/a/p01.cwa"]["QCmessage"] == "row /a/p01.cwa"
    assert table["p01.bin"]["QCmessage"] == "row p01.bin"  # its own full name
    assert table["p02"]["QCmessage"] == "row p02.cwa"
    with pytest.raises(InputError, match=r"^GGIR's table has rows for /a/p01.cwa and "
                                         r"/b/p01.cwa: p01.cwa names neither; give the full"):
        table.get("p01.cwa")
    with pytest.raises(InputError, match=r"rows for /a/p01.cwa and /b/p01.cwa and p01.bin: "
                                         "p01 names neither"):
        table["p01"]
    assert table.get("p03") is None and "p01" not in table
    with pytest.raises(KeyError):
        table["p03"]


def test_a_filename_wins_over_another_rows_stem():
    table = parse_csv(_table("p01", "p01.cwa"))
    assert table["p01"]["QCmessage"] == "row p01"
    assert table.get("p01.cwa")["QCmessage"] == "row p01.cwa"


def test_counts_have_no_ggir_form():
    cal = Calibration(matrix=np.eye(3) / 4096, offset=[0, 0, 0], units="g",
                      raw_units="counts")
    with pytest.raises(InputError, match="apply to data in g"):
        to_ggir(cal)


def test_a_table_without_ggirs_columns_is_refused():
    with pytest.raises(InputError, match="not a GGIR coefficient table"):
        parse_csv("file,a,b\nx,1,2\n")


def test_apply_takes_ggirs_table_matched_by_file_name(tmp_path, capsys):
    from accelcal.cli import run

    data = tmp_path / "p01.csv"
    assert run(["simulate", "free-living", "--hours", "2", "-o", str(data), "--seed", "2"]) == 0
    cal, table = tmp_path / "cal.json", tmp_path / "coef.csv"
    assert run(["calibrate", str(data), "--ggir", "-o", str(cal)]) == 0
    assert run(["export", str(cal), "--format", "ggir", "-o", str(table)]) == 0
    via_table, via_json = tmp_path / "a.parquet", tmp_path / "b.parquet"
    assert run(["apply", str(table), str(data), "-o", str(via_table)]) == 0
    assert run(["apply", str(cal), str(data), "-o", str(via_json)]) == 0
    a, b = accelcal.read(via_table), accelcal.read(via_json)
    np.testing.assert_allclose(a.acc, b.acc, rtol=0, atol=1e-12)
    other = tmp_path / "p02.csv"
    other.write_bytes(data.read_bytes())
    capsys.readouterr()
    assert run(["apply", str(table), str(other), "-o", str(tmp_path / "c.parquet")]) == 2
    assert "no row for p02.csv (the table has p01.csv)" in capsys.readouterr().err
    assert not (tmp_path / "c.parquet").exists()


def test_apply_refuses_a_table_whose_rows_share_the_files_name(tmp_path, capsys):
    from accelcal.cli import run

    data = tmp_path / "p01.csv"
    assert run(["simulate", "lab", "--poses", "6", "-o", str(data), "--seed", "1"]) == 0
    table = tmp_path / "coef.csv"
    table.write_text(_table("/a/p01.csv", "/b/p01.csv"))
    capsys.readouterr()
    assert run(["apply", str(table), str(data), "-o", str(tmp_path / "c.parquet")]) == 2
    assert ("GGIR's table has rows for /a/p01.csv and /b/p01.csv: p01.csv names neither"
            in capsys.readouterr().err)
    table.write_text(_table("p01.csv", "p01.csv"))
    assert run(["apply", str(table), str(data), "-o", str(tmp_path / "c.parquet")]) == 2
    assert "two rows for p01.csv; keep one" in capsys.readouterr().err
    assert not (tmp_path / "c.parquet").exists()


def test_apply_ggir_coefficients_flag_takes_the_table_in_the_calibrations_place(
        tmp_path, capsys):
    from accelcal.cli import run

    data = tmp_path / "p01.csv"
    assert run(["simulate", "lab", "--poses", "12", "-o", str(data), "--seed", "3"]) == 0
    cal, table = tmp_path / "cal.json", tmp_path / "coef.txt"  # any name: the flag says
    assert run(["calibrate", str(data), "--model", "gain", "-o", str(cal)]) == 0
    assert run(["export", str(cal), "--format", "ggir", "-o", str(tmp_path / "c.csv")]) == 0
    table.write_bytes((tmp_path / "c.csv").read_bytes().replace(b"c.csv", b"p01.csv"))
    rows = parse_csv(table.read_text())
    row = dict(next(iter(rows.values())), filename="p01.csv")
    table.write_text(to_csv([row]))
    out = tmp_path / "a.parquet"
    assert run(["apply", "--ggir-coefficients", str(table), str(data), "-o", str(out)]) == 0
    want = Calibration.from_ggir(row).apply(accelcal.read(data).acc)
    np.testing.assert_allclose(accelcal.read(out).acc, want, rtol=0, atol=1e-12)
    np.testing.assert_allclose(want, Calibration.load(cal).apply(accelcal.read(data).acc),
                               rtol=0, atol=1e-9)  # the gain model is GGIR's form exactly
    capsys.readouterr()
    both = ["apply", str(cal), "--ggir-coefficients", str(table), str(data), "-o", str(out)]
    assert run(both) == 2
    assert "not both" in capsys.readouterr().err
    assert run(["apply", str(data), "-o", str(tmp_path / "n.parquet")]) == 2
    assert "--ggir-coefficients FILE.csv" in capsys.readouterr().err
    assert not (tmp_path / "n.parquet").exists()
