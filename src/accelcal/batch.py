"""Calibrate many recordings in parallel with Dask distributed (`accelcal batch`).

Every input file is one task: read, find still periods, fit, write ``DIR/<name>.cal.json``
(and with ``apply`` the calibrated recording ``DIR/<name>.calibrated.parquet``, streamed
chunk by chunk). The driver collects the results as they finish
(`distributed.as_completed`) into one summary table, ``DIR/summary.parquet`` and
``DIR/summary.csv``, rewritten atomically as files finish.

- **Resumable.** Every file's outputs record its summary row: the calibration JSON in its
  ``provenance.batch``, a refused or failed file in ``<name>.refused.json`` or
  ``<name>.failed.json``. A rerun trusts those outputs, not the summary: a file is up to
  date when its record parses, names this input with the same calibration options and an
  unchanged input (same size and modification time, or, when the time differs, the same
  SHA-256, checked on a worker), and, with ``apply``, its calibrated Parquet is whole (its
  footer reads and holds the recorded number of samples). Anything else is computed
  again. Refused and failed files are final too (their input would fail again) unless
  ``retry_failed``. The summary is rebuilt from the records plus what this run computed.
- **Robust.** A file that cannot be read or calibrated never stops the batch: it gets a
  row with verdict ``refused`` (the data cannot support the fit: exit code 3 of
  `accelcal calibrate`) or ``failed`` (anything else, a dead worker included) and its
  message, and no calibration JSON (a stale one from an earlier run is removed).
- **Atomic.** Every file is written beside its target and renamed onto it (`accelcal.io`),
  so an interrupted batch leaves complete files or none; a file's record is written last
  (after its stale outputs are removed) and is the mark of a finished file. Temporary
  files left by killed workers are removed at the next start. One batch at a time may
  write into a folder (a lock file enforces it).
- **Anywhere.** Without a scheduler a `distributed.LocalCluster` sized to the machine runs
  (one single-threaded worker process per core); with a scheduler address the same call
  runs on any Dask cluster whose workers see the input and output paths.

Dask is an optional extra (``pip install 'accelcal[batch]'``) imported only when a batch
runs.
"""

from __future__ import annotations

import contextlib
import dataclasses
import enum
import glob
import hashlib
import json
import os
import re
import time
import uuid
import warnings
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

from ._blocks import THREADS_ENV, usable_cpus
from ._errors import AccelcalError, AccelcalWarning, InputError
from ._units import to_mg

__all__ = ["BatchProgress", "Verdict", "batch", "exit_code", "expand_inputs"]

SUMMARY_NAME = "summary"
_LOCK_NAME = ".accelcal-batch.lock"
_JSON_SUFFIX = ".cal.json"
_CALIBRATED_SUFFIX = ".calibrated.parquet"
_RECORD_FORMAT = "accelcal-batch-record"
_CALIBRATION_FORMAT = "accelcal-calibration"
_GLOB_CHARS = re.compile(r"[*?\[]")
_WRITE_EVERY = 1.0  # s between summary rewrites while files finish
# the scheduler serves HTTP (health, metrics) even without a dashboard, by default on
# port 8787: a second cluster would warn that it is taken; a free loopback port does not
_NO_DASHBOARD = {"dashboard": False, "dashboard_address": "127.0.0.1:0"}
_EXIT_ALL_CALIBRATED = 0
_EXIT_SOME_NOT_CALIBRATED = 4


class Verdict(str, enum.Enum):
    """What became of one file."""

    OK = "ok"              # calibrated
    POOR = "poor"          # calibrated, with warnings (see the message)
    REFUSED = "refused"    # the data cannot support the requested fit
    FAILED = "failed"      # unreadable, or an error while calibrating or writing


_CALIBRATED = (Verdict.OK.value, Verdict.POOR.value)
# the record of a file without a calibration, by verdict
_RECORD_SUFFIXES = {Verdict.REFUSED.value: ".refused.json", Verdict.FAILED.value: ".failed.json"}
_UNCHANGED = "unchanged"  # a worker's answer when the input's hash matched the row


