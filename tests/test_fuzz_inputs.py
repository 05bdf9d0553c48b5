"""Wrong files, wrong units and damaged inputs at the readers and the fit's front door.

Each case builds its bad input from simulated data in a temporary folder (the reproducers
of ../shared/fuzz are used as well where present) and runs it through the command line as
a user would: the answer is one line (``accelcal: error: ...``, after any warnings), exit
2 (bad input) or 3 (data that cannot support the request), no traceback, no output left
behind and the input untouched; or, where the damage leaves something readable, a reading
with a warning that says what was lost or corrected.
"""

from __future__ import annotations

import itertools
import json
import re
import shutil
import sys
import warnings
import zipfile
from dataclasses import replace
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

import accelcal
from accelcal import AccelcalWarning, InputError, simulate
from accelcal.io import read, scan, write_table
from helpers import REAL, cli_call, sha256

FUZZ = REAL.parent / "fuzz"


def fuzz_file(name: str, tmp_path: Path) -> Path:
    """A copy of a reproducer of ../shared/fuzz in `tmp_path`; skip when it is absent."""
    src = FUZZ / name
    if not src.is_file():
        pytest.skip(f"../shared/fuzz/{name} is absent")
    dst = tmp_path / name
    shutil.copyfile(src, dst)
    return dst


def refused(capsys, *argv, code: int = 2) -> str:
    """Run the command line; assert one error line with exit `code` (warnings before it
    allowed), no traceback, and no output file or temporary left; return the message."""
    outputs = [Path(a) for k, a in itertools.pairwise(argv) if k in ("-o", "--output")]
    inputs = {Path(a): _digest(a) for a in argv if _is_file(a)}
    got, out, err = cli_call(capsys, *argv)
    assert got == code, (got, err)
    assert "Traceback" not in out + err, err
    lines = err.splitlines()
    errors = [ln for ln in lines if not ln.startswith("accelcal: warning: ")]
    assert len(errors) == 1 and errors[0] == lines[-1], err
    assert errors[0].startswith("accelcal: error: "), err
    for o in outputs:
        assert not o.exists() and not list(o.parent.glob(f".{o.name}.*.tmp")), o
    for p, digest in inputs.items():
        assert _digest(p) == digest, p
    return errors[0].removeprefix("accelcal: error: ")


def _digest(path: object) -> str | None:
    try:
        return sha256(Path(str(path)))
    except OSError:  # a file made unreadable on purpose
        return None


def _is_file(a: object) -> bool:
    try:
        return Path(str(a)).is_file()
    except (OSError, ValueError):
        return False


def lab(units: str = "g", rng: int = 1) -> simulate.Simulation:
    return simulate.lab_session(simulate.random_sensor(units, rng=rng), n_poses=12, fs=25.0,
                                rng=rng)


def write_lab(path: Path, units: str = "g", names: tuple[str, ...] | None = None) -> Path:
    """A simulated lab session as a table; column names with the units by default."""
    rec = lab(units).recording
    write_table(path, rec, names=names or tuple(f"{a} ({units})" for a in "xyz"))
    return path


@pytest.fixture
def cal_json(tmp_path: Path, capsys) -> Path:
    """A calibration written by `accelcal calibrate -o`."""
    data = write_lab(tmp_path / "lab.csv")
    out = tmp_path / "cal.json"
    code, _, err = cli_call(capsys, "calibrate", data, "-o", out)
    assert code == 0, err
    return out


# ------------------------------------------------------------------------ 1. wrong units


def test_raw_units_against_the_header_and_the_norms_are_refused(tmp_path, capsys):
    data = write_lab(tmp_path / "lab.csv")  # x (g) ... and norms near 1
    msg = refused(capsys, "calibrate", data, "--raw-units", "m/s^2", "-o", tmp_path / "c.json")
    assert "the readings' norms are about 0.9" in msg and "g, not m/s^2" in msg
    assert "drop --raw-units m/s^2" in msg and "give --raw-units g" in msg
    msg = refused(capsys, "calibrate", data, "--raw-units", "counts", "-o", tmp_path / "c.json")
    assert "its header gives the acceleration in g ('x (g)')" in msg
    assert "they are not counts; drop --raw-units counts" in msg
    for command in ("still", "info"):
        assert "g, not m/s^2" in refused(capsys, command, data, "--raw-units", "m/s^2")
    # units that agree with both are taken as before
    code, _, err = cli_call(capsys, "calibrate", data, "--raw-units", "g")
    assert code == 0 and err == ""


