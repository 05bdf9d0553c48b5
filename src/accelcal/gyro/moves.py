r"""Moves between still periods: what the gyroscope must explain, and its derivatives.

Between the end of still period `i` and the start of period `i + 1` the calibrated rates
:math:`\omega_k = M_g (\rho_k - c)` (:math:`\rho_k` the raw rate of interval `k`, the mean of
its two samples; `c` the raw zero-rate reading) turn the body by
:math:`R_i = \prod_k \exp([\omega_k \Delta t_k]_\times)`, and gravity, fixed in the world,
must go from the accelerometer's direction :math:`u_i` to :math:`u_{i+1}`:

.. math::

    v_i = R_i^\top u_i \overset{!}{=} u_{i+1}, \qquad
    r_i = \begin{pmatrix} a_i^\top v_i \\ b_i^\top v_i \end{pmatrix}

with :math:`(a_i, b_i)` an orthonormal basis of the plane normal to :math:`u_{i+1}` (so
:math:`|r_i|` is the sine of the angle left). With :math:`G_k` the running product of all
moves' steps, :math:`R_i = G_{s-1}^\top G_{e-1}`, and by the chain rule along the product
(`accelcal.gyro.so3`) a change of the parameters moves :math:`v_i` by

.. math::

    dv_i = R_i^\top [u_i]_\times\, G_{s-1}^\top \sum_k G_k J_r(\phi_k) \Delta t_k
           \big(dM_g (\rho_k - c) - M_g\, dc\big).

The integration runs from the last sample of one still period to the first of the next
(as imu_tk does). Starting further inside the periods would also take in rotation that
the detector left in their tails (in simulation that removes a gain bias of ~0.005 %,
0.3 sigma), but on the real Xsens session it adds the bias's drift over the still time:
the per-move residual grows from 0.51 to 0.54 deg with 0.25 s inside, 1.2 deg from the
periods' middles.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import so3

__all__ = ["Moves", "build_moves", "still_rates"]

_GAP_FACTOR = 3.0  # an interval this many median intervals long is a gap in the time stamps


@dataclass(frozen=True, eq=False)
class Moves:
    """The moves of a session, as clean arrays (the fitter's kernel input).

    Attributes
    ----------
    rho : (N, 3) array, raw units
        Raw rate of every interval of every move (mean of the interval's two samples).
    dt : (N,) array, s
    seg : (m + 1,) int array
        Move `i` is intervals ``seg[i]:seg[i + 1]``.
    u0, u1 : (m, 3) arrays
        Gravity direction before and after each move (calibrated accelerometer, unit).
    basis : (m, 2, 3) array
        Orthonormal basis of the plane normal to `u1`.
    var_u : (m,) array, rad^2
        Variance of each residual component from the accelerometer means' noise.
    sum_dt2 : (m,) array, s^2
        Sum of squared intervals (the gyro noise's variance per raw unit^2 of noise).
    ranges : (m, 2) int array
        Sample ranges ``[start, stop)`` of the moves in the recording.
    skipped : int
        Moves left out for a gap in the time stamps.
    """

    rho: np.ndarray
    dt: np.ndarray
    seg: np.ndarray
    u0: np.ndarray
    u1: np.ndarray
    basis: np.ndarray
    var_u: np.ndarray
    sum_dt2: np.ndarray
    ranges: np.ndarray
    skipped: int = 0

    def __len__(self) -> int:
        return int(self.u0.shape[0])

    def subset(self, idx: np.ndarray) -> Moves:
        """The moves `idx` (an index array) alone."""
        idx = np.asarray(idx, dtype=np.int64)
        lengths = self.seg[idx + 1] - self.seg[idx]
        k = np.concatenate([np.arange(self.seg[i], self.seg[i + 1]) for i in idx]) \
            if len(idx) else np.zeros(0, np.int64)
        return Moves(rho=self.rho[k], dt=self.dt[k],
                     seg=np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64),
                     u0=self.u0[idx], u1=self.u1[idx], basis=self.basis[idx],
                     var_u=self.var_u[idx], sum_dt2=self.sum_dt2[idx], ranges=self.ranges[idx])

    def scaled(self, scales: np.ndarray) -> Moves:
        """All moves once per scale, with their intervals multiplied by the scale (the
        angles of `scaled(s)` at matrix A are those of the moves at ``s * A``): one pass
        of the integrator evaluates a whole grid of scales."""
        k = len(scales)
        m = len(self)
        lengths = np.tile(np.diff(self.seg), k)
        rep = (lambda a: np.concatenate([a] * k))  # noqa: E731
        return Moves(rho=rep(self.rho), dt=np.concatenate([self.dt * s for s in scales]),
                     seg=np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64),
                     u0=rep(self.u0), u1=rep(self.u1), basis=rep(self.basis),
                     var_u=rep(self.var_u), sum_dt2=rep(self.sum_dt2),
                     ranges=rep(self.ranges) if m else self.ranges)

    def rates(self, mg: np.ndarray, c: np.ndarray) -> np.ndarray:
        """Calibrated rates of every interval ((N, 3), output units)."""
        return _times(self.rho - c, mg)

    def rotations(self, mg: np.ndarray, c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Each move's rotation R_i ((m, 3, 3)) and the running products G ((N, 3, 3))."""
        phi = self.rates(mg, c) * self.dt[:, None]
        g = so3.cumulative_product(so3.exp_so3(phi))
        before = self._before(g)
        return np.swapaxes(before, 1, 2) @ g[self.seg[1:] - 1], g

    def _before(self, g: np.ndarray) -> np.ndarray:
        """G_{s-1} of each move (the identity before the first)."""
        s = self.seg[:-1]
        out = g[np.maximum(s - 1, 0)].copy()
        out[s == 0] = np.eye(3)
        return out

    def residual(self, mg: np.ndarray, c: np.ndarray) -> np.ndarray:
        """Tangent residuals ((m, 2), radians to first order)."""
        r, _ = self.rotations(mg, c)
        v = np.einsum("mba,mb->ma", r, self.u0)  # R^T u0
        return np.einsum("mka,ma->mk", self.basis, v)

    def angles(self, mg: np.ndarray, c: np.ndarray) -> np.ndarray:
        """Angle between the carried and the seen gravity direction per move, radians."""
        r, _ = self.rotations(mg, c)
        v = np.einsum("mba,mb->ma", r, self.u0)
        cross = np.linalg.norm(np.cross(v, self.u1), axis=1)
        return np.arctan2(cross, np.einsum("ma,ma->m", v, self.u1))

    def jacobian(self, mg: np.ndarray, c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Residuals ((m, 2)) and their derivatives ((m, 2, 12): the 9 entries of `mg` row
        by row, then the 3 of `c`), analytic (module docstring)."""
        rho_c = self.rho - c
        phi = _times(rho_c, mg) * self.dt[:, None]
        g = so3.cumulative_product(so3.exp_so3(phi))
        before = self._before(g)
        rot = np.swapaxes(before, 1, 2) @ g[self.seg[1:] - 1]
        v = np.einsum("mba,mb->ma", rot, self.u0)
        res = np.einsum("mka,ma->mk", self.basis, v)
        bk = (g @ so3.right_jacobian(phi)) * self.dt[:, None, None]  # (N, 3, 3)
        starts = self.seg[:-1]
        t = np.add.reduceat(bk[:, :, :, None] * rho_c[:, None, None, :], starts, axis=0)
        s = np.add.reduceat(bk, starts, axis=0)
        lead = self.basis @ np.swapaxes(rot, 1, 2) @ so3.skew(self.u0) @ np.swapaxes(
            before, 1, 2)  # (m, 2, 3)
        j_m = np.einsum("mkp,mpij->mkij", lead, t).reshape(len(self), 2, 9)
        j_c = -(lead @ s @ mg)
        return res, np.concatenate([j_m, j_c], axis=2)

    def turned(self, mg: np.ndarray, c: np.ndarray) -> np.ndarray:
        """Angle turned about each calibrated axis over all moves (sum |w| dt), radians."""
        return np.abs(self.rates(mg, c) * self.dt[:, None]).sum(axis=0)


def _times(x: np.ndarray, m: np.ndarray) -> np.ndarray:
    """``x @ m.T`` for a tall (N, 3) array, as three scaled columns (faster than matmul's
    generic loop on such shapes)."""
    return x[:, :1] * m[:, 0] + x[:, 1:2] * m[:, 1] + x[:, 2:] * m[:, 2]


def _interval_stats(x: np.ndarray, start: np.ndarray, stop: np.ndarray):
    """Per range [start, stop) of the rows of `x`: count, mean and variance (cumulative
    sums about a reference, so large raw offsets cost no digits)."""
    ref = np.median(x[:: max(1, len(x) // 4096)], axis=0)
    y = x - ref
    cs = np.concatenate([np.zeros((1, 3)), np.cumsum(y, axis=0)])
    cs2 = np.concatenate([np.zeros((1, 3)), np.cumsum(y * y, axis=0)])
    n = (stop - start).astype(float)[:, None]
    s1 = cs[stop] - cs[start]
    s2 = cs2[stop] - cs2[start]
    mean = s1 / n
    var = np.maximum(s2 / n - mean * mean, 0.0) * n / np.maximum(n - 1.0, 1.0)
    return n[:, 0], mean + ref, var


def still_rates(gyro: np.ndarray, start: np.ndarray, stop: np.ndarray):
    """The gyroscope's zero-rate reading from still periods, raw units.

    Returns
    -------
    c : (3,) array
        Mean over the periods weighted by their sample counts over their variances.
    sigma : (3,) array
        Its 1-sigma: from the samples' noise, widened by the scatter of the periods'
        means about it when that is larger than the noise explains (bias instability).
    noise : (3,) array
        Per-sample standard deviation of the rate at rest (pooled over the periods).
    means : (k, 3) array
        Each period's mean.
    """
    n, mean, var = _interval_stats(gyro, start, stop)
    pooled = np.sum(var * (n[:, None] - 1), axis=0) / max(float(np.sum(n - 1)), 1.0)
    floor = np.maximum(pooled, 1e-30) * 1e-6
    w = n[:, None] / np.maximum(var, floor)
    c = np.sum(w * mean, axis=0) / np.sum(w, axis=0)
    sigma2 = 1.0 / np.sum(w, axis=0)
    k = len(n)
    if k > 1:
        chi2 = np.sum(w * (mean - c) ** 2, axis=0) / (k - 1)
        sigma2 = sigma2 * np.maximum(chi2, 1.0)
    return c, np.sqrt(sigma2), np.sqrt(pooled), mean


def _tangent_basis(u: np.ndarray) -> np.ndarray:
    """(m, 2, 3): two unit vectors normal to each unit vector of `u` and to each other."""
    pick = np.where(np.abs(u[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    a = np.cross(u, pick)
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    b = np.cross(u, a)
    return np.stack([a, b], axis=1)


def build_moves(gyro: np.ndarray, time: np.ndarray, start: np.ndarray, stop: np.ndarray,
                u: np.ndarray, var_u: np.ndarray) -> Moves:
    """The moves between consecutive still periods (clean inputs, checked by the caller).

    Parameters
    ----------
    gyro : (n, 3) array, raw units
    time : (n,) array, s, increasing
    start, stop : (k,) int arrays
        Still periods ``[start, stop)``, in time order, not overlapping.
    u : (k, 3) array
        Calibrated gravity direction of each period (unit vectors).
    var_u : (k,) array, rad^2
        Variance of one tangent component of each `u`.
    """
    dt_all = np.diff(time)
    gap = _GAP_FACTOR * float(np.median(dt_all)) if len(dt_all) else np.inf
    a = stop[:-1] - 1  # last still sample of period i
    b = start[1:]  # first still sample of period i + 1
    keep = np.array([not np.any(dt_all[i:j] > gap) for i, j in zip(a, b, strict=True)],
                    dtype=bool)
    idx = np.flatnonzero(keep)
    lengths = (b - a)[idx]
    seg = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)
    k = np.concatenate([np.arange(a[i], b[i]) for i in idx]) if len(idx) else \
        np.zeros(0, np.int64)
    gyro = np.asarray(gyro, dtype=np.float64)
    rho = 0.5 * (gyro[k] + gyro[k + 1]) if len(k) else np.zeros((0, 3))
    dt = dt_all[k]
    sum_dt2 = np.add.reduceat(dt * dt, seg[:-1]) if len(idx) else np.zeros(0)
    return Moves(rho=rho, dt=dt, seg=seg, u0=u[idx], u1=u[idx + 1],
                 basis=_tangent_basis(u[idx + 1]), var_u=var_u[idx] + var_u[idx + 1],
                 sum_dt2=sum_dt2, ranges=np.column_stack([a[idx], b[idx] + 1]),
                 skipped=int(len(a) - len(idx)))


def still_regression(gyro: np.ndarray, start: np.ndarray, stop: np.ndarray,
                     force: np.ndarray):
    """The zero-rate reading and its g-sensitivity from still periods in many orientations.

    Each period's mean raw rate is :math:`c + K f_i` (`f_i` its specific force in g, from
    the calibrated accelerometer): weighted least squares per gyro axis (weights: samples
    over variance), the covariance widened by the residual scatter when it exceeds the
    noise.

    Returns
    -------
    c, sigma_c : (3,) arrays, raw units
    k, sigma_k : (3, 3) arrays, raw units per g (row: gyro axis, column: force axis)
    """
    n, mean, var = _interval_stats(gyro, start, stop)
    pooled = np.sum(var * (n[:, None] - 1), axis=0) / max(float(np.sum(n - 1)), 1.0)
    w = n[:, None] / np.maximum(var, np.maximum(pooled, 1e-30) * 1e-6)
    x = np.column_stack([np.ones(len(n)), force])
    coef, sd = np.empty((4, 3)), np.empty((4, 3))
    dof = max(len(n) - 4, 1)
    for a in range(3):
        sw = np.sqrt(w[:, a])
        sol, *_ = np.linalg.lstsq(x * sw[:, None], mean[:, a] * sw, rcond=None)
        chi2 = float(np.sum(((x @ sol - mean[:, a]) * sw) ** 2)) / dof
        cov = np.linalg.inv((x * w[:, a, None]).T @ x) * max(chi2, 1.0)
        coef[:, a], sd[:, a] = sol, np.sqrt(np.diag(cov))
    return coef[0], sd[0], coef[1:].T, sd[1:].T