@dataclasses.dataclass(frozen=True)
class BatchProgress:
    """State of a batch, passed to the ``progress`` callback after each event.

    Attributes
    ----------
    total : int
        Input files of this run.
    skipped : int
        Up to date from an earlier run by its record and the input's size and time (not
        computed again, nothing written).
    calibrated, refused, failed : int
        Computed in this run, by verdict (``calibrated`` counts ok and poor).
    remaining : int
        Still queued or running.
    elapsed : float
        Seconds since the tasks were submitted.
    eta : float or None
        Seconds to go, from this run's rate; None before the first file finishes.
    file, verdict, message : str or None
        The file that just finished, its verdict and message (None for the first event).
    verified : int
        Up to date after all: a worker found the input's SHA-256 unchanged (with
        ``verify``, or a newer modification time); not computed again, nothing written.
    rewritten : int
        Of the files computed in this run, those whose earlier outputs were replaced.
    """

    total: int
    skipped: int
    calibrated: int
    refused: int
    failed: int
    remaining: int
    elapsed: float
    eta: float | None
    file: str | None = None
    verdict: str | None = None
    message: str | None = None
    verified: int = 0
    rewritten: int = 0


@dataclasses.dataclass(frozen=True)
class _Job:
    """One task: everything a worker needs, and nothing else (it is pickled)."""

    path: str
    name: str
    out_dir: str
    options: dict[str, Any]
    apply: bool
    expect_sha256: str | None = None


# ---------------------------------------------------------------------------------------
# the front door
def batch(
    paths: str | Path | Iterable[str | Path],
    out_dir: str | Path,
    *,
    scheduler: Any = None,
    workers: int | None = None,
    apply: bool = False,
    retry_failed: bool = False,
    verify: bool = False,
    progress: Callable[[BatchProgress], None] | None = None,
    model: str = "triangular",
    solver: str = "lm",
    units: str = "g",
    gravity: float | None = None,
    loss: str = "huber",
    temperature: bool | None = None,
    fs: float | None = None,
    raw_units: str | None = None,
    columns: Any = None,
    window: float = 1.0,
    threshold: float | None = None,
    min_duration: float = 2.0,
) -> Any:
    """Calibrate every file of `paths` in parallel; write one JSON per file and a summary.

    Parameters
    ----------
    paths : path, glob pattern, or iterable of them
        Input recordings (any format `accelcal.io.scan` reads). Patterns are expanded
        (``**`` recursively); a pattern that matches nothing or a missing file is an error.
    out_dir : path
        Folder of the results (created): ``<name>.cal.json`` per calibrated file (``name``
        is the input's stem, with a short hash of its path added when two inputs share a
        stem), ``<name>.calibrated.parquet`` with `apply`, ``<name>.refused.json`` or
        ``<name>.failed.json`` for a file without a calibration, and ``summary.parquet`` /
        ``summary.csv`` (one row per file ever processed into this folder, rebuilt from
        the per-file outputs when it is lost or damaged).
    scheduler : str, distributed.Client, or cluster, optional
        A Dask scheduler address (``tcp://host:8786``), a connected client, or a cluster
        object. Default: a `distributed.LocalCluster` of `workers` single-threaded
        processes, started only when there is work to do and closed at the end.
    workers : int, optional
        Worker processes of the local cluster (default: the number of cores, at most one
        per file to compute). Only without `scheduler`.
    apply : bool
        Also write each calibrated recording (Parquet, output units) beside its JSON.
    retry_failed : bool
        Compute refused and failed files again even when their input is unchanged.
    verify : bool
        Check the SHA-256 of inputs whose size and time match too (reads every file); a
        file found unchanged is counted as verified (`BatchProgress.verified`), not
        computed or written again.
    progress : callable, optional
        Called with a `BatchProgress` once after planning and after every finished file.
    model, solver, units, gravity, loss, temperature, fs, raw_units, columns, window, \
threshold, min_duration
        As in `accelcal.calibrate`. A change of any of them computes every file again.

    Returns
    -------
    polars.DataFrame
        The summary rows of this run's inputs, in input order: ``file`` (absolute path),
        ``serial``, ``samples``, ``hours``, ``still_periods``, ``error_before_mg``,
        ``error_after_mg`` (weighted RMS of |f| - g over the still periods),
        ``uncertainty_mg`` (largest 1-sigma offset), ``verdict`` (`Verdict` value),
        ``message`` (warnings or error), ``size`` (bytes), ``mtime_ns``, ``sha256``,
        ``name``, ``calibration`` and ``calibrated`` (file names in `out_dir`),
        ``options`` (JSON), ``seconds`` (task time), ``finished`` (UTC, ISO 8601).

    Raises
    ------
    InputError
        Dask is not installed, an option is invalid, an input is missing, `out_dir` is
        not writable or is in use by another batch, or the scheduler cannot be reached.
    """
    options = _calibrate_options(model=model, solver=solver, units=units, gravity=gravity,
                                 loss=loss, temperature=temperature, fs=fs,
                                 raw_units=raw_units, columns=columns, window=window,
                                 threshold=threshold, min_duration=min_duration)
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int)
                                or workers < 1):
        raise InputError(f"`workers` must be a positive integer, got {workers!r}")
    if workers is not None and scheduler is not None:
        raise InputError("`workers` sizes the local cluster; with a scheduler its own "
                         "workers run the tasks (start more with `dask worker`)")
    out = Path(out_dir)
    files = expand_inputs(paths, exclude_dir=out)
    _import_distributed()
    _make_dir(out)
    with _locked(out):
        _remove_stale_tmp(out)
        jobs, rows = _plan(files, _read_summary(out), _read_records(out), out, options,
                           apply=apply, retry_failed=retry_failed, verify=verify)
        _run(jobs, rows, out, files, scheduler=scheduler, workers=workers,
             progress=progress)
        return _frame([rows[f] for f in files])


