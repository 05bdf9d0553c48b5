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
- **For cohorts.** The summary holds what a cohort study checks of each recording (device,
  serial, first and last time, sample rate, hours, GGIR's and accelcal's errors, the
  held-out error, the full matrix, the verdict, its reason and the warnings as text;
  `accelcal._batch_cohort`); with ``ggir_coefficients`` the batch also fits GGIR's form on
  GGIR's own windows of each file and writes GGIR's coefficient table.
- **Anywhere.** Without a scheduler a `distributed.LocalCluster` sized to the machine runs
  (one single-threaded worker process per core); with a scheduler address the same call
  runs on any Dask cluster whose workers see the input and output paths.

Dask is an optional extra (``pip install 'accelcal[batch]'``) imported only when a batch
runs.
"""

from __future__ import annotations

import contextlib
import dataclasses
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

from ._batch_cohort import (
    Seen,
    error_reason,
    ggir_fields,
    is_ggir_table,
    warning_text,
    write_ggir,
)
from ._batch_cohort import result_fields as cohort_fields
from ._batch_folder import (
    _CALIBRATED_SUFFIX,
    _JSON_SUFFIX,
    _LOCK_NAME,
    Verdict,
    _has_outputs,
    _is_own_output,
    _locked,
    _make_dir,
    _read_records,
    _read_summary,
    _record_failure,
    _remove_if_unused,
    _remove_stale_tmp,
    _whole_parquet,
    _write_calibration,
    _write_summary,
)
from ._batch_folder import CALIBRATED as _CALIBRATED
from ._batch_folder import SUMMARY_NAME as SUMMARY_NAME  # the command line names it
from ._batch_row import BatchRow, frame
from ._blocks import THREADS_ENV, usable_cpus
from ._errors import AccelcalError, AccelcalWarning, InputError
from ._hints import Hint, hinted, joined, message_of, squeezed
from ._provenance import sha256_of, sha256_soon
from ._scheduler import TIMEOUT as _TIMEOUT
from ._scheduler import (
    check_scheduler,
    check_timeout,
    interrupts_deferred,
    quiet_after_interrupt,
)
from ._spec import CalibrateSpec
from ._units import to_mg

__all__ = ["BatchProgress", "BatchRow", "Verdict", "batch", "exit_code", "expand_inputs"]

_GLOB_CHARS = re.compile(r"[*?\[]")
_WRITE_EVERY = 1.0  # s between summary rewrites while files finish
# the scheduler serves HTTP (health, metrics) even without a dashboard, by default on
# port 8787: a second cluster would warn that it is taken; a free loopback port does not
_NO_DASHBOARD = {"dashboard": False, "dashboard_address": "127.0.0.1:0"}
_EXIT_ALL_CALIBRATED = 0
_EXIT_SOME_NOT_CALIBRATED = 4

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
    options: CalibrateSpec
    apply: bool
    expect_sha256: str | None = None
    skip_refused: bool = False  # with `apply`: write nothing of a refused file
    ggir: bool = False  # GGIR's row too: its form on GGIR's own windows (`ggir_fields`)


# ---------------------------------------------------------------------------------------
# the front door
def batch(
    paths: str | Path | Iterable[str | Path],
    out_dir: str | Path,
    *,
    scheduler: Any = None,
    workers: int | None = None,
    apply: bool = False,
    skip_refused: bool = False,
    retry_failed: bool = False,
    verify: bool = False,
    progress: Callable[[BatchProgress], None] | None = None,
    ggir_coefficients: str | Path | None = None,
    wording: Callable[[str], str] | None = None,
    timeout: float = _TIMEOUT,
    model: str = "triangular",
    solver: str = "lm",
    units: str = "g",
    gravity: float | None = None,
    loss: str = "huber",
    temperature: bool | None = None,
    fs: float | None = None,
    raw_units: str | None = None,
    columns: Any = None,
    timezone: str | None = None,
    window: float = 1.0,
    threshold: float | None = None,
    min_duration: float = 2.0,
    method: str = "accelcal",
) -> Any:
    """Calibrate every file of `paths` in parallel; write one JSON per file and a summary.

    Parameters
    ----------
    paths : path, glob pattern, or iterable of them
        Input recordings (any format `accelcal.io.scan` reads). Patterns are expanded
        (``**`` recursively); a pattern that matches nothing or a missing file is an error.
    out_dir : path
        Folder of the results (made when missing; its parent folder must exist): per input
        ``<name>.cal.json`` (its stem, unique), ``<name>.calibrated.parquet`` with `apply`,
        or ``<name>.refused.json`` / ``.failed.json``; ``summary.parquet`` / ``.csv``
        (every file processed here, rebuilt from those). These names are the batch's own
        there: an input of such a name in `out_dir` is left out when a pattern matches it,
        and refused when named. A refused run leaves no folder it made behind.
    scheduler : str, distributed.Client, or cluster, optional
        A Dask scheduler address (``tcp://host:8786``), a client or a cluster. Default: a
        `distributed.LocalCluster` of `workers` one-thread processes, while there is work.
    workers : int, optional
        Worker processes of the local cluster (default: the number of cores, at most one
        per file to compute). Only without `scheduler`.
    apply : bool
        Also write each calibrated recording (Parquet, output units; time as
        time-zone-aware timestamps where the clock's zone is known, and the ``imputed``
        column where the reader filled samples in, as `accelcal apply` writes them) beside
        its JSON. A refused file is written too, uncalibrated (the raw samples, converted to
        the output units where the raw units are g or m/s^2), with the column
        ``uncalibrated`` true on every row (false in the calibrated files), as GGIR carries
        on with a file it cannot calibrate; unless `skip_refused`.
    skip_refused : bool
        With `apply`, write nothing of a refused file (its record and summary row only).
    retry_failed : bool
        Compute refused and failed files again even when their input is unchanged.
    verify : bool
        Check the SHA-256 of inputs whose size and time match too (reads every file); one
        found unchanged is verified (`BatchProgress.verified`), not computed again.
    progress : callable, optional
        Called with a `BatchProgress` once after planning (when there is work, once the
        cluster is ready) and after every finished file.
    ggir_coefficients : path, optional
        Also write GGIR's coefficient table (`accelcal.ggir.to_csv`, for GGIR's
        ``backup.cal.coef``) here, atomically, after the summary: one row per file of this
        run's inputs, named by the input's base name: its calibration where that is of
        GGIR's form, else GGIR's method (`accelcal.calibrate` with method="ggir", one more
        pass over the file) on GGIR's own 10-s windows, with the errors there as GGIR
        states them (`accelcal._batch_cohort.ggir_fields`). Files GGIR's method refuses,
        failed files and raw counts get no row: GGIR calibrates those itself. It is
        checked before any work: an input that is this path is refused unless it is such a
        table (of an earlier run, matched again: left out).
    wording : callable, optional
        Maps the texts of the summary (its ``message``, ``reason`` and ``warnings``
        columns, in the files and the frame returned) and of the progress' ``message``,
        which name the parameters of `accelcal.calibrate` (``threshold=...``), to the words
        of the summary's readers (the command line passes its flags). The files' own
        records keep the texts as the fit wrote them. Default: as written.
    timeout : float
        Seconds to wait for a `scheduler` given by address to accept the connection and to
        answer (default 30); a port that stays silent or speaks another protocol is refused.
    model, solver, units, gravity, loss, temperature, fs, raw_units, columns, timezone, \
