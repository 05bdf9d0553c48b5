"""What every writer and parser of `accelcal.export` shares: the draft a writer returns,
the ``accelcal-meta`` comment, comment wrapping and assembly, float32 checks."""

from __future__ import annotations

import json
import re
import textwrap
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .._errors import InputError, Notice
from ..model import STANDARD_GRAVITY, Calibration

_META = "accelcal-meta:"
_GYRO_META = "accelcal-gyro-meta:"
_NEGLIGIBLE = 1e-9  # relative size of a matrix term that counts as zero
_SI = {"g": STANDARD_GRAVITY, "m/s^2": 1.0}  # m/s^2 per unit
_KEEP_LINE = re.compile(
    r"\s*(matrix|offset|temperature|g_sensitivity|gyro_(matrix|offset|g_sensitivity)"
    r"|accelcal-(gyro-|mag-)?meta|[MB][gm]? \(double\)|Gg \(double\)):")


@dataclass
class _Draft:
    """A writer's output before assembly: comment lines, data and warnings."""

    notes: list[str]
    body: str
    warnings: list[Notice] = field(default_factory=list)
    dropped_cross_terms: bool = False
    dropped_temperature: bool = False
    dropped_other: bool = False  # another term the target cannot hold (g-sensitivity)
    loss_mg: float | None = None  # the loss the writer measured itself (GGIR's closest form)


def _f32(x: float) -> np.float32:
    with np.errstate(over="ignore"):
        v = np.float32(x)
    if not np.isfinite(v):
        raise InputError(f"{x!r} does not fit a float32: this calibration cannot be exported")
    return v


def _meta_line(cal: Calibration, *, model: str | None = None) -> str:
    d = {
        "model": model or cal.model,
        "units": cal.units,
        "raw_units": cal.raw_units,
        "gravity": cal.gravity,
    }
    return f"{_META} {json.dumps(d, allow_nan=False)}"


def _gyro_meta_line(gyro: Any) -> str:
    """The ``accelcal-gyro-meta`` comment of a gyroscope export: its units."""
    d = {"units": gyro.units, "raw_units": gyro.raw_units}
    return f"{_GYRO_META} {json.dumps(d, allow_nan=False)}"


def _read_gyro_meta(text: str) -> dict[str, Any]:
    m = re.search(r"accelcal-gyro-meta:\s*(\{.*\})", text)
    return {} if m is None else _meta_object(m.group(1), ("units", "raw_units"))


def _read_meta(text: str) -> dict[str, Any]:
    m = re.search(r"accelcal-meta:\s*(\{.*\})", text)
    if m is None:
        return {}
    return _meta_object(m.group(1), ("model", "units", "raw_units", "gravity"))


def _meta_object(text: str, keys: tuple[str, ...]) -> dict[str, Any]:
    try:
        d = json.loads(text)
    except json.JSONDecodeError:
        raise InputError(
            "the `accelcal-meta` comment is not valid JSON: fix or remove it"
        ) from None
    if not isinstance(d, dict):
        raise InputError("the `accelcal-meta` comment must hold a JSON object")
    return {k: d[k] for k in keys if k in d}


def _units_text(cal: Calibration) -> str:
    g = "unknown" if cal.gravity is None else f"{cal.gravity!r} {cal.units}"
    return f"units: raw in {cal.raw_units}, output in {cal.units} (gravity {g})"


def _temperature_dropped(cal: Calibration, target: str) -> Notice:
    assert cal.temperature is not None
    return Notice(
        f"temperature terms dropped ({target} cannot hold accelcal's linear drift): the "
        f"values are correct at T0 = {cal.temperature.t0:g} degC only",
        kind="temperature_dropped", fix="use the sensor near T0, or export the C header")


def _wrap(notes: list[str]) -> list[str]:
    """Wrap comment lines at 92 characters, except those a parser reads back."""
    out: list[str] = []
    for note in notes:
        if _KEEP_LINE.match(note):
            out.append(note)
        else:
            out += textwrap.wrap(
                note, 92, subsequent_indent="  ", break_long_words=False, break_on_hyphens=False
            ) or [""]
    return out


def _assemble(comments: str | None, notes: list[str], body: str) -> str:
    """The file: `body` and the `notes` as comments where the target puts them
    (`accelcal.export._targets.ExportTarget.comments`; None: the body alone)."""
    if comments is None:
        return body
    notes = _wrap(notes)
    if comments == "block":
        lines = "".join(f" * {n.replace('*/', '* /')}".rstrip() + "\n" for n in notes)
        return "/*\n" + lines + " */\n" + body
    text = "".join(f"# {n}".rstrip() + "\n" for n in notes)
    return body + "\n" + text if comments == "after" else text + body


def _build(
    meta: dict[str, Any],
    matrix: Any,
    offset: Any,
    temperature: dict[str, Any] | None = None,
    **defaults: Any,
) -> Calibration:
    d = {**defaults, **meta}
    d.update(
        matrix=np.asarray(matrix, dtype=float).tolist(),
        offset=np.asarray(offset, dtype=float).tolist(),
        temperature=temperature,
    )
    return Calibration.from_dict(d)
