"""Table readers and writers: accelcal.io.tables, accelcal.io.writers and the front door."""

from __future__ import annotations

import gzip
import hashlib
import re
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from accelcal import AccelcalWarning, InputError, Recording
from accelcal._units import MAX_RAW
from accelcal.io import TableWriter, read, read_table, scan, scan_table, write_table
from accelcal.recording import concat


def _rec(n: int = 50, *, time: bool = True, temperature: bool = False, pose: bool = False):
    rng = np.random.default_rng(1)
    return Recording(
        acc=rng.normal(size=(n, 3)),
        fs=100.0,
        time=np.arange(n) / 100.0 + 3.0 if time else None,
        temperature=rng.normal(25, 1, n) if temperature else None,
        pose=(np.arange(n) % 7 - 1).astype(np.int8) if pose else None,
    )


def _same(a: Recording, b: Recording) -> None:
    np.testing.assert_array_equal(a.acc, b.acc)
    for name in ("time", "temperature", "pose"):
        x, y = getattr(a, name), getattr(b, name)
        assert (x is None) == (y is None), name
        if x is not None:
            np.testing.assert_array_equal(x, y)


def _write(path: Path, text: str) -> Path:
    path.write_text(text, encoding="utf-8")
    return path


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


# ------------------------------------------------------------------ round trips


@pytest.mark.parametrize("suffix", [".csv", ".tsv", ".parquet"])
def test_round_trip_tables(tmp_path: Path, suffix: str) -> None:
    rec = _rec(temperature=True, pose=True)
    out = tmp_path / f"rec{suffix}"
    write_table(out, rec)
    back = read_table(out)
    _same(rec, back)
    assert back.fs == pytest.approx(100.0)
    assert back.acc.dtype == np.float64 and back.acc.flags.c_contiguous
    assert back.metadata["format"] == suffix[1:]


@pytest.mark.parametrize("time", [True, False])
def test_round_trip_npy(tmp_path: Path, time: bool) -> None:
    rec = _rec(time=time)
    out = tmp_path / "rec.npy"
    write_table(out, rec)
    assert np.load(out).shape == (50, 4 if time else 3)
    back = read_table(out, fs=None if time else 100.0)
    _same(rec, back)


def test_custom_names_round_trip(tmp_path: Path) -> None:
    out = tmp_path / "named.csv"
    write_table(out, _rec(), names=("acc_x_g", "acc_y_g", "acc_z_g"))
    assert out.read_text().splitlines()[0] == "time,acc_x_g,acc_y_g,acc_z_g"
    back = read_table(out)
    assert back.units == "g"
    _same(_rec(), back)


# every value a sensor can read (beyond MAX_RAW a reader refuses the file: a test of its own)
finite = st.floats(-MAX_RAW, MAX_RAW, allow_nan=False, allow_infinity=False, width=64)


@settings(max_examples=40, deadline=None)
@given(acc=arrays(np.float64, st.tuples(st.integers(1, 20), st.just(3)), elements=finite))
def test_csv_round_trip_property(tmp_path_factory: pytest.TempPathFactory, acc: np.ndarray):
    out = tmp_path_factory.mktemp("prop") / "p.csv"
    write_table(out, Recording(acc=acc, fs=1.0))
    back = read_table(out, fs=1.0)
    np.testing.assert_array_equal(back.acc, acc)


def test_table_writer_streams_chunks(tmp_path: Path) -> None:
    rec = _rec(1000, temperature=True)
    for suffix in (".csv", ".parquet", ".npy"):
        out = tmp_path / f"big{suffix}"
        with TableWriter.open(out) as w:
            for chunk in rec.chunks(77):
                w.write(chunk)
        back = read_table(out)
        np.testing.assert_array_equal(back.acc, rec.acc)
        np.testing.assert_array_equal(back.time, rec.time)


