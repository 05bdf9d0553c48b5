"""A batch's output folder: its per-file records, its summary table, its lock.

Every file's outputs record its summary row (the calibration JSON in its
``provenance.batch``, a refused or failed file in ``<name>.refused.json`` or
``<name>.failed.json``); the summary (``summary.parquet``, ``summary.csv``) is rebuilt from
them. `accelcal.batch` plans and runs the work; this module reads and writes the folder.
"""

from __future__ import annotations

import contextlib
import enum
import json
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

from ._batch_row import BatchRow, frame
from ._errors import AccelcalError, InputError
from ._hints import Hint, hinted

SUMMARY_NAME = "summary"
_LOCK_NAME = ".accelcal-batch.lock"
_JSON_SUFFIX = ".cal.json"
_CALIBRATED_SUFFIX = ".calibrated.parquet"
_RECORD_FORMAT = "accelcal-batch-record"
_CALIBRATION_FORMAT = "accelcal-calibration"


class Verdict(str, enum.Enum):
    """What became of one file."""

    OK = "ok"              # calibrated
    POOR = "poor"          # calibrated, with warnings (see the message)
    REFUSED = "refused"    # the data cannot support the requested fit
    FAILED = "failed"      # unreadable, or an error while calibrating or writing


CALIBRATED = (Verdict.OK.value, Verdict.POOR.value)
# the record of a file without a calibration, by verdict
_RECORD_SUFFIXES = {Verdict.REFUSED.value: ".refused.json", Verdict.FAILED.value: ".failed.json"}


def _is_own_output(name: str) -> bool:
    return (name.endswith((_JSON_SUFFIX, _CALIBRATED_SUFFIX, *_RECORD_SUFFIXES.values()))
            or name in (f"{SUMMARY_NAME}.parquet", f"{SUMMARY_NAME}.csv"))


def _whole_parquet(path: Path, rows: int | None, columns: Sequence[str] = ()) -> bool:
    """True when the Parquet footer of `path` reads and it holds `rows` rows (and
    `columns`)."""
    import pyarrow.parquet as pq

    try:
        file = pq.ParquetFile(path)
        return (rows is not None and file.metadata.num_rows == rows
                and set(columns) <= set(file.schema_arrow.names))
    except Exception:  # missing, truncated, not Parquet
        return False


def _write_calibration(path: Path, res: Any, row: BatchRow) -> None:
    """The calibration JSON, its summary row in ``provenance.batch``: the file's record."""
    from .io.files import atomic_write_text

    for suffix in _RECORD_SUFFIXES.values():  # stale: an earlier refusal or failure
        (path.parent / f"{row.name}{suffix}").unlink(missing_ok=True)
    doc = res.to_dict()
    doc["provenance"]["batch"] = row.to_record(hints=True)
    atomic_write_text(path, json.dumps(doc, indent=2) + "\n")


def _record_failure(out: Path, row: BatchRow) -> None:
    """Remove the file's stale outputs, then write its refused or failed record."""
    from .io.files import atomic_write_text

    name, verdict = row.name, str(row.verdict)
    stale = [f"{name}{_JSON_SUFFIX}",
             *(f"{name}{s}" for v, s in _RECORD_SUFFIXES.items() if v != verdict)]
    if row.calibrated != f"{name}{_CALIBRATED_SUFFIX}":  # not its uncalibrated copy
        stale.append(f"{name}{_CALIBRATED_SUFFIX}")
    # a folder we cannot write: the row carries the message, the summary the row
    with contextlib.suppress(OSError, AccelcalError):
        for file in stale:
            (out / file).unlink(missing_ok=True)
        doc = {"format": _RECORD_FORMAT, "version": 1, "batch": row.to_record(hints=True)}
        atomic_write_text(out / f"{name}{_RECORD_SUFFIXES[verdict]}",
                          json.dumps(doc, indent=2) + "\n")


def _has_outputs(out: Path, name: str) -> bool:
    suffixes = (_JSON_SUFFIX, _CALIBRATED_SUFFIX, *_RECORD_SUFFIXES.values())
    return any((out / f"{name}{s}").exists() for s in suffixes)


def _make_dir(out: Path) -> bool:
    """Make the output folder (its parent exists); True when this made it."""
    if out.exists() and not out.is_dir():
        raise InputError(hinted(f"{out}: is a file; give a folder (", Hint("out_dir"), ")"))
    try:
        out.mkdir()
    except FileExistsError:
        if not out.is_dir():
            raise InputError(hinted(f"{out}: is a file; give a folder (", Hint("out_dir"),
                                    ")")) from None
        return False
    except OSError as exc:
        raise InputError(f"{out}: cannot create the output folder: {exc.strerror}") from None
    return True


