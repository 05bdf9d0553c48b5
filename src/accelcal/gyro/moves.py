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
(as imu_tk does), after the periods are trimmed where the gyroscope already turns
(`quiet_ranges`: the slow start and stop of a hand's turn, which an accelerometer's
detector takes for rest). The residuals of consecutive moves share the direction of the
still period between them, and each carries the gyroscope's noise over its move: their
covariance (`Moves.covariance`) is block tridiagonal, and the fit whitens them with it
(generalised least squares), which brings it to the Cramér-Rao bound
(`accelcal.bounds.gyro_cramer_rao_bound`); weighting each move on its own leaves 0.6 of
the bound's efficiency on the gains when the accelerometer's noise dominates.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import so3

__all__ = ["Moves", "build_moves", "interval_stats", "quiet_ranges", "still_rates"]

_GAP_FACTOR = 3.0  # an interval this many median intervals long is a gap in the time stamps
_QUIET_SECONDS = 0.1  # the gyroscope's rate is judged over this long
_QUIET_Z = 4.0  # ... and turns when it stands this many standard deviations from rest
_QUIET_LEVEL = 2.0  # ... or this many times the period's own median level (a hand's tremor)
_QUIET_MAX_SHARE = 1.0 / 3.0  # never more of a period is trimmed off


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
    var_end : (m,) array, rad^2
        The part of `var_u` from the direction after the move (`u1`): the next move starts
        from the same still period, so its residual shares that error.
    chained : (m,) bool array
        Whether the move starts from the still period the previous one ended in (False for
        the first, and after a move left out).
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
    var_end: np.ndarray | None = None
    chained: np.ndarray | None = None

    def __len__(self) -> int:
        return int(self.u0.shape[0])

    def subset(self, idx: np.ndarray) -> Moves:
        """The moves `idx` (an index array) alone."""
        idx = np.asarray(idx, dtype=np.int64)
        lengths = self.seg[idx + 1] - self.seg[idx]
        k = np.concatenate([np.arange(self.seg[i], self.seg[i + 1]) for i in idx]) \
            if len(idx) else np.zeros(0, np.int64)
        chained = None
        if self.chained is not None:  # a move stays chained only beside its predecessor
            chained = self.chained[idx] & np.concatenate([[False], np.diff(idx) == 1])
        return Moves(rho=self.rho[k], dt=self.dt[k],
                     seg=np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64),
                     u0=self.u0[idx], u1=self.u1[idx], basis=self.basis[idx],
                     var_u=self.var_u[idx], sum_dt2=self.sum_dt2[idx], ranges=self.ranges[idx],
                     var_end=None if self.var_end is None else self.var_end[idx],
                     chained=chained)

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

    def _chain(self, mg: np.ndarray, c: np.ndarray) -> tuple[np.ndarray, ...]:
        """The integration's parts at (mg, c): raw rates less `c`, the moves' rotations,
        the residuals, each interval's ``G_k J_r(phi_k) dt_k`` and each move's lead factor
        (module docstring)."""
        rho_c = self.rho - c
        phi = _times(rho_c, mg) * self.dt[:, None]
        g = so3.cumulative_product(so3.exp_so3(phi))
        before = self._before(g)
        rot = np.swapaxes(before, 1, 2) @ g[self.seg[1:] - 1]
        v = np.einsum("mba,mb->ma", rot, self.u0)
        res = np.einsum("mka,ma->mk", self.basis, v)
        bk = (g @ so3.right_jacobian(phi)) * self.dt[:, None, None]  # (N, 3, 3)
        lead = self.basis @ np.swapaxes(rot, 1, 2) @ so3.skew(self.u0) @ np.swapaxes(
            before, 1, 2)  # (m, 2, 3)
        return rho_c, rot, res, bk, lead

    def jacobian(self, mg: np.ndarray, c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Residuals ((m, 2)) and their derivatives ((m, 2, 12): the 9 entries of `mg` row
        by row, then the 3 of `c`), analytic (module docstring)."""
        rho_c, _, res, bk, lead = self._chain(mg, c)
        starts = self.seg[:-1]
        t = np.add.reduceat(bk[:, :, :, None] * rho_c[:, None, None, :], starts, axis=0)
        s = np.add.reduceat(bk, starts, axis=0)
        j_m = np.einsum("mkp,mpij->mkij", lead, t).reshape(len(self), 2, 9)
        j_c = -(lead @ s @ mg)
        return res, np.concatenate([j_m, j_c], axis=2)

    def covariance(self, mg: np.ndarray, c: np.ndarray, noise: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
        r"""The covariance of the residuals from the sensors' white noise, to first order:
        per move its (2, 2) block, and between each move and the one before it the (2, 2)
        block they share (zero where a move is not chained to its predecessor).

        The gyroscope's noise `noise` (raw units per sample, per axis) enters a move through
        every sample it integrates (each interval's rate is the mean of two samples:
        :math:`\delta r = \sum_j L G_j J_r \Delta t\, M_g (n_j + n_{j+1}) / 2`); the
        accelerometer's through the directions at its ends (`var_u`), the end's shared with
        the next move: :math:`\mathrm{cov}(r_i, r_{i+1}) = -\sigma^2_{u,i+1}\,
        B_i R_{i+1} B_{i+1}^\top` (`B` the tangent bases, `R` the rotation of move i + 1).

        Returns
        -------
        diag : (m, 2, 2) array, rad^2
        lower : (m, 2, 2) array, rad^2
            ``lower[i]`` is cov(r_i, r_{i-1}) (``lower[0]`` zero).
        """
        _, rot, _, bk, lead = self._chain(mg, c)
        m = len(self)
        d = np.einsum("nab,bc->nac", bk, mg) * np.asarray(noise, float)[None, None, :]
        move = np.repeat(np.arange(m), np.diff(self.seg))
        e = np.einsum("nka,nab->nkb", lead[move], d)  # (N, 2, 3): per interval
        # per sample: the mean of the two intervals it enters (none past a move's ends)
        first = np.zeros(len(move), bool)
        first[self.seg[:-1]] = True
        prev = np.where(first[:, None, None], 0.0, np.roll(e, 1, axis=0))
        per_sample = 0.5 * (e + prev)  # sample at each interval's start
        diag = np.zeros((m, 2, 2))
        np.add.at(diag, move, np.einsum("nka,nla->nkl", per_sample, per_sample))
        last = 0.5 * e[self.seg[1:] - 1]  # each move's last sample
        diag += np.einsum("mka,mla->mkl", last, last)
        diag += self.var_u[:, None, None] * np.eye(2)
        lower = np.zeros((m, 2, 2))
        if m > 1 and self.var_end is not None and self.chained is not None:
            cross = -self.var_end[:-1, None, None] * (
                self.basis[:-1] @ rot[1:] @ np.swapaxes(self.basis[1:], 1, 2))  # cov(r_i, r_i+1)
            lower[1:] = np.where(self.chained[1:, None, None], np.swapaxes(cross, 1, 2), 0.0)
        return diag, lower

    def turned(self, mg: np.ndarray, c: np.ndarray) -> np.ndarray:
        """Angle turned about each calibrated axis over all moves (sum |w| dt), radians."""
        return np.abs(self.rates(mg, c) * self.dt[:, None]).sum(axis=0)


def _times(x: np.ndarray, m: np.ndarray) -> np.ndarray:
    """``x @ m.T`` for a tall (N, 3) array, as three scaled columns (faster than matmul's
    generic loop on such shapes)."""
    return x[:, :1] * m[:, 0] + x[:, 1:2] * m[:, 1] + x[:, 2:] * m[:, 2]


def interval_stats(x: np.ndarray, start: np.ndarray, stop: np.ndarray):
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
    n, mean, var = interval_stats(gyro, start, stop)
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
                 skipped=int(len(a) - len(idx)), var_end=var_u[idx + 1],
                 chained=np.concatenate([[False], np.diff(idx) == 1]))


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
    n, mean, var = interval_stats(gyro, start, stop)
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


def quiet_ranges(gyro: np.ndarray, fs: float, start: np.ndarray, stop: np.ndarray,
                 c: np.ndarray, noise: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The still periods ``[start, stop)`` without the ends where the gyroscope already
    turns.

    An accelerometer's still detector cannot see the first and last fraction of a degree
    of a turn that starts and stops slowly (a hand's motion), and a move integrated from the
    period's last sample misses that rotation while the period's mean direction leaves it
    out too: on a 2-s turn whose rate rises as sin^2, a quarter second swallowed is 1 degree
    unaccounted for. The gyroscope sees such motion at once: over 0.1 s its rate stands far
    beyond its noise. Each end of a period is trimmed while the rate over the 0.1 s up to
    it (inside the period: its end looks back, its start ahead) exceeds ``4 sigma /
    sqrt(w)`` from the zero-rate reading `c` on some axis, and twice the period's own median
    level (so that a hand's tremor is not taken for the move); at most a third of a period
    is trimmed.

    Parameters
    ----------
    gyro : (n, 3) array, raw units
    fs : float
        Sample rate, Hz.
    start, stop : (k,) int arrays
        Still periods, in time order.
    c, noise : (3,) arrays, raw units
        The zero-rate reading and the noise per sample at rest.

    Returns
    -------
    start, stop : (k,) int arrays
    """
    new_start, new_stop = start.copy(), stop.copy()
    for i, (a, b) in enumerate(zip(start, stop, strict=True)):
        w = min(max(3, round(_QUIET_SECONDS * fs)), max((b - a) // 3, 1))
        if b - a < 2 * w:
            continue
        dev = (np.asarray(gyro[a:b], float) - c) / np.maximum(noise, 1e-300)
        cs = np.concatenate([np.zeros((1, 3)), np.cumsum(dev, axis=0)])
        # the mean rate of the w samples ending at each sample (looking back) and starting
        # at it (looking ahead), in standard deviations of such a mean
        back = np.max(np.abs(cs[w:] - cs[:-w]), axis=1) / np.sqrt(w)  # ends at w-1 .. n-1
        thr = max(_QUIET_Z, _QUIET_LEVEL * float(np.median(back)))
        limit = int((b - a) * _QUIET_MAX_SHARE)
        tail = _run_length(back[::-1] > thr)  # windows ending at the last samples
        head = _run_length(back > thr)  # windows starting at the first samples
        cut_b = min(tail, limit)
        cut_a = min(head, limit)
        if cut_a + cut_b < b - a - w:
            new_start[i], new_stop[i] = a + cut_a, b - cut_b
    return new_start, new_stop


def _run_length(flags: np.ndarray) -> int:
    """How many of the first `flags` are True in a row."""
    off = np.flatnonzero(~flags)
    return int(off[0]) if len(off) else len(flags)