def exit_code(summary: Any) -> int:
    """0 when every file of `summary` is calibrated (ok or poor), 4 when any is not."""
    verdicts = set(summary["verdict"].to_list())
    return _EXIT_ALL_CALIBRATED if verdicts <= set(_CALIBRATED) else _EXIT_SOME_NOT_CALIBRATED


def _calibrate_options(**opts: Any) -> dict[str, Any]:
    """Validate the calibrate options once, here, rather than failing every file."""
    from .fit import FIT_MODELS, LOSSES, SOLVERS

    choices = {"model": FIT_MODELS, "solver": SOLVERS, "loss": LOSSES,
               "units": ("g", "m/s^2"), "raw_units": (None, "g", "m/s^2", "counts")}
    for key, allowed in choices.items():
        if opts[key] not in allowed:
            names = ", ".join(repr(a) for a in allowed if a is not None)
            raise InputError(f"`{key}` must be one of {names}; got {opts[key]!r}")
    for key in ("gravity", "fs", "window", "threshold", "min_duration"):
        v = opts[key]
        if v is not None and not (isinstance(v, (int, float)) and v > 0):
            raise InputError(f"`{key}` must be a positive number, got {v!r}")
    cols = opts["columns"]
    if isinstance(cols, Mapping):
        opts["columns"] = dict(cols)
    elif cols is not None and not isinstance(cols, str):
        opts["columns"] = list(cols)
    if opts["temperature"] is not None:
        opts["temperature"] = bool(opts["temperature"])
    return opts


def expand_inputs(paths: str | Path | Iterable[str | Path],
                  exclude_dir: str | Path | None = None) -> list[str]:
    """Absolute paths of the files named or matched by `paths`, sorted within each pattern,
    without duplicates; our own outputs in `exclude_dir` are left out.
    """
    items = [paths] if isinstance(paths, (str, Path)) else list(paths)
    if not items:
        raise InputError("no inputs given: name files or glob patterns (e.g. 'data/*.cwa')")
    out: dict[str, None] = {}
    excluded = Path(exclude_dir).resolve() if exclude_dir is not None else None
    for item in items:
        text = os.fspath(item)
        if _GLOB_CHARS.search(text) and not Path(text).exists():
            matches = sorted(m for m in glob.glob(text, recursive=True)  # noqa: PTH207
                             if Path(m).is_file())
            if not matches:
                raise InputError(f"{text}: no files match this pattern")
        else:
            p = Path(text)
            if not p.exists():
                raise InputError(f"{text}: no such file")
            if p.is_dir():
                raise InputError(f"{text}: is a folder; give a pattern such as '{p / '*.csv'}'")
            matches = [text]
        for m in matches:
            p = Path(m).resolve()
            if excluded is not None and p.parent == excluded and _is_own_output(p.name):
                continue
            out[str(p)] = None
    if not out:
        raise InputError("the inputs match only this batch's own outputs")
    return list(out)


