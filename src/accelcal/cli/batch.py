"""The `accelcal batch` command: its options, the call of `accelcal.batch.batch` and the
progress it prints."""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .._errors import InputError
from .._scheduler import TIMEOUT as _TIMEOUT

if TYPE_CHECKING:  # accelcal.batch (and its folder's rules) load when `batch` runs
    from ..batch import BatchProgress
from ._flags import flagged
from ._options import (
    check_ggir,
    fit_flags,
    fit_keywords,
    ggir_flag,
    json_flag,
    method,
    output_flag,
    print_json,
    read_flags,
    read_keywords,
    still_flags,
    still_keywords,
)

__all__ = ["register"]


def register(sub: Any) -> None:
    """Add the `batch` command to the `accelcal` sub-parsers `sub`."""
    b = sub.add_parser(
        "batch", help="calibrate many files in parallel (Dask)",
        description="Calibrate every input in its own Dask task; write DIR/<name>.cal.json "
                    "per file and DIR/summary.parquet and .csv. A rerun skips files already "
                    "done. Exit code 0 when every file was calibrated, 4 when any was "
                    "refused or failed (see the summary), 2 for bad usage.")
    b.add_argument("inputs", nargs="+", metavar="INPUT",
                   help="files or glob patterns (quote them to let accelcal expand '**')")
    output_flag(b, "--out", required=True, metavar="DIR",
                help="folder of the results (made when missing, in an existing folder)")
    b.add_argument("--scheduler", metavar="ADDRESS",
                   help="Dask scheduler (tcp://host:8786); default: a local cluster")
    b.add_argument("--timeout", type=float, default=_TIMEOUT, metavar="SECONDS",
                   help="seconds to wait for the scheduler to accept the connection and "
                        f"answer (default {_TIMEOUT:g})")
    b.add_argument("--workers", type=int, metavar="N",
                   help="local worker processes (default: one per core)")
    b.add_argument("--apply", action="store_true",
                   help="also write each calibrated recording, DIR/<name>.calibrated.parquet; "
                        "a refused file is written uncalibrated, its column `uncalibrated` "
                        "true (false in the calibrated files)")
    b.add_argument("--skip-refused", action="store_true",
                   help="with --apply, write nothing of a refused file")
    b.add_argument("--retry-failed", action="store_true",
                   help="compute refused and failed files again")
    b.add_argument("--verify", action="store_true",
                   help="check the SHA-256 of every input before skipping it")
    output_flag(b, "--ggir-coefficients", metavar="FILE.csv",
                help="also write GGIR's coefficient table (for its backup.cal.coef): one "
                     "row per file, by the input's base name: the calibration where it is "
                     "of GGIR's form (--model gain, --ggir), else GGIR's method on GGIR's "
                     "own 10-s windows (one more pass over each file), with the errors "
                     "GGIR means by cal.error.start/end; files GGIR's method refuses (and "
                     "raw counts) get no row, so GGIR calibrates those itself")
    fit_flags(b)
    read_flags(b)
    still_flags(b)
    ggir_flag(b)
    json_flag(b, "the outcome: the counts by verdict and every file's summary row")
    b.set_defaults(func=_cmd_batch)


def _cmd_batch(args: Any) -> int:
    from ..batch import SUMMARY_NAME, Verdict, batch, exit_code

    check_ggir(args)
    reading = read_keywords(args)
    picked = [f"--{k}" for k in ("topic", "instance") if k in reading]
    if picked:
        raise InputError(f"{' and '.join(picked)} select(s) one log's sensor; calibrate the "
                         "logs one by one (accelcal calibrate LOG --topic ...)")
    printer = _ProgressPrinter(sys.stderr)
    try:
        df = batch(args.inputs, args.out, scheduler=args.scheduler, workers=args.workers,
                   apply=args.apply, skip_refused=args.skip_refused,
                   retry_failed=args.retry_failed, verify=args.verify,
                   ggir_coefficients=args.ggir_coefficients, progress=printer,
                   wording=flagged,
                   timeout=args.timeout,
                   **fit_keywords(args), **still_keywords(args),
                   fs=reading["fs"], columns=reading["columns"], raw_units=args.raw_units,
                   timezone=reading.get("timezone"), method=method(args))
    finally:
        printer.close()
    counts = {v.value: 0 for v in Verdict}
    for v in df["verdict"].to_list():
        counts[v] = counts.get(v, 0) + 1
    summary = Path(args.out) / (SUMMARY_NAME + ".csv")
    if args.json:
        print_json({"files": len(df), "verdicts": counts, "exit_code": exit_code(df),
                    "summary": str(summary), "ggir_coefficients": args.ggir_coefficients,
                    **_done_facts(printer.last), "rows": df.to_dicts()})
        return exit_code(df)
    text = ", ".join(f"{n} {v}" for v, n in counts.items() if n)
    done = "" if printer.last is None else f"; {_done_text(printer.last)}"
    print(f"{len(df)} files: {text}{done} -> {summary}")
    if args.ggir_coefficients:
        print(f"GGIR's coefficients -> {args.ggir_coefficients}{_ggir_text(df)}")
    return exit_code(df)


