"""Small file helpers shared by every writer: atomic writes and friendly read errors."""

from __future__ import annotations

import contextlib
import errno
import glob
import hashlib
import os
import re
import socket
import stat
import tempfile
from collections.abc import Callable, Iterable, Iterator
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
    "remove_stale_temporaries",
    "same_file",
    "write_error",
]


def check_input_file(path: Any) -> Path:
    """Return `path` as a Path after checking that it names a readable file (or a ROS 2
    bag, a folder with its ``metadata.yaml``).

    Every way an input can fail to open is one `InputError` naming the path: missing, a
    broken symbolic link or a loop of them, a name too long, a name that is not UTF-8 (the
    table libraries take UTF-8 names only), a folder, a pipe or device, no permission.
    """
    p = Path(path)
    _check_name(p)
    mode = _mode(p)
    if stat.S_ISDIR(mode):
        if (p / "metadata.yaml").is_file() and os.access(p, os.R_OK):
            return p
        raise InputError(f"{p}: is a directory, expected a file")
    kind = _kind_of_mode(mode)
    if kind:
        raise InputError(f"{p}: is {kind}, not a regular file; give a file (reading from "
                         "pipes and devices is not supported)")
    if not os.access(p, os.R_OK):
        raise InputError(f"{p}: permission denied")
    try:  # os.access answers for the real user; root on a network share can still fail
        with p.open("rb"):
            pass
    except OSError as exc:
        raise InputError(f"{p}: cannot read: {_reason(exc)}") from None
    return p


_NAME_MAX = 255  # bytes in one file name (Linux, macOS and Windows file systems)


def _check_name(p: Path) -> None:
    """Refuse a name that no reader can open: one that is not UTF-8 (bytes of another
    encoding, such as Latin-1, that Python keeps as surrogates) or longer than a file
    system allows."""
    raw = os.fsencode(p)
    try:
        raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        shown = raw.decode("utf-8", "backslashreplace")
        raise InputError(f"{shown}: the file name is not UTF-8 text (byte "
                         f"0x{raw[exc.start]:02x} at {exc.start}): rename the file with a "
                         "UTF-8 name (e.g. convmv -f latin1 -t utf8 FILE)") from None
    longest = max((len(part) for part in raw.split(b"/")), default=0)
    if longest > _NAME_MAX:
        raise InputError(f"{str(p)[:60]}...: the file name is {longest} bytes long, more "
                         f"than a file system allows ({_NAME_MAX}); give the file a shorter "
                         "name")


def _mode(p: Path) -> int:
    """The file's mode, or a one-line `InputError` saying why it cannot be had."""
    try:
        return p.stat().st_mode
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            raise InputError(f"{p}: is a loop of symbolic links; point the link at the "
                             "file itself") from None
        if exc.errno == errno.ENOENT and p.is_symlink():
            raise InputError(f"{p}: is a symbolic link to {p.readlink()}, which does not "
                             "exist; give the file itself") from None
        if exc.errno in (errno.ENOENT, errno.ENOTDIR):
            raise InputError(f"{p}: no such file") from None
        raise InputError(f"{p}: cannot read: {_reason(exc)}") from None
    except RuntimeError:  # a symbolic link loop, as some Python versions report it
        raise InputError(f"{p}: is a loop of symbolic links; point the link at the file "
                         "itself") from None


def _reason(exc: OSError) -> str:
    """The system's words for an `OSError` ("Permission denied")."""
    return os.strerror(exc.errno) if exc.errno else (exc.strerror or str(exc))


