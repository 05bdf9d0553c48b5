"""The chunked Axivity .cwa reader (accelcal.io.cwa) against actfast and reference decodes.

actfast (`actfast.read(path, lenient=True)`) is the whole-file reference: acceleration must be
equal (both decode integers times a power of two), time within 1e-6 s (it is equal in
practice: the same integer nanoseconds), temperature within 1e-6 degC of
`accelcal.io.devices.read_device` (which interpolates actfast's per-block values).
scikit-digital-health's .npz decodes: accel exact (AX3) or to their 6 decimals (AX6); their
time interpolates block anchors, ours spaces samples nominally inside a block (as actfast),
hence 0.02 s there.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest

from accelcal._errors import AccelcalWarning, InputError
from accelcal._kernel_path import kernels
from accelcal.io.cwa import BLOCK_DTYPE, BLOCK_SIZE, HEADER_SIZE, _epoch_seconds, scan_cwa
from accelcal.io.cwa_writer import cwa_timestamps as pack_timestamps
from accelcal.io.devices import read_device, scan_device
from accelcal.recording import concat
from helpers import needs_real, real, traced_pass

CWA_FILES = [
    "GGIRread/ax3_testfile.cwa",
    "GGIRread/ax3_testfile_corrupt_blocks_0_13_14_142_143_144.cwa",
    "GGIRread/ax6_testfile.cwa",
    "openmovement/example-610-steps.cwa",
    "scikit-digital-health/ax3_sample.cwa",
    "scikit-digital-health/ax6_sample.cwa",
]
CORRUPT = "GGIRread/ax3_testfile_corrupt_blocks_0_13_14_142_143_144.cwa"


def whole(path: Path, **kw) -> tuple:
    """(concatenated Recording, stream), corrupt-block warnings silenced."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", AccelcalWarning)
        stream = scan_cwa(path, **kw)
        return concat(list(stream)), stream


def reference(path: Path):
    actfast = pytest.importorskip("actfast")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", AccelcalWarning)
        rec = read_device(path)
    hf = actfast.read(str(path), lenient=True)["timeseries"]["high_frequency"]
    return rec, hf


def assert_same_as_reference(rec, path: Path) -> None:
    ref, hf = reference(path)
    assert len(rec) == len(ref) == len(hf["datetime"])
    np.testing.assert_array_equal(rec.acc, np.asarray(hf["acceleration"], dtype=np.float64))
    np.testing.assert_allclose(rec.time, hf["datetime"] / 1e9, rtol=0, atol=1e-6)
    np.testing.assert_allclose(rec.temperature, ref.temperature, rtol=0, atol=1e-6)


# --------------------------------------------------------------------------------------
# synthetic files: real blocks repeated, with sequence, timestamps and checksums fixed up


def fix_checksums(blocks: np.ndarray) -> None:
    """Make the 16-bit word sum of each (k, 512) uint8 block zero."""
    words = blocks.view("<u2")
    words[:, -1] = 0
    words[:, -1] = (-words.sum(axis=1, dtype=np.uint32)) & 0xFFFF