def test_counts_given_as_g_name_the_counts(tmp_path, capsys):
    data = write_lab(tmp_path / "counts.csv", "counts", names=("x", "y", "z"))
    med = np.median(np.linalg.norm(read(data).acc[:10_000], axis=1))
    msg = refused(capsys, "calibrate", data, "--raw-units", "g", "-o", tmp_path / "c.json")
    assert f"the readings' norms are about {med:.3g}" in msg
    assert "raw counts, not g; drop --raw-units g" in msg and "give --raw-units counts" in msg
    code, _, _ = cli_call(capsys, "calibrate", data, "--raw-units", "counts")
    assert code == 0


def test_imu_tk_counts_given_as_g(capsys):
    path = REAL / "imu_tk" / "xsens_acc.mat"
    if not path.is_file():
        pytest.skip("../shared/realdata/imu_tk is absent")
    msg = refused(capsys, "calibrate", path, "--raw-units", "g")
    assert "raw counts, not g" in msg and "--raw-units counts" in msg


def test_given_units_that_the_norms_bear_out_correct_a_wrong_header(tmp_path, capsys):
    right = write_lab(tmp_path / "right.csv")
    wrong = write_lab(tmp_path / "wrong.csv", names=("x (m/s^2)", "y (m/s^2)", "z (m/s^2)"))
    with pytest.warns(AccelcalWarning, match=r"header gives the acceleration in m/s\^2 .*"
                                             r"fit g, as given: read as g"):
        res = accelcal.calibrate(wrong, raw_units="g")
    ref = accelcal.calibrate(right)
    np.testing.assert_array_equal(res.calibration.matrix, ref.calibration.matrix)
    assert res.calibration.raw_units == "g"


@pytest.mark.parametrize("told", ["g", "m/s^2"])
def test_front_door_refuses_units_the_samples_contradict(told):
    sim = lab("counts")
    frame = pytest.importorskip("polars").DataFrame(sim.recording.acc, schema=["x", "y", "z"])
    for data in (sim.recording.acc, sim.recording, frame):
        with pytest.raises(InputError, match=rf"raw counts, not {re.escape(told)}; drop "):
            accelcal.calibrate(data, fs=sim.recording.fs, raw_units=told)
    g = lab("g")
    with pytest.raises(InputError, match=r"g, not m/s\^2; drop raw_units='m/s\^2'"):
        accelcal.calibrate(g.recording.acc, fs=g.recording.fs, raw_units="m/s^2")
    assert accelcal.calibrate(sim.recording.acc, fs=sim.recording.fs,
                              raw_units="counts").status.value == "ok"


# --------------------------------------------------------- 2. swapped or wrong files


@pytest.fixture
def cwa(tmp_path: Path) -> Path:
    return simulate.write_cwa(tmp_path / "rec.cwa", lab().recording)


def test_swapped_apply_arguments_say_so(tmp_path, capsys, cal_json, cwa):
    out = tmp_path / "x.parquet"
    msg = refused(capsys, "apply", cwa, cal_json, "-o", out)
    assert msg == (f"{cwa} is a recording (an Axivity .cwa file) and {cal_json} an accelcal "
                   f"calibration: give the calibration first, then the recording: accelcal "
                   f"apply {cal_json} {cwa} -o OUT")
    table = tmp_path / "lab.csv"
    msg = refused(capsys, "apply", table, cal_json, "-o", out)
    assert msg.startswith(f"{table} is a recording (a table with x, y, z columns) and ")


def test_a_recording_where_a_calibration_belongs(tmp_path, capsys, cal_json, cwa):
    out = tmp_path / "x.csv"
    for rec in (cwa, tmp_path / "lab.csv"):  # a device file; a table (read as GGIR's)
        msg = refused(capsys, "apply", rec, tmp_path / "lab.csv", "-o", out)
        assert msg.startswith(f"{rec}: is a recording (")
        assert msg.endswith("not a calibration: give the calibration (the JSON file accelcal "
                            "calibrate -o writes) first, then the recording (accelcal apply "
                            "CAL INPUT -o OUT)")
    msg = refused(capsys, "export", "--format", "ggir", cwa)
    assert msg.startswith(f"{cwa}: is a recording (an Axivity .cwa file), not a calibration")
    with pytest.raises(InputError, match=r"is a recording .* not a calibration"):
        accelcal.Calibration.load(cwa)