def _is_own_output(name: str) -> bool:
    return (name.endswith((_JSON_SUFFIX, _CALIBRATED_SUFFIX, *_RECORD_SUFFIXES.values()))
            or name in (f"{SUMMARY_NAME}.parquet", f"{SUMMARY_NAME}.csv"))


# ---------------------------------------------------------------------------------------
# planning: which files to compute, under which names
def _plan(files: Sequence[str], summary: dict[str, dict[str, Any]],
          records: Mapping[str, dict[str, Any]], out: Path, options: dict[str, Any], *,
          apply: bool, retry_failed: bool,
          verify: bool) -> tuple[list[_Job], dict[str, dict[str, Any]]]:
    """(The jobs of the files that are not up to date, the summary rows by file).

    The rows are the earlier `summary`'s, overridden by the `records` on disk (by output
    name); a file of this run keeps a row only when its outputs are valid for its input
    (its record's, newly stamped) or may be (a worker checks the hash).
    """
    owner = {name.lower(): r["file"] for name, r in records.items()}  # names on disk
    rows = {f: r for f, r in summary.items()  # a row whose name's outputs are another's
            if owner.get(str(r.get("name")).lower(), f) == f}  # is out of date
    rows.update({r["file"]: r for r in records.values()})
    names = _assign_names(files, rows)
    opts_json = _options_json(options)
    jobs = []
    for f in files:
        job = _Job(f, names[f], str(out), options, apply)
        rows.pop(f, None)
        row = _resumable(records.get(names[f]), f, out, opts_json, apply=apply,
                         retry_failed=retry_failed)
        state, row = _input_state(f, row, summary.get(f))
        if row is None or state == "changed":
            jobs.append(job)
            continue
        rows[f] = row
        if state == "same" and not verify:
            continue
        # a worker hashes the input and computes only if it changed
        jobs.append(dataclasses.replace(job, expect_sha256=row["sha256"]))
    return jobs, rows


def _resumable(row: dict[str, Any] | None, f: str, out: Path, opts_json: str, *,
               apply: bool, retry_failed: bool) -> dict[str, Any] | None:
    """`row` when its outputs stand for input `f` under these options, else None."""
    if row is None or row["file"] != f or row["options"] != opts_json:
        return None
    if row["verdict"] not in _CALIBRATED:
        return None if retry_failed else row
    calibrated = f"{row['name']}{_CALIBRATED_SUFFIX}"
    if row["calibrated"] != calibrated or not _whole_parquet(out / calibrated,
                                                            row["samples"]):
        row = {**row, "calibrated": None}
    return None if apply and row["calibrated"] is None else row


def _whole_parquet(path: Path, rows: int | None) -> bool:
    """True when the Parquet footer of `path` reads and it holds `rows` rows."""
    import pyarrow.parquet as pq

    try:
        return rows is not None and pq.ParquetFile(path).metadata.num_rows == rows
    except Exception:  # missing, truncated, not Parquet
        return False


def _input_state(f: str, row: dict[str, Any] | None,
                 cached: dict[str, Any] | None) -> tuple[str, dict[str, Any] | None]:
    """("same" | "unknown" | "changed", the row stamped with the input's size and time).

    The input is the same when its size and time are those of the record, or of the
    summary's row (`cached`: a worker confirmed its hash at that time) of the same hash.
    """
    if row is None or row["sha256"] is None or row["size"] is None:
        return "changed", row
    try:
        st = Path(f).stat()
    except OSError:
        return "changed", row
    if st.st_size != row["size"]:
        return "changed", row
    stamps = {row["mtime_ns"]}
    if cached is not None and cached.get("sha256") == row["sha256"] \
            and cached.get("size") == row["size"]:
        stamps.add(cached.get("mtime_ns"))
    if st.st_mtime_ns in stamps:
        return "same", {**row, "mtime_ns": st.st_mtime_ns}
    return "unknown", row