def test_write_table_accepts_stream(tmp_path: Path) -> None:
    src = tmp_path / "in.csv"
    write_table(src, _rec(300))
    out = tmp_path / "out.parquet"
    write_table(out, scan_table(src, chunk_size=40))
    _same(read_table(src), read_table(out))


# ------------------------------------------------------------------ failed writes


def test_failed_write_leaves_nothing(tmp_path: Path) -> None:
    out = tmp_path / "bad.csv"
    bad = Recording(acc=np.zeros((4, 2)), fs=1.0)
    with pytest.raises(InputError, match=r"\(n, 3\)"):
        write_table(out, bad)
    assert list(tmp_path.iterdir()) == []


def test_exception_in_writer_block_keeps_old_file(tmp_path: Path) -> None:
    out = tmp_path / "keep.parquet"
    write_table(out, _rec(10))
    before = _sha(out)
    with pytest.raises(RuntimeError), TableWriter.open(out) as w:
        w.write(_rec(20))
        raise RuntimeError("interrupted")
    assert _sha(out) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["keep.parquet"]


def test_writer_refuses_changing_columns(tmp_path: Path) -> None:
    out = tmp_path / "mixed.csv"
    with pytest.raises(InputError, match="same columns"), TableWriter.open(out) as w:
        w.write(_rec(5))
        w.write(_rec(5, time=False))
    assert list(tmp_path.iterdir()) == []


def test_writer_unknown_extension(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="extension"):
        write_table(tmp_path / "x.xlsx", _rec())


# ------------------------------------------------------------------ column names

ALIASES = [
    ("x", "y", "z"),
    ("ax", "ay", "az"),
    ("acc_x", "acc_y", "acc_z"),
    ("accel_x", "accel_y", "accel_z"),
    ("accx", "accy", "accz"),
    ("acceleration_x", "acceleration_y", "acceleration_z"),
    ("Accelerometer X", "Accelerometer Y", "Accelerometer Z"),
    ("x_axis", "y_axis", "z_axis"),
    ("X", "Y", "Z"),
    ("ACC_X", "ACC_Y", "ACC_Z"),
]


@pytest.mark.parametrize("names", ALIASES)
def test_column_aliases(tmp_path: Path, names: tuple[str, str, str]) -> None:
    f = _write(tmp_path / "a.csv", f"gyro_x,{','.join(names)},gyro_y\n9,1,2,3,9\n8,4,5,6,8\n")
    rec = read_table(f, fs=10.0)
    np.testing.assert_array_equal(rec.acc, [[1, 2, 3], [4, 5, 6]])
    assert rec.metadata["columns"]["x"] == names[0]


@pytest.mark.parametrize(
    ("names", "units"),
    [
        (("x (g)", "y (g)", "z (g)"), "g"),
        (("acc_x_mps2", "acc_y_mps2", "acc_z_mps2"), "m/s^2"),
        (("ax [m/s^2]", "ay [m/s^2]", "az [m/s^2]"), "m/s^2"),
        (("x_counts", "y_counts", "z_counts"), "counts"),
        (("x", "y", "z"), "unknown"),
    ],
)
def test_units_from_header(tmp_path: Path, names: tuple[str, ...], units: str) -> None:
    f = _write(tmp_path / "u.csv", f"{','.join(names)}\n1,2,3\n")
    assert read_table(f, fs=1.0).units == units
    if units in ("g", "m/s^2"):  # norms of 3.7 are no gravity in the header's units
        with pytest.warns(AccelcalWarning, match=re.escape(f"the acceleration in {units} (")):
            assert read_table(f, fs=1.0, units="counts").units == "counts"
    else:
        assert read_table(f, fs=1.0, units="counts").units == "counts"


@pytest.mark.parametrize("tname", ["time", "timestamp", "t", "seconds", "time (s)", "Time_s"])
def test_time_and_temperature_names(tmp_path: Path, tname: str) -> None:
    f = _write(tmp_path / "t.csv", f"{tname},x,y,z,temp\n0,1,2,3,20\n0.5,1,2,3,21\n1.0,1,2,3,22\n")
    rec = read_table(f)
    assert rec.fs == pytest.approx(2.0)
    np.testing.assert_array_equal(rec.time, [0, 0.5, 1.0])
    np.testing.assert_array_equal(rec.temperature, [20, 21, 22])