def synth_cwa(src: Path, dst: Path, n_blocks: int, t0: int = 1_600_000_000) -> Path:
    """Write `n_blocks` blocks of `src` (cycled) with continuous time from `t0`."""
    data = np.fromfile(src, dtype=np.uint8)
    raw = data[HEADER_SIZE:]
    raw = raw[: raw.size // BLOCK_SIZE * BLOCK_SIZE].reshape(-1, BLOCK_SIZE)
    first = raw.view(BLOCK_DTYPE)[:, 0]
    spb, rate = int(first["sample_count"][0]), int(first["rate"][0])
    nps = 312_500 << (15 - (rate & 0x0F))
    with dst.open("wb") as f:
        f.write(data[:HEADER_SIZE].tobytes())
        for a in range(0, n_blocks, 4096):
            idx = np.arange(a, min(a + 4096, n_blocks))
            out = raw[idx % len(raw)].copy()
            b = out.view(BLOCK_DTYPE)[:, 0]
            start_ns = t0 * 10**9 + idx * spb * nps
            ts = -(-start_ns // 10**9)  # next whole second, reached at sample `offset`
            b["sequence_id"] = idx
            b["fractional"] &= 0x8000  # keep the format flag, fraction 0
            b["timestamp"] = pack_timestamps(ts)
            b["timestamp_offset"] = (ts * 10**9 - start_ns) // nps
            fix_checksums(out)
            f.write(out.tobytes())
    return dst


# --------------------------------------------------------------------------------------
# real files


@needs_real
@pytest.mark.parametrize("rel", CWA_FILES)
def test_matches_actfast_and_whole_file_reader(rel):
    p = real(rel)
    rec, stream = whole(p)
    assert stream.n_samples == len(rec)
    # the compiled decoder: float32 in g, the counts times a power of two, exact; the
    # numpy one (no extension): float64
    acc_type = np.float32 if hasattr(kernels, "cwa_decode") else np.float64
    assert rec.units == "g" and rec.acc.dtype == acc_type and rec.acc.shape[1] == 3
    assert_same_as_reference(rec, p)
    ref, _ = reference(p)
    assert stream.fs == ref.fs
    assert set(stream.metadata) == set(ref.metadata)
    for key, value in ref.metadata.items():
        if key != "reader":
            assert stream.metadata[key] == value, key
    assert stream.metadata["reader"].startswith("accelcal.io.cwa")


@needs_real
def test_corrupt_blocks_are_skipped_counted_and_warned_once():
    p = real(CORRUPT)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        stream = scan_cwa(p, chunk_size=1000)
        rec = concat(list(stream))
        rec2 = concat(list(stream))
    ours = [w for w in caught if issubclass(w.category, AccelcalWarning)]
    assert len(ours) == 1 and "6 corrupt blocks skipped" in str(ours[0].message)
    assert stream.metadata["corrupt_blocks"] == 6 and len(rec) == 16680 == stream.n_samples
    np.testing.assert_array_equal(rec.acc, rec2.acc)
    with pytest.warns(AccelcalWarning, match="6 corrupt blocks"):
        assert read_device(p).metadata["corrupt_blocks"] == 6
    # the clean recording minus the corrupted blocks
    clean, _ = whole(real("GGIRread/ax3_testfile.cwa"))
    keep = np.ones(145, bool)
    keep[[0, 13, 14, 142, 143, 144]] = False
    keep = np.repeat(keep, 120)
    np.testing.assert_array_equal(rec.acc, clean.acc[keep])
    np.testing.assert_array_equal(rec.time, clean.time[keep])
    assert_same_as_reference(rec, p)
    # GGIRread asserts data[1, x] = 0.7656 (block 1 is the first valid block)
    assert rec.acc[0, 0] == pytest.approx(0.7656, abs=1e-4)


@needs_real
@pytest.mark.parametrize("stem", ["ax3", "ax6"])
def test_matches_scikit_digital_health_reference(stem):
    p = real(f"scikit-digital-health/{stem}_sample.cwa")
    truth = np.load(real(f"scikit-digital-health/{stem}_data.npz"))
    rec, stream = whole(p)
    assert stream.fs == float(truth["fs"][0])
    assert rec.acc.shape == truth["accel"].shape
    if stem == "ax3":
        np.testing.assert_allclose(rec.acc, truth["accel"], rtol=0, atol=1e-9)
    else:  # skdh's AX6 truth is rounded to 6 decimals
        acc = rec.acc.astype(np.float64)  # rounded in float64, as skdh rounded
        np.testing.assert_allclose(np.round(acc, 6), truth["accel"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(rec.time, truth["time"], rtol=0, atol=0.02)
    # skdh: (raw - 171) / 3.142 held per block; ours: OM formula, interpolated
    raw_ours = (rec.temperature + 50) * 256 / 75
    raw_skdh = truth["temperature"] * 3.142 + 171
    assert np.abs(raw_ours - raw_skdh).mean() < 1.0


@needs_real
@pytest.mark.parametrize("rel", [CWA_FILES[0], CORRUPT, "GGIRread/ax6_testfile.cwa"])
@pytest.mark.parametrize("size", [1, 7, 1000])
def test_tiny_chunks_concatenate_to_the_whole(rel, size):
    p = real(rel)
    ref, _ = whole(p)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", AccelcalWarning)
        stream = scan_cwa(p, chunk_size=size)
    for _ in range(2):  # each pass starts again
        parts = list(stream)
        lengths = [len(c) for c in parts]
        assert all(n == size for n in lengths[:-1]) and 0 < lengths[-1] <= size
        starts = [c.metadata["chunk_start"] for c in parts]
        assert starts == list(np.cumsum([0, *lengths[:-1]]))
        joined = concat(parts)
        np.testing.assert_array_equal(joined.acc, ref.acc)
        np.testing.assert_array_equal(joined.time, ref.time)
        np.testing.assert_array_equal(joined.temperature, ref.temperature)
    assert parts[0].metadata["corrupt_blocks"] == stream.metadata["corrupt_blocks"]


@needs_real
def test_scan_device_uses_the_chunked_reader_and_units():
    p = real("GGIRread/ax3_testfile.cwa")
    stream = scan_device(p, chunk_size=5000)
    assert stream.metadata["reader"].startswith("accelcal.io.cwa")
    assert [len(c) for c in stream] == [5000, 5000, 5000, 2400]
    assert read_device(p).metadata["reader"].startswith("actfast")  # unchanged
    g = concat(stream)
    ms2 = concat(scan_device(p, units="m/s^2"))
    assert ms2.units == "m/s^2"
    np.testing.assert_allclose(ms2.acc, g.acc * 9.80665)
    with pytest.raises(InputError, match="units"):
        scan_device(p, units="counts")
    with pytest.raises(InputError, match="chunk_size"):
        scan_cwa(p, chunk_size=0)


@needs_real
def test_refuses_bad_files(tmp_path):
    head = real("GGIRread/ax3_testfile.cwa").read_bytes()[:1024]
    p = tmp_path / "header_only.cwa"
    p.write_bytes(head)
    with pytest.raises(InputError, match="no accelerometer samples"):
        scan_cwa(p)
    with pytest.raises(InputError, match="no accelerometer samples"):
        scan_device(p)
    with pytest.raises(InputError, match="no such file"):
        scan_cwa(tmp_path / "missing.cwa")
    q = tmp_path / "text.cwa"
    q.write_text("hello\n" * 300)
    with pytest.raises(InputError, match="not an Axivity"):
        scan_cwa(q)


def test_timestamp_decoding():
    sec, ok = _epoch_seconds(np.array([0x4CB4ADC7, 0, pack_timestamps([951782400])[0]], "<u4"))
    assert sec[0] == 1_551_178_507 and ok.tolist() == [True, False, True]  # 2019-02-26 10:55:07
    assert sec[2] == 951782400  # 2000-02-29, a leap day
    t = np.array([1_600_000_000, 1_709_164_800, 1_900_000_000])  # incl. 2024-02-29
    np.testing.assert_array_equal(_epoch_seconds(pack_timestamps(t))[0], t)


# --------------------------------------------------------------------------------------
# synthetic files


@needs_real
@pytest.mark.parametrize("src", ["openmovement/example-610-steps.cwa", "GGIRread/ax6_testfile.cwa"])
def test_synthetic_multi_batch_file_matches_actfast(tmp_path, src):
    p = synth_cwa(real(src), tmp_path / "synth.cwa", 4500)  # > 2 batches of 2000 blocks
    rec, stream = whole(p)
    assert stream.n_samples == len(rec) == 4500 * (40 if stream.metadata["has_gyro"] else 120)
    assert_same_as_reference(rec, p)
    assert np.all(np.diff(rec.time) > 0)


@needs_real
def test_odd_blocks_match_actfast(tmp_path):
    """A short block, a block without "AX", a bad checksum and a partial block at the end."""
    p = synth_cwa(real("GGIRread/ax3_testfile.cwa"), tmp_path / "odd.cwa", 300)
    data = np.fromfile(p, dtype=np.uint8)
    blocks = data[HEADER_SIZE:].reshape(-1, BLOCK_SIZE)
    b = blocks.view(BLOCK_DTYPE)[:, 0]
    b["sample_count"][5] = 100  # fewer samples than the block holds
    fix_checksums(blocks[5:6])
    blocks[77, 0:2] = 0  # no "AX" magic (actfast: skipped with a non-checksum warning)
    fix_checksums(blocks[77:78])
    blocks[200, 100] ^= 0xFF  # checksum failure
    with p.open("wb") as f:
        f.write(data.tobytes())
        f.write(blocks[0, :300].tobytes())  # partial block: ignored
    with pytest.warns(AccelcalWarning, match="2 corrupt blocks"):
        stream = scan_cwa(p, chunk_size=999)
    rec = concat(stream)
    assert stream.metadata["corrupt_blocks"] == 2
    assert len(rec) == stream.n_samples == 298 * 120 - 20
    assert_same_as_reference(rec, p)


@needs_real
def test_memory_is_bounded_by_the_chunk(tmp_path):
    src = real("openmovement/example-610-steps.cwa")
    p = synth_cwa(src, tmp_path / "long.cwa", 100_000)  # 51 MB, 12 M samples, 33 h
    assert p.stat().st_size > 50e6
    size = 100_000
    chunk_bytes = size * 3 * 8  # the chunk's acceleration array
    decoded_bytes = 12_000_000 * (3 + 1 + 1) * 8  # acc, time, temperature of the file
    stream, n, last, _, peak = traced_pass(lambda: scan_cwa(p, chunk_size=size))
    assert n == stream.n_samples == 12_000_000
    assert last is not None and last.time[-1] > last.time[0]
    assert peak < 10 * chunk_bytes, peak
    assert peak < decoded_bytes / 20


@needs_real
def test_file_growing_after_the_stream_is_opened(tmp_path):
    src = real("GGIRread/ax3_testfile.cwa")
    p = synth_cwa(src, tmp_path / "grow.cwa", 100)
    stream = scan_cwa(p, chunk_size=50_000)
    assert stream.n_samples == 12_000
    synth_cwa(src, p, 1000)  # a logger still writing: more blocks on the next pass
    parts = list(stream)
    assert [len(c) for c in parts] == [50_000, 50_000, 20_000]
    assert_same_as_reference(concat(parts), p)


def test_simulated_cwa_reads_back_and_calibrates_to_the_truth(tmp_path):
    # accelcal.simulate.write_cwa: a simulated day part as an AX3 file, read by this reader
    # and by actfast alike, and calibrated from the file to the simulated truth
    from accelcal import calibrate, simulate

    sim = simulate.free_living(hours=3.0, fs=100.0, rng=3)
    p = simulate.write_cwa(tmp_path / "sim.cwa", list(sim.recording.chunks(100_000)),
                           t0=1_700_000_001)
    rec, stream = whole(p, chunk_size=77_777)
    n = len(sim.recording) // 80 * 80  # whole blocks
    assert len(rec) == stream.n_samples == n
    np.testing.assert_array_equal(rec.acc, np.round(sim.recording.acc[:n] * 256.0) / 256.0)
    np.testing.assert_allclose(rec.time, 1_700_000_001 + np.arange(n) / 100.0, atol=1e-6)
    assert_same_as_reference(rec, p)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", AccelcalWarning)
        res = calibrate(p)
    got, truth = res.calibration.canonical(), sim.sensor.truth.canonical()
    z_offset = (got.offset - truth.offset) / res.uncertainty.offset
    assert res.status.value == "ok"
    assert np.all(np.abs(z_offset) < 5), z_offset
    assert np.abs(got.offset - truth.offset).max() < 0.5e-3  # g: well under a milli-g


@pytest.mark.parametrize("fs", [12.5, 25.0, 400.0])
def test_simulated_cwa_times_are_exact_at_any_device_rate(tmp_path, fs):
    from accelcal import Recording, simulate

    n = 80 * 37 + 11  # 11 samples short of a block: left out
    acc = np.zeros((n, 3))
    acc[:, 2] = 1.0
    acc[5] = [20.0, -50.0, 0.0]  # beyond +-8 g: clipped as the device would
    p = simulate.write_cwa(tmp_path / "r.cwa", Recording(acc, fs, "g"), t0=1_600_000_007)
    rec, _ = whole(p)
    assert len(rec) == 80 * 37
    np.testing.assert_allclose(rec.time, 1_600_000_007 + np.arange(len(rec)) / fs, atol=1e-6)
    np.testing.assert_array_equal(rec.acc[5], [8.0 - 1 / 256, -8.0, 0.0])
    assert_same_as_reference(rec, p)
    with pytest.raises(InputError, match="whole seconds"):
        simulate.write_cwa(tmp_path / "x.cwa", Recording(acc, fs, "g"), t0=1.5)
    acc[3, 0] = np.nan
    with pytest.raises(InputError, match="finite"):
        simulate.write_cwa(tmp_path / "y.cwa", Recording(acc, fs, "g"))
    assert not (tmp_path / "y.cwa").exists()


# --------------------------------------------------------------------------------------
# time that repeats or runs back: a stretch read twice is dropped, blocks out of order refused


def lab_cwa(path: Path) -> Path:
    """A simulated lab session (24 poses at 100 Hz) as an AX3 file."""
    from accelcal import simulate

    sim = simulate.lab_session(simulate.random_sensor("g", rng=5), rng=5)
    return simulate.write_cwa(path, sim.recording, t0=1_650_000_000)


def still_count(capsys, path: Path) -> tuple[int, str]:
    from accelcal.cli import run

    assert run(["still", str(path)]) == 0
    out, err = capsys.readouterr()
    return int(out.split()[0]), err


def warned(fn, *args, **kw):
    """(result, messages of the AccelcalWarnings `fn` gave)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", AccelcalWarning)
        out = fn(*args, **kw)
    return out, [str(w.message) for w in caught]


@pytest.mark.parametrize("how", ["data twice", "whole file twice", "a stretch twice"])
def test_repeated_blocks_are_dropped_with_a_warning(tmp_path, capsys, how):
    src = lab_cwa(tmp_path / "lab.cwa")
    data = src.read_bytes()
    blocks = data[HEADER_SIZE:]
    n_blocks = len(blocks) // BLOCK_SIZE
    if how == "data twice":
        bad, again = data + blocks, n_blocks * 80
    elif how == "whole file twice":  # the second header: two blocks without the AX magic
        bad, again = data + data, n_blocks * 80
    else:  # blocks 40..59 written again after block 59
        cut = HEADER_SIZE + 60 * BLOCK_SIZE
        bad, again = data[:cut] + data[HEADER_SIZE + 40 * BLOCK_SIZE : cut] + data[cut:], 20 * 80
    p = tmp_path / "bad.cwa"
    p.write_bytes(bad)
    ref, _ = whole(src)
    first = 60 * 80 if how == "a stretch twice" else len(ref)
    expected = [
        f"{p}: {again} samples ({again / 100:.1f} s) repeat times already read (1 stretch, "
        f"the first at sample {first}) and were dropped: the file holds data blocks written "
        "twice or with a damaged time"
    ]
    if how == "whole file twice":
        expected.insert(0, f"{p}: 2 corrupt blocks skipped (bad checksum or header); their "
                        "samples are missing")
    for size in (7, 1000, 10**6):
        stream, said = warned(scan_cwa, p, chunk_size=size)
        rec, more = warned(lambda s=stream: concat(list(s)))
        assert said == expected and more == []  # warned once, when the stream is opened
        assert stream.n_samples == len(rec) == len(ref)
        assert stream.metadata["repeated_samples_dropped"] == again
        np.testing.assert_array_equal(rec.acc, ref.acc)
        np.testing.assert_array_equal(rec.time, ref.time)
        np.testing.assert_allclose(rec.temperature, ref.temperature, atol=1e-9)
    full, said = warned(read_device, p)  # the whole-file path (actfast) drops the same samples
    assert said[-1] == expected[-1]
    np.testing.assert_array_equal(full.acc, ref.acc)
    np.testing.assert_array_equal(full.time, ref.time)
    n_ref, _ = still_count(capsys, src)
    n_bad, err = still_count(capsys, p)
    assert n_bad == n_ref > 10 and "repeat times already read" in err


def test_blocks_out_of_order_are_refused(tmp_path, capsys):
    from accelcal.cli import run

    data = lab_cwa(tmp_path / "lab.cwa").read_bytes()
    blocks = [data[i : i + BLOCK_SIZE] for i in range(HEADER_SIZE, len(data), BLOCK_SIZE)]
    p = tmp_path / "reversed.cwa"
    p.write_bytes(data[:HEADER_SIZE] + b"".join(blocks[::-1]))
    msg = r"time runs back at sample 80 to .* before the first sample .* data blocks are out of"
    with pytest.raises(InputError, match=msg):
        scan_cwa(p, chunk_size=1000)
    with pytest.raises(InputError, match=msg):
        read_device(p)
    assert run(["still", str(p)]) == 2
    out, err = capsys.readouterr()
    assert out == "" and err.startswith("accelcal: error: ") and err.count("\n") == 1
