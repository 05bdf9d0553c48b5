"""The options of a calibration, validated once, as frozen specs.

`calibrate`, `fit`, `batch` and the command line take the same options; they are checked
here, in one place, and travel between layers as these values (never as loose keyword
lists). Each spec validates in its constructor, with messages that name the option and
the rule.

>>> FitOptions(model="gain").model
'gain'
>>> FitOptions(model="cube")
Traceback (most recent call last):
...
accelcal._errors.InputError: `model` must be one of sphere, gain, triangular, full, got 'cube'
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from ._errors import InputError
from ._hints import Hint, hinted
from ._units import gravity_for_units

__all__ = [
    "FIT_MODELS",
    "LOSSES",
    "RAW_UNITS",
    "SOLVERS",
    "FitOptions",
    "ReadOptions",
    "StillOptions",
]

FIT_MODELS: tuple[str, ...] = ("sphere", "gain", "triangular", "full")
SOLVERS: tuple[str, ...] = ("lm", "newton")
LOSSES: tuple[str, ...] = ("huber", "cauchy", "soft_l1", "linear")
RAW_UNITS: tuple[str, ...] = ("g", "m/s^2", "counts")


def _one_of(name: str, value: Any, allowed: tuple[str, ...]) -> None:
    if value not in allowed:
        raise InputError(f"`{name}` must be one of {', '.join(allowed)}, got {value!r}")


# the rule as the library's front doors have always worded it (tests and users read them)
_RULES = {"window": "a positive number of seconds", "threshold": "a positive number (raw units)",
          "min_duration": ">= 0 s", "fs": "positive", "gravity": "positive"}


def _positive(name: str, value: Any, *, optional: bool = True, zero: bool = False
              ) -> float | None:
    if value is None and optional:
        return None
    ok = isinstance(value, (int, float)) and not isinstance(value, bool)
    if not ok or not math.isfinite(value) or value < 0 or (value == 0 and not zero):
        raise InputError(f"`{name}` must be {_RULES.get(name, 'a positive number')}, "
                         f"got {value!r}")
    return float(value)


@dataclass(frozen=True)
class FitOptions:
    """How still periods are fitted (see `accelcal.fit.fit` for each option's meaning).

    `gravity` None means standard gravity in `units`; `temperature` None lets the fit
    decide; `raw_units` None takes the still periods' own units.
    """

    model: str = "triangular"
    solver: str = "lm"
    units: str = "g"
    gravity: float | None = None
    loss: str = "huber"
    temperature: bool | None = None
    raw_units: str | None = None

    def __post_init__(self) -> None:
        _one_of("model", self.model, FIT_MODELS)
        _one_of("solver", self.solver, SOLVERS)
        _one_of("loss", self.loss, LOSSES)
        standard = gravity_for_units(self.units)
        if self.gravity is not None:
            g = _positive("gravity", self.gravity)
            if not 0.95 < g / standard < 1.05:  # Earth's gravity varies by 0.5 %
                raise InputError(
                    f"`gravity` {g:g} is not a local gravity in {self.units} (standard: "
                    + hinted(f"{standard:g}); give it in the output units (", Hint("units"),
                             ")"))
            object.__setattr__(self, "gravity", g)
        if self.solver == "newton" and (self.model == "full" or self.temperature):
            raise InputError(hinted("solver 'newton' fits the sphere, gain and triangular "
                                    "models without temperature terms; use ",
                                    Hint("solver", "lm")))
        if self.raw_units is not None:
            _one_of("raw_units", self.raw_units, RAW_UNITS)
        if self.temperature is not None:
            object.__setattr__(self, "temperature", bool(self.temperature))

    @property
    def g(self) -> float:
        """Local gravity in the output units."""
        return gravity_for_units(self.units) if self.gravity is None else self.gravity


@dataclass(frozen=True)
class StillOptions:
    """How still periods are found (see `accelcal.find_still`)."""

    window: float = 1.0
    threshold: float | None = None
    min_duration: float = 2.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "window", _positive("window", self.window, optional=False))
        object.__setattr__(self, "threshold", _positive("threshold", self.threshold))
        object.__setattr__(self, "min_duration",
                           _positive("min_duration", self.min_duration, optional=False,
                                     zero=True))


@dataclass(frozen=True)
class ReadOptions:
    """How a file or array is read: sample rate, columns, whether rows are poses, and the
    zone of its clock."""

    fs: float | None = None
    columns: Any = None
    points: bool = False
    timezone: str | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "fs", _positive("fs", self.fs))
        cols = self.columns
        if isinstance(cols, Mapping):
            object.__setattr__(self, "columns", dict(cols))
        elif cols is not None and not isinstance(cols, str):
            object.__setattr__(self, "columns", list(cols))
        object.__setattr__(self, "points", bool(self.points))
        if self.timezone is not None:
            from ._clock import zone_keyword

            object.__setattr__(self, "timezone", zone_keyword(self.timezone))
