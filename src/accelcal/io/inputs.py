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

from ._columns import (
    Columns,
    check_units,
    column_role,
    gyro_units,
    resolve_columns,
    time_hint,
)
from ._readers import check_chunk_size
from ._sniff import Sniffed, sniff
from ._source import is_number

__all__ = ["Columns", "Sniffed", "check_chunk_size", "check_units", "column_role",
           "gyro_units", "is_number", "resolve_columns", "sniff", "time_hint"]
