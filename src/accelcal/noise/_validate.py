"""The checks of the noise layer's front doors: each names the argument and the rule."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .._errors import InputError


def _as_samples(x: Any) -> tuple[np.ndarray, bool]:
    """(n, p) float array of `x` and whether `x` was 1-D."""
    try:
        arr = np.asarray(x, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InputError(f"`x` must be an (n,) or (n, p) array of numbers: {exc}") from None
    one_d = arr.ndim == 1
    if one_d:
        arr = arr[:, None]
    if arr.ndim != 2:
        raise InputError(f"`x` must be an (n,) or (n, p) array, got shape {arr.shape}")
    n, p = arr.shape
    if p == 0:
        raise InputError("`x` must have at least one column, got shape (n, 0)")
    if n < p:
        raise InputError(
            f"`x` must be (n, p) with samples in rows, got shape {arr.shape}: pass x.T"
        )
    if n < 3:
        raise InputError(f"`x` must hold at least 3 samples per axis, got {n}")
    if not np.all(np.isfinite(arr)):
        raise InputError("`x` holds a NaN or infinite value: drop or fill those samples first")
    return arr, one_d


def _as_positive(value: Any, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise InputError(f"`{name}` must be a positive number, got {value!r}")
    v = float(value)
    if not (math.isfinite(v) and v > 0.0):
        raise InputError(f"`{name}` must be positive, got {value!r}")
    return v


def _as_nonnegative(value: Any, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise InputError(f"`{name}` must be a non-negative number, got {value!r}")
    v = float(value)
    if not (math.isfinite(v) and v >= 0.0):
        raise InputError(f"`{name}` must be non-negative and finite, got {value!r}")
    return v


def _as_count(value: Any, name: str, *, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise InputError(f"`{name}` must be an integer, got {value!r}")
    if value < minimum:
        raise InputError(f"`{name}` must be at least {minimum}, got {value}")
    return int(value)


def _as_confidence(value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise InputError(f"`confidence` must be a number in (0, 1), got {value!r}")
    v = float(value)
    if not 0.0 < v < 1.0:
        raise InputError(f"`confidence` must lie in (0, 1), got {value!r}")
    return v


def _as_rng(rng: Any) -> np.random.Generator:
    if isinstance(rng, np.random.Generator):
        return rng
    if rng is None or (isinstance(rng, (int, np.integer)) and not isinstance(rng, bool)):
        if rng is not None and rng < 0:
            raise InputError(f"`rng` must be a non-negative seed, got {rng}")
        return np.random.default_rng(rng)
    raise InputError(f"`rng` must be a numpy Generator, an int seed or None, got {rng!r}")


def _axis_names(axes: Any, p: int) -> list[str]:
    if axes is None:
        return list("xyz"[:p]) if p <= 3 else [f"axis{j}" for j in range(p)]
    if isinstance(axes, str):
        axes = list(axes) if len(axes) == p else [axes]
    names = [str(a) for a in axes]
    if len(names) != p or len(set(names)) != p:
        raise InputError(f"`axes` must give {p} distinct names, got {names!r}")
    return names

