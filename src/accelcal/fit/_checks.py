"""The fit's judgement of its data: dilution of precision, orientation coverage, the
refusals (with the poses that would help) and the warnings, as `Notice` records."""

from __future__ import annotations

from dataclasses import replace
from typing import NamedTuple

import numpy as np

from .._errors import InsufficientDataError, Notice
from .._format import raw_name
from .._hints import Hint, hinted
from ..estimate import DOP_GEOMETRY, DOP_REFUSED, DOP_WEAK, Identifiability, identifiability
from ..still import StillPeriods
from ._problem import _Problem
from ._results import Coverage, Uncertainty

__all__ = ["coverage_of"]

DOP_MAX = DOP_GEOMETRY  # dilution of precision up to which the geometry alone determines
DOP_HARD = DOP_REFUSED  # a parameter; beyond DOP_HARD it is unobservable whatever the noise
_MIN_SPREAD = 3.0  # still means closer than this many detector thresholds show one pose
MIN_TEMP_RANGE = 3.0  # degC
HELD_OUT_GAIN = 0.85  # more parameters must cut the held-out error by 15 % to be chosen
WEAK_SIGMA = 2e-3  # a parameter known worse than 0.2 % (2 mg, 0.1 degree) deserves a warning


class Geometry(NamedTuple):
    """The fit's residuals at some parameters, their Jacobian, the dilution of precision of
    every parameter, the normal matrix's condition number and the orientation coverage
    (`ident` the verdict on them as a record)."""

    r: np.ndarray
    jac: np.ndarray
    dop: np.ndarray
    condition: float
    cover: Coverage
    ident: Identifiability


def geometry(prob: _Problem, theta: np.ndarray) -> Geometry:
    """The `Geometry` of `prob` at `theta`."""
    r, jgeom, u = prob.residual(theta)
    cover = coverage_of(u)
    ident = identifiability(prob.names, unit_free(jgeom, prob, theta), jgeom.shape[0])
    if ident.weak:
        ident = replace(ident, fix=_REFUSAL_FIX[prob.model])
    return Geometry(r, jgeom, ident.dop, ident.condition, cover, ident)


def unit_free(jac_geom: np.ndarray, prob: _Problem, theta: np.ndarray) -> np.ndarray:
    """The Jacobian free of units, for the dilution of precision.

    It is taken of the residual in units of g with respect to dimensionless parameters
    (matrix terms and gain drifts as they are, offsets and offset drifts in units of g; the
    offset drift at the sensor's zero-g point, `_drift_map`), so the verdict is the same
    whatever the output units and the raw units.
    """
    j = jac_geom @ _drift_map(prob, theta)
    scale = np.ones(j.shape[1])
    scale[: prob.n_a] = 1.0 / prob.g  # d(r/g)/dA = (dr/dA) / g
    if prob.dtemp is not None and prob.gain_drift:
        scale[prob.n_a + 6: prob.n_a + 9] = 1.0 / prob.g
    return j * scale


def _drift_map(prob: _Problem, theta: np.ndarray) -> np.ndarray:
    r"""d(parameters)/d(judged parameters): the identity, except with gain drift.

    The gain drift scales the matrix part of the reading, :math:`A (y - b_0)`, and for raw
    counts with a large zero-g offset that part holds the offset too, so gain and offset
    drift move nearly alike and their dilution would follow the raw offset. Identifiability
    is judged in :math:`b_t' = b_t - k_t \odot A b_0`, the offset drift at the zero-g point
    (then the gain drift's column is :math:`(A y)\, dT`): the same model, parametrised free
    of the raw units.
    """
    p = prob.n_params
    t = np.eye(p)
    if prob.dtemp is None or not prob.gain_drift:
        return t
    na = prob.n_a
    a_b0 = np.tensordot(theta[:na], prob.basis, 1) @ prob.b0
    kt = theta[na + 6: na + 9]
    idx = np.arange(3)
    t[na + 3 + idx, na + 6 + idx] = a_b0  # b_t = b_t' + k_t * (A b0)
    t[na + 3: na + 6, :na] = kt[:, None] * np.einsum("jab,b->aj", prob.basis, prob.b0)
    return t