def _ggir_text(df: Any) -> str:
    """How many rows GGIR's table has, and the error its rows and accelcal's calibrations
    leave on GGIR's own windows (medians over the files)."""
    import statistics

    rows = [r for r in df.to_dicts() if r.get("ggir.scale_x") is not None]
    text = f" ({len(rows)} of {len(df)} files have a row"
    both = [(r["ggir.error_end_mg"], r["ggir.full_error_mg"]) for r in rows
            if r.get("ggir.error_end_mg") is not None and r.get("ggir.full_error_mg") is not None]
    if both:
        ggir = statistics.median(g for g, _ in both)
        full = statistics.median(f for _, f in both)
        text += (f"; on GGIR's 10-s still windows its rows leave a median {ggir:.2f} mg mean "
                 f"| |f| - g |, accelcal's calibrations {full:.2f} mg")
    return text + ")"


def _done_facts(p: BatchProgress | None) -> dict[str, int | None]:
    """What this run did (`_done_text`) as JSON fields."""
    if p is None:
        return dict.fromkeys(("computed", "up_to_date", "verified", "rewritten"))
    return {"computed": p.calibrated + p.refused + p.failed,
            "up_to_date": p.skipped + p.verified, "verified": p.verified,
            "rewritten": p.rewritten}


def _done_text(p: BatchProgress) -> str:
    """What this run did: computed, up to date (verified by hash), outputs replaced."""
    up_to_date = f"{p.skipped + p.verified} up to date"
    if p.verified:
        up_to_date += f" ({p.verified} verified by SHA-256)"
    return (f"{p.calibrated + p.refused + p.failed} computed, {up_to_date}, "
            f"{p.rewritten} rewritten")


class _ProgressPrinter:
    """One line rewritten in place on a terminal; a line every `every` s in pipes."""

    def __init__(self, stream: Any, every: float = 10.0) -> None:
        self._stream = stream
        self._tty = bool(getattr(stream, "isatty", lambda: False)())
        self._every = every
        self._last = 0.0
        self._width = 0
        self.last: BatchProgress | None = None  # the latest state

    def __call__(self, p: BatchProgress) -> None:
        from .._batch_folder import CALIBRATED as _CALIBRATED

        # a file found unchanged keeps its earlier verdict: nothing new to announce
        verified = self.last is not None and p.verified > self.last.verified
        self.last = p
        if p.verdict is not None and p.verdict not in _CALIBRATED and not verified:
            msg = str(p.message).removeprefix(f"{p.file}: ")  # reader errors name the file
            self._line(f"accelcal: {p.file}: {p.verdict}: {msg}", final=True)
        now = time.monotonic()
        if self._tty:
            if now - self._last >= 0.2 or not p.remaining:
                self._line(_progress_text(p), final=False)
                self._last = now
        elif now - self._last >= self._every or not p.remaining:
            self._line(_progress_text(p), final=True)
            self._last = now

    def _line(self, text: str, *, final: bool) -> None:
        if self._tty:
            pad = " " * max(self._width - len(text), 0)
            self._stream.write("\r" + text + pad + ("\n" if final else ""))
            self._width = 0 if final else len(text)
        else:
            self._stream.write(text + "\n")
        self._stream.flush()

    def close(self) -> None:
        if self._tty and self._width:
            self._stream.write("\n")
            self._stream.flush()
            self._width = 0


def _progress_text(p: BatchProgress) -> str:
    done = p.calibrated + p.refused + p.failed + p.verified
    parts = [f"{done + p.skipped}/{p.total} files", f"{p.calibrated} calibrated"]
    if p.refused:
        parts.append(f"{p.refused} refused")
    parts.append(f"{p.failed} failed")
    if p.skipped or p.verified:
        parts.append(f"{p.skipped + p.verified} up to date")
    parts.append(f"{p.remaining} remaining")
    if p.remaining and p.eta is not None:
        parts.append(f"ETA {_duration(p.eta)}")
    return ", ".join(parts)


def _duration(s: float) -> str:
    s = round(s)
    if s < 60:
        return f"{s}s"
    if s < 3600:
        return f"{s // 60}m{s % 60:02d}s"
    return f"{s // 3600}h{s % 3600 // 60:02d}m"
