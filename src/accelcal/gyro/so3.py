r"""Rotations for integrating rates: exponential map, right Jacobian, running products.

Body rates :math:`\omega_k` (rad/s) held over intervals :math:`\Delta t_k` turn the body by

.. math::

    R = \prod_k \exp([\phi_k]_\times), \qquad \phi_k = \omega_k \Delta t_k ,

(product in time order, each factor exact: Rodrigues' formula), so that a vector fixed in
the world, seen in body coordinates as :math:`u_0` at the start, is :math:`R^\top u_0` at
the end. A change :math:`d\phi_k` of one step moves the product by
:math:`dE_k = E_k [J_r(\phi_k)\, d\phi_k]_\times` with the right Jacobian of SO(3)
(Barfoot, *State Estimation for Robotics*, 2017, Eq. 7.77a; Sola et al., *A micro Lie
theory*, 2018, Eq. 143). Everything works on stacks of samples at once: products of tens
of thousands of rotations take a few batched 3x3 products per block of samples, not a
Python loop per sample.
"""

from __future__ import annotations

import numpy as np

__all__ = ["cumulative_product", "exp_so3", "integrate", "log_so3", "right_jacobian", "skew"]

_SMALL = 1e-4  # rad: below it the series are used (relative error < 1e-17)
_BLOCK = 64  # samples per block of the running product


