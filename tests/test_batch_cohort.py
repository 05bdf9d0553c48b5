"""`accelcal.batch` for a cohort study: the summary's cohort columns and GGIR's coefficient
table, on simulated free-living recordings (device files and a table) and one unusable file.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import io
import json
import shutil
import warnings
from pathlib import Path

import numpy as np
import pytest

distributed = pytest.importorskip("distributed")
pl = pytest.importorskip("polars")

import accelcal  # noqa: E402
from accelcal import simulate  # noqa: E402
from accelcal._batch_cohort import GGIR_COLUMNS, Seen, _iso, warning_text  # noqa: E402
from accelcal._errors import AccelcalWarning, InputError  # noqa: E402
from accelcal.batch import _error_fields, batch  # noqa: E402
from accelcal.cli.batch import register as register_cli  # noqa: E402
from accelcal.fit._checks import insufficient  # noqa: E402
from accelcal.ggir import COLUMNS, from_ggir, parse_csv  # noqa: E402
from accelcal.io.writers import write_table  # noqa: E402
from accelcal.model import Calibration  # noqa: E402
from accelcal.recording import RecordingStream  # noqa: E402
from helpers import local_client  # noqa: E402

FS = 25.0
T0 = 1_600_000_000  # the CWA files' first time, s since the epoch
SAMPLES = 90_000  # 1 h at 25 Hz: whole CWA blocks of 80 samples
CALIBRATED = ("wrist1.cwa", "wrist2.cwa", "wrist3.csv")
COHORT_COLUMNS = ("device", "serial", "start", "end", "timezone", "fs", "samples", "hours",
                  "still_periods", "error_before_mg", "error_after_mg", "mean_abs_before_mg",
                  "mean_abs_after_mg", "held_out_mg", *GGIR_COLUMNS, "coefficients",
                  "uncertainty_mg", "verdict", "reason", "warnings")


def _day(seed: int) -> simulate.Simulation:
    return simulate.free_living(hours=1.0, fs=FS, still_fraction=0.5, rng=seed)


@pytest.fixture(scope="module")
def cohort(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("cohort")
    simulate.write_cwa(d / "wrist1.cwa", _day(1).recording, t0=T0, device_id=101)
    simulate.write_cwa(d / "wrist2.cwa", _day(2).recording, t0=T0, device_id=102)
    write_table(d / "wrist3.csv", _day(3).recording)
    rec = _day(4).recording
    flat = dataclasses.replace(rec, acc=np.tile([0.0, 0.0, 1.0], (len(rec), 1)))
    simulate.write_cwa(d / "flat.cwa", flat, t0=T0, device_id=999)  # constant: refused
    return d


@pytest.fixture(scope="module")
def client():
    with local_client(1) as c:
        yield c


@pytest.fixture(scope="module")
def run(cohort, client, tmp_path_factory):
    """One batch of the cohort (gain model) with GGIR's table: (summary, out, table path)."""
    out = tmp_path_factory.mktemp("out")
    table = out.parent / f"{out.name}-ggir.csv"
    df = batch(str(cohort / "*"), out, scheduler=client, model="gain",
               ggir_coefficients=table)
    return df, out, table


def _rows(df) -> dict[str, dict]:
    return {Path(r["file"]).name: r for r in df.to_dicts()}


def _ggir_windows(path: Path) -> np.ndarray:
    """GGIR's still windows of a file, written out plainly: the means of consecutive 10-s
    windows from the first sample whose three axes' standard deviations are below 13 mg
    and whose means lie within 2 g (GGIR's g.calibrate)."""
    rec = accelcal.read(path)
    w = round(10 * rec.fs)
    k = len(rec) // w
    acc = np.asarray(rec.acc[: k * w], float).reshape(k, w, 3)
    mean, sd = acc.mean(axis=1), acc.std(axis=1, ddof=1)  # R's sd, as GGIR takes it
    keep = np.all(sd < 0.013, axis=1) & np.all(np.abs(mean) < 2, axis=1)
    return mean[keep]


def _mean_abs_mg(f: np.ndarray) -> float:
    return 1000 * float(np.mean(np.abs(np.linalg.norm(f, axis=1) - 1)))