def test_a_calibration_where_a_recording_belongs(tmp_path, capsys, cal_json):
    for command in ("calibrate", "still", "info"):
        msg = refused(capsys, command, cal_json)
        assert msg == (f"{cal_json}: is an accelcal calibration, not a recording: give it as "
                       "the calibration (accelcal apply CAL INPUT -o OUT; in Python, "
                       "accelcal.Calibration.load)")
    noise = tmp_path / "noise.json"
    noise.write_text('{"axes": {}}')
    assert "is a JSON file, not a recording" in refused(capsys, "calibrate", noise)


def test_a_ggir_table_where_a_recording_belongs(tmp_path, capsys, cal_json):
    from accelcal.ggir import parse_csv

    table = tmp_path / "coef.csv"
    code, _, err = cli_call(capsys, "export", "--format", "ggir", cal_json, "-o", table)
    assert code == 0, err
    msg = refused(capsys, "apply", cal_json, table, "-o", tmp_path / "x.csv")
    assert msg.startswith(f"{table}: is a GGIR coefficient table, not a recording: give it as "
                          "the calibration")
    # given where it belongs, the table applies; and parse_csv takes its path
    code, _, err = cli_call(capsys, "apply", table, tmp_path / "lab.csv", "-o",
                            tmp_path / "x.csv")
    assert code == 0, err
    assert parse_csv(table) == parse_csv(str(table)) == parse_csv(table.read_text())
    msg = refused(capsys, "export", "--format", "c", table)
    assert "is a GGIR coefficient table, not an accelcal calibration" in msg


def test_parse_csv_of_files_that_are_not_tables(tmp_path, cal_json, cwa):
    from accelcal.ggir import parse_csv

    with pytest.raises(InputError, match=r"cal.json: is JSON \(an accelcal calibration\?\)"):
        parse_csv(cal_json)
    with pytest.raises(InputError, match=r"rec.cwa: is not a text file"):
        parse_csv(str(cwa))
    with pytest.raises(InputError, match=r"missing.csv: no such file"):
        parse_csv("missing.csv")


def test_files_are_told_by_their_content(tmp_path, cal_json, cwa):
    from accelcal.io._sniff import sniff

    write_table(tmp_path / "r.parquet", lab().recording)
    np.save(tmp_path / "r.npy", lab().recording.acc)
    named = {cal_json: "calibration", cwa: "recording", tmp_path / "lab.csv": "recording",
             tmp_path / "r.parquet": "recording", tmp_path / "r.npy": "recording"}
    for path, kind in named.items():
        odd = path.with_name(path.stem + "_renamed.txt")  # by content, not by name
        shutil.copyfile(path, odd)
        assert sniff(odd).kind == kind, odd


def test_reproducer_gt3x_as_calibration(tmp_path, capsys, cal_json):
    small = REAL / "pygt3x" / "small.gt3x"
    if not small.is_file():
        pytest.skip("../shared/realdata/pygt3x is absent")
    msg = refused(capsys, "apply", small, cal_json, "-o", tmp_path / "x.parquet")
    assert "is a recording (an ActiGraph .gt3x/.agdc file) and" in msg


# --------------------------------------------------------------- 3. damaged Parquet


def parquet_rows(path: Path, *, time: bool = True, codec: str = "snappy",
                 checksums: bool = False) -> pa.Table:
    """A simulated session as Parquet in row groups of 500 rows, pages of about 100 rows."""
    rec = lab().recording
    cols = {"x": rec.acc[:, 0], "y": rec.acc[:, 1], "z": rec.acc[:, 2]}
    table = pa.table({"time": np.arange(len(rec)) / rec.fs, **cols} if time else cols)
    pq.write_table(table, path, compression=codec, row_group_size=500, data_page_size=800,
                   write_batch_size=100, use_dictionary=False, write_page_checksum=checksums)
    return table