def coverage_of(u: np.ndarray) -> Coverage:
    """Orientation coverage of unit gravity directions u ((k, 3))."""
    reach = np.column_stack([u.max(axis=0), -u.min(axis=0)]) if len(u) else np.zeros((3, 2))
    oct_idx = (u[:, 0] > 0) * 4 + (u[:, 1] > 0) * 2 + (u[:, 2] > 0)
    octants = np.bincount(oct_idx.astype(int), minlength=8)
    return Coverage(reach=reach, octants=octants, distinct=_distinct(u))


def _distinct(u: np.ndarray, block: int = 256) -> int:
    """Directions, in order, more than 10 degrees from every direction kept before them
    (greedy). Each block of directions is first tested against those kept already, all at
    once; only the ones left are tested one by one."""
    cos10 = np.cos(np.deg2rad(10.0))
    kept = np.empty_like(u)
    m = 0
    for a in range(0, len(u), block):
        part = u[a:a + block]
        new = ~np.any(part @ kept[:m].T >= cos10, axis=1) if m else np.ones(len(part), bool)
        for v in part[new]:
            if m == 0 or not np.any(kept[:m] @ v >= cos10):
                kept[m] = v
                m += 1
    return m


_REFUSAL_FIX = {
    "sphere": "add still poses in other orientations",
    "gain": "add poses with every axis up and down",
    "triangular": "add poses between the axes (at least 9 well-spread orientations)",
    "full": "add labelled poses with every axis up and down",
}


def refusal(prob: _Problem, at: Geometry, per: StillPeriods) -> InsufficientDataError:
    """The reason the model of `prob` cannot be fitted to `per`, with the poses that would
    help. Another model that fits these periods is added by the caller, after checking that
    it does."""
    model, cov, n, p = prob.model, at.cover, len(per), prob.n_params
    missing = cov.missing()
    fix = _REFUSAL_FIX[model]
    axis = _single_axis(cov)
    if n < p:
        reason = "too_few_periods"
        why = f"{periods_phrase(n)} cannot determine the {p} parameters of the {model} model"
    elif axis is not None:
        reason = "one_axis"
        k = "XYZ".index(axis)
        others = [a for a in "XYZ" if a != axis]
        side = float(max(cov.reach[j].max() for j in range(3) if j != k))
        ang = np.rad2deg(np.arcsin(min(1.0, side)))
        why = f"all still periods lie within {ang:.0f} degrees of +{axis}/-{axis}"
        fix = f"add poses with {others[0]} and {others[1]} up and down"
        missing = []
    elif cov.distinct <= 6 and model in ("triangular", "full"):
        reason = "few_directions"
        why = (f"the still periods point in only {cov.distinct} distinct "
               f"direction{'s' if cov.distinct != 1 else ''} (as in a six-position test): the "
               "cross-axis terms are not observable")
        if model == "triangular" and not missing and not labelled(per):  # faces, as labels need
            fix += hinted(", or label each pose (a pose column) for ", Hint("model", "full"))
    else:
        reason = "undetermined"
        bad = [nm for nm, d in zip(prob.names, at.dop, strict=True) if not d <= DOP_MAX]
        why = f"the still periods leave {', '.join(bad) or 'some parameters'} undetermined"
    if missing:
        why += f" (no pose has {'/'.join(missing)} up)"
    return insufficient(why + ": " + fix, reason, n, identifiability=replace(at.ident, fix=fix))


def labelled(per: StillPeriods) -> bool:
    """Whether enough periods carry a pose label for the ``full`` model to be worth a try."""
    return int(np.sum(per.pose >= 0)) >= 6


def insufficient(text: str, reason: str, n: int, *, alternatives: tuple[str, ...] = (),
                 identifiability: Identifiability | None = None) -> InsufficientDataError:
    """An InsufficientDataError with its machine-readable `reason`, the number of still
    `periods` it judged, the models that fit instead and the verdict it rests on."""
    return InsufficientDataError(text, reason=reason, periods=n, alternatives=alternatives,
                                 identifiability=identifiability)