def test_summary_has_the_cohort_columns_with_values(run, cohort):
    df, out, _ = run
    assert set(COHORT_COLUMNS) <= set(df.columns)
    rows = _rows(df)
    assert sorted(rows) == sorted([*CALIBRATED, "flat.cwa"])
    for name in CALIBRATED:
        r = rows[name]
        assert r["verdict"] in ("ok", "poor"), r["reason"]
        doc = json.loads((out / r["calibration"]).read_text())
        fit = doc["fit"]
        assert r["mean_abs_before_mg"] == pytest.approx(fit["mean_abs_before_mg"])
        assert r["mean_abs_after_mg"] == pytest.approx(fit["mean_abs_after_mg"])
        assert r["mean_abs_after_mg"] < r["mean_abs_before_mg"]
        assert r["held_out_mg"] == fit["held_out_mg"]
        assert r["reason"] == fit["message"]
        assert r["warnings"] == (" | ".join(fit["warnings"]) or None)
        assert r["fs"] == pytest.approx(FS, rel=1e-5)
        assert r["hours"] == pytest.approx(1.0, rel=1e-5)
        coef = json.loads(r["coefficients"])
        cal = Calibration.load(out / r["calibration"])
        np.testing.assert_array_equal(coef["matrix"], cal.matrix)
        np.testing.assert_array_equal(coef["offset"], cal.offset)
        assert coef["model"] == "gain" and coef["raw_units"] == "g"
        scale = [r[f"ggir.scale_{a}"] for a in "xyz"]
        offset = [r[f"ggir.offset_{a}"] for a in "xyz"]
        np.testing.assert_allclose(scale, np.diag(cal.matrix), rtol=1e-12)
        np.testing.assert_allclose(np.multiply(offset, scale), cal.offset, atol=1e-12)
        windows = _ggir_windows(cohort / name)  # the errors are GGIR's, on its windows
        assert r["ggir.windows"] == len(windows) > 20
        assert r["ggir.error_start_mg"] == pytest.approx(_mean_abs_mg(windows), rel=1e-6)
        assert r["ggir.error_end_mg"] == pytest.approx(_mean_abs_mg(cal.apply(windows)),
                                                       rel=1e-6)
        assert r["ggir.full_error_mg"] == r["ggir.error_end_mg"] and r["ggir.loss_mg"] == 0.0
        assert r["ggir.message"].startswith("recalibration done, no problems detected")
    for name, serial in (("wrist1.cwa", "101"), ("wrist2.cwa", "102")):
        r = rows[name]
        assert (r["device"], r["serial"], r["samples"]) == ("Axivity AX3", serial, SAMPLES)
        # the device's clock, in the zone its header states (simulate.write_cwa: UTC)
        assert r["start"] == "2020-09-13T12:26:40.000+00:00"
        assert r["end"] == "2020-09-13T13:26:39.960+00:00"  # the last sample, 1/25 s before 1 h
        assert r["timezone"] == "+00:00"
    table = rows["wrist3.csv"]
    assert table["device"] is None and table["start"] == _iso(_day(3).recording.time[0])


def test_refused_row_keeps_what_was_read(run):
    r = _rows(run[0])["flat.cwa"]
    assert r["verdict"] == "refused"
    assert (r["device"], r["serial"], r["samples"]) == ("Axivity AX3", "999", SAMPLES)
    assert r["hours"] == pytest.approx(1.0)
    assert r["fs"] == FS and r["start"] == "2020-09-13T12:26:40.000+00:00"
    assert r["reason"].startswith("no still periods found")
    assert r["calibration"] is None and r["coefficients"] is None
    assert all(r[f"ggir.{k}_{a}"] is None for k in ("scale", "offset") for a in "xyz")
    assert r["ggir.message"].startswith("recalibration not done: ")  # GGIR's method too


def test_summary_csv_holds_the_same_columns(run):
    df, out, _ = run
    text = pl.read_csv(out / "summary.csv", infer_schema_length=0)
    assert text.columns == df.columns
    assert "AccelcalWarning" not in (out / "summary.csv").read_text()


