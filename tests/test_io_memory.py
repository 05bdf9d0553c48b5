"""Bounded memory on every read path: samples keep the file's type, NPY files stream from
their mapping, Parquet files by row groups; one chunk_size rule; one format registry; the
readers' warnings as records."""

from __future__ import annotations

import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from accelcal import AccelcalWarning, InputError, Recording, find_still, simulate
from accelcal.io import devices, read, read_table, scan, scan_table
from accelcal.io.cwa import BLOCK_SIZE, HEADER_SIZE, scan_cwa
from accelcal.io.geneactiv import scan_geneactiv
from accelcal.io.gt3x import scan_gt3x
from accelcal.model import Calibration
from accelcal.recording import concat


def _flat_cwa(path: Path, n: int = 200) -> None:
    """An Axivity file of `n` samples at rest, z up."""
    rec = Recording(acc=np.tile([0.0, 0.0, 1.0], (n, 1)), fs=100.0, units="g",
                    time=1.7e9 + np.arange(n) / 100.0)
    simulate.write_cwa(path, [rec])


def _session(rng: int = 3) -> np.ndarray:
    """A simulated 16-pose lab session in g, (n, 3) float64 with float32-exact values."""
    sim = simulate.lab_session(simulate.random_sensor("g", rng=rng), rng=rng)
    return sim.recording.acc.astype(np.float32).astype(np.float64)


@pytest.mark.parametrize("dtype", ["float32", "int16", "int32", "float64", ">f4", ">i2"])
def test_npy_keeps_its_sample_type(tmp_path: Path, dtype: str) -> None:
    acc = _session()
    values = (acc * 1000).round() if np.dtype(dtype).kind == "i" else acc
    p = tmp_path / "s.npy"
    np.save(p, values.astype(dtype))
    rec = read(p, fs=100.0)
    native = np.dtype(dtype).newbyteorder("=")  # a big-endian file: in this machine's order
    assert rec.acc.dtype == native and rec.acc.flags.c_contiguous
    np.testing.assert_array_equal(rec.acc, values)
    chunks = list(scan(p, fs=100.0, chunk_size=777))
    assert {c.acc.dtype for c in chunks} == {native}
    np.testing.assert_array_equal(concat(chunks).acc, values)


def test_float32_file_gives_the_still_periods_and_calibration_of_float64(tmp_path):
    """The detector reads float32 in place: the periods are those of the same values in
    float64, bit for bit, and so is the calibrated output."""
    acc = _session()
    p = tmp_path / "s.npy"
    np.save(p, acc.astype(np.float32))
    ref = find_still(acc, fs=100.0)
    for got in (find_still(read(p, fs=100.0)), find_still(scan(p, fs=100.0, chunk_size=5000))):
        assert len(got) == len(ref) > 9
        for name in ("start", "stop", "mean", "std"):
            np.testing.assert_array_equal(getattr(got, name), getattr(ref, name))
    cal = Calibration(np.array([[1.01, 0.002, 0.0], [0.0, 0.99, 0.003], [0.0, 0.0, 1.02]]),
                      np.array([0.01, -0.02, 0.03]))
    np.testing.assert_array_equal(cal.apply(read(p, fs=100.0).acc), cal.apply(acc))


def test_fortran_order_npy_streams_as_it_reads(tmp_path: Path) -> None:
    rng = np.random.default_rng(5)
    arr = np.asfortranarray(np.column_stack([np.arange(10_001) / 50.0,
                                             rng.normal(size=(10_001, 3))]))
    p = tmp_path / "f.npy"
    np.save(p, arr)
    rec = read(p)
    np.testing.assert_array_equal(rec.acc, arr[:, 1:])
    np.testing.assert_array_equal(rec.time, arr[:, 0])
    assert rec.fs == pytest.approx(50.0)
    np.testing.assert_array_equal(concat(list(scan(p, chunk_size=999))).acc, arr[:, 1:])


@pytest.mark.parametrize("dtype", ["float32", ">f4", "int16"])
@pytest.mark.parametrize("time", [False, True])
def test_npy_chunks_are_one_copy_of_the_rows(tmp_path: Path, dtype: str, time: bool) -> None:
    """Each chunk's samples are the one column-major copy the NPY reader made of its rows
    (a view, not copied again on the way to the detector), with the file's values."""
    from accelcal.io._source import axes_of, columns_of

    acc = (_session() * 1000).round() if np.dtype(dtype).kind == "i" else _session()
    arr = np.column_stack([np.arange(len(acc)) / 100.0, acc]) if time else acc
    p = tmp_path / "s.npy"
    np.save(p, arr.astype(dtype))
    chunks = list(scan(p, fs=100.0, chunk_size=1000))
    assert all(not c.acc.flags.owndata and c.acc.flags.f_contiguous for c in chunks)
    np.testing.assert_array_equal(concat(chunks).acc, acc.astype(dtype))
    # columns not one after another in one buffer are copied as before
    block = np.asfortranarray(acc[:10])
    cols = [pa.chunked_array([c]) for c in columns_of(block)]
    np.testing.assert_array_equal(axes_of(cols, block.dtype), block)
    assert axes_of(cols[::-1], block.dtype) is None
    assert axes_of([c.slice(2) for c in cols], block.dtype) is None
    assert axes_of([pa.chunked_array([pa.array(acc[:10, j])]) for j in range(3)],
                   block.dtype) is None