def _assign_names(files: Sequence[str], rows: dict[str, dict[str, Any]]) -> dict[str, str]:
    """Output names: kept from `rows` (records, summary), else the stem, made unique with a
    path hash."""
    names = {f: r["name"] for f, r in rows.items() if r.get("name")}
    taken = {n.lower() for n in names.values()}
    for f in sorted(files):
        if f in names:
            continue
        name = Path(f).stem
        for suffix in (".calibrated", ".cal"):  # an input named like an output
            name = name.removesuffix(suffix)
        if not name or name.lower() in taken:
            name = f"{name}-{hashlib.sha1(f.encode()).hexdigest()[:8]}"
        names[f] = name
        taken.add(name.lower())
    return names


def _options_json(options: dict[str, Any]) -> str:
    return json.dumps(options, sort_keys=True)


# ---------------------------------------------------------------------------------------
# the worker side: one file, never raising
def _run_job(job: _Job) -> dict[str, Any]:
    """Calibrate one file; return its summary row (errors become the row's message)."""
    t0 = time.perf_counter()
    out = Path(job.out_dir)
    json_path = out / f"{job.name}{_JSON_SUFFIX}"
    cal_path = out / f"{job.name}{_CALIBRATED_SUFFIX}"
    row: dict[str, Any] = {"file": job.path, "name": job.name,
                           "options": _options_json(job.options)}
    try:
        st = Path(job.path).stat()
        row.update(size=st.st_size, mtime_ns=st.st_mtime_ns)
        from .pipeline import sha256_of

        row["sha256"] = sha256_of(Path(job.path))
        if job.expect_sha256 is not None and row["sha256"] == job.expect_sha256:
            row["verdict"] = _UNCHANGED
            return row
        res = _calibrate_file(job, row["sha256"])
        row.update(_result_fields(res))
        if job.apply:
            _write_calibrated(job, res, cal_path)
            row["calibrated"] = cal_path.name
        else:
            cal_path.unlink(missing_ok=True)  # stale: from an earlier calibration
        row.update(calibration=json_path.name, seconds=time.perf_counter() - t0,
                   finished=_now())
        _write_calibration(json_path, res, row)
    except Exception as exc:  # one bad file must not stop the batch
        row.update(_error_fields(exc), calibration=None, calibrated=None,
                   seconds=time.perf_counter() - t0, finished=_now())
        _record_failure(out, row)
    return row


def _write_calibration(path: Path, res: Any, row: dict[str, Any]) -> None:
    """The calibration JSON, its summary row in ``provenance.batch``: the file's record."""
    from .io.files import atomic_write_text

    for suffix in _RECORD_SUFFIXES.values():  # stale: an earlier refusal or failure
        (path.parent / f"{row['name']}{suffix}").unlink(missing_ok=True)
    doc = res.to_dict()
    doc["provenance"]["batch"] = _jsonable_row(row)
    atomic_write_text(path, json.dumps(doc, indent=2) + "\n")


def _record_failure(out: Path, row: dict[str, Any]) -> None:
    """Remove the file's stale outputs, then write its refused or failed record."""
    from .io.files import atomic_write_text

    name = row["name"]
    stale = [f"{name}{_JSON_SUFFIX}", f"{name}{_CALIBRATED_SUFFIX}",
             *(f"{name}{s}" for v, s in _RECORD_SUFFIXES.items() if v != row["verdict"])]
    # a folder we cannot write: the row carries the message, the summary the row
    with contextlib.suppress(OSError, AccelcalError):
        for file in stale:
            (out / file).unlink(missing_ok=True)
        doc = {"format": _RECORD_FORMAT, "version": 1, "batch": _jsonable_row(row)}
        atomic_write_text(out / f"{name}{_RECORD_SUFFIXES[row['verdict']]}",
                          json.dumps(doc, indent=2) + "\n")


def _jsonable_row(row: dict[str, Any]) -> dict[str, Any]:
    return {k: row.get(k) for k in _schema()}


