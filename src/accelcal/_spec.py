"""The options of one calibration as one value: how it is read, how its still periods are
found, how they are fitted, and by which method.

`calibrate` and `batch` keep their keyword signatures; each builds a `CalibrateSpec` at its
door from its own arguments (`from_arguments`), so the options are validated once, in
`accelcal.options`, and travel inward (to the workers of a batch too) as this value.

>>> spec = CalibrateSpec.from_arguments({"model": "gain", "window": 2.0, "data": None})
>>> spec.fit.model, spec.still.window, spec.method
('gain', 2.0, 'accelcal')
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import Any

from ._errors import InputError
from .options import FitOptions, ReadOptions, StillOptions

__all__ = ["METHODS", "CalibrateSpec"]

METHODS: tuple[str, ...] = ("accelcal", "ggir")
_GROUPS = {"fit": FitOptions, "still": StillOptions, "read": ReadOptions}


@dataclass(frozen=True)
class CalibrateSpec:
    """Everything `calibrate` is asked to do besides the data (see its parameters)."""

    fit: FitOptions = field(default_factory=FitOptions)
    still: StillOptions = field(default_factory=StillOptions)
    read: ReadOptions = field(default_factory=ReadOptions)
    method: str = "accelcal"

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise InputError(f"`method` must be 'accelcal' or 'ggir', got {self.method!r}")

    @classmethod
    def from_arguments(cls, arguments: Mapping[str, Any]) -> CalibrateSpec:
        """The spec of a front door's arguments (its ``locals()`` on entry): each option
        goes to the group that has a field of its name; other names are not options."""
        groups = {name: group(**{f.name: arguments[f.name] for f in fields(group)
                                 if f.name in arguments})
                  for name, group in _GROUPS.items()}
        return cls(**groups, method=arguments.get("method", "accelcal"))

    @staticmethod
    def keyword_names() -> tuple[str, ...]:
        """Every option's keyword, as `calibrate` takes it."""
        return (*(f.name for g in _GROUPS.values() for f in fields(g)), "method")

    def keywords(self) -> dict[str, Any]:
        """The options as `calibrate`'s keywords (validated and normalised)."""
        out = {f.name: getattr(getattr(self, name), f.name)
               for name, group in _GROUPS.items() for f in fields(group)}
        return {**out, "method": self.method}

    def fit_keywords(self) -> dict[str, Any]:
        """The keywords of `accelcal.fit.fit` but `raw_units` (found with the periods)."""
        return {f.name: getattr(self.fit, f.name) for f in fields(FitOptions)
                if f.name != "raw_units"}
