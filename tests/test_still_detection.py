"""The detector's block table, thresholded again: the same periods as a new pass, bit for bit."""

from __future__ import annotations

from dataclasses import fields, replace

import numpy as np
import pytest

import accelcal
from accelcal import InputError, simulate
from accelcal.still import StillPeriods, detect, find_still
from sessions import hand_held


def _same(a: StillPeriods, b: StillPeriods) -> None:
    """Every column, the threshold and the detector's facts equal to the bit."""
    for f in fields(StillPeriods):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray):
            assert x.dtype == y.dtype and np.array_equal(x, y, equal_nan=True), f.name
        elif f.name == "threshold":
            assert x == y or (np.isnan(x) and np.isnan(y))
        elif f.name == "info":
            assert x.keys() == y.keys()
            for k in x:
                assert x[k] == y[k] or (np.isnan(x[k]) and np.isnan(y[k])), k
        else:
            assert x == y, f.name


def _recordings() -> dict[str, accelcal.Recording]:
    lab = simulate.lab_session(n_poses=16, rng=2).recording
    sat = simulate.lab_session(replace(simulate.random_sensor("g", rng=6), range_g=0.9),
                               n_poses=16, rng=6).recording
    with_nan = lab.acc.copy()
    with_nan[5000:5003] = np.nan
    flat = lab.acc.copy()
    flat[200:3000] = flat[200]
    return {
        "lab": lab,
        "counts": simulate.lab_session(simulate.random_sensor("counts", rng=1), n_poses=12,
                                       rng=3).recording,
        "hand-held g": hand_held("g"),
        "hand-held counts": hand_held("counts"),
        "free-living": simulate.free_living(hours=1, fs=50, rng=8).recording,
        "saturated": sat,
        "nan": replace(lab, acc=with_nan),
        "flat": replace(lab, acc=flat),
    }


RECORDINGS = _recordings()


@pytest.mark.parametrize("name", sorted(RECORDINGS))
@pytest.mark.parametrize("factor", [None, 1.0, 0.5, 2.0, 4.0, 8.0])
@pytest.mark.parametrize("min_duration", [2.0, 0.5, 6.0])
def test_a_table_thresholded_again_equals_a_new_pass(name, factor, min_duration):
    rec = RECORDINGS[name]
    found = detect(rec)
    first = found.periods()
    _same(first, find_still(rec))
    threshold = None if factor is None else factor * first.threshold
    if not found.covers(threshold=threshold):  # above the table's cap: a new pass is needed
        assert threshold > found.cap
        with pytest.raises(InputError, match="need a new pass over the recording"):
            found.periods(threshold=threshold)
        return
    again = found.periods(threshold=threshold, min_duration=min_duration)
    _same(again, find_still(rec, threshold=threshold, min_duration=min_duration))


@pytest.mark.parametrize("window", [1.0, 1.01, 2.0, 0.5])
def test_another_window_is_answered_when_its_blocks_are_the_same(window):
    rec = RECORDINGS["lab"]
    found = detect(rec, window=1.0)
    same_blocks = round(window * rec.fs / 4) == found.block_size
    assert found.covers(window=window) == same_blocks
    if same_blocks:
        _same(found.periods(window=window), find_still(rec, window=window))
    else:
        with pytest.raises(InputError, match="blocks of 25 samples"):
            found.periods(window=window)


def test_ggir_windows_from_the_table_equal_a_new_pass():
    rec = RECORDINGS["free-living"]
    found = detect(rec, window=10.0, threshold=0.013, merge=False)
    _same(found.periods(window=10.0, threshold=0.013, min_duration=0.0, merge=False),
          find_still(rec, window=10.0, threshold=0.013, min_duration=0.0, merge=False))
    _same(found.periods(window=10.0, threshold=0.010, min_duration=0.0, merge=False),
          find_still(rec, window=10.0, threshold=0.010, min_duration=0.0, merge=False))


def test_the_table_is_left_as_read():
    """Thresholding never writes into the table (non-finite blocks are zeroed in a copy)."""
    found = detect(RECORDINGS["nan"])
    before = {k: v.copy() for k, v in found.blocks.items()}
    found.periods()
    found.periods(threshold=0.01)
    for k, v in found.blocks.items():
        assert np.array_equal(v, before[k], equal_nan=True), k


@pytest.mark.parametrize(("kw", "message"), [
    ({"window": float("nan")}, "`window` must be a positive number of seconds, got nan"),
    ({"threshold": -1.0}, "`threshold` must be a positive number (raw units), got -1.0"),
    ({"min_duration": -1.0}, "`min_duration` must be >= 0 s, got -1.0"),
])
def test_bad_settings_are_refused_as_find_still_refuses_them(kw, message):
    found = detect(RECORDINGS["lab"])
    with pytest.raises(InputError) as err:
        found.periods(**kw)
    assert str(err.value) == message


def test_a_window_of_too_few_samples_names_the_keyword():
    rec = simulate.lab_session(n_poses=12, fs=2.0, pose_seconds=(30, 40), rng=2).recording
    with pytest.raises(InputError) as err:
        detect(rec)
    assert str(err.value) == ("a window of 1 s holds 2.0 samples at 2 Hz; give a window of "
                              "at least 4 s (window=...)")
