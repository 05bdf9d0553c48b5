"""Where a result came from: the input's SHA-256 (read beside the detector's pass), the
version, the date, the recording's plain metadata. The front doors stamp their results
with it; `pipeline` orchestrates and `batch` records, neither hashes or dates itself."""

from __future__ import annotations

import datetime as _dt
import hashlib
import threading
from dataclasses import replace
from pathlib import Path
from typing import Any

__all__ = ["jsonable", "sha256_of", "sha256_soon", "stamp", "stamped"]


class _Digest:
    """A file's SHA-256 computed on a daemon thread; `result()` waits for it, `cancel()`
    stops the reading (a failed run does not wait for, or keep the disk busy with, it)."""

    def __init__(self, path: Path):
        self._stop = threading.Event()
        self._out: dict[str, Any] = {}
        self._thread = threading.Thread(target=self._run, args=(path,), daemon=True,
                                        name="accelcal-sha256")
        self._thread.start()

    def _run(self, path: Path) -> None:
        try:
            self._out["digest"] = sha256_of(path, stop=self._stop)
        except BaseException as exc:  # handed to the caller by result()
            self._out["error"] = exc

    def result(self) -> str:
        self._thread.join()
        if "error" in self._out:
            raise self._out["error"]
        return self._out["digest"]

    def cancel(self) -> None:
        self._stop.set()


def sha256_soon(path: str | Path) -> _Digest:
    """Start hashing `path` beside the detector's pass (hashlib releases the GIL)."""
    return _Digest(Path(path))


def sha256_of(path: Path, block: int = 1 << 22, stop: threading.Event | None = None) -> str:
    """Hex SHA-256 of a file, read in blocks (`stop` set: give up, raising InterruptedError).

    A folder (a ROS 2 bag) hashes its files in name order, each as its relative path and
    then its bytes, so the same bag gives the same digest wherever it lies."""
    h = hashlib.sha256()
    p = Path(path)
    files = sorted(f for f in p.rglob("*") if f.is_file()) if p.is_dir() else [p]
    for f in files:
        if p.is_dir():
            h.update(str(f.relative_to(p)).encode() + b"\0")
        with f.open("rb") as fh:
            while chunk := fh.read(block):
                if stop is not None and stop.is_set():
                    raise InterruptedError(f"hashing {path} was cancelled")
                h.update(chunk)
    return h.hexdigest()


def version() -> str:
    """accelcal's version."""
    from ._version import __version__

    return __version__


def stamp(data: Any, **facts: Any) -> dict[str, Any]:
    """The provenance every result starts with: version and date (then `facts`), and the
    input's path when `data` is one."""
    prov: dict[str, Any] = {
        "accelcal": version(),
        "date": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        **facts,
    }
    if isinstance(data, (str, Path)):
        prov["input"] = str(data)
    return prov


def stamped(res: Any, prov: dict[str, Any]) -> Any:
    """`res` (a frozen result with a `provenance` dict) with `prov` added to it."""
    return replace(res, provenance={**res.provenance, **prov})


def jsonable(meta: Any) -> dict[str, Any]:
    """The entries of `meta` that JSON holds as they are (text, numbers, flags, None)."""
    return {k: v for k, v in dict(meta).items()
            if isinstance(v, (str, int, float, bool)) or v is None}
