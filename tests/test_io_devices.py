"""Device-file readers (accelcal.io.devices) against the real recordings in ../shared/realdata.

Reference decodes and their tolerances:
- scikit-digital-health .npz: acceleration atol 5e-5 g (actfast returns float32); time atol
  0.02 s (skdh interpolates block anchors, actfast spaces samples nominally inside a block;
  they differ by up to ~1.5 samples); temperature: skdh uses (raw - 171) / 3.142 degC, so our
  Open Movement values are converted back to raw first; skdh holds the block value where we
  interpolate, hence atol 1 degC (one page/block step) and mean difference < 0.3 degC.
- GGIR AX6 CSV export: acceleration atol 1e-6 g, time 0.02 s. The GGIR AX3 CSV is resampled
  after its first 22 rows, so only those are compared exactly.
- ActiLife / gt3x2csv CSVs round to 3 decimals: atol 5e-4 g (+1e-9).
- pygt3x's own assertions (means, temperature CSVs): 1e-6 or tighter.
"""

from __future__ import annotations

import gzip
import itertools
import zipfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from accelcal._errors import AccelcalWarning, InputError
from accelcal.io.devices import TimeOrder, detect_format, read_device, scan_device
from accelcal.recording import concat
from helpers import needs_real, real

CSV_ATOL = 5e-4 + 1e-9


def load_csv(path: Path, skip: int) -> np.ndarray:
    opener = gzip.open if path.suffix == ".gz" else open
    with opener(path, "rt", encoding="utf-8-sig") as f:
        return np.loadtxt(f, delimiter=",", skiprows=skip, ndmin=2)


# (file, samples, fs, first sample or None, has temperature, device)
CASES = [
    (
        "GGIR/actigraph_testfile.gt3x",
        17640,
        30,
        (0.00390625, 0.0234375, -0.95703125),
        False,
        "ActiGraph",
    ),
    ("GGIRread/ax3_testfile.cwa", 17400, 100, (0.328125, 0.984375, 0.203125), True, "AX3"),
    ("GGIRread/ax6_testfile.cwa", 11320, 100, (0.007324, 0.071289, 0.008789), True, "AX6"),
    ("GGIRread/GENEActiv_testfile.bin", 5031, 85.7, None, True, "GENEActiv"),
    ("actfast/geneactiv.bin", 6000, 60, None, True, "GENEActiv"),
    ("openmovement/example-610-steps.cwa", 71400, 100, None, True, "AX3"),
    ("pygt3x/ISM_Disabled.gt3x", 9000, 30, None, False, "ActiGraph"),
    ("pygt3x/ISM_Enabled.gt3x", 9000, 30, None, False, "ActiGraph"),
    (
        "pygt3x/WRIST_rawLSB_032Hz_test.agdc",
        1920,
        32,
        (1.234432211285849013, 0.158658064504479085, 0.167436018814795001),
        False,
        "ActiGraph",
    ),
    ("pygt3x/neo.gt3x", 18004, 30, (-0.015, 0.029, -1.006), False, "GT3XPlus"),
    ("pygt3x/temperature/CPW1C48210013_baseline.agdc", 409600, 32, None, True, "Insight"),
    (
        "read.gt3x/TAS1H30182785_2019-09-17.gt3x",
        215200,
        100,
        (0.0, 0.008, 0.996),
        False,
        "ActiGraph",
    ),
    ("scikit-digital-health/ax3_sample.cwa", 58800, 200, None, True, "AX3"),
    ("scikit-digital-health/ax6_sample.cwa", 10360, 100, None, True, "AX6"),
    ("scikit-digital-health/gnactv_sample.bin", 900, 50, None, True, "GENEActiv"),
    ("wristpy/example_actigraph.gt3x", 4860, 60, (-0.52, -0.52, -0.637), False, "ActiGraph"),
    ("wristpy/example_actigraph_idle_sleep_mode.gt3x", 3870, 30, None, False, "ActiGraph"),
    ("wristpy/example_geneactiv.bin", 27300, 60, None, True, "GENEActiv"),
]


