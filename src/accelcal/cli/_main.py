"""The `accelcal` program: the parser, the run loop (exit codes, warnings, signals).

Each command family lives in its own module (`calibrate`, `apply`, `simulate`, `noise`,
`export`, `report`, `batch`) with a `register(sub)` that adds its parser; this module only
assembles them and runs one."""

from __future__ import annotations

import argparse
import contextlib
import math
import signal
import sys
import threading
import warnings
from collections.abc import Iterator, Sequence
from typing import Any

from .._errors import AccelcalError, AccelcalWarning, InputError
from .._hints import message_of
from ._flags import flagged
from ._options import print_refusal

__all__ = ["main", "run"]

_REFUSED = 3  # the exit code of data that cannot support the request


def main(argv: Sequence[str] | None = None) -> None:
    """Console entry point: run and exit with its code (130 for Ctrl-C, also while the
    commands' modules are still being imported)."""
    try:
        code = run(argv)
    except KeyboardInterrupt:
        print("accelcal: interrupted", file=sys.stderr)
        code = 130
    finally:
        _settle()
    sys.exit(code)


def _settle() -> None:
    """The loading threads finished before the interpreter finalizes (`_preload.settle`);
    a second Ctrl-C while waiting exits at once."""
    from .._preload import settle

    with contextlib.suppress(KeyboardInterrupt):
        settle()


def run(argv: Sequence[str] | None = None) -> int:
    """Run the command line; return the exit code (0 ok, 2 bad input, 3 unsupported data)."""
    parser = _parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse's own usage errors
        return int(exc.code or 0)
    if not hasattr(args, "func"):
        parser.print_help(sys.stderr)
        return 2
    with _sigterm_raises(), warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", AccelcalWarning)
        try:
            _check_flags(args)
            code = int(args.func(args) or 0)
        except AccelcalError as exc:
            if exc.exit_code == _REFUSED:  # under --json the refusal is a JSON object too
                print_refusal(args, exc)
            _say_warnings(caught)
            print(f"accelcal: error: {flagged(message_of(exc))}", file=sys.stderr)
            return exc.exit_code
        except KeyboardInterrupt:
            print("accelcal: interrupted", file=sys.stderr)
            return 130
        except _Terminated:  # the with blocks on the way out removed their temporaries
            print("accelcal: terminated", file=sys.stderr)
            return 128 + signal.SIGTERM
        except BrokenPipeError:  # `accelcal still x.csv | head`: the reader left, fine
            _silence_stdout()
            return 0
    _say_warnings(caught)
    return code


class _Terminated(BaseException):
    """SIGTERM, raised where the main thread is, so that cleanups run as for Ctrl-C."""


@contextlib.contextmanager
def _sigterm_raises() -> Iterator[None]:
    """Turn SIGTERM into `_Terminated` while a command runs (main thread only), so that a
    killed run leaves no temporary file; the previous handler comes back afterwards."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, frame: Any) -> None:
        signal.signal(signal.SIGTERM, signal.SIG_IGN)  # a second one must not cut the cleanup
        raise _Terminated

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


# Ranges of the flags the library's front doors do not check themselves (they refuse NaN,
# zero and negative values of --fs, --window, --threshold): dest -> (flag, low, high, unit).
# Beyond these the arrays or the formulas behind the flags break down.
_FLAG_RANGES: dict[str, tuple[str, float, float, str]] = {
    "fs": ("--fs", -math.inf, 1e6, "Hz"),
    "window": ("--window", -math.inf, 3600.0, "s"),
    "threshold": ("--threshold", -math.inf, 1e6, "raw units"),
    "height": ("--height", -1000.0, 20000.0, "m above the ellipsoid"),
}


def _check_flags(args: argparse.Namespace) -> None:
    """Refuse a flag outside its range, naming the flag, before any work starts."""
    if getattr(args, "own_ranges", False):  # simulate: its numbers have ranges of their own
        return
    for dest, (flag, low, high, unit) in _FLAG_RANGES.items():
        value = getattr(args, dest, None)
        if not isinstance(value, float):
            continue
        if low == -math.inf and value > high:  # NaN and <= 0: the library's own message
            raise InputError(f"{flag} must be at most {high:g} {unit}, got {value:g}")
        if low > -math.inf and not low <= value <= high:
            raise InputError(f"{flag} must be within {low:g}..{high:g} {unit}, got {value:g}")


def _silence_stdout() -> None:
    import os

    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, sys.stdout.fileno())


def _say_warnings(caught: list[warnings.WarningMessage]) -> None:
    seen = set()
    for w in caught:
        text = message_of(w.message) if isinstance(w.message, Warning) else str(w.message)
        if issubclass(w.category, AccelcalWarning) and text not in seen:
            seen.add(text)
            print(f"accelcal: warning: {flagged(text)}", file=sys.stderr)


# ---------------------------------------------------------------------------------------
_COMMANDS = ("calibrate", "apply", "still", "info", "plan", "live", "simulate", "noise", "export",
             "report", "batch")


class _CommandParser(argparse.ArgumentParser):
    """A command's parser: options may stand between its positional arguments
    (``apply cal.json -o out.csv in.csv``), as `argparse`'s intermixed parsing allows; a
    parser with sub-commands of its own parses as usual. A flag is taken only as spelled
    out: an abbreviation would stand for whichever flag it begins (``--ggir`` for
    ``--ggir-coefficients``), and a flag added later would change its meaning."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("allow_abbrev", False)
        super().__init__(*args, **kwargs)

    def parse_known_args(self, args: Any = None, namespace: Any = None) -> Any:
        nested = any(a.nargs in (argparse.PARSER, argparse.REMAINDER)
                     for a in self._get_positional_actions())
        if nested or getattr(self, "_intermixing", False):
            return super().parse_known_args(args, namespace)
        self._intermixing = True
        try:
            return self.parse_known_intermixed_args(args, namespace)
        finally:
            self._intermixing = False


class _Version(argparse.Action):
    """``--version``: the version and which kernels the still detector runs (compiled C or
    numpy), found only when asked."""

    def __init__(self, option_strings: Sequence[str], version: str, dest: str = argparse.SUPPRESS,
                 default: Any = argparse.SUPPRESS, help: str | None = None) -> None:
        super().__init__(option_strings, dest, nargs=0, default=default,
                         help=help or "show the version and the kernels in use, then exit")
        self.version = version

    def __call__(self, parser: argparse.ArgumentParser, namespace: Any, values: Any,
                 option_string: str | None = None) -> None:
        from .._kernel_path import describe

        try:
            kernels = describe()
        except InputError as exc:
            parser.exit(2, f"accelcal: error: {exc}\n")
        print(f"{self.version} (kernels: {kernels})")
        parser.exit()


def _parser() -> argparse.ArgumentParser:
    import importlib

    from .._version import __version__

    p = argparse.ArgumentParser(
        prog="accelcal",
        description="Calibrate MEMS accelerometers from still periods.",
        allow_abbrev=False,
    )
    p.add_argument("--version", action=_Version, version=f"accelcal {__version__}")
    sub = p.add_subparsers(title="commands", metavar="COMMAND", dest="command",
                           parser_class=_CommandParser)
    for name in _COMMANDS:  # in the order `accelcal --help` lists them
        importlib.import_module(f"{__package__}.{name}").register(sub)
    return p
