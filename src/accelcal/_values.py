"""Checks of the values users give, shared by the calibration file, its exports and their
options: one number, or an array of a shape, each refused in one line that names it.

>>> as_float(2, "gravity")
2.0
>>> as_array([[1, 0, 0]], "points", (None, 3)).shape
(1, 3)
>>> as_float(True, "gravity")
Traceback (most recent call last):
...
accelcal._errors.InputError: `gravity` must be a finite number, got True
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ._errors import InputError
from ._hints import message_of

__all__ = ["as_array", "as_float", "is_number", "numbers", "one_of"]


def is_number(x: Any) -> bool:
    """A real number that is not a bool (JSON's true/false and numpy's bool_ are refused)."""
    return isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, bool)


def as_float(value: Any, name: str, rule: str = "a finite number") -> float:
    """One number: refuses strings, booleans, NaN, infinity and ints too large for a float."""
    if not is_number(value):
        raise InputError(f"`{name}` must be {rule}, got {value!r}")
    try:
        x = float(value)
    except OverflowError:
        raise InputError(f"`{name}` is too large for a float: must be {rule}") from None
    if not np.isfinite(x):
        raise InputError(f"`{name}` must be {rule}, got {x}")
    return x


def as_array(value: Any, name: str, shape: tuple[int | None, ...]) -> np.ndarray:
    """A finite float64 array of `shape` (None: any length >= 1) holding numbers only."""
    what = {(3, 3): "a 3x3 array of numbers (three rows of three)", (3,): "three numbers"}.get(
        shape, "a (k, 3) array of numbers")
    try:
        a = value if isinstance(value, np.ndarray) else np.array(value, dtype=object)
    except (TypeError, ValueError) as exc:
        raise InputError(f"`{name}` must be {what}: " + message_of(exc)) from None
    if a.ndim != len(shape) or 0 in a.shape or any(
            w not in (None, n) for w, n in zip(shape, a.shape, strict=False)):
        got = (repr(value)[:40] if not isinstance(value, (list, tuple, np.ndarray))
               else "arrays nested too deep" if a.ndim > len(shape) + 1
               else "rows of unequal lengths" if any(isinstance(x, (list, tuple)) for x in a.flat)
               else f"shape {a.shape}")
        raise InputError(f"`{name}` must be {what}, got {got}")
    if a.dtype == object:
        bad = [x for x in a.flat if not is_number(x)]
        if bad:
            raise InputError(f"`{name}` must hold numbers only, got {bad[0]!r:.40}")
    elif a.dtype.kind not in "iuf":
        raise InputError(f"`{name}` must hold numbers only, got an array of {a.dtype}")
    try:
        a = a.astype(np.float64)
    except OverflowError:
        raise InputError(f"`{name}` holds a number too large for a float") from None
    if not np.all(np.isfinite(a)):
        raise InputError(f"`{name}` holds a NaN or infinite value")
    return a


def numbers(value: Any, name: str, shape: tuple[int, ...]) -> np.ndarray:
    """A finite float64 array of exactly `shape` from numbers or nested lists of them
    (booleans, text and ragged rows refused), for the sensors' calibration files."""
    wrong = InputError(f"`{name}` must be {' x '.join(map(str, shape))} numbers, "
                       f"got {str(value)[:60]}")
    try:  # ragged lists (rows of different lengths) have no shape
        arr = value if isinstance(value, np.ndarray) else np.asarray(value, dtype=object)
    except ValueError:
        raise wrong from None
    if arr.shape != shape or any(
            isinstance(x, (bool, np.bool_)) or not isinstance(x, (int, float, np.number))
            for x in arr.ravel()):
        raise wrong
    out = np.asarray(value, dtype=np.float64)
    if not np.all(np.isfinite(out)):
        raise InputError(f"`{name}` holds a NaN or infinite value")
    return out


def one_of(value: Any, name: str, allowed: tuple[str, ...]) -> str:
    """`value` when it is one of the strings `allowed`, else a one-line refusal naming them."""
    if not isinstance(value, str) or value not in allowed:
        raise InputError(f"`{name}` must be one of {', '.join(map(repr, allowed))}, "
                         f"got {value!r}")
    return value
