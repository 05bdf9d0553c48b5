"""Guided sessions: which pose to take next (D-optimal design), and when to stop.

From the still periods recorded so far, `plan` says which orientations would shrink the
uncertainty of the calibration most if each were held as long as the typical still period,
what the 1-sigma uncertainties would be after each, and whether a target is met.

The information model is the fit's own, written without units. A still period whose
calibrated reading points along the unit vector ``u`` constrains the norm residual
``e = |M r + B| - g``; to first order, with ``M = (I + D) M0`` and ``B = B0 + g b``,

.. math::

    e / g = u^T D u + u^T b

so the row of the Jacobian of a direction is ``u_i u_j`` for the matrix terms the model frees
(``i <= j`` for the triangular model, ``i = j`` for gains only, one common gain for the sphere)
and ``u_i`` for the offsets. The information of a period of ``n`` samples with per-sample
noise ``s`` (in units of g) and extra per-period scatter ``tau`` (what the fit calls scatter;
at least 0.3 mg while the fit has fewer than 6 residual degrees of freedom to measure it)
is ``J^T J / (s^2 / n + tau^2)``. Adding a direction multiplies ``det I`` by
``1 + w J I^-1 J^T``, so the D-optimal next pose is the candidate of largest prediction
variance ``J I^-1 J^T`` (Fedorov's sequential design); poses are chosen greedily.

The diagonal of ``I^-1`` gives the 1-sigma uncertainties: offsets ``1000 sigma_b`` mg,
gains ``1e6 sigma_D_ii`` ppm, axis angles ``sigma_D_ij`` in radians (shown in degrees).
``I`` includes a weak prior (0.1 on every unit-free parameter) so that it is invertible
before the periods determine everything; a 1-sigma above a tenth of the prior's (the periods
give less than 99 % of its information) is the prior's, not the data's, and is stated as
undetermined (nan; null in JSON).

References
----------
V. V. Fedorov, *Theory of Optimal Experiments*, Academic Press, 1972, ch. 2.
"""

from __future__ import annotations

import functools
import math
import warnings
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ._errors import AccelcalWarning, InputError, InsufficientDataError
from ._hints import Hint, hinted
from ._units import gravity_for_units
from .still import StillPeriods

__all__ = ["Plan", "Suggestion", "Target", "describe_direction", "plan", "sigma_text"]

_PRIOR_SIGMA = 0.1  # unit-free prior on every parameter (10 % gain, 0.1 g offset): no data yet
_TAU_DEFAULT = 3e-4  # per-period scatter assumed (0.3 mg) before a fit measures it
_MIN_DOF = 6  # residual degrees of freedom from which the fit's scatter is taken as measured
_NOISE_DEFAULT = 3e-3  # per-sample noise assumed (3 mg) when no period tells it
_N_DEFAULT = 500  # samples of a pose when no period tells it (5 s at 100 Hz)
_HOLD_DEFAULT_S = 5.0  # s a pose is held when the periods show one orientation only
# a 1-sigma above this fraction of the prior's is the prior's (the periods give less than
# 99 % of the information): undetermined
_UNDETERMINED = 0.1
_CANDIDATES = 2000  # directions on the sphere the next pose is chosen from
_MAX_POSES = 60  # most poses `plan` adds when counting how many reach the target
_PLAN_MODELS = ("sphere", "gain", "triangular", "full")


