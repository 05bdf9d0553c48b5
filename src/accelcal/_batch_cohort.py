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
    from ._errors import InputError
    from .ggir import to_ggir

    d = res.diagnostics
    doc = res.calibration.to_dict()
    out: dict[str, Any] = {
        "mean_abs_before_mg": finite(d.mean_abs_before_mg),
        "mean_abs_after_mg": finite(d.mean_abs_after_mg),
        "held_out_mg": finite(d.held_out_mg),
        "coefficients": json.dumps({k: doc[k] for k in _CALIBRATION_KEYS}),
        "reason": res.message or None}
    try:
        g = to_ggir(res.calibration, res.still.mean, res.still.temperature)
    except InputError:  # raw counts: GGIR's coefficients apply to data in g
        return out
    for name, v in (("scale", g.scale), ("offset", g.offset)):
        out.update({f"ggir.{name}_{a}": finite(float(x)) for a, x in zip("xyz", v, strict=True)})
    out["ggir.loss_mg"] = finite(g.loss_mg)
    return out


def error_reason(exc: BaseException, text: str) -> dict[str, Any]:
    """The reason column of a refusal or failure (its machine-readable reason first) and the
    still periods it judged."""
    reason = getattr(exc, "reason", None)
    out: dict[str, Any] = {"reason": f"{reason}: {text}" if reason else text}
    periods = getattr(exc, "periods", None)
    if isinstance(periods, int) and not isinstance(periods, bool):
        out["still_periods"] = periods
    return out


def warning_text(texts: Sequence[str]) -> str | None:
    """The warnings' texts, each once, in order, joined by " | "."""
    seen = dict.fromkeys(" ".join(str(t).split()) for t in texts)
    return " | ".join(t for t in seen if t) or None


def ggir_rows(rows: Sequence[Mapping[str, Any]], out: Path) -> list[dict[str, Any]]:
    """GGIR's coefficient rows of the calibrated files of `rows` (their calibration JSON in
    `out`); a file refused, failed, in raw counts or whose JSON does not load has none."""
    from ._batch_folder import _CALIBRATED

    table = []
    for r in rows:
        if r.get("verdict") not in _CALIBRATED or not r.get("calibration"):
            continue
        g = _ggir_of(out / r["calibration"])
        if g is not None:
            table.append(g.row(Path(r["file"]).name, _facts(r)))
    return table


def _ggir_of(path: Path) -> Any:
    import numpy as np

    from ._errors import AccelcalError
    from .ggir import to_ggir
    from .model import Calibration

    try:
        doc = json.loads(path.read_bytes())
        still = doc.get("still") or {}
        temps = [math.nan if t is None else t for t in still.get("temperature") or []]
        means = np.asarray(still.get("mean") or np.zeros((0, 3)), float).reshape(-1, 3)
        return to_ggir(Calibration.from_dict(doc), means,
                       np.asarray(temps, float) if temps else None)
    except (OSError, ValueError, TypeError, KeyError, AccelcalError):
        return None


def _facts(r: Mapping[str, Any]) -> dict[str, Any]:
    def g(key: str) -> float | None:
        v = r.get(key)
        return None if v is None else v / 1000.0

    reason = r.get("reason")
    return {"cal.error.start": g("mean_abs_before_mg"), "cal.error.end": g("mean_abs_after_mg"),
            "n.10sec.windows": r.get("still_periods"), "n.hours.considered": r.get("hours"),
            "QCmessage": f"{r['verdict']}: {reason}" if reason else r["verdict"],
            "device.serial.number": r.get("serial")}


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


def write_ggir(path: Path, rows: Sequence[Mapping[str, Any]], out: Path) -> None:
    """GGIR's coefficient table of `rows` to `path`, atomically."""
    from .ggir import to_csv
    from .io.files import atomic_write_text

    atomic_write_text(path, to_csv(ggir_rows(rows, out)))