def test_time_unit_from_header(tmp_path: Path) -> None:
    f = _write(tmp_path / "ms.csv", "time (ms),x,y,z\n0,1,2,3\n10,1,2,3\n20,1,2,3\n")
    assert read_table(f).fs == pytest.approx(100.0)


@pytest.mark.parametrize(("scale", "unit"), [(1e3, "ms"), (1e6, "us"), (1e9, "ns")])
def test_epoch_times_detected(tmp_path: Path, scale: float, unit: str) -> None:
    t0 = 1_700_000_000
    rows = "".join(f"{int((t0 + k * 0.01) * scale)},1,2,3\n" for k in range(20))
    rec = read_table(_write(tmp_path / f"{unit}.csv", "timestamp,x,y,z\n" + rows))
    assert rec.time[0] == pytest.approx(t0)
    assert rec.fs == pytest.approx(100.0, rel=1e-3)


def test_iso_times(tmp_path: Path) -> None:
    f = _write(
        tmp_path / "iso.csv",
        "timestamp,x,y,z\n2024-01-31T12:00:00.000,1,2,3\n"
        "2024-01-31T12:00:00.020,1,2,3\n2024-01-31T12:00:00.040,1,2,3\n",
    )
    rec = read_table(f)
    assert rec.time[0] == pytest.approx(1706702400.0)
    assert rec.fs == pytest.approx(50.0)


def test_iso_times_with_zone_and_headerless(tmp_path: Path) -> None:
    f = _write(
        tmp_path / "z.csv",
        "2024-01-31 13:00:00+01:00,1,2,3,7,7\n2024-01-31 13:00:01+01:00,4,5,6,7,7\n",
    )
    rec = read_table(f)
    assert rec.time[0] == pytest.approx(1706702400.0)
    np.testing.assert_array_equal(rec.acc, [[1, 2, 3], [4, 5, 6]])


def test_pose_column(tmp_path: Path) -> None:
    f = _write(
        tmp_path / "p.csv", "x,y,z,pose\n1,2,3,+x\n1,2,3,-X\n1,2,3,\n1,2,3,-z\n1,2,3,unknown\n"
    )
    np.testing.assert_array_equal(read_table(f, fs=1.0).pose, [0, 1, -1, 5, -1])


def test_columns_override(tmp_path: Path) -> None:
    f = _write(tmp_path / "o.csv", "a,b,c,d,clock,heat\n1,2,3,4,0,30\n5,6,7,8,1,31\n")
    rec = read_table(f, columns=["B", "c", "d"], fs=1.0)
    np.testing.assert_array_equal(rec.acc, [[2, 3, 4], [6, 7, 8]])
    rec = read_table(f, columns="d,c,b", fs=1.0)
    np.testing.assert_array_equal(rec.acc[0], [4, 3, 2])
    rec = read_table(
        f, columns={"x": "a", "y": "b", "z": "c", "time": "clock", "temperature": "heat"}
    )
    np.testing.assert_array_equal(rec.time, [0, 1])
    np.testing.assert_array_equal(rec.temperature, [30, 31])


@pytest.mark.parametrize(
    ("text", "suffix"),
    [
        ("x;y;z\n1;2;3\n4;5;6\n", ".csv"),
        ("x\ty\tz\n1\t2\t3\n4\t5\t6\n", ".txt"),
        ("x y z\n1   2 3\n 4 5\t6\n", ".txt"),
        ("1,2,3\n4,5,6\n", ".csv"),
        ("# comment\nx,y,z\n1,2,3\n4,5,6\n", ".csv"),
    ],
)
def test_delimiters(tmp_path: Path, text: str, suffix: str) -> None:
    rec = read_table(_write(tmp_path / f"d{suffix}", text), fs=1.0)
    np.testing.assert_array_equal(rec.acc, [[1, 2, 3], [4, 5, 6]])


