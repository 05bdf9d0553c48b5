"""Helpers shared by the robot-log readers (`accelcal.io.rosbag`, `accelcal.io.ulog`).

The optional libraries they need (``rosbags``, ``pyulog``), the sample rate from time stamps,
and the cutting of whole arrays into the chunks of a `RecordingStream`.
"""

from __future__ import annotations

import importlib
from collections.abc import Iterator, Mapping
from typing import Any

import numpy as np

from .._errors import InputError
from ..recording import Recording
from . import _readers

#: The number of samples per chunk when the caller gives none (as `accelcal.io.scan`).
DEFAULT_CHUNK = 250_000


def need(module: str, what: str) -> Any:
    """Import `module` (an optional dependency) or say how to install it."""
    top = module.split(".")[0]
    try:
        return importlib.import_module(module)
    except ImportError:
        raise InputError(f"{what} needs {top}: pip install 'accelcal[robotics]'") from None


def library_version(name: str) -> str:
    """``"name x.y.z"`` for metadata (just the name when the version is unknown)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return f"{name} {version(name)}"
    except PackageNotFoundError:  # pragma: no cover
        return name


def check_chunk_size(chunk_size: int | None) -> int:
    """`chunk_size` checked as every reader checks it, `DEFAULT_CHUNK` for None."""
    return DEFAULT_CHUNK if chunk_size is None else _readers.check_chunk_size(chunk_size)


def rate_of(time: np.ndarray) -> float | None:
    """Sample rate (Hz) from sample times (s): one over the median positive spacing.

    None with fewer than two samples or no positive spacing.

    >>> rate_of(np.array([0.0, 0.5, 1.0, 2.0])), rate_of(np.array([3.0]))
    (2.0, None)
    """
    if time.size < 2:
        return None
    dt = np.diff(time)
    dt = dt[dt > 0]
    if dt.size == 0:
        return None
    return float(1.0 / np.median(dt))


def required_rate(time: np.ndarray, where: str) -> float:
    """`rate_of`, or an `InputError` naming `where` when the times cannot give one."""
    fs = rate_of(time)
    if fs is None:
        raise InputError(
            f"{where}: cannot tell the sample rate: fewer than two samples with distinct times"
        )
    return fs


def align(t_from: np.ndarray, values: np.ndarray, t_to: np.ndarray) -> np.ndarray:
    """Interpolate (m, k) `values` sampled at `t_from` onto the times `t_to` (n,).

    Linear between samples; NaN outside ``[t_from[0], t_from[-1]]`` (no extrapolation).
    `t_from` must be increasing.
    """
    out = np.full((t_to.size, values.shape[1]), np.nan)
    if t_from.size == 0:
        return out
    inside = (t_to >= t_from[0]) & (t_to <= t_from[-1])
    for k in range(values.shape[1]):
        out[inside, k] = np.interp(t_to[inside], t_from, values[:, k])
    return out


def array_chunks(
    arrays: Mapping[str, np.ndarray | None],
    size: int,
    fs: float,
    meta: Mapping[str, Any],
) -> Iterator[Recording]:
    """Cut whole arrays (``acc``, ``time``, ``temperature``, ``gyro``) into `Recording` chunks
    of `size` samples (views, no copies); ``metadata["chunk_start"]`` gives each chunk's first
    index."""
    acc = arrays["acc"]
    assert acc is not None
    for start in range(0, acc.shape[0], size):
        stop = start + size

        def cut(name: str, start: int = start, stop: int = stop) -> np.ndarray | None:
            a = arrays.get(name)
            return None if a is None else a[start:stop]

        yield Recording(
            acc=acc[start:stop],
            fs=fs,
            units="m/s^2",
            time=cut("time"),
            temperature=cut("temperature"),
            metadata={**meta, "chunk_start": start},
            gyro=cut("gyro"),
        )


def choices(names: list[str]) -> str:
    """``'/a', '/b'`` for a message (at most 12 names)."""
    shown = ", ".join(repr(n) for n in names[:12])
    return shown + (f" (and {len(names) - 12} more)" if len(names) > 12 else "")