@needs_real
@pytest.mark.parametrize(("rel", "n", "fs", "first", "has_temp", "device"), CASES)
def test_real_file_loads(rel, n, fs, first, has_temp, device):
    rec = read_device(real(rel))
    assert len(rec) == n
    assert rec.fs == pytest.approx(fs)
    assert rec.units == "g"
    assert rec.acc.dtype == np.float64 and rec.acc.shape == (n, 3)
    assert np.isfinite(rec.acc).all()
    assert rec.time is not None and rec.time.shape == (n,) and rec.time.dtype == np.float64
    assert np.all(np.diff(rec.time) > 0)
    assert 1.0e9 < rec.time[0] < 2.0e9  # seconds since the epoch
    if first is not None:
        np.testing.assert_allclose(rec.acc[0], first, atol=CSV_ATOL)
    assert (rec.temperature is not None) == has_temp
    if has_temp:
        assert rec.temperature.shape == (n,)
        assert np.all((rec.temperature > -20) & (rec.temperature < 60))
    m = rec.metadata
    assert device in m["device"]
    assert m["serial"]
    assert m["sample_rate"] == rec.fs
    assert m["corrupt_blocks"] == 0
    assert isinstance(m["imputed_ranges"], list)


@needs_real
def test_corrupt_blocks_are_skipped_and_reported():
    clean = read_device(real("GGIRread/ax3_testfile.cwa"))
    with pytest.warns(AccelcalWarning, match="6 corrupt blocks skipped"):
        rec = read_device(real("GGIRread/ax3_testfile_corrupt_blocks_0_13_14_142_143_144.cwa"))
    assert rec.metadata["corrupt_blocks"] == 6
    bad = [0, 13, 14, 142, 143, 144]
    keep = np.ones(len(clean), bool)
    for b in bad:
        keep[b * 120 : (b + 1) * 120] = False
    assert len(rec) == keep.sum() == 16680
    np.testing.assert_array_equal(rec.acc, clean.acc[keep])
    np.testing.assert_allclose(rec.time, clean.time[keep], atol=1e-6)
    # GGIRread asserts data[1, x] = 0.7656 (block 0 is the first corrupt one).
    assert rec.acc[0, 0] == pytest.approx(0.7656, abs=1e-4)


@needs_real
def test_ggiread_assertions_ax3_and_geneactiv():
    ax3 = read_device(real("GGIRread/ax3_testfile.cwa"))
    assert ax3.temperature[0] == pytest.approx(25.5859, abs=1e-4)  # GGIRread temp[3]
    assert ax3.metadata["range_g"] == 8
    gn = read_device(real("GGIRread/GENEActiv_testfile.bin"))
    assert gn.temperature[0] == pytest.approx(21.5)
    assert gn.acc[299, 2] == pytest.approx(-0.808364, abs=1e-5)
    # GGIRread gives 1369905174.5 in Europe/London (BST); we keep the device clock as UTC.
    assert gn.time[0] == pytest.approx(1369905174.5 + 3600)
    assert gn.metadata["timezone"] == "GMT +01:00"
    np.testing.assert_allclose(np.diff(gn.time[:300]), 1 / 85.7, atol=1e-3)


@needs_real
@pytest.mark.parametrize("stem", ["ax3", "ax6", "gnactv"])
def test_against_skdh_reference(stem):
    data = "gnactv_sample.bin" if stem == "gnactv" else f"{stem}_sample.cwa"
    rec = read_device(real(f"scikit-digital-health/{data}"))
    ref = np.load(real(f"scikit-digital-health/{stem}_data.npz"))
    assert len(rec) == len(ref["time"])
    np.testing.assert_allclose(rec.acc, ref["accel"], rtol=0, atol=5e-5)
    np.testing.assert_allclose(rec.time, ref["time"], rtol=0, atol=0.02)
    if stem == "gnactv":
        temp = rec.temperature
    else:  # back to raw counts, then skdh's conversion
        temp = ((rec.temperature + 50) * 256 / 75 - 171) / 3.142
    diff = np.abs(temp - ref["temperature"])
    assert diff.max() < 1.0
    assert diff.mean() < 0.3