def damage(path: Path, group: int, column: str, where: str) -> None:
    """Overwrite bytes of one column chunk: its first page's header ("header") or the last
    bytes of its last page ("tail")."""
    meta = pq.ParquetFile(path).metadata.row_group(group)
    chunk = next(meta.column(i) for i in range(meta.num_columns)
                 if meta.column(i).path_in_schema == column)
    data = bytearray(path.read_bytes())
    if where == "header":
        at = chunk.data_page_offset
        data[at:at + 12] = b"\xff" * 12
    else:
        at = chunk.data_page_offset + chunk.total_compressed_size - 12
        data[at:at + 8] = bytes(b ^ 0x5A for b in data[at:at + 8])
    path.write_bytes(bytes(data))


@pytest.mark.parametrize("codec", ["snappy", "zstd", "gzip", "lz4", "brotli", "none"])
def test_damaged_parquet_page_keeps_the_other_row_groups(tmp_path, capsys, codec):
    path = tmp_path / "rec.parquet"
    table = parquet_rows(path, codec=codec)
    damage(path, 1, "x", "header")
    with pytest.warns(AccelcalWarning, match=r"damaged Parquet data from row 501 \(.*\): 500 "
                                             rf"of {table.num_rows} rows"):
        rec = read(path)
    time = table.column("time").to_numpy()
    keep = np.r_[0:500, 1000:table.num_rows]  # the rows of every row group but the second
    np.testing.assert_array_equal(rec.time, time[keep])
    np.testing.assert_array_equal(rec.acc[:, 0], table.column("x").to_numpy()[keep])
    code, _, err = cli_call(capsys, "still", path)
    assert code == 0 and "Traceback" not in err
    assert err.startswith(f"accelcal: warning: {path}: damaged Parquet data from row 501")
    for command in ("info", "calibrate"):
        code, _, err = cli_call(capsys, command, path)
        assert code in (0, 3) and "Traceback" not in err, err


@pytest.mark.parametrize(("codec", "checksums"), [("gzip", False), ("none", True)])
def test_damage_inside_a_row_group_keeps_the_pages_before_it(tmp_path, codec, checksums):
    path = tmp_path / "rec.parquet"
    table = parquet_rows(path, codec=codec, checksums=checksums)
    damage(path, 2, "y", "tail")  # the last page of row group 3
    with pytest.warns(AccelcalWarning, match=r"damaged Parquet data from row 1\d\d\d"):
        rec = read(path)
    time = table.column("time").to_numpy()
    gap = int(np.argmax(np.diff(rec.time) > 0.05))  # the last row read before the loss
    assert np.searchsorted(time, rec.time[gap]) >= 1000
    assert np.all(np.isin(rec.time, time)) and len(table) - 500 < len(rec) < len(table)


def test_damaged_parquet_without_time_stops_at_the_damage(tmp_path):
    path = tmp_path / "rec.parquet"
    table = parquet_rows(path, time=False)
    damage(path, 1, "z", "header")
    with pytest.warns(AccelcalWarning, match="without a time column, the rows after the "
                                             "damage cannot be placed"):
        rec = read(path, fs=25.0)
    np.testing.assert_array_equal(rec.acc, np.column_stack(
        [table.column(a).to_numpy()[:500] for a in "xyz"]))


def test_parquet_damaged_everywhere_is_one_line(tmp_path, capsys):
    path = tmp_path / "rec.parquet"
    parquet_rows(path)
    for group in range(pq.ParquetFile(path).metadata.num_row_groups):
        damage(path, group, "time", "header")
    for command in ("info", "still", "calibrate"):
        msg = refused(capsys, command, path)
        assert "the Parquet data are damaged and no row can be read" in msg


@pytest.mark.parametrize("name", ["parquet_damaged_page.parquet",
                                  "parquet_corrupt_snappy.parquet"])
def test_parquet_reproducers(tmp_path, capsys, name):
    path = fuzz_file(name, tmp_path)
    for command in ("info", "still", "calibrate"):
        code, _, err = cli_call(capsys, command, path)
        assert code in (0, 2, 3) and "Traceback" not in err, err
        assert "damaged" in err


# -------------------------------------------------------------------- 4. NPY headers


def npy_with_header(path: Path, header: bytes) -> Path:
    """An .npy of 100 (n, 4) float rows whose header dict is `header` (padded as numpy
    pads it)."""
    body = np.zeros((100, 4)).tobytes()
    pad = 64 - (10 + len(header) + 1) % 64
    head = header + b" " * pad + b"\n"
    path.write_bytes(b"\x93NUMPY\x01\x00" + len(head).to_bytes(2, "little") + head + body)
    return path


