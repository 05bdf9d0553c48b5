"""The typed results of a fit: its verdict, uncertainty, coverage and diagnostics."""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .._errors import Notice
from .._format import details, error_unit, plus_minus, short
from .._hints import Hint, Hinted, hinted
from ..estimate import Identifiability
from ..model import Calibration
from ..still import StillPeriods

__all__ = ["CalibrationResult", "Coverage", "CrossAxisChoice", "Diagnostics", "Status",
           "StillChoice", "TemperatureChoice", "ThresholdRaised", "Uncertainty",
           "WindowsShortened", "stated"]


class Status(enum.Enum):
    """Verdict of a fit."""

    OK = "ok"
    POOR = "poor"  # a calibration was found, but see the warnings


@dataclass(frozen=True)
class Uncertainty:
    """1-sigma uncertainties of a calibration.

    Attributes
    ----------
    matrix : (3, 3) array
        Standard error of every matrix entry (0 for entries the model fixes).
    offset : (3,) array, output units
    offset_tc, gain_tc : (3,) arrays or None
        Of the temperature terms, when fitted.
    covariance : (p, p) array
        Of the model parameters `names`, in the fit's normalised coordinates.
    names : tuple of str
    calibration_covariance : (12, 12) array, optional
        Of the matrix (row by row) and the offset, output units (what a gyroscope fitted
        on this calibration propagates into its own uncertainty).
    """

    matrix: np.ndarray
    offset: np.ndarray
    covariance: np.ndarray
    names: tuple[str, ...]
    offset_tc: np.ndarray | None = None
    gain_tc: np.ndarray | None = None
    calibration_covariance: np.ndarray | None = None


@dataclass(frozen=True)
class Coverage:
    """How well the still periods cover the sphere of orientations.

    Attributes
    ----------
    reach : (3, 2) array
        Per axis, the largest component of the gravity direction along +axis and -axis
        (1 means a period had that axis straight up / down).
    octants : (8,) int array
        Periods per octant of the sphere.
    distinct : int
        Number of distinct orientations (directions more than 10 degrees apart).
    """

    reach: np.ndarray
    octants: np.ndarray
    distinct: int

    def missing(self, level: float = 0.7) -> list[str]:
        """Axis directions no period points within ~45 degrees of (e.g. ["+x", "-y"])."""
        out = []
        for k, ax in enumerate("xyz"):
            if self.reach[k, 0] < level:
                out.append(f"+{ax}")
            if self.reach[k, 1] < level:
                out.append(f"-{ax}")
        return out


@dataclass(frozen=True)
class Diagnostics:
    """How the fit went.

    Attributes
    ----------
    n_periods, n_samples : int
        Still periods and samples used.
    residuals_mg : (k,) array
        |f| - g of every period after calibration, mg (vector norm of the error for `full`).
    residuals_before_mg : (k,) array or None
        The same before calibration, when the raw units are g or m/s^2 (None for counts).
    rms_before_mg, rms_after_mg : float
        Weighted RMS of the above (before is NaN for counts).
    scatter_mg : float
        Extra per-period scatter tau beyond the sample noise, mg.
    inliers : (k,) bool array
        Periods within 3 sigma after the fit.
    dop : dict of str to float
        Geometric dilution of precision per parameter (1-3 is good, > 30 unobservable).
    condition : float
        Condition number of the normal matrix (normalised coordinates).
    iterations : int
    converged : bool
    coverage : Coverage
    mean_abs_before_mg, mean_abs_after_mg : float
        GGIR's figure: mean of | |f| - g | over the still periods, mg.
    held_out_mg : float
        RMS norm error on still periods left out of the fit (5-fold cross-validation,
        periods interleaved in time), mg: what the calibration does on data it has not seen.
    hours_still : float
        Total length of the still periods used, hours.
    identifiability : Identifiability or None
        The geometry's verdict on every parameter (`dop` and `condition` as a record, with
        the poses that would firm up the weak ones).
    """

    n_periods: int
    n_samples: int
    residuals_mg: np.ndarray
    residuals_before_mg: np.ndarray | None
    rms_before_mg: float
    rms_after_mg: float
    scatter_mg: float
    inliers: np.ndarray
    dop: dict[str, float]
    condition: float
    iterations: int
    converged: bool
    coverage: Coverage
    solver: str
    loss: str
    mean_abs_before_mg: float = float("nan")
    mean_abs_after_mg: float = float("nan")
    held_out_mg: float = float("nan")
    hours_still: float = float("nan")
    identifiability: Identifiability | None = None


