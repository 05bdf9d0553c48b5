"""The magnetometer's plan (accelcal.mag.plan_mag and `accelcal plan`): the sections of the
sphere not seen yet, gathered into orientations to add in words; following the plan covers
the sphere; the target met stops it."""

from __future__ import annotations

import json

import numpy as np
import pytest

from accelcal import InputError
from accelcal.cli import run
from accelcal.mag import (
    MAG_TARGET_SECTIONS,
    MagCalibration,
    mag_session,
    plan_mag,
)
from accelcal.mag.checks import MIN_PER_SECTION, section_of
from accelcal.mag.plan import REACH_DEG, describe_field

# soft iron in the raw axes (a symmetric matrix): the plan's directions are the raw ones
TRUTH = MagCalibration(np.array([[1.05, 0.03, 0.0], [0.03, 0.97, -0.02], [0.0, -0.02, 1.0]]),
                       np.array([-12.0, 5.0, 20.0]), units="uT", raw_units="uT", field=48.0)


def _around(u: np.ndarray, n: int, gen: np.random.Generator) -> np.ndarray:
    """`n` unit directions within `REACH_DEG` - 5 degrees of `u` (the sensor turned about
    the suggested orientation)."""
    out = []
    while len(out) < n:
        v = gen.normal(size=3)
        v /= np.linalg.norm(v)
        if v @ u > np.cos(np.radians(REACH_DEG - 5.0)):
            out.append(v)
    return np.array(out)


def test_following_the_plan_covers_the_sphere():
    gen = np.random.default_rng(3)
    raw = mag_session(rng=1, cap_deg=60.0, truth=TRUTH).raw
    first = plan_mag(raw, field="48uT", raw_units="uT")
    assert not first.met and not first.fitted and first.coverage.missing
    covered = [first.coverage.sections]
    p = first
    for _ in range(5):
        if p.met:
            break
        for s in p.next:
            assert p.coverage.counts[section_of(s.direction[None])[0]] < MIN_PER_SECTION
            u = _around(s.direction, 300, gen)
            raw = np.vstack([raw, TRUTH.invert(48.0 * u) + gen.normal(0, 0.3, u.shape)])
        p = plan_mag(raw, field="48uT", raw_units="uT")
        assert p.coverage.sections > covered[-1]
        covered.append(p.coverage.sections)
    assert p.met and p.fitted and not p.next, covered
    assert p.coverage.sections >= MAG_TARGET_SECTIONS and not p.coverage.missing


def test_suggestions_claim_distinct_sections_most_first():
    raw = mag_session(rng=2, cap_deg=50.0, truth=TRUTH).raw
    p = plan_mag(raw, field="48uT", raw_units="uT", poses=5)
    gains = [s.sections for s in p.next]
    assert gains == sorted(gains, reverse=True) and len(gains) == 5
    open_ = int(np.sum(p.coverage.counts < MIN_PER_SECTION))
    assert sum(gains) <= open_
    d = np.array([s.direction for s in p.next])
    assert np.all(d @ d.T - np.eye(5) < np.cos(np.radians(REACH_DEG)))  # apart


def test_a_whole_sphere_meets_the_target():
    res = plan_mag(mag_session(rng=1, truth=TRUTH).raw, field="48uT", raw_units="uT")
    assert res.met and res.fitted and res.next == ()
    assert "met: you can stop" in str(res)
    with pytest.raises(InputError, match="target_sections"):
        plan_mag(np.zeros((3, 3)), target_sections=0)
    with pytest.raises(InputError, match=r"\(raw=\.\.\.\) or their fit"):
        plan_mag()


@pytest.mark.parametrize("u, words", [
    ([0, 0, 1.0], "+z axis along the field"),
    ([0.0, -1.0, 0.0], "-y axis along the field"),
    ([0.5, 0.0, -0.866], "-z axis along the field, tilted 30 degrees towards +x"),
    ([0.6, 0.6, 0.53], "+x axis along the field, tilted 53 degrees towards +y and +z"),
])
def test_directions_in_words(u, words):
    assert describe_field(u) == words


def test_plan_command_on_a_cap_and_a_session(tmp_path, capsys):
    cap = tmp_path / "cap.csv"
    assert run(["simulate", "mag", "-o", str(cap), "--seed", "1", "--cap-deg", "60"]) == 0
    capsys.readouterr()
    assert run(["plan", str(cap), "--field", "48uT"]) == 0
    out = capsys.readouterr().out
    assert "of 100 equal-area sections" in out and "not met" in out
    assert "orientations to add" in out and "axis along the field" in out
    assert "still periods so far" not in out  # a magnetometer alone: no accelerometer plan
    assert run(["plan", str(cap), "--field", "48uT", "--json", "--poses", "2"]) == 0
    doc = json.loads(capsys.readouterr().out)["magnetometer"]
    assert doc["met"] is False and len(doc["next"]) == 2 and doc["missing"]
    session = tmp_path / "s.csv"
    assert run(["simulate", "imu", "--mag", "-o", str(session), "--seed", "3"]) == 0
    capsys.readouterr()
    assert run(["plan", str(session), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert "next" in doc and doc["magnetometer"]["met"] is True
    assert run(["plan", str(session), "--no-mag", "--json"]) == 0
    assert "magnetometer" not in json.loads(capsys.readouterr().out)
    assert run(["plan", str(cap), "--mag-target", "101"]) == 2
    assert "--mag-target must be from 1 to 100" in capsys.readouterr().err