def test_ggir_table_reproduces_the_calibration(run, cohort):
    df, out, table = run
    text = table.read_text()
    reader = csv.DictReader(io.StringIO(text))
    assert tuple(reader.fieldnames) == COLUMNS
    got = list(reader)
    assert [g["filename"] for g in got] == sorted(CALIBRATED)  # the refused file: no row
    rows = _rows(df)
    raw = np.random.default_rng(0).normal(0.0, 1.0, (500, 3))
    for g in got:
        r = rows[g["filename"]]
        cal = Calibration.load(out / r["calibration"])
        scale = np.array([float(g[f"scale.{a}"]) for a in "xyz"])
        offset = np.array([float(g[f"offset.{a}"]) for a in "xyz"])
        np.testing.assert_allclose((raw + offset) * scale, cal.apply(raw), rtol=0, atol=1e-9)
        windows = _ggir_windows(cohort / g["filename"])
        assert float(g["cal.error.start"]) == pytest.approx(_mean_abs_mg(windows) / 1000,
                                                            rel=1e-6)
        assert float(g["cal.error.end"]) == pytest.approx(
            _mean_abs_mg(cal.apply(windows)) / 1000, rel=1e-6)
        assert int(g["n.10sec.windows"]) == len(windows)
        assert float(g["n.hours.considered"]) == pytest.approx(r["hours"])
        assert g["QCmessage"] == r["ggir.message"]
        assert g["device.serial.number"] == (r["serial"] or "")
    back = parse_csv(text)
    cal = Calibration.load(out / rows["wrist1.cwa"]["calibration"])
    np.testing.assert_allclose(from_ggir(back["wrist1"]).apply(raw), cal.apply(raw),
                               atol=1e-9)


def test_rerun_writes_the_same_ggir_table_from_the_records(run, cohort, client, tmp_path):
    _, out, table = run
    again = tmp_path / "again.csv"
    events = []
    batch(str(cohort / "*"), out, scheduler=client, model="gain", ggir_coefficients=again,
          progress=events.append)
    assert events[-1].skipped == 4  # nothing computed again
    assert again.read_text() == table.read_text()


def test_ggir_coefficients_must_be_a_file(cohort, tmp_path):
    with pytest.raises(InputError, match="is a folder; give a file for GGIR's coefficients"):
        batch(cohort / "wrist1.cwa", tmp_path / "out", ggir_coefficients=tmp_path)
    with pytest.raises(InputError, match="its folder does not exist"):
        batch(cohort / "wrist1.cwa", tmp_path / "out",
              ggir_coefficients=tmp_path / "no" / "g.csv")


def test_cli_ggir_coefficients(cohort, client, tmp_path, capsys):
    parser = argparse.ArgumentParser(prog="accelcal")
    register_cli(parser.add_subparsers())
    d = tmp_path / "in"
    d.mkdir()
    for name in ("wrist1.cwa", "flat.cwa"):
        shutil.copy(cohort / name, d / name)
    table = tmp_path / "ggir.csv"
    args = parser.parse_args(["batch", str(d / "*.cwa"), "--out", str(tmp_path / "out"),
                              "--scheduler", client.scheduler.address, "--model", "gain",
                              "--ggir-coefficients", str(table)])
    assert args.func(args) == 4  # one refused
    assert f"GGIR's coefficients -> {table}" in capsys.readouterr().out
    got = list(csv.DictReader(io.StringIO(table.read_text())))
    assert [r["filename"] for r in got] == ["wrist1.cwa"]


def test_cli_batch_runs_ggirs_method_and_a_change_of_method_computes_again(
        cohort, client, tmp_path, capsys):
    """`batch --ggir` is GGIR's method (not an abbreviation of --ggir-coefficients), as
    `calibrate --ggir`; the method is one of the options a resumed batch compares."""
    from accelcal.cli import run as cli_run
    from accelcal.pipeline import calibrate

    src, out = cohort / "wrist3.csv", tmp_path / "out"
    argv = ["batch", str(src), "--out", str(out), "--scheduler", client.scheduler.address]
    assert cli_run([*argv, "--ggir"]) == 0, capsys.readouterr().err
    with warnings.catch_warnings():  # the batch's row holds them: said there
        warnings.simplefilter("ignore", AccelcalWarning)
        single = calibrate(src, method="ggir")
    assert f"1 files: 1 {single.status.value}; 1 computed" in capsys.readouterr().out
    doc = json.loads((out / "wrist3.cal.json").read_text())
    assert doc["model"] == "gain" and doc["provenance"]["method"] == "ggir"
    np.testing.assert_allclose(doc["matrix"], single.calibration.matrix, rtol=0, atol=1e-12)
    np.testing.assert_allclose(doc["offset"], single.calibration.offset, rtol=0, atol=1e-12)
    assert json.loads(doc["provenance"]["batch"]["options"])["method"] == "ggir"
    assert cli_run([*argv, "--ggir"]) == 0
    assert "0 computed, 1 up to date" in capsys.readouterr().out
    assert cli_run(argv) == 0  # the default method: computed again
    assert "1 computed, 0 up to date, 1 rewritten" in capsys.readouterr().out
    doc = json.loads((out / "wrist3.cal.json").read_text())
    assert doc["model"] == "triangular" and "method" not in json.loads(
        doc["provenance"]["batch"]["options"])  # the default: as earlier batches recorded it
    assert cli_run([*argv, "--ggir", "--model", "gain"]) == 2  # --ggir fixes the model
    assert "--ggir fixes the method" in capsys.readouterr().err


