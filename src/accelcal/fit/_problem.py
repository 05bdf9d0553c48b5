r"""The fit's problem in normalised coordinates: the model's parameters, the calibrated
means with their exact derivatives, and the seed's cost with its gradient and Hessian.

The closed-form start :math:`(M_0, B_0)` maps the raw means to :math:`y_i = M_0 m_i + B_0`,
near the sphere of radius g; the kernels fit :math:`f = A y + c` with A near the identity.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, replace
from typing import NamedTuple

import numpy as np

from .._units import POSE_VECTORS
from ..still import StillPeriods
from ._start import check_labels, closed_form_start, kabsch

__all__ = ["Start", "build_problem", "newton_parts"]

N_BASE = {"sphere": 4, "gain": 6, "triangular": 9, "full": 12}
T_SCALE = 10.0  # degC: temperature enters the kernels as (T - t0) / 10 for conditioning


def _basis(model: str) -> np.ndarray:
    """(nA, 3, 3) basis matrices E_j of the model's A = sum_j theta_j E_j."""
    e = np.zeros((3, 3, 3, 3))
    for a in range(3):
        for b in range(3):
            e[a, b, a, b] = 1.0
    if model == "sphere":
        return np.eye(3)[None]
    if model == "gain":
        return np.stack([e[0, 0], e[1, 1], e[2, 2]])
    if model == "triangular":
        return np.stack([e[0, 0], e[0, 1], e[0, 2], e[1, 1], e[1, 2], e[2, 2]])
    return e.reshape(9, 3, 3)


def _names(model: str, temperature: bool, gain_drift: bool = True) -> tuple[str, ...]:
    """The names of the model's parameters, in the order of theta."""
    a = {"sphere": ["M_s"], "gain": ["M_xx", "M_yy", "M_zz"],
         "triangular": ["M_xx", "M_xy", "M_xz", "M_yy", "M_yz", "M_zz"],
         "full": [f"M_{i}{j}" for i in "xyz" for j in "xyz"]}[model]
    names = [*a, "B_x", "B_y", "B_z"]
    if temperature:
        names += ["Bt_x", "Bt_y", "Bt_z"] + (["kt_x", "kt_y", "kt_z"] if gain_drift else [])
    return tuple(names)


