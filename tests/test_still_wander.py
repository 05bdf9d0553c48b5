"""A level that wanders is still; a sensor that turns is not (issue 23, item 3).

A sensor at rest for hours reads a bias that follows a random walk (rate random walk) on
every axis: its level wanders by a few mg. The detector keeps such a recording as one still
stretch (nothing trimmed away block by block from its edges, nothing split), and
`accelcal noise` reads it, while a slow turn of the same length is still split.
"""

from __future__ import annotations

import numpy as np
import pytest

from accelcal import Recording, simulate
from accelcal._wander import centre_of, wandering
from accelcal.noise import check_still, simulate_rest
from accelcal.still import detect, find_still
from helpers import cli_call

FS = 100.0
HOURS = 3.0


def _rest(seed: int, white: float, walk: float, units: str) -> Recording:
    """3 h at rest, white noise `white` g/sqrt(Hz) and rate random walk `walk` g/sqrt(s);
    in counts: 1024 counts per g with an offset, rounded."""
    up = ("+x", "-x", "+y", "-y", "+z", "-z")[seed % 6]
    rec = simulate_rest(HOURS, FS, white=white, flicker=0.0, random_walk=walk, up=up, rng=seed)
    if units == "g":
        return rec
    return Recording(np.round(rec.acc * 1024.0 + [3.0, -40.0, 25.0]), FS, "counts")


# the range of the issue: white 80-150 ug/sqrt(Hz), random walk 15-30 ug/sqrt(s)
CASES = [(0, 100e-6, 20e-6, "g"), (1, 80e-6, 30e-6, "g"), (2, 150e-6, 15e-6, "counts"),
         (3, 80e-6, 30e-6, "counts"), (4, 150e-6, 30e-6, "g"), (5, 120e-6, 25e-6, "counts")]


@pytest.mark.parametrize(("seed", "white", "walk", "units"), CASES)
def test_three_hours_at_rest_whose_level_wanders_are_one_still_stretch(seed, white, walk,
                                                                         units):
    rec = _rest(seed, white, walk, units)
    level = rec.acc[: len(rec.acc) // 100 * 100].reshape(-1, 100, 3).mean(axis=1)
    per_g = 1.0 if units == "g" else 1024.0
    assert np.ptp(level, axis=0).max() > 2e-3 * per_g  # it wanders: mg over the hours
    periods = find_still(rec)
    assert len(periods) == 1
    block = periods.info["block_samples"]
    # at most one edge block each end (the onset test's false alarms), never more
    assert periods.start[0] <= block and periods.stop[0] >= len(rec) - block
    assert len(check_still(rec)) == 1  # `noise` accepts it (a warning would fail the test)


def test_merged_periods_keep_every_still_window_of_the_wandering_rest():
    rec = _rest(7, 110e-6, 28e-6, "counts")
    windows = find_still(rec, merge=False, min_duration=0.0)
    merged = find_still(rec)
    assert len(windows) == len(rec) // 100  # every 1-s window is still
    assert len(merged) == 1
    inside = (windows.start >= merged.start[0]) & (windows.stop <= merged.stop[0])
    assert inside.sum() >= len(windows) - 2  # at most an edge window each end


def test_noise_reads_the_three_hour_rest(capsys, tmp_path):
    from accelcal.io import write_table

    rec = _rest(0, 100e-6, 20e-6, "g")
    path = tmp_path / "rest.parquet"
    write_table(path, Recording(rec.acc, FS), names=("x", "y", "z"))
    code, out, err = cli_call(capsys, "noise", path, "--fs", FS, "--raw-units", "g", "--json")
    assert code == 0 and err == ""
    import json

    axes = json.loads(out)["axes"]
    for ax in axes.values():
        assert ax["noise_density"] == pytest.approx(100e-6, rel=0.03)
        assert ax["random_walk"] == pytest.approx(20e-6, rel=0.35)


@pytest.mark.parametrize("units", ["g", "counts"])
def test_a_slow_turn_over_minutes_is_split_though_its_level_wanders(units):
    """20 minutes turning by 0.05 deg/s (60 degrees), a bias walking as at rest: every
    1-s window is quiet, but the means move across gravity, not along it."""
    rng = np.random.default_rng(4)
    n = int(20 * 60 * FS)
    ang = np.deg2rad(0.05) * np.arange(n) / FS
    f = np.column_stack([np.sin(ang), np.zeros(n), np.cos(ang)])
    walk = np.cumsum(rng.normal(0.0, 25e-6 / np.sqrt(FS), (n, 3)), axis=0)
    acc = f + walk + rng.normal(0.0, 1e-3, (n, 3))
    if units == "counts":
        acc = np.round(acc * 1024.0 + [3.0, -40.0, 25.0])
    periods = find_still(Recording(acc, FS, units))
    assert len(periods) > 1
    turned = np.rad2deg(np.deg2rad(0.05) * (periods.stop - periods.start) / FS)
    assert np.all(turned < 5.0)  # no period blends more than a few degrees of turning


def test_the_centre_is_found_from_poses_but_not_from_one_pose():
    sim = simulate.lab_session(simulate.random_sensor("counts", rng=1), n_poses=12, rng=3)
    found = detect(sim.recording)
    b = found.blocks
    still = np.zeros(len(b["n"]), dtype=bool)
    for p in found.periods().start // found.block_size:
        still[p: p + 8] = True
    centre = centre_of(b["mean"], still, "counts")
    truth = sim.truth
    # the true centre: the raw reading of zero force (M r + B = 0)
    want = np.linalg.solve(np.asarray(truth.matrix), -np.asarray(truth.offset))
    assert np.linalg.norm(centre - want) < 0.01 * np.linalg.norm(b["mean"][still][0] - want)
    rest = _rest(2, 150e-6, 15e-6, "counts")
    b1 = detect(rest).blocks
    assert np.array_equal(centre_of(b1["mean"], np.ones(len(b1["n"]), bool), "counts"),
                          np.zeros(3))


def test_a_short_range_never_wanders():
    rest = _rest(1, 80e-6, 30e-6, "g")
    b = detect(rest.slice(0, int(50 * FS))).blocks
    assert not wandering(b, np.array([[0, len(b["n"])]]), np.zeros(3)).any()