@pytest.mark.parametrize(("header", "match"), [
    (b"{'descr': '<f8', 'fortran_order': False, 'shape': (100, 4), 'x': (}",
     r"the NPY header does not parse \(TokenError"),
    (b"{'descr': '<f8', 'fortran_order': False, 'shape': (100, 4), ", "does not parse"),
    (b"{'descr': '<f8', 'fortran_order': False, 'shape': (-100, 4), }",
     r"shape \(-100, 4\) has a negative length"),
    (b"{'descr': '<f8', 'fortran_order': False, 'shape': (10**23, 4), }", "does not parse"),
    (b"{'descr': '<f8', 'fortran_order': False, 'shape': (100000000000000000000000, 4), }",
     r"says 100000000000000000000000 rows \(3200000000000000000000000 bytes\), but the file "
     r"holds 3200 bytes"),
    (b"{'descr': '<f8', 'fortran_order': False, 'shape': (1000, 4), }",
     r"says 1000 rows .* cut short"),
    (b"{'descr': '<m8[s]', 'fortran_order': False, 'shape': (100, 4), }",
     r"NPY dtype timedelta64\[s\] is not real numbers"),
    (b"{'descr': '|b1', 'fortran_order': False, 'shape': (100, 4), }", "is not real numbers"),
])
def test_npy_headers(tmp_path, capsys, header, match):
    path = npy_with_header(tmp_path / "a.npy", header)
    with pytest.raises(InputError, match=match):
        scan(path)
    for command in ("info", "still", "calibrate"):
        msg = refused(capsys, command, path, "--fs", "25")
        assert msg.startswith(f"{path}: ")


def test_npy_header_flipped_bytes(tmp_path, capsys):
    good = tmp_path / "good.npy"
    np.save(good, lab().recording.acc)
    data = good.read_bytes()
    for i in range(10, data.index(b"\n") - 1):  # every byte of the header dict
        bad = tmp_path / "bad.npy"
        bad.write_bytes(data[:i] + bytes([data[i] ^ 0x55]) + data[i + 1:])
        got, _, err = cli_call(capsys, "info", bad, "--fs", "25")
        assert got in (0, 2) and "Traceback" not in err, (i, err)


@pytest.mark.parametrize("name", ["npy_neg_shape.npy", "npy_huge_shape.npy",
                                  "npy_bad_header.npy"])
def test_npy_reproducers(tmp_path, capsys, name):
    path = fuzz_file(name, tmp_path)
    for command in ("info", "calibrate"):
        assert "NPY" in refused(capsys, command, path, "--fs", "25")


# ---------------------------------------------------------------- 5. gyroscope numerics


@pytest.fixture
def imu_csv(tmp_path, capsys) -> Path:
    path = tmp_path / "imu.csv"
    code, _, err = cli_call(capsys, "simulate", "imu", "-o", path, "--poses", "14", "--fs",
                            "50", "--seed", "2")
    assert code == 0, err
    return path


def with_columns(src: Path, dst: Path, change) -> Path:
    import polars as pl

    frame = pl.read_csv(src)
    frame.with_columns(change(frame)).write_csv(dst)
    return dst


def test_dead_gyroscope_is_named(tmp_path, capsys, imu_csv):
    import polars as pl

    dead = with_columns(imu_csv, tmp_path / "dead.csv",
                        lambda f: [pl.lit(0.0).alias(c) for c in ("gx", "gy", "gz")])
    for command, out in (("calibrate", "out.json"), ("report", "out.html")):
        msg = refused(capsys, command, dead, "-o", tmp_path / out)
        assert msg.startswith("the gyroscope reads constant 0 on every axis: a dead or "
                              "disabled gyroscope")
    one = with_columns(imu_csv, tmp_path / "one.csv", lambda f: [pl.lit(12.0).alias("gz")])
    assert "reads constant 12 on its z axis" in refused(capsys, "calibrate", one)
    code, _, err = cli_call(capsys, "calibrate", dead, "--no-gyro")
    assert code == 0, err


