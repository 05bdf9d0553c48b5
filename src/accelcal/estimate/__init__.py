r"""One estimation core for every sensor.

A sensor is its model, nothing more:

- **parameters** θ, in its **gauge**: the parametrisation that fixes what its data cannot
  see (the accelerometer's upper-triangular matrix fixes the rotation that gravity's norm
  is blind to; a lone magnetometer's symmetric soft-iron matrix does the same);
- **residual(θ)** and its **Jacobian**: ``problem.residual(theta) -> (r, J)``;
- the residuals' **noise**: their covariance from the sensor's own noise,
  ``problem.noise(theta)``, diagonal (`DiagonalNoise`) or block tridiagonal
  (`BandedNoise`, residuals that share an observation);
- the Jacobian **without units**, ``problem.unit_free(theta, J)`` (residuals relative to
  their nominal size, parameters relative), for the geometry's verdict.

Everything else is here, once: the robust least-squares driver (`least_squares`:
Levenberg-Marquardt, cached Jacobian, Huber or Cauchy with its knee at `HUBER_SCALE`
whitened residuals), the extra scatter the noise does not explain (`extra_scatter`, its
rule in `accelcal.estimate._noise`) and the loop that settles it (`settle_scatter`), the
covariance from the Gauss-Newton information (`covariance`) and its propagation to derived
quantities (`propagate`), and each parameter's dilution of precision with the
identifiability verdict (`identifiability`, an `Identifiability` record with the limits
`DOP_WEAK`, `DOP_GEOMETRY`, `DOP_REFUSED`). `estimate` puts them together for a sensor that
needs nothing else; the accelerometer (`accelcal.fit`), the gyroscope (`accelcal.gyro.fit`)
and the magnetometer (`accelcal.mag.fit`) call the same pieces with their own starting
scatter and tolerance.

Examples
--------
A circle through noisy points: three parameters, no gauge, independent residuals.

>>> import numpy as np
>>> from accelcal.estimate import DiagonalNoise, estimate
>>> rng = np.random.default_rng(0)
>>> a = rng.uniform(0.0, 2.0 * np.pi, 60)
>>> pts = np.c_[1 + 3 * np.cos(a), 2 + 3 * np.sin(a)] + rng.normal(0.0, 0.01, (60, 2))
>>> class Circle:
...     names = ("c_x", "c_y", "R")
...     def residual(self, t):
...         d = pts - t[:2]
...         rho = np.linalg.norm(d, axis=1)
...         return rho - t[2], np.c_[-d / rho[:, None], -np.ones(len(d))]
...     def noise(self, t):
...         return DiagonalNoise(np.full(len(pts), 0.01**2))
...     def unit_free(self, t, jac):
...         return jac * np.array([1.0, 1.0, t[2]]) / t[2]
>>> est = estimate(Circle(), np.array([0.5, 1.5, 2.0]))
>>> np.round(est.theta, 2)
array([1., 2., 3.])
>>> est.identifiability.by_geometry, bool(np.all(np.sqrt(np.diag(est.covariance)) < 0.003))
(True, True)

Points on an arc of 20 degrees leave the centre along the arc's axis nearly free:

>>> pts = np.c_[1 + 3 * np.cos(a / 18), 2 + 3 * np.sin(a / 18)]
>>> est = estimate(Circle(), np.array([1.2, 2.1, 3.1]))
>>> est.identifiability.by_geometry
False
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from ._covariance import covariance, propagate
from ._identify import (
    DOP_GEOMETRY,
    DOP_REFUSED,
    DOP_WEAK,
    Identifiability,
    Level,
    dilution,
    identifiability,
)
from ._lsq import HUBER_SCALE, LsqFit, Settled, least_squares, settle_scatter
from ._noise import CHI2_1_MEDIAN, BandedNoise, DiagonalNoise, Whitener, extra_scatter

__all__ = [
    "CHI2_1_MEDIAN",
    "DOP_GEOMETRY",
    "DOP_REFUSED",
    "DOP_WEAK",
    "HUBER_SCALE",
    "BandedNoise",
    "DiagonalNoise",
    "Estimate",
    "Identifiability",
    "Level",
    "LsqFit",
    "Problem",
    "Settled",
    "Whitener",
    "covariance",
    "dilution",
    "estimate",
    "extra_scatter",
    "identifiability",
    "least_squares",
    "propagate",
    "settle_scatter",
]


class Problem(Protocol):
    """What a sensor gives the core (the module's docstring)."""

    names: tuple[str, ...]

    def residual(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Residuals (m,) and their Jacobian (m, p) at `theta`."""

    def noise(self, theta: np.ndarray) -> DiagonalNoise | BandedNoise:
        """The residuals' covariance from the sensor's noise at `theta`."""

    def unit_free(self, theta: np.ndarray, jac: np.ndarray) -> np.ndarray:
        """`jac` with residuals and parameters free of units (for the dilution)."""


@dataclass(frozen=True, eq=False)
class Estimate:
    """A fitted problem.

    Attributes
    ----------
    theta : (p,) array
    covariance : (p, p) array
        From the Gauss-Newton information, scaled by the residual variance.
    tau2 : float
        Extra scatter per residual beyond the noise, the residuals' units squared.
    z : (m,) array
        Whitened residuals at `theta`.
    nfev : int
    converged : bool
    identifiability : Identifiability
    """

    theta: np.ndarray
    covariance: np.ndarray
    tau2: float
    z: np.ndarray
    nfev: int
    converged: bool
    identifiability: Identifiability


def _whitened(problem: Problem, noise: DiagonalNoise | BandedNoise, tau2: float):
    """``theta -> (z, Jz)``: the problem's residuals whitened by `noise` + `tau2`."""
    if isinstance(noise, DiagonalNoise):
        sw = np.sqrt(noise.weights(tau2, 1e-300))

        def white(x):
            return x * (sw[:, None] if x.ndim == 2 else sw)
    else:
        white = noise.whitener(tau2)

    def evaluate(theta):
        r, j = problem.residual(theta)
        return white(r), white(j)

    return evaluate


def estimate(problem: Problem, theta0: np.ndarray, *, loss: str = "huber",
             rounds: int = 4) -> Estimate:
    """Fit `problem` from `theta0`: whitened robust least squares, the extra scatter
    settled (to 10 % of its root), the covariance and the identifiability verdict.

    Parameters
    ----------
    problem : Problem
    theta0 : (p,) array
        The start, near enough for Levenberg-Marquardt.
    loss : {"huber", "cauchy", "soft_l1", "linear"}
    rounds : int
        At most this many fits while the scatter settles.

    Returns
    -------
    Estimate
    """
    p = len(theta0)

    def step(theta, tau2):
        fit = least_squares(_whitened(problem, problem.noise(theta), tau2), theta, loss=loss)
        r, _ = problem.residual(fit.x)
        return fit.x, fit, extra_scatter(r, problem.noise(fit.x), p)

    def settled(old, new, _theta):
        return abs(np.sqrt(new) - np.sqrt(old)) <= 0.1 * np.sqrt(new)

    done = settle_scatter(step, np.asarray(theta0, float), 0.0, settled, rounds=rounds)
    theta = done.state
    z, jz = _whitened(problem, problem.noise(theta), done.tau2)(theta)
    _, jac = problem.residual(theta)
    verdict = identifiability(problem.names, problem.unit_free(theta, jac), len(z))
    return Estimate(theta, covariance(jz, z, p), done.tau2, z, done.nfev, done.converged,
                    verdict)
