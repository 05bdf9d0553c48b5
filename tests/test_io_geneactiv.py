"""The chunked GENEActiv .bin reader (accelcal.io.geneactiv) against actfast and reference decodes.

actfast (`actfast.read(path, lenient=True)`) is the whole-file reference. It computes
acceleration in float32, and so does the chunked reader: the float64 arrays are equal (max
abs difference 0, not merely within float32 rounding); time is equal (the same integer
nanoseconds, converted the same way); temperature is equal to
`accelcal.io.devices.read_device`'s (which interpolates actfast's per-page values).
Independent of actfast: a per-sample pure-Python decode written from the format's
description, synthetic files of known raw values, GGIRread's asserted values and
scikit-digital-health's truth decode (its acceleration to 5e-5 g, time exact, temperature
held per page where ours is interpolated, hence within one page step).
"""

from __future__ import annotations

import warnings
from datetime import datetime
from pathlib import Path

import numpy as np
import pytest

from accelcal._errors import AccelcalWarning, InputError
from accelcal._kernel_path import kernels
from accelcal.io import _geneactiv_pages, geneactiv
from accelcal.io.devices import read_device, scan_device
from accelcal.io.geneactiv import scan_geneactiv
from accelcal.recording import concat
from helpers import needs_real, real, traced_pass

