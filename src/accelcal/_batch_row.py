"""One file's row of a batch: its fields declared once, the summary's columns derived.

`BatchRow` is what a batch knows of one input: what was read of it, the fit's figures, GGIR's
row, the verdict and its outputs. Each field declares its type (``str``, ``int`` or
``float``, or None where unknown), its meaning and its column in the summary (the field's
name, or a dotted name for GGIR's: ``ggir.scale_x``). The polars schema of the summary
(`schema`), the summary frame (`frame`) and the record a file's outputs keep on disk
(`BatchRow.to_record`, read back by `BatchRow.from_record`) all follow from the fields, in
their order; the record is the row's columns and values as JSON, as every accelcal batch
has written it, and under ``"hints"`` the parts of each text that names a parameter (a
`Hinted`: words and hints), so that a row read back renders its hints as the first run did
(as flags at the command line).
"""

from __future__ import annotations

import dataclasses
import functools
import typing
from collections.abc import Mapping, Sequence
from typing import Any

from ._hints import Hint, Hinted

__all__ = ["GGIR_COLUMNS", "BatchRow", "Column", "columns", "frame", "schema"]


def _col(meaning: str, column: str | None = None) -> Any:
    """A field of the row: None until known, its `meaning`, its summary `column` (default:
    the field's name)."""
    return dataclasses.field(default=None, metadata={"meaning": meaning, "column": column})


def _ggir(column: str, meaning: str) -> Any:
    """A field of GGIR's row of the file, column ``ggir.<column>``."""
    return _col(f"GGIR's row (with ggir_coefficients): {meaning}", f"ggir.{column}")


@dataclasses.dataclass
class BatchRow:
    """One file's row of a batch summary (and the record its outputs keep).

    Every field is None until known; `columns` gives each one's type, meaning and summary
    column. A refused or failed file's row keeps what was read of it.
    """

    file: str | None = _col("the input's path, as the batch expanded it")
    device: str | None = _col("the device, as its file names it")
    serial: str | None = _col("the device's serial number")
    start: str | None = _col(
        "the first time, ISO 8601 with the clock's offset (a device's clock reading in its "
        "zone, epoch seconds in the zone given or UTC; no offset for a device clock of "
        "unknown zone; null for times that are not dates)")
    end: str | None = _col("the last time, as `start`")
    timezone: str | None = _col("the zone of the clock: the one given, else the file's")
    fs: float | None = _col("the sample rate, Hz")
    samples: int | None = _col("the samples read")
    hours: float | None = _col("the samples' span, hours (samples / fs)")
    still_periods: int | None = _col("the still periods fitted (or judged, when refused)")
    error_before_mg: float | None = _col("RMS of |f| - g over the still periods before, mg")
    error_after_mg: float | None = _col("RMS of |f| - g over the still periods after, mg")
    mean_abs_before_mg: float | None = _col("GGIR's mean | |f| - g | before, mg")
    mean_abs_after_mg: float | None = _col("GGIR's mean | |f| - g | after, mg")
    held_out_mg: float | None = _col("the error on still periods left out of the fit, mg")
    coefficients: str | None = _col(
        "the calibration's model, matrix, offset, units, raw units and temperature terms "
        "(JSON text)")
    uncertainty_mg: float | None = _col("the largest 1-sigma of the offsets, mg")
    verdict: str | None = _col("what became of the file (`Verdict`'s value)")
    message: str | None = _col("the fit's warnings, or the refusal's or failure's message")
    reason: str | None = _col(
        "the fit's message, or the refusal's machine-readable reason and its text")
    warnings: str | None = _col("the warnings' texts, joined by ' | '")
    size: int | None = _col("the input's size, bytes")
    mtime_ns: int | None = _col("the input's modification time, ns since 1970")
    sha256: str | None = _col("the input's SHA-256 (hex)")
    name: str | None = _col("the outputs' name: the input's stem, made unique")
    calibration: str | None = _col("the calibration JSON's file name in the folder")
    calibrated: str | None = _col(
        "the calibrated recording's file name (a refused file's uncalibrated copy)")
    options: str | None = _col("the calibration options the record was computed with (JSON)")
    seconds: float | None = _col("the time the file took, s")
    finished: str | None = _col("when the file finished, ISO 8601 UTC")
    ggir_scale_x: float | None = _ggir("scale_x", "scale of x")
    ggir_scale_y: float | None = _ggir("scale_y", "scale of y")
    ggir_scale_z: float | None = _ggir("scale_z", "scale of z")
    ggir_offset_x: float | None = _ggir("offset_x", "offset of x, g")
    ggir_offset_y: float | None = _ggir("offset_y", "offset of y, g")
    ggir_offset_z: float | None = _ggir("offset_z", "offset of z, g")
    ggir_temperature_offset_x: float | None = _ggir(
        "temperature_offset_x", "offset drift of x, g per degC")
    ggir_temperature_offset_y: float | None = _ggir(
        "temperature_offset_y", "offset drift of y, g per degC")
    ggir_temperature_offset_z: float | None = _ggir(
        "temperature_offset_z", "offset drift of z, g per degC")
    ggir_mean_temp: float | None = _ggir("mean_temp", "the temperature of no drift, degC")
    ggir_error_start_mg: float | None = _ggir(
        "error_start_mg", "the error on GGIR's 10-s windows before, mg (cal.error.start)")
    ggir_error_end_mg: float | None = _ggir(
        "error_end_mg", "the error GGIR's row leaves on its windows, mg (cal.error.end)")
    ggir_windows: int | None = _ggir("windows", "GGIR's 10-s still windows")
    ggir_hours: float | None = _ggir("hours", "the hours GGIR's pass read")
    ggir_full_error_mg: float | None = _ggir(
        "full_error_mg", "the error this calibration leaves on GGIR's windows, mg")
    ggir_loss_mg: float | None = _ggir(
        "loss_mg", "how much more error GGIR's row leaves than this calibration, mg")
    ggir_message: str | None = _ggir(
        "message", "GGIR's QCmessage and whose coefficients they are (set when it ran)")

    @property
    def ggir_ran(self) -> bool:
        """Whether GGIR's pass ran on the file (its message is set whatever it found)."""
        return self.ggir_message is not None

    def update(self, fields: Mapping[str, Any]) -> None:
        """Set the fields of summary `columns` to their values (a column not of the row is
        an error: no value is lost to a misspelled name)."""
        by_column = _by_column()
        for column, value in fields.items():
            setattr(self, by_column[column].field, value)

    def to_record(self, *, hints: bool = False) -> dict[str, Any]:
        """The row as its record holds it: ``{column: value}`` for every column, in order;
        with `hints`, also ``"hints": {column: parts}`` for each text that names a
        parameter (read back by `from_record`)."""
        out = {c.name: getattr(self, c.field) for c in columns()}
        if hints:
            kept = {c.name: _parts_json(v) for c in columns()
                    if isinstance(v := getattr(self, c.field), Hinted) and v.hints}
            kept = {k: v for k, v in kept.items() if v is not None}
            if kept:
                out["hints"] = kept
        return out

    @classmethod
    def from_record(cls, record: Any) -> BatchRow | None:
        """The row of a record's ``{column: value}`` object, or None unless it is one: the
        file, name, options and verdict given, every column's value of its type (or
        null); columns not of the row are left out, those missing are None."""
        if not isinstance(record, dict) or any(record.get(k) is None for k in _REQUIRED):
            return None
        if not all(_is_of(record.get(c.name), c.type) for c in columns()):
            return None
        row = cls.from_summary(record)
        hints = record.get("hints")
        for c in columns() if isinstance(hints, dict) else ():
            text = _hinted_json(hints.get(c.name))
            if text is not None and text == getattr(row, c.field):  # the words agree
                setattr(row, c.field, text)
        return row

    @classmethod
    def from_summary(cls, values: Mapping[str, Any]) -> BatchRow:
        """The row of a summary's ``{column: value}`` (its columns of the row, unchecked)."""
        return cls(**{c.field: values.get(c.name) for c in columns()})


