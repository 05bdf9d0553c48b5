"""Which kernels the still detector runs: the compiled extension or its numpy twin.

`kernels` stands for the module in use: the compiled `accelcal._kernels` where it is built
(pip compiles it when the machine has a C compiler; release wheels carry it), else
`accelcal._kernels_py`, which gives the same results to the bit, a few times slower.
``ACCELCAL_KERNELS=numpy`` picks the numpy kernels, ``ACCELCAL_KERNELS=compiled`` insists on
the extension (an error where it is not built); unset (or ``auto``), the extension where
there is one. The choice is made at a kernel's first use, once per setting, so a test or a
user may change the variable at any time.

A kernel that only the extension has (one newer than its numpy twin) is an
`AttributeError` on the numpy path that names it: callers with a numpy fallback of their
own ask ``hasattr(kernels, name)`` first.
"""

from __future__ import annotations

import functools
import importlib
import os
from types import ModuleType

from ._errors import InputError

__all__ = ["KERNELS_ENV", "active", "describe", "kernels"]

KERNELS_ENV = "ACCELCAL_KERNELS"
_SETTINGS = ("", "auto", "compiled", "numpy")


@functools.cache
def _pick(setting: str) -> tuple[ModuleType, str]:
    """The kernels' module for a value of `KERNELS_ENV`, and a phrase saying which."""
    if setting not in _SETTINGS:
        raise InputError(f"{KERNELS_ENV}={setting!r}: give numpy (the pure-numpy kernels), "
                         "compiled (the C extension) or auto, or leave it unset")
    if setting != "numpy":
        try:
            compiled = importlib.import_module(f"{__package__}._kernels")
        except ImportError as exc:
            if setting == "compiled":
                raise InputError(f"{KERNELS_ENV}=compiled, but accelcal's compiled extension "
                                 f"is not built ({exc}): reinstall accelcal where a C "
                                 f"compiler is found, or unset {KERNELS_ENV}") from exc
        else:
            return compiled, "compiled C"
    from . import _kernels_py

    why = f"{KERNELS_ENV}=numpy" if setting == "numpy" else "no compiled extension"
    return _kernels_py, f"numpy; {why}"


def active() -> tuple[ModuleType, str]:
    """The kernels' module in use and a phrase saying which ("compiled C", "numpy; no
    compiled extension", "numpy; ACCELCAL_KERNELS=numpy").

    Raises
    ------
    InputError
        `KERNELS_ENV` holds another value, or asks for the extension where it is not built.
    """
    return _pick(os.environ.get(KERNELS_ENV, "").strip().lower())


def describe() -> str:
    """Which kernels the still detector runs, as ``accelcal --version`` says it."""
    return active()[1]


class _Kernels:
    """The kernels in use, looked up at every call (`active`)."""

    def __getattr__(self, name: str):
        module, which = active()
        try:
            return getattr(module, name)
        except AttributeError:
            if name.startswith("__"):
                raise
            raise AttributeError(f"the {which.split(';')[0]} kernels have no {name!r}: it "
                                 f"needs accelcal's compiled extension (unset {KERNELS_ENV}, "
                                 "or reinstall where a C compiler is found)") from None

    def __dir__(self) -> list[str]:
        return [n for n in dir(active()[0]) if not n.startswith("_")]


kernels = _Kernels()