_SPECIAL = ((stat.S_ISFIFO, "a named pipe (FIFO)"), (stat.S_ISCHR, "a character device"),
            (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket"))


def _not_regular(p: Path) -> str | None:
    """What `p` is when it is not a regular file (None for a regular file); opening a FIFO
    without a writer would block forever, so this looks at the file's mode only."""
    try:
        mode = p.stat().st_mode
    except OSError as exc:
        raise InputError(f"{p}: cannot read: {exc.strerror}") from None
    return _kind_of_mode(mode)


def _kind_of_mode(mode: int) -> str | None:
    """What a file of `mode` is when it is not a regular file (None for a regular file)."""
    if stat.S_ISREG(mode):
        return None
    return next((name for test, name in _SPECIAL if test(mode)), "a special file")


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
    try:
        is_dir = target.is_dir()
    except OSError as exc:  # a name too long, say
        raise InputError(f"{target}: cannot write here: {exc.strerror}") from None
    if is_dir:
        raise InputError(f"{target}: is a directory; give a file name for the output")
    kind = _not_regular(target) if target.exists() else None
    if kind:  # renaming onto it would replace the device or pipe itself
        raise InputError(f"{target}: is {kind}; give a regular file name for the output")
    if not parent.is_dir():
        raise InputError(f"{target}: folder {parent} does not exist")
    if not os.access(parent, os.W_OK):
        raise InputError(f"{target}: folder {parent} is not writable")
    return target


def same_file(a: Path, b: Path) -> bool:
    """True when `a` and `b` name one file: the same resolved path, or the same inode
    (symbolic and hard links)."""
    try:
        if a.resolve() == b.resolve():
            return True
        return a.exists() and b.exists() and a.samefile(b)
    except (OSError, RuntimeError):  # RuntimeError: a symbolic link loop (Python < 3.13)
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
            if same_file(path, ipath):
                raise InputError(f"{path}: {name} would overwrite {iname}; choose another name")
        for oname, opath in outs.items():
            if same_file(path, opath):
                raise InputError(f"{path}: {name} and {oname} name the same file; give each "
                                 "its own name")
        outs[name] = path
    for path in outs.values():
        check_output_path(path)


_NAME_KEEP = 120  # characters of the target's name kept in its temporary file's name


def _temp_prefix(target: Path, pid: int | str) -> str:
    """``.NAME.PID-HOST.``: the writer's pid and host in the name tell a stale temporary (its
    writer is gone) from a live one, and keep this machine's hands off another machine's
    temporaries in a shared folder; long names are cut so that the temporary's stays legal."""
    return f".{target.name[:_NAME_KEEP]}.{pid}-{_host()}."


def _host() -> str:
    """This machine in a file name: the start of its hostname and a hash of all of it, so that
    two hosts whose names share a long start (pods of one deployment) stay apart."""
    name = socket.gethostname()
    digest = hashlib.sha1(name.encode("utf-8", "surrogatepass")).hexdigest()[:10]
    return f"{re.sub(r'[^A-Za-z0-9]', '', name)[:20]}{digest}"


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # another user's process (EPERM): alive
        return True
    return True


def remove_stale_temporaries(path: Any) -> list[Path]:
    """Remove the temporary files that writers of `path` left when they were killed
    (SIGKILL, a power cut); those of live processes are kept. Returns what was removed."""
    target = Path(path)
    parent = target.parent if str(target.parent) else Path()
    head = f".{target.name[:_NAME_KEEP]}."
    return _remove_stale(parent.glob(glob.escape(head) + "*.tmp"), re.escape(head))


def remove_stale_temporaries_in(folder: Any) -> list[Path]:
    """`remove_stale_temporaries` for every output in `folder` (a batch's output folder)."""
    return _remove_stale(Path(folder).glob(".*.tmp"), r"\..+\.")


def _remove_stale(entries: Iterable[Path], head: str) -> list[Path]:
    """Of `entries`, remove the temporaries (``HEAD PID-HOST.XXXXXXXX.tmp``) that a writer on
    this host left and that is no longer alive."""
    pattern = re.compile(head + r"(\d+)-" + re.escape(_host()) + r"\.[a-z0-9_]{8}\.tmp")
    removed = []
    with contextlib.suppress(OSError):
        for entry in entries:
            m = pattern.fullmatch(entry.name)
            if m and not _alive(int(m.group(1))):
                with contextlib.suppress(OSError):
                    entry.unlink()
                    removed.append(entry)
    return removed


def write_error(target: Path, tmp: Path, exc: OSError) -> InputError:
    """The one-line error for an `OSError` while writing `target` through `tmp` (a full disk,
    a file size limit): the file it concerns and the system's reason."""
    name = exc.filename if exc.filename and Path(exc.filename) != tmp else target
    # the system's words for the errno (pyarrow's strerror wraps them in its own text)
    reason = os.strerror(exc.errno) if exc.errno else (exc.strerror or str(exc))
    return InputError(f"{name}: cannot write: {reason}")


@contextlib.contextmanager
def atomic_path(path: Any) -> Iterator[Path]:
    """Yield a temporary path beside `path`; rename it onto `path` only on success.

    Nothing is left behind when the body raises (or is interrupted, SIGTERM included when
    `accelcal.cli.run` runs it); temporaries of this target left by killed writers are
    removed first. An `OSError` while writing (a full disk, a name too long) becomes an
    `InputError` naming the path and the reason.
    """
    target = check_output_path(path)
    parent = target.parent if str(target.parent) else Path()
    remove_stale_temporaries(target)
    try:
        fd, tmp = tempfile.mkstemp(prefix=_temp_prefix(target, os.getpid()), suffix=".tmp",
                                   dir=parent)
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
    except OSError as exc:
        tmp_path.unlink(missing_ok=True)
        if isinstance(exc, BrokenPipeError):  # stdout closed, not this file
            raise
        raise write_error(target, tmp_path, exc) from None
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