_REQUIRED = ("file", "name", "options", "verdict")


@dataclasses.dataclass(frozen=True)
class Column:
    """One column of the summary: the `BatchRow` field it holds, its `name` in the summary
    and the record, its Python `type` (the values are that or None) and its `meaning`."""

    field: str
    name: str
    type: type
    meaning: str


@functools.cache
def columns() -> tuple[Column, ...]:
    """The summary's columns, in order: one per field of `BatchRow`."""
    hints = typing.get_type_hints(BatchRow)
    out = []
    for f in dataclasses.fields(BatchRow):
        kind = next(t for t in typing.get_args(hints[f.name]) if t is not type(None))
        out.append(Column(f.name, f.metadata["column"] or f.name, kind, f.metadata["meaning"]))
    return tuple(out)


@functools.cache
def _by_column() -> dict[str, Column]:
    return {c.name: c for c in columns()}


GGIR_COLUMNS: tuple[str, ...] = tuple(  # GGIR's row of a file (`_batch_cohort.ggir_fields`)
    f.metadata["column"] for f in dataclasses.fields(BatchRow) if f.name.startswith("ggir_"))


def _is_of(value: Any, kind: type) -> bool:
    """Whether a JSON value is None or of the column's type (an int is a float, a bool is no
    number; integers in the 64-bit range)."""
    if value is None:
        return True
    if isinstance(value, bool):
        return False
    if kind is int:
        return isinstance(value, int) and -(2**63) <= value < 2**63
    if kind is float:
        return isinstance(value, (int, float))
    return isinstance(value, kind)


_JSON_VALUES = (str, int, float, bool)


def _parts_json(text: Hinted) -> list[Any] | None:
    """A hinted text's parts as JSON: words as strings, each hint as ``{"hint": name}``
    with its ``"value"`` (none for ``...``) and ``"shown"``; None when a value is not a
    JSON scalar."""
    out: list[Any] = []
    for p in text.parts:
        if isinstance(p, str):
            out.append(p)
            continue
        if p.value is not ... and not isinstance(p.value, _JSON_VALUES):
            return None
        item: dict[str, Any] = {"hint": p.name}
        if p.value is not ...:
            item["value"] = p.value
        if p.shown is not None:
            item["shown"] = p.shown
        out.append(item)
    return out


def _hinted_json(parts: Any) -> Hinted | None:
    """The `Hinted` of `_parts_json`'s list, or None unless it is one."""
    if not isinstance(parts, list):
        return None
    out: list[str | Hint] = []
    for p in parts:
        if isinstance(p, str):
            out.append(p)
        elif (isinstance(p, dict) and isinstance(p.get("hint"), str)
              and set(p) <= {"hint", "value", "shown"}
              and isinstance(p.get("value", ""), _JSON_VALUES)
              and isinstance(p.get("shown", ""), str)):
            out.append(Hint(p["hint"], p.get("value", ...), p.get("shown")))
        else:
            return None
    return Hinted(out)


def schema() -> dict[str, Any]:
    """The polars schema of the summary: each column's name and type."""
    import polars as pl

    types = {str: pl.String, int: pl.Int64, float: pl.Float64}
    return {c.name: types[c.type] for c in columns()}


def frame(rows: Sequence[BatchRow]) -> Any:
    """The summary's polars DataFrame of `rows`, in their order."""
    import polars as pl

    return pl.DataFrame([r.to_record() for r in rows], schema=schema())