@needs_real
def test_against_ggir_axivity_csv():
    ax6 = read_device(real("GGIRread/ax6_testfile.cwa"))
    path = real("GGIR/ax6_testfile_formatted_timestamps.csv")
    rows = [line.split(",") for line in path.read_text().splitlines() if line]
    t = np.array([np.datetime64(r[0].replace(" ", "T"), "us") for r in rows])
    t = (t - np.datetime64("1970-01-01T00:00:00", "us")) / np.timedelta64(1, "s")
    vals = np.array([[float(x) for x in r[1:4]] for r in rows])
    np.testing.assert_allclose(ax6.acc[: len(vals)], vals, rtol=0, atol=1e-6)
    np.testing.assert_allclose(ax6.time[: len(vals)], t, rtol=0, atol=0.02)

    ax3 = read_device(real("GGIRread/ax3_testfile.cwa"))
    csv = np.loadtxt(real("GGIR/ax3_testfile_unix_timestamps.csv"), delimiter=",")
    np.testing.assert_array_equal(ax3.acc[:22], csv[:22, 1:])
    np.testing.assert_allclose(ax3.time[:22], csv[:22, 0], atol=0.01)


@needs_real
def test_ggir_gt3x_sum():
    rec = read_device(real("GGIR/actigraph_testfile.gt3x"))
    # GGIR asserts sum(xyz) = 2732.35 over these 17640 rows via read.gt3x; our decode (actfast,
    # identical to pygt3x on these samples) sums to 2731.57: within 1.5e-5 g per value.
    assert rec.acc.sum() == pytest.approx(2732.35, abs=1.0)
    assert rec.metadata["idle_sleep_mode"] is True


@needs_real
def test_pygt3x_assertions():
    small = read_device(real("pygt3x/small.gt3x"))
    # pygt3x tests/test_calibration.py: uncalibrated means (counts, 256 LSB/g).
    np.testing.assert_allclose(
        small.acc.mean(axis=0) * 256,
        [-76.11525538046477, 87.69668894475443, 103.93508015342586],
        rtol=1e-9,
    )
    assert small.metadata["n_imputed"] > 0

    wrist = read_device(real("pygt3x/WRIST_rawLSB_032Hz_test.agdc"))
    ref = load_csv(real("pygt3x/WRIST_rawCalibrated_032Hz.csv"), 11)
    np.testing.assert_allclose(wrist.acc, ref, rtol=0, atol=1e-12)
    np.testing.assert_allclose(
        wrist.acc.mean(axis=0),
        [1.1185734272003174, 0.4293369650840759, -0.08194955438375473],
        atol=1e-6,
    )
    assert wrist.metadata["factory_calibration_applied"] is True

    neo = read_device(real("pygt3x/neo.gt3x"))
    np.testing.assert_allclose(neo.acc, load_csv(real("pygt3x/neo.csv"), 11), atol=1e-9)
    assert neo.time[0] == 1640001300.0  # 2021-12-20 11:55:00, the CSV's start


@needs_real
def test_agdc_temperature_matches_csv():
    rec = read_device(real("pygt3x/temperature/CPW1C48210013_baseline.agdc"))
    assert rec.metadata["temperature_source"] == "ADXL"
    ref = load_csv(
        real(
            "pygt3x/temperature/Csv_Calibrated/CPW1C48210013_baseline_temperature_ADXL_calibrated.csv"
        ),
        1,
    )
    idx = np.searchsorted(rec.time, ref[:, 0])
    ok = idx < len(rec)
    assert ok.sum() >= 3200
    np.testing.assert_array_equal(rec.time[idx[ok]], ref[ok, 0])
    np.testing.assert_allclose(rec.temperature[idx[ok]], ref[ok, 1], atol=1e-6)