@dataclass(frozen=True)
class _Problem:
    """Clean arrays for the kernels (normalised coordinates)."""

    y: np.ndarray  # (k, 3) normalised means
    var_y: np.ndarray  # (k, 3, 3) covariance of each normalised mean (per sample / n)
    dtemp: np.ndarray | None  # (k,) temperature - t0, in units of T_SCALE
    u_ref: np.ndarray | None  # (k, 3) reference directions (full)
    b0: np.ndarray  # (3,) offset of the start, output units (temperature terms need it)
    g: float
    basis: np.ndarray
    model: str
    gain_drift: bool = True  # with temperature terms: the gains drift too, not only offsets

    @property
    def n_a(self) -> int:
        return self.basis.shape[0]

    @property
    def n_params(self) -> int:
        return self.n_a + 3 + (0 if self.dtemp is None else 6 if self.gain_drift else 3)

    @property
    def names(self) -> tuple[str, ...]:
        """The names of the parameters theta, in order."""
        return _names(self.model, self.dtemp is not None, self.gain_drift)

    def theta0(self) -> np.ndarray:
        """The start in normalised coordinates: A = I, c = 0, no temperature drift."""
        t = np.zeros(self.n_params)
        t[: self.n_a] = [float(np.trace(e) > 0) for e in self.basis]  # the diagonal basis
        return t

    def force(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Calibrated means f (k, 3) and df/dtheta (k, 3, p).

        With temperature terms the gain drift scales the matrix part only, as in
        `Calibration.apply`: ``f = s * (A (y - b0)) + A b0 + c + bt dT``, s = 1 + kt dT.
        """
        na = self.n_a
        a = np.tensordot(theta[:na], self.basis, 1)
        if self.dtemp is None:  # f is linear in theta: one Jacobian for every theta
            return self.y @ a.T + theta[na: na + 3], self._linear_jac
        k = self.y.shape[0]
        jac = np.zeros((k, 3, self.n_params))
        jac[:, :, na: na + 3] = np.eye(3)
        ym = self.y - self.b0
        lin = ym @ a.T
        bt = theta[na + 3: na + 6]
        kt = theta[na + 6: na + 9] if self.gain_drift else np.zeros(3)
        dt = self.dtemp[:, None]
        s = 1.0 + kt * dt
        f = s * lin + a @ self.b0 + theta[na: na + 3] + bt * dt
        jac[:, :, :na] = (s[:, :, None] * np.einsum("jab,kb->kaj", self.basis, ym)
                          + np.einsum("jab,b->aj", self.basis, self.b0)[None])
        idx = np.arange(3)
        jac[:, idx, na + 3 + idx] = dt
        if self.gain_drift:
            jac[:, idx, na + 6 + idx] = lin * dt
        return f, jac

    @functools.cached_property
    def _linear_jac(self) -> np.ndarray:
        """df/dtheta without temperature terms ((k, 3, p), read-only)."""
        na = self.n_a
        jac = np.zeros((self.y.shape[0], 3, self.n_params))
        jac[:, :, na: na + 3] = np.eye(3)
        jac[:, :, :na] = np.einsum("jab,kb->kaj", self.basis, self.y)
        jac.setflags(write=False)
        return jac

    def residual(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Residuals r (k,) or (3k,), their Jacobian, and the gravity directions (k, 3)."""
        f, jac = self.force(theta)
        norm = np.linalg.norm(f, axis=1)
        u = f / norm[:, None]
        if self.u_ref is not None:
            return (f - self.g * self.u_ref).ravel(), jac.reshape(-1, jac.shape[2]), u
        return norm - self.g, np.einsum("ka,kap->kp", u, jac), u


def subset(prob: _Problem, idx: np.ndarray) -> _Problem:
    pick = (lambda a: None if a is None else a[idx])  # noqa: E731
    return replace(prob, y=prob.y[idx], var_y=prob.var_y[idx], dtemp=pick(prob.dtemp),
                   u_ref=pick(prob.u_ref))


def newton_parts(prob: _Problem, theta: np.ndarray,
                 w: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    r"""Cost, exact gradient and exact Hessian of the seed's cost at `theta`.

    .. math::

        C = \sum_i w_i e_i^2, \qquad e_i = |f_i|^2 - g^2 .

    f is linear in theta (:math:`f_i = G_i \theta`), so :math:`\nabla e_i = 2 G_i^\top f_i`
    and :math:`\nabla^2 e_i = 2 G_i^\top G_i`; hence
    :math:`\nabla C = \sum 2 w_i e_i \nabla e_i` and
    :math:`\nabla^2 C = \sum 2 w_i (\nabla e_i \nabla e_i^\top + e_i \nabla^2 e_i)`.
    """
    f, gmat = prob.force(theta)
    e = np.sum(f * f, axis=1) - prob.g**2
    grad_e = 2.0 * np.einsum("kap,ka->kp", gmat, f)
    cost = float(np.sum(w * e * e))
    grad = 2.0 * (w * e) @ grad_e
    hess = 2.0 * (np.einsum("k,kp,kq->pq", w, grad_e, grad_e)
                  + 2.0 * np.einsum("k,kap,kaq->pq", w * e, gmat, gmat))
    return cost, grad, hess


class Start(NamedTuple):
    """The normalised problem of a fit and the start it is normalised by: raw means m map to
    ``y = m0 @ m + b0``; `t0` is the reference temperature (None without temperature terms)."""

    prob: _Problem
    m0: np.ndarray
    b0: np.ndarray
    t0: float | None


def build_problem(per: StillPeriods, model: str, g: float, raw_units: str,
                  temperature: bool = False, gain_drift: bool = True) -> Start:
    """The normalised problem of `per` for `model`, with its start (M0, B0) and T0 (with
    `temperature`, offsets drift, and gains too unless `gain_drift` is False)."""
    means = per.mean
    m0, b0 = closed_form_start(means, "triangular" if model == "full" else model, g, raw_units)
    u_ref = None
    if model == "full":
        u_ref = POSE_VECTORS[per.pose]
        q = kabsch(means @ m0.T + b0, g * u_ref)
        m0, b0 = q @ m0, q @ b0
        check_labels(means @ m0.T + b0, u_ref, per.pose)
    y = means @ m0.T + b0
    std = np.where(np.isfinite(per.std), per.std, 0.0)
    var_raw = std**2 / np.maximum(per.n, 1)[:, None]
    var_y = np.einsum("ab,kb,cb->kac", m0, var_raw, m0)
    t0 = float(np.mean(per.temperature)) if temperature else None
    dtemp = (per.temperature - t0) / T_SCALE if temperature else None
    prob = _Problem(y, var_y, dtemp, u_ref, b0, g, _basis(model), model, gain_drift)
    return Start(prob, m0, b0, t0)
