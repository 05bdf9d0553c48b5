"""`accelcal.guide`: D-optimal guidance, checked against the fit it predicts."""

from __future__ import annotations

import itertools
import json
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import accelcal
from accelcal import simulate as sim
from accelcal._errors import InputError
from accelcal.cli import run
from accelcal.guide import Target, describe_direction, plan
from accelcal.still import still_from_points

FACES = np.vstack([np.eye(3), -np.eye(3)])


def _session(directions, seed=0, noise_mg=4.0):
    rng = np.random.default_rng(seed)
    sensor = sim.random_sensor("g", rng=rng, noise_mg=noise_mg)
    s = sim.lab_session(sensor, n_poses=len(directions), directions=np.asarray(directions),
                        fs=100, rng=rng)
    return accelcal.find_still(s.recording)


def _fit_sigmas(per):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        u = accelcal.calibrate(per).uncertainty
    return {"offset_mg": 1000 * u.offset.max(), "gain_ppm": 1e6 * np.diag(u.matrix).max(),
            "angle_deg": np.degrees(u.matrix[np.triu_indices(3, 1)].max())}


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_the_plan_states_the_uncertainty_the_fit_finds(seed):
    # the fit scales its covariance by the residual variance: with k - p degrees of freedom
    # that scale is itself uncertain (chi-square), so enough poses keep the comparison fair
    per = _session(sim.random_directions(30, rng=seed), seed=seed)
    now = plan(per).now
    fit = _fit_sigmas(per)
    for key in ("offset_mg", "gain_ppm", "angle_deg"):
        assert 1 / 1.6 < now[key] / fit[key] < 1.6, (key, now[key], fit[key])


def test_the_suggested_pose_does_what_the_plan_expects():
    base = [*FACES[:5], [0.6, 0.6, 0.53], [-0.6, 0.6, 0.53], [0.6, -0.6, 0.53],
            [-0.6, -0.6, 0.53], [0.7, 0, 0.7]]  # nothing points down
    per = _session(base, seed=7)
    p = plan(per, poses=1)
    first = p.next[0]
    assert first.direction[2] < -0.5, first  # the missing half of the sphere
    after = _fit_sigmas(_session([*base, first.direction], seed=7))
    for key in ("offset_mg", "gain_ppm"):
        assert after[key] < _fit_sigmas(per)[key]
        assert 1 / 1.6 < first.expected[key] / after[key] < 1.6, (key, first.expected, after)


def test_expected_uncertainties_never_grow_pose_by_pose():
    p = plan(_session(sim.random_directions(10, rng=4), seed=4), poses=6)
    for key in ("offset_mg", "gain_ppm", "angle_deg"):
        seq = [p.now[key]] + [s.expected[key] for s in p.next]
        assert all(b <= a * (1 + 1e-9) for a, b in itertools.pairwise(seq)), seq


def test_an_empty_session_starts_with_the_six_faces():
    p = plan(still_from_points(np.zeros((0, 3)), units="g"), poses=6)
    got = np.array([s.direction for s in p.next])
    assert sorted(map(tuple, np.round(got, 6))) == sorted(map(tuple, FACES))
    assert p.now["periods"] == 0 and p.notes


def test_target_met_and_poses_needed():
    per = _session(sim.random_directions(24, rng=5), seed=5)
    now = plan(per).now
    loose = Target(offset_mg=10 * now["offset_mg"], gain_ppm=10 * now["gain_ppm"],
                   angle_deg=10 * now["angle_deg"])
    assert plan(per, target=loose).met is True and plan(per, target=loose).needed == 0
    tight = Target(offset_mg=None, gain_ppm=0.7 * now["gain_ppm"], angle_deg=None)
    p = plan(per, target=tight)
    assert p.met is False and 1 <= p.needed <= 60
    never = Target(offset_mg=1e-6, gain_ppm=None, angle_deg=None)
    assert plan(per, target=never).needed is None


@pytest.mark.parametrize("bad, match", [
    ({"poses": 0}, "`poses` must be"), ({"model": "cube"}, "`model` must be one of"),
])
def test_bad_arguments_are_refused(bad, match):
    with pytest.raises(InputError, match=match):
        plan(still_from_points(FACES, units="g"), **bad)


