"""GGIR's calibration coefficients: write them from a calibration, read them back.

GGIR (R; g.calibrate, g.getmeta) corrects each axis as

.. math::

    f_i = (x_i + o_i)\\, s_i + (T - \\bar T)\\, t_i

with per-axis `scale` s, `offset` o and `temperature.offset` t, in g, the temperature T in
degC and `mean.temp` the mean temperature of its calibration windows. It reads coefficients
for a file from a CSV (its `backup.cal.coef` argument) with the columns of its own
`data_quality_report.csv`, matched by file name; `COLUMNS` lists them. That report names the
mean temperature `mean.temp`, but g.part1 reads a backup's from a column `meantempcal`
(without it GGIR centres the temperature on each recording's own mean): a row with
temperature terms carries both (`EXTRA_COLUMNS`).

accelcal's model ``f = M raw + B`` with drift ``(M raw)(1 + dT g_tc) + dT b_tc`` is the same
when M is diagonal and there is no gain drift: then ``s = diag(M)``, ``o = B / s`` and
``t = b_tc``, exactly. A calibration with cross-axis terms or gain drift has no GGIR form;
`to_ggir` gives the GGIR form closest to it on the calibration's own still periods (or, when
the file does not carry them, on evenly spread directions) and states the loss in mg, as the
firmware exports do.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from os import PathLike
from pathlib import Path, PurePath
from typing import Any

import numpy as np

from ._errors import InputError
from ._units import convert
from .model import Calibration

__all__ = ["COLUMNS", "EXTRA_COLUMNS", "GgirCoefficients", "from_ggir", "parse_csv", "to_csv",
           "to_ggir"]

COLUMNS: tuple[str, ...] = (
    "filename", "file.corrupt", "file.too.short", "use.temperature",
    "scale.x", "scale.y", "scale.z", "offset.x", "offset.y", "offset.z",
    "temperature.offset.x", "temperature.offset.y", "temperature.offset.z",
    "cal.error.start", "cal.error.end", "n.10sec.windows", "n.hours.considered",
    "QCmessage", "mean.temp", "device.serial.number",
)  # fmt: skip
EXTRA_COLUMNS: tuple[str, ...] = ("meantempcal",)  # read by g.part1 from a backup table
_NEGLIGIBLE = 1e-9  # relative size of a matrix term that counts as zero
_SPREAD_POINTS = 200  # directions where a calibration without still periods is compared
_LOSSY_MG = 0.01  # a GGIR form this far from the calibration (RMS) is reported as lossy


@dataclass(frozen=True)
class GgirCoefficients:
    """One row of GGIR's coefficient table.

    Attributes
    ----------
    scale, offset, temperature_offset : (3,) arrays
        GGIR's per-axis coefficients; offsets in g, temperature offsets in g/degC.
    mean_temp : float
        GGIR's `mean.temp`, degC (NaN without temperature terms).
    loss_mg : float
        RMS over the comparison points of |GGIR form - calibration|, mg (0 when exact).
    exact : bool
        Whether the GGIR form is the calibration itself.
    """

    scale: np.ndarray
    offset: np.ndarray
    temperature_offset: np.ndarray
    mean_temp: float
    loss_mg: float
    exact: bool

    def row(self, filename: str, facts: Mapping[str, Any] | None = None) -> dict[str, Any]:
        """The CSV row for `filename`; `facts` fills the report columns (errors, windows,
        hours, message, serial) where known."""
        f = dict(facts or {})
        use_temp = bool(np.any(self.temperature_offset != 0)) or math.isfinite(self.mean_temp)
        row: dict[str, Any] = {
            "filename": filename, "file.corrupt": "FALSE", "file.too.short": "FALSE",
            "use.temperature": "TRUE" if use_temp else "FALSE"}
        for name, v in (("scale", self.scale), ("offset", self.offset),
                        ("temperature.offset", self.temperature_offset)):
            row.update({f"{name}.{a}": repr(float(x)) for a, x in zip("xyz", v, strict=True)})
        row["mean.temp"] = "" if not math.isfinite(self.mean_temp) else repr(self.mean_temp)
        if math.isfinite(self.mean_temp):
            row["meantempcal"] = row["mean.temp"]
        for key in ("cal.error.start", "cal.error.end", "n.10sec.windows",
                    "n.hours.considered", "QCmessage", "device.serial.number"):
            v = f.get(key)
            row[key] = "" if v is None or (isinstance(v, float) and not math.isfinite(v)) \
                else str(v)
        return row


def to_ggir(cal: Calibration, still_means: np.ndarray | None = None,
            still_temperature: np.ndarray | None = None) -> GgirCoefficients:
    """GGIR's coefficients of `cal`: exact for its form, else the closest GGIR form.

    Parameters
    ----------
    cal : Calibration
        Raw data in g (or m/s^2, converted), output in g or m/s^2.
    still_means : (k, 3) array, raw units, optional
        The still periods the calibration was fitted on (what the closest form is fitted
        to); evenly spread directions otherwise.
    still_temperature : (k,) array, degC, optional
        Their temperatures, for a calibration with temperature terms.
    """
    to_g_raw = convert(cal.raw_units, "g")
    to_g_out = convert(cal.units, "g")
    if to_g_raw is None or to_g_out is None:
        raise InputError(
            f"GGIR's coefficients apply to data in g; this calibration maps "
            f"{cal.raw_units} to {cal.units}: fit the device's data in g (raw_units='g')")
    m = cal.matrix * to_g_out / to_g_raw  # g per raw g
    b = cal.offset * to_g_out
    temp = cal.temperature
    diagonal = np.all(np.abs(m - np.diag(np.diag(m))) <= _NEGLIGIBLE * np.abs(m).max())
    no_gain_drift = temp is None or np.all(temp.gain_tc == 0)
    if diagonal and no_gain_drift:
        s = np.diag(m).copy()
        t = np.zeros(3) if temp is None else temp.offset_tc * to_g_out
        return GgirCoefficients(s, b / s, t, math.nan if temp is None else temp.t0, 0.0, True)
    return _closest(cal, m, b, still_means, still_temperature, to_g_raw, to_g_out)


def _closest(cal, m, b, means, temps, to_g_raw, to_g_out) -> GgirCoefficients:
    """Per axis, least squares of (s, s o, t) to the calibration at the comparison points."""
    raw, t = _points(cal, m, b, means, temps, to_g_raw)
    f = cal.apply(raw / to_g_raw, None if cal.temperature is None else t) * to_g_out
    with_t = cal.temperature is not None
    t0 = cal.temperature.t0 if with_t else math.nan
    s, o, tc = np.zeros(3), np.zeros(3), np.zeros(3)
    approx = np.empty_like(f)
    for i in range(3):
        cols = [raw[:, i], np.ones(len(raw))] + ([t - t0] if with_t else [])
        a = np.column_stack(cols)
        coef, *_ = np.linalg.lstsq(a, f[:, i], rcond=None)
        s[i], o[i] = coef[0], coef[1] / coef[0]
        tc[i] = coef[2] if with_t else 0.0
        approx[:, i] = a @ coef
    loss = 1000.0 * float(np.sqrt(np.mean(np.sum((approx - f) ** 2, axis=1))))
    return GgirCoefficients(s, o, tc, t0, loss, loss < _LOSSY_MG)


def _points(cal, m, b, means, temps, to_g_raw) -> tuple[np.ndarray, np.ndarray]:
    """Raw readings in g (and temperatures) where the two forms are compared."""
    temp = cal.temperature
    if means is not None and len(means) >= 4:
        raw = np.asarray(means, float) * to_g_raw
        if temp is None:
            return raw, np.zeros(len(raw))
        t = np.asarray(temps, float) if temps is not None else np.full(len(raw), temp.t0)
        return raw, np.where(np.isfinite(t), t, temp.t0)
    k = np.arange(_SPREAD_POINTS) + 0.5
    z = 1 - 2 * k / _SPREAD_POINTS
    phi = math.pi * (1 + math.sqrt(5)) * k
    u = np.column_stack([np.sqrt(1 - z**2) * np.cos(phi), np.sqrt(1 - z**2) * np.sin(phi), z])
    raw = np.linalg.solve(m, (u - b).T).T
    if temp is None:
        return raw, np.zeros(len(raw))
    t = temp.t0 + np.where(np.arange(len(raw)) % 2 == 0, -5.0, 5.0)  # +-5 degC about t0
    return raw, t


def from_ggir(row: Mapping[str, Any]) -> Calibration:
    """The calibration of one row of GGIR's coefficients (raw g to g);
    `Calibration.from_ggir`.

    >>> cal = from_ggir({"scale.x": 1.01, "scale.y": 1, "scale.z": 0.99,
    ...                  "offset.x": 0.02, "offset.y": 0, "offset.z": -0.01})
    >>> cal.apply([[0.0, 0.0, 1.0]])[0].round(6).tolist()
    [0.0202, 0.0, 0.9801]
    """
    return Calibration.from_ggir(row)


def to_csv(rows: Iterable[Mapping[str, Any]]) -> str:
    """GGIR's coefficient table as CSV text, with its column names (`COLUMNS`, then those
    of `EXTRA_COLUMNS` that a row fills)."""
    rows = list(rows)
    names = [*COLUMNS, *(k for k in EXTRA_COLUMNS if any(r.get(k, "") != "" for r in rows))]
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=names, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: r.get(k, "") for k in names})
    return buf.getvalue()


class _Table(dict):  # type: ignore[type-arg]
    """GGIR's coefficient rows by file name, its base name and its stem.

    A base name or stem that two rows share names neither: looking it up raises
    InputError saying so (look the row up by its full file name).
    """

    def __init__(self, rows: Mapping[str, dict[str, str]], ambiguous: Mapping[str, list[str]]
                 ) -> None:
        super().__init__(rows)
        self.ambiguous = {k: tuple(v) for k, v in ambiguous.items()}

    def __missing__(self, key: str) -> dict[str, str]:
        names = self.ambiguous.get(key)
        if names is None:
            raise KeyError(key)
        raise InputError(f"GGIR's table has rows for {' and '.join(names)}: {key} names "
                         "neither; give the full file name")

    def get(self, key: str, default: Any = None) -> Any:  # type: ignore[override]
        return self[key] if key in self or key in self.ambiguous else default


def parse_csv(source: str | PathLike[str]) -> dict[str, dict[str, str]]:
    """GGIR's coefficient table by file name (the name, its base name and its stem each map
    to the row; looking up a base name or stem two rows share raises InputError).

    Parameters
    ----------
    source : str or path
        The table's text, or its file: a `Path` (any `os.PathLike`), or a one-line str that
        names a file (``parse_csv("coef.csv")``).

    Two rows for the same file name are refused; errors about a file name it.

    >>> rows = parse_csv("filename,scale.x,scale.y,scale.z,offset.x,offset.y,offset.z\\n"
    ...                  "a.cwa,1.01,1,0.99,0.02,0,0\\n")
    >>> rows["a"]["scale.x"]
    '1.01'
    """
    text, name = _table_text(source)
    try:
        return _parse_table(text)
    except InputError as exc:
        raise InputError(f"{name}: {exc}" if name else str(exc)) from None


def _table_text(source: Any) -> tuple[str, str | None]:
    """(The table's text, the file it came from or None): `source` is the text itself,
    or a path (a PathLike, or a one-line str naming a file)."""
    if isinstance(source, str) and ("\n" in source or "," in source or not source):
        return source, None
    if not isinstance(source, (str, PathLike)):
        raise InputError("`source` must be the table's text or its path, got "
                         f"{type(source).__name__}")
    p = Path(source)
    if not p.exists():
        raise InputError(f"{p}: no such file (parse_csv takes GGIR's table as text or as "
                         "the path of its .csv)")
    if not p.is_file():  # a folder, a pipe (reading one could wait forever)
        raise InputError(f"{p}: is not a regular file; give GGIR's .csv table")
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise InputError(f"{p}: cannot read: {exc.strerror or exc}") from None
    try:
        return data.decode("utf-8-sig"), str(p)
    except UnicodeDecodeError:
        raise InputError(f"{p}: is not a text file, so not a GGIR coefficient table "
                         "(GGIR's data_quality_report.csv)") from None


def _parse_table(text: str) -> dict[str, dict[str, str]]:
    if text.lstrip().startswith("{"):
        raise InputError("is JSON (an accelcal calibration?), not a GGIR coefficient table: "
                         "load it with accelcal.Calibration.load, or write its table with "
                         "accelcal export --format ggir")
    reader = csv.DictReader(io.StringIO(text))
    names = reader.fieldnames or []
    needed = {"filename", "scale.x", "offset.x"}
    if not needed <= set(names):
        raise InputError("not a GGIR coefficient table: it needs the columns filename, "
                         "scale.x/y/z and offset.x/y/z (GGIR's data_quality_report.csv)")
    full: dict[str, dict[str, str]] = {}
    for r in reader:
        name = str(r.get("filename") or "").strip()
        if name in full:
            raise InputError(f"GGIR's table has two rows for {name}; keep one")
        if name:
            full[name] = r
    alias: dict[str, list[str]] = {}
    for name in full:
        for key in dict.fromkeys((PurePath(name).name, PurePath(name).stem)):
            if key not in full:
                alias.setdefault(key, []).append(name)
    out = {**full, **{k: full[v[0]] for k, v in alias.items() if len(v) == 1}}
    return _Table(out, {k: v for k, v in alias.items() if len(v) > 1})