@dataclass(frozen=True)
class Target:
    """1-sigma goals: offsets (mg), gains (ppm) and axis angles (degrees); None: no goal."""

    offset_mg: float | None = 0.5
    gain_ppm: float | None = 200.0
    angle_deg: float | None = 0.02

    def __post_init__(self) -> None:
        for name in ("offset_mg", "gain_ppm", "angle_deg"):
            v = getattr(self, name)
            if v is not None and not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise InputError(f"target `{name}` must be a positive number, got {v!r}")

    def met_by(self, sigma: dict[str, float | None]) -> bool:
        """Whether every goal is reached by the uncertainties `sigma` (as `Plan.now`).

        A goal is met only by an uncertainty at most the goal: nan (not determined) never
        meets it; None (the model has no such term) leaves it aside.
        """
        for name in ("offset_mg", "gain_ppm", "angle_deg"):
            goal, got = getattr(self, name), sigma.get(name)
            if goal is not None and got is not None and not got <= goal:
                return False
        return True

    def to_dict(self) -> dict[str, float | None]:
        return {"offset_mg": self.offset_mg, "gain_ppm": self.gain_ppm,
                "angle_deg": self.angle_deg}


@dataclass(frozen=True)
class Suggestion:
    """One pose to take: the direction the calibrated sensor should read at rest."""

    direction: np.ndarray
    description: str
    expected: dict[str, float | None]

    def to_dict(self) -> dict[str, Any]:
        return {"direction": [round(float(x), 4) for x in self.direction],
                "description": self.description, "expected": _json_safe(self.expected)}


@dataclass(frozen=True)
class Plan:
    """The poses to take next, in order, and where the session stands.

    Attributes
    ----------
    model : str
        The calibration model planned for.
    now : dict
        1-sigma uncertainties with the periods recorded so far (worst axis): ``offset_mg``,
        ``gain_ppm``, ``angle_deg`` (None where the model has no such term, nan where the
        periods do not determine it), and ``periods``.
    next : tuple of Suggestion
        The poses to take, best first; each one's ``expected`` holds the uncertainties after
        it and the ones before it.
    target : Target or None
    met : bool or None
        Whether `now` meets the target (None without a target).
    needed : int or None
        Poses to add, chosen the same way, until the target is met (0 when met; None when
        not reached within 60 poses or without a target).
    hold_seconds : float
        How long each pose is assumed held: the median still period so far (5 s while the
        periods show one orientation: how long that was held says nothing of a pose).
    """

    model: str
    now: dict[str, Any]
    next: tuple[Suggestion, ...]
    target: Target | None
    met: bool | None
    needed: int | None
    hold_seconds: float
    notes: tuple[str, ...] = field(default=())

    def to_dict(self) -> dict[str, Any]:
        return {"model": self.model, "now": _json_safe(self.now),
                "next": [s.to_dict() for s in self.next],
                "target": None if self.target is None else self.target.to_dict(),
                "met": self.met, "needed": self.needed,
                "hold_seconds": round(self.hold_seconds, 2), "notes": list(self.notes)}

    def __str__(self) -> str:
        return format_plan(self)


def _json_safe(d: dict[str, Any]) -> dict[str, Any]:
    """`d` with its nan and infinite numbers as None (JSON has neither)."""
    return {k: None if isinstance(v, float) and not math.isfinite(v) else v
            for k, v in d.items()}