def test_gyroscope_beyond_any_range(tmp_path, capsys, imu_csv):
    import polars as pl

    huge = with_columns(imu_csv, tmp_path / "huge.csv",
                        lambda f: [pl.col(c) * 1e300 for c in ("gx", "gy", "gz")])
    msg = refused(capsys, "calibrate", huge, "--gyro-model", "full+g")
    assert msg.startswith(f"{huge}: the gyroscope reads ") and "beyond any sensor's range" in msg


def test_gyroscope_front_door(imu_csv):
    from accelcal.gyro import calibrate_gyro

    rec = read(imu_csv)
    acc = accelcal.calibrate(rec.acc, fs=rec.fs)
    with pytest.raises(InputError, match="reads constant 0 on every axis"):
        calibrate_gyro(rec.acc, np.zeros_like(rec.gyro), acc, fs=rec.fs)
    with pytest.raises(InputError, match=r"`gyro` holds 1e\+300 at row 0: beyond any"):
        calibrate_gyro(rec.acc, np.full_like(rec.gyro, 1e300), acc, fs=rec.fs,
                       model="full+g")


def test_gyro_zero_reproducer(tmp_path, capsys):
    path = fuzz_file("gyro_zero.csv", tmp_path)
    for command, out in (("calibrate", "out.json"), ("report", "out.html")):
        msg = refused(capsys, command, path, "-o", tmp_path / out)
        assert "reads constant 0 on every axis" in msg


# ----------------------------------------------------------------- 6. calibration JSON


@pytest.mark.parametrize(("key", "value", "match"), [
    ("provenance", [1, 2], r"`provenance` must be a JSON object .* got a list"),
    ("still", "means", r"`still` must be a JSON object .* got a string"),
    ("fit", 3, r"`fit` must be a JSON object .* got a number"),
    ("provenance", {"input": 7}, r"`provenance.input` must be text, got a number"),
])
def test_calibration_blocks_are_checked_where_the_file_is_read(tmp_path, capsys, cal_json,
                                                               key, value, match):
    doc = json.loads(cal_json.read_text())
    doc[key] = value
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(doc))
    for argv in (("export", "--format", "ggir", bad), ("export", "--format", "c", bad),
                 ("apply", bad, tmp_path / "lab.csv", "-o", tmp_path / "x.csv")):
        msg = refused(capsys, *argv)
        assert msg.startswith(f"{bad}: calibration ")
    with pytest.raises(InputError, match=match):
        accelcal.Calibration.load(bad)


def test_provenance_list_reproducer(tmp_path, capsys):
    path = fuzz_file("cal_provenance_list.json", tmp_path)
    assert "`provenance` must be a JSON object" in refused(capsys, "export", "--format",
                                                           "ggir", path)


# ------------------------------------------------------------- 7. ActiGraph sample rate


def synth_gt3x(path: Path, rate: int, stated: str | None) -> Path:
    from test_io_gt3x import INFO, synth_log
    from test_io_gt3x import synth_gt3x as write

    info = INFO.replace("Sample Rate: 30\r\n", "" if stated is None else
                        f"Sample Rate: {stated}\r\n")
    return write(path, synth_log(120, rate=rate), info=info)


@pytest.mark.parametrize("stated", ["30.5", "30", None])
def test_misstated_sample_rate_is_corrected_from_the_records(tmp_path, capsys, stated):
    right = synth_gt3x(tmp_path / "right.gt3x", 60, "60")
    wrong = synth_gt3x(tmp_path / "wrong.gt3x", 60, stated)
    said = "has no Sample Rate" if stated is None else f"says Sample Rate: {stated}"
    note = rf"info.txt {said} but its log records hold 60 samples each second: read at 60 Hz"
    ref = read(right)
    for reader in (read, scanned):
        with pytest.warns(AccelcalWarning, match=note):
            rec = reader(wrong)
        assert rec.fs == ref.fs == 60.0
        np.testing.assert_array_equal(rec.time, ref.time)
        np.testing.assert_array_equal(rec.acc, ref.acc)
    code, out, err = cli_call(capsys, "info", wrong)
    assert code == 0 and "rate      60 Hz" in out
    assert err.startswith(f"accelcal: warning: {wrong}: info.txt {said} but")


def scanned(path: Path):
    """The whole recording as `scan` gives it, chunk by chunk, at the stream's rate."""
    from accelcal.recording import concat

    stream = scan(path, chunk_size=1000)
    return replace(concat(stream), fs=stream.fs)


