"""The calibration value object: apply, invert, gauge, files (DESIGN sections 1, 6, 8)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

import accelcal
import accelcal.model
from accelcal import Calibration, InputError, TemperatureTerms
from accelcal.model import FORMAT_VERSION

# -- strategies --------------------------------------------------------------------------

_unit = st.floats(-1.0, 1.0, allow_nan=False, allow_infinity=False)


@st.composite
def rotations(draw: st.DrawFn) -> np.ndarray:
    """A proper rotation matrix from a (normalised) quaternion."""
    q = np.array([draw(_unit) for _ in range(4)])
    nq = np.linalg.norm(q)
    assume(nq > 0.1)
    w, x, y, z = q / nq
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


@st.composite
def matrices(draw: st.DrawFn) -> np.ndarray:
    """A well-conditioned matrix R1 diag(s) R2 (condition number <= 100), either sign of det."""
    s = np.array([draw(st.floats(0.1, 10.0)) for _ in range(3)])
    sign = draw(st.sampled_from([1.0, -1.0]))
    return draw(rotations()) @ np.diag(s * [1.0, 1.0, sign]) @ draw(rotations())


def _vectors(lo: float, hi: float) -> st.SearchStrategy[np.ndarray]:
    return st.lists(st.floats(lo, hi), min_size=3, max_size=3).map(np.array)


def _samples(rng_seed: int, n: int, scale: float = 10.0) -> np.ndarray:
    return np.random.default_rng(rng_seed).uniform(-scale, scale, size=(n, 3))


@st.composite
def temperature_terms(draw: st.DrawFn) -> TemperatureTerms:
    return TemperatureTerms(
        t0=draw(st.floats(-10.0, 50.0)),
        offset_tc=draw(_vectors(-0.05, 0.05)),
        gain_tc=draw(_vectors(-0.005, 0.005)),  # |dt * gain_tc| <= 0.3 for |dt| <= 60
    )


def _hand_matrix() -> np.ndarray:
    return np.array([[1.0, 2.0, 0.0], [0.0, 1.0, 3.0], [4.0, 0.0, 1.0]])


def _temp_cal() -> Calibration:
    m = np.array([[1.02, 0.01, -0.03], [0.02, 0.98, 0.015], [-0.01, 0.04, 1.01]])
    temp = TemperatureTerms(t0=21.5, offset_tc=np.array([1e-3, -2e-3, 5e-4]),
                            gain_tc=np.array([2e-4, -1e-4, 3e-4]))
    return Calibration(m, np.array([0.02, -0.01, 0.03]), model="full", units="g",
                       gravity=1.0, raw_units="g", temperature=temp)


# -- apply -------------------------------------------------------------------------------


def test_apply_matches_hand_computation() -> None:
    cal = Calibration(_hand_matrix(), np.array([0.5, -1.0, 2.0]))
    raw = np.array([[1.0, 1.0, 1.0], [2.0, 0.0, -1.0]])
    # row 1: (1+2+0+0.5, 0+1+3-1, 4+0+1+2); row 2: (2+0+0+0.5, 0+0-3-1, 8+0-1+2)
    expected = np.array([[3.5, 3.0, 7.0], [2.5, -4.0, 9.0]])
    np.testing.assert_allclose(cal.apply(raw), expected, rtol=0, atol=1e-15)


def test_apply_with_temperature_matches_hand_computation() -> None:
    temp = TemperatureTerms(t0=20.0, offset_tc=np.array([0.01, 0.0, -0.02]),
                            gain_tc=np.array([0.001, 0.0, 0.0]))
    cal = Calibration(_hand_matrix(), np.array([0.5, -1.0, 2.0]), temperature=temp)
    raw = np.array([[1.0, 1.0, 1.0], [2.0, 0.0, -1.0]])
    t = np.array([30.0, 20.0])
    # dt = 10: x gain * 1.01, offsets + (0.1, 0, -0.2); dt = 0: no change.
    expected = np.array([[3.0 * 1.01 + 0.5 + 0.1, 3.0, 7.0 - 0.2], [2.5, -4.0, 9.0]])
    np.testing.assert_allclose(cal.apply(raw, t), expected, rtol=0, atol=1e-14)


def test_apply_requires_temperature_when_it_has_terms() -> None:
    with pytest.raises(InputError, match="temperature"):
        _temp_cal().apply(np.zeros((2, 3)))


@pytest.mark.parametrize("shape", [(3,), (4, 2), (2, 3, 1)])
def test_apply_rejects_bad_shape(shape: tuple[int, ...]) -> None:
    with pytest.raises(InputError, match=r"\(n, 3\)"):
        Calibration(np.eye(3), np.zeros(3)).apply(np.zeros(shape))


def test_apply_into_out_and_in_place() -> None:
    cal = Calibration(_hand_matrix(), np.array([0.5, -1.0, 2.0]))
    raw = _samples(1, 20)
    expected = cal.apply(raw)
    out = np.full_like(raw, np.nan)
    assert cal.apply(raw, out=out) is out
    np.testing.assert_array_equal(out, expected)
    buf = raw.copy()
    assert cal.apply(buf, out=buf) is buf
    np.testing.assert_array_equal(buf, expected)


@pytest.mark.parametrize("n", [1, 6, 7, 8, 14, 50])
@pytest.mark.parametrize("with_temperature", [False, True])
def test_chunked_apply_equals_one_shot(
    monkeypatch: pytest.MonkeyPatch, n: int, with_temperature: bool
) -> None:
    cal = _temp_cal() if with_temperature else Calibration(_hand_matrix(), np.ones(3))
    raw = _samples(2, n, scale=2.0)
    t = np.linspace(5.0, 40.0, n) if with_temperature else None
    one_shot = cal.apply(raw, t)
    # and against a per-sample evaluation of the model
    for i in range(n):
        f = cal.matrix @ raw[i]
        if with_temperature:
            dt = t[i] - cal.temperature.t0
            f = (1 + cal.temperature.gain_tc * dt) * f + cal.temperature.offset_tc * dt
        np.testing.assert_allclose(one_shot[i], f + cal.offset, rtol=1e-14, atol=1e-14)
    monkeypatch.setattr(accelcal.model, "_APPLY_CHUNK", 7)
    np.testing.assert_allclose(cal.apply(raw, t), one_shot, rtol=1e-14, atol=1e-14)
    buf = raw.copy()  # in place across chunk boundaries
    cal.apply(buf, t, out=buf)
    np.testing.assert_allclose(buf, one_shot, rtol=1e-14, atol=1e-14)


# -- invert ------------------------------------------------------------------------------


@settings(max_examples=60, deadline=None)
@given(m=matrices(), b=_vectors(-5.0, 5.0), seed=st.integers(0, 2**32 - 1))
def test_invert_apply_round_trip(m: np.ndarray, b: np.ndarray, seed: int) -> None:
    cal = Calibration(m, b)
    x = _samples(seed, 9, scale=100.0)
    np.testing.assert_allclose(cal.invert(cal.apply(x)), x, rtol=0, atol=1e-9)


@settings(max_examples=60, deadline=None)
@given(m=matrices(), b=_vectors(-5.0, 5.0), temp=temperature_terms(),
       seed=st.integers(0, 2**32 - 1))
def test_invert_apply_round_trip_with_temperature(
    m: np.ndarray, b: np.ndarray, temp: TemperatureTerms, seed: int
) -> None:
    cal = Calibration(m, b, temperature=temp)
    x = _samples(seed, 9, scale=100.0)
    t = temp.t0 + np.random.default_rng(seed).uniform(-60.0, 60.0, size=9)
    np.testing.assert_allclose(cal.invert(cal.apply(x, t), t), x, rtol=0, atol=1e-9)


def test_invert_requires_temperature_when_it_has_terms() -> None:
    with pytest.raises(InputError, match="temperature"):
        _temp_cal().invert(np.zeros((2, 3)))


# -- gauge: canonical, centre, metric, rotation_to ---------------------------------------


@settings(max_examples=80, deadline=None)
@given(m=matrices(), b=_vectors(-5.0, 5.0))
def test_canonical_is_upper_triangular_positive_diagonal(m: np.ndarray, b: np.ndarray) -> None:
    r = Calibration(m, b).canonical().matrix
    assert np.all(np.diag(r) > 0)
    np.testing.assert_array_equal(np.tril(r, -1), 0.0)


@settings(max_examples=80, deadline=None)
@given(m=matrices(), b=_vectors(-5.0, 5.0))
def test_canonical_is_idempotent(m: np.ndarray, b: np.ndarray) -> None:
    once = Calibration(m, b).canonical()
    twice = once.canonical()
    assert twice.allclose(once, rtol=1e-12, atol=1e-12)


@settings(max_examples=80, deadline=None)
@given(m=matrices(), b=_vectors(-5.0, 5.0), seed=st.integers(0, 2**32 - 1))
def test_canonical_keeps_norms_centre_and_metric(m: np.ndarray, b: np.ndarray, seed: int) -> None:
    cal = Calibration(m, b, model="full", units="g", gravity=1.0)
    can = cal.canonical()
    raw = _samples(seed, 16, scale=3.0)
    scale = 1.0 + np.abs(cal.apply(raw)).max()
    np.testing.assert_allclose(np.linalg.norm(can.apply(raw), axis=1),
                               np.linalg.norm(cal.apply(raw), axis=1), rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(can.centre, cal.centre, rtol=0,
                               atol=1e-11 * (1 + np.abs(cal.centre).max()))
    np.testing.assert_allclose(can.metric, cal.metric, rtol=0,
                               atol=1e-12 * np.abs(cal.metric).max())
    # an orthogonal change of frame of the output, no more: M = Q R, B = Q (Q^T B)
    q = cal.matrix @ np.linalg.inv(can.matrix)
    np.testing.assert_allclose(q.T @ q, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(q @ can.offset, cal.offset, atol=1e-11)
    assert (can.units, can.gravity, can.model) == ("g", 1.0, "full")


def test_centre_and_metric_definitions() -> None:
    m = np.diag([2.0, 4.0, 0.5])
    cal = Calibration(m, np.array([1.0, -2.0, 0.25]))
    np.testing.assert_allclose(cal.centre, [-0.5, 0.5, -0.5])
    np.testing.assert_allclose(cal.metric, np.diag([4.0, 16.0, 0.25]))
    np.testing.assert_allclose(cal.apply(cal.centre[None, :]), 0.0, atol=1e-15)


@settings(max_examples=60, deadline=None)
@given(m=matrices(), b=_vectors(-5.0, 5.0), q=rotations())
def test_rotation_to_recovers_a_known_rotation(
    m: np.ndarray, b: np.ndarray, q: np.ndarray
) -> None:
    cal = Calibration(m, b)
    rotated = Calibration(q @ m, q @ b)
    np.testing.assert_allclose(cal.rotation_to(rotated), q, atol=1e-10)
    np.testing.assert_allclose(rotated.rotation_to(cal), q.T, atol=1e-10)
    # and both reduce to the same canonical form
    assert rotated.canonical().allclose(cal.canonical(), rtol=1e-9, atol=1e-9)


def test_canonical_rotates_offset_drift_and_keeps_norms() -> None:
    m = np.array([[1.02, 0.01, -0.03], [0.02, 0.98, 0.015], [-0.01, 0.04, 1.01]])
    temp = TemperatureTerms(t0=25.0, offset_tc=np.array([1e-3, -2e-3, 5e-4]))
    cal = Calibration(m, np.array([0.02, -0.01, 0.03]), temperature=temp)
    can = cal.canonical()
    raw, t = _samples(3, 12, scale=1.5), np.linspace(0.0, 50.0, 12)
    np.testing.assert_allclose(np.linalg.norm(can.apply(raw, t), axis=1),
                               np.linalg.norm(cal.apply(raw, t), axis=1), atol=1e-13)
    assert can.temperature is not None
    assert can.temperature.t0 == 25.0
    np.testing.assert_array_equal(can.temperature.gain_tc, 0.0)


def test_canonical_refuses_rotating_gain_drift() -> None:
    with pytest.raises(InputError, match="gain drift"):
        _temp_cal().canonical()


def test_canonical_of_triangular_keeps_gain_drift() -> None:
    temp = TemperatureTerms(t0=20.0, offset_tc=np.zeros(3), gain_tc=np.array([1e-4, 0, 2e-4]))
    cal = Calibration(np.triu(np.full((3, 3), 0.01)) + np.eye(3), np.zeros(3), temperature=temp)
    can = cal.canonical()
    np.testing.assert_allclose(can.matrix, cal.matrix, atol=1e-15)
    np.testing.assert_array_equal(can.temperature.gain_tc, temp.gain_tc)


# -- construction ------------------------------------------------------------------------


def test_constructor_validates() -> None:
    with pytest.raises(InputError, match="singular"):
        Calibration(np.zeros((3, 3)), np.zeros(3))
    with pytest.raises(InputError, match="3x3"):
        Calibration(np.eye(2), np.zeros(3))
    with pytest.raises(InputError, match="three numbers"):
        Calibration(np.eye(3), np.zeros(2))
    with pytest.raises(InputError, match="NaN"):
        Calibration(np.eye(3), [0.0, np.inf, 0.0])


# -- files -------------------------------------------------------------------------------


def _assert_same(a: Calibration, b: Calibration) -> None:
    np.testing.assert_array_equal(a.matrix, b.matrix)
    np.testing.assert_array_equal(a.offset, b.offset)
    assert (a.model, a.units, a.gravity, a.raw_units) == (b.model, b.units, b.gravity, b.raw_units)
    if a.temperature is None:
        assert b.temperature is None
    else:
        assert b.temperature is not None
        assert a.temperature.t0 == b.temperature.t0
        np.testing.assert_array_equal(a.temperature.offset_tc, b.temperature.offset_tc)
        np.testing.assert_array_equal(a.temperature.gain_tc, b.temperature.gain_tc)


def test_json_round_trip_with_temperature(tmp_path) -> None:
    cal = _temp_cal()
    text = cal.to_json()
    d = json.loads(text)
    assert d["format"] == "accelcal-calibration"
    assert d["version"] == FORMAT_VERSION
    _assert_same(cal, Calibration.from_json(text))
    path = tmp_path / "cal.json"
    cal.save(path)
    _assert_same(cal, Calibration.load(path))
    _assert_same(cal, Calibration.load(str(path)))
    assert [p.name for p in tmp_path.iterdir()] == ["cal.json"]  # no temporary file left


@settings(max_examples=50, deadline=None)
@given(m=matrices(), b=_vectors(-5.0, 5.0),
       temp=st.one_of(st.none(), temperature_terms()),
       units=st.sampled_from(["g", "m/s^2", "unknown"]))
def test_json_round_trip_property(
    m: np.ndarray, b: np.ndarray, temp: TemperatureTerms | None, units: str
) -> None:
    cal = Calibration(m, b, model="triangular", units=units, gravity=0.99, raw_units="counts",
                      temperature=temp)
    _assert_same(cal, Calibration.from_json(cal.to_json()))


def test_matrix_and_offset_alone_make_a_valid_file(tmp_path) -> None:
    path = tmp_path / "firmware.json"
    path.write_text('{"matrix": [[2, 0, 0], [0, 2, 0], [0, 0, 2]], "offset": [0, 0, -1]}')
    cal = Calibration.load(path)
    assert (cal.model, cal.units, cal.gravity, cal.raw_units) == (
        "custom", "unknown", None, "unknown")
    assert cal.temperature is None
    np.testing.assert_array_equal(cal.apply(np.array([[0.0, 0.0, 1.0], [0.5, 0.0, 0.5]])),
                                  [[0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])


def test_gravity_defaults_from_units() -> None:
    cal = Calibration.from_json('{"matrix": [[1,0,0],[0,1,0],[0,0,1]], "offset": [0,0,0],'
                                ' "units": "m/s^2"}')
    assert cal.gravity == pytest.approx(9.80665, abs=0)


_EYE = "[[1, 0, 0], [0, 1, 0], [0, 0, 1]]"


@pytest.mark.parametrize(
    ("text", "pattern"),
    [
        ("{matrix: [[1, 0, 0]]", "not valid JSON"),
        ("", "not valid JSON"),
        ("[1, 2, 3]", "JSON object"),
        ('{"offset": [0, 0, 0]}', "lacks matrix"),
        ('{"matrix": ' + _EYE + "}", "lacks offset"),
        ("{}", "lacks matrix and offset"),
        ('{"matrix": [[1, 0, 0], [0, 1, 0]], "offset": [0, 0, 0]}', r"3x3.*\(2, 3\)"),
        ('{"matrix": ' + _EYE + ', "offset": [0, 0]}', r"three numbers.*\(2,\)"),
        ('{"matrix": [[1, 0, 0], [0, NaN, 0], [0, 0, 1]], "offset": [0, 0, 0]}',
         "`matrix` holds a NaN"),
        ('{"matrix": ' + _EYE + ', "offset": [0, NaN, 0]}', "`offset` holds a NaN"),
        ('{"matrix": [[1, 2, 3], [2, 4, 6], [0, 0, 1]], "offset": [0, 0, 0]}', "singular"),
        ('{"matrix": [["a", 0, 0], [0, 1, 0], [0, 0, 1]], "offset": [0, 0, 0]}', "numbers"),
        ('{"version": 2, "matrix": ' + _EYE + ', "offset": [0, 0, 0]}',
         "version 2 is newer.*upgrade"),
        ('{"matrix": ' + _EYE + ', "offset": [0, 0, 0], "temperature": {"offset_tc": [0,0,0]}}',
         "t0"),
    ],
)
def test_bad_json_raises_input_error(text: str, pattern: str, tmp_path) -> None:
    with pytest.raises(InputError, match=pattern):
        Calibration.from_json(text)
    path = tmp_path / "bad.json"
    path.write_text(text)
    with pytest.raises(InputError, match=pattern):
        Calibration.load(path)


def test_numerically_singular_matrix_is_refused() -> None:
    # rank 2 (row3 = 2 row2 - row1), cond ~2e16, det ~7e-18 in floating point
    m = [[0.1, 0.2, 0.3], [0.4, 0.5, 0.6], [0.7, 0.8, 0.9]]
    try:
        Calibration(m, np.zeros(3))
    except InputError:
        return
    raise AssertionError("a rank-2 matrix was accepted as a calibration")


def test_non_numeric_gravity_raises_input_error() -> None:
    with pytest.raises(InputError, match="gravity"):
        Calibration.from_json('{"matrix": ' + _EYE + ', "offset": [0, 0, 0], "gravity": "abc"}')


def test_errors_are_accelcal_errors() -> None:
    with pytest.raises(accelcal.AccelcalError):
        Calibration.from_json("{}")


def test_load_missing_file_raises_input_error(tmp_path) -> None:
    with pytest.raises(InputError, match="no such file"):
        Calibration.load(tmp_path / "absent.json")


def test_save_into_missing_folder_raises_and_leaves_nothing(tmp_path) -> None:
    target = tmp_path / "missing" / "cal.json"
    with pytest.raises(InputError, match="does not exist"):
        _temp_cal().save(target)
    assert not target.exists()
    assert list(tmp_path.iterdir()) == []


# -- the Cramér-Rao bound of the triangular parameters (accelcal.bounds) -----------------


def _fibonacci_angles(k: int) -> tuple[np.ndarray, np.ndarray]:
    """Polar and azimuth angles of k near-uniform directions (none at a pole)."""
    i = np.arange(k)
    z = 1.0 - (2 * i + 1) / k
    return np.arccos(z), np.mod(i * np.pi * (3.0 - np.sqrt(5.0)), 2 * np.pi)


def _direction(polar: np.ndarray, azimuth: np.ndarray) -> np.ndarray:
    return np.column_stack([np.sin(polar) * np.cos(azimuth), np.sin(polar) * np.sin(azimuth),
                            np.cos(polar)])


def _means(p: np.ndarray, k: int, gravity: float) -> np.ndarray:
    """Stacked period means m_i = U^-1 (g u_i - b), (3k,), for p = (U upper, b, angles)."""
    u_mat = np.zeros((3, 3))
    u_mat[np.triu_indices(3)] = p[:6]  # row-major: xx, xy, xz, yy, yz, zz
    b = p[6:9]
    u = _direction(p[9:9 + k], p[9 + k:])
    return np.linalg.solve(u_mat, (gravity * u - b).T).T.ravel()


def _finite_difference_bound(cal: Calibration, polar: np.ndarray, azimuth: np.ndarray,
                             n: np.ndarray, sigma: float, gravity: float) -> np.ndarray:
    """Independent bound: central-difference Jacobian, joint Fisher, Schur complement."""
    k = len(polar)
    p0 = np.concatenate([cal.matrix[np.triu_indices(3)], cal.offset, polar, azimuth])
    h = 1e-5
    jac = np.empty((3 * k, p0.size))
    for j in range(p0.size):
        step = np.zeros_like(p0)
        step[j] = h
        jac[:, j] = (_means(p0 + step, k, gravity) - _means(p0 - step, k, gravity)) / (2 * h)
    w = np.repeat(np.asarray(n, float), 3) / sigma**2
    info = jac.T @ (w[:, None] * jac)
    a, c, d = info[:9, :9], info[:9, 9:], info[9:, 9:]
    return np.linalg.inv(a - c @ np.linalg.solve(d, c.T))


def _triangular_cal() -> Calibration:
    m = np.array([[1.02, 0.015, -0.01], [0.0, 0.97, 0.02], [0.0, 0.0, 1.05]]) * 9.80665
    return Calibration(m, np.array([0.3, -0.2, 0.5]))


@pytest.mark.parametrize("case", ["identity", "triangular"])
def test_cramer_rao_bound_matches_finite_difference_fisher(case: str) -> None:
    from accelcal.bounds import cramer_rao_bound

    polar, azimuth = _fibonacci_angles(40)
    if case == "identity":
        cal, gravity, n = Calibration(np.eye(3), np.zeros(3)), 1.0, np.full(40, 200)
    else:
        cal, gravity = _triangular_cal(), 9.80665
        n = np.random.default_rng(4).integers(50, 500, size=40)
    sigma = 0.004
    bound = cramer_rao_bound(cal, _direction(polar, azimuth), n, sigma, gravity)
    reference = _finite_difference_bound(cal, polar, azimuth, n, sigma, gravity)
    assert np.linalg.norm(bound - reference) <= 1e-6 * np.linalg.norm(reference)
    np.testing.assert_allclose(np.diag(bound), np.diag(reference), rtol=1e-6)


def test_cramer_rao_bound_scales_as_sigma_squared_over_n_and_is_spd() -> None:
    from accelcal.bounds import cramer_rao_bound

    polar, azimuth = _fibonacci_angles(30)
    dirs, cal = _direction(polar, azimuth), Calibration(np.eye(3), np.zeros(3))
    base = cramer_rao_bound(cal, dirs, np.full(30, 100), 0.01)
    np.testing.assert_allclose(base, base.T, rtol=0, atol=1e-15 * np.abs(base).max())
    assert np.all(np.linalg.eigvalsh(base) > 0)
    half_sigma = cramer_rao_bound(cal, dirs, np.full(30, 100), 0.005)
    double_n = cramer_rao_bound(cal, dirs, np.full(30, 200), 0.01)
    np.testing.assert_allclose(half_sigma, base / 4, rtol=1e-10, atol=0)
    np.testing.assert_allclose(double_n, base / 2, rtol=1e-10, atol=0)
    offsets = base[6:, 6:]
    np.testing.assert_allclose(half_sigma[6:, 6:], offsets / 4, rtol=1e-10)


def test_cramer_rao_bound_on_offsets_closed_form() -> None:
    """Identity, antipodally symmetric directions: offsets decouple from the matrix, and only
    the radial component of each mean informs them: cov(b) = s^2/n (sum u u^T)^-1."""
    from accelcal.bounds import cramer_rao_bound

    polar, azimuth = _fibonacci_angles(20)
    half = _direction(polar, azimuth)
    dirs = np.vstack([half, -half])
    sigma, n = 0.003, 250
    bound = cramer_rao_bound(Calibration(np.eye(3), np.zeros(3)), dirs, np.full(40, n), sigma)
    expected = sigma**2 / n * np.linalg.inv(dirs.T @ dirs)
    np.testing.assert_allclose(bound[6:, 6:], expected, rtol=1e-10, atol=1e-12 * expected.max())
    np.testing.assert_allclose(bound[:6, 6:], 0.0, atol=1e-12 * expected.max())
    # near-uniform sphere: about 3 s^2 / (n k) per axis
    np.testing.assert_allclose(np.diag(bound)[6:], 3 * sigma**2 / (n * 40), rtol=0.05)


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_apply_into_any_float_output_and_in_place(dtype):
    """The result is the float64 calibration, rounded once to the output's dtype, whether
    written to a new array, to a given one, or over the samples themselves."""
    rng = np.random.default_rng(5)
    cal = Calibration(np.eye(3) + rng.normal(0.0, 0.01, (3, 3)), rng.normal(0.0, 0.05, 3))
    raw = rng.normal(0.0, 1.0, (3000, 3))
    want = (raw @ cal.matrix.T + cal.offset).astype(dtype)
    out = np.empty((3000, 3), dtype=dtype)
    np.testing.assert_array_equal(cal.apply(raw, out=out), want)
    x = raw.astype(dtype)
    want_in_place = (x.astype(np.float64) @ cal.matrix.T + cal.offset).astype(dtype)
    assert cal.apply(x, out=x) is x
    np.testing.assert_array_equal(x, want_in_place)


def test_apply_keeps_the_samples_layout():
    """Column-ordered samples (what a data frame gives) come back column-ordered, so that
    writing the axes out needs no copies; the values do not depend on the layout."""
    rng = np.random.default_rng(9)
    cal = Calibration(np.eye(3) + rng.normal(0.0, 0.01, (3, 3)), rng.normal(0.0, 0.05, 3))
    raw = rng.normal(0.0, 1.0, (2000, 3))
    c, f = cal.apply(raw), cal.apply(np.asfortranarray(raw))
    assert c.flags.c_contiguous and f.flags.f_contiguous
    np.testing.assert_array_equal(c, f)


_NEEDS_T = ("the calibration has temperature terms: the data need a temperature for every "
            "sample (a temperature column, or the `temperature` argument in Python)")


def _with_temperature():
    return Calibration(matrix=np.eye(3), offset=np.zeros(3), units="g", raw_units="g",
                       model="gain", temperature=TemperatureTerms(
                           t0=20.0, offset_tc=np.array([1e-3, 0.0, 0.0])))


def test_a_calibration_with_temperature_terms_says_what_the_data_need():
    cal = _with_temperature()
    for call in (cal.apply, cal.invert):
        with pytest.raises(InputError) as e:
            call(np.zeros((4, 3)))
        assert str(e.value) == _NEEDS_T


def test_cli_apply_without_a_temperature_column_says_what_the_data_need(tmp_path, capsys):
    from accelcal.cli import run
    from accelcal.io.writers import write_table
    from accelcal.recording import Recording

    cal, data = tmp_path / "cal.json", tmp_path / "data.csv"
    _with_temperature().save(cal)
    write_table(str(data), Recording(acc=np.tile([0.0, 0.0, 1.0], (200, 1)), fs=100.0,
                                     time=np.arange(200) / 100, units="g"))
    capsys.readouterr()
    assert run(["apply", str(cal), str(data), "-o", str(tmp_path / "out.csv")]) == 2
    err = capsys.readouterr().err
    assert f"accelcal: error: {_NEEDS_T}" in err