def skew(v: np.ndarray) -> np.ndarray:
    """Cross-product matrices ``[v]x`` of vectors ((..., 3) -> (..., 3, 3))."""
    v = np.asarray(v, dtype=float)
    out = np.zeros((*v.shape[:-1], 3, 3))
    out[..., 0, 1], out[..., 0, 2] = -v[..., 2], v[..., 1]
    out[..., 1, 0], out[..., 1, 2] = v[..., 2], -v[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -v[..., 1], v[..., 0]
    return out


def _coefficients(phi: np.ndarray) -> tuple[np.ndarray, ...]:
    """theta^2, sin(theta)/theta, (1 - cos theta)/theta^2, (theta - sin theta)/theta^3."""
    t2 = np.einsum("...i,...i->...", phi, phi)
    t = np.sqrt(t2)
    small = t < _SMALL
    ts = np.where(small, 1.0, t)
    a = np.where(small, 1.0 - t2 / 6.0, np.sin(ts) / ts)
    b = np.where(small, 0.5 - t2 / 24.0, (1.0 - np.cos(ts)) / (ts * ts))
    c = np.where(small, 1.0 / 6.0 - t2 / 120.0, (ts - np.sin(ts)) / (ts * ts * ts))
    return t2, a, b, c


def exp_so3(phi: np.ndarray) -> np.ndarray:
    r"""Rotation matrices :math:`\exp([\phi]_\times)` ((..., 3) -> (..., 3, 3)), Rodrigues.

    Examples
    --------
    >>> r = exp_so3(np.array([0.0, 0.0, np.pi / 2]))
    >>> np.round(r @ [1.0, 0.0, 0.0], 12) + 0.0
    array([0., 1., 0.])
    """
    phi = np.asarray(phi, dtype=float)
    t2, a, b, _ = _coefficients(phi)
    # [phi]x^2 = phi phi^T - theta^2 I, so R = (1 - b theta^2) I + a [phi]x + b phi phi^T
    out = _outer_plus_skew(phi, b, a)
    diag = 1.0 - b * t2  # cos(theta)
    for i in range(3):
        out[..., i, i] += diag
    return out


def right_jacobian(phi: np.ndarray) -> np.ndarray:
    r"""Right Jacobians :math:`J_r(\phi) = I - \tfrac{1-\cos\theta}{\theta^2}[\phi]_\times
    + \tfrac{\theta-\sin\theta}{\theta^3}[\phi]_\times^2` ((..., 3) -> (..., 3, 3)):
    :math:`\exp([\phi + d\phi]_\times) \approx \exp([\phi]_\times)\exp([J_r d\phi]_\times)`.
    """
    phi = np.asarray(phi, dtype=float)
    t2, _, b, c = _coefficients(phi)
    out = _outer_plus_skew(phi, c, -b)
    diag = 1.0 - c * t2
    for i in range(3):
        out[..., i, i] += diag
    return out


def _outer_plus_skew(phi: np.ndarray, p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """p phi phi^T + q [phi]x for stacks of vectors and coefficients."""
    out = (p[..., None] * phi)[..., :, None] * phi[..., None, :]
    qv = q[..., None] * phi
    out[..., 0, 1] -= qv[..., 2]
    out[..., 0, 2] += qv[..., 1]
    out[..., 1, 0] += qv[..., 2]
    out[..., 1, 2] -= qv[..., 0]
    out[..., 2, 0] -= qv[..., 1]
    out[..., 2, 1] += qv[..., 0]
    return out


def log_so3(r: np.ndarray) -> np.ndarray:
    """Rotation vectors (axis times angle, rad) of rotation matrices ((..., 3, 3) -> (..., 3))."""
    r = np.asarray(r, dtype=float)
    cos = np.clip((np.einsum("...ii->...", r) - 1.0) / 2.0, -1.0, 1.0)
    v = np.stack([r[..., 2, 1] - r[..., 1, 2], r[..., 0, 2] - r[..., 2, 0],
                  r[..., 1, 0] - r[..., 0, 1]], axis=-1) / 2.0  # sin(theta) * axis
    sin = np.linalg.norm(v, axis=-1)
    theta = np.arctan2(sin, cos)  # accurate at small angles, where arccos is not
    near_pi = cos < -0.99
    out = v * np.where(sin > 1e-12, theta / np.where(sin > 1e-12, sin, 1.0), 1.0)[..., None]
    if np.any(near_pi):  # sin(theta) loses the axis there: take it from R + I
        rp = r[near_pi]  # (R + R^T) / 2 - cos I = (1 - cos) a a^T
        sym = (rp + np.swapaxes(rp, -1, -2)) / 2.0 - np.eye(3) * cos[near_pi][..., None, None]
        col = np.argmax(np.einsum("...ii->...i", sym), axis=-1)
        ax = np.take_along_axis(sym, col[..., None, None], axis=-1)[..., 0]
        ax /= np.linalg.norm(ax, axis=-1, keepdims=True)
        sign = np.where(np.einsum("...i,...i->...", ax, v[near_pi]) < 0, -1.0, 1.0)
        out[near_pi] = ax * (sign * theta[near_pi])[..., None]
    return out


def cumulative_product(e: np.ndarray) -> np.ndarray:
    """Running products ``G_k = E_0 @ E_1 @ ... @ E_k`` of a stack of 3x3 matrices ((n, 3, 3)).

    Blocked: the products within blocks of 64 run side by side over all blocks, the blocks'
    totals are accumulated the same way (recursively), then each block is carried by the
    product of the blocks before it, so the Python loop runs ~64 times per level whatever n.
    """
    e = np.asarray(e, dtype=float)
    n = e.shape[0]
    if n <= _BLOCK:
        out = e.copy()
        for k in range(1, n):
            out[k] = out[k - 1] @ out[k]
        return out
    nb = -(-n // _BLOCK)
    pad = np.broadcast_to(np.eye(3), (nb * _BLOCK - n, 3, 3))
    blocks = np.concatenate([e, pad]).reshape(nb, _BLOCK, 3, 3)
    for k in range(1, _BLOCK):
        blocks[:, k] = blocks[:, k - 1] @ blocks[:, k]
    carry = cumulative_product(blocks[:, -1])  # totals of blocks 0..j
    blocks[1:] = carry[:-1, None] @ blocks[1:]
    return blocks.reshape(nb * _BLOCK, 3, 3)[:n]


def integrate(rates: np.ndarray, dt: np.ndarray | float) -> np.ndarray:
    r"""The rotation that body rates turn: :math:`\prod_k \exp([\omega_k \Delta t_k]_\times)`.

    Parameters
    ----------
    rates : (n, 3) array, rad/s
        Body rates, each held over its interval.
    dt : float or (n,) array, s
        The intervals.

    Returns
    -------
    (3, 3) array
        `R`: a world-fixed vector seen as `u` in body coordinates at the start is
        ``R.T @ u`` at the end.

    Examples
    --------
    >>> w = np.tile([0.0, 0.0, np.pi / 2], (100, 1))  # a quarter turn about z in 1 s
    >>> np.round(integrate(w, 0.01).T @ [1.0, 0.0, 0.0], 12) + 0.0
    array([ 0., -1.,  0.])
    """
    rates = np.asarray(rates, dtype=float)
    phi = rates * np.asarray(dt, dtype=float).reshape(-1, 1)
    if phi.shape[0] == 0:
        return np.eye(3)
    return cumulative_product(exp_so3(phi))[-1]
