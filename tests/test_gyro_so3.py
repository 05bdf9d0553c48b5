"""Rotations of the gyroscope's integrator: exact steps, running products, the right Jacobian."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from accelcal.gyro import so3

finite = st.floats(-3.0, 3.0, allow_nan=False)


def test_exp_is_a_rotation_about_its_axis():
    phi = np.array([0.3, -1.2, 2.0])
    r = so3.exp_so3(phi)
    assert np.allclose(r @ r.T, np.eye(3), atol=1e-14)
    assert np.isclose(np.linalg.det(r), 1.0)
    assert np.allclose(r @ phi, phi)  # the axis stays put
    assert np.allclose(so3.exp_so3(np.zeros(3)), np.eye(3))


def test_log_inverts_exp_at_every_angle_including_pi():
    rng = np.random.default_rng(0)
    r = so3.exp_so3(rng.normal(size=(500, 3)) * 1.5)
    assert np.allclose(so3.exp_so3(so3.log_so3(r)), r, atol=1e-10)
    half = so3.exp_so3(np.array([[np.pi, 0.0, 0.0], [0.0, 0.0, np.pi - 1e-9]]))
    assert np.allclose(np.abs(so3.log_so3(half)), [[np.pi, 0, 0], [0, 0, np.pi - 1e-9]])


def test_cumulative_product_equals_the_loop():
    rng = np.random.default_rng(1)
    for n in (1, 5, 64, 65, 1000, 5000):
        e = so3.exp_so3(rng.normal(0.0, 0.1, (n, 3)))
        want = np.empty_like(e)
        acc = np.eye(3)
        for k in range(n):
            acc = acc @ e[k]
            want[k] = acc
        assert np.allclose(so3.cumulative_product(e), want, atol=1e-12), n


def test_right_jacobian_matches_finite_differences():
    rng = np.random.default_rng(2)
    for phi in (rng.normal(size=3), np.array([1e-6, 0.0, 2e-6]), np.array([0.0, 3.0, 0.0])):
        jr = so3.right_jacobian(phi)
        for k in range(3):
            h = 1e-6
            d = np.zeros(3)
            d[k] = h
            # exp(phi + d) ~= exp(phi) exp(Jr d): so log(exp(phi)^T exp(phi + d)) / h = Jr e_k
            step = so3.log_so3(so3.exp_so3(phi).T @ so3.exp_so3(phi + d)) / h
            assert np.allclose(step, jr[:, k], atol=1e-6)


def test_integrate_constant_rate_is_the_exact_rotation():
    w = np.tile([0.2, -0.5, 1.0], (1000, 1))
    assert np.allclose(so3.integrate(w, 0.002), so3.exp_so3(w[0] * 2.0), atol=1e-12)


@settings(max_examples=40, deadline=None)
@given(arrays(np.float64, st.tuples(st.integers(1, 300), st.just(3)), elements=finite),
       st.floats(1e-4, 0.05))
def test_integrating_w_then_minus_w_backwards_returns_identity(w, dt):
    forth = so3.integrate(w, dt)
    back = so3.integrate(-w[::-1], dt)
    assert np.allclose(forth @ back, np.eye(3), atol=1e-9)
    assert np.allclose(forth @ forth.T, np.eye(3), atol=1e-9)