@needs_real
def test_read_gt3x_against_actilife_csv():
    rec = read_device(real("read.gt3x/TAS1H30182785_2019-09-17.gt3x"))
    ref = load_csv(real("read.gt3x/TAS1H30182785_2019-09-17.csv.gz"), 11)
    row = np.rint((rec.time - 1568745600.0) * 100).astype(int)  # CSV starts 18:40:00
    assert row.max() < len(ref)
    # ActiLife fills idle sleep by repeating the last sample, as pygt3x does.
    np.testing.assert_allclose(rec.acc, ref[row], rtol=0, atol=CSV_ATOL)


@needs_real
def test_wristpy_gt3x_against_csv():
    rec = read_device(real("wristpy/example_actigraph.gt3x"))
    ref = load_csv(real("wristpy/example_hbn_actigraph_idle_sleep_mode_false.csv"), 13)
    np.testing.assert_allclose(rec.acc, ref[: len(rec)], rtol=0, atol=CSV_ATOL)


@needs_real
def test_idle_sleep_samples_are_marked():
    on = read_device(real("pygt3x/ISM_Enabled.gt3x"))
    off = read_device(real("pygt3x/ISM_Disabled.gt3x"))
    np.testing.assert_array_equal(on.time, off.time)  # pygt3x test_ism: same index
    ranges = on.metadata["imputed_ranges"]
    assert on.metadata["idle_sleep_mode"] is True and ranges
    assert off.metadata["imputed_ranges"] == []
    imputed = np.zeros(len(on), bool)
    for a, b in ranges:
        assert 0 <= a < b <= len(on)
        imputed[a:b] = True
        assert np.ptp(on.acc[a:b], axis=0).max() == 0  # flat copies
    # pygt3x test_ism: samples within 1616169537..1616169574 are constant (imputed).
    inside = (on.time >= 1616169537) & (on.time < 1616169575)
    assert imputed[inside].all()
    assert on.metadata["n_imputed"] == imputed.sum()

    # actfast leaves idle-sleep gaps out: a jump in time, nothing imputed.
    gap = read_device(real("wristpy/example_actigraph_idle_sleep_mode.gt3x"))
    assert gap.metadata["imputed_ranges"] == []
    assert np.diff(gap.time).max() > 10


@needs_real
@pytest.mark.parametrize(
    ("rel", "what"),
    [("GGIRread/genea_testfile.bin", "GENEA"), ("GGIRread/mtx_100Hz_acc_HR_temp.BIN", "Parmay")],
)
def test_unsupported_formats_are_refused(rel, what):
    with pytest.raises(InputError, match="not supported") as err:
        read_device(real(rel))
    msg = str(err.value)
    assert what in msg and "GENEActiv .bin" in msg and ".cwa" in msg and "\n" not in msg


def test_zero_sample_files_are_refused(tmp_path):
    gt3x = tmp_path / "empty.gt3x"
    with zipfile.ZipFile(gt3x, "w") as z:
        z.writestr("info.txt", "Serial Number: MOS0\nSample Rate: 30\nAcceleration Scale: 256.0\n")
        z.writestr("log.bin", b"")
    with pytest.raises(InputError, match="no accelerometer samples"):
        read_device(gt3x)


@needs_real
def test_header_only_cwa_is_refused(tmp_path):
    head = real("GGIRread/ax3_testfile.cwa").read_bytes()[:1024]
    p = tmp_path / "header_only.cwa"
    p.write_bytes(head)
    assert detect_format(p) == "cwa"
    with pytest.raises(InputError, match="no accelerometer samples"):
        read_device(p)