def _calibrate_file(job: _Job, sha256: str) -> Any:
    """`accelcal.calibrate` of the file, exactly as `accelcal calibrate` does it."""
    from .pipeline import calibrate, to_stream

    o = job.options
    stream = to_stream(job.path, fs=o["fs"], units=o["raw_units"], columns=o["columns"])
    # the result carries its warnings (verdict poor); keep them out of the worker's log.
    # The filter list is per process: exact with one thread per worker (the default here
    # and in the README's `dask worker --nthreads 1`); with several threads a warning may
    # slip through to the worker's log (never into the result).
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", AccelcalWarning)
        res = calibrate(stream, **o)
    res.provenance["input"] = job.path
    res.provenance["sha256"] = sha256
    return res


def _write_calibrated(job: _Job, res: Any, path: Path) -> None:
    from .io.writers import TableWriter
    from .pipeline import iter_calibrated, to_stream

    o = job.options
    stream = to_stream(job.path, fs=o["fs"], units=o["raw_units"], columns=o["columns"])
    with TableWriter.open(path, format="parquet") as writer:
        for chunk in iter_calibrated(res.calibration, stream):
            writer.write(chunk)


def _result_fields(res: Any) -> dict[str, Any]:
    import numpy as np

    prov, diag = res.provenance, res.diagnostics
    samples = prov.get("samples")
    fs = prov.get("fs")
    mg = to_mg(res.calibration.units)
    serial = (prov.get("metadata") or {}).get("serial")
    return {
        "verdict": res.status.value,
        "message": "; ".join(res.warnings) or None,
        "serial": None if serial is None else str(serial),
        "samples": samples,
        "hours": samples / fs / 3600.0 if samples and fs else None,
        "still_periods": diag.n_periods,
        "error_before_mg": _finite(diag.rms_before_mg),
        "error_after_mg": _finite(diag.rms_after_mg),
        "uncertainty_mg": _finite(float(np.max(res.uncertainty.offset)) * mg),
    }


def _error_fields(exc: BaseException) -> dict[str, Any]:
    refused = isinstance(exc, AccelcalError) and exc.exit_code == 3
    text = str(exc) if isinstance(exc, AccelcalError) else f"{type(exc).__name__}: {exc}"
    return {"verdict": (Verdict.REFUSED if refused else Verdict.FAILED).value,
            "message": " ".join(text.split()) or type(exc).__name__}


def _finite(x: float | None) -> float | None:
    import math

    return None if x is None or not math.isfinite(x) else float(x)


def _now() -> str:
    import datetime as dt

    return dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds")


# ---------------------------------------------------------------------------------------
# the driver: submit, collect as completed, rewrite the summary
def _run(jobs: list[_Job], rows: dict[str, dict[str, Any]], out: Path, files: Sequence[str],
         *, scheduler: Any, workers: int | None,
         progress: Callable[[BatchProgress], None] | None) -> None:
    tally = _Tally(total=len(files), skipped=len(files) - len(jobs), remaining=len(jobs))
    if progress:
        progress(tally.snapshot())
    if not jobs:
        _write_summary(out, rows)
        return
    from distributed import as_completed

    replacing = {j.path for j in jobs if _has_outputs(out, j.name)}
    with _client(scheduler, workers, len(jobs)) as client:
        futures = {client.submit(_run_job, job, key=_key(job), pure=False, retries=0): job
                   for job in jobs}
        tally.start = time.perf_counter()
        last_write = tally.start
        try:
            for fut in as_completed(futures):
                job = futures[fut]
                row, unchanged = _collect(fut, job, rows.get(job.path))
                fut.release()
                rows[job.path] = row
                tally.count(row, unchanged=unchanged, replaced=job.path in replacing)
                if time.perf_counter() - last_write >= _WRITE_EVERY or not tally.remaining:
                    _write_summary(out, rows)
                    last_write = time.perf_counter()
                if progress:
                    progress(tally.snapshot(row))
        finally:  # Ctrl-C included: keep every finished row, drop the queued tasks
            pending = [f for f in futures if not f.done()]
            if pending:
                with contextlib.suppress(Exception):
                    client.cancel(pending)
            _write_summary(out, rows)


