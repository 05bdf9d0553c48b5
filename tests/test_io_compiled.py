"""The compiled device decoders against their numpy references, sample for sample.

Each chunked device reader has two decoders: the compiled one (`accelcal._kernels`, what
`scan_device` uses) and the numpy one it replaced, kept as the reference. On every real
file of ../shared/realdata, on simulated files and on damaged copies (bytes flipped or set,
blocks zeroed, duplicated or cut, the damage of tests/test_fuzz_readers.py and damage aimed
at the format's fields), both must give the same outcome: the same refusal (the same
message), or the same warnings, the same metadata, the same number of samples and the same
samples, times, temperatures and gyroscope readings to the bit, in chunks of any size.
"""

from __future__ import annotations

import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from accelcal import simulate
from accelcal._errors import AccelcalWarning, InputError
from accelcal._kernel_path import kernels
from accelcal.io import _gt3x_decode, _gt3x_log, cwa, geneactiv, gt3x
from accelcal.io._geneactiv_pages import _parse_compiled, _texts
from accelcal.io._readers import ScanStart
from accelcal.recording import Recording, concat
from helpers import REAL, needs_real, real
from test_fuzz_readers import mutate, mutate_log, mutations

if not hasattr(kernels, "cwa_decode"):  # the numpy kernels: no compiled decoder to compare
    pytest.skip("the compiled extension is not built (or ACCELCAL_KERNELS=numpy)",
                allow_module_level=True)
_kernels = kernels

CWA_FILES = sorted(str(p.relative_to(REAL)) for p in REAL.glob("*/*.cwa")) if REAL.is_dir() \
    else []
SIZES = (7, 1000, 10**6)


def outcome(scan, path: Path, size: int, units: str | None) -> tuple[Any, ...]:
    """What a reader gives for `path`: ("refused", message), or ("read", warnings, metadata
    without the reader's name, n_samples, chunk lengths, the arrays joined)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", AccelcalWarning)
        try:
            stream = scan(ScanStart.of(path, size, units))
            chunks = list(stream)
        except InputError as exc:
            return ("refused", str(exc))
    said = [str(w.message) for w in caught]
    meta = {k: v for k, v in stream.metadata.items() if k != "reader"}
    joined = concat(chunks)
    arrays = {k: getattr(joined, k) for k in ("acc", "time", "temperature", "gyro")}
    return ("read", said, meta, stream.n_samples, [len(c) for c in chunks], joined.units,
            arrays, [c.metadata["chunk_start"] for c in chunks])


def assert_same(scans: tuple[Any, Any], path: Path, sizes=SIZES, units=None) -> str:
    """The compiled (`scans[0]`) and the reference reader agree on `path`; returns which
    outcome it was."""
    for size in sizes:
        got, want = (outcome(scan, path, size, units) for scan in scans)
        assert got[:2] == want[:2]
        if got[0] == "refused":
            return "refused"
        assert got[2:6] == want[2:6] and got[7] == want[7]
        for name, a in got[6].items():
            b = want[6][name]
            assert (a is None) == (b is None), name
            if a is not None:
                assert a.shape == b.shape and np.array_equal(a, b, equal_nan=True), name
    return "read"


CWA = (lambda start: cwa._scan(start, native=True), lambda start: cwa._scan(start, native=False))


def compiled_cwa(path: Path) -> bool:
    """Whether the compiled decoder reads `path` (files whose blocks run forward)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", AccelcalWarning)
        return cwa._scan(ScanStart.of(path, 1000, None), native=True).metadata["reader"] \
            .endswith("(compiled)")


# --------------------------------------------------------------------------------------
# Axivity .cwa


@needs_real
@pytest.mark.parametrize("rel", CWA_FILES)
@pytest.mark.parametrize("units", [None, "m/s^2"])
def test_cwa_real_files(rel, units):
    p = real(rel)
    assert compiled_cwa(p)
    assert assert_same(CWA, p, units=units) == "read"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", AccelcalWarning)
        rec = concat(cwa.scan_cwa(p, units=units))
    assert rec.acc.dtype == (np.float32 if units is None else np.float64)  # float32: exact


def sim_cwa(path: Path, fs: float = 50.0, hours: float = 0.2, rng: int = 4) -> Path:
    sim = simulate.free_living(hours=hours, fs=fs, rng=rng)
    return simulate.write_cwa(path, sim.recording, t0=1_650_000_000)


@pytest.mark.parametrize("fs", [12.5, 100.0, 400.0])
def test_cwa_simulated_files_at_any_rate(tmp_path, fs):
    p = sim_cwa(tmp_path / "sim.cwa", fs=fs, hours=0.05)
    assert compiled_cwa(p)
    assert assert_same(CWA, p, sizes=(1, 4321, 10**6)) == "read"