def periods_phrase(n: int) -> str:
    """"1 still period", "5 still periods"."""
    return f"{n} still period{'' if n == 1 else 's'}"


def _single_axis(cov: Coverage) -> str | None:
    """The axis all periods lie near (the other two components below 0.5), if any."""
    for k, axis in enumerate("XYZ"):
        others = [j for j in range(3) if j != k]
        if all(cov.reach[j].max() < 0.5 for j in others):
            return axis
    return None


def check_spread(per: StillPeriods) -> None:
    """Refuse periods whose means all lie within a few detector thresholds of each other:
    they show the sensor in one orientation, whatever the units (a gyroscope at rest, given
    as an accelerometer, looks like this too)."""
    spread = float(np.max(np.ptp(per.mean, axis=0)))
    if np.isfinite(per.threshold) and spread < _MIN_SPREAD * per.threshold:
        raise insufficient(
            f"the {len(per)} still periods read the same within {spread:.3g} "
            f"{raw_name(per.units)} (under {_MIN_SPREAD:g} times the detector's threshold, "
            f"{per.threshold:.3g}): the sensor was not turned between them; hold the "
            "accelerometer still in other orientations (a gyroscope at rest reads the same "
            "in every pose: is this an accelerometer?)", "one_pose", len(per))


def check_temperature(temp: np.ndarray) -> None:
    """Refuse temperature terms on periods whose temperatures span under 3 degC."""
    span = float(np.max(temp) - np.min(temp)) if temp.size else 0.0
    if not span >= MIN_TEMP_RANGE:
        raise InsufficientDataError(
            f"the still periods span {span:.1f} degC of temperature: too narrow to determine "
            f"temperature terms (need {MIN_TEMP_RANGE:.0f} degC or more); record still poses "
            + hinted("over a wider temperature range, or drop ", Hint("temperature", True)))


def unit_free_sigma(unc: Uncertainty, prob: _Problem, theta: np.ndarray) -> np.ndarray:
    """1-sigma of the fitted parameters without units: matrix terms and gain drifts as they
    are (normalised coordinates), offsets and offset drifts in units of g, the offset drift
    at the zero-g point (`_drift_map`)."""
    inv = np.linalg.inv(_drift_map(prob, theta))
    sd = np.sqrt(np.maximum(np.diag(inv @ unc.covariance @ inv.T), 0.0))
    for k, nm in enumerate(unc.names):
        if nm.startswith(("B_", "Bt_")):
            sd[k] /= prob.g
    return sd


def fit_warnings(prob: _Problem, at: Geometry, inliers: np.ndarray,
                 sd: np.ndarray) -> list[Notice]:
    """What deserves attention in a fit that succeeded (`sd`: `unit_free_sigma`)."""
    out = []
    missing = "/".join(at.cover.missing())
    if missing and prob.model != "sphere":
        out.append(Notice(f"no still period has {missing} within 45 degrees of up: the fit "
                          "extrapolates there", kind="coverage",
                          fix=f"add still poses with {missing} up (within 45 degrees)"))
    names = prob.names
    weak = [f"{nm} (+-{s:.2g})" for nm, d, s in zip(names, at.dop, sd, strict=True)
            if d > DOP_WEAK and s > WEAK_SIGMA and not nm.startswith(("Bt", "kt"))]
    if weak:
        fix = "add poses between the axes"
        out.append(Notice(f"weakly determined: {', '.join(weak)}: the poses leave these poorly "
                          f"constrained (dilution of precision > 10); {fix}", kind="weak",
                          fix=fix))
    if len(inliers) < len(names) + 3:
        out.append(Notice(f"only {len(inliers)} still periods for {len(names)} parameters: too "
                          "little redundancy for the residuals to reveal a bad period; add "
                          "poses", kind="redundancy", fix="add poses"))
    n_out = int(np.sum(~inliers))
    if n_out > max(1, 0.1 * len(inliers)):
        fix = "see `accelcal still`"
        out.append(Notice(f"{n_out} of {len(inliers)} still periods disagree with the fit by "
                          f"more than 3 sigma (motion or drift?); {fix}", kind="outliers",
                          fix=fix))
    return out
