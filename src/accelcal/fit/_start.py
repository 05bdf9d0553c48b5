r"""The closed-form start of a fit: an algebraic ellipsoid through the still means, and for
the labelled (``full``) model the rotation onto the pose labels."""

from __future__ import annotations

import numpy as np

from .._errors import InsufficientDataError
from .._units import POSE_NAMES, STANDARD_GRAVITY

__all__ = ["ellipsoid_start"]


def ellipsoid_start(means: np.ndarray, model: str, g: float) -> tuple[np.ndarray, np.ndarray]:
    """Closed-form (M0, B0) with |M0 m + B0| ~ g, from a linear fit of the quadric.

    The quadric :math:`m^\\top A m + b^\\top m + c = 0` is fitted by linear least squares on
    standardised points (any raw units); its centre and shape give `M0` by Cholesky
    (upper-triangular, positive diagonal), a diagonal, or a multiple of the identity for
    the reduced models.
    """
    shift = means.mean(axis=0)
    scale = float(np.sqrt(np.mean(np.sum((means - shift) ** 2, axis=1))))
    if not scale > 0:
        raise InsufficientDataError("all still periods have the same mean: add other poses")
    p = (means - shift) / scale
    x, y, z = p.T
    one = np.ones_like(x)
    if model == "sphere":
        cols = [x * x + y * y + z * z, x, y, z, one]
    elif model == "gain":
        cols = [x * x, y * y, z * z, x, y, z, one]
    else:
        cols = [x * x, y * y, z * z, 2 * x * y, 2 * x * z, 2 * y * z, x, y, z, one]
    d = np.column_stack(cols)
    _, sv, vt = np.linalg.svd(d, full_matrices=False)
    if d.shape[0] < d.shape[1] or sv[-2] < 1e-9 * sv[0]:
        raise _degenerate(model)  # more than one quadric passes through the points
    v = vt[-1]
    if model == "sphere":
        a = v[0] * np.eye(3)
        b = v[1:4]
    elif model == "gain":
        a = np.diag(v[:3])
        b = v[3:6]
    else:
        a = np.array([[v[0], v[3], v[4]], [v[3], v[1], v[5]], [v[4], v[5], v[2]]])
        b = v[6:9]
    c = v[-1]
    if np.trace(a) < 0:
        a, b, c = -a, -b, -c
    try:
        centre = -0.5 * np.linalg.solve(a, b)
    except np.linalg.LinAlgError:
        raise _degenerate(model) from None
    k = centre @ a @ centre - c
    shape = a / k if k != 0 else a
    try:
        low = np.linalg.cholesky(shape)
    except np.linalg.LinAlgError:
        raise _degenerate(model) from None
    m0 = g * low.T / scale
    if model == "gain":
        m0 = np.diag(np.diag(m0))
    centre_raw = shift + scale * centre
    return m0, -m0 @ centre_raw


def closed_form_start(means: np.ndarray, model: str, g: float,
                      raw_units: str) -> tuple[np.ndarray, np.ndarray]:
    """The ellipsoid start of `model`, else of the sphere, else a nominal scale.

    The start only has to be near; whether the data determine the model is judged from
    the dilution of precision at the start and at the solution, not here.
    """
    n_coef = {"sphere": 5, "gain": 7}
    for m in (model, "sphere"):
        if len(means) <= n_coef.get(m, 10):  # a quadric needs more points than coefficients
            continue
        try:
            m0, b0 = ellipsoid_start(means, m, g)
        except InsufficientDataError:
            continue
        if np.all(np.isfinite(m0)) and np.all(np.isfinite(b0)) and _plausible(means, m0, b0):
            return m0, b0
    nominal = {"g": 1.0, "m/s^2": STANDARD_GRAVITY}.get(raw_units)
    if nominal is not None:
        return np.eye(3) * (g / nominal), np.zeros(3)
    centre = means.mean(axis=0)
    radius = float(np.median(np.linalg.norm(means - centre, axis=1))) or 1.0
    m0 = np.eye(3) * (g / radius)
    return m0, -m0 @ centre


def _plausible(means: np.ndarray, m0: np.ndarray, b0: np.ndarray) -> bool:
    """A start is kept when the points span at least a radius of its ellipsoid (~60 deg of
    arc); through a small cap or two clusters, any ellipsoid fits and none means much."""
    try:
        centre = -np.linalg.solve(m0, b0)
    except np.linalg.LinAlgError:
        return False
    radius = float(np.median(np.linalg.norm(means - centre, axis=1)))
    span = float(np.linalg.norm(means.max(axis=0) - means.min(axis=0)))
    return span >= radius


def _degenerate(model: str) -> InsufficientDataError:
    return InsufficientDataError(
        f"the still periods do not determine an ellipsoid for the {model} model: they lie "
        "in too few orientations; add poses with every axis up and down"
    )


_MAX_LABEL_DEG = 30.0  # a labelled pose this far from its label is a labelling error


def check_labels(f: np.ndarray, u_ref: np.ndarray, pose: np.ndarray) -> None:
    """Refuse pose labels that no rotation reconciles with the data (a swapped or repeated
    label would otherwise give a mirrored or collapsed calibration)."""
    u = f / np.linalg.norm(f, axis=1, keepdims=True)
    ang = np.rad2deg(np.arccos(np.clip(np.sum(u * u_ref, axis=1), -1.0, 1.0)))
    bad = np.flatnonzero(ang > _MAX_LABEL_DEG)
    if bad.size:
        names = sorted({POSE_NAMES[p] for p in pose[bad]})
        raise InsufficientDataError(
            f"{bad.size} of {len(pose)} labelled periods point more than {_MAX_LABEL_DEG:.0f} "
            f"degrees away from their label ({', '.join(names)}) after the best rotation: "
            "check the pose column (swapped or repeated labels?)")
    used = set(pose.tolist())
    if len({p // 2 for p in used}) < 3:
        raise InsufficientDataError(
            f"the pose labels name only {', '.join(sorted(POSE_NAMES[p] for p in used))}: "
            "model 'full' needs labelled poses along all three axes")


def kabsch(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotation Q minimising sum |Q a_i - b_i|^2."""
    u, _, vt = np.linalg.svd(b.T @ a)
    d = np.sign(np.linalg.det(u @ vt))
    return u @ np.diag([1.0, 1.0, d]) @ vt
