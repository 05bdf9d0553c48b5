"""An NPY file's block sums straight from its mapping (`accelcal.io._npy.npy_sums`) against
the chunks' pass: the same block table, to the bit, and the same refusals, word for word.

`still.detect` of a stream whose reader sums the blocks itself and of the same stream
without that (its chunks only) must agree on everything a `Detection` holds, for every
sample type the kernel reads in place, any window, batches cut anywhere, on one thread or
several; a NaN, an infinite value or one beyond any sensor's range must give the chunks'
error. Types the kernel does not read (float16, another byte order) keep the chunks.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from accelcal import simulate, still
from accelcal._errors import InputError
from accelcal.io import _npy, scan

FS = 50.0


def lab(seed: int = 3, n_poses: int = 8) -> np.ndarray:
    return simulate.lab_session(n_poses=n_poses, fs=FS, rng=seed).recording.acc


def save(path: Path, acc: np.ndarray, dtype) -> Path:
    dtype = np.dtype(dtype)
    data = np.round(acc * 2048) if dtype.kind == "i" else acc  # counts of 1/2048 g
    np.save(path, np.asarray(data).astype(dtype))
    return path


def chunks_only(stream):
    """The same stream without its block sums: the detector reads its chunks."""
    return replace(stream, open_chunks=lambda: stream.open_chunks())


def fields(found) -> tuple:
    return (found.fs, found.units, found.samples, found.n_blocks, found.cap,
            found.first_non_finite, found.first_time, found.block_size, found.metadata,
            found.rails.level.tolist(), found.rails.count.tolist(), found.rails.m2.tolist())


def assert_same_detection(p: Path, windows=(0.25, 1.0, 4.0), **kw) -> int:
    stream = scan(p, fs=FS, **kw)
    assert hasattr(stream.open_chunks, "blocks")
    for window in windows:
        got = still.detect(stream, window=window)
        want = still.detect(chunks_only(stream), window=window)
        assert fields(got) == fields(want)
        assert got.blocks.keys() == want.blocks.keys()
        for name, a in got.blocks.items():
            b = want.blocks[name]
            assert a.dtype == b.dtype and np.array_equal(a, b, equal_nan=True), name
        a, b = got.periods(window=window), want.periods(window=window)
        assert np.array_equal(a.start, b.start) and np.array_equal(a.stop, b.stop)
    return got.n_blocks


@pytest.fixture(params=["one thread", "small batches on threads"])
def batches(request, monkeypatch):
    if request.param == "one thread":
        monkeypatch.setenv("ACCELCAL_THREADS", "1")
    else:  # batches of a few blocks, each cut across three threads
        monkeypatch.setattr(_npy, "_SUM_ROWS", 97)
        monkeypatch.setattr("accelcal._blocks._PARALLEL_ROWS", 1)
        monkeypatch.setenv("ACCELCAL_THREADS", "3")
    return request.param


@pytest.mark.parametrize("dtype", ["float64", "float32", "int16", "int32"])
def test_the_sums_are_the_chunks_table_for_every_type(tmp_path, dtype, batches):
    p = save(tmp_path / "lab.npy", lab(), dtype)
    assert assert_same_detection(p) > 0


def test_the_sums_with_units_given_and_a_row_count_not_of_whole_blocks(tmp_path, batches):
    acc = lab(5)[:-7]
    p = save(tmp_path / "lab.npy", acc, "float32")
    assert assert_same_detection(p, units="g") > 0
    assert assert_same_detection(p, chunk_size=1000) > 0


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                 HealthCheck.function_scoped_fixture])
@given(n=st.integers(1, 700), offset=st.floats(-3.0, 3.0), noise=st.floats(0.0, 0.5),
       seed=st.integers(0, 2**16), dtype=st.sampled_from(["float64", "float32", "int16"]))
def test_any_short_array(tmp_path_factory, n, offset, noise, seed, dtype):
    rng = np.random.default_rng(seed)
    acc = offset + noise * rng.standard_normal((n, 3))
    acc[rng.random(n) < 0.5] = offset  # runs of equal (flat) samples
    p = save(tmp_path_factory.mktemp("npy") / "a.npy", acc, dtype)
    assert assert_same_detection(p, windows=(0.25, 1.0)) >= 1


def refusal(stream, window: float = 1.0) -> str:
    with pytest.raises(InputError) as info:
        still.detect(stream, window=window)
    return str(info.value)


@pytest.mark.parametrize("value", [np.nan, np.inf, -np.inf, 5e9, -5e9])
@pytest.mark.parametrize("where", [0, 15_234, -1])
def test_a_bad_value_is_refused_as_the_chunks_refuse_it(tmp_path, value, where, batches):
    acc = np.tile(lab(7), (7, 1))  # beyond the 10 000 rows checked when it is opened
    assert len(acc) > 20_000
    acc[where, 1] = value
    if where > 0:
        acc[where + 5, 0] = np.inf  # a second in its chunk (of 1000 rows), and in the next
        acc[where + 2000, 2] = np.nan
    p = save(tmp_path / "bad.npy", acc, "float64")
    stream = scan(p, fs=FS, chunk_size=1000) if where != 0 else None
    if stream is None:  # the first rows are checked when the file is opened
        with pytest.raises(InputError, match="row 1"):
            scan(p, fs=FS)
        return
    got = refusal(stream)
    assert got == refusal(chunks_only(stream))
    # in a chunk, rows not finite are refused before values out of range
    named = where + 5 if np.isfinite(value) and where > 0 else where % len(acc)
    assert f"the first at row {named + 1};" in got or f"at row {named + 1}:" in got


@pytest.mark.parametrize("offset", range(-3, 4))
def test_a_bad_value_in_a_block_that_straddles_two_chunks(tmp_path, offset):
    """The first bad block begins in one chunk and the bad sample lies in the next: the
    error is the next chunk's, as the chunks give it."""
    acc = np.tile(lab(7), (7, 1))
    chunk = 1000  # the detector's blocks (13 samples at 50 Hz, window 1 s) straddle it
    bad = 15 * chunk + offset
    acc[bad, 0] = np.nan
    p = save(tmp_path / "straddle.npy", acc, "float64")
    stream = scan(p, fs=FS, chunk_size=chunk)
    got = refusal(stream)
    assert got == refusal(chunks_only(stream))
    assert f"the first at row {bad + 1};" in got


@pytest.mark.parametrize("dtype", [">f4", "float16", "uint8"])
def test_types_the_kernel_does_not_read_keep_the_chunks(tmp_path, dtype):
    acc = lab(2)
    data = np.round(acc * 50 + 128) if dtype == "uint8" else acc
    p = tmp_path / "other.npy"
    np.save(p, data.astype(dtype))
    stream = scan(p, fs=FS)
    assert not hasattr(stream.open_chunks, "blocks")
    assert still.detect(stream, window=1.0).n_blocks > 0


def test_an_array_with_a_time_column_keeps_the_chunks(tmp_path):
    acc = lab(2)
    t = 1.7e9 + np.arange(len(acc)) / FS
    p = tmp_path / "timed.npy"
    np.save(p, np.column_stack([t, acc]))
    assert not hasattr(scan(p).open_chunks, "blocks")