# ---------------------------------------------------------------------------------------
def plan(periods: StillPeriods, *, poses: int = 3, model: str = "triangular",
         target: Target | None = None, fitted: Any = None) -> Plan:
    """The `poses` orientations that would shrink the calibration's uncertainty most.

    Parameters
    ----------
    periods : StillPeriods
        The still periods recorded so far (may be empty).
    poses : int
        How many poses to suggest, in the order to take them.
    model : {"sphere", "gain", "triangular", "full"}
        The model to plan for. ``full`` plans labelled poses: the six faces, each
        constraining the whole reading (its three components), not only its norm.
    target : Target, optional
        1-sigma goals; the plan says whether they are met and how many poses reach them.
    fitted : CalibrationResult, optional
        The fit of `periods` with `model`, when already done (`accelcal live` has it).

    Returns
    -------
    Plan

    Examples
    --------
    >>> from accelcal.still import still_from_points
    >>> p = plan(still_from_points([[0, 0, 1.0]], units="g"), poses=2, model="sphere")
    >>> [s.description for s in p.next]
    ['z axis down', 'x axis up']
    """
    if model not in _PLAN_MODELS:
        raise InputError(f"`model` must be one of {', '.join(_PLAN_MODELS)}, got {model!r}")
    if not (isinstance(poses, (int, np.integer)) and 1 <= poses <= 100):
        raise InputError(f"`poses` must be a whole number from 1 to 100, got {poses!r}")
    state = _session(periods, model, fitted)
    info = state.information()
    base = _sigmas(info, state.model)
    if not all(v is None or math.isfinite(v) for v in base.values()):
        state = _faces(state, "the periods do not determine the uncertainties yet: "
                              "the poses start from the faces")
        info = state.information()
        base = _sigmas(info, state.model)
    chosen, infos = _greedy(info, state, poses)
    nxt = tuple(Suggestion(u, describe_direction(u), _stated(_sigmas(i, state.model)))
                for u, i in zip(chosen, infos, strict=True))
    base = _stated(base)
    now = {**base, "periods": len(periods)}
    met = needed = None
    if target is not None:
        met = target.met_by(base)
        needed = 0 if met else _needed(info, state, target)
    notes = state.notes
    if target is not None and not met and needed is None:
        notes += (_why_not(state),)
    return Plan(model, now, nxt, target, met, needed, state.hold_n / state.fs, notes)


def _why_not(state: _Session) -> str:
    """What limits a session that 60 more poses would not bring to the target."""
    if state.tau**2 > state.hold_var / 2:
        return (f"the scatter between poses ({1000 * state.tau:.2g} mg: placement, labels or "
                "model error) limits it, not their length: more poses help slowly; hold "
                "them more carefully" + (hinted(", or fit without labels (",
                                                Hint("model", "triangular"), ")")
                                         if state.model == "full" else ""))
    return "the sample noise limits it: hold the poses longer or the sensor quieter"


@dataclass
class _Session:
    """The unit-free state of a session: directions, per-period variances, the model."""

    model: str
    u: np.ndarray  # (k, 3) unit vectors of the calibrated readings
    var: np.ndarray  # (k,) variance of each period's norm residual, g^2
    hold_n: float  # samples of a new pose
    hold_var: float  # its variance, g^2
    tau: float  # per-period scatter, g
    fs: float
    notes: tuple[str, ...]

    def rows(self, u: np.ndarray) -> np.ndarray:
        return _jacobian(u, self.model)

    def information(self) -> np.ndarray:
        j = self.rows(self.u)  # (k, r, p)
        p = j.shape[2]
        w = j / np.sqrt(self.var)[:, None, None]
        flat = w.reshape(-1, p)
        return np.eye(p) / _PRIOR_SIGMA**2 + flat.T @ flat


def _session(per: StillPeriods, model: str, fitted: Any = None) -> _Session:
    """Directions and noise of the periods, calibrated as well as they can be."""
    planned = model
    notes: list[str] = []
    k = len(per)
    fs = _rate(per)
    empty = _Session(planned, np.zeros((0, 3)), np.zeros(0), _N_DEFAULT,
                     _NOISE_DEFAULT**2 / _N_DEFAULT + _TAU_DEFAULT**2, _TAU_DEFAULT, fs, ())
    if k == 0:
        return _faces(empty, "no still period yet: the poses start from the faces")
    f, scale, tau = _calibrated_means(per, model, notes, fitted)
    with np.errstate(divide="ignore", invalid="ignore"):
        u = f / np.linalg.norm(f, axis=1, keepdims=True)
    std = np.where(np.isfinite(per.std), per.std, 0.0)
    told = np.isfinite(per.std).all(axis=1)
    s = np.where(told, std.mean(axis=1) * scale, _NOISE_DEFAULT)  # per-sample noise, g
    n = np.maximum(per.n.astype(float), 1.0)
    var = s**2 / n + tau**2
    ok = np.isfinite(u).all(axis=1) & np.isfinite(var) & (var > 0)
    if not np.any(ok):  # e.g. one period in raw units: its direction is not known yet
        return _faces(empty, *notes, "the periods tell no direction yet: the poses start "
                                     "from the faces")
    hold_n = _hold(per, n[ok], u[ok], fs, notes)
    hold_var = float(np.median(s[ok])) ** 2 / hold_n + tau**2
    return _Session(planned, u[ok], var[ok], hold_n, hold_var, tau, fs, tuple(notes))


