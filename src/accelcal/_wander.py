r"""A level that wanders or a sensor that turns: the evidence the still detector judges a
run of still blocks by.

Over minutes and hours the output of a sensor at rest wanders: its bias follows a random walk
(rate random walk, bias instability) on every axis, by a few mg over hours. A sensor that is
being turned slowly moves too, but its readings move *across* gravity (a turn changes the
direction of the specific force, not its size), while a wandering bias moves them along every
axis alike, gravity's included. `wandering` tells the two apart from the scatter of the
run's block means about their mean, less the part their white noise gives,

.. math::

    E = \frac{1}{N} \sum_k n_k (m_k - \bar m)(m_k - \bar m)^T - \frac{K - 1}{N}
        \operatorname{diag}(v),

(K blocks of :math:`n_k` samples, N samples, :math:`v_a` the median within-block variance
of axis a), split into its part along the run's direction of gravity :math:`u` (the mean
minus the sensor's centre, normalised), :math:`e_\parallel = u^T E u`, and the mean of its
two parts across it, :math:`e_\perp = (\operatorname{tr} E - e_\parallel) / 2`. A run
*wanders* when

1. it lasts `MIN_SECONDS` or more (a random walk needs time to show; a shorter run is judged
   as before, by the threshold alone);
2. its block means move beyond their white noise: :math:`\operatorname{tr} E` exceeds
   `MOVE_Z` standard errors of the white part's trace;
3. the move is as large along gravity as across it, within a factor `ISOTROPY`:
   :math:`1/c \le e_\perp / e_\parallel \le c` (both positive); and
4. it is slow: :math:`\operatorname{tr} E \le K_{max}^2 T / 2` (T the run's length, s),
   the scatter a rate random walk of :math:`K_{max}` = `MAX_WALK` (of gravity's size per
   sqrt(s)) gives on average over T: 4 to 8 times the 15-30 ug/sqrt(s) of MEMS
   accelerometers.

A random walk of the bias gives ratios from 0.2 to 8 (30 simulated 3-h rests at 100 Hz),
beyond 10 in 1.7 % of walks and beyond 30 in none of 2000 (three independent walks each); a
turn gives hundreds, and a turn of an uncalibrated sensor leaks into the direction along
gravity only by its offsets and gain errors (a few percent: ratios above 100). The rate
bound (4) keeps out turns of more than about a degree in an hour. A move along gravity alone
(lifted, lowered) is no wander either, nor a level that settles fast: PX4's sample log, a
drone set down after a flight, moves 2.5 mg in a minute, 4 times the scatter `MAX_WALK`
allows in that time (its piece is trimmed as any other). The white part is taken out first:
it is alike on every axis, and would make any run that barely moves look isotropic. Without
a physical unit the sensor's centre is not known before a fit; it is then taken from a
sphere through the still blocks' means when they spread over the sphere and lie on it (a
session of poses), else zero (signed counts at rest).
"""

from __future__ import annotations

import numpy as np

from ._kernel_path import kernels as _kernels
from ._units import convert

__all__ = ["ISOTROPY", "MAX_WALK", "MIN_SECONDS", "MOVE_Z", "centre_of", "wandering"]

ISOTROPY = 30.0  # e_across / e_along beyond this factor, either way: not a wander
MAX_WALK = 120e-6  # the fastest wander, as a rate random walk, gravity's size per sqrt(s)
MIN_SECONDS = 60.0  # the shortest range that can wander
MOVE_Z = 6.0  # standard errors of the white trace the block means must move beyond
_MAX_POINTS = 1 << 16  # block means the centre's sphere is fitted to, at most
_ON_SPHERE = 0.05  # largest rms distance of the means from the sphere, a fraction of its radius
_SPREAD = 0.05  # smallest variance of the directions, along any axis, for a sphere's centre
_STEP = 1 << 16  # blocks summed at a time


