"""HTML reports of a calibration: one self-contained file, figures embedded.

`write_report` renders a `CalibrationResult` (with the recording, a noise analysis and the
gyroscope's `GyroResult` when given), or an `accelcal.imu.ImuResult` whole; where the fit
of a session (up to 2 h) misses the default target of `accelcal.guide.Target`, it marks and
lists the next poses to take. `write_refusal_report` renders a refused fit from the refusal
itself (the exception's message, fix, alternatives and still periods). The figures are pure
functions in `accelcal.report.figures`; matplotlib is an optional extra
(``pip install 'accelcal[plot]'``) imported only when a report is made. Inside
`figure_workers`, the figures are drawn by worker processes started at its beginning (they
load matplotlib beside the caller's calibration), the same figures, byte for byte.
"""

from __future__ import annotations

from ._draw import workers as figure_workers
from .html import (
    render_refusal,
    render_report,
    write_allan_plot,
    write_refusal_report,
    write_report,
)

__all__ = [
    "figure_workers",
    "render_refusal",
    "render_report",
    "write_allan_plot",
    "write_refusal_report",
    "write_report",
]