def _hold(per: StillPeriods, n: np.ndarray, u: np.ndarray, fs: float, notes: list[str]
          ) -> float:
    """Samples a next pose is held: the median period's, unless the periods show one
    orientation only (a rest recording: its length is no pose's)."""
    from .fit import coverage_of

    if coverage_of(u).distinct > 1:
        return float(np.median(n))
    held = float(np.sum(per.t_stop - per.t_start))
    notes.append(f"the still periods show one orientation (held {held:.0f} s): a pose's "
                 f"length cannot be planned from it; each next pose is planned as held "
                 f"{_HOLD_DEFAULT_S:g} s")
    return _HOLD_DEFAULT_S * fs


def _faces(state: _Session, *notes: str) -> _Session:
    """`state` without its periods (planned from the faces), with `notes` added."""
    return _Session(state.model, np.zeros((0, 3)), np.zeros(0), state.hold_n, state.hold_var,
                    state.tau, state.fs, state.notes + notes)


def _calibrated_means(per: StillPeriods, model: str, notes: list[str], fitted: Any = None
                      ) -> tuple[np.ndarray, float, float]:
    """The periods' means calibrated (in g), the raw-to-g scale and the scatter tau (g)."""
    from .fit import fit

    planned = model
    for m in dict.fromkeys((planned, "sphere")):
        if fitted is not None and m == planned:
            res = fitted
        else:
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", AccelcalWarning)
                    res = fit(per, model=m, units="g")
            except InsufficientDataError:
                continue
        cal = res.calibration
        f = cal.apply(per.mean) / cal.gravity
        tau = res.diagnostics.scatter_mg / 1000.0  # measured; 0 when the noise explains all
        if not np.isfinite(tau) or len(per) - len(res.uncertainty.names) < _MIN_DOF:
            tau = max(tau, _TAU_DEFAULT) if np.isfinite(tau) else _TAU_DEFAULT
        if m != planned:  # its scatter holds the errors it cannot model: not the sensor's
            notes.append(f"the {model} model cannot be fitted yet: directions from a {m} fit")
            tau = _TAU_DEFAULT
        gains = np.abs(np.linalg.eigvals(cal.matrix))  # output units per raw unit
        scale = float(np.exp(np.mean(np.log(gains)))) / cal.gravity  # g per raw unit
        return f, scale, tau
    scale = _nominal_scale(per)
    notes.append("no fit is possible yet: directions from the raw readings")
    centre = np.zeros(3) if per.units in ("g", "m/s^2") else per.mean.mean(axis=0)
    return (per.mean - centre) * scale, scale, _TAU_DEFAULT


def _nominal_scale(per: StillPeriods) -> float:
    """g per raw unit before any fit: by the units, or the spread of the means for counts."""
    if per.units in ("g", "m/s^2"):
        return 1.0 / gravity_for_units(per.units)
    spread = np.linalg.norm(per.mean - per.mean.mean(axis=0), axis=1)
    if len(per) < 2 or not np.any(spread > 0):
        return 1.0 / float(np.median(np.linalg.norm(per.mean, axis=1)) or 1.0)
    return 1.0 / float(np.median(spread[spread > 0]))


def _rate(per: StillPeriods) -> float:
    dt = (per.t_stop - per.t_start)
    ok = np.isfinite(dt) & (dt > 0) & (per.n > 1)
    return float(np.median(per.n[ok] / dt[ok])) if np.any(ok) else 100.0