def test_warning_text_and_iso_time():
    assert warning_text(["a  b", "c", "a b"]) == "a b | c"
    assert warning_text([]) is None
    assert _iso(1_600_000_000.0) == "2020-09-13T12:26:40.000Z"
    assert _iso(12.5) is None  # relative seconds: no date
    # a device's local clock: with its stated offset, or with none when it states none
    assert _iso(1_600_000_000.0, local=True, zone="-05:00") == "2020-09-13T12:26:40.000-05:00"
    assert _iso(1_600_000_000.0, local=True) == "2020-09-13T12:26:40.000"


def test_raw_counts_have_no_ggir_form(client, tmp_path):
    sim = simulate.free_living(simulate.random_sensor("counts", rng=7), hours=1.0, fs=FS,
                               still_fraction=0.5, rng=7)
    write_table(tmp_path / "counts.csv", sim.recording)
    table = tmp_path / "ggir.csv"
    df = batch(tmp_path / "counts.csv", tmp_path / "out", scheduler=client, model="gain",
               raw_units="counts", ggir_coefficients=table)
    r = _rows(df)["counts.csv"]
    assert r["verdict"] in ("ok", "poor"), r["reason"]
    assert all(r[f"ggir.{k}_{a}"] is None for k in ("scale", "offset") for a in "xyz")
    assert r["ggir.loss_mg"] is None and r["mean_abs_before_mg"] is None
    assert json.loads(r["coefficients"])["raw_units"] == "counts"
    fit = json.loads((tmp_path / "out" / r["calibration"]).read_text())["fit"]
    assert fit["warnings"] and r["warnings"] == " | ".join(fit["warnings"])  # plain text
    assert "AccelcalWarning" not in r["warnings"] and ".py:" not in r["warnings"]
    assert table.read_text() == ",".join(COLUMNS) + "\n"  # no row: GGIR calibrates it


def test_seen_keeps_what_a_pass_read_and_the_stated_zone():
    rec = _day(5).recording
    stream = RecordingStream(lambda: rec.chunks(10_000), rec.fs, rec.units,
                             {"device": "GENEActiv", "serial": 42, "timezone": "GMT+01:00"})
    seen = Seen()
    watched = seen.watch(stream)
    next(iter(watched))  # a pass stopped early
    assert seen.samples == 10_000
    assert sum(len(c) for c in watched) == len(rec)  # the data pass through unchanged
    f = seen.fields()
    assert (f["device"], f["serial"], f["timezone"]) == ("GENEActiv", "42", "GMT+01:00")
    assert f["samples"] == len(rec) and f["hours"] == pytest.approx(len(rec) / FS / 3600)
    assert (f["start"], f["end"]) == (_iso(rec.time[0]), _iso(rec.time[-1]))


def test_refusal_reason_leads_with_the_machine_readable_reason():
    exc = insufficient("too few poses: add poses", "too_few_poses", 3)
    fields = _error_fields(exc)
    assert fields["verdict"] == "refused" and fields["still_periods"] == 3
    assert fields["reason"] == "too_few_poses: too few poses: add poses"
    assert fields["message"] == "too few poses: add poses"
    assert _error_fields(OSError("disk full"))["reason"] == "OSError: disk full"


def test_the_coefficient_table_may_go_into_the_output_folder_batch_makes(tmp_path):
    from accelcal._errors import InputError
    from accelcal.batch import _ggir_target

    out = tmp_path / "results"  # not made yet: batch makes it
    assert _ggir_target(out / "coefficients.csv", out) == (out / "coefficients.csv").resolve()
    with pytest.raises(InputError, match="its folder does not exist"):
        _ggir_target(tmp_path / "elsewhere" / "coefficients.csv", out)


@pytest.fixture(scope="module")
def applied(cohort, client, tmp_path_factory):
    """The cohort's two CWA files, one refused, with apply: (summary, out)."""
    d = tmp_path_factory.mktemp("two")
    for name in ("wrist1.cwa", "flat.cwa"):
        shutil.copy(cohort / name, d / name)
    out = tmp_path_factory.mktemp("applied")
    return batch(str(d / "*.cwa"), out, scheduler=client, model="gain", apply=True), out, d