def test_gzip_csv(tmp_path: Path) -> None:
    f = tmp_path / "g.csv.gz"
    f.write_bytes(gzip.compress(b"t,x,y,z\n0,1,2,3\n0.1,4,5,6\n"))
    assert read_table(f).fs == pytest.approx(10.0)


@pytest.mark.parametrize("keep", [0.5, 0.99, 30, 11])  # of the compressed bytes: share, count
def test_truncated_gzip_is_one_input_error(tmp_path: Path, keep: float) -> None:
    rng = np.random.default_rng(0)
    rows = "".join(f"{i / 50:.2f},{a:.6f},{b:.6f},{c:.6f}\n" for i, (a, b, c) in
                   enumerate(rng.normal(0, 1, (20_000, 3))))
    data = gzip.compress(("t,x,y,z\n" + rows).encode())
    f = tmp_path / "cut.csv.gz"
    f.write_bytes(data[: int(keep * len(data)) if keep < 1 else int(keep)])
    msg = (f"{f}: the gzip stream is damaged or cut short (Truncated compressed stream); "
           "copy the file again, or compress the table again from its source")
    with pytest.raises(InputError) as err:
        read_table(f)
    assert str(err.value) == msg
    with pytest.raises(InputError) as err:  # found when the stream is opened or while read
        for _ in scan_table(f, chunk_size=1000):
            pass
    assert str(err.value) == msg


def test_parquet_timestamp_and_pose_columns(tmp_path: Path) -> None:
    out = tmp_path / "ts.parquet"
    table = pa.table(
        {
            "timestamp": pa.array(np.array([0, 10, 20], dtype="datetime64[ms]")),
            "ax": [1.0, 2.0, 3.0],
            "ay": [1, 2, 3],
            "az": [1.0, 2.0, 3.0],
            "pose": ["+y", None, "-y"],
        }
    )
    pq.write_table(table, out)
    rec = read_table(out)
    assert rec.fs == pytest.approx(100.0)
    np.testing.assert_array_equal(rec.pose, [2, -1, 3])


# ------------------------------------------------------------------ real data


def test_imu_tk_ascii_mat(realdata: Path) -> None:
    path = realdata / "imu_tk" / "xsens_acc.mat"
    before = _sha(path)
    rec = read(path)
    assert len(rec) == 51175
    assert rec.fs == pytest.approx(100.0, rel=1e-3)
    np.testing.assert_array_equal(rec.acc[0], [33108, 33329, 36429])
    assert rec.time[0] == pytest.approx(0.02984)
    stream = scan(path, chunk_size=10_000)
    assert stream.fs == pytest.approx(100.0, rel=1e-3)
    _same(rec, concat(stream))
    assert _sha(path) == before


def test_actigraph_csv_preamble(realdata: Path) -> None:
    rec = read(realdata / "pygt3x" / "neo.csv")
    assert rec.fs == 30.0
    np.testing.assert_array_equal(rec.acc[0], [-0.015, 0.029, -1.006])


# ------------------------------------------------------------------ chunked scans


@pytest.mark.parametrize("suffix", [".csv", ".parquet", ".npy", ".txt"])
@pytest.mark.parametrize("chunk", [1, 7, 1000])
def test_scan_equals_read(tmp_path: Path, suffix: str, chunk: int) -> None:
    out = tmp_path / f"s{suffix}"
    write_table(out, _rec(123, temperature=suffix != ".npy"))
    whole = read_table(out)
    stream = scan_table(out, chunk_size=chunk)
    sizes = [len(c) for c in stream]
    assert max(sizes) <= chunk and sum(sizes) == 123
    _same(whole, concat(stream))
    _same(whole, concat(stream))  # every pass restarts
    assert stream.fs == pytest.approx(whole.fs)