@dataclass(frozen=True)
class TemperatureChoice:
    """Whether temperature terms were fitted, and why.

    Attributes
    ----------
    fitted : bool
    reason : str
        Why, in words: "as asked", what the still periods lack ("the still periods have
        no temperature reading"), or the held-out errors with and without the terms (in
        mg; `text` renders them in the output units).
    held_out_with_mg, held_out_without_mg : float
        The held-out errors of the fits with and without the terms, mg, where the choice
        compared them (NaN otherwise).
    stated : bool
        Whether the result's message states the choice (not where the terms were fitted
        or left out as asked, or there was nothing to decide).
    terms : str
        What the terms are ("temperature terms"; GGIR's method fits "temperature offsets").
    """

    fitted: bool
    reason: str
    held_out_with_mg: float = float("nan")
    held_out_without_mg: float = float("nan")
    stated: bool = True
    terms: str = "temperature terms"

    kind = "temperature"

    @classmethod
    def by_held_out(cls, fitted: bool, with_mg: float, without_mg: float) -> TemperatureChoice:
        """The choice made on the two held-out errors (mg)."""
        return cls(fitted, cls(fitted, "", with_mg, without_mg).text("g"), with_mg, without_mg)

    def text(self, units: str = "g") -> str:
        """Why, with errors in the natural unit of output `units`."""
        if not (np.isfinite(self.held_out_with_mg) and np.isfinite(self.held_out_without_mg)):
            return self.reason
        eu, f = error_unit(units)
        return (f"held-out error {self.held_out_with_mg * f:.3g} {eu} with temperature terms, "
                f"{self.held_out_without_mg * f:.3g} {eu} without")

    def sentence(self, units: str = "g") -> str | None:
        """The choice as the result's message states it (None: not stated)."""
        if not self.stated:
            return None
        head = f"{self.terms} fitted" if self.fitted else f"no {self.terms}"
        return f"{head} ({self.text(units)})"

    def __str__(self) -> str:
        head = f"{self.terms} fitted" if self.fitted else f"no {self.terms}"
        return f"{head} ({self.reason})"


SHIFT_MG = 10.0  # an offset moved further than this by the model's choice is worth a word
#                  (10 mg: the error GGIR accepts after calibration)


