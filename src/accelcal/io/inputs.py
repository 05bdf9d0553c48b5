"""What the readers know about their inputs, for the rest of the package.

The public face of the readers' own rules: which role a column's name gives it (``x``,
``ax``, ``acc_x``, ``gx``, ``time``, ``temperature`` ...), the units its name or header
states, the divisor a time column's name implies (``time_ms``: 1000) and the columns of a
table found by those rules (`accelcal.io._columns`); whether a header field is a number;
what a file is from its first bytes (`sniff`: a recording, a calibration, a GGIR table,
JSON), for the errors that say a file is in the wrong place; and the check of a reader's
chunk size. The command line, the pipeline and `accelcal.model` use them, so that a data
frame's columns are found as a file's are and a misplaced file is named the same way
everywhere.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from ._columns import (
    Columns,
    check_units,
    column_role,
    gyro_units,
    resolve_columns,
    time_hint,
)
from ._readers import check_chunk_size

if TYPE_CHECKING:
    from ._sniff import Sniffed, sniff
    from ._source import is_number

# `sniff` and `is_number` load the formats' table and pyarrow: on first use, not for a
# chunk size's check
_LAZY = {"Sniffed": "_sniff", "sniff": "_sniff", "is_number": "_source"}


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        value = getattr(importlib.import_module(f".{_LAZY[name]}", __package__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted({*globals(), *_LAZY})


__all__ = ["Columns", "Sniffed", "check_chunk_size", "check_units", "column_role",
           "gyro_units", "is_number", "resolve_columns", "sniff", "time_hint"]