def test_scan_error_in_a_later_chunk(tmp_path: Path) -> None:
    rows = "".join(f"{k * 0.01},1,2,3\n" for k in range(20_000)) + "0.0,1,2,3\n"
    stream = scan_table(_write(tmp_path / "late.csv", "t,x,y,z\n" + rows), chunk_size=5000)
    with pytest.raises(InputError, match=r"goes back at row 20001 \(line 20002\)"):
        list(stream)


# ------------------------------------------------------------------ bad input


def _bad(tmp_path: Path, name: str, content: str | bytes) -> Path:
    f = tmp_path / name
    if isinstance(content, bytes):
        f.write_bytes(content)
    else:
        f.write_text(content)
    return f


BAD = [
    ("empty.csv", "", "empty"),
    ("blank.csv", "\n\n", "empty"),
    ("header.csv", "x,y,z\n", "only a header"),
    ("one.csv", "x\n1\n2\n", "one column"),
    ("two.csv", "a,b\n1,2\n", "only 2 column"),
    ("names.csv", "a,b,c\n1,2,3\n", "columns=.x,y,z."),
    ("text.csv", "t,x,y,z\n0,1,2,3\n1,1,oops,3\n", r"'y' holds text 'oops' at row 2 \(line 3\)"),
    ("nan.csv", "t,x,y,z\n0,1,2,3\n1,1,nan,3\n2,1,2,\n3,inf,2,3\n", "3 rows.*first at row 2"),
    ("back.csv", "t,x,y,z\n0,1,2,3\n1,1,2,3\n0.5,1,2,3\n", "time goes back at row 3"),
    ("pose.csv", "x,y,z,pose\n1,2,3,+x\n1,2,3,up\n", "pose 'up' at row 2"),
    ("notime.csv", "x,y,z\n1,2,3\n", "fs=\\.\\.\\."),
    ("badtime.csv", "time,x,y,z\nnoon,1,2,3\n", "ISO date-time"),
    ("ragged.csv", "x,y,z\n1,2,3\n4,5\n", "fields"),
    ("bin.mat", b"MATLAB 5.0 MAT-file, Platform: GLNXA64\x00\x00\x01", "MATLAB"),
    ("bin.dat", b"\x00\x01\x02\x03garbage", "binary"),
    ("bad.npy", b"\x93NUMPY junk", "NPY"),
    ("bad.parquet", b"PAR1 not really", "Parquet"),
]


@pytest.mark.parametrize(("name", "content", "word"), BAD, ids=[b[0] for b in BAD])
def test_bad_input(tmp_path: Path, name: str, content: str | bytes, word: str) -> None:
    f = _bad(tmp_path, name, content)
    before = _sha(f)
    for reader in (read_table, scan_table, read):
        with pytest.raises(InputError, match=word) as info:
            reader(f)
        msg = str(info.value)
        assert "\n" not in msg and str(f) in msg
    assert _sha(f) == before


def test_missing_file_and_directory(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="no such file"):
        read(tmp_path / "nope.csv")
    with pytest.raises(InputError, match="directory"):
        read(tmp_path)


def test_zero_samples_parquet_and_npy(tmp_path: Path) -> None:
    pq.write_table(
        pa.table({"x": pa.array([], pa.float64()), "y": [], "z": []}), tmp_path / "e.parquet"
    )
    np.save(tmp_path / "e.npy", np.zeros((0, 3)))
    for f in ("e.parquet", "e.npy"):
        with pytest.raises(InputError, match="zero samples"):
            read(tmp_path / f, fs=1.0)


def test_npy_bad_shape(tmp_path: Path) -> None:
    np.save(tmp_path / "s.npy", np.zeros((5, 2)))
    with pytest.raises(InputError, match=r"\(n, 3\)"):
        read(tmp_path / "s.npy", fs=1.0)


