"""The chunked ActiGraph .gt3x reader (accelcal.io.gt3x) against the whole-file path.

`accelcal.io.devices.read_device` (actfast, or pygt3x for the files actfast leaves empty) is
the reference: acceleration, time and the idle-sleep imputed ranges must be equal, sample by
sample, at every chunk size; the metadata equal except ``reader``.
"""

from __future__ import annotations

import tracemalloc
import warnings
import zipfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from accelcal._errors import AccelcalWarning, InputError
from accelcal.io.devices import read_device, scan_device
from accelcal.io.gt3x import FallbackNeeded, scan_gt3x
from accelcal.recording import concat
from helpers import needs_real, real

# (file, the library read_device uses)
GT3X_FILES = [
    ("GGIR/actigraph_testfile.gt3x", "actfast"),
    ("pygt3x/ISM_Disabled.gt3x", "pygt3x"),
    ("pygt3x/ISM_Enabled.gt3x", "pygt3x"),
    ("read.gt3x/TAS1H30182785_2019-09-17.gt3x", "pygt3x"),
    ("wristpy/example_actigraph.gt3x", "actfast"),
    ("wristpy/example_actigraph_idle_sleep_mode.gt3x", "actfast"),
]
SMALL = "pygt3x/small.gt3x"  # 1.47 M samples, 24 h with idle sleep: whole-file only
ACTFAST_FILE = "wristpy/example_actigraph.gt3x"
PYGT3X_FILE = "pygt3x/ISM_Disabled.gt3x"