def blocks_of(data: bytes) -> np.ndarray:
    body = np.frombuffer(data, np.uint8, offset=cwa.HEADER_SIZE)
    return body[: body.size // cwa.BLOCK_SIZE * cwa.BLOCK_SIZE].reshape(-1, cwa.BLOCK_SIZE).copy()


def with_blocks(data: bytes, blocks: np.ndarray, tail: bytes = b"") -> bytes:
    return data[: cwa.HEADER_SIZE] + blocks.tobytes() + tail


def fix_sums(blocks: np.ndarray) -> None:
    words = blocks.view("<u2")
    words[:, -1] = 0
    words[:, -1] = (-words.sum(axis=1, dtype=np.uint32)) & 0xFFFF


def damage_field(data: bytes, how: str, rng: np.random.Generator) -> bytes:
    """`data` (a .cwa file) with one kind of damage aimed at the blocks' fields."""
    blocks = blocks_of(data)
    view = blocks.view(cwa.BLOCK_DTYPE)[:, 0]
    i = int(rng.integers(1, len(blocks) - 1))
    if how == "checksum":
        blocks[i, int(rng.integers(30, 500))] ^= 0x10
    elif how == "magic":
        blocks[i, 0] = 0
        fix_sums(blocks[i : i + 1])
    elif how == "date":
        view["timestamp"][i] = 0x0FFFFFFF  # month 3, day 31 ... hour 31: not a time
        fix_sums(blocks[i : i + 1])
    elif how == "short block":
        view["sample_count"][i] = int(rng.integers(0, 40))
        fix_sums(blocks[i : i + 1])
    elif how == "count beyond the block":
        view["sample_count"][i] = 500
        fix_sums(blocks[i : i + 1])
    elif how == "layout":
        view["axes_bps"][i] = 0x30  # a packed block in a 16-bit file: read as the first
        fix_sums(blocks[i : i + 1])
    elif how == "rate":
        view["rate"][i] ^= 0x01
        fix_sums(blocks[i : i + 1])
    elif how == "offset":
        view["timestamp_offset"][i] += int(rng.integers(-300, 300))
        fix_sums(blocks[i : i + 1])
    elif how == "fraction":
        view["fractional"][i] ^= 0x7FFF
        fix_sums(blocks[i : i + 1])
    elif how == "temperature":
        view["temperature"][i] = int(rng.integers(0, 0xFFFF))
        fix_sums(blocks[i : i + 1])
    elif how == "block twice":
        blocks = np.concatenate([blocks[: i + 1], blocks[i : i + 1], blocks[i + 1 :]])
    elif how == "swapped":
        blocks[[i, i + 1]] = blocks[[i + 1, i]]
    elif how == "partial block":
        return with_blocks(data, blocks, blocks[i, :200].tobytes())
    else:  # a run of blocks written as zeros
        blocks[i : i + int(rng.integers(1, 30))] = 0
    return with_blocks(data, blocks)


FIELD_DAMAGE = ["checksum", "magic", "date", "short block", "count beyond the block",
                "layout", "rate", "offset", "fraction", "temperature", "block twice",
                "swapped", "partial block", "zeros"]


@pytest.mark.parametrize("how", FIELD_DAMAGE)
def test_cwa_damaged_fields(tmp_path, how):
    # the simulated file (16-bit) and, when present, a packed and a 6-axis real file
    sources = [sim_cwa(tmp_path / "sim.cwa")]
    for rel in ("GGIRread/ax3_testfile.cwa", "scikit-digital-health/ax6_sample.cwa"):
        if (REAL / rel).is_file():
            sources.append(REAL / rel)
    rng = np.random.default_rng(len(how))
    for src in sources:
        p = tmp_path / f"damaged_{src.name}"
        p.write_bytes(damage_field(src.read_bytes(), how, rng))
        assert_same(CWA, p, sizes=(7, 1000, 10**6))


@pytest.mark.parametrize("how", ["checksum", "magic", "date", "zeros", "partial block"])
def test_cwa_corrupt_blocks_stay_on_the_compiled_decoder(tmp_path, how):
    # damage that only costs blocks: the compiled decoder reads on, warning as the numpy one
    p = tmp_path / "damaged.cwa"
    p.write_bytes(damage_field(sim_cwa(tmp_path / "sim.cwa").read_bytes(), how,
                               np.random.default_rng(1)))
    assert compiled_cwa(p)
    assert assert_same(CWA, p, sizes=(1000,)) == "read"


def test_cwa_blocks_written_twice_go_to_the_numpy_decoder(tmp_path):
    data = sim_cwa(tmp_path / "sim.cwa").read_bytes()
    p = tmp_path / "twice.cwa"
    p.write_bytes(data + data[cwa.HEADER_SIZE :])
    assert not compiled_cwa(p)
    with pytest.warns(AccelcalWarning, match="repeat times already read"):
        meta = cwa.scan_cwa(p).metadata
    assert meta["reader"] == "accelcal.io.cwa (numpy)" and meta["repeated_samples_dropped"] > 0


@settings(max_examples=60, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(ops=mutations(), real_file=st.booleans())
def test_cwa_mutated_files(tmp_path_factory, ops, real_file):
    folder = tmp_path_factory.mktemp("cwa")
    src = REAL / "GGIRread/ax3_testfile.cwa"
    data = src.read_bytes() if real_file and src.is_file() else \
        sim_cwa(folder / "sim.cwa", hours=0.05).read_bytes()
    p = folder / "mutant.cwa"
    p.write_bytes(mutate(data, ops))
    assert_same(CWA, p, sizes=(333, 10**6))


def test_cwa_file_growing_between_passes(tmp_path):
    src = sim_cwa(tmp_path / "sim.cwa", hours=0.1)
    data = src.read_bytes()
    blocks = blocks_of(data)
    p = tmp_path / "grow.cwa"
    p.write_bytes(with_blocks(data, blocks[:100]))
    stream = cwa.scan_cwa(p, chunk_size=3000)
    assert stream.n_samples == 8000
    p.write_bytes(with_blocks(data, blocks))  # a logger still writing
    grown = concat(list(stream))
    assert len(grown) == len(blocks) * 80
    ref = concat(list(cwa._scan(ScanStart.of(p, 3000, None), native=False)))
    for name in ("acc", "time", "temperature"):
        np.testing.assert_array_equal(getattr(grown, name), getattr(ref, name))


def test_cwa_file_changing_order_between_passes(tmp_path):
    data = sim_cwa(tmp_path / "sim.cwa", hours=0.05).read_bytes()
    p = tmp_path / "change.cwa"
    p.write_bytes(data)
    stream = cwa.scan_cwa(p, chunk_size=3000)
    blocks = blocks_of(data)
    p.write_bytes(with_blocks(data, blocks[::-1]))
    with pytest.raises(InputError, match="changed while it was read"):
        list(stream)


# --------------------------------------------------------------------------------------
# the kernels' own checks of their arguments


def test_cwa_kernels_refuse_buffers_too_small():
    raw = np.zeros((4, cwa.BLOCK_SIZE), np.uint8)
    ok, sec = np.empty(4, np.uint8), np.empty(4, np.int64)
    assert _kernels.cwa_check(raw, 4, ok, sec) == 0 and not ok.any()
    with pytest.raises(ValueError, match="raw holds"):
        _kernels.cwa_check(raw, 5, np.empty(5, np.uint8), np.empty(5, np.int64))
    one = np.zeros(1, np.int64)
    acc, t = np.empty((10, 3), np.float32), np.empty(10)
    args = [raw, one, one, one, one, np.zeros(2), np.zeros(2), 0, 3, 10_000_000, 1 / 256,
            1.0, 1.0, acc, t, t.copy(), None]
    _kernels.cwa_decode(*args)  # a block of 0 samples: nothing written
    bad = list(args)
    bad[1] = np.array([4])  # block 4 of 4
    with pytest.raises(ValueError, match="index 4 of 4"):
        _kernels.cwa_decode(*bad)
    bad = list(args)
    bad[3] = np.array([81])  # more than a 16-bit block of 3 axes holds
    with pytest.raises(ValueError, match="count 81 of 80"):
        _kernels.cwa_decode(*bad)
    bad = list(args)
    bad[11] = 9.80665  # float32 only in g
    with pytest.raises(ValueError, match="float32 in g"):
        _kernels.cwa_decode(*bad)
    bad = list(args)
    bad[5] = np.zeros(1)  # the next block's anchor is missing
    with pytest.raises(ValueError, match="anchor"):
        _kernels.cwa_decode(*bad)


def test_cwa_decode_writes_only_the_rows_asked():
    # a block cut by the chunk's end: its samples go to two chunks, nothing outside them
    sim = simulate.free_living(hours=0.01, fs=100.0, rng=2)
    rec = Recording(sim.recording.acc[:800], 100.0, "g")
    import tempfile

    with tempfile.TemporaryDirectory() as folder:
        p = simulate.write_cwa(Path(folder) / "r.cwa", rec, t0=1_600_000_000)
        whole = concat(list(cwa.scan_cwa(p, chunk_size=10**6)))
        parts = list(cwa.scan_cwa(p, chunk_size=130))
    assert [len(c) for c in parts] == [130] * 6 + [20]
    np.testing.assert_array_equal(concat(parts).acc, whole.acc)
    np.testing.assert_array_equal(whole.acc, np.round(rec.acc * 256) / 256)


# --------------------------------------------------------------------------------------
# GENEActiv .bin

BIN_FILES = sorted(str(p.relative_to(REAL)) for p in REAL.glob("*/*.bin")
                   if p.read_bytes()[:15] == b"Device Identity") if REAL.is_dir() else []
BIN = (lambda start: geneactiv._scan(start, compiled=True),
       lambda start: geneactiv._scan(start, compiled=False))
BIN_SOURCE = "wristpy/example_geneactiv.bin"


def compiled_pages(path: Path) -> tuple[int, int]:
    """How many of `path`'s batches of pages the compiled parser takes, of how many."""
    header = geneactiv._read_header(path)
    texts = [text for text, _ in _texts(path, header.data_offset, 64 * geneactiv._PAGE_BYTES)]
    return sum(_parse_compiled(text, True) is not None for text in texts), len(texts)


@needs_real
@pytest.mark.parametrize("rel", BIN_FILES)
@pytest.mark.parametrize("units", [None, "m/s^2"])
def test_bin_real_files(rel, units):
    p = real(rel)
    assert compiled_pages(p)[0] > 0
    assert assert_same(BIN, p, units=units) == "read"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", AccelcalWarning)
        rec = concat(geneactiv.scan_geneactiv(p, units=units))
    assert rec.acc.dtype == (np.float32 if units is None else np.float64)  # actfast's float32


def long_bin(path: Path, pages: int, crlf: bool = False) -> Path:
    """A .bin of `pages` pages: a real file's header and pages in turn, each page's time
    and sequence number advanced (CRLF line ends when `crlf`)."""
    data = (REAL / BIN_SOURCE).read_bytes()
    i = data.index(b"Recorded Data")
    head, parts = data[:i], data[i:].split(b"Recorded Data")[1:-1]  # the last may be cut
    t0 = 1_700_000_000
    out = [head.replace(b"\r\n", b"\n")]
    for k in range(pages):
        lines = parts[k % len(parts)].replace(b"\r\n", b"\n").split(b"\n")
        stamp = time.strftime("%Y-%m-%d %H:%M:%S", time.gmtime(t0 + 5 * k))
        lines[2] = b"Sequence Number:%d" % k
        lines[3] = b"Page Time:" + stamp.encode() + b":%03d" % (k % 1000)
        out.append(b"Recorded Data" + b"\n".join(lines))
    text = b"".join(out)
    path.write_bytes(text.replace(b"\n", b"\r\n") if crlf else text)
    return path


@needs_real
@pytest.mark.parametrize("crlf", [False, True])
def test_bin_long_files(tmp_path, crlf):
    p = long_bin(tmp_path / "long.bin", 700, crlf)
    taken, batches = compiled_pages(p)
    assert taken == batches > 10
    assert assert_same(BIN, p, sizes=(999, 10**6)) == "read"


def damage_page(data: bytes, how: str, rng: np.random.Generator) -> bytes:
    """`data` (a .bin file of LF lines) with one page's field damaged in one way."""
    i = data.index(b"Recorded Data")
    head, pages = data[:i], data[i:].split(b"Recorded Data")[1:]
    k = int(rng.integers(1, len(pages) - 1))
    lines = pages[k].split(b"\n")
    field = {"time": 3, "temperature": 5, "frequency": 8, "data": 9, "serial": 1}
    if how in DAMAGED_VALUES:
        line, value = DAMAGED_VALUES[how]
        lines[field[line]] = lines[field[line]].split(b":", 1)[0] + b":" + value
    elif how == "data: not hex":
        row = bytearray(lines[9])
        row[int(rng.integers(0, len(row)))] = ord("g")
        lines[9] = bytes(row)
    elif how == "data: lower case":
        lines[9] = lines[9].lower()
    elif how == "data: short":
        lines[9] = lines[9][: int(rng.integers(1, 3599))]
    elif how == "data: long":
        lines[9] = lines[9] + lines[9][:12]
    elif how == "line missing":
        del lines[int(rng.integers(1, 9))]
    elif how == "line added":
        lines.insert(int(rng.integers(1, 10)), b"Extra:1")
    elif how == "cr in one page":
        lines = [x + b"\r" for x in lines[:-1]] + lines[-1:]
    elif how == "blank lines":
        lines[-1:] = [b"", b"", b""]
    elif how == "marker damaged":
        return head + b"Recorded Data".join(pages[:k]) + b"Recorded Dat" + \
            b"Recorded Data".join([b"\n".join(lines), *pages[k + 1 :]])
    pages[k] = b"\n".join(lines)
    return head + b"".join(b"Recorded Data" + x for x in pages)


DAMAGED_VALUES = {  # (line, value): numbers float() reads and the kernel leaves to it
    "temperature: exponent": ("temperature", b"3.72e1"),
    "temperature: plus": ("temperature", b"+37.2"),
    "temperature: spaces": ("temperature", b" 37.2 "),
    "temperature: underscore": ("temperature", b"3_7.2"),
    "temperature: nan": ("temperature", b"nan"),
    "temperature: inf": ("temperature", b"-inf"),
    "temperature: huge": ("temperature", b"9" * 30),  # (beyond float32: numpy warns)
    "temperature: empty": ("temperature", b""),
    "temperature: dot": ("temperature", b"37."),
    "frequency: zero": ("frequency", b"0"),
    "frequency: too high": ("frequency", b"1e9"),
    "frequency: negative": ("frequency", b"-60.0"),
    "frequency: text": ("frequency", b"sixty"),
    "frequency: other rate": ("frequency", b"30.0"),
    "time: month 13": ("time", b"2023-13-01 00:00:00:000"),
    "time: 30 February": ("time", b"2024-02-30 00:00:00:000"),
    "time: 29 February": ("time", b"2024-02-29 23:59:59:999"),
    "time: year 0": ("time", b"0000-01-01 00:00:00:000"),
    "time: short": ("time", b"2024-1-1 0:0:0:000"),
    "time: before": ("time", b"2001-01-01 00:00:00:000"),
    "serial: empty": ("serial", b""),
}
PAGE_DAMAGE = [*DAMAGED_VALUES, "data: not hex", "data: lower case", "data: short",
               "data: long", "line missing", "line added", "cr in one page", "blank lines",
               "marker damaged"]


@needs_real
@pytest.mark.parametrize("how", PAGE_DAMAGE)
def test_bin_damaged_pages(tmp_path, how):
    assert_same(BIN, damaged_bin(tmp_path, how), sizes=(7, 1000, 10**6))


def damaged_bin(tmp_path: Path, how: str) -> Path:
    """A 150-page .bin with one page damaged `how` (`damage_page`)."""
    data = long_bin(tmp_path / "long.bin", 150).read_bytes()
    p = tmp_path / "damaged.bin"
    p.write_bytes(damage_page(data, how, np.random.default_rng(len(how))))
    return p


@needs_real
@settings(max_examples=40, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(ops=mutations(), rel=st.sampled_from(BIN_FILES or [BIN_SOURCE]))
def test_bin_mutated_files(tmp_path_factory, ops, rel):
    folder = tmp_path_factory.mktemp("bin")
    p = folder / "mutant.bin"
    p.write_bytes(mutate(real(rel).read_bytes(), ops))
    assert_same(BIN, p, sizes=(333, 10**6))


def test_bin_kernels_check_their_buffers():
    page = b"Recorded Data\n" + b"".join(
        x + b"\n" for x in (b"Device Unique Serial Code:1", b"Sequence Number:0",
                            b"Page Time:2024-02-29 23:59:59:999", b"Unassigned:",
                            b"Temperature:-1.5", b"Battery voltage:4.1",
                            b"Device Status:Recording", b"Measurement Frequency:100.0",
                            b"0FF800123456" * 300))
    ns, temp, freq = np.empty(2, np.int64), np.empty(2), np.empty(2)
    data = np.empty(3600, np.uint8)
    assert _kernels.bin_pages(page * 2, ns, temp, freq, data) == 2
    assert ns[0] == 1709251199999000000 and temp[0] == -1.5 and freq[0] == 100.0
    assert bytes(data[:6]) == bytes.fromhex("0FF800123456")
    assert _kernels.bin_pages(page * 3, ns, temp, freq, None) == -1  # room for 2 pages
    with pytest.raises(ValueError, match="data holds"):
        _kernels.bin_pages(page * 2, ns, temp, freq, data[:3599])
    out = np.empty((1, 3), np.float32)
    _kernels.bin_samples(data, 1, np.array([2.0, 4.0, 8.0]), np.array([0.0, 100.0, 0.0]),
                         out)
    # x = 0x0FF = 255, y = 0x800 = -2048, z = 0x123 = 291: (raw * 100 - offset) / gain
    np.testing.assert_array_equal(out[0], np.float32([12750.0, -51225.0, 3637.5]))
    with pytest.raises(ValueError, match="out holds"):
        _kernels.bin_samples(data, 2, np.ones(3), np.zeros(3), np.empty((1, 3), np.float32))


# --------------------------------------------------------------------------------------
# ActiGraph .gt3x

GT3X_FILES = sorted(str(p.relative_to(REAL)) for p in REAL.glob("*/*.gt3x")) \
    if REAL.is_dir() else []
GT3X = (lambda start: gt3x._scan(start, compiled=True),
        lambda start: gt3x._scan(start, compiled=False))


@needs_real
@pytest.mark.parametrize("rel", GT3X_FILES)
@pytest.mark.parametrize("units", [None, "m/s^2"])
def test_gt3x_real_files(rel, units):
    p = real(rel)
    got = assert_same(GT3X, p, sizes=(4321, 10**6), units=units)
    assert got == ("refused" if rel == "pygt3x/neo.gt3x" else "read")  # the old layout
    if got == "read":
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", AccelcalWarning)
            stream = gt3x.scan_gt3x(p, units=units)
            rec = concat(stream)
        assert "(compiled, as " in stream.metadata["reader"]
        as_actfast = "actfast" in stream.metadata["reader"]
        assert rec.acc.dtype == (np.float32 if units is None and as_actfast else np.float64)


@needs_real
@settings(max_examples=40, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(ops=mutations(), inside=st.booleans(),
       rel=st.sampled_from([r for r in GT3X_FILES if "small" not in r and "neo" not in r]
                           or ["GGIR/actigraph_testfile.gt3x"]))
def test_gt3x_mutated_files(tmp_path_factory, ops, inside, rel):
    # damage inside log.bin (in a sound zip: it reaches the records) or to the zip itself
    folder = tmp_path_factory.mktemp("gt3x")
    data = real(rel).read_bytes()
    p = folder / "mutant.gt3x"
    p.write_bytes(mutate_log(data, ops) if inside else mutate(data, ops))
    assert_same(GT3X, p, sizes=(333, 10**6))


@settings(max_examples=200, deadline=None)
@given(buf=st.binary(max_size=600), sizes=st.lists(st.integers(0, 40), max_size=12))
def test_gt3x_record_finder_matches_the_reference(buf, sizes):
    # random bytes, and records of random sizes followed by random bytes (a cut record)
    records = b"".join(b"\x1e\x00\x00\x00\x00\x00" + n.to_bytes(2, "little") + bytes(n + 1)
                       for n in sizes)
    for data in (buf, records + buf, records):
        np.testing.assert_array_equal(_gt3x_log._record_starts_compiled(data),
                                      _gt3x_log._record_starts(data))


@settings(max_examples=100, deadline=None)
@given(payloads=st.lists(st.binary(min_size=0, max_size=90), min_size=1, max_size=8),
       scale=st.sampled_from([256.0, 341.0, 2048.0, 1 / 3]))
def test_gt3x_activity_decoder_matches_the_reference(payloads, scale):
    # ACTIVITY records of any length (whole samples of 36 bits, a half byte left over)
    log = b"".join(b"\x1e\x00\x00\x00\x00\x00" + len(b).to_bytes(2, "little") + b + b"\x00"
                   for b in payloads)
    blk = _gt3x_log._block(log, _gt3x_log._record_starts(log)[:-1], 0, 0)
    n = (blk.size * 8) // 36
    idx = np.flatnonzero(n > 0)
    if idx.size == 0:
        return
    op = _gt3x_log._Act(blk, idx, np.full(idx.size, 30), np.full(idx.size, np.float32(scale)),
                        n[idx])
    part = slice(0, idx.size)
    got, want = _gt3x_decode._decode_compiled(op, part), _gt3x_decode._decode_activity(op, part)
    assert got.dtype == np.float32 and np.array_equal(got, want)


def test_gt3x_kernels_check_their_buffers():
    with pytest.raises(ValueError, match="out holds"):
        _kernels.gt3x_starts(bytes(90), np.empty(10, np.int64))
    with pytest.raises(ValueError, match="run past"):  # 2 samples need 9 bytes after 8
        _kernels.gt3x_activity(bytes(16), np.zeros(1, np.int64), np.array([2]),
                               np.ones(1, np.float32), np.empty((2, 3), np.float32))
    with pytest.raises(ValueError, match="out holds"):
        _kernels.gt3x_activity(bytes(17), np.zeros(1, np.int64), np.array([2]),
                               np.ones(1, np.float32), np.empty((1, 3), np.float32))


HEX = "0123456789abcdefABCDEF"
HEXISH = HEX + "/:@G`gxz \r\x7f\x80\xff"


@settings(max_examples=300, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), others=st.sampled_from([0, 1, 2, 50, 3600]))
def test_bin_data_lines_decode_as_fromhex(seed, others):
    # hex digits with `others` characters of any kind the kernel may meet, anywhere: a page
    # is taken exactly when its line is 3600 hex digits, then decoded as bytes.fromhex
    rng = np.random.default_rng(seed)
    chars = rng.choice(list(HEX), 3600)
    chars[rng.integers(0, 3600, others)] = rng.choice(list(HEXISH), others)
    data = "".join(chars).encode("latin-1")
    page = (b"Recorded Data\nDevice Unique Serial Code:1\nSequence Number:0\n"
            b"Page Time:2024-01-01 00:00:00:000\nUnassigned:\nTemperature:20.0\n"
            b"Battery voltage:4.1\nDevice Status:Recording\nMeasurement Frequency:50\n"
            + data + b"\n")
    out = np.empty(1800, np.uint8)
    k = _kernels.bin_pages(page, np.empty(1, np.int64), np.empty(1), np.empty(1), out)
    ok = all(x in HEX for x in chars)
    assert k == (1 if ok else -1)
    assert _kernels.bin_pages(page, np.empty(1, np.int64), np.empty(1), np.empty(1),
                              None) == k
    if ok:
        assert out.tobytes() == bytes.fromhex(data.decode())


@needs_real
@pytest.mark.parametrize("junk", [b"", b"junk line\n" * 500_000, b"x" * 5_000_000])
def test_bin_text_cut_into_batches_as_the_reference(tmp_path, junk):
    # runs of text without pages, longer than four reads (cut, counted as one corrupt
    # page each), and files whose text ends without a line end: the compiled reads cut
    # and carry the text as the reference's do
    data = long_bin(tmp_path / "long.bin", 120).read_bytes()
    i = data.index(b"Recorded Data", len(data) // 2)
    p = tmp_path / "junk.bin"
    p.write_bytes(data[:i] + junk + data[i:].rstrip(b"\n"))
    assert assert_same(BIN, p, sizes=(10, 10**6)) == "read"


# --------------------------------------------------------------------------------------
# .cwa straight into the detector's block sums (`_kernels.cwa_stats`)


def detection_fields(found) -> tuple[Any, ...]:
    """Everything a `Detection` holds, for comparing two."""
    return (found.fs, found.units, found.samples, found.n_blocks, found.cap,
            found.first_non_finite, found.first_time, found.block_size, found.metadata,
            found.rails.level.tolist(), found.rails.count.tolist(), found.rails.m2.tolist())


def assert_sums_as_chunks(p: Path, windows=(0.25, 1.0, 10.0), scan=None,
                          reference=None) -> int:
    """The detector's table of `p` from the block sums equals the one from the compiled
    decoder's chunks (and from the numpy decoder's), to the bit; returns the blocks. The
    .cwa readers unless `scan` and `reference` (of a ScanStart) are given."""
    from dataclasses import replace

    from accelcal import still

    scan = scan or (lambda start: cwa._scan(start, native=True))
    reference = reference or (lambda start: cwa._scan(start, native=False))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", AccelcalWarning)
        stream = scan(ScanStart.of(p, 4321, None))
        assert hasattr(stream.open_chunks, "blocks")
        chunked = replace(stream, open_chunks=lambda: stream.open_chunks())  # no .blocks
        reference = reference(ScanStart.of(p, 10**6, None))
        for window in windows:
            got, want = still.detect(stream, window=window), still.detect(chunked, window=window)
            ref = still.detect(reference, window=window)
            assert detection_fields(got)[:8] == detection_fields(want)[:8]
            assert detection_fields(got)[9:] == detection_fields(want)[9:]
            assert got.metadata == {**want.metadata, "reader": got.metadata["reader"]}
            for other in (want, ref):
                assert got.blocks.keys() == other.blocks.keys()
                for name, a in got.blocks.items():
                    b = other.blocks[name]
                    assert a.dtype == b.dtype and np.array_equal(a, b, equal_nan=True), name
    return got.n_blocks


@pytest.fixture(params=["one thread", "small batches on threads"])
def sums_setting(request, monkeypatch):
    if request.param != "one thread":  # batches shorter than a block, cut anywhere
        monkeypatch.setattr(cwa, "_NATIVE_BATCH_BLOCKS", 3)
        monkeypatch.setattr(cwa, "_PARALLEL_SAMPLES", 1)
        monkeypatch.setenv("ACCELCAL_THREADS", "3")
    else:
        monkeypatch.setenv("ACCELCAL_THREADS", "1")
    return request.param


@needs_real
@pytest.mark.parametrize("rel", CWA_FILES)
def test_cwa_block_sums_real_files(rel, sums_setting):
    assert assert_sums_as_chunks(real(rel)) > 0


@pytest.mark.parametrize("fs", [12.5, 100.0])
def test_cwa_block_sums_simulated(tmp_path, fs, sums_setting):
    windows = (1.0, 10.0) if fs < 32 else (0.25, 1.0, 10.0)
    assert assert_sums_as_chunks(sim_cwa(tmp_path / "sim.cwa", fs=fs, hours=0.05),
                                 windows) > 0


@pytest.mark.parametrize("how", ["checksum", "magic", "date", "zeros", "partial block",
                                 "temperature", "fraction", "short block"])
def test_cwa_block_sums_damaged(tmp_path, how):
    p = tmp_path / "damaged.cwa"
    p.write_bytes(damage_field(sim_cwa(tmp_path / "sim.cwa").read_bytes(), how,
                               np.random.default_rng(2)))
    if compiled_cwa(p):
        assert assert_sums_as_chunks(p, windows=(1.0,)) > 0


def test_cwa_block_sums_refuse_bad_arguments():
    raw = np.zeros((1, cwa.BLOCK_SIZE), np.uint8)
    one = np.zeros(1, np.int64)
    cols = [np.empty((4, 3)) for _ in range(4)] + [np.empty(4) for _ in range(3)]
    args = (raw, one, one, np.array([81]), one, np.zeros(2), np.zeros(2), 0, 3, 10_000_000,
            1 / 256)
    with pytest.raises(ValueError, match="count"):  # 81 samples: more than a block holds
        _kernels.cwa_stats(*args, 25, 0, 3, True, True, np.zeros(20), np.zeros(20), *cols)
    args = (*args[:3], np.array([40]), *args[4:])
    with pytest.raises(ValueError, match="end within"):  # blocks beyond the samples
        _kernels.cwa_stats(*args, 25, 0, 3, True, True, np.zeros(20), np.zeros(20), *cols)
    with pytest.raises(ValueError, match="carry_in"):  # no partial sums for a cut block
        _kernels.cwa_stats(raw, one, one, np.array([40]), np.array([10]), np.zeros(2),
                           np.zeros(2), 0, 3, 10_000_000, 1 / 256, 25, 0, 1, True, False,
                           np.zeros(20), np.zeros(20), *cols)


# --------------------------------------------------------------------------------------
# .gt3x straight into the detector's block sums (`_kernels.gt3x_stats`)


def sums_read(scan, p: Path) -> bool:
    """Whether the block sums read `p` with the compiled `scan` (a file the reader cannot
    read at all: no)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", AccelcalWarning)
        try:
            stream = scan(ScanStart.of(p, 4321, None))
        except InputError:
            return False
    return hasattr(stream.open_chunks, "blocks")


def gt3x_sums(p: Path) -> bool:
    """Whether the block sums read `p` (actfast's records, nothing imputed or repeated)."""
    return sums_read(GT3X[0], p)


@pytest.fixture(params=["runs of records", "runs of three records"])
def gt3x_runs(request, monkeypatch):
    if request.param != "runs of records":  # runs shorter than a block, cut anywhere
        monkeypatch.setattr(_gt3x_decode, "MAX_RUN", 3)
    return request.param


@needs_real
@pytest.mark.parametrize("rel", GT3X_FILES)
def test_gt3x_block_sums_real_files(rel, gt3x_runs):
    p = real(rel)
    if not gt3x_sums(p):  # the chunks serve the old layout, pygt3x's records, idle sleep
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", AccelcalWarning)
            try:
                meta = GT3X[0](ScanStart.of(p, 4321, None)).metadata
            except gt3x.FallbackNeeded:
                return  # read whole
        assert ("as pygt3x" in meta["reader"] or meta.get("imputed_ranges")
                or meta.get("repeated_samples_dropped")), meta["reader"]
        return
    assert assert_sums_as_chunks(p, (1.0, 10.0), scan=GT3X[0], reference=GT3X[1]) > 0


@pytest.mark.parametrize("fs", [30.0, 100.0])
def test_gt3x_block_sums_simulated(tmp_path, fs, gt3x_runs):
    from accelcal.io.gt3x_writer import write_gt3x

    rec = simulate.free_living(hours=0.05, fs=fs, rng=3).recording
    p = write_gt3x(tmp_path / "sim.gt3x", rec)
    assert gt3x_sums(p)
    windows = (1.0, 10.0) if fs < 32 else (0.25, 1.0, 10.0)
    assert assert_sums_as_chunks(p, windows, scan=GT3X[0], reference=GT3X[1]) > 0


def test_gt3x_block_sums_carry_a_cut_block():
    """A block cut by the end of a run is finished by the next call (from its carry), and
    a flush makes the short last block a row; a carry that is not one is refused."""
    rng = np.random.default_rng(5)
    n = np.array([7, 0, 5, 9])
    log = b"".join(b"\x1e\x00\x00\x00\x00\x00" + ((9 * m + 1) // 2).to_bytes(2, "little")
                   + rng.integers(0, 256, (9 * m + 1) // 2, dtype=np.uint8).tobytes()
                   + b"\x00" for m in n.tolist())
    blk = _gt3x_log._block(log, _gt3x_log._record_starts(log)[:-1], 0, 0)
    pos, scale = blk.pos.astype(np.int64), np.full(4, 256.0, np.float32)
    start = (1_600_000_000 + np.arange(4)) * 1_000_000_000
    step = np.full(4, 10_000_000)
    acc = np.empty((n.sum(), 3), np.float32)
    _kernels.gt3x_activity(blk.data, pos, n, scale, acc)
    times = np.concatenate([(s + st * np.arange(m)) / 1e9
                            for s, st, m in zip(start, step, n, strict=True)])
    size = 4
    want = np.empty((6, 3)), np.empty((6, 3)), np.empty((6, 3)), np.empty((6, 3))
    _kernels.block_stats(acc, len(acc), size, *want)
    carry = np.zeros(20)
    rows = []
    for r in range(4):  # one record a call
        cols = [np.empty((6, 3)) for _ in range(4)] + [np.empty(6) for _ in range(2)]
        got = _kernels.gt3x_stats(blk.data, pos[r:r + 1], n[r:r + 1], scale[r:r + 1],
                                  start[r:r + 1], step[r:r + 1], size, r == 3, carry, *cols)
        rows += [[c[i] for c in cols] for i in range(got)]
    assert len(rows) == 6 and carry[0] == 0
    for i, row in enumerate(rows):
        for j in range(4):
            np.testing.assert_array_equal(row[j], want[j][i])
        assert row[4] == times[size * i] and row[5] == times[min(size * i + size, 21) - 1]
    with pytest.raises(ValueError, match="carry holds"):
        _kernels.gt3x_stats(blk.data, pos, n, scale, start, step, size, True,
                            np.full(20, 4.0), *cols)


@needs_real
@settings(max_examples=15, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(ops=mutations())
def test_gt3x_block_sums_damaged_log(tmp_path_factory, ops):
    # damage inside log.bin that leaves a recording the block sums read (records cut,
    # checksums failed, data ended early): the same table as the chunks'
    p = tmp_path_factory.mktemp("gt3x") / "mutant.gt3x"
    p.write_bytes(mutate_log(real("GGIR/actigraph_testfile.gt3x").read_bytes(), ops))
    if gt3x_sums(p):
        assert_sums_as_chunks(p, (10.0,), scan=GT3X[0], reference=GT3X[1])


# --------------------------------------------------------------------------------------
# GENEActiv .bin straight into the detector's block sums (`_kernels.bin_stats`)


def bin_sums(p: Path) -> bool:
    """Whether the block sums read `p` (every sample kept by the survey)."""
    return sums_read(BIN[0], p)


def bin_windows(p: Path) -> tuple[float, ...]:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", AccelcalWarning)
        fs = BIN[0](ScanStart.of(p, 4321, None)).fs
    return (1.0, 10.0) if fs < 32 else (0.25, 1.0, 10.0)


@needs_real
@pytest.mark.parametrize("rel", BIN_FILES)
def test_bin_block_sums_real_files(rel):
    p = real(rel)
    assert bin_sums(p)
    assert assert_sums_as_chunks(p, bin_windows(p), scan=BIN[0], reference=BIN[1]) > 0


@needs_real
@pytest.mark.parametrize("crlf", [False, True])
def test_bin_block_sums_long_files(tmp_path, crlf):
    # batches of about 15 pages (the chunk size 4321): blocks cut anywhere between them
    p = long_bin(tmp_path / "long.bin", 400, crlf)
    assert bin_sums(p)
    assert assert_sums_as_chunks(p, bin_windows(p), scan=BIN[0], reference=BIN[1]) > 0


@needs_real
@pytest.mark.parametrize("how", PAGE_DAMAGE)
def test_bin_block_sums_damaged_pages(tmp_path, how):
    p = damaged_bin(tmp_path, how)
    if bin_sums(p):
        assert_sums_as_chunks(p, (10.0,), scan=BIN[0], reference=BIN[1])


@needs_real
@settings(max_examples=15, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(ops=mutations())
def test_bin_block_sums_mutated_files(tmp_path_factory, ops):
    p = tmp_path_factory.mktemp("bin") / "mutant.bin"
    p.write_bytes(mutate(long_bin(p.with_name("long.bin"), 60).read_bytes(), ops))
    if bin_sums(p):
        assert_sums_as_chunks(p, (10.0,), scan=BIN[0], reference=BIN[1])


@settings(max_examples=200, deadline=None)
@given(times=st.lists(st.integers(-5, 40), min_size=1, max_size=30),
       xp=st.lists(st.integers(0, 35), min_size=0, max_size=6, unique=True),
       fp=st.lists(st.sampled_from([0.0, -0.0, 1.5, -2.0, 30.0, np.inf, -np.inf, np.nan]),
                   min_size=6, max_size=6))
def test_bin_stats_interpolates_as_numpy(times, xp, fp):
    """The temperature of each sample (blocks of one) is np.interp's, whatever the order of
    the times (back in time too), anchors on the samples' times, before and after them,
    infinities and NaN."""
    xp = np.sort(np.array(xp, float))
    fp = np.array(fp[:len(xp)])
    n = len(times)
    page = np.array(times, np.int64) * 1_000_000_000  # a page of one sample each
    cols = [np.empty((n, 3)) for _ in range(4)] + [np.empty(n) for _ in range(3)]
    got = _kernels.bin_stats(np.zeros(1800 * n, np.uint8), np.ones(n, np.int64), page,
                             np.ones(n, np.int64), np.ones(3), np.zeros(3), xp, fp, 1, True,
                             np.zeros(20), *cols)
    want = np.interp(page / 1e9, xp, fp) if len(xp) else np.full(n, np.nan)
    want = np.where(np.isfinite(want), want, np.nan)  # block_mean: finite values only
    assert got == n
    np.testing.assert_array_equal(cols[6], want)