def test_bad_inputs(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        read_device(tmp_path / "missing.cwa")
    text = tmp_path / "notes.bin"
    text.write_text("hello\n")
    with pytest.raises(InputError, match="not a recognised device file"):
        read_device(text)
    z = tmp_path / "other.gt3x"
    with zipfile.ZipFile(z, "w") as f:
        f.writestr("readme.txt", "x")
    with pytest.raises(InputError, match=r"info\.txt"):
        read_device(z)


@needs_real
def test_units_and_ignored_kwargs():
    p = real("GGIRread/ax3_testfile.cwa")
    g = read_device(p, fs=12.5, columns=["a"], chunk_size=10)
    assert g.fs == 100
    ms2 = read_device(p, units="m/s^2")
    assert ms2.units == "m/s^2"
    np.testing.assert_allclose(ms2.acc, g.acc * 9.80665)
    with pytest.raises(InputError, match="units"):
        read_device(p, units="counts")


@needs_real
def test_scan_device_chunks():
    p = real("pygt3x/ISM_Enabled.gt3x")
    whole = read_device(p)
    stream = scan_device(p, chunk_size=1000)
    assert stream.n_samples == len(whole) and stream.fs == whole.fs and stream.units == "g"
    for _ in range(2):  # every pass starts again
        parts = list(stream)
        assert [len(c) for c in parts][:2] == [1000, 1000]
        joined = concat(parts)
        np.testing.assert_array_equal(joined.acc, whole.acc)
        np.testing.assert_array_equal(joined.time, whole.time)
    # per-chunk imputed ranges, relative to the chunk, add up to the whole file's
    mask = np.zeros(len(whole), bool)
    for c in parts:
        s = c.metadata["chunk_start"]
        for a, b in c.metadata["imputed_ranges"]:
            assert 0 <= a < b <= len(c)
            mask[s + a : s + b] = True
    ref = np.zeros(len(whole), bool)
    for a, b in whole.metadata["imputed_ranges"]:
        ref[a:b] = True
    np.testing.assert_array_equal(mask, ref)
    with pytest.raises(InputError, match="chunk_size"):
        scan_device(p, chunk_size=0)


# --------------------------------------------------------------------------------------
# time that repeats or runs back (TimeOrder), whatever the chunking


def naive_keep(time: np.ndarray) -> np.ndarray:
    """Keep a sample when its time is later than every one before it (a plain loop)."""
    keep, last = np.zeros(time.size, bool), -np.inf
    for i, t in enumerate(time):
        keep[i] = t > last
        last = max(last, t)
    return keep


@settings(max_examples=60, deadline=None)
@given(
    steps=st.lists(st.integers(-3, 4), min_size=1, max_size=60),
    cuts=st.lists(st.integers(1, 60), max_size=5),
)
def test_time_order_is_the_plain_rule_at_any_chunking(steps, cuts):
    time = 100.0 + np.cumsum(np.asarray(steps, float))
    time[0] = 100.0
    ref = naive_keep(time)
    bounds = [0, *sorted(c for c in cuts if c < time.size), time.size]
    order = TimeOrder(Path("x.cwa"), "data block")
    if np.any(time < time[0]):  # back before the first sample: refused, in whichever chunk
        with pytest.raises(InputError, match=r"time runs back at sample \d+ .*out of order"):
            for a, b in itertools.pairwise(bounds):
                order.keep(time[a:b])
        return
    pairs = list(itertools.pairwise(bounds))
    masks = [order.keep(time[a:b]) for a, b in pairs]
    keep = np.concatenate(
        [np.ones(b - a, bool) if m is None else m for m, (a, b) in zip(masks, pairs, strict=True)]
    )
    np.testing.assert_array_equal(keep, ref)
    assert order.dropped == int((~ref).sum())
    runs = int(np.sum(~ref & np.concatenate([[True], ref[:-1]])))
    assert order.stretches == runs
    assert np.all(np.diff(time[keep]) > 0)


def test_time_order_fast_path_takes_blocks_in_order():
    order = TimeOrder(Path("x.cwa"), "data block")
    assert order.advance(np.array([0.0, 1.0]), np.array([0.9, 1.9]), 20)  # 2 blocks of 10
    assert not order.advance(np.array([1.5]), np.array([2.5]), 3)  # overlaps: the samples
    np.testing.assert_array_equal(order.keep(np.array([1.5, 2.0, 2.5])), [False, True, True])
    with pytest.warns(AccelcalWarning, match=r"1 samples \(0.1 s\) repeat times already read "
                      r"\(1 stretch, the first at sample 20\)"):
        order.warn(10.0)
    with pytest.raises(InputError, match=r"time runs back at sample 24 to 1969-12-31 "
                       r"23:59:55.000, before the first sample \(1970-01-01 00:00:00.000\)"):
        order.keep(np.array([3.0, -5.0]))