def test_target_values_must_be_positive():
    with pytest.raises(InputError, match="`gain_ppm` must be a positive number"):
        Target(gain_ppm=-1)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(-1, 1), min_size=3, max_size=3).filter(
    lambda v: np.linalg.norm(v) > 0.1))
def test_a_description_names_the_axis_nearest_up(v):
    u = np.asarray(v) / np.linalg.norm(v)
    a = int(np.argmax(np.abs(u)))
    text = describe_direction(u)
    assert text.startswith(f"{'xyz'[a]} axis {'up' if u[a] > 0 else 'down'}")
    tilt = np.degrees(np.arccos(abs(u[a])))
    if tilt >= 5:
        assert f"tilted {tilt:.0f} degrees" in text


def test_cli_plan_prints_json_and_refuses_a_bad_target(tmp_path, capsys):
    path = tmp_path / "lab.csv"
    assert run(["simulate", "lab", "--poses", "10", "-o", str(path), "--seed", "2"]) == 0
    capsys.readouterr()
    assert run(["plan", str(path), "--poses", "2", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert len(d["next"]) == 2 and d["now"]["periods"] == 10
    assert abs(np.linalg.norm(d["next"][0]["direction"]) - 1) < 1e-3
    assert set(d["next"][0]["expected"]) == {"offset_mg", "gain_ppm", "angle_deg"}
    assert run(["plan", str(path), "--target", "1furlong"]) == 2
    assert "--target takes goals like 0.5mg,200ppm,0.02deg" in capsys.readouterr().err


def test_the_full_model_plans_labelled_faces_and_names_what_limits_it():
    rng = np.random.default_rng(2)
    s = sim.tumble(sim.random_sensor("g", rng=rng), fs=100, rng=rng)
    per = accelcal.find_still(s.recording)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = accelcal.calibrate(per, model="full")
    p = plan(per, model="full", fitted=res, poses=4, target=Target())
    faces = {tuple(f) for f in FACES}
    assert all(tuple(np.round(x.direction, 9)) in faces for x in p.next)
    fit_sd = 1000 * res.uncertainty.offset.max()
    assert 1 / 2 < p.now["offset_mg"] / fit_sd < 2  # the vector residual's information
    if p.needed is None:
        assert any("limits it" in n for n in p.notes)


def _strict_json(text):
    def refuse(name):
        raise ValueError(f"not JSON: {name}")
    return json.loads(text, parse_constant=refuse)


@pytest.mark.parametrize("bad", [float("nan"), float("inf")])
def test_an_undetermined_uncertainty_never_meets_a_target(bad):
    t = Target(offset_mg=0.5, gain_ppm=None, angle_deg=None)
    assert t.met_by({"offset_mg": bad, "gain_ppm": 1.0, "angle_deg": None}) is False
    assert t.met_by({"offset_mg": 0.5, "gain_ppm": bad, "angle_deg": None}) is True
    assert t.met_by({"offset_mg": 0.6}) is False


@pytest.mark.parametrize("units", ["counts", "unknown"])
def test_one_raw_period_plans_from_the_faces_and_meets_nothing(units):
    p = plan(still_from_points([[0, 0, 1.0]], units=units), target=Target(), poses=6)
    assert p.met is False and p.needed is not None and p.needed > 0
    assert p.now["periods"] == 1
    # no period tells a direction: the uncertainties are the prior's, stated as undetermined
    assert all(np.isnan(p.now[k]) for k in ("offset_mg", "gain_ppm", "angle_deg"))
    got = np.array([s.direction for s in p.next])
    assert sorted(map(tuple, np.round(got, 6))) == sorted(map(tuple, FACES))
    assert any("start from the faces" in n for n in p.notes)
    d = _strict_json(json.dumps(p.to_dict()))
    assert d["now"] == {"offset_mg": None, "gain_ppm": None, "angle_deg": None, "periods": 1}
    assert "1-sigma offsets undetermined, gains undetermined, angles undetermined" in str(p)


def test_plan_to_dict_holds_no_nan():
    from accelcal.guide import Plan, Suggestion
    nan = float("nan")
    p = Plan("sphere", {"offset_mg": nan, "gain_ppm": float("inf"), "angle_deg": None,
                        "periods": 1},
             (Suggestion(np.array([0, 0, 1.0]), "z axis up",
                         {"offset_mg": nan, "gain_ppm": 3.0, "angle_deg": None}),),
             None, None, None, 5.0)
    d = _strict_json(json.dumps(p.to_dict()))
    assert d["now"] == {"offset_mg": None, "gain_ppm": None, "angle_deg": None, "periods": 1}
    assert d["next"][0]["expected"] == {"offset_mg": None, "gain_ppm": 3.0, "angle_deg": None}


def test_cli_plan_on_pure_noise_gives_valid_json_and_an_honest_target_line(tmp_path, capsys):
    from accelcal.io.writers import write_table
    from accelcal.recording import Recording
    rng = np.random.default_rng(0)
    path = tmp_path / "moving.csv"
    write_table(str(path), Recording(acc=np.array([0, 0, 1.0]) + rng.normal(0, 0.5, (3000, 3)),
                                     fs=100.0, time=np.arange(3000) / 100))
    capsys.readouterr()
    assert run(["plan", str(path), "--json"]) == 0
    d = _strict_json(capsys.readouterr().out)
    assert d["met"] is False and d["now"]["periods"] == 1
    assert run(["plan", str(path)]) == 0
    out = capsys.readouterr().out
    assert "nan" not in out and "met: you can stop" not in out
    assert "target 0.5 mg, 200 ppm, 0.02 deg: not met" in out


def test_one_orientation_plans_no_pose_length_from_it_and_says_undetermined(tmp_path, capsys):
    """A rest recording (one pose held 720 s): the next poses are not planned as held 720 s,
    and uncertainties the prior sets (100 mg, 1e5 ppm) read "undetermined"."""
    rest = tmp_path / "rest.csv"
    assert run(["simulate", "rest", "--hours", "0.2", "--seed", "1", "-o", str(rest)]) == 0
    capsys.readouterr()
    assert run(["plan", str(rest)]) == 0
    out = capsys.readouterr().out
    assert out.startswith("1 still period so far (triangular model): 1-sigma offsets "
                          "undetermined, gains undetermined, angles undetermined\n"), out
    assert "hold each about 5 s" in out and "e+0" not in out
    assert "one orientation (held 720 s): a pose's length cannot be planned from it" in out
    assert run(["plan", str(rest), "--json"]) == 0
    d = _strict_json(capsys.readouterr().out)
    assert d["hold_seconds"] == 5.0
    assert d["now"] == {"offset_mg": None, "gain_ppm": None, "angle_deg": None, "periods": 1}


def test_several_orientations_plan_the_median_pose_length_and_state_what_they_determine():
    per = _session(sim.random_directions(12, rng=8), seed=8)
    p = plan(per)
    assert p.hold_seconds == pytest.approx(np.median(per.t_stop - per.t_start), rel=0.05)
    assert not any("one orientation" in n for n in p.notes)
    assert all(np.isfinite(p.now[k]) for k in ("offset_mg", "gain_ppm", "angle_deg"))
    assert "undetermined" not in str(p)


def test_an_uncertainty_the_prior_sets_is_undetermined_one_the_periods_set_is_stated():
    from accelcal import guide

    limit = {"offset_mg": 10.0, "gain_ppm": 1e4, "angle_deg": np.degrees(0.01)}  # 0.1 prior
    assert pytest.approx(limit) == guide._LIMITS
    stated = guide._stated({"offset_mg": 9.9, "gain_ppm": 1.01e4, "angle_deg": None})
    assert stated["offset_mg"] == 9.9 and np.isnan(stated["gain_ppm"])
    assert stated["angle_deg"] is None  # no such term in the model
    # two faces: the prior alone sets what they leave free (exactly its 0.1: 100 mg)
    p = plan(still_from_points([[0, 0, 1.0], [0, 0, -1.0]], units="g"), model="gain")
    assert np.isnan(p.now["offset_mg"]) and np.isnan(p.now["gain_ppm"])
    assert guide._sigmas(np.eye(6) / guide._PRIOR_SIGMA**2, "gain")["offset_mg"] == 100.0