def quiet_read(path: Path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", AccelcalWarning)
        return read_device(path)


def imputed_mask(chunks, n: int) -> np.ndarray:
    mask = np.zeros(n, bool)
    for c in chunks:
        s = c.metadata["chunk_start"]
        for a, b in c.metadata["imputed_ranges"]:
            assert 0 <= a < b <= len(c)
            mask[s + a : s + b] = True
    return mask


def ranges_mask(ranges, n: int) -> np.ndarray:
    mask = np.zeros(n, bool)
    for a, b in ranges:
        mask[a:b] = True
    return mask


def assert_same(stream, ref, size: int) -> None:
    chunks = list(stream)
    assert [len(c) for c in chunks[:-1]] == [size] * (len(chunks) - 1)
    assert 0 < len(chunks[-1]) <= size
    rec = concat(chunks)
    assert stream.n_samples == len(rec) == len(ref)
    np.testing.assert_array_equal(rec.acc, ref.acc)
    np.testing.assert_array_equal(rec.time, ref.time)
    np.testing.assert_array_equal(
        imputed_mask(chunks, len(ref)), ranges_mask(ref.metadata["imputed_ranges"], len(ref))
    )
    assert [c.metadata["chunk_start"] for c in chunks] == list(range(0, len(ref), size))
    drop = {"reader", "chunk_start", "imputed_ranges"}
    ours = {k: v for k, v in chunks[0].metadata.items() if k not in drop}
    theirs = {k: v for k, v in ref.metadata.items() if k not in drop}
    assert ours == theirs
    assert stream.metadata["imputed_ranges"] == ref.metadata["imputed_ranges"]


# --------------------------------------------------------------------------------------
# real files


@needs_real
@pytest.mark.parametrize(("rel", "library"), GT3X_FILES)
@pytest.mark.parametrize("size", [7, 30, 1000, None])
def test_real_files_equal_read_device(rel, library, size):
    p = real(rel)
    ref = quiet_read(p)
    assert ref.metadata["reader"].startswith(library)
    size = size or len(ref)
    stream = scan_device(p, chunk_size=size)
    assert library in stream.metadata["reader"] and "accelcal.io.gt3x" in stream.metadata["reader"]
    assert_same(stream, ref, size)


@needs_real
def test_idle_sleep_fill_and_every_pass_starts_again():
    p = real("pygt3x/ISM_Enabled.gt3x")
    ref = quiet_read(p)
    assert ref.metadata["n_imputed"] > 0
    stream = scan_gt3x(p, chunk_size=1000, units="m/s^2")
    first = concat(list(stream))
    second = concat(list(stream))
    np.testing.assert_array_equal(first.acc, second.acc)
    np.testing.assert_allclose(first.acc, ref.acc * 9.80665, rtol=0, atol=0)
    assert first.units == "m/s^2" and stream.metadata["n_imputed"] == ref.metadata["n_imputed"]


@needs_real
def test_longest_real_file_equals_read_device():
    p = real(SMALL)
    ref = quiet_read(p)
    assert_same(scan_device(p, chunk_size=250_000), ref, 250_000)


@needs_real
def test_old_layout_falls_back_to_whole_file():
    p = real("pygt3x/neo.gt3x")  # activity.bin, no log.bin
    with pytest.raises(FallbackNeeded):
        scan_gt3x(p, chunk_size=100)
    ref = quiet_read(p)
    stream = scan_device(p, chunk_size=1000)
    assert stream.metadata["reader"] == "pygt3x"
    np.testing.assert_array_equal(concat(list(stream)).acc, ref.acc)


# --------------------------------------------------------------------------------------
# synthetic files built from real records


def records(log: bytes) -> list[tuple[int, int, int, int]]:
    """(offset, type, timestamp, payload size) of every whole record."""
    out, pos = [], 0
    while pos + 8 <= len(log):
        size = int.from_bytes(log[pos + 6 : pos + 8], "little")
        if pos + 9 + size > len(log):
            break
        out.append((pos, log[pos + 1], int.from_bytes(log[pos + 2 : pos + 6], "little"), size))
        pos += 9 + size
    return out


def checksum(record: bytes) -> int:
    x = 0
    for b in record:
        x ^= b
    return ~x & 0xFF


def write_gt3x(src: Path, dst: Path, log: bytes) -> Path:
    with zipfile.ZipFile(src) as z:
        members = {n: z.read(n) for n in z.namelist() if n != "log.bin"}
    with zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as z:
        for name, data in members.items():
            z.writestr(name, data)
        z.writestr("log.bin", log)
    return dst


def long_log(log: bytes, seconds: int) -> bytes:
    """The non-activity records, then `seconds` copies of the activity records, renumbered."""
    recs = records(log)
    acts = [r for r in recs if r[1] in (0x00, 0x1A) and r[3] > 1]
    head = b"".join(log[p : p + 9 + s] for p, t, _, s in recs if t == 0x15)
    body = np.frombuffer(
        b"".join(log[p : p + 9 + s] for p, _, _, s in acts), dtype=np.uint8
    ).reshape(len(acts), -1)  # all of one size in these files
    rows = body[np.arange(seconds) % len(acts)].copy()
    ts = (acts[0][2] + np.arange(seconds)).astype("<u4")
    rows[:, 2:6] = ts.view(np.uint8).reshape(-1, 4)
    xor = np.bitwise_xor.reduce(rows[:, :-1], axis=1)
    rows[:, -1] = ~xor & 0xFF
    return head + rows.tobytes()


@needs_real
@pytest.mark.parametrize("rel", [ACTFAST_FILE, PYGT3X_FILE])
def test_memory_is_bounded_by_the_chunk(tmp_path, rel):
    src = real(rel)
    with zipfile.ZipFile(src) as z:
        log = z.read("log.bin")
    seconds = 30_000
    p = write_gt3x(src, tmp_path / "long.gt3x", long_log(log, seconds))
    rate = int(quiet_read(src).fs)
    n = seconds * rate  # 0.9-1.8 M samples: 29-58 MB as float64 time + acc
    size = 5000
    stream = scan_device(p, chunk_size=size)
    assert stream.n_samples == n
    tracemalloc.start()
    try:
        total, last = 0, -np.inf
        for chunk in stream:
            assert len(chunk) <= size
            assert chunk.time[0] > last
            last = chunk.time[-1]
            total += len(chunk)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert total == n
    whole_arrays = n * 4 * 8
    assert peak < 8e6 < whole_arrays / 3, f"peak {peak / 1e6:.1f} MB"


@needs_real
@pytest.mark.parametrize("rel", [ACTFAST_FILE, PYGT3X_FILE])
@pytest.mark.parametrize("cut", [100, 5])  # inside a record's payload; inside its header
def test_truncated_log_is_read_as_read_device_reads_it(tmp_path, rel, cut):
    src = real(rel)
    with zipfile.ZipFile(src) as z:
        log = z.read("log.bin")
    acts = [r for r in records(log) if r[1] in (0x00, 0x1A) and r[3] > 1]
    p = write_gt3x(src, tmp_path / "cut.gt3x", log[: acts[5][0] + cut])
    ref = quiet_read(p)
    assert len(ref) == 5 * int(ref.fs)
    if cut > 8:  # a record cut short: its samples are lost, and a warning says how much
        with pytest.warns(AccelcalWarning, match=rf"log.bin is damaged at byte {acts[5][0]} "):
            stream = scan_device(p, chunk_size=77)
    else:  # inside a header: no sample is lost
        stream = scan_device(p, chunk_size=77)
    assert_same(stream, ref, 77)
    if ref.metadata["reader"].startswith("actfast") and cut > 8:
        assert "unexpected end of file" in ref.metadata["reader_warnings"][0]


@needs_real
def test_bad_checksum_is_skipped_counted_and_warned_as_pygt3x(tmp_path):
    src = real(PYGT3X_FILE)
    with zipfile.ZipFile(src) as z:
        log = bytearray(z.read("log.bin"))
    acts = [r for r in records(bytes(log)) if r[1] == 0x1A]
    log[acts[3][0] + 20] ^= 0xFF  # one sample byte of the 4th second
    p = write_gt3x(src, tmp_path / "bad.gt3x", bytes(log))
    with pytest.warns(AccelcalWarning, match="1 corrupt log records skipped"):
        ref = read_device(p)
    with pytest.warns(AccelcalWarning, match="1 corrupt log records skipped"):
        stream = scan_device(p, chunk_size=100)
    assert stream.metadata["corrupt_blocks"] == 1
    assert stream.n_samples == len(ref) == 299 * 30
    assert_same(stream, ref, 100)


@needs_real
def test_bad_checksum_is_decoded_as_actfast_does(tmp_path):
    src = real(ACTFAST_FILE)
    with zipfile.ZipFile(src) as z:
        log = bytearray(z.read("log.bin"))
    acts = [r for r in records(bytes(log)) if r[1] == 0x00 and r[3] > 1]
    log[acts[3][0] + 20] ^= 0xFF
    p = write_gt3x(src, tmp_path / "bad.gt3x", bytes(log))
    ref = quiet_read(p)  # actfast does not check the checksums
    assert len(ref) == 4860
    assert_same(scan_device(p, chunk_size=1000), ref, 1000)


@needs_real
def test_bad_separator_ends_the_data_as_actfast(tmp_path):
    src = real(ACTFAST_FILE)
    with zipfile.ZipFile(src) as z:
        log = bytearray(z.read("log.bin"))
    acts = [r for r in records(bytes(log)) if r[1] == 0x00 and r[3] > 1]
    log[acts[10][0]] = 0x1F
    p = write_gt3x(src, tmp_path / "sep.gt3x", bytes(log))
    ref = quiet_read(p)
    assert "invalid record separator 0x1f" in ref.metadata["reader_warnings"][0]
    with pytest.warns(AccelcalWarning, match=rf"damaged at byte {acts[10][0]} .*are lost"):
        stream = scan_device(p, chunk_size=64)
    assert_same(stream, ref, 64)


@needs_real
def test_out_of_order_seconds_fall_back(tmp_path):
    src = real(PYGT3X_FILE)
    with zipfile.ZipFile(src) as z:
        log = bytearray(z.read("log.bin"))
    acts = [r for r in records(bytes(log)) if r[1] == 0x1A]
    pos = acts[10][0]  # give the 11th second the 2nd's timestamp: pygt3x sorts the seconds
    log[pos + 2 : pos + 6] = acts[1][2].to_bytes(4, "little")
    log[pos + 8 + acts[10][3]] = checksum(log[pos : pos + 8 + acts[10][3]])
    p = write_gt3x(src, tmp_path / "order.gt3x", bytes(log))
    with pytest.raises(FallbackNeeded, match="out of order"):
        scan_gt3x(p, chunk_size=100)
    ref = quiet_read(p)
    # pygt3x puts that second's samples beside the 2nd's, at the same times: the repeated
    # second is dropped, with a warning
    with pytest.warns(AccelcalWarning, match=r"30 samples \(1.0 s\) repeat times"):
        stream = scan_device(p, chunk_size=100)  # the whole-file path, sliced
    assert stream.metadata["reader"] == "pygt3x"
    assert len(ref) == 299 * 30 and ref.metadata["repeated_samples_dropped"] == 30
    assert np.all(np.diff(ref.time) > 0)
    np.testing.assert_array_equal(concat(list(stream)).time, ref.time)


def test_no_samples_is_a_clear_error(tmp_path):
    p = tmp_path / "empty.gt3x"
    with zipfile.ZipFile(p, "w") as z:
        z.writestr("info.txt", "Serial Number: MOS0\nSample Rate: 30\nAcceleration Scale: 256.0\n")
        z.writestr("log.bin", b"\x1e\x00\x00\x00\x00\x60\x01\x00\x00\x9f")  # a USB event
    for reader in (scan_gt3x, scan_device):
        with pytest.raises(InputError, match="holds no accelerometer samples") as err:
            reader(p, chunk_size=10)
        assert "\n" not in str(err.value)


def test_bad_arguments(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        scan_gt3x(tmp_path / "missing.gt3x", chunk_size=10)
    with pytest.raises(InputError, match="chunk_size"):
        scan_gt3x(tmp_path / "missing.gt3x", chunk_size=0)


# --------------------------------------------------------------------------------------
# damaged files, header values, repeated time: synthetic ActiGraph files (actfast layout)


def record(kind: int, t: int, payload: bytes) -> bytes:
    head = bytes([0x1E, kind]) + t.to_bytes(4, "little") + len(payload).to_bytes(2, "little")
    return head + payload + bytes([checksum(head + payload)])


def activity_payload(counts: np.ndarray) -> bytes:
    """(n, 3) x, y, z counts as ACTIVITY packs them: 12-bit, Y X Z, most significant first."""
    v = (np.asarray(counts)[:, [1, 0, 2]].reshape(-1) & 0xFFF).tolist()
    v += [0] * (len(v) % 2)
    out = bytearray()
    for a, b in zip(v[0::2], v[1::2], strict=True):
        out += bytes([a >> 4, ((a & 0xF) << 4) | (b >> 8), b & 0xFF])
    return bytes(out[: -(-len(counts) * 9 // 2)])


def synth_log(seconds: int = 600, rate: int = 30, t0: int = 1_600_000_000) -> bytes:
    """PARAMETERS (rate, 256 counts/g), then one ACTIVITY record per second: six poses."""
    scale = (9 << 24) | 0x400000  # 256.0 in ActiGraph's float encoding
    params = (1).to_bytes(2, "little") + (10).to_bytes(2, "little") + rate.to_bytes(4, "little")
    params += (0).to_bytes(2, "little") + (55).to_bytes(2, "little") + scale.to_bytes(4, "little")
    rng = np.random.default_rng(0)
    poses = 256 * np.vstack([np.eye(3), -np.eye(3)])
    log = record(0x15, t0, params)
    for s in range(seconds):
        counts = np.round(poses[s * 6 // seconds] + rng.normal(0, 1.0, (rate, 3))).astype(int)
        log += record(0x00, t0 + s, activity_payload(counts))
    return log


INFO = "Serial Number: MOS2E00000000\r\nDevice Type: wGT3XBT\r\nSample Rate: 30\r\n" \
       "Acceleration Scale: 256.0\r\nAcceleration Min: -8.0\r\nAcceleration Max: 8.0\r\n"


def synth_gt3x(dst: Path, log: bytes, info: str = INFO, method: int = zipfile.ZIP_DEFLATED):
    with zipfile.ZipFile(dst, "w", method) as z:
        z.writestr("info.txt", info)
        z.writestr("log.bin", log)
    return dst


def test_synthetic_file_reads_as_actfast_reads_it(tmp_path):
    p = synth_gt3x(tmp_path / "s.gt3x", synth_log())
    ref = read_device(p)
    assert ref.metadata["reader"].startswith("actfast") and len(ref) == 600 * 30
    assert_same(scan_device(p, chunk_size=1000), ref, 1000)
    np.testing.assert_allclose(ref.acc[:30].mean(axis=0), [1, 0, 0], atol=0.01)


def compressed_member(p: Path) -> tuple[int, int]:
    """(offset, size) of log.bin's compressed bytes in the zip file."""
    with zipfile.ZipFile(p) as z:
        info = z.getinfo("log.bin")
    with p.open("rb") as f:
        f.seek(info.header_offset + 26)
        name, extra = (int.from_bytes(f.read(2), "little") for _ in range(2))
    return info.header_offset + 30 + name + extra, info.compress_size


def one_line_error(reader, p: Path, match: str) -> str:
    with pytest.raises(InputError, match=match) as err:
        reader(p, chunk_size=1000)
    assert "\n" not in str(err.value) and str(p) in str(err.value)
    return str(err.value)


@pytest.mark.parametrize(
    ("damage", "match"),
    [
        ("duplicated", r"zip archive is damaged \((Bad magic number|File name in directory)"),
        ("zeroed end", r"zip archive is damaged \(File is not a zip file\)"),
        ("0xFF end", r"zip archive is damaged \(File is not a zip file\)"),
        ("flipped, stored", r"log.bin fails its CRC-32 check"),
    ],
)
def test_damaged_zip_is_one_input_error(tmp_path, damage, match):
    method = zipfile.ZIP_STORED if "stored" in damage else zipfile.ZIP_DEFLATED
    data = bytearray(synth_gt3x(tmp_path / "s.gt3x", synth_log(), method=method).read_bytes())
    start, size = compressed_member(tmp_path / "s.gt3x")
    if damage == "duplicated":  # bytes inside log.bin twice: the directory points wrong
        data[start + 100 : start + 100] = data[start + 100 : start + 200]
    elif damage.endswith("end"):  # the central directory overwritten
        data[-60:] = (b"\0" if damage.startswith("zeroed") else b"\xff") * 60
    else:
        data[start + size // 2] ^= 0x10
    p = tmp_path / "bad.gt3x"
    p.write_bytes(bytes(data))
    one_line_error(scan_device, p, match)
    one_line_error(scan_gt3x, p, match)
    with pytest.raises(InputError, match=match) as err:  # read whole: the same
        read_device(p)
    assert "\n" not in str(err.value) and str(p) in str(err.value)


def test_deflate_damage_keeps_the_records_before_it_with_a_warning(tmp_path):
    import zlib

    src = synth_gt3x(tmp_path / "s.gt3x", synth_log(seconds=3000))  # 0.4 MB of log.bin
    start, size = compressed_member(src)
    data = src.read_bytes()
    for at in range(start + size * 3 // 4, start + size):  # the first flip deflate notices
        bad = bytearray(data)
        bad[at] ^= 0xFF
        try:
            zlib.decompressobj(-15).decompress(bytes(bad[start : start + size]))
        except zlib.error:
            break
    p = tmp_path / "bad.gt3x"
    p.write_bytes(bytes(bad))
    ref = read_device(src)
    with pytest.warns(AccelcalWarning, match=r"log.bin is damaged at byte \d+ \(log.bin does not "
                      r"decompress after byte \d+ \(Error -3 .*\)\); the records after it \(\d+ "
                      r"bytes, \d+% of the log\) are lost"):
        stream = scan_device(p, chunk_size=1000)
    rec = concat(list(stream))
    assert 0 < len(rec) == stream.n_samples < len(ref)
    np.testing.assert_array_equal(rec.acc, ref.acc[: len(rec)])  # a prefix, intact
    np.testing.assert_array_equal(rec.time, ref.time[: len(rec)])
    with pytest.raises(InputError, match=r"zip archive is damaged \(log.bin does not "
                       r"decompress after byte \d+ \(Error -3 while "):
        read_device(p)  # the whole-file path refuses it: actfast would read it silently


@pytest.mark.parametrize(
    ("field", "value"),
    [("Acceleration Scale", "0"), ("Sample Rate", "0"), ("Sample Rate", "-30"),
     ("Sample Rate", "abc"), ("Acceleration Scale", "nan"), ("Acceleration Max", "1e308")],
)
def test_header_values_are_checked(tmp_path, capsys, field, value):
    from accelcal.cli import run

    info = "".join(
        f"{field}: {value}\r\n" if line.startswith(field + ":") else line + "\r\n"
        for line in INFO.splitlines()
    )
    p = synth_gt3x(tmp_path / "h.gt3x", synth_log(), info=info)
    match = rf"info.txt's {field} is '{value}', not a number from "
    one_line_error(scan_device, p, match)
    with pytest.raises(InputError, match=match):
        read_device(p)
    assert run(["still", str(p)]) == 2
    out, err = capsys.readouterr()
    assert out == "" and err.startswith(f"accelcal: error: {p}: info.txt's {field}")
    assert err.count("\n") == 1


@pytest.mark.parametrize(
    ("at", "value", "match"),
    [
        (12, 0, r"gives a sample rate of 0 Hz, not 1 to 100000"),  # actfast: divide by zero
        (12, 10**6, r"gives a sample rate of 1000000 Hz"),
        (20, 0x007FFFFF, r"gives an acceleration scale of inf, not a positive number"),
        (20, 0, r"gives an acceleration scale of 0.0, not a positive number"),
    ],
)
def test_parameters_values_are_checked(tmp_path, at, value, match):
    log = bytearray(synth_log(seconds=20))
    log[at : at + 4] = value.to_bytes(4, "little")  # SAMPLE_RATE or ACCEL_SCALE's value
    log[8 + 16] = checksum(log[:24])
    p = synth_gt3x(tmp_path / "r.gt3x", bytes(log))
    one_line_error(scan_gt3x, p, match)
    one_line_error(scan_device, p, match)
    with pytest.raises(InputError, match=match):
        read_device(p)  # checked before actfast


@pytest.mark.parametrize("how", ["log twice", "a stretch twice"])
def test_repeated_log_records_are_dropped_with_a_warning(tmp_path, how):
    log = synth_log()
    rec_size = len(record(0x00, 0, activity_payload(np.zeros((30, 3), int))))
    params = len(log) - 600 * rec_size
    if how == "log twice":
        bad, again, first = log + log, 600 * 30, 600 * 30
    else:  # seconds 100..149 again after second 149
        a, b = params + 100 * rec_size, params + 150 * rec_size
        bad, again, first = log[:b] + log[a:b] + log[b:], 50 * 30, 150 * 30
    src = synth_gt3x(tmp_path / "s.gt3x", log)
    p = synth_gt3x(tmp_path / "twice.gt3x", bad)
    ref = read_device(src)
    msg = rf"{again} samples \({again / 30:.1f} s\) repeat times already read \(1 stretch, " \
          rf"the first at sample {first}\) and were dropped"
    with pytest.warns(AccelcalWarning, match=msg):
        whole_file = read_device(p)
    with pytest.warns(AccelcalWarning, match=msg):
        stream = scan_device(p, chunk_size=777)
    assert stream.metadata["repeated_samples_dropped"] == again
    for rec in (whole_file, concat(list(stream))):
        assert len(rec) == len(ref)
        np.testing.assert_array_equal(rec.acc, ref.acc)
        np.testing.assert_array_equal(rec.time, ref.time)


def test_log_records_out_of_order_are_refused(tmp_path):
    log = synth_log(seconds=60)
    rec_size = len(record(0x00, 0, activity_payload(np.zeros((30, 3), int))))
    params = len(log) - 60 * rec_size
    seconds = [log[params + i * rec_size : params + (i + 1) * rec_size] for i in range(60)]
    p = synth_gt3x(tmp_path / "rev.gt3x", log[:params] + b"".join(seconds[::-1]))
    msg = r"time runs back at sample 30 to .* log records are out of order"
    one_line_error(scan_device, p, msg)
    with pytest.raises(InputError, match=msg):
        read_device(p)


@needs_real
def test_idle_sleep_to_a_damaged_time_is_refused(tmp_path):
    # the file ends asleep: pygt3x fills the sleep up to the last record's time, which a
    # damaged record puts 80 years on; refused in bounded time, as pygt3x would fill forever
    src = real("pygt3x/ISM_Enabled.gt3x")
    with zipfile.ZipFile(src) as z:
        log = bytearray(z.read("log.bin"))
    last = records(bytes(log))[-1][0]
    log[last + 2 : last + 6] = (0xFF000000).to_bytes(4, "little")  # its checksum now fails
    p = write_gt3x(src, tmp_path / "late.gt3x", bytes(log))
    msg = r"the log has an idle-sleep gap of 3\d{4} days from 2021-03-19 .*times are damaged"
    for reader in (scan_device, read_device):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", AccelcalWarning)  # the record's checksum
            with pytest.raises(InputError, match=msg):
                reader(p)


# --------------------------------------------------------------------------------------
# the records' spans: the time order tested record by record (`_activity_span`)


@given(st.lists(st.tuples(st.integers(0, 3), st.integers(0, 400), st.sampled_from(
    [1, 30, 100, 256, 1000, 5000, 10**9, 2 * 10**9])), min_size=1, max_size=12),
    st.integers(0, 2**33))
def test_record_spans_are_the_first_and_last_sample_times(recs, t0):
    """Where `_activity_span` gives the records' first and last times they are those of
    `_activity_time`, and within each record the times strictly increase (so the order of
    the records decides `TimeOrder`); where they would not, it gives None."""
    from accelcal.io._gt3x_decode import _activity_span, _activity_time
    from accelcal.io._gt3x_log import _Act, _Block

    k = len(recs)
    ts = t0 + np.cumsum([r[0] for r in recs]).astype(np.int64)
    n = np.array([r[1] for r in recs], dtype=np.int64)
    rate = np.array([r[2] for r in recs], dtype=np.int64)
    blk = _Block(data=np.zeros(1, np.uint8), pos=np.zeros(k, np.int64), offset=0, first=0,
                 sep=np.zeros(k, np.uint8), type=np.zeros(k, np.uint8), ts=ts,
                 size=np.zeros(k, np.int64), ok=np.ones(k, bool))
    op = _Act(blk, np.arange(k), rate, np.ones(k, np.float32), n)
    part = slice(0, k)
    time = _activity_time(op, part)
    span = _activity_span(op, part)
    starts = np.cumsum(n) - n
    has = n > 0
    if span is None:
        return
    first, last = span
    np.testing.assert_array_equal(first, time[starts[has]])
    np.testing.assert_array_equal(last, time[starts[has] + n[has] - 1])
    for a, m in zip(starts[has], n[has], strict=True):
        assert np.all(np.diff(time[a:a + m]) > 0)


def test_record_spans_refuse_wrapping_steps():
    """A record of more samples than its u32 offsets hold (they wrap back in time) has no
    span: its samples are put in order one by one."""
    from accelcal.io._gt3x_decode import _activity_span
    from accelcal.io._gt3x_log import _Act, _Block

    blk = _Block(data=np.zeros(1, np.uint8), pos=np.zeros(1, np.int64), offset=0, first=0,
                 sep=np.zeros(1, np.uint8), type=np.zeros(1, np.uint8),
                 ts=np.array([1_600_000_000]), size=np.zeros(1, np.int64), ok=np.ones(1, bool))
    wraps = _Act(blk, np.arange(1), np.array([1]), np.ones(1, np.float32), np.array([6]))
    assert _activity_span(wraps, slice(0, 1)) is None
    fits = _Act(blk, np.arange(1), np.array([1]), np.ones(1, np.float32), np.array([4]))
    assert _activity_span(fits, slice(0, 1)) is not None
