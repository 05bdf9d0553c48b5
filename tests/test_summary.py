"""The demo's text: formatting a session's calibration beside its truth, no pipeline run."""

from __future__ import annotations

import re
import warnings

import numpy as np

import accelcal
from accelcal.simulate import lab_session, random_sensor
from accelcal.summary import format_demo, format_result


def _session(units: str, seed: int):
    rng = np.random.default_rng(seed)
    sim = lab_session(random_sensor(units, rng=rng), n_poses=24, rng=rng)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", accelcal.AccelcalWarning)
        return sim, accelcal.calibrate(sim.recording)


def test_format_demo_sets_the_estimate_beside_the_truth():
    sim, res = _session("counts", 5)
    text = format_demo(sim, res)
    lines = text.splitlines()
    assert lines[0] == ("accelcal demo: a simulated hand-placed lab session, 24 poses, "
                        f"{len(sim.recording)} samples at 100 Hz, raw units counts")
    assert format_result(res) in text
    rows = [ln for ln in lines if ln.startswith(("  R_", "  b_"))]
    assert len(rows) == 9
    z = [float(re.search(r"\(\s*(-?[0-9.]+) sigma\)", ln).group(1)) for ln in rows]
    assert max(map(abs, z)) < 4.5, rows  # the truth within the stated 1-sigma, as the fit says
    truth = sim.truth.canonical()
    assert f"{truth.matrix[0, 0]: .9g}" in rows[0] and f"{truth.offset[2]: .9g}" in rows[-1]


def test_the_demo_command_prints_the_session_of_its_seed(capsys):
    from accelcal.cli import run

    sim, res = _session("g", 2020)
    assert run(["demo", "--seed", "2020"]) == 0
    assert capsys.readouterr().out == format_demo(sim, res) + "\n"