def test_parquet_keeps_float32_and_reads_row_groups_in_order(tmp_path: Path) -> None:
    acc = _session().astype(np.float32)
    n = len(acc)
    tbl = pa.table({"time": np.arange(n) / 100.0, "ax": acc[:, 0], "ay": acc[:, 1],
                    "az": acc[:, 2]})
    p = tmp_path / "s.parquet"
    pq.write_table(tbl, p, row_group_size=3001)
    assert pq.ParquetFile(p).num_row_groups > 5
    rec = read_table(p)
    assert rec.acc.dtype == np.float32 and rec.time.dtype == np.float64
    np.testing.assert_array_equal(rec.acc, acc)
    parts = list(scan_table(p, chunk_size=1234))
    assert max(len(c) for c in parts) == 1234
    np.testing.assert_array_equal(concat(parts).acc, acc)
    np.testing.assert_array_equal(concat(parts).time, np.arange(n) / 100.0)


def test_mixed_or_missing_integer_columns_become_float64(tmp_path: Path) -> None:
    p = tmp_path / "mixed.parquet"
    pq.write_table(pa.table({"x": np.float32([1, 2, 3]), "y": np.float64([0, 0, 0]),
                             "z": np.int16([1, 1, 1])}), p)
    rec = read_table(p, fs=10.0)
    assert rec.acc.dtype == np.float64
    np.testing.assert_array_equal(rec.acc, [[1, 0, 1], [2, 0, 1], [3, 0, 1]])
    q = tmp_path / "holes.parquet"
    pq.write_table(pa.table({"x": pa.array([1, None, 3], pa.int16()),
                             "y": pa.array([0, 0, 0], pa.int16()),
                             "z": pa.array([1, 1, 1], pa.int16())}), q)
    with pytest.raises(InputError, match=r"1 rows hold empty, NaN or infinite values, the "
                                         r"first at row 2"):
        read_table(q, fs=10.0)