GGIR = "GGIRread/GENEActiv_testfile.bin"  # truncated copy: 17 pages, the last one cut
WRISTPY = "wristpy/example_geneactiv.bin"
# (file, samples, rate): pages x 300 from the folders' README files; GGIRread's last page
# is cut after 2781 hex digits (231 whole samples of 12 digits)
FILES = [
    (GGIR, 16 * 300 + 2781 // 12, 85.7),
    ("actfast/geneactiv.bin", 20 * 300, 60.0),
    ("scikit-digital-health/gnactv_sample.bin", 3 * 300, 50.0),
    (WRISTPY, 91 * 300, 60.0),
]
RELS = [f[0] for f in FILES]
HEADER_LINES = 59


def quiet_scan(path: Path, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", AccelcalWarning)
        return scan_geneactiv(path, **kw)


def whole(path: Path, **kw):
    """(concatenated Recording, stream), this reader's warnings silenced."""
    stream = quiet_scan(path, **kw)
    return concat(list(stream)), stream


def actfast_read(path: Path) -> dict:
    actfast = pytest.importorskip("actfast")
    return actfast.read(str(path), lenient=True)["timeseries"]


def assert_same_as_actfast(rec, path: Path) -> None:
    """Sample by sample: acceleration, time and temperature exactly as actfast's."""
    ts = actfast_read(path)
    hf, lf = ts["high_frequency"], ts["low_frequency"]
    assert len(rec) == len(hf["datetime"])
    np.testing.assert_array_equal(rec.acc, np.asarray(hf["acceleration"], dtype=np.float64))
    np.testing.assert_array_equal(rec.time, np.asarray(hf["datetime"]).astype(np.float64) / 1e9)
    t_page = np.asarray(lf["datetime"]).astype(np.float64) / 1e9
    temp = np.interp(rec.time, t_page, np.asarray(lf["temperature"], dtype=np.float64))
    np.testing.assert_array_equal(rec.temperature, temp)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", AccelcalWarning)
        np.testing.assert_array_equal(rec.temperature, read_device(path).temperature)


# --------------------------------------------------------------------------------------
# files: real pages edited, and pages written from known raw values


def split_file(path: Path) -> tuple[list[bytes], list[list[bytes]], bytes]:
    """(header lines, pages of 10 lines, line ending) of an intact .bin file."""
    data = path.read_bytes()
    nl = b"\r\n" if b"\r\n" in data else b"\n"
    lines = data.split(nl)
    if lines[-1] == b"":
        lines.pop()
    body = lines[HEADER_LINES:]
    return lines[:HEADER_LINES], [body[i : i + 10] for i in range(0, len(body), 10)], nl


def write_file(dst: Path, head: list[bytes], pages: list[list[bytes]], nl: bytes = b"\n") -> Path:
    with dst.open("wb") as f:
        f.write(nl.join(head) + nl)
        for page in pages:
            f.write(nl.join(page) + nl)
    return dst


def synth_bin(src: Path, dst: Path, n_pages: int, t0: int = 1_600_000_000) -> Path:
    """`n_pages` whole pages of `src` (cycled), renumbered, with continuous page times."""
    head, pages, nl = split_file(src)
    pages = [p for p in pages if len(p) == 10 and len(p[9]) == 3600]
    freq = float(pages[0][8].split(b":")[1])
    head = [b"Number of Pages:%d" % n_pages if h.startswith(b"Number of") else h for h in head]
    ms = t0 * 1000 + np.rint(np.arange(n_pages) * 300 / freq * 1000).astype(np.int64)
    stamps = ms.astype("datetime64[ms]").astype(str)
    with dst.open("wb") as f:
        f.write(nl.join(head) + nl)
        for i in range(n_pages):
            page = list(pages[i % len(pages)])
            s = stamps[i]
            page[2] = b"Sequence Number:%d" % i
            page[3] = f"Page Time:{s[:10]} {s[11:19]}:{s[20:23]}".encode()
            f.write(nl.join(page) + nl)
    return dst


GAIN = (25000, 25500, 24800)
OFFSET = (-1200, 300, 900)


def header_lines(n_pages: int, freq: float = 100.0) -> list[bytes]:
    text = [
        "Device Identity",
        "Device Unique Serial Code:123456",
        "Device Type:GENEActiv",
        "Device Model:1.2",
        "Device Firmware Version:Ver06.17",
        "Calibration Date:2023-09-08 14:14:04:000",
        "",
        "Device Capabilities",
        "Accelerometer Range:-8 to 8",
        *["Cap:x"] * 8,
        "",
        "Configuration Info",
        f"Measurement Frequency:{freq:g} Hz",
        "Measurement Period:24 Hours",
        "Start Time:2024-01-01 00:00:00:000",
        "Time Zone:GMT +00:00",
        "",
        "Trial Info",
        *["Trial:x"] * 10,
        "",
        "Subject Info",
        *["Subject:x"] * 8,
        "",
        "Calibration Data",
        f"x gain:{GAIN[0]}",
        f"x offset:{OFFSET[0]}",
        f"y gain:{GAIN[1]}",
        f"y offset:{OFFSET[1]}",
        f"z gain:{GAIN[2]}",
        f"z offset:{OFFSET[2]}",
        "Volts:300",
        "Lux:800",
        "",
        "Memory Status",
        f"Number of Pages:{n_pages}",
        "",
    ]
    assert len(text) == HEADER_LINES
    return [t.encode() for t in text]


def page_lines(seq: int, time: str, temp: float, freq: float, raw: np.ndarray) -> list[bytes]:
    """One page of (300, 3) raw 12-bit values, encoded as the format describes."""
    twelve = np.asarray(raw, dtype=np.int64) & 0xFFF
    hexline = "".join(f"{x:03X}{y:03X}{z:03X}{(7 << 2):03X}" for x, y, z in twelve)
    return [
        b"Recorded Data",
        b"Device Unique Serial Code:123456",
        b"Sequence Number:%d" % seq,
        f"Page Time:{time}".encode(),
        b"Unassigned:",
        f"Temperature:{temp}".encode(),
        b"Battery voltage:4.0000",
        b"Device Status:Recording",
        f"Measurement Frequency:{freq:.1f}".encode(),
        hexline.encode(),
    ]


def known_file(dst: Path, n_pages: int = 3, nl: bytes = b"\n", seed: int = 1):
    rng = np.random.default_rng(seed)
    raw = rng.integers(-2048, 2048, size=(n_pages, 300, 3))
    raw[0, :4] = [[-2048, 2047, 0], [-1, 1, 2047], [2047, -2048, -1], [0, 0, 0]]
    pages = [
        page_lines(i, f"2024-01-01 00:00:{3 * i:02d}:250", 20.0 + i, 100.0, raw[i])
        for i in range(n_pages)
    ]
    return write_file(dst, header_lines(n_pages), pages, nl), raw


# --------------------------------------------------------------------------------------
# files of known raw values (no real data needed)


@pytest.mark.parametrize("nl", [b"\n", b"\r\n"])
def test_known_raw_values(tmp_path, nl):
    p, raw = known_file(tmp_path / "known.bin", nl=nl)
    rec, stream = whole(p, chunk_size=250)
    assert stream.n_samples == len(rec) == 900 and stream.fs == 100.0
    gain, offset = np.array(GAIN, np.float32), np.array(OFFSET, np.float32)
    want = ((raw.reshape(-1, 3).astype(np.float32) * np.float32(100)) - offset) / gain
    np.testing.assert_array_equal(rec.acc, want.astype(np.float64))
    # exact g (float64) agrees to float32 rounding
    exact = (raw.reshape(-1, 3) * 100.0 - np.array(OFFSET)) / np.array(GAIN)
    np.testing.assert_allclose(rec.acc, exact, rtol=2**-23, atol=0)
    start = (datetime(2024, 1, 1, 0, 0, 0, 250000) - datetime(1970, 1, 1)).total_seconds()
    want_t = start + 3.0 * np.repeat(np.arange(3), 300) + np.tile(np.arange(300), 3) / 100.0
    np.testing.assert_allclose(rec.time, want_t, rtol=0, atol=1e-6)
    # the temperature is 20 + page at page starts, linear between, held after the last
    np.testing.assert_array_equal(rec.temperature[[0, 300, 600]], [20.0, 21.0, 22.0])
    np.testing.assert_allclose(rec.temperature[150], 20.0 + 1.5 / 3.0)
    assert np.all(rec.temperature[600:] == 22.0)
    m = stream.metadata
    assert m["serial"] == "123456" and m["device"] == "GENEActiv 1.2" and m["range_g"] == 8
    assert m["corrupt_blocks"] == 0 and m["header_pages"] == 3 and "reader_warnings" not in m


def test_empty_and_bad_files_are_refused(tmp_path):
    p = write_file(tmp_path / "header_only.bin", header_lines(0), [])
    with pytest.raises(InputError, match="no accelerometer samples") as err:
        scan_geneactiv(p)
    assert "\n" not in str(err.value) and "no data pages" in str(err.value)
    with pytest.raises(InputError, match="no accelerometer samples"):
        scan_device(p)

    _, raw = known_file(tmp_path / "k.bin")
    pages = [page_lines(i, "2024-01-01 00:00:00:000", 20, 100, raw[i]) for i in range(2)]
    for page in pages:
        page[9] = page[9][:-1] + b"#"  # not hex
    p = write_file(tmp_path / "all_corrupt.bin", header_lines(2), pages)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", AccelcalWarning)
        with pytest.raises(InputError, match=r"no accelerometer samples \(2 pages, none readable"):
            scan_geneactiv(p)

    head = [b"x gain:" if h.startswith(b"x gain") else h for h in header_lines(1)]
    p = write_file(tmp_path / "no_gain.bin", head, pages[:1])
    with pytest.raises(InputError, match="'x gain'"):
        scan_geneactiv(p)
    q = tmp_path / "text.bin"
    q.write_text("hello\n" * 100)
    with pytest.raises(InputError, match="not a GENEActiv"):
        scan_geneactiv(q)
    with pytest.raises(InputError, match="no such file"):
        scan_geneactiv(tmp_path / "missing.bin")
    with pytest.raises(InputError, match="chunk_size"):
        scan_geneactiv(q, chunk_size=0)
    with pytest.raises(InputError, match="units"):
        scan_geneactiv(q, units="counts")


@pytest.mark.parametrize(
    ("line", "value", "match"),
    [
        ("Measurement Frequency", "1e308 Hz",
         r"the header's Measurement Frequency is '1e308 Hz', not a number from 0.001 to 100000"),
        ("Measurement Frequency", "0 Hz", r"Measurement Frequency is '0 Hz'"),
        ("Measurement Frequency", "nan Hz", r"Measurement Frequency is 'nan Hz'"),
        ("Number of Pages", "inf", r"the header's Number of Pages is 'inf', not a number"),
        ("Accelerometer Range", "-8 to 1" + "0" * 400,
         r"the header's Accelerometer Range is '-8 to 1" + "0" * 30 + r"\.\.\.', not a range "),
        ("x gain", "9" * 50, r"Calibration Data 'x gain' is " + "9" * 37 + r"\.\.\., not a 32"),
    ],
)
def test_header_values_are_checked(tmp_path, capsys, line, value, match):
    from accelcal.cli import run

    _, raw = known_file(tmp_path / "k.bin")
    pages = [page_lines(i, f"2024-01-01 00:00:0{3 * i}:000", 20, 100, raw[i]) for i in range(3)]
    head = [f"{line}:{value}".encode() if h.startswith(line.encode()) else h
            for h in header_lines(3)]
    p = write_file(tmp_path / "h.bin", head, pages)
    for reader in (scan_geneactiv, scan_device, read_device):
        with pytest.raises(InputError, match=match) as err:
            reader(p)
        assert "\n" not in str(err.value) and str(err.value).startswith(f"{p}: ")
    assert run(["still", str(p)]) == 2
    out, err = capsys.readouterr()
    assert out == "" and err.startswith(f"accelcal: error: {p}: the header's ")
    assert err.count("\n") == 1


def test_pages_read_twice_are_dropped_and_pages_out_of_order_refused(tmp_path):
    p, _ = known_file(tmp_path / "k.bin", n_pages=6)
    head, pages, nl = split_file(p)
    ref, _ = whole(p)
    twice = write_file(tmp_path / "twice.bin", head, pages + pages[2:5], nl)
    msg = (f"{twice}: 900 samples (9.0 s) repeat times already read (1 stretch, the first at "
           "sample 1800) and were dropped: the file holds pages written twice or with a "
           "damaged time")
    for size in (7, 1000):
        with pytest.warns(AccelcalWarning) as caught:
            stream = scan_geneactiv(twice, chunk_size=size)
        assert [str(w.message) for w in caught] == [msg]
        rec = concat(list(stream))
        assert stream.n_samples == len(rec) == len(ref) == 1800
        assert stream.metadata["repeated_samples_dropped"] == 900
        for name in ("acc", "time", "temperature"):
            np.testing.assert_array_equal(getattr(rec, name), getattr(ref, name))
    with pytest.warns(AccelcalWarning) as caught:
        full = read_device(twice)
    assert [str(w.message) for w in caught] == [msg]
    np.testing.assert_array_equal(full.acc, ref.acc)
    np.testing.assert_array_equal(full.time, ref.time)
    backwards = write_file(tmp_path / "back.bin", head, pages[::-1], nl)
    for reader in (scan_geneactiv, read_device):
        with pytest.raises(InputError, match=r"time runs back at sample 300 to 2024-01-01 "
                           r"00:00:12.250, before the first sample \(2024-01-01 00:00:15.250\)"
                           r": the pages are out of order"):
            reader(backwards)


# --------------------------------------------------------------------------------------
# real files


@needs_real
@pytest.mark.parametrize("rel", RELS)
@pytest.mark.parametrize("size", [7, 300, 1000, None])
def test_matches_actfast_sample_by_sample(rel, size):
    p = real(rel)
    _, n, fs = next(f for f in FILES if f[0] == rel)
    size = size or n  # None: the whole file in one chunk
    if rel == GGIR:
        with pytest.warns(AccelcalWarning, match="page 16 is truncated: 231 of 300 samples"):
            stream = scan_geneactiv(p, chunk_size=size)
    else:
        stream = scan_geneactiv(p, chunk_size=size)  # no warning (warnings are errors)
    assert stream.n_samples == n and stream.fs == fs
    for _ in range(2):  # each pass starts again
        parts = list(stream)
        lengths = [len(c) for c in parts]
        assert all(k == size for k in lengths[:-1]) and 0 < lengths[-1] <= size
        assert [c.metadata["chunk_start"] for c in parts] == list(np.cumsum([0, *lengths[:-1]]))
        rec = concat(parts)
        # the compiled decoder: float32, the values actfast computes in float32, kept; the
        # numpy one (no extension): float64
        acc_type = np.float32 if hasattr(kernels, "bin_samples") else np.float64
        assert len(rec) == n and rec.units == "g" and rec.acc.dtype == acc_type
        assert_same_as_actfast(rec, p)
    assert np.all(np.diff(rec.time) > 0)


@needs_real
@pytest.mark.parametrize("rel", RELS)
def test_metadata_matches_read_device(rel):
    p = real(rel)
    _, stream = whole(p)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", AccelcalWarning)
        ref = read_device(p)
    assert stream.fs == ref.fs and stream.units == ref.units
    ours = dict(stream.metadata)
    problems = ours.pop("reader_warnings", None)
    assert set(ours) == set(ref.metadata)
    for key, value in ref.metadata.items():
        if key != "reader":
            assert ours[key] == value, key
    assert ours["reader"].startswith("accelcal.io.geneactiv")
    if rel == GGIR:  # README: header says 222048 pages, 17 present, the last one cut
        assert problems == [
            "page 16 is truncated: 231 of 300 samples kept",
            "the header announces 222048 pages, the file holds 17",
        ]
    else:
        assert problems is None


@needs_real
@pytest.mark.parametrize("rel", RELS)
def test_pure_python_decode_of_first_and_last_pages(rel):
    """Each sample decoded on its own from the text, as the format describes it."""
    p = real(rel)
    head, pages, _ = split_file(p)
    cal = dict(h.decode().split(":", 1) for h in head if b"gain" in h or b"offset" in h)
    rec, _ = whole(p)
    pos = 0
    for i, page in enumerate(pages):
        hexline = page[9].strip().decode()
        n = len(hexline) // 12
        if i in (0, 1, len(pages) - 1):
            fields = dict(line.decode().strip().split(":", 1) for line in page[1:9])
            t0 = datetime.strptime(fields["Page Time"], "%Y-%m-%d %H:%M:%S:%f")
            t0_s = (t0 - datetime(1970, 1, 1)).total_seconds()
            freq = float(fields["Measurement Frequency"])
            for j in range(n):
                for axis, name in enumerate("xyz"):
                    v = int(hexline[12 * j + 3 * axis : 12 * j + 3 * axis + 3], 16)
                    v = v - 4096 if v >= 2048 else v
                    g32 = np.float32(v) * np.float32(100) - np.float32(cal[f"{name} offset"])
                    g32 = g32 / np.float32(cal[f"{name} gain"])
                    assert rec.acc[pos + j, axis] == float(g32)
                # actfast's integer-ns spacing is within 1 us of i / f over a page
                assert abs(rec.time[pos + j] - (t0_s + j / freq)) < 1e-6
            assert rec.temperature[pos] == float(np.float32(fields["Temperature"]))
        pos += n
    assert pos == len(rec)


@needs_real
def test_ggiread_assertions():
    rec, stream = whole(real(GGIR))
    assert stream.fs == 85.7 and len(rec) == 5031
    assert rec.temperature[0] == pytest.approx(21.5)
    assert rec.acc[299, 2] == pytest.approx(-0.808364, abs=1e-6)
    # GGIRread: 1369905174.5 in Europe/London (BST); we keep the device clock as UTC.
    assert rec.time[0] == 1369905174.5 + 3600
    assert stream.metadata["timezone"] == "GMT +01:00"
    assert stream.metadata["header_pages"] == 222048


@needs_real
def test_against_skdh_reference():
    rec, _ = whole(real("scikit-digital-health/gnactv_sample.bin"))
    truth = np.load(real("scikit-digital-health/gnactv_data.npz"))
    np.testing.assert_allclose(rec.acc, truth["accel"], rtol=0, atol=5e-5)
    np.testing.assert_array_equal(rec.time, truth["time"])
    diff = np.abs(rec.temperature - truth["temperature"])  # skdh holds, we interpolate
    assert diff.max() < 1.0 and diff.mean() < 0.3


@needs_real
@pytest.mark.parametrize("rel", RELS)
def test_whole_batch_parse_equals_page_by_page_parse(rel):
    p = real(rel)
    header = geneactiv._read_header(p)
    text = p.read_bytes()[header.data_offset :]
    if rel == GGIR:  # the cut last page takes the page-by-page path; look at the others
        text = text[: text.rfind(b"\nRecorded Data") + 1]
    fast = _geneactiv_pages._parse_regular(text)
    slow = _geneactiv_pages._parse_pages(text, 0, False)
    assert fast is not None
    for name in ("page_ns", "period_ns", "counts", "anchor_ns", "anchor_temp"):
        np.testing.assert_array_equal(getattr(fast, name), getattr(slow, name), err_msg=name)
    assert fast.data == slow.data and len(fast.data) == 1800 * fast.counts.size
    assert (fast.pages, fast.corrupt, fast.truncated) == (slow.pages, 0, [])
    assert fast.first_rate == slow.first_rate


@needs_real
def test_crlf_and_lf_files_read_the_same(tmp_path):
    src = real("actfast/geneactiv.bin")  # LF; GGIRread's file is CRLF
    crlf = tmp_path / "crlf.bin"
    crlf.write_bytes(src.read_bytes().replace(b"\n", b"\r\n"))
    a, _ = whole(src, chunk_size=999)
    b, _ = whole(crlf, chunk_size=999)
    for name in ("acc", "time", "temperature"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))


@needs_real
def test_scan_device_uses_the_chunked_reader_and_units():
    p = real(WRISTPY)
    stream = scan_device(p, chunk_size=10_000)
    assert stream.metadata["reader"].startswith("accelcal.io.geneactiv")
    assert [len(c) for c in stream] == [10_000, 10_000, 7300]
    assert read_device(p).metadata["reader"].startswith("actfast")  # unchanged
    g = concat(stream)
    ms2 = concat(scan_device(p, units="m/s^2"))
    assert ms2.units == "m/s^2"
    np.testing.assert_array_equal(ms2.acc, read_device(p, units="m/s^2").acc)
    np.testing.assert_allclose(ms2.acc, g.acc.astype(np.float64) * 9.80665, rtol=1e-15)
    with pytest.raises(InputError, match="units"):
        scan_device(p, units="counts")
    with pytest.raises(InputError, match="chunk_size"):
        scan_device(p, chunk_size=0)


# --------------------------------------------------------------------------------------
# damaged files


def clean_minus_page(clean, page: int):
    keep = np.ones(len(clean), bool)
    keep[page * 300 : (page + 1) * 300] = False
    return keep


@needs_real
def test_corrupted_hex_line_is_skipped_counted_and_warned(tmp_path):
    src = real(WRISTPY)
    head, pages, nl = split_file(src)
    line = pages[10][9]
    pages[10][9] = line[:1234] + b"G" + line[1235:]
    p = write_file(tmp_path / "bad_hex.bin", head, pages, nl)
    with pytest.warns(AccelcalWarning, match="1 corrupt page skipped") as caught:
        stream = scan_geneactiv(p, chunk_size=7)
    assert len(caught) == 1
    rec = concat(stream)
    assert stream.metadata["corrupt_blocks"] == 1 and len(rec) == stream.n_samples == 27000
    assert "reader_warnings" not in stream.metadata
    clean, _ = whole(src)
    keep = clean_minus_page(clean, 10)
    np.testing.assert_array_equal(rec.acc, clean.acc[keep])
    np.testing.assert_array_equal(rec.time, clean.time[keep])
    # the page's temperature is still used (its header is intact), as actfast does
    np.testing.assert_array_equal(rec.temperature, clean.temperature[keep])
    assert_same_as_actfast(rec, p)


@needs_real
@pytest.mark.parametrize("size", [7, 1000])
def test_damaged_page_headers_cost_that_page_only(tmp_path, size):
    src = real(WRISTPY)
    head, pages, nl = split_file(src)
    del pages[20][4]  # a missing line (actfast reads 10 lines at a time from there on)
    pages[30][5] = b"Temperature:n/a"  # (actfast: 0 degC)
    pages[40][8] = b"Measurement Frequency:"  # (actfast: 1 Hz)
    pages[50][3] = b"Page Time:2025-02-30 12:00:00:000"  # no such date
    pages[60][0] = b"Recorded Dat"  # the page is not found: its lines are stray
    pages[70].insert(5, b"Extra line:1")
    p = write_file(tmp_path / "damaged.bin", head, pages, nl)
    with pytest.warns(AccelcalWarning, match="6 corrupt pages skipped"):
        stream = scan_geneactiv(p, chunk_size=size)
    rec = concat(stream)
    assert stream.metadata["corrupt_blocks"] == 6
    assert "reader_warnings" not in stream.metadata  # 91 pages found, as announced
    clean, _ = whole(src)
    keep = np.ones(len(clean), bool)
    for page in (20, 30, 40, 50, 60, 70):
        keep &= clean_minus_page(clean, page)
    assert len(rec) == keep.sum() == 91 * 300 - 6 * 300
    np.testing.assert_array_equal(rec.acc, clean.acc[keep])
    np.testing.assert_array_equal(rec.time, clean.time[keep])


@needs_real
def test_truncated_inside_a_data_line_keeps_the_whole_samples(tmp_path):
    src = real(WRISTPY)
    data = src.read_bytes()
    _, pages, _ = split_file(src)
    start = data.index(pages[40][9])  # page 40's data line (each line is unique)
    p = tmp_path / "cut_data.bin"
    p.write_bytes(data[: start + 1000])  # 83 whole samples and 4 digits
    with pytest.warns(AccelcalWarning, match="page 40 is truncated: 83 of 300 samples kept"):
        stream = scan_geneactiv(p, chunk_size=1000)
    rec = concat(stream)
    assert stream.metadata["corrupt_blocks"] == 0
    assert stream.metadata["reader_warnings"] == [
        "page 40 is truncated: 83 of 300 samples kept",
        "the header announces 91 pages, the file holds 41",
    ]
    assert len(rec) == stream.n_samples == 40 * 300 + 1000 // 12
    clean, _ = whole(src)
    np.testing.assert_array_equal(rec.acc, clean.acc[: len(rec)])
    np.testing.assert_array_equal(rec.time, clean.time[: len(rec)])
    assert_same_as_actfast(rec, p)


@needs_real
def test_truncated_inside_a_page_header_skips_the_page(tmp_path):
    src = real(WRISTPY)
    data = src.read_bytes()
    cut = data.index(b"Sequence Number:40\n") + 30  # inside page 40's Page Time line
    p = tmp_path / "cut_header.bin"
    p.write_bytes(data[:cut])
    with pytest.warns(AccelcalWarning) as caught:
        stream = scan_geneactiv(p, chunk_size=1000)
    text = " ".join(str(w.message) for w in caught)
    assert "1 corrupt page skipped" in text and "announces 91 pages, the file holds 41" in text
    rec = concat(stream)
    assert stream.metadata["corrupt_blocks"] == 1 and len(rec) == 40 * 300
    assert_same_as_actfast(rec, p)


@needs_real
def test_long_runs_without_pages_are_one_corrupt_page(tmp_path):
    src = real("actfast/geneactiv.bin")
    data = src.read_bytes()
    at = data.index(b"Recorded Data\nDevice Unique Serial Code:101806\nSequence Number:5\n")
    junk = b"\xff" * 400_000  # one "line" far longer than the reader's buffer at chunk 50
    p = tmp_path / "junk.bin"
    p.write_bytes(data[:at] + junk + b"\n" + data[at:] + b"\x00" * 5000)
    clean, _ = whole(src)
    for size in (50, 100_000):
        with pytest.warns(AccelcalWarning, match="2 corrupt pages skipped"):
            rec = concat(scan_geneactiv(p, chunk_size=size))
        for name in ("acc", "time", "temperature"):
            np.testing.assert_array_equal(getattr(rec, name), getattr(clean, name))


# --------------------------------------------------------------------------------------
# long synthetic files


@needs_real
def test_synthetic_multi_batch_file_matches_actfast(tmp_path):
    p = synth_bin(real(WRISTPY), tmp_path / "synth.bin", 2300)  # > 1 batch of 2000 pages
    rec, stream = whole(p)
    assert stream.n_samples == len(rec) == 2300 * 300
    assert_same_as_actfast(rec, p)
    assert np.all(np.diff(rec.time) > 0)


@needs_real
def test_memory_is_bounded_by_the_chunk(tmp_path):
    n_pages = 8000
    p = synth_bin(real(WRISTPY), tmp_path / "long.bin", n_pages)  # 30 MB, 2.4 M samples
    assert p.stat().st_size > 29e6
    size = 50_000
    chunk_bytes = size * 3 * 8  # the chunk's acceleration array
    decoded_bytes = n_pages * 300 * (3 + 1 + 1) * 8  # acc, time, temperature of the file
    stream, n, last, survey_peak, peak = traced_pass(lambda: scan_geneactiv(p, chunk_size=size))
    assert n == stream.n_samples == n_pages * 300
    assert last is not None and last.time[-1] - last.time[0] == pytest.approx(size / 60, rel=1e-3)
    assert peak < 10 * chunk_bytes, peak
    assert peak < decoded_bytes / 10  # (two chunks live: the test keeps the last one)
    assert survey_peak < 12e6, survey_peak  # bounded by the survey's batch of pages