def _collect(fut: Any, job: _Job,
             old: dict[str, Any] | None) -> tuple[dict[str, Any], bool]:
    """(The row of a finished future, True when its worker found the input unchanged).

    A task that died (worker lost) becomes a failed row, recorded here.
    """
    try:
        row = fut.result()
    except Exception as exc:
        row = {"file": job.path, "name": job.name, "options": _options_json(job.options),
               **_error_fields(exc), "finished": _now()}
        if type(exc).__name__ == "KilledWorker":
            row["message"] = ("the worker died while calibrating this file (out of memory?); "
                              f"a rerun computes it again: {row['message']}")
        _record_failure(Path(job.out_dir), row)
        return row, False
    if row.get("verdict") == _UNCHANGED and old is not None:
        return {**old, "size": row["size"], "mtime_ns": row["mtime_ns"]}, True
    return row, False


def _has_outputs(out: Path, name: str) -> bool:
    suffixes = (_JSON_SUFFIX, _CALIBRATED_SUFFIX, *_RECORD_SUFFIXES.values())
    return any((out / f"{name}{s}").exists() for s in suffixes)


def _key(job: _Job) -> str:
    return f"accelcal-{job.name}-{uuid.uuid4().hex[:8]}"


@dataclasses.dataclass
class _Tally:
    total: int
    skipped: int
    remaining: int
    calibrated: int = 0
    refused: int = 0
    failed: int = 0
    verified: int = 0
    rewritten: int = 0
    start: float = dataclasses.field(default_factory=time.perf_counter)

    def count(self, row: dict[str, Any], *, unchanged: bool, replaced: bool) -> None:
        self.remaining -= 1
        if unchanged:
            self.verified += 1
            return
        self.rewritten += replaced
        verdict = row.get("verdict")
        if verdict in _CALIBRATED:
            self.calibrated += 1
        elif verdict == Verdict.REFUSED.value:
            self.refused += 1
        else:
            self.failed += 1

    def snapshot(self, row: dict[str, Any] | None = None) -> BatchProgress:
        elapsed = time.perf_counter() - self.start
        finished = self.calibrated + self.refused + self.failed + self.verified
        eta = elapsed / finished * self.remaining if finished else None
        row = row or {}
        return BatchProgress(self.total, self.skipped, self.calibrated, self.refused,
                             self.failed, self.remaining, elapsed, eta, row.get("file"),
                             row.get("verdict"), row.get("message"), self.verified,
                             self.rewritten)