def _remove_if_unused(out: Path) -> None:
    """Remove the output folder when it holds nothing but the batch's lock file."""
    with contextlib.suppress(OSError):
        if {p.name for p in out.iterdir()} <= {_LOCK_NAME}:
            (out / _LOCK_NAME).unlink(missing_ok=True)
            out.rmdir()


@contextlib.contextmanager
def _locked(out: Path) -> Iterator[None]:
    """Hold an exclusive lock on `out` (POSIX; elsewhere this does nothing)."""
    try:
        import fcntl
    except ImportError:  # Windows
        yield
        return
    try:
        fh = (out / _LOCK_NAME).open("a")
    except OSError as exc:  # a read-only folder, say
        raise InputError(hinted(f"{out}: cannot write in the output folder ({_LOCK_NAME}: "
                                f"{exc.strerror}); choose another folder (", Hint("out_dir"),
                                ")")) from None
    with fh:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            raise InputError(hinted(f"{out}: another accelcal batch is writing here; wait "
                                    "for it or choose another folder (", Hint("out_dir"),
                                    ")")) from None
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def _remove_stale_tmp(out: Path) -> None:
    """Temporary files of writes that a killed worker never finished (those of live writers,
    of other hosts and anything else are kept)."""
    from .io.files import remove_stale_temporaries_in

    remove_stale_temporaries_in(out)


def _read_summary(out: Path) -> dict[str, BatchRow]:
    """The rows of the folder's summary by file (its columns of `BatchRow`); none when it
    is missing or damaged."""
    path = out / f"{SUMMARY_NAME}.parquet"
    if not path.exists():
        return {}
    import polars as pl

    try:
        df = pl.read_parquet(path)
    except Exception:  # truncated or corrupt: rebuilt from the records
        return {}
    if "file" not in df.columns:
        raise InputError(hinted(f"{path}: not an accelcal batch summary; choose another "
                                "folder (", Hint("out_dir"), ")"))
    return {r["file"]: BatchRow.from_summary(r) for r in df.to_dicts()}


def _read_records(out: Path) -> dict[str, BatchRow]:
    """The rows recorded by the outputs in `out`, by output name; a calibration JSON wins
    over a refused or failed record of the same name. Unreadable records are left out."""
    found: dict[str, BatchRow] = {}
    suffixes = [*_RECORD_SUFFIXES.values(), _JSON_SUFFIX]  # the calibration last: it wins
    for suffix in suffixes:
        for path in sorted(out.glob(f"*{suffix}")):
            row = _record_row(path, suffix)
            if row is not None:
                found[str(row.name)] = row
    return found


def _record_row(path: Path, suffix: str) -> BatchRow | None:
    """The summary row recorded by output `path`, or None unless it is whole and ours."""
    try:
        doc = json.loads(path.read_bytes())
    except (OSError, ValueError, RecursionError):  # unreadable, truncated, not JSON
        return None
    if not isinstance(doc, dict):
        return None
    if suffix == _JSON_SUFFIX:
        row = _calibration_record(doc)
        verdicts: Sequence[str] = CALIBRATED
    else:
        row = doc.get("batch") if doc.get("format") == _RECORD_FORMAT else None
        verdicts = [v for v, s in _RECORD_SUFFIXES.items() if s == suffix]
    name = path.name.removesuffix(suffix)
    found = BatchRow.from_record(row)
    if found is None or found.name != name or found.verdict not in verdicts:
        return None
    return found


def _calibration_record(doc: dict[str, Any]) -> Any:
    """``provenance.batch`` of a calibration JSON that loads and agrees with it."""
    from .model import Calibration

    prov = doc.get("provenance")
    if doc.get("format") != _CALIBRATION_FORMAT or not isinstance(prov, dict):
        return None
    row = prov.get("batch")
    if not isinstance(row, dict) or row.get("sha256") != prov.get("sha256"):
        return None
    try:
        Calibration.from_dict(doc)
    except (AccelcalError, ValueError, TypeError):
        return None
    return row


def _write_summary(out: Path, rows: dict[str, BatchRow],
                   worded: Callable[[list[BatchRow]], list[BatchRow]] = list) -> None:
    """The summary files of `rows`, their texts `worded` for the summary's readers."""
    from .io.files import atomic_write

    df = frame(worded([rows[f] for f in sorted(rows)]))
    atomic_write(out / f"{SUMMARY_NAME}.parquet", lambda p: df.write_parquet(p))
    atomic_write(out / f"{SUMMARY_NAME}.csv", lambda p: df.write_csv(p))