@dataclass(frozen=True, eq=False)
class CrossAxisChoice:
    """Whether the cross-axis terms were fitted (the triangular model) or left out (the
    gain model), why, and what leaving them out does: the rule of `accelcal.fit.fit` with
    the default model (`accelcal.fit._crossaxis`). Fields, not prose: `text` renders them.

    Attributes
    ----------
    fitted : bool
    basis : {"geometry", "held_out", "weak", "no_gain_fit"}
        Why: the periods' geometry determines the terms (dilution of precision up to
        `accelcal.estimate.DOP_GEOMETRY`); it determines them weakly but they cut the
        held-out error by 15 % or more; weakly, and they do not (the gain model is fitted);
        the gain model cannot be fitted to the periods.
    dop : float
        The largest dilution of precision among the triangular model's 9 parameters.
    worst : str
        The parameter it belongs to ("M_yz").
    held_out_mg : float
        Held-out error of the triangular model (with the terms), mg.
    held_out_gain_mg : float
        Held-out error of the gain model on the same periods (without them), mg; NaN when
        the gain model cannot be fitted to them.
    offset_shift_mg : (3,) array
        The gain model's offsets minus the triangular model's, mg: how far the offsets
        move when the terms are left out (NaN without a gain fit).
    predicted_shift_mg : (3,) array
        The same shift as the triangular fit's covariance predicts it (restricted least
        squares: the offsets' mean given cross-axis terms of zero), mg; it is large where
        the terms correlate with the offsets over the periods' directions.
    correlation : float
        The largest correlation (signed) of a cross-axis term with an offset, in the
        triangular fit's covariance.
    pair : tuple of str
        The two parameters it is between (("M_xy", "B_y")).
    largest : tuple of (str, float, float)
        The largest cross-axis angle: its axes ("x-y"), degrees and 1 sigma, degrees.
    """

    fitted: bool
    basis: str
    dop: float
    worst: str
    held_out_mg: float
    held_out_gain_mg: float
    offset_shift_mg: np.ndarray
    predicted_shift_mg: np.ndarray
    correlation: float
    pair: tuple[str, str]
    largest: tuple[str, float, float]

    @property
    def moves_offsets(self) -> bool:
        """Whether leaving the terms out moves an offset by more than `SHIFT_MG` (10 mg)."""
        return bool(np.nanmax(np.abs(self.offset_shift_mg), initial=0.0) > SHIFT_MG)

    @property
    def explained(self) -> bool:
        """Whether the terms' correlation with the offsets explains how far the offsets
        move: the shift the triangular fit's covariance predicts for a model without them
        is within half the observed shift of it. Otherwise the gain model simply does not
        fit these periods (its offsets take up its misfit), which says nothing about the
        offsets fitted."""
        obs, pred = np.asarray(self.offset_shift_mg), np.asarray(self.predicted_shift_mg)
        ok = np.isfinite(obs) & np.isfinite(pred)
        return bool(ok.all() and np.linalg.norm(pred - obs) <= 0.5 * np.linalg.norm(obs))

    @property
    def reason(self) -> str:
        """Why, in words, with errors in mg (`text` for other units)."""
        return self.text("g")

    def text(self, units: str = "g") -> str:
        """Why, in words, with errors in the natural unit of output `units`."""
        eu, f = error_unit(units)
        name, angle, sigma = self.largest
        biggest = f"{name} {plus_minus(angle, sigma, sep=' +- ')} degree the largest"
        where = f"{self.worst}, dilution of precision {self.dop:.0f}"
        head = {
            "geometry": "the still periods' geometry determines them (dilution of precision "
                        f"up to {self.dop:.1f}), {biggest}",
            "held_out": "the still periods' geometry determines the triangular model only "
                        f"weakly ({where}), and its cross-axis terms cut the held-out error by "
                        f"{100 * (1 - self.held_out_mg / self.held_out_gain_mg):.0f} %, "
                        f"{biggest}",
            "weak": "the still periods' geometry determines the triangular model only weakly "
                    f"({where}) and " + ("too few still periods for a held-out error"
                                         if not np.isfinite(self.held_out_mg
                                                            * self.held_out_gain_mg)
                                         else "they do not cut the held-out error by 15 %"),
            "no_gain_fit": "the gain model cannot be fitted to these still periods",
        }[self.basis]
        if self.basis == "no_gain_fit":
            return head
        mv = ", ".join(f"{v * f:+.1f}" for v in self.offset_shift_mg)
        text = (f"{head}; held-out error {self.held_out_mg * f:.3g} {eu} with them, "
                f"{self.held_out_gain_mg * f:.3g} {eu} without (the gain model), whose "
                f"offsets differ by ({mv}) {eu}")
        if self.moves_offsets and self.explained:
            pred = ", ".join(f"{v * f:+.1f}" for v in self.predicted_shift_mg)
            text += (f": over these still periods' directions the terms correlate with the "
                     f"offsets ({self.pair[0]} with {self.pair[1]} {self.correlation:+.2f}), "
                     f"so a model without them takes them up in its offsets (the triangular "
                     f"fit's covariance predicts ({pred}) {eu})")
        return text

    kind = "cross_axis"

    def sentence(self, units: str = "g") -> str | None:
        """The choice as the result's message states it: always when the gain model is
        fitted instead; when the terms are fitted, only where leaving them out would move
        the offsets by more than `SHIFT_MG` for a reason the covariance explains (None
        otherwise)."""
        head = "cross-axis terms fitted" if self.fitted else "cross-axis terms not fitted"
        if not self.fitted:
            return f"{head} ({self.text(units)}); the gain model is fitted"
        if self.moves_offsets and self.explained:
            return f"{head} ({self.text(units)})"
        return None

    def __str__(self) -> str:
        head = "cross-axis terms fitted" if self.fitted else "cross-axis terms not fitted"
        return f"{head} ({self.reason})"

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready fields."""
        return {"fitted": self.fitted, "basis": self.basis, "reason": self.reason,
                "dop": _num(self.dop), "worst": self.worst,
                "held_out_mg": _num(self.held_out_mg),
                "held_out_gain_mg": _num(self.held_out_gain_mg),
                "offset_shift_mg": [_num(x) for x in self.offset_shift_mg],
                "predicted_shift_mg": [_num(x) for x in self.predicted_shift_mg],
                "correlation": _num(self.correlation), "pair": list(self.pair),
                "largest": {"axes": self.largest[0], "deg": _num(self.largest[1]),
                            "sigma_deg": _num(self.largest[2])}}


class _StillDecision:
    """What the still detector's decisions share: the warning each raises."""

    kind: str

    def sentence(self, units: str = "g") -> str:
        raise NotImplementedError

    @property
    def fix(self) -> str | Hinted:
        raise NotImplementedError

    def notice(self) -> Notice:
        """The decision as the warning it raises."""
        return Notice(self.sentence(), kind=self.kind, fix=self.fix)