def _jacobian(u: np.ndarray, model: str) -> np.ndarray:
    """(k, r, p) unit-free Jacobian of directions `u` (k, 3) (module docstring): one row
    per direction (the norm) for the norm models, three (the vector) for `full`, whose
    labelled poses constrain the whole reading ``d(f/g) = D u + b``."""
    u = np.atleast_2d(u)
    if model == "full":
        k = len(u)
        out = np.zeros((k, 3, 12))
        for c in range(3):
            out[:, c, 3 * c: 3 * c + 3] = u  # D[c, :] @ u
            out[:, c, 9 + c] = 1.0
        return out
    if model == "sphere":
        mat = np.ones((len(u), 1))
    elif model == "gain":
        mat = u**2
    else:
        i, j = np.triu_indices(3)
        mat = u[:, i] * u[:, j]
    return np.hstack([mat, u])[:, None, :]


def _sigmas(info: np.ndarray, model: str) -> dict[str, float | None]:
    """Worst-axis 1-sigma of offsets (mg), gains (ppm), angles (degrees) from information."""
    cov = np.linalg.inv(info)
    sd = np.sqrt(np.clip(np.diag(cov), 0, None))
    offsets = sd[-3:]
    if model == "sphere":
        gains, angles = sd[:1], None
    elif model == "gain":
        gains, angles = sd[:3], None
    elif model == "full":
        d = sd[:9].reshape(3, 3)
        gains, angles = np.diag(d), d[~np.eye(3, dtype=bool)]
    else:
        i, j = np.triu_indices(3)
        gains, angles = sd[:6][i == j], sd[:6][i != j]
    out: dict[str, float | None] = {
        "offset_mg": _round(1000.0 * offsets.max()),
        "gain_ppm": _round(1e6 * gains.max()),
        "angle_deg": None if angles is None else _round(math.degrees(angles.max())),
    }
    return out


_LIMITS = {"offset_mg": 1000.0 * _PRIOR_SIGMA * _UNDETERMINED,  # 10 mg
           "gain_ppm": 1e6 * _PRIOR_SIGMA * _UNDETERMINED,  # 1 %
           "angle_deg": math.degrees(_PRIOR_SIGMA * _UNDETERMINED)}  # 0.57 degree


def _stated(sigma: dict[str, float | None]) -> dict[str, float | None]:
    """`sigma` with the uncertainties the prior sets, not the periods, as nan."""
    return {k: math.nan if v is not None and not v <= _LIMITS[k] else v
            for k, v in sigma.items()}


def _round(x: float) -> float:
    return float(f"{x:.3g}")


@functools.lru_cache(maxsize=1)
def _candidates() -> np.ndarray:
    """Directions spread evenly over the sphere (a Fibonacci lattice), faces included."""
    k = np.arange(_CANDIDATES) + 0.5
    z = 1 - 2 * k / _CANDIDATES
    phi = math.pi * (1 + math.sqrt(5)) * k
    r = np.sqrt(1 - z**2)
    lattice = np.column_stack([r * np.cos(phi), r * np.sin(phi), z])
    out = np.vstack([np.eye(3), -np.eye(3), lattice])
    out.setflags(write=False)
    return out


def _greedy(info: np.ndarray, state: _Session, k: int
            ) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """`k` directions, each adding the most to log det of the information given those
    before it: ``log det(I + J C J^T / var)``, the prediction variance for one row."""
    # the full model's poses carry labels, and labels name the six faces
    cand = _candidates()[:6] if state.model == "full" else _candidates()
    rows = state.rows(cand)  # (n, r, p)
    eye = np.eye(rows.shape[1])
    chosen, infos = [], []
    for _ in range(k):
        cov = np.linalg.inv(info)
        m = np.einsum("nrp,pq,nsq->nrs", rows, cov, rows) / state.hold_var
        gain = np.linalg.slogdet(eye + m)[1]
        best = int(np.argmax(gain))  # ties go to the first: the faces
        info = info + rows[best].T @ rows[best] / state.hold_var
        chosen.append(cand[best])
        infos.append(info)
    return chosen, infos


