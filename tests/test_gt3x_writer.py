"""`accelcal.simulate.write_gt3x` (accelcal.io.gt3x_writer): simulated samples as an ActiGraph
.gt3x file, read back by accelcal's chunked reader, its whole-file path, pygt3x and actfast.

The format keeps counts of 1/256 g clipped to 12 bits, so every reader must give exactly
``clip(round(g * 256), -2048, 2047) / 256``; times are ``t0 + i / fs`` to 1e-6 s (actfast
steps ``1e9 // fs`` integer nanoseconds, a few ns short at 30 Hz; float64 seconds since the
epoch resolve 0.24 us).
"""

from __future__ import annotations

import datetime as dt
import tracemalloc
import warnings
import zipfile

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from accelcal import Recording, simulate
from accelcal._errors import AccelcalWarning, InputError
from accelcal.io.devices import read_device, scan_device
from accelcal.io.gt3x_writer import DEVICE_RATES, ssp_encode, ticks
from accelcal.io.gt3x_writer import write_gt3x as _write_gt3x
from accelcal.recording import concat

T0 = 1_700_000_001


def expected(acc: np.ndarray, n: int) -> np.ndarray:
    return np.clip(np.round(np.asarray(acc[:n], dtype=np.float64) * 256.0), -2048, 2047) / 256.0


def read_chunked(path, size: int):
    stream = scan_device(path, chunk_size=size)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", AccelcalWarning)
        parts = list(stream)
    assert all(len(p) <= size for p in parts)
    return concat(parts), stream


def read_pygt3x(path):
    from pygt3x.reader import FileReader

    with FileReader(str(path)) as r:  # what to_pandas gives, without its pandas warnings
        raw = np.asarray(r.acceleration, dtype=np.float64)
        acc = r.calibrate_acceleration(raw[:, 1:4])
    order = np.argsort(raw[:, 0], kind="stable")
    return raw[order, 0], acc[order]


def read_actfast(path):
    import actfast

    ts = actfast.read(str(path))["timeseries"]["acceleration"]
    return np.asarray(ts["datetime"], dtype=np.int64) / 1e9, np.asarray(ts["acceleration"])


def check_readers(path, acc, fs: float, n: int, record: str, *, t0: int = T0,
                  size: int = 7777) -> None:
    """Every reader of `path` gives the first `n` samples of `acc` at the format's
    resolution, at times t0 + i / fs."""
    want, times = expected(acc, n), t0 + np.arange(n) / fs
    rec, stream = read_chunked(path, size)
    assert stream.n_samples == len(rec) == n
    assert stream.fs == fs and rec.units == "g"
    np.testing.assert_array_equal(rec.acc, want)
    np.testing.assert_allclose(rec.time, times, rtol=0, atol=1e-6)
    assert stream.metadata["imputed_ranges"] == []
    whole = read_device(path)  # the whole-file path (actfast, or pygt3x for ACTIVITY2)
    assert whole.metadata["reader"].startswith("actfast" if record == "activity" else "pygt3x")
    np.testing.assert_array_equal(whole.acc, want)
    np.testing.assert_allclose(whole.time, times, rtol=0, atol=1e-6)
    pytest.importorskip("pygt3x")
    t, a = read_pygt3x(path)
    np.testing.assert_array_equal(a, want)
    np.testing.assert_allclose(t, times, rtol=0, atol=1e-6)
    if record == "activity":
        pytest.importorskip("actfast")
        t, a = read_actfast(path)
        np.testing.assert_array_equal(a, want)
        np.testing.assert_allclose(t, times, rtol=0, atol=1e-6)


@pytest.mark.parametrize("record", ["activity", "activity2"])
def test_simulated_gt3x_reads_back_in_every_reader(tmp_path, record):
    sim = simulate.free_living(hours=0.5, fs=100.0, rng=3)
    sim.recording.acc[17] = [9.0, -12.0, 0.5]  # beyond +-8 g: clipped as the device would
    chunks = list(sim.recording.chunks(100_037))  # chunks that do not end on a second
    p = simulate.write_gt3x(tmp_path / "sim.gt3x", chunks, t0=T0, record=record)
    n = len(sim.recording) // 100 * 100
    check_readers(p, sim.recording.acc, 100.0, n, record)
    rec, stream = read_chunked(p, 50_000)
    np.testing.assert_array_equal(rec.acc[17], [8.0 - 1 / 256, -8.0, 0.5])
    meta = stream.metadata
    assert meta["serial"].startswith("MOS2" if record == "activity" else "TAS1")
    assert meta["range_g"] == 8.0 and meta["timezone"] == "00:00:00"