@dataclass(frozen=True)
class ThresholdRaised(_StillDecision):
    """The still detector's threshold raised above the noise floor's: the periods at the
    floor's threshold could not determine the model, and those at `threshold` fit cleanly
    (poses held by hand shake more than a sensor at rest).

    Attributes
    ----------
    floor, threshold : float
        The noise floor's threshold and the one used, raw units.
    units : str
        Those raw units.
    """

    floor: float
    threshold: float
    units: str

    kind = "threshold_raised"

    def sentence(self, units: str = "g") -> str:
        """What was decided, in words."""
        return (f"the still periods at the noise floor's threshold ({self.floor:.3g} "
                f"{self.units}) could not determine the model; found them at "
                f"{self.threshold:.3g} (poses held by hand?)")

    @property
    def fix(self) -> str:
        return "hold the sensor steadier, or rest it on something for each pose"

    def to_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, "floor": _num(self.floor),
                "threshold": _num(self.threshold), "units": self.units}


@dataclass(frozen=True)
class WindowsShortened(_StillDecision):
    """The still detector's windows shortened: the periods in the default windows could
    not determine the model and held too little of the recording, and those in shorter
    windows fit cleanly (a sensor turned by hand with short pauses).

    Attributes
    ----------
    default_window, default_min_duration : float
        The default window and shortest period, s.
    default_periods : int
        The periods found with them.
    window, min_duration : float
        The window and shortest period used, s.
    periods : int
        The periods found with those.
    """

    default_window: float
    default_min_duration: float
    default_periods: int
    window: float
    min_duration: float
    periods: int

    kind = "windows_shortened"

    def sentence(self, units: str = "g") -> str:
        """What was decided, in words."""
        return (f"the still periods in {self.default_window:g}-s windows "
                f"({self.default_min_duration:g} s or more) could not determine the model "
                f"({self.default_periods} found); found {self.periods} in {self.window:g}-s "
                f"windows ({self.min_duration:g} s or more: short pauses between turns?)")

    @property
    def fix(self) -> Hinted:
        return hinted("hold each pose for 2 s or more, or give ", Hint("window", self.window),
                      " ", Hint("min_duration", self.min_duration),
                      " to choose these windows yourself")

    def to_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, "default_window": self.default_window,
                "default_min_duration": self.default_min_duration,
                "default_periods": self.default_periods, "window": self.window,
                "min_duration": self.min_duration, "periods": self.periods}


StillChoice = ThresholdRaised | WindowsShortened


def stated(verdict: str, decisions: tuple[Any, ...], units: str) -> str:
    """The one formatter of a result's decisions: the fit's `verdict`, then each decision's
    sentence that is stated (in the order they were made), joined by "; ".

    >>> stated("calibration fitted", (ThresholdRaised(0.01, 0.04, "g"),), "g")[:60]
    "calibration fitted; the still periods at the noise floor's t"
    """
    said = [s for d in decisions if (s := d.sentence(units))]
    return "; ".join([verdict, *said]) if said else verdict