def test_apply_writes_a_refused_file_uncalibrated_and_flagged(applied):
    import pyarrow.parquet as pq

    from accelcal.io import read

    df, out, d = applied
    rows = _rows(df)
    good, flat = rows["wrist1.cwa"], rows["flat.cwa"]
    assert flat["verdict"] == "refused" and flat["calibrated"] == "flat.calibrated.parquet"
    got = pq.read_table(out / flat["calibrated"])
    assert got.column("uncalibrated").to_pylist() == [True] * SAMPLES
    raw = read(d / "flat.cwa")
    np.testing.assert_array_equal(np.column_stack([got.column(a).to_numpy() for a in "xyz"]),
                                  raw.acc)  # g in, g out: the samples as read
    cal = pq.read_table(out / good["calibrated"])
    assert cal.schema == got.schema  # one schema for the cohort's files
    assert not any(cal.column("uncalibrated").to_pylist())
    # time as `accelcal apply` writes it: the device clock's zone (UTC in these files)
    assert str(got.schema.field("time").type) == "timestamp[us, tz=+00:00]"
    assert got.column("time")[0].as_py().timestamp() == pytest.approx(T0)


def test_skip_refused_and_back_rewrites_only_the_refused_files_output(applied, client):
    _, out, d = applied
    first = (out / "wrist1.calibrated.parquet").stat().st_mtime_ns
    again = batch(str(d / "*.cwa"), out, scheduler=client, model="gain", apply=True,
                  skip_refused=True)
    assert _rows(again)["flat.cwa"]["calibrated"] is None
    assert not (out / "flat.calibrated.parquet").exists()
    assert (out / "flat.refused.json").exists()
    assert (out / "wrist1.calibrated.parquet").stat().st_mtime_ns == first  # up to date
    events = []
    back = batch(str(d / "*.cwa"), out, scheduler=client, model="gain", apply=True,
                 progress=events.append)
    assert events[-1].skipped == 1 and events[-1].refused == 1  # only the refused file
    assert _rows(back)["flat.cwa"]["calibrated"] == "flat.calibrated.parquet"
    assert (out / "flat.calibrated.parquet").exists()
    with pytest.raises(InputError, match=r"skip_refused=True chooses what apply=True writes"):
        batch(str(d / "*.cwa"), out, scheduler=client, skip_refused=True)


def test_timezone_gives_the_device_clocks_zone(cohort, client, tmp_path):
    import pyarrow.parquet as pq

    df = batch(cohort / "wrist1.cwa", tmp_path / "out", scheduler=client, model="gain",
               apply=True, timezone="America/New_York")
    r = _rows(df)["wrist1.cwa"]
    # the clock read 12:26:40 in New York, on summer time (-04:00) in September
    assert r["start"] == "2020-09-13T12:26:40.000-04:00"
    assert r["timezone"] == "America/New_York"
    t = pq.read_table(tmp_path / "out" / r["calibrated"]).column("time")
    assert str(t.type) == "timestamp[us, tz=America/New_York]"
    assert t[0].as_py().timestamp() == pytest.approx(T0 + 4 * 3600)  # the instant, UTC
    with pytest.raises(InputError, match=r"^timezone=\.\.\.: unknown time zone 'Mars/Base'"):
        batch(cohort / "wrist1.cwa", tmp_path / "out", scheduler=client, timezone="Mars/Base")


def test_iso_time_in_a_named_zone():
    # epoch seconds shown in a zone; a device clock of a named zone gets that zone's offset
    assert _iso(1_600_000_000.0, zone="Europe/London") == "2020-09-13T13:26:40.000+01:00"
    assert _iso(1_600_000_000.0, local=True, zone="Europe/London") == \
        "2020-09-13T12:26:40.000+01:00"
    assert _iso(1_610_000_000.0, local=True, zone="Europe/London") == \
        "2021-01-07T06:13:20.000+00:00"  # winter: GMT


def test_reader_warnings_go_into_the_row_not_the_log(client, tmp_path, capfd):
    """A damaged file's reader warning is a fact of its row (plain text), never a
    `file:line: AccelcalWarning:` line on the console, with `apply` reading it twice."""
    from helpers import real

    src = real("GGIRread/ax3_testfile_corrupt_blocks_0_13_14_142_143_144.cwa")
    df = batch(src, tmp_path / "out", scheduler=client, apply=True)
    row = _rows(df)[src.name]
    assert row["warnings"].endswith("6 corrupt blocks skipped (bad checksum or header); "
                                    "their samples are missing")
    assert row["calibrated"] is not None
    assert "AccelcalWarning" not in capfd.readouterr().err