@contextlib.contextmanager
def _client(scheduler: Any, workers: int | None, n_jobs: int) -> Iterator[Any]:
    """A distributed.Client for `scheduler`; what this opens, it closes."""
    distributed = _import_distributed()
    if isinstance(scheduler, distributed.Client):
        yield scheduler
        return
    if scheduler is None:
        cpus = usable_cpus()
        n = min(workers or cpus, n_jobs)
        # the workers share the CPUs: each one's kernels get its share of them
        env = {THREADS_ENV: os.environ.get(THREADS_ENV) or str(max(1, cpus // n))}
        try:
            cluster = distributed.LocalCluster(
                n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None,
                scheduler_kwargs=_NO_DASHBOARD, env=env)
        except Exception as exc:
            raise InputError(
                f"cannot start a local Dask cluster: {exc}; in a script, call batch() under "
                "`if __name__ == '__main__':` (workers are new processes that import it)"
            ) from exc
        try:
            with distributed.Client(cluster) as client:
                yield client
        finally:
            cluster.close()
        return
    try:
        client = distributed.Client(scheduler)  # timeout: distributed.comm.timeouts.connect
    except (OSError, TimeoutError, ValueError) as exc:
        raise InputError(f"cannot reach the Dask scheduler at {scheduler}: {exc}; start one "
                         "with `dask scheduler` and give its address (tcp://host:8786)"
                         ) from None
    with client:
        yield client


def _import_distributed() -> Any:
    try:
        import distributed
    except ImportError:
        raise InputError("`accelcal batch` needs Dask distributed: "
                         "pip install 'accelcal[batch]'") from None
    return distributed


# ---------------------------------------------------------------------------------------
# the output folder
def _make_dir(out: Path) -> None:
    if out.exists() and not out.is_dir():
        raise InputError(f"{out}: is a file; --out needs a folder")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"{out}: cannot create the output folder: {exc.strerror}") from None


@contextlib.contextmanager
def _locked(out: Path) -> Iterator[None]:
    """Hold an exclusive lock on `out` (POSIX; elsewhere this does nothing)."""
    try:
        import fcntl
    except ImportError:  # Windows
        yield
        return
    with (out / _LOCK_NAME).open("a") as fh:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            raise InputError(f"{out}: another accelcal batch is writing here; wait for it "
                             "or choose another --out") from None
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def _remove_stale_tmp(out: Path) -> None:
    """Temporary files of writes that a killed worker never finished (those of live writers,
    of other hosts and anything else are kept)."""
    from .io.files import remove_stale_temporaries_in

    remove_stale_temporaries_in(out)


def _schema() -> dict[str, Any]:
    import polars as pl

    s, i, f = pl.String, pl.Int64, pl.Float64
    return {"file": s, "serial": s, "samples": i, "hours": f, "still_periods": i,
            "error_before_mg": f, "error_after_mg": f, "uncertainty_mg": f, "verdict": s,
            "message": s, "size": i, "mtime_ns": i, "sha256": s, "name": s,
            "calibration": s, "calibrated": s, "options": s, "seconds": f, "finished": s}


def _frame(rows: Sequence[dict[str, Any]]) -> Any:
    import polars as pl

    schema = _schema()
    return pl.DataFrame([{k: r.get(k) for k in schema} for r in rows], schema=schema)


def _read_summary(out: Path) -> dict[str, dict[str, Any]]:
    path = out / f"{SUMMARY_NAME}.parquet"
    if not path.exists():
        return {}
    import polars as pl

    try:
        df = pl.read_parquet(path)
    except Exception:  # truncated or corrupt: rebuilt from the records
        return {}
    if "file" not in df.columns:
        raise InputError(f"{path}: not an accelcal batch summary; choose another --out")
    return {r["file"]: r for r in df.to_dicts()}


def _read_records(out: Path) -> dict[str, dict[str, Any]]:
    """The rows recorded by the outputs in `out`, by output name; a calibration JSON wins
    over a refused or failed record of the same name. Unreadable records are left out."""
    found: dict[str, dict[str, Any]] = {}
    suffixes = [*_RECORD_SUFFIXES.values(), _JSON_SUFFIX]  # the calibration last: it wins
    for suffix in suffixes:
        for path in sorted(out.glob(f"*{suffix}")):
            row = _record_row(path, suffix)
            if row is not None:
                found[row["name"]] = row
    return found


def _record_row(path: Path, suffix: str) -> dict[str, Any] | None:
    """The summary row recorded by output `path`, or None unless it is whole and ours."""
    try:
        doc = json.loads(path.read_bytes())
    except (OSError, ValueError, RecursionError):  # unreadable, truncated, not JSON
        return None
    if not isinstance(doc, dict):
        return None
    if suffix == _JSON_SUFFIX:
        row = _calibration_record(doc)
        verdicts: Sequence[str] = _CALIBRATED
    else:
        row = doc.get("batch") if doc.get("format") == _RECORD_FORMAT else None
        verdicts = [v for v, s in _RECORD_SUFFIXES.items() if s == suffix]
    name = path.name.removesuffix(suffix)
    if not (_is_row(row) and row["name"] == name and row["verdict"] in verdicts):
        return None
    return _jsonable_row(row)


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


_REQUIRED = ("file", "name", "options", "verdict")


def _is_row(row: Any) -> bool:
    """True when every summary column of `row` has a value of its type (or None)."""
    import polars as pl

    if not isinstance(row, dict) or any(row.get(k) is None for k in _REQUIRED):
        return False
    types = {pl.String: (str,), pl.Int64: (int,), pl.Float64: (int, float)}
    for k, t in _schema().items():
        v = row.get(k)
        if v is None:
            continue
        if isinstance(v, bool) or not isinstance(v, types[t]):
            return False
        if t == pl.Int64 and not -(2**63) <= v < 2**63:
            return False
    return True


def _write_summary(out: Path, rows: dict[str, dict[str, Any]]) -> None:
    from .io.files import atomic_write

    df = _frame([rows[f] for f in sorted(rows)])
    atomic_write(out / f"{SUMMARY_NAME}.parquet", lambda p: df.write_parquet(p))
    atomic_write(out / f"{SUMMARY_NAME}.csv", lambda p: df.write_csv(p))
