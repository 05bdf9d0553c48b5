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
``t = b_tc``, exactly. A calibration with cross-axis terms or gain drift has no GGIR form,
and no projection of it does as well as GGIR's own fit (on free-living data the cross-axis
terms move the offsets by tens of mg): `to_ggir` fits GGIR's form itself, by GGIR's method
(`accelcal.fit.fit_ggir`), on the still periods the calibration was fitted on, and states
the error each leaves there (GGIR's ``cal.error.start`` / ``cal.error.end``, mean
| |f| - g |); without those periods it refuses. `accelcal.batch` fits GGIR's form on GGIR's
own 10-s windows of each recording instead, so that its table's errors and window counts
mean what GGIR means by them.
"""

from __future__ import annotations

import contextlib
import csv
import io
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, replace
from os import PathLike
from pathlib import Path, PurePath
from typing import Any

import numpy as np

from ._errors import InputError, InsufficientDataError
from ._hints import Hint, hinted, message_of
from ._units import convert
from .model import Calibration

__all__ = ["COLUMNS", "EXTRA_COLUMNS", "GgirCoefficients", "exact_form", "from_ggir", "parse_csv",
           "to_csv", "to_ggir"]

COLUMNS: tuple[str, ...] = (
    "filename", "file.corrupt", "file.too.short", "use.temperature",
    "scale.x", "scale.y", "scale.z", "offset.x", "offset.y", "offset.z",
    "temperature.offset.x", "temperature.offset.y", "temperature.offset.z",
    "cal.error.start", "cal.error.end", "n.10sec.windows", "n.hours.considered",
    "QCmessage", "mean.temp", "device.serial.number",
)  # fmt: skip
EXTRA_COLUMNS: tuple[str, ...] = ("meantempcal",)  # read by g.part1 from a backup table
_NEGLIGIBLE = 1e-9  # relative size of a matrix term that counts as zero
_MIN_PERIODS = 6  # GGIR's form has six parameters (and three more with temperature)


@dataclass(frozen=True)
class GgirCoefficients:
    """One row of GGIR's coefficient table, and the errors it leaves.

    Attributes
    ----------
    scale, offset, temperature_offset : (3,) arrays
        GGIR's per-axis coefficients; offsets in g, temperature offsets in g/degC.
    mean_temp : float
        GGIR's `mean.temp`, degC (NaN without temperature terms).
    loss_mg : float
        How much more error GGIR's form leaves than the calibration it stands for, on the
        same still data (`error_end_mg` - `reference_mg`, mg; 0 when exact, NaN when no
        still data were given).
    exact : bool
        Whether the GGIR form is the calibration itself (else GGIR's form was fitted).
    error_start_mg, error_end_mg : float
        GGIR's ``cal.error.start`` and ``cal.error.end`` in mg: mean | |f| - 1 g | of the
        still data uncorrected and with these coefficients (NaN when none were given).
    reference_mg : float
        The same error with the calibration itself, mg.
    periods : int
        Still periods (or windows) the errors are taken over.
    """

    scale: np.ndarray
    offset: np.ndarray
    temperature_offset: np.ndarray
    mean_temp: float
    loss_mg: float
    exact: bool
    error_start_mg: float = math.nan
    error_end_mg: float = math.nan
    reference_mg: float = math.nan
    periods: int = 0

    def apply(self, raw_g: np.ndarray, temperature: np.ndarray | None = None) -> np.ndarray:
        """GGIR's correction of (n, 3) readings in g: ``(x + offset) * scale`` plus
        ``(T - mean.temp) * temperature.offset`` where both temperatures are known."""
        out = (np.asarray(raw_g, float) + self.offset) * self.scale
        if temperature is not None and math.isfinite(self.mean_temp):
            dt = np.asarray(temperature, float) - self.mean_temp
            out = out + np.where(np.isfinite(dt), dt, 0.0)[:, None] * self.temperature_offset
        return out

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
    """GGIR's coefficients of `cal`: exact for its form, else GGIR's form fitted anew.

    A calibration of GGIR's form (diagonal matrix, no gain drift) is written as it is. Any
    other is not projected (the closest per-axis map to a calibration with cross-axis terms
    can leave several times the error of GGIR's own fit): GGIR's form is fitted by GGIR's
    method (`accelcal.fit.fit_ggir`, with temperature offsets when the calibration has
    temperature terms) on the still periods the calibration was fitted on.

    Parameters
    ----------
    cal : Calibration
        Raw data in g (or m/s^2, converted), output in g or m/s^2.
    still_means : (k, 3) array, raw units, optional
        Still periods' means: the errors are stated over them, and a calibration of
        another form is refitted on them.
    still_temperature : (k,) array, degC, optional
        Their temperatures.

    Raises
    ------
    InputError
        When the calibration's raw data are not in g or m/s^2 (GGIR works in g).
    InsufficientDataError
        When the calibration has no GGIR form and too few still periods are given to fit
        one (a calibration file without its still periods: calibrate the recording with
        ggir=True).

    Examples
    --------
    >>> cal = Calibration(matrix=[[1.01, 0, 0], [0, 0.99, 0], [0, 0, 1.0]],
    ...                   offset=[0.02, 0.0, -0.01], model="gain", units="g", raw_units="g")
    >>> c = to_ggir(cal)
    >>> c.exact, c.scale.tolist(), c.offset.round(6).tolist()
    (True, [1.01, 0.99, 1.0], [0.019802, 0.0, -0.01])
    """
    to_g_raw = convert(cal.raw_units, "g")
    to_g_out = convert(cal.units, "g")
    if to_g_raw is None or to_g_out is None:
        raise InputError(
            "GGIR's coefficients apply to data in g; this calibration maps "
            + hinted(f"{cal.raw_units} to {cal.units}: fit the device's data in g (",
                     Hint("raw_units", "g"), ")"))
    raw, temps = _still_in_g(still_means, still_temperature, to_g_raw)
    exact = _exact_form(cal, to_g_raw, to_g_out)
    if exact is None:
        if raw is None or len(raw) < _MIN_PERIODS:
            raise InsufficientDataError(
                "GGIR holds one offset, one scale and one temperature offset per axis: this "
                f"calibration ({cal.model}) has terms GGIR cannot hold, and "
                f"{'no' if raw is None else len(raw)} still periods are given to fit GGIR's "
                + hinted("form on: calibrate the recording with ", Hint("ggir", True),
                         " (GGIR's method) or ", Hint("model", "gain"),
                         ", or give the still periods it was fitted on"))
        exact = _refit(raw, temps, with_temperature=cal.temperature is not None)
        refitted = True
    else:
        refitted = False
    if raw is None:
        return exact
    known = None if cal.temperature is None else \
        np.where(np.isfinite(temps), temps, cal.temperature.t0)  # unknown: at its mean
    ref = cal.apply(raw / to_g_raw, known) * to_g_out
    errors = {"error_start_mg": _mean_abs_mg(raw), "reference_mg": _mean_abs_mg(ref),
              "error_end_mg": _mean_abs_mg(exact.apply(raw, temps)), "periods": len(raw)}
    loss = 0.0 if not refitted else errors["error_end_mg"] - errors["reference_mg"]
    return replace(exact, exact=not refitted, loss_mg=loss, **errors)


def exact_form(cal: Calibration) -> GgirCoefficients | None:
    """GGIR's coefficients of `cal` when it is of GGIR's form (diagonal matrix, no gain
    drift, raw data and output in g or m/s^2), else None.

    >>> exact_form(Calibration(matrix=[[1, 0.01, 0], [0, 1, 0], [0, 0, 1]], offset=[0, 0, 0],
    ...                        units="g", raw_units="g")) is None
    True
    >>> exact_form(Calibration(matrix=[[2, 0, 0], [0, 1, 0], [0, 0, 1]], offset=[1, 0, 0],
    ...                        units="g", raw_units="g")).offset.tolist()
    [0.5, 0.0, 0.0]
    """
    to_g_raw, to_g_out = convert(cal.raw_units, "g"), convert(cal.units, "g")
    if to_g_raw is None or to_g_out is None:
        return None
    return _exact_form(cal, to_g_raw, to_g_out)


def _still_in_g(means: np.ndarray | None, temps: np.ndarray | None, to_g_raw: float
                ) -> tuple[np.ndarray | None, np.ndarray | None]:
    """The finite still means in g, and their temperatures (NaN where unknown)."""
    if means is None:
        return None, None
    raw = np.asarray(means, float).reshape(-1, 3) * to_g_raw
    t = np.full(len(raw), np.nan) if temps is None else np.asarray(temps, float).reshape(-1)
    if t.shape != (len(raw),):
        raise InputError(f"`still_temperature` must hold one value per still period "
                         f"({len(raw)}), got {t.shape[0]}")
    keep = np.all(np.isfinite(raw), axis=1)
    return raw[keep], t[keep]


def _exact_form(cal: Calibration, to_g_raw: float, to_g_out: float) -> GgirCoefficients | None:
    """GGIR's coefficients of a calibration of GGIR's form, else None."""
    m = cal.matrix * to_g_out / to_g_raw  # g per raw g
    b = cal.offset * to_g_out
    temp = cal.temperature
    diagonal = np.all(np.abs(m - np.diag(np.diag(m))) <= _NEGLIGIBLE * np.abs(m).max())
    if not diagonal or (temp is not None and np.any(temp.gain_tc != 0)):
        return None
    s = np.diag(m).copy()
    t = np.zeros(3) if temp is None else temp.offset_tc * to_g_out
    return GgirCoefficients(s, b / s, t, math.nan if temp is None else temp.t0, 0.0, True)


def _refit(raw: np.ndarray, temps: np.ndarray, *, with_temperature: bool) -> GgirCoefficients:
    """GGIR's form fitted by GGIR's method on still means in g (with temperature offsets
    when asked for and the periods can determine them)."""
    import warnings

    from ._errors import AccelcalWarning
    from ._periods import still_from_points
    from .fit import fit_ggir

    per = still_from_points(raw, units="g", temperature=temps)
    with warnings.catch_warnings():  # said already when the calibration was fitted
        warnings.simplefilter("ignore", AccelcalWarning)
        res = None
        if with_temperature and np.mean(np.isfinite(temps)) >= 0.75:
            with contextlib.suppress(InsufficientDataError):
                res = fit_ggir(per, temperature=True, raw_units="g")
        if res is None:
            res = fit_ggir(per, raw_units="g")
    coef = _exact_form(res.calibration, 1.0, 1.0)
    assert coef is not None  # GGIR's fit is of GGIR's form
    return coef


def _mean_abs_mg(f: np.ndarray) -> float:
    """GGIR's calibration error: mean | |f| - 1 g |, mg."""
    return 1000.0 * float(np.mean(np.abs(np.linalg.norm(f, axis=1) - 1.0))) if len(f) \
        else math.nan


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
        raise InputError(f"{name}: " + message_of(exc) if name else message_of(exc)) from None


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