def test_records_of_mixed_lengths_against_the_stated_rate_are_refused(tmp_path, capsys):
    from test_io_gt3x import INFO, synth_log
    from test_io_gt3x import synth_gt3x as write

    log = synth_log(60, rate=30) + synth_log(60, rate=60, t0=1_600_000_060)[25:]
    path = write(tmp_path / "mixed.gt3x", log, info=INFO.replace("Sample Rate: 30",
                                                                 "Sample Rate: 45"))
    msg = refused(capsys, "info", path)
    assert "log records hold from 30 to 60 samples: the sample rate cannot be told" in msg


def test_actigraph2_records_without_a_sample_rate(tmp_path):
    src = REAL / "pygt3x" / "ISM_Enabled.gt3x"
    if not src.is_file():
        pytest.skip("../shared/realdata/pygt3x is absent")
    dst = tmp_path / "no_rate.gt3x"
    with zipfile.ZipFile(src) as z, zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as out:
        for item in z.infolist():
            body = z.read(item.filename)
            if item.filename == "info.txt":
                body = b"".join(ln for ln in body.splitlines(keepends=True)
                                if not ln.startswith(b"Sample Rate"))
            out.writestr(item, body)
    ref = read(src)
    for reader in (read, scanned):
        with pytest.warns(AccelcalWarning, match="info.txt has no Sample Rate but its log "
                                                 "records hold 30 samples each second"):
            rec = reader(dst)
        assert rec.fs == ref.fs
        np.testing.assert_array_equal(rec.time, ref.time)
        np.testing.assert_array_equal(rec.acc, ref.acc)


@pytest.mark.parametrize("name", ["gt3x_rate_30.5.gt3x", "gt3x_no_sample_rate.gt3x"])
def test_gt3x_rate_reproducers(tmp_path, capsys, name):
    path = fuzz_file(name, tmp_path)
    code, _, err = cli_call(capsys, "info", path)
    assert code == 0 and "accelcal: warning:" in err and "Traceback" not in err
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", AccelcalWarning)
        rec = read(path)
    assert rec.fs == pytest.approx(1 / np.median(np.diff(rec.time)), rel=1e-3)


# ------------------------------------------------------------------- 8. misdiagnosed