def _needed(info: np.ndarray, state: _Session, target: Target) -> int | None:
    """Poses to add, chosen greedily, before the target is met (None beyond 60)."""
    for n, i in enumerate(_greedy(info, state, _MAX_POSES)[1], start=1):
        if target.met_by(_stated(_sigmas(i, state.model))):
            return n
    return None


# ---------------------------------------------------------------------------------------
_AXES = "xyz"


def describe_direction(u: Any) -> str:
    """A pose a person can take for reading direction `u` (the axis pointing up).

    >>> describe_direction([0, 0, 1])
    'z axis up'
    >>> describe_direction([0.5, 0, -0.866])
    'z axis down, tilted 30 degrees towards +x'
    >>> describe_direction([0.5, 0.25, 0.83])
    'z axis up, tilted 34 degrees towards +x and +y (27 degrees from +x)'
    """
    u = np.asarray(u, float)
    u = u / np.linalg.norm(u)
    a = int(np.argmax(np.abs(u)))
    main = f"{_AXES[a]} axis {'up' if u[a] > 0 else 'down'}"
    tilt = math.degrees(math.acos(min(1.0, abs(u[a]))))
    if tilt < 5:
        return main
    rest = [(i, u[i]) for i in range(3) if i != a]
    big = [(i, v) for i, v in rest if abs(v) > 0.2 * max(abs(w) for _, w in rest)]
    names = [f"{'+' if v > 0 else '-'}{_AXES[i]}" for i, v in big]
    text = f"{main}, tilted {tilt:.0f} degrees towards {' and '.join(names)}"
    if len(big) == 2:
        az = math.degrees(math.atan2(abs(big[1][1]), abs(big[0][1])))
        text += f" ({az:.0f} degrees from {names[0]})"
    return text


_UNIT = {"offset_mg": "mg", "gain_ppm": "ppm", "angle_deg": "deg"}
_NAMES = {"offset_mg": "offsets", "gain_ppm": "gains", "angle_deg": "angles"}


def sigma_text(sigma: dict[str, Any]) -> str:
    """1-sigma uncertainties (as `Plan.now` or `Suggestion.expected`) in words: each term
    of the model with its unit, "undetermined" where the periods do not determine it.

    >>> sigma_text({"offset_mg": 0.123456, "gain_ppm": float("nan"), "angle_deg": None})
    'offsets 0.123 mg, gains undetermined'
    """
    parts = []
    for key, name in _NAMES.items():
        v = sigma.get(key)
        if v is not None:
            parts.append(f"{name} {v:.3g} {_UNIT[key]}" if math.isfinite(v)
                         else f"{name} undetermined")
    return ", ".join(parts)


def format_plan(p: Plan) -> str:
    """The plan as lines a person reads at the bench."""
    fig = sigma_text
    n = p.now["periods"]
    lines = [f"{n} still period{'' if n == 1 else 's'} so far ({p.model} model): "
             f"1-sigma {fig(p.now)}"]
    if p.target is not None:
        goal = {k: v for k, v in p.target.to_dict().items() if v is not None}
        lines.append("target " + ", ".join(f"{v:g} {_UNIT[k]}" for k, v in goal.items()) + ": "
                     + ("met: you can stop" if p.met else
                        f"not met: about {p.needed} more poses" if p.needed else
                        "not met within 60 more poses (see the note)"))
    lines.append(f"next poses (hold each about {p.hold_seconds:.0f} s):")
    for k, s in enumerate(p.next, start=1):
        d = s.direction
        lines.append(f"  {k}. {s.description}  [{d[0]:+.2f} {d[1]:+.2f} {d[2]:+.2f}] -> "
                     f"{fig(s.expected)}")
    lines.extend(f"note: {n}" for n in p.notes)
    return "\n".join(lines)
