"""Small file helpers shared by every writer: atomic writes and friendly read errors."""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from .._errors import InputError

__all__ = [
    "atomic_path",
    "atomic_write_text",
    "check_input_file",
    "check_output_path",
    "check_paths",
    "read_text",
]


def check_input_file(path: Any) -> Path:
    """Return `path` as a Path after checking that it names a readable file."""
    p = Path(path)
    if not p.exists():
        raise InputError(f"{p}: no such file")
    if p.is_dir():
        raise InputError(f"{p}: is a directory, expected a file")
    if not os.access(p, os.R_OK):
        raise InputError(f"{p}: permission denied")
    return p


def read_text(path: Any) -> str:
    """Read a UTF-8 text file with a one-line error for every failure."""
    p = check_input_file(path)
    try:
        return p.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise InputError(f"{p}: not a UTF-8 text file") from None
    except OSError as exc:
        raise InputError(f"{p}: cannot read: {exc.strerror}") from None


def check_output_path(path: Any) -> Path:
    """Fail early (before long work) when `path` cannot be written: a folder, or a missing
    or unwritable parent folder."""
    target = Path(path)
    parent = target.parent if str(target.parent) else Path()
    if target.is_dir():
        raise InputError(f"{target}: is a directory; give a file name for the output")
    if not parent.is_dir():
        raise InputError(f"{target}: folder {parent} does not exist")
    if not os.access(parent, os.W_OK):
        raise InputError(f"{target}: folder {parent} is not writable")
    return target


def _same_file(a: Path, b: Path) -> bool:
    """True when `a` and `b` name one file: the same resolved path, or the same inode
    (symbolic and hard links)."""
    try:
        if a.resolve() == b.resolve():
            return True
        return a.exists() and b.exists() and os.path.samefile(a, b)
    except OSError:
        return False


def check_paths(inputs: dict[str, Any], outputs: dict[str, Any]) -> None:
    """Refuse outputs that would destroy an input or each other, before any work starts.

    `inputs` and `outputs` map a name for the message (an option such as ``"-o"``, or
    ``"the input"``) to a path; None entries are skipped. An output given as an empty string,
    an output that is one of the inputs (the same path after resolving symbolic links, or the
    same file through a hard link), or two outputs on one path raise `InputError`. Each output
    is then checked with `check_output_path`.

    Examples
    --------
    >>> check_paths({"the input": "a.csv"}, {"-o": "a.csv"})
    Traceback (most recent call last):
    ...
    accelcal._errors.InputError: a.csv: -o would overwrite the input; choose another name
    """
    ins = {k: Path(v) for k, v in inputs.items() if v is not None}
    outs: dict[str, Path] = {}
    for name, v in outputs.items():
        if v is None:
            continue
        if str(v) == "":
            raise InputError(f"{name} is empty: give a file name")
        path = Path(v)
        for iname, ipath in ins.items():
            if _same_file(path, ipath):
                raise InputError(f"{path}: {name} would overwrite {iname}; choose another name")
        for oname, opath in outs.items():
            if _same_file(path, opath):
                raise InputError(f"{path}: {name} and {oname} name the same file; give each "
                                 "its own name")
        outs[name] = path
    for path in outs.values():
        check_output_path(path)


@contextlib.contextmanager
def atomic_path(path: Any) -> Iterator[Path]:
    """Yield a temporary path beside `path`; rename it onto `path` only on success.

    Nothing is left behind when the body raises (or is interrupted).
    """
    target = check_output_path(path)
    parent = target.parent if str(target.parent) else Path()
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=parent)
    except OSError as exc:
        raise InputError(f"{target}: cannot write here: {exc.strerror}") from None
    os.close(fd)
    tmp_path = Path(tmp)
    umask = os.umask(0)
    os.umask(umask)
    tmp_path.chmod(0o666 & ~umask)  # mkstemp makes 0600; outputs get the usual mode
    try:
        yield tmp_path
        tmp_path.replace(target)
    except BaseException:
        tmp_path.unlink(missing_ok=True)
        raise


def atomic_write_text(path: Any, text: str) -> None:
    """Write `text` to `path` atomically (temporary file, then rename)."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def atomic_write(path: Any, write: Callable[[Path], None]) -> None:
    """Call ``write(tmp_path)`` and move the result onto `path` atomically."""
    with atomic_path(path) as tmp:
        write(tmp)