def test_ros2_bag_with_a_broken_metadata_yaml(tmp_path, capsys):
    rosbag2 = pytest.importorskip("rosbags.rosbag2")
    typesys = pytest.importorskip("rosbags.typesys")
    bag = tmp_path / "bag"
    store = typesys.get_typestore(typesys.Stores.ROS2_HUMBLE)
    t = store.types
    with rosbag2.Writer(bag, version=8, storage_plugin=rosbag2.StoragePlugin.SQLITE3) as w:
        conn = w.add_connection("/imu", "sensor_msgs/msg/Imu", typestore=store)
        v, q = t["geometry_msgs/msg/Vector3"], t["geometry_msgs/msg/Quaternion"]
        for i in range(50):
            ns = 1_700_000_000_000_000_000 + i * 10_000_000
            stamp = t["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)
            msg = t["sensor_msgs/msg/Imu"](
                header=t["std_msgs/msg/Header"](stamp=stamp, frame_id="imu"),
                orientation=q(x=0.0, y=0.0, z=0.0, w=1.0), orientation_covariance=np.zeros(9),
                angular_velocity=v(0.0, 0.0, 0.0), angular_velocity_covariance=np.zeros(9),
                linear_acceleration=v(0.0, 0.0, 9.81),
                linear_acceleration_covariance=np.zeros(9))
            w.write(conn, ns, store.serialize_cdr(msg, "sensor_msgs/msg/Imu"))
    code, _, err = cli_call(capsys, "info", bag)
    assert code == 0, err
    (bag / "metadata.yaml").write_text("::: [ not yaml")
    for target in (bag, bag / "metadata.yaml"):
        for command in ("info", "calibrate"):
            msg = refused(capsys, command, target)
            assert msg.startswith(f"{bag / 'metadata.yaml'}: is not valid YAML (expected ',' "
                                  "or ']', but got '<stream end>' at line 1, column 15)")
            assert "ros2 bag reindex" in msg and "database" not in msg


@pytest.mark.parametrize("scale", [1e307, 1e200, 1e12])
def test_values_beyond_any_sensor_are_refused_before_detection(tmp_path, capsys, scale):
    rec = lab().recording
    acc = rec.acc.copy()
    acc[300:320] *= scale
    path = tmp_path / "big.csv"
    write_table(path, rec.__class__(acc=acc, fs=rec.fs, units="g", time=rec.time))
    for command in ("info", "still", "calibrate"):
        msg = refused(capsys, command, path)
        assert msg.startswith(f"{path}: the acceleration reads ")
        assert "at row 301 (line 302): beyond any sensor's range" in msg
    with pytest.raises(InputError, match=r"`data` reads .* in the block from sample 300: "
                                         "beyond any sensor's range"):
        accelcal.calibrate(acc, fs=rec.fs)
    with pytest.raises(InputError, match="beyond any sensor's range"):
        accelcal.find_still(acc, fs=rec.fs)


@pytest.mark.parametrize(("columns", "match"), [
    ([f"c{i}" for i in range(100_000)],
     r"no x, y, z acceleration columns among the 100,000 columns of its first line "
     r"\('c0', 'c1', 'c2', \.\.\.; [\d,]+ bytes\)"),
    (["time", "x", "y", "z", *(f"c{i}" for i in range(100_000))],
     r"its header has 100,004 columns, a line of [\d,]+ bytes: longer than the 256 kB"),
])
def test_a_header_of_100000_columns(tmp_path, capsys, columns, match):
    path = tmp_path / "wide.csv"
    row = ",".join("0" for _ in columns)
    path.write_text(",".join(columns) + "\n" + row + "\n" + row + "\n")
    for command in ("info", "calibrate"):
        msg = refused(capsys, command, path)
        assert msg.startswith(f"{path}: ") and re.search(match, msg), msg


# ----------------------------------------------------------- input paths that fail


def path_cases(tmp_path: Path) -> dict[str, tuple[Path, str]]:
    """Inputs no reader can open, each with the words of its message."""
    loop = tmp_path / "loop"
    loop.symlink_to(tmp_path / "loop2")
    (tmp_path / "loop2").symlink_to(loop)
    broken = tmp_path / "broken.csv"
    broken.symlink_to(tmp_path / "nowhere.csv")
    long = tmp_path / ("a" * 300 + ".csv")
    latin = Path(str(tmp_path / "lat") + "\udce9.csv")  # b"lat\xe9.csv": Latin-1
    shutil.copyfile(tmp_path / "lab.csv", latin)
    return {
        "loop": (loop, "is a loop of symbolic links"),
        "broken": (broken, "is a symbolic link to "),
        "long": (long, "the file name is 304 bytes long, more than a file system allows"),
        "latin-1": (latin, r"the file name is not UTF-8 text (byte 0xe9"),
    }


@pytest.mark.skipif(sys.platform != "linux", reason="file names as Linux keeps them")
@pytest.mark.parametrize("case", ["loop", "broken", "long", "latin-1"])
def test_inputs_that_cannot_be_opened(tmp_path, capsys, cal_json, case):
    path, words = path_cases(tmp_path)[case]
    for argv in (("info", path), ("calibrate", path, "-o", tmp_path / "c2.json"),
                 ("still", path), ("apply", cal_json, path, "-o", tmp_path / "x.csv"),
                 ("apply", path, tmp_path / "lab.csv", "-o", tmp_path / "x.csv")):
        msg = refused(capsys, *argv)
        assert words in msg, (argv, msg)


def test_an_unreadable_input(tmp_path, capsys, cal_json, monkeypatch):
    import os

    data = tmp_path / "lab.csv"
    if os.geteuid() != 0:
        data.chmod(0)
    else:  # root reads every file: make this one fail as a network share would
        real_open = Path.open

        def deny(self, *args, **kwargs):
            if self.name == data.name:
                raise PermissionError(13, "Permission denied", str(self))
            return real_open(self, *args, **kwargs)

        monkeypatch.setattr(Path, "open", deny)
    for argv in (("info", data), ("calibrate", data, "-o", tmp_path / "c2.json"),
                 ("apply", cal_json, data, "-o", tmp_path / "x.csv")):
        msg = refused(capsys, *argv)
        assert msg.startswith(f"{data}: ") and "ermission denied" in msg, msg
