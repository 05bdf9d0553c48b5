"""The facts of a cohort study's batch summary, and GGIR's coefficient table of a batch.

A batch's summary row holds, beside the fit's figures, what a cohort study checks of each
recording: its device, the first and last time (ISO 8601 with the clock's offset: a
device's local clock in its zone, epoch seconds in UTC or the zone given), its sample
rate, GGIR's error before and after (mean | |f| - g |), the held-out error, the
coefficients (GGIR's form and the full matrix), the decision's reason and the warnings as
plain text. What was read of a file that is then refused (its samples, hours,
device) stays in its row: `Seen` watches the chunks the calibration reads.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

from ._batch_row import GGIR_COLUMNS, BatchRow
from ._hints import joined, squeezed

_CALIBRATION_KEYS = ("model", "matrix", "offset", "units", "raw_units", "temperature")


class Seen:
    """What the calibration of one file read: samples, first and last time, metadata.

    `watch` wraps a `RecordingStream` so that every pass over it is counted (the largest
    pass counts: a pass stopped early counts less); the stream's data are not touched.
    """

    def __init__(self) -> None:
        self.samples = 0
        self.first: float | None = None
        self.last: float | None = None
        self.fs: float | None = None
        self.metadata: Mapping[str, Any] = {}

    def forget(self) -> None:
        """As new: nothing read (a file whose calibration must not count)."""
        self.samples, self.first, self.last, self.fs = 0, None, None, None
        self.metadata = {}

    def watch(self, stream: Any) -> Any:
        """`stream`, its passes observed."""
        self.fs = stream.fs
        self.metadata = dict(stream.metadata or {})
        opened = stream.open_chunks
        return dataclasses.replace(stream, open_chunks=lambda: self._pass(opened()))

    def _pass(self, chunks: Any) -> Iterator[Any]:
        n = 0
        for chunk in chunks:
            n += len(chunk)
            if chunk.time is not None and len(chunk) and math.isfinite(chunk.time[0]) \
                    and math.isfinite(chunk.time[-1]):
                t0, t1 = float(chunk.time[0]), float(chunk.time[-1])
                self.first = t0 if self.first is None else min(self.first, t0)
                self.last = t1 if self.last is None else max(self.last, t1)
            self.samples = max(self.samples, n)
            yield chunk

    def fields(self) -> dict[str, Any]:
        """The summary columns of what was read (those a refused file's row keeps too)."""
        meta = self.metadata
        serial, device = meta.get("serial"), meta.get("device")
        zone = meta.get("zone") or meta.get("timezone")
        local = bool(meta.get("time_is_local"))
        fs = self.fs if self.fs and math.isfinite(self.fs) else None
        out: dict[str, Any] = {
            "serial": None if serial is None else str(serial),
            "device": None if device is None else str(device),
            "fs": fs, "start": _iso(self.first, local, meta.get("zone")),
            "end": _iso(self.last, local, meta.get("zone"), first=self.first),
            "timezone": None if zone in (None, "") else str(zone)}
        if self.samples:
            out["samples"] = self.samples
            out["hours"] = self.samples / fs / 3600.0 if fs else None
        return out


def _iso(t: float | None, local: bool = False, zone: str | None = None,
         first: float | None = None) -> str | None:
    """ISO 8601 text of float time `t` as its clock tells it (`accelcal._clock.instant_text`):
    true epoch seconds in `zone`, else UTC ("Z"); a device's local clock (`local`, as its
    readers state, on its zone's offset at its `first` reading) in its zone's local time,
    or without any offset (unknown zone)."""
    from ._clock import instant_text

    return instant_text(t, local=local, zone=zone, first=first)


def result_fields(res: Any, finite: Any) -> dict[str, Any]:
    """The cohort columns of a calibrated file's result `res` (`finite`: NaN to None)."""
    d = res.diagnostics
    doc = res.calibration.to_dict()
    return {
        "mean_abs_before_mg": finite(d.mean_abs_before_mg),
        "mean_abs_after_mg": finite(d.mean_abs_after_mg),
        "held_out_mg": finite(d.held_out_mg),
        "coefficients": json.dumps({k: doc[k] for k in _CALIBRATION_KEYS}),
        "reason": res.message or None}


def ggir_fields(res: Any, windows: Any, finite: Any) -> dict[str, Any]:
    """GGIR's row of a file: the calibration `res` where it is of GGIR's form, else GGIR's
    own fit `windows` (`calibrate(..., method="ggir")` of the same file); with the errors
    it leaves on GGIR's 10-s windows (those `windows` was fitted on), the error of `res`
    there (``ggir.full_error_mg``) and how much more GGIR's row leaves (``ggir.loss_mg``).

    `res` is None for a file accelcal refused; `windows` is the exception of a file GGIR's
    method refuses: its text becomes the message, and the row has no coefficients."""
    import numpy as np

    from ._units import to_mg
    from .ggir import exact_form, to_ggir

    out: dict[str, Any] = dict.fromkeys(GGIR_COLUMNS)
    if isinstance(windows, BaseException):
        out["ggir.message"] = f"recalibration not done: {' '.join(str(windows).split())}"
        return out
    still = windows.still
    own = res is not None and exact_form(res.calibration) is not None
    coef = to_ggir(res.calibration if own else windows.calibration, still.mean,
                   still.temperature)
    for name, v in (("scale", coef.scale), ("offset", coef.offset),
                    ("temperature_offset", coef.temperature_offset)):
        out.update({f"ggir.{name}_{a}": finite(float(x)) for a, x in zip("xyz", v, strict=True)})
    full = coef.error_end_mg if own else math.nan
    if res is not None and not own:  # accelcal's calibration on GGIR's windows
        cal = res.calibration
        f = cal.apply(still.mean, still.temperature if cal.temperature is not None else None)
        full = float(np.mean(np.abs(np.linalg.norm(f, axis=1) - cal.gravity))) \
            * to_mg(cal.units)
    samples, fs = windows.provenance.get("samples"), windows.provenance.get("fs")
    out.update({
        "ggir.mean_temp": finite(coef.mean_temp), "ggir.windows": coef.periods,
        "ggir.error_start_mg": finite(coef.error_start_mg),
        "ggir.error_end_mg": finite(coef.error_end_mg),
        "ggir.hours": samples / fs / 3600.0 if samples and fs else None,
        "ggir.full_error_mg": finite(full), "ggir.loss_mg": finite(coef.error_end_mg - full),
        "ggir.message": _qc_message(coef, own)})
    return out


def _qc_message(coef: Any, own: bool) -> str:
    """GGIR's QCmessage for a row (GGIR's rule: done when the error falls, to below 10 mg),
    and whose coefficients they are."""
    start, end = coef.error_start_mg, coef.error_end_mg
    if not end < start:
        done = "recalibration not done because recalibration does not decrease error"
    elif end < 10.0:
        done = "recalibration done, no problems detected"
    else:
        done = ("recalibration attempted with all available data, but possibly not good "
                "enough: check the calibration error")
    how = "accelcal's calibration, of GGIR's form" if own else \
        "GGIR's method on its 10-s still windows"
    return f"{done} ({how}, by accelcal)"


def error_reason(exc: BaseException, text: str) -> dict[str, Any]:
    """The reason column of a refusal or failure (its machine-readable reason first) and the
    still periods it judged."""
    reason = getattr(exc, "reason", None)
    out: dict[str, Any] = {"reason": f"{reason}: " + text if reason else text}
    periods = getattr(exc, "periods", None)
    if isinstance(periods, int) and not isinstance(periods, bool):
        out["still_periods"] = periods
    return out


def warning_text(texts: Sequence[str]) -> str | None:
    """The warnings' texts, each once, in order, joined by " | "."""
    seen = dict.fromkeys(squeezed(t) for t in texts)
    return joined(" | ", [t for t in seen if t]) or None


def ggir_rows(rows: Sequence[BatchRow]) -> list[dict[str, Any]]:
    """GGIR's coefficient rows of `rows` (those whose GGIR pass fitted coefficients: a file
    in raw counts, or one GGIR's method refuses, has none and GGIR calibrates it itself)."""
    import numpy as np

    from .ggir import GgirCoefficients

    table = []
    for r in rows:
        if r.ggir_scale_x is None:
            continue

        def vec(name: str, r: BatchRow = r) -> Any:
            return np.array([getattr(r, f"ggir_{name}_{a}") for a in "xyz"], float)

        mean_temp = math.nan if r.ggir_mean_temp is None else r.ggir_mean_temp
        coef = GgirCoefficients(vec("scale"), vec("offset"), vec("temperature_offset"),
                                mean_temp, 0.0, True)
        table.append(coef.row(Path(str(r.file)).name, _facts(r)))
    return table


def _facts(r: BatchRow) -> dict[str, Any]:
    def g(value: float | None) -> float | None:
        return None if value is None else value / 1000.0

    return {"cal.error.start": g(r.ggir_error_start_mg),
            "cal.error.end": g(r.ggir_error_end_mg), "n.10sec.windows": r.ggir_windows,
            "n.hours.considered": r.ggir_hours, "QCmessage": r.ggir_message,
            "device.serial.number": r.serial}


def is_ggir_table(path: Path) -> bool:
    """True when `path` begins with the header of GGIR's coefficient table as `write_ggir`
    writes it (`accelcal.ggir.COLUMNS`)."""
    from .ggir import COLUMNS

    try:
        with path.open("rb") as fh:
            first = fh.readline(4096)
    except OSError:
        return False
    names = first.decode("utf-8", errors="replace").rstrip("\r\n").split(",")
    return names[: len(COLUMNS)] == list(COLUMNS)


def write_ggir(path: Path, rows: Sequence[BatchRow]) -> None:
    """GGIR's coefficient table of `rows` to `path`, atomically."""
    from .ggir import to_csv
    from .io.files import atomic_write_text

    atomic_write_text(path, to_csv(ggir_rows(rows)))