def test_the_end_of_a_recording_through_summer_time_keeps_its_clocks_offset():
    """Set on GMT on 2021-03-27 and read 24 h later (the clocks went forward that night):
    the device's clock reads 23:00 again, the instant is 23:00Z, London shows 00:00 BST."""
    first = 1_616_886_000.0  # 2021-03-27T23:00 on the device's clock
    assert _iso(first, local=True, zone="Europe/London") == "2021-03-27T23:00:00.000+00:00"
    assert _iso(first + 86400, local=True, zone="Europe/London", first=first) == \
        "2021-03-29T00:00:00.000+01:00"


def test_without_apply_the_copies_stay_and_an_older_batchs_parquet_is_redone(applied,
                                                                             client):
    """A run without apply keeps every copy and computes nothing; a calibrated Parquet
    without the `uncalibrated` column (an older batch's) is computed again with apply."""
    import pyarrow.parquet as pq

    _, out, d = applied
    events = []
    batch(str(d / "*.cwa"), out, scheduler=client, model="gain", progress=events.append)
    assert events[-1].skipped == 2
    assert (out / "flat.calibrated.parquet").exists()
    assert (out / "wrist1.calibrated.parquet").exists()
    old = pq.read_table(out / "wrist1.calibrated.parquet").drop_columns(["uncalibrated"])
    pq.write_table(old, out / "wrist1.calibrated.parquet")
    events = []
    batch(str(d / "*.cwa"), out, scheduler=client, model="gain", apply=True,
          progress=events.append)
    assert events[-1].skipped == 1 and events[-1].calibrated == 1  # wrist1 only
    again = pq.read_table(out / "wrist1.calibrated.parquet")
    assert "uncalibrated" in again.column_names and again.num_rows == SAMPLES


def test_ggir_table_of_a_triangular_batch_is_ggirs_own_fit_with_its_true_error(client,
                                                                               tmp_path):
    """A misaligned sensor, calibrated with cross-axis terms: its GGIR row is GGIR's own fit
    on GGIR's windows (not a projection of the calibration, which leaves more error there),
    and the row states the error it really leaves, as GGIR's rule needs."""
    sensor = simulate.random_sensor("g", rng=11, misalignment_deg=3.0)
    rec = simulate.free_living(sensor, hours=2.0, fs=FS, still_fraction=0.5, rng=11).recording
    simulate.write_cwa(tmp_path / "w.cwa", rec, t0=T0)
    table = tmp_path / "ggir.csv"
    df = batch(tmp_path / "w.cwa", tmp_path / "out", scheduler=client, ggir_coefficients=table)
    r = _rows(df)["w.cwa"]
    assert r["verdict"] in ("ok", "poor"), r["reason"]
    full = Calibration.load(tmp_path / "out" / r["calibration"])
    assert abs(full.canonical().matrix[0, 1]) > 0.01  # cross-axis terms GGIR cannot hold
    windows = _ggir_windows(tmp_path / "w.cwa")
    g = parse_csv(table.read_text())["w.cwa"]
    ours = _mean_abs_mg(from_ggir(g).apply(windows))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", accelcal.AccelcalWarning)
        ggir = accelcal.calibrate(tmp_path / "w.cwa", method="ggir")
    assert ours <= 1.1 * _mean_abs_mg(ggir.calibration.apply(windows))
    assert float(g["cal.error.end"]) * 1000 == pytest.approx(ours, rel=1e-6)
    assert float(g["cal.error.start"]) * 1000 == pytest.approx(_mean_abs_mg(windows), rel=1e-6)
    assert int(g["n.10sec.windows"]) == len(windows)
    assert r["ggir.full_error_mg"] == pytest.approx(_mean_abs_mg(full.apply(windows)), rel=1e-6)
    assert r["ggir.loss_mg"] == pytest.approx(ours - r["ggir.full_error_mg"], rel=1e-6)
    f = full.apply(windows)  # the closest per-axis map of the calibration, for comparison
    proj = np.column_stack([np.polyval(np.polyfit(windows[:, i], f[:, i], 1), windows[:, i])
                            for i in range(3)])
    assert ours < _mean_abs_mg(proj)