def test_reading_numbers_does_not_import_pandas(tmp_path: Path) -> None:
    """pyarrow's pa.array and to_numpy import pandas (30-40 MB); the readers go without."""
    acc = _session()[:5000]
    np.save(tmp_path / "s.npy", acc.astype(np.float32))
    pq.write_table(pa.table({"time": np.arange(5000) / 100.0, "x": acc[:, 0], "y": acc[:, 1],
                             "z": acc[:, 2]}), tmp_path / "s.parquet")
    (tmp_path / "s.csv").write_text("time,x,y,z\n" + "".join(
        f"{i / 100},{a},{b},{c}\n" for i, (a, b, c) in enumerate(acc[:500])))
    code = (
        "import sys\nfrom accelcal.io import read, scan\n"
        f"for name in ('s.npy', 's.parquet', 's.csv'):\n"
        f"    p = {str(tmp_path)!r} + '/' + name\n"
        "    read(p, fs=100.0); [len(c) for c in scan(p, fs=100.0, chunk_size=999)]\n"
        "print('pandas' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


# ----------------------------------------------------------------- one chunk_size rule

BAD_SIZES = [0, -3, 2.5, True, "100", None]


@pytest.mark.parametrize("size", BAD_SIZES, ids=repr)
def test_one_chunk_size_rule_for_every_reader(tmp_path: Path, size: object) -> None:
    table = tmp_path / "t.csv"
    table.write_text("time,x,y,z\n0,0,0,1\n0.01,0,0,1\n")
    cwa = tmp_path / "d.cwa"
    _flat_cwa(cwa)
    calls = [lambda: scan_table(table, chunk_size=size), lambda: scan_device(cwa, size),
             lambda: scan_cwa(cwa, chunk_size=size), lambda: scan_geneactiv(cwa, chunk_size=size),
             lambda: scan_gt3x(cwa, chunk_size=size)]
    if size is not None:  # None: the front doors' default size
        calls += [lambda: read_table(table, chunk_size=size), lambda: scan(table, chunk_size=size)]
    for call in calls:
        with pytest.raises(InputError) as info:
            call()
        assert str(info.value) == f"`chunk_size` must be a positive integer, got {size!r}"


def scan_device(path: Path, size: object):
    return devices.scan_device(path, chunk_size=size)  # type: ignore[arg-type]


# ----------------------------------------------------------------- the format registry


def test_one_registry_names_every_device_format() -> None:
    names = [f.name for f in devices.FORMATS]
    assert names == ["cwa", "geneactiv", "genea", "actigraph", "parmay-matrix"]
    assert devices.SUPPORTED_FORMATS == "Axivity .cwa, GENEActiv .bin, ActiGraph .gt3x/.agdc"
    assert set(devices.DEVICE_SUFFIXES) == {".cwa", ".bin", ".gt3x", ".agdc"}
    from accelcal.io import DEVICE_SUFFIXES

    assert DEVICE_SUFFIXES is devices.DEVICE_SUFFIXES


@pytest.mark.parametrize(("head", "name"), [
    (b"MD" + (1020).to_bytes(2, "little") + bytes(1020), "cwa"),
    (b"Device Identity\r\nDevice Unique Serial Code:1\r\n", "geneactiv"),
    (b"GENEA/1.0\n", "genea"),
    (b"PK\x03\x04" + bytes(100), "actigraph"),
    (bytes(512) + b"MDTC" + bytes(100), "parmay-matrix"),
    (b"time,x,y,z\n", "unknown"),
])
def test_detect_format_from_the_registry(tmp_path: Path, head: bytes, name: str) -> None:
    p = tmp_path / "f.bin"
    p.write_bytes(head)
    assert devices.detect_format(p) == name
    if name in ("genea", "parmay-matrix", "unknown"):
        for reader in (devices.read_device, devices.scan_device):
            with pytest.raises(InputError, match=r"supported device files: Axivity \.cwa"):
                reader(p)


# ----------------------------------------------------------------- messages and notices


def test_device_files_refuse_columns_by_keyword(tmp_path: Path) -> None:
    cwa = tmp_path / "d.cwa"
    _flat_cwa(cwa)
    with pytest.raises(InputError, match=r"d.cwa: columns=\.\.\. applies to tables"):
        read(cwa, columns="x,y,z")


def test_a_corrupt_block_warns_with_a_notice(tmp_path: Path) -> None:
    cwa = tmp_path / "d.cwa"
    n = 4000
    _flat_cwa(cwa, n)
    data = bytearray(cwa.read_bytes())
    data[HEADER_SIZE + 3 * BLOCK_SIZE + 40] ^= 0x5A  # a sample byte: the checksum fails
    cwa.write_bytes(bytes(data))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        stream = scan_cwa(cwa, chunk_size=1000)
    ours = [w.message for w in caught if issubclass(w.category, AccelcalWarning)]
    assert len(ours) == 1 and "1 corrupt blocks skipped" in str(ours[0])
    assert ours[0].kind == "corrupt-data" and "copy the file again" in ours[0].fix
    assert stream.metadata["corrupt_blocks"] == 1


@pytest.mark.parametrize("short_first", [True, False])
def test_text_read_whole_whatever_its_rows_estimate(tmp_path: Path, short_first: bool) -> None:
    """Text is read into arrays sized from the file's size over its first rows' length:
    rows longer (or shorter) further on grow (or trim) them, with the same samples."""
    rng = np.random.default_rng(2)
    n = 60_000
    acc = rng.normal(size=(n, 3))
    def row(i: int, a: float, b: float, c: float) -> str:
        if (i < n // 2) == short_first:
            return f"{i / 100},{a:.2f},{b:.2f},{c:.2f}\n"
        return f"{i / 100},{a:.17g},{b:.17g},{c:.17g}\n"

    lines = [row(i, *v) for i, v in enumerate(acc)]
    p = tmp_path / "t.csv"
    p.write_text("time,x,y,z\n" + "".join(lines))
    assert p.stat().st_size > 1 << 18  # beyond the sniffed head: the row count is estimated
    rec = read_table(p)
    ref = concat(list(scan_table(p, chunk_size=7000)))
    assert len(rec) == len(lines) == len(ref)
    np.testing.assert_array_equal(rec.acc, ref.acc)
    np.testing.assert_array_equal(rec.time, ref.time)
    assert rec.acc.flags.c_contiguous


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf, 1e30])
def test_a_chunk_s_extremes_find_non_finite_and_huge_samples(tmp_path: Path, bad) -> None:
    """The reader's checks from each chunk's extremes: a NaN or an infinity is refused as
    such, a huge finite value as beyond any sensor's range, each at its row."""
    acc = _session().astype(np.float32)
    acc[4321, 1] = bad
    p = tmp_path / "s.npy"
    np.save(p, acc)
    what = "beyond any sensor's range" if np.isfinite(bad) else "NaN or infinite"
    with pytest.raises(InputError, match=what) as err:
        list(scan(p, fs=100.0, chunk_size=1000))
    assert "4322" in str(err.value)
