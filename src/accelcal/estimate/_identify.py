r"""Identifiability, numerically: the dilution of precision of every parameter.

For a unit-free Jacobian :math:`J` ((m, p): residuals in units of their scale, parameters
relative) of n observations, the normal matrix per observation is
:math:`N = J^\top J / n`, and a parameter's dilution of precision is
:math:`\sqrt{(N^{-1})_{jj}}`: its 1-sigma error per unit of residual noise, with every
other parameter free, over one observation's worth of information. It is the geometry's
verdict, the same whatever the noise: 1-3 is good; over `DOP_WEAK` the parameter is weakly
determined; up to `DOP_GEOMETRY` the observations' geometry determines it; beyond
`DOP_REFUSED` nothing determines it (a six-position test with faces 1 degree off the axes
leaves the cross-axis terms there). A normal matrix whose smallest eigenvalue is under
1e-12 of its largest leaves every parameter free (a gauge the model did not fix).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np

__all__ = ["DOP_GEOMETRY", "DOP_REFUSED", "DOP_WEAK", "Identifiability", "Level", "dilution",
           "identifiability"]

DOP_WEAK = 10.0  # beyond it a parameter is weakly determined (a warning)
DOP_GEOMETRY = 30.0  # up to it the geometry of the observations alone determines a parameter
DOP_REFUSED = 100.0  # beyond it a parameter is unobservable whatever the noise


def dilution(jac: np.ndarray, n: int) -> tuple[np.ndarray, float]:
    """Dilution of precision of every parameter and the normal matrix's condition number.

    Parameters
    ----------
    jac : (m, p) array
        Unit-free Jacobian of the residuals.
    n : int
        Observations it holds (the normal matrix is per observation).

    Returns
    -------
    dop : (p,) array
        Infinite throughout when the normal matrix is singular.
    condition : float
    """
    normal = jac.T @ jac / n
    ev = np.linalg.eigvalsh(normal)
    cond = float(ev[-1] / ev[0]) if ev[0] > 0 else np.inf
    if not ev[0] > 1e-12 * ev[-1]:
        return np.full(normal.shape[0], np.inf), cond
    return np.sqrt(np.diag(np.linalg.inv(normal))), cond


class Level(enum.Enum):
    """How far the geometry determines a parameter (its dilution of precision)."""

    FIRM = "firm"  # up to DOP_WEAK
    WEAK = "weak"  # up to DOP_GEOMETRY: determined by the geometry, weakly
    SCATTER = "scatter"  # up to DOP_REFUSED: only a low scatter of the residuals can
    FREE = "free"  # beyond: not determined


def level_of(dop: float) -> Level:
    """The `Level` of a dilution of precision."""
    if dop <= DOP_WEAK:
        return Level.FIRM
    if dop <= DOP_GEOMETRY:
        return Level.WEAK
    if dop <= DOP_REFUSED:
        return Level.SCATTER
    return Level.FREE


@dataclass(frozen=True, eq=False)
class Identifiability:
    """The verdict on a model's parameters from the geometry of the observations.

    Attributes
    ----------
    names : tuple of str
        The parameters, in order.
    dop : (p,) array
        Their dilution of precision.
    condition : float
        Condition number of the normal matrix.
    fix : str
        What would determine the parameters the geometry leaves weak or free (the poses
        or moves to add), in the sensor's words; empty when nothing needs fixing.
    """

    names: tuple[str, ...]
    dop: np.ndarray
    condition: float
    fix: str = ""

    def levels(self) -> dict[str, Level]:
        """Every parameter's `Level`, by name."""
        return {n: level_of(float(d)) for n, d in zip(self.names, self.dop, strict=True)}

    def beyond(self, limit: float) -> tuple[str, ...]:
        """The parameters whose dilution of precision is over `limit` (or not finite)."""
        return tuple(n for n, d in zip(self.names, self.dop, strict=True) if not d <= limit)

    @property
    def free(self) -> tuple[str, ...]:
        """The parameters nothing determines (over `DOP_REFUSED`)."""
        return self.beyond(DOP_REFUSED)

    @property
    def weak(self) -> tuple[str, ...]:
        """The parameters the geometry determines weakly, or not at all (over `DOP_WEAK`)."""
        return self.beyond(DOP_WEAK)

    @property
    def by_geometry(self) -> bool:
        """Whether the geometry alone determines every parameter (all up to
        `DOP_GEOMETRY`)."""
        return not self.beyond(DOP_GEOMETRY)


def identifiability(names: tuple[str, ...], jac: np.ndarray, n: int,
                    fix: str = "") -> Identifiability:
    """The `Identifiability` of the parameters `names` from their unit-free Jacobian
    `jac` ((m, p)) over `n` observations (`dilution`)."""
    dop, cond = dilution(jac, n)
    return Identifiability(tuple(names), dop, cond, fix)