def centre_of(means: np.ndarray, still: np.ndarray, units: str) -> np.ndarray:
    """The sensor's centre in raw units ((3,)): zero in g or m/s^2 (offsets are a few
    percent of gravity); otherwise the centre of a sphere through the means of the still
    blocks (`means` (nb, 3), raw units, where `still`), when they spread over the sphere and
    lie on it (within `_ON_SPHERE` of its radius, rms: a cloud of means at one pose fits a
    small sphere of any centre), else zero."""
    zero = np.zeros(3)
    if convert("g", units) is not None:
        return zero
    rows = np.flatnonzero(still)
    x = np.asarray(means[rows[:: max(1, len(rows) // _MAX_POINTS)]], dtype=np.float64)
    x = x[np.all(np.isfinite(x), axis=1)]
    if len(x) < 8:
        return zero
    shift = x.mean(axis=0)  # fitted about the means' middle: counts of 2^15 square exactly
    y = x - shift
    a = np.column_stack([2.0 * y, np.ones(len(y))])
    sol, *_ = np.linalg.lstsq(a, np.sum(y * y, axis=1), rcond=None)
    c = sol[:3]
    r2 = sol[3] + c @ c
    if not (np.isfinite(r2) and r2 > 0.0):
        return zero
    r = np.sqrt(r2)
    d = (y - c) / r
    if np.linalg.eigvalsh(np.cov(d.T))[0] < _SPREAD:  # a cap or a plane: no centre
        return zero
    if np.sqrt(np.mean((np.linalg.norm(d, axis=1) - 1.0) ** 2)) > _ON_SPHERE:
        return zero  # a sphere through a cloud (a level that wanders at rest): no centre
    return c + shift


def wandering(b: dict[str, np.ndarray], pieces: np.ndarray, centre: np.ndarray
              ) -> np.ndarray:
    """Which block ranges `pieces` ((k, 2) [start, stop) into the table `b`) wander rather
    than turn (see the module's text); (k,) bool. Ranges of fewer than 3 blocks never do."""
    out = np.zeros(len(pieces), dtype=bool)
    lasts = b["t0"][pieces[:, 1] - 1] - b["t0"][pieces[:, 0]] if len(pieces) else np.zeros(0)
    live = np.flatnonzero((pieces[:, 1] - pieces[:, 0] >= 3) & (lasts >= MIN_SECONDS))
    if not len(live):
        return out
    lo = np.ascontiguousarray(pieces[live, 0], dtype=np.int64)
    hi = np.ascontiguousarray(pieces[live, 1], dtype=np.int64)
    s, mean, samples = _scatter(b, lo, hi)
    v = np.empty((len(live), 3))
    _kernels.range_median(np.ascontiguousarray(b["m2"], dtype=np.float32),
                          np.ascontiguousarray(b["n"], dtype=np.int32), lo, hi, len(live), v)
    blocks = (hi - lo).astype(np.float64)
    white = v * ((blocks - 1.0) / samples)[:, None]  # (k, 3): the white part's diagonal
    excess = s - white[:, :, None] * np.eye(3)
    trace = np.trace(excess, axis1=1, axis2=2)
    moves = trace > white.sum(axis=1) * MOVE_Z * np.sqrt(2.0 / (3.0 * (blocks - 1.0)))
    u = mean - centre
    along = np.einsum("ka,kab,kb->k", u, excess, u) / np.einsum("ka,ka->k", u, u)
    across = 0.5 * (trace - along)
    slow = trace <= (MAX_WALK * np.linalg.norm(u, axis=1)) ** 2 * lasts[live] / 2.0
    with np.errstate(divide="ignore", invalid="ignore"):
        alike = ((along > 0) & (across > 0) & (across <= ISOTROPY * along)
                 & (along <= ISOTROPY * across))
    out[live] = moves & alike & slow & np.isfinite(trace)
    return out


def _scatter(b: dict[str, np.ndarray], lo: np.ndarray, hi: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per range: the sample-weighted scatter of its block means about their mean ((k, 3,
    3)), that mean ((k, 3)) and its samples ((k,)); summed about each range's first block
    mean, `_STEP` blocks at a time (memory bounded however long a range)."""
    k = len(lo)
    lens = hi - lo
    starts = np.cumsum(lens) - lens
    ref = np.asarray(b["mean"][lo], dtype=np.float64)
    sums = np.zeros((10, k))  # n, n d (3), n d_a d_c (6) about the reference
    pairs = [(a, c) for a in range(3) for c in range(a, 3)]
    total = int(lens.sum())
    for a0 in range(0, total, _STEP):
        pos = np.arange(a0, min(a0 + _STEP, total))
        piece = np.searchsorted(starts, pos, side="right") - 1
        rows = lo[piece] + (pos - starts[piece])
        d = np.asarray(b["mean"][rows], dtype=np.float64) - ref[piece]
        n = np.asarray(b["n"][rows], dtype=np.float64)
        sums[0] += np.bincount(piece, n, minlength=k)
        for a in range(3):
            sums[1 + a] += np.bincount(piece, n * d[:, a], minlength=k)
        for e, (a, c) in enumerate(pairs):
            sums[4 + e] += np.bincount(piece, n * d[:, a] * d[:, c], minlength=k)
    samples = sums[0]
    shift = sums[1:4].T / samples[:, None]
    s = np.empty((k, 3, 3))
    for e, (a, c) in enumerate(pairs):
        s[:, a, c] = s[:, c, a] = sums[4 + e] / samples - shift[:, a] * shift[:, c]
    return s, ref + shift, samples
