"""The front door `calibrate`: one pass over the samples, options validated at the door,
refusals that carry what they judged."""

from __future__ import annotations

import inspect
from dataclasses import fields

import numpy as np
import pytest

import accelcal
from accelcal import InputError, InsufficientDataError, simulate
from accelcal._hints import message_of
from accelcal._spec import CalibrateSpec
from accelcal.cli._flags import flagged
from accelcal.recording import RecordingStream
from accelcal.still import StillPeriods, find_still
from sessions import hand_held


def _counting(rec: accelcal.Recording) -> tuple[RecordingStream, list[int]]:
    """A stream of `rec` that counts the passes over its samples."""
    passes: list[int] = []

    def chunks():
        passes.append(1)
        return rec.chunks(4096)

    return RecordingStream(chunks, rec.fs, rec.units, rec.metadata, len(rec)), passes


def _same_periods(a: StillPeriods, b: StillPeriods) -> None:
    for f in fields(StillPeriods):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray):
            assert np.array_equal(x, y, equal_nan=True), f.name
    assert a.threshold == b.threshold and a.units == b.units


@pytest.mark.parametrize("units", ["g", "counts"])
def test_the_retry_at_a_higher_threshold_reads_the_samples_once(units):
    rec = hand_held(units)
    stream, passes = _counting(rec)
    with pytest.warns(accelcal.AccelcalWarning, match="held by hand") as seen:
        res = accelcal.calibrate(stream)
    assert len(passes) == 1
    raised = res.provenance["threshold_raised"]
    # the periods of the table thresholded again are those of a new pass at that threshold
    _same_periods(res.still, find_still(rec, threshold=raised))
    assert len(res.still) == 21
    notice = seen[0].message
    assert notice.kind == "threshold_raised" and notice.fix


def test_a_refusal_carries_the_periods_it_judged():
    rec = simulate.tumble(rng=3).recording  # six faces: the triangular model is refused
    stream, passes = _counting(rec)
    with pytest.raises(InsufficientDataError) as err:
        accelcal.calibrate(stream)
    assert len(passes) == 1  # the retries looked at the table, not the samples
    _same_periods(err.value.still, find_still(rec))
    assert err.value.periods == 6


def test_a_refusal_with_nothing_still_names_the_keywords():
    moving = np.array([0.0, 0.0, 1.0]) + np.random.default_rng(7).normal(0, 0.3, (3000, 3))
    with pytest.raises(InsufficientDataError) as err:
        accelcal.calibrate(moving, fs=100.0, raw_units="g")
    text = str(err.value)
    assert text.endswith("give threshold=... (raw units) or a shorter min_duration=...")
    assert flagged(message_of(err.value)).endswith("give --threshold RAW (raw units) or a shorter "
                                   "--min-duration SECONDS")
    assert len(err.value.still) == 0
    with pytest.raises(InsufficientDataError, match=r"use points=True$"):
        accelcal.calibrate(moving[:500], fs=100.0)


def test_options_are_refused_at_the_door_before_any_sample_is_read():
    stream, passes = _counting(simulate.lab_session(rng=1).recording)
    for kw, message in [({"model": "cube"}, "`model` must be one of"),
                        ({"window": -1.0}, "`window` must be a positive number of seconds"),
                        ({"method": "r"}, "`method` must be 'accelcal' or 'ggir'"),
                        ({"gravity": 9.81}, "not a local gravity in g")]:
        with pytest.raises(InputError, match=message):
            accelcal.calibrate(stream, **kw)
    assert passes == []


def test_the_doors_take_the_spec_options_and_nothing_else():
    """The calibrate options are written once (the specs' fields): calibrate's keywords are
    exactly them, and batch's calibrate options are among them."""
    from accelcal.batch import batch

    names = set(CalibrateSpec.keyword_names())
    params = inspect.signature(accelcal.calibrate).parameters
    assert set(params) - {"data", "progress"} == names
    for name, p in params.items():
        if name in names:
            default = CalibrateSpec().keywords()[name]
            assert p.default == default, name
    batch_only = {"paths", "out_dir", "scheduler", "workers", "apply", "retry_failed",
                  "verify", "progress", "ggir_coefficients", "skip_refused", "wording",
                  "timeout"}
    assert set(inspect.signature(batch).parameters) - batch_only <= names


def test_the_spec_round_trips_through_its_keywords():
    spec = CalibrateSpec.from_arguments({"model": "gain", "threshold": 0.02, "fs": 50,
                                         "columns": ("a", "b", "c"), "method": "ggir"})
    assert CalibrateSpec.from_arguments(spec.keywords()) == spec
    assert spec.keywords()["fs"] == 50.0 and spec.keywords()["columns"] == ["a", "b", "c"]


def test_a_long_recording_loads_the_solver_beside_the_detector(monkeypatch):
    """From `_SOLVER_SOON` samples on, the fit's imports start before the detector reads
    (a short recording does not start them), and the calibration is the same."""
    from accelcal import pipeline

    calls = []
    monkeypatch.setattr(pipeline, "solver_soon", lambda: calls.append(1))
    rec = simulate.lab_session(simulate.random_sensor("g", rng=2), rng=2).recording
    assert len(rec) < pipeline._SOLVER_SOON
    short = accelcal.calibrate(rec)
    assert calls == []
    monkeypatch.setattr(pipeline, "_SOLVER_SOON", len(rec))
    long = accelcal.calibrate(rec)
    assert calls == [1]
    assert np.array_equal(short.calibration.matrix, long.calibration.matrix)
    assert np.array_equal(short.calibration.offset, long.calibration.offset)