def test_info_txt_fields(tmp_path):
    acc = np.tile([0.0, 0.0, 1.0], (30 * 61 + 7, 1))
    p = simulate.write_gt3x(tmp_path / "r.gt3x", Recording(acc, 30.0, "g"), t0=T0,
                            serial="MOS2E12345678", subject="p01")
    with zipfile.ZipFile(p) as z:
        assert [i.filename for i in z.infolist()] == ["log.bin", "info.txt"]
        assert all(i.compress_type == zipfile.ZIP_STORED for i in z.infolist())
        info = dict(line.split(": ", 1) for line in z.read("info.txt").decode().splitlines())
        log = z.read("log.bin")
    assert info["Serial Number"] == "MOS2E12345678" and info["Subject Name"] == "p01"
    assert info["Sample Rate"] == "30" and info["Acceleration Scale"] == "256.0"
    assert (info["Acceleration Min"], info["Acceleration Max"]) == ("-8.0", "8.0")
    # .NET ticks: 100 ns since 0001-01-01; 61 whole seconds written
    start = dt.datetime.fromtimestamp(T0, dt.timezone.utc).replace(tzinfo=None)
    net_ticks = (start - dt.datetime(1, 1, 1)) // dt.timedelta(microseconds=1) * 10
    assert int(info["Start Date"]) == ticks(T0) == net_ticks
    assert int(info["Last Sample Time"]) == int(info["Stop Date"]) == ticks(T0 + 61)
    # PARAMETERS first, then one ACTIVITY record a second: 90 12-bit values in 135 bytes
    assert log[:2] == b"\x1e\x15" and int.from_bytes(log[2:6], "little") == T0
    first = 9 + int.from_bytes(log[6:8], "little")
    assert log[first:first + 2] == b"\x1e\x00"
    assert int.from_bytes(log[first + 6:first + 8], "little") == 135
    assert len(log) == first + 61 * (9 + 135)
    assert ssp_encode(256.0) == 0x09400000  # Parameters.md's example: ACCEL_SCALE 256 LSB/g
    assert ssp_encode(-0.75) == (0x00 << 24) | (-(3 << 21) & 0xFFFFFF)


def test_bad_arguments(tmp_path):
    acc = np.zeros((300, 3))
    with pytest.raises(InputError, match="whole seconds"):
        simulate.write_gt3x(tmp_path / "a.gt3x", Recording(acc, 30.0, "g"), t0=1.5)
    with pytest.raises(InputError, match="30, 40"):
        simulate.write_gt3x(tmp_path / "b.gt3x", Recording(acc, 25.0, "g"))
    with pytest.raises(InputError, match="in g"):
        simulate.write_gt3x(tmp_path / "c.gt3x", Recording(acc, 30.0, "m/s^2"))
    with pytest.raises(InputError, match="record="):
        simulate.write_gt3x(tmp_path / "d.gt3x", Recording(acc, 30.0, "g"), record="x")
    with pytest.raises(InputError, match="one rate"):
        simulate.write_gt3x(tmp_path / "e.gt3x", [Recording(acc, 30.0, "g"),
                                                  Recording(acc, 40.0, "g")])
    with pytest.raises(InputError, match="one second"):
        simulate.write_gt3x(tmp_path / "g.gt3x", Recording(acc[:29], 30.0, "g"))
    acc[3, 0] = np.nan
    with pytest.raises(InputError, match="finite"):
        simulate.write_gt3x(tmp_path / "f.gt3x", Recording(acc, 30.0, "g"))
    assert sorted(tmp_path.iterdir()) == []  # nothing left behind


def test_calibrates_to_the_truth(tmp_path):
    from accelcal import calibrate

    sim = simulate.free_living(hours=3.0, fs=50.0, rng=5)
    p = simulate.write_gt3x(tmp_path / "w.gt3x", sim.recording)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", AccelcalWarning)
        res = calibrate(p)
    got, truth = res.calibration.canonical(), sim.sensor.truth.canonical()
    assert res.status.value == "ok"
    assert np.all(np.abs((got.offset - truth.offset) / res.uncertainty.offset) < 5)
    assert np.abs(got.offset - truth.offset).max() < 1e-3  # g


def test_written_day_by_day_in_bounded_memory(tmp_path):
    # 24 chunks of an hour at 100 Hz (8.6 MB of float64 each, 207 MB in all): the writer
    # holds about one chunk and its records, not the recording
    hour = 360_000
    chunk_bytes = hour * 3 * 8

    def hours():
        for h in range(24):
            acc = np.zeros((hour, 3))
            acc[:, h % 3] = 1.0
            yield Recording(acc, 100.0, "g")

    tracemalloc.start()
    try:
        p = simulate.write_gt3x(tmp_path / "day.gt3x", hours())
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 4 * chunk_bytes < 24 * chunk_bytes / 5, f"peak {peak / 1e6:.0f} MB"
    assert scan_device(p).n_samples == 24 * hour


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                  HealthCheck.function_scoped_fixture])
@given(
    rate=st.sampled_from(DEVICE_RATES),
    seconds=st.integers(1, 4),
    extra=st.integers(0, 99),
    cuts=st.lists(st.integers(1, 500), max_size=4),
    record=st.sampled_from(["activity", "activity2"]),
    t0=st.integers(1_000_000_000, 2_000_000_000),
    seed=st.integers(0, 2**32 - 1),
)
def test_random_recordings_round_trip(tmp_path_factory, rate, seconds, extra, cuts, record,
                                      t0, seed):
    extra %= rate
    n_all = seconds * rate + extra
    acc = np.random.default_rng(seed).uniform(-9.0, 9.0, (n_all, 3))
    stops = sorted({min(c, n_all) for c in np.cumsum(cuts)} | {n_all})
    chunks = [Recording(acc[a:b], float(rate), "g")
              for a, b in zip([0, *stops[:-1]], stops, strict=True) if b > a]
    p = _write_gt3x(tmp_path_factory.mktemp("h") / "r.gt3x", chunks, t0=t0, record=record)
    check_readers(p, acc, float(rate), seconds * rate, record, t0=t0, size=max(1, rate // 3))