window, threshold, min_duration
        As in `accelcal.calibrate` (`timezone`: the zone of the devices' clocks, over the
        zone each file states, for the summary's times and the calibrated files). A change
        of any of them computes every file again.
    method : {"accelcal", "ggir"}
        As in `accelcal.calibrate`: "ggir" is GGIR's auto-calibration (its windows,
        threshold and offset + gain model; the still detector's and the fit's options keep
        their defaults). A change of method computes every file again.

    Returns
    -------
    polars.DataFrame
        The summary rows of this run's inputs, in input order: one column per field of
        `BatchRow`, whose fields declare each column's name, type and meaning (``file``,
        ``device``, ``serial``, ``start`` and ``end`` as ISO 8601 with the clock's offset,
        the fit's errors in mg, ``coefficients``, ``verdict``, ``message``, ``reason``,
        ``warnings``, the input's ``size``, ``mtime_ns`` and ``sha256``, the outputs'
        names, ...), then GGIR's row (``ggir.scale_x`` ... ``ggir.message``) with
        `ggir_coefficients` (null otherwise, and where GGIR's method refuses the file). A
        refused or failed file's row keeps what was read of it (device, serial, times,
        samples, hours).

    Raises
    ------
    InputError
        Dask is not installed, an option is invalid, an input is missing, `out_dir` is not
        writable or in use by another batch, or the scheduler cannot be reached.
    """
    spec = CalibrateSpec.from_arguments(locals())  # the options, validated once
    _check_workers(workers, scheduler)
    if wording is not None and not callable(wording):
        raise InputError(f"`wording` must be a function of a text, got {wording!r}")
    say = _Wording(wording)
    timeout = check_timeout(timeout)
    if skip_refused and not apply:
        raise InputError(hinted(Hint("skip_refused", True), " chooses what ",
                                Hint("apply", True), " writes of a refused file; give ",
                                Hint("apply", True), " too, or leave ",
                                Hint("skip_refused", True), " out"))
    out = _out_folder(out_dir)
    ggir_path = _ggir_target(ggir_coefficients, out)
    files = _without_ggir_table(expand_inputs(paths, exclude_dir=out), ggir_path)
    _import_distributed()
    made = _make_dir(out)
    try:
        with _locked(out):
            _remove_stale_tmp(out)
            jobs, rows = _plan(files, _read_summary(out), _read_records(out), out, spec,
                               apply=apply, retry_failed=retry_failed, verify=verify,
                               skip_refused=skip_refused,
                               ggir=ggir_path is not None or spec.method == "ggir")
            _run(jobs, rows, out, files, scheduler=scheduler, workers=workers,
                 progress=progress, say=say, timeout=timeout)
            summary = say.rows(rows[f] for f in files)
            if ggir_path is not None:
                write_ggir(ggir_path, summary)
            return frame(summary)
    except BaseException:
        if made:  # refused or interrupted before any output: no folder left behind
            _remove_if_unused(out)
        raise


def _out_folder(out_dir: str | Path) -> Path:
    """`out_dir` as a Path, refused before any work when it cannot be the results' folder:
    empty, a file, or in a folder that does not exist (one missing level is made)."""
    if str(out_dir) == "":
        raise InputError(hinted("the name of the results' folder is empty: give one (",
                                Hint("out_dir"), ")"))
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise InputError(hinted(f"{out}: is a file; give a folder (", Hint("out_dir"), ")"))
    parent = out.parent
    if not out.exists() and not parent.is_dir():
        what = "is a file, not a folder" if parent.exists() else "does not exist"
        raise InputError(hinted(f"{out}: folder {parent} {what}; give a folder in an "
                                "existing one, or make its parent first (", Hint("out_dir"),
                                ")"))
    return out


def _ggir_target(path: str | Path | None, out: Path) -> Path | None:
    """The resolved path of GGIR's table, checked before any work (its folder may be the
    output folder, which the batch makes): not a folder, a device or an output of the
    batch, in a folder that exists and is writable."""
    if path is None:
        return None
    if str(path) == "":
        raise InputError(hinted("the name of GGIR's coefficient table is empty: give one (",
                                Hint("ggir_coefficients"), ")"))
    p = Path(path).resolve()
    if p == out.resolve():
        raise InputError(hinted(f"{path}: is the results' folder (", Hint("out_dir"),
                                "); give GGIR's coefficients a file name (",
                                Hint("ggir_coefficients", "coefficients.csv"), ")"))
    if p.is_dir():
        raise InputError(hinted(f"{path}: is a folder; give a file for GGIR's coefficients (",
                                Hint("ggir_coefficients", "coefficients.csv"), ")"))
    in_out = p.parent == out.resolve()
    if in_out and (_is_own_output(p.name) or p.name == _LOCK_NAME):
        raise InputError(hinted(f"{path}: is the name of one of the batch's own outputs in "
                                f"{out}; choose another name (", Hint("ggir_coefficients"),
                                ")"))
    if not p.parent.is_dir() and not in_out:
        raise InputError(hinted(f"{path}: its folder does not exist; create it or choose "
                                "another file (", Hint("ggir_coefficients"), ")"))
    if p.parent.is_dir():
        from .io.files import check_output_path  # io brings pyarrow: only when it runs

        try:
            check_output_path(p)
        except InputError as exc:
            raise InputError(hinted(message_of(exc), " (", Hint("ggir_coefficients"),
                                    ")")) from None
    return p


@dataclasses.dataclass(frozen=True)
class _Wording:
    """The summary's texts (`batch`'s `wording`) as its readers read them."""

    wording: Callable[[str], str] | None = None
    fields: tuple[str, ...] = ("message", "reason", "warnings", "ggir_message")

    def text(self, text: str | None) -> str | None:
        return text if self.wording is None or text is None else self.wording(text)

    def rows(self, rows: Iterable[BatchRow]) -> list[BatchRow]:
        """The rows, the texts of their `fields` worded."""
        if self.wording is None:
            return list(rows)
        return [dataclasses.replace(r, **{k: self.text(getattr(r, k)) for k in self.fields})
                for r in rows]


def _without_ggir_table(files: list[str], ggir_path: Path | None) -> list[str]:
    """`files` without GGIR's table of an earlier run (a pattern matched it again); an input
    that is `ggir_path` but not such a table would be overwritten: refused."""
    if ggir_path is None:
        return files
    from .io.files import same_file

    linked = ggir_path.exists() and ggir_path.stat().st_nlink > 1  # else only its own path
    kept = []
    for f in files:  # resolved paths: a symbolic link to the table is the table's path
        if f == str(ggir_path) or (linked and same_file(Path(f), ggir_path)):
            if not is_ggir_table(ggir_path):
                raise InputError(hinted(Hint("ggir_coefficients", str(ggir_path)),
                                        " would overwrite the input; choose another name"))
            continue
        kept.append(f)
    if not kept:
        raise InputError("the inputs match only GGIR's table of this batch; give recordings")
    return kept


def _check_workers(workers: Any, scheduler: Any) -> None:
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int)
                                or workers < 1):
        raise InputError(f"`workers` must be a positive integer, got {workers!r}")
    if workers is not None and scheduler is not None:
        raise InputError("`workers` sizes the local cluster; with a scheduler its own "
                         "workers run the tasks (start more with `dask worker`)")


def exit_code(summary: Any) -> int:
    """0 when every file of `summary` is calibrated (ok or poor), 4 when any is not."""
    verdicts = set(summary["verdict"].to_list())
    return _EXIT_ALL_CALIBRATED if verdicts <= set(_CALIBRATED) else _EXIT_SOME_NOT_CALIBRATED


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
            matches = [_named_input(text, excluded)]
        for m in matches:
            p = Path(m).resolve()
            if excluded is not None and p.parent == excluded and _is_own_output(p.name):
                continue
            out[str(p)] = None
    if not out:
        raise InputError("the inputs match only this batch's own outputs")
    return list(out)


def _named_input(text: str, out: Path | None) -> str:
    """`text`, an input named (not a pattern), after checking that it is a readable regular
    file (a named pipe would block the worker forever) and not an output of the batch."""
    p = Path(text)
    if p.is_dir():
        raise InputError(f"{text}: is a folder; give a pattern such as '{p / '*.csv'}'")
    if not p.exists():
        raise InputError(f"{text}: no such file")
    from .io.files import check_input_file

    check_input_file(p)
    resolved = p.resolve()
    if out is not None and resolved.parent == out and _is_own_output(resolved.name):
        raise InputError(hinted(f"{text}: is the name of one of the batch's own outputs in "
                                f"{out}, which it would overwrite; give recordings, or another "
                                "folder for the results (", Hint("out_dir"), ")"))
    return text


# ---------------------------------------------------------------------------------------
# planning: which files to compute, under which names
def _plan(files: Sequence[str], summary: dict[str, BatchRow],
          records: Mapping[str, BatchRow], out: Path, options: CalibrateSpec, *,
          apply: bool, retry_failed: bool, verify: bool, skip_refused: bool = False,
          ggir: bool = False) -> tuple[list[_Job], dict[str, BatchRow]]:
    """(The jobs of the files that are not up to date, the summary rows by file).

    The rows are the earlier `summary`'s, overridden by the `records` on disk (by output
    name); a file of this run keeps a row only when its outputs are valid for its input
    (its record's, newly stamped) or may be (a worker checks the hash).
    """
    owner = {name.lower(): r.file for name, r in records.items()}  # names on disk
    rows = {f: r for f, r in summary.items()  # a row whose name's outputs are another's
            if owner.get(str(r.name).lower(), f) == f}  # is out of date
    rows.update({str(r.file): r for r in records.values()})
    names = _assign_names(files, rows)
    opts_json = _options_json(options)
    jobs = []
    for f in files:
        job = _Job(f, names[f], str(out), options, apply, skip_refused=skip_refused,
                   ggir=ggir)
        rows.pop(f, None)
        row = _resumable(records.get(names[f]), f, out, opts_json, apply=apply,
                         retry_failed=retry_failed, skip_refused=skip_refused, ggir=ggir)
        state, row = _input_state(f, row, summary.get(f))
        if row is None or state == "changed":
            jobs.append(job)
            continue
        rows[f] = row
        if state == "same" and not verify:
            continue
        # a worker hashes the input and computes only if it changed
        jobs.append(dataclasses.replace(job, expect_sha256=row.sha256))
    return jobs, rows


def _resumable(row: BatchRow | None, f: str, out: Path, opts_json: str, *,
               apply: bool, retry_failed: bool, skip_refused: bool = False,
               ggir: bool = False) -> BatchRow | None:
    """`row` when its outputs stand for input `f` under these options, else None.

    With `ggir` (GGIR's table is asked for) a row without GGIR's pass is computed again.

    A refused file's outputs stand unless `apply` asks for its uncalibrated copy and that
    is not whole, or `skip_refused` for none and there is one; without `apply` a copy from
    an earlier run stays (as calibrated files' do). A calibrated Parquet without the
    ``uncalibrated`` column (of an older batch) is not whole.
    """
    if row is None or row.file != f or row.options != opts_json:
        return None
    if ggir and not row.ggir_ran and row.verdict != Verdict.FAILED.value:
        return None
    if row.verdict == Verdict.REFUSED.value and not retry_failed:
        copy = row.calibrated
        whole = copy is not None and _whole_parquet(out / copy, row.samples, _FLAGGED)
        if apply and not skip_refused and not whole:
            return None  # computed again: its uncalibrated copy is written
        if apply and skip_refused and copy is not None:
            return None  # computed again: its copy is removed
        return row if whole or copy is None else dataclasses.replace(row, calibrated=None)
    if row.verdict not in _CALIBRATED:
        return None if retry_failed else row
    calibrated = f"{row.name}{_CALIBRATED_SUFFIX}"
    if row.calibrated != calibrated or not _whole_parquet(out / calibrated, row.samples,
                                                          _FLAGGED):
        row = dataclasses.replace(row, calibrated=None)
    return None if apply and row.calibrated is None else row


def _input_state(f: str, row: BatchRow | None,
                 cached: BatchRow | None) -> tuple[str, BatchRow | None]:
    """("same" | "unknown" | "changed", the row stamped with the input's size and time).

    The input is the same when its size and time are those of the record, or of the
    summary's row (`cached`: a worker confirmed its hash at that time) of the same hash.
    """
    if row is None or row.sha256 is None or row.size is None:
        return "changed", row
    try:
        st = Path(f).stat()
    except OSError:
        return "changed", row
    if st.st_size != row.size:
        return "changed", row
    stamps = {row.mtime_ns}
    if cached is not None and cached.sha256 == row.sha256 and cached.size == row.size:
        stamps.add(cached.mtime_ns)
    if st.st_mtime_ns in stamps:
        return "same", dataclasses.replace(row, mtime_ns=st.st_mtime_ns)
    return "unknown", row


def _assign_names(files: Sequence[str], rows: dict[str, BatchRow]) -> dict[str, str]:
    """Output names: kept from `rows` (records, summary), else the stem, made unique with a
    path hash."""
    names = {f: r.name for f, r in rows.items() if r.name}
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


_NOT_RECORDED = ("points",)  # not a batch option: records name the ones it takes
# newer options, recorded only when they differ from these defaults: the records of earlier
# batches (without them) stay valid for the defaults
_RECORDED_UNLESS = {"timezone": None, "method": "accelcal"}
_FLAGGED = ("uncalibrated",)  # a calibrated Parquet without it is of an older batch


def _options_json(options: CalibrateSpec) -> str:
    """The options as a record holds them: a change of any computes the file again."""
    kw = {k: v for k, v in options.keywords().items() if k not in _NOT_RECORDED
          and not (k in _RECORDED_UNLESS and v == _RECORDED_UNLESS[k])}
    return json.dumps(kw, sort_keys=True)


# ---------------------------------------------------------------------------------------
# the worker side: one file, never raising
def _run_job(job: _Job) -> BatchRow:
    """Calibrate one file; return its summary row (errors become the row's message)."""
    t0 = time.perf_counter()
    out = Path(job.out_dir)
    json_path = out / f"{job.name}{_JSON_SUFFIX}"
    cal_path = out / f"{job.name}{_CALIBRATED_SUFFIX}"
    row = BatchRow(file=job.path, name=job.name, options=_options_json(job.options))
    seen, noticed = Seen(), []
    try:
        st = Path(job.path).stat()
        row.size, row.mtime_ns = st.st_size, st.st_mtime_ns
        if job.expect_sha256 is not None:  # the hash decides whether there is work
            row.sha256 = sha256_of(Path(job.path))
            if row.sha256 == job.expect_sha256:
                row.verdict = _UNCHANGED
                return row
            res = _calibrate_file(job, row.sha256, seen, noticed)
        else:
            res = _calibrate_hashing(job, row, seen, noticed)
        row.update(seen.fields())
        row.update(_result_fields(res))
        if job.ggir:
            row.update(_ggir_pass(job, res))
        row.warnings = warning_text([*res.warnings, *noticed])
        if job.apply:
            with _warnings_into([]):  # the reader's warnings, said while calibrating
                _write_calibrated(job, res, cal_path)
            row.calibrated = cal_path.name
        else:
            cal_path.unlink(missing_ok=True)  # stale: from an earlier calibration
        row.calibration, row.seconds = json_path.name, time.perf_counter() - t0
        row.finished = _now()
        _write_calibration(json_path, res, row)
    except Exception as exc:  # one bad file must not stop the batch
        row.update(seen.fields())
        row.update(_error_fields(exc))
        row.warnings, row.calibration, row.calibrated = warning_text(noticed), None, None
        if job.ggir and row.verdict == Verdict.REFUSED.value:
            with contextlib.suppress(Exception):  # the refusal stands as it is
                row.update(_ggir_pass(job, None))
        if job.apply and not job.skip_refused and row.verdict == Verdict.REFUSED.value:
            _write_uncalibrated(job, row, cal_path, noticed)
        row.seconds, row.finished = time.perf_counter() - t0, _now()
        _record_failure(out, row)
    return row


def _ggir_pass(job: _Job, res: Any) -> dict[str, Any]:
    """GGIR's row of the file (`accelcal._batch_cohort.ggir_fields`): GGIR's method on its
    own 10-s windows (one more pass over the file, unless the batch runs GGIR's method),
    refused or not; `res` is the file's calibration (None when refused)."""
    from .pipeline import calibrate_spec

    if res is not None and job.options.method == "ggir":
        windows = res
    else:
        try:
            with _warnings_into([]):  # the reader's were said while calibrating
                windows = calibrate_spec(_stream(job),
                                         dataclasses.replace(job.options, method="ggir"))
        except AccelcalError as exc:  # GGIR's method refuses the file: no row
            windows = exc
    return ggir_fields(res, windows, _finite)


def _calibrate_hashing(job: _Job, row: BatchRow, seen: Seen, noticed: list[str]) -> Any:
    """`_calibrate_file` with the input's SHA-256 (into `row`) read beside the calibration's
    pass, as `accelcal calibrate` reads it (`sha256_soon`), not in a pass of its own before.

    What the worker records is what hashing first gave: the calibration's error when the
    file hashes, else the hash's error, with nothing read (`seen` and `noticed` as a
    calibration that never started leaves them)."""
    digest = sha256_soon(job.path)
    try:
        res = _calibrate_file(job, None, seen, noticed)
    except BaseException as exc:
        failure: BaseException | None = exc
        if not isinstance(exc, Exception):  # interrupted: the hash is not waited for
            digest.cancel()
            raise
    else:
        failure = None
    try:
        row.sha256 = digest.result()
    except Exception:
        seen.forget()
        noticed.clear()
        raise
    if failure is not None:
        raise failure
    res.provenance["sha256"] = row.sha256
    return res


def _calibrate_file(job: _Job, sha256: str | None, seen: Seen, noticed: list[str]) -> Any:
    """`accelcal.calibrate` of the file, exactly as `accelcal calibrate` does it; `seen`
    watches what it reads, `noticed` receives the texts of the warnings it raised."""
    from .pipeline import calibrate_spec

    with _warnings_into(noticed):  # the reader's (opening the file too) and the fit's
        res = calibrate_spec(seen.watch(_stream(job)), job.options)
    res.provenance["input"] = job.path
    res.provenance["sha256"] = sha256
    return res


@contextlib.contextmanager
def _warnings_into(noticed: list[str]) -> Iterator[None]:
    """Our warnings' texts into `noticed` (the row's), kept out of the worker's log; others
    go to the log as before. The filter list is per process: exact with one thread per
    worker (the default here and in the README's `dask worker --nthreads 1`); with several
    threads a warning may slip through to the worker's log (never into a result)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", AccelcalWarning)
        try:
            yield
        finally:
            noticed.extend(message_of(w.message) for w in caught
                           if issubclass(w.category, AccelcalWarning))
            others = [w for w in caught if not issubclass(w.category, AccelcalWarning)]
    for w in others:  # not ours: to the worker's log as before
        warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)


def _stream(job: _Job) -> Any:
    """The input of `job` as `accelcal calibrate` reads it."""
    from .pipeline import to_stream

    read = job.options.read
    return to_stream(job.path, fs=read.fs, units=job.options.fit.raw_units,
                     columns=read.columns, timezone=read.timezone)


def _write_calibrated(job: _Job, res: Any, path: Path) -> None:
    from .pipeline import iter_calibrated

    stream = _stream(job)
    _write_chunks(path, stream, iter_calibrated(res.calibration, stream), uncalibrated=False)


def _write_uncalibrated(job: _Job, row: BatchRow, path: Path,
                        noticed: list[str]) -> None:
    """A refused file's samples as read, in the output units where the raw units are g or
    m/s^2 (else as they are, said in the row's warnings), flagged ``uncalibrated``. When it
    cannot be written the file stays refused, its message says why, and a rerun with
    `apply` tries again."""
    import dataclasses as dc

    from ._units import convert
    from .still import guess_units

    units = job.options.fit.units

    def chunks(stream: Any) -> Iterator[Any]:
        factor: float | None = None
        for k, chunk in enumerate(stream):
            if k == 0:
                raw = job.options.fit.raw_units or stream.units
                if raw not in ("g", "m/s^2", "counts"):
                    raw = guess_units(chunk.acc)
                factor = convert(raw, units)
                if factor is None:
                    noticed.append(f"written uncalibrated in the file's raw units ({raw}): "
                                   f"they have no conversion to {units}")
            if factor is not None:
                chunk = dc.replace(chunk, acc=chunk.acc * factor, units=units)
            yield chunk

    try:
        with _warnings_into([]):  # the reader's warnings, said while calibrating
            stream = _stream(job)
            _write_chunks(path, stream, chunks(stream), uncalibrated=True)
    except Exception as exc:  # still refused; a rerun tries the copy again
        why = _error_fields(exc)["message"]
        row.message = f"{row.message}; its uncalibrated recording was not written: {why}"
        return
    row.calibrated = path.name
    row.warnings = warning_text(noticed)


def _write_chunks(path: Path, stream: Any, chunks: Iterable[Any], *,
                  uncalibrated: bool) -> None:
    """Write `chunks` of `stream` as `accelcal apply` writes them (the clock's zone, the
    imputed column), with the ``uncalibrated`` flag column."""
    from ._clock import clock_of
    from .io.writers import TableWriter

    meta = stream.metadata or {}
    with TableWriter.open(path, format="parquet", clock=clock_of(meta),
                          imputed=bool(meta.get("n_imputed")),
                          flags={"uncalibrated": uncalibrated}) as writer:
        for chunk in chunks:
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
        "message": joined("; ", res.warnings) or None,
        "serial": None if serial is None else str(serial),
        "fs": _finite(fs),
        "samples": samples,
        "hours": samples / fs / 3600.0 if samples and fs else None,
        "still_periods": diag.n_periods,
        "error_before_mg": _finite(diag.rms_before_mg),
        "error_after_mg": _finite(diag.rms_after_mg),
        "uncertainty_mg": _finite(float(np.max(res.uncertainty.offset)) * mg),
        **cohort_fields(res, _finite),
    }


def _error_fields(exc: BaseException) -> dict[str, Any]:
    refused = isinstance(exc, AccelcalError) and exc.exit_code == 3
    text = message_of(exc) if isinstance(exc, AccelcalError) else f"{type(exc).__name__}: {exc}"
    message = squeezed(text) or type(exc).__name__
    return {"verdict": (Verdict.REFUSED if refused else Verdict.FAILED).value,
            "message": message, **error_reason(exc, message)}


def _finite(x: float | None) -> float | None:
    import math

    return None if x is None or not math.isfinite(x) else float(x)


def _now() -> str:
    import datetime as dt

    return dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds")


# ---------------------------------------------------------------------------------------
# the driver: submit, collect as completed, rewrite the summary
def _run(jobs: list[_Job], rows: dict[str, BatchRow], out: Path, files: Sequence[str],
         *, scheduler: Any, workers: int | None,
         progress: Callable[[BatchProgress], None] | None, say: _Wording = _Wording(),
         timeout: float = _TIMEOUT) -> None:
    tally = _Tally(total=len(files), skipped=len(files) - len(jobs), remaining=len(jobs))
    if not jobs:
        if progress:
            progress(tally.snapshot())
        _write_summary(out, rows, say.rows)
        return
    from distributed import as_completed

    replacing = {j.path for j in jobs if _has_outputs(out, j.name)}
    with _client(scheduler, workers, len(jobs), timeout) as client:
        if progress:  # once the cluster is there: a refused scheduler is all that is said
            progress(tally.snapshot())
        futures = {client.submit(_run_job, job, key=_key(job), pure=False, retries=0): job
                   for job in jobs}
        tally.start = time.perf_counter()
        last_write = tally.start
        unwritten = True  # rows the summary files do not hold yet
        try:
            for fut in as_completed(futures):
                job = futures[fut]
                row, unchanged = _collect(fut, job, rows.get(job.path))
                fut.release()
                rows[job.path] = row
                unwritten = True
                tally.count(row, unchanged=unchanged, replaced=job.path in replacing)
                if time.perf_counter() - last_write >= _WRITE_EVERY or not tally.remaining:
                    _write_summary(out, rows, say.rows)
                    last_write, unwritten = time.perf_counter(), False
                if progress:
                    progress(tally.snapshot(say.rows([row])[0]))
        finally:  # Ctrl-C included: keep every finished row, drop the queued tasks
            pending = [f for f in futures if not f.done()]
            if pending:
                with contextlib.suppress(Exception):
                    client.cancel(pending)
            if unwritten:  # the last file's rewrite above holds every row
                _write_summary(out, rows, say.rows)


def _collect(fut: Any, job: _Job, old: BatchRow | None) -> tuple[BatchRow, bool]:
    """(The row of a finished future, True when its worker found the input unchanged).

    A task that died (worker lost) becomes a failed row, recorded here.
    """
    try:
        row = fut.result()
    except Exception as exc:
        row = BatchRow(file=job.path, name=job.name, options=_options_json(job.options))
        row.update(_error_fields(exc))
        row.finished = _now()
        if type(exc).__name__ == "KilledWorker":
            row.message = ("the worker died while calibrating this file (out of memory?); "
                           f"a rerun computes it again: {row.message}")
        _record_failure(Path(job.out_dir), row)
        return row, False
    if row.verdict == _UNCHANGED and old is not None:
        return dataclasses.replace(old, size=row.size, mtime_ns=row.mtime_ns), True
    return row, False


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

    def count(self, row: BatchRow, *, unchanged: bool, replaced: bool) -> None:
        self.remaining -= 1
        if unchanged:
            self.verified += 1
            return
        self.rewritten += replaced
        verdict = row.verdict
        if verdict in _CALIBRATED:
            self.calibrated += 1
        elif verdict == Verdict.REFUSED.value:
            self.refused += 1
        else:
            self.failed += 1

    def snapshot(self, row: BatchRow | None = None) -> BatchProgress:
        elapsed = time.perf_counter() - self.start
        finished = self.calibrated + self.refused + self.failed + self.verified
        eta = elapsed / finished * self.remaining if finished else None
        row = row or BatchRow()
        return BatchProgress(self.total, self.skipped, self.calibrated, self.refused,
                             self.failed, self.remaining, elapsed, eta, row.file,
                             row.verdict, row.message, self.verified, self.rewritten)


@contextlib.contextmanager
def _client(scheduler: Any, workers: int | None, n_jobs: int,
            timeout: float = _TIMEOUT) -> Iterator[Any]:
    """A distributed.Client for `scheduler`; what this opens, it closes."""
    distributed = _import_distributed()
    if isinstance(scheduler, distributed.Client):
        yield scheduler
        return
    if scheduler is None:
        with _local_client(distributed, workers, n_jobs) as client:
            yield client
        return
    if isinstance(scheduler, str):
        check_scheduler(scheduler, timeout)
    try:
        client = distributed.Client(scheduler, timeout=timeout)
    except Exception as exc:  # OSError, TimeoutError, ValueError; MemoryError of bad bytes
        why = " ".join(str(exc).split()) or type(exc).__name__
        raise InputError(f"cannot reach the Dask scheduler at {scheduler}: {why}; start one "
                         "with `dask scheduler` and give its address (tcp://host:8786)"
                         ) from None
    with client:
        yield client


@contextlib.contextmanager
def _local_client(distributed: Any, workers: int | None, n_jobs: int) -> Iterator[Any]:
    """A client of a new `distributed.LocalCluster`, closed at the end. Ctrl-C waits until
    the cluster has started (a half-started one cannot be closed) and its workers ignore
    it: this process closes them."""
    cpus = usable_cpus()
    n = min(workers or cpus, n_jobs)
    # the workers share the CPUs: each one's kernels get its share of them
    env = {THREADS_ENV: os.environ.get(THREADS_ENV) or str(max(1, cpus // n))}
    with quiet_after_interrupt() as hush, contextlib.ExitStack() as stack:
        with interrupts_deferred():
            try:
                cluster = distributed.LocalCluster(
                    n_workers=n, threads_per_worker=1, processes=True,
                    dashboard_address=None, scheduler_kwargs=_NO_DASHBOARD, env=env)
            except Exception as exc:
                raise InputError(
                    f"cannot start a local Dask cluster: {exc}; in a script, call batch() "
                    "under `if __name__ == '__main__':` (workers are new processes that "
                    "import it)") from exc
            stack.callback(cluster.close)
            client = stack.enter_context(distributed.Client(cluster))
        try:
            yield client
        except BaseException as exc:
            hush(exc)
            raise


def _import_distributed() -> Any:
    try:
        import distributed
    except ImportError:
        raise InputError("`accelcal batch` needs Dask distributed: "
                         "pip install 'accelcal[batch]'") from None
    return distributed