def test_parquet_text_cell(tmp_path: Path) -> None:
    pq.write_table(
        pa.table({"x": ["1", "2", "bad"], "y": [1.0] * 3, "z": [1.0] * 3}), tmp_path / "t.parquet"
    )
    with pytest.raises(InputError, match="'bad' at row 3"):
        read(tmp_path / "t.parquet", fs=1.0)


@pytest.mark.parametrize(
    ("kwargs", "word"),
    [
        ({"fs": -1}, "`fs` must be positive"),
        ({"units": "furlongs"}, "`units`"),
        ({"chunk_size": 0}, "`chunk_size`"),
        ({"columns": ["x", "y"]}, "`columns`"),
        ({"columns": ["x", "y", "q"]}, "no column 'q'"),
        ({"columns": {"x": "x", "y": "y"}}, "`columns` mapping"),
    ],
)
def test_bad_arguments(tmp_path: Path, kwargs: dict, word: str) -> None:
    f = _write(tmp_path / "ok.csv", "x,y,z\n1,2,3\n")
    with pytest.raises(InputError, match=word):
        read(f, **{"fs": 1.0, **kwargs})


def test_device_extension_dispatch(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import sys
    import types

    calls: list[tuple[str, dict]] = []
    fake = types.ModuleType("accelcal.io.devices")
    fake.read_device = lambda path, **kw: calls.append(("read", kw)) or "R"  # type: ignore[attr-defined]
    fake.scan_device = lambda path, **kw: calls.append(("scan", kw)) or "S"  # type: ignore[attr-defined]
    monkeypatch.setitem(sys.modules, "accelcal.io.devices", fake)
    import accelcal.io as aio

    monkeypatch.setattr(aio, "devices", fake, raising=False)
    assert read(tmp_path / "a.CWA", fs=50.0) == "R"
    assert scan(tmp_path / "a.gt3x") == "S"
    assert calls == [("read", {"fs": 50.0}), ("scan", {})]


@pytest.mark.parametrize("preamble", ["", "# exported by a logger\n# units: g\n"])
def test_long_csv_has_a_row_estimate_for_progress(tmp_path: Path, preamble: str) -> None:
    # longer than the head the reader sniffs, so the exact count is unknown until the end
    rng = np.random.default_rng(3)
    n = 60_000
    acc = rng.normal(0.0, 0.5, (n, 3))
    body = "\n".join(f"{i / 100:.2f},{x:.6f},{y:.6f},{z:.6f}" for i, (x, y, z) in
                     enumerate(acc))
    p = tmp_path / "long.csv"
    p.write_text(preamble + "t,x,y,z\n" + body + "\n")
    stream = scan(p)
    assert stream.n_samples is None
    assert stream.n_estimate is not None
    assert abs(stream.n_estimate - n) < 0.03 * n
    assert sum(len(c) for c in stream) == n
    short = tmp_path / "short.csv"
    short.write_text("t,x,y,z\n0,1,2,3\n1,1,2,3\n")
    assert scan(short).n_samples == 2


@pytest.mark.parametrize("fmt", ["parquet", "csv"])
def test_flag_columns_hold_one_value_on_every_row(tmp_path: Path, fmt: str) -> None:
    out = tmp_path / f"f.{fmt}"
    with TableWriter.open(out, flags={"uncalibrated": True, "checked": False}) as w:
        for n in (3, 4):
            w.write(Recording(acc=np.zeros((n, 3)), fs=1.0))
    t = pq.read_table(out) if fmt == "parquet" else None
    if t is not None:
        assert t.column("uncalibrated").to_pylist() == [True] * 7
        assert t.column("checked").to_pylist() == [False] * 7
    else:
        lines = out.read_text().splitlines()
        assert lines[0] == "x,y,z,uncalibrated,checked" and lines[1].endswith(",true,false")
    with pytest.raises(InputError, match=r"`flags` must not reuse the recording's columns"):
        TableWriter.open(tmp_path / "g.parquet", flags={"time": True})
    assert not (tmp_path / "g.parquet").exists()