@dataclass(frozen=True, eq=False)
class CalibrationResult:
    """A calibration with its uncertainty, diagnostics and provenance.

    `warnings` holds the fit's warnings as `accelcal.Notice` records: each is its text (a
    ``str``) with a machine-readable ``kind`` ("coverage", "weak", "redundancy",
    "outliers") and the ``fix`` it suggests. `temperature_choice` records whether
    temperature terms were fitted and why (`accelcal.fit.fit` sets it; None where no choice
    was recorded, as for GGIR's method), `cross_axis_choice` the same of the cross-axis
    terms (set by `accelcal.fit.fit` for the triangular model; None for a model asked
    otherwise), `still_choices` the still detector's own (a threshold raised, windows
    shortened: `ThresholdRaised`, `WindowsShortened`). Decisions are fields, not prose:
    `verdict` is the fit's own sentence, and `message` is it with each decision's sentence
    that is stated, rendered by one formatter (`stated`).
    """

    calibration: Calibration
    uncertainty: Uncertainty
    diagnostics: Diagnostics
    status: Status
    verdict: str
    warnings: tuple[str, ...]
    still: StillPeriods
    provenance: dict[str, Any] = field(default_factory=dict)
    temperature_choice: TemperatureChoice | None = None
    cross_axis_choice: CrossAxisChoice | None = None
    still_choices: tuple[StillChoice, ...] = ()

    @property
    def decisions(self) -> tuple[Any, ...]:
        """The choices made on the way to this result, in the order they were made: the
        temperature terms, the cross-axis terms, then the still detector's own."""
        return tuple(d for d in (self.temperature_choice, self.cross_axis_choice,
                                 *self.still_choices) if d is not None)

    @property
    def message(self) -> str:
        """The fit's `verdict` and the decisions it states (`stated`, the one formatter)."""
        return stated(self.verdict, self.decisions, self.calibration.units)

    def __str__(self) -> str:
        """A short summary: the verdict, the error after, M and B (`details` has the rest)."""
        return short(self)

    def details(self) -> str:
        """Every figure of the fit as aligned lines, 1-sigma beside each parameter (what
        `accelcal calibrate` prints after which model and why, `accelcal.summary.format_result`)."""
        return details(self)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary (the calibration file's contents plus the fit's facts)."""
        d = self.diagnostics
        u = self.uncertainty
        out = self.calibration.to_dict()
        out["uncertainty"] = {"matrix": u.matrix.tolist(), "offset": u.offset.tolist()}
        if u.offset_tc is not None:
            out["uncertainty"]["offset_tc"] = u.offset_tc.tolist()
            out["uncertainty"]["gain_tc"] = u.gain_tc.tolist() if u.gain_tc is not None else None
        out["fit"] = {
            "status": self.status.value,
            "message": self.message,
            "warnings": [str(w) for w in self.warnings],
            "solver": d.solver,
            "loss": d.loss,
            "n_periods": d.n_periods,
            "n_samples": d.n_samples,
            "rms_before_mg": _num(d.rms_before_mg),
            "rms_after_mg": _num(d.rms_after_mg),
            "scatter_mg": _num(d.scatter_mg),
            "mean_abs_before_mg": _num(d.mean_abs_before_mg),
            "mean_abs_after_mg": _num(d.mean_abs_after_mg),
            "held_out_mg": _num(d.held_out_mg),
            "temperature_choice": None if self.temperature_choice is None else {
                "fitted": self.temperature_choice.fitted,
                "reason": self.temperature_choice.reason},
            "cross_axis_choice": None if self.cross_axis_choice is None
            else self.cross_axis_choice.to_dict(),
            "still_choices": [c.to_dict() for c in self.still_choices],
            "hours_still": _num(d.hours_still),
            "iterations": d.iterations,
            "converged": d.converged,
            "condition": _num(d.condition),
            "dop": {k: _num(v) for k, v in d.dop.items()},
            "coverage": {"reach": d.coverage.reach.tolist(),
                         "octants": d.coverage.octants.tolist(),
                         "distinct": d.coverage.distinct},
        }
        out["still"] = {"units": self.still.units, "n": self.still.n.tolist(),
                        "mean": self.still.mean.tolist(),
                        "temperature": [_num(t) for t in self.still.temperature]}
        out["provenance"] = dict(self.provenance)
        return out


def _num(x: float) -> float | None:
    return None if x is None or not np.isfinite(x) else float(x)
