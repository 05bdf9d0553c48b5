"""`StillPeriods`, the sufficient statistic of a recording for calibration: one row per
still period (its sample range, times, count, per-axis mean and standard deviation, mean
temperature, pose label). The detector (`accelcal.still`) finds them in a recording; a table
of averaged readings is one of them too (`still_from_points`)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ._errors import InputError
from ._units import POSE_NAMES

__all__ = ["StillPeriods", "still_from_points"]


@dataclass(frozen=True, eq=False)
class StillPeriods:
    """A columnar table of still periods (one row each).

    Attributes
    ----------
    start, stop : (k,) int arrays
        Sample index range ``[start, stop)`` of each period.
    t_start, t_stop : (k,) float arrays, s
        Times of the first and one-past-last sample.
    n : (k,) int array
        Samples in the period.
    mean : (k, 3) float array, raw units
        Per-axis mean.
    std : (k, 3) float array, raw units
        Per-axis standard deviation (NaN for points given without one).
    temperature : (k,) float array, degC
        Mean temperature (NaN when the recording has none).
    pose : (k,) int8 array
        Reference label (0..5 for +x..-z up, see `POSE_NAMES`; -1 unknown).
    units : str
        Raw units of `mean` and `std`.
    threshold : float
        The standard-deviation threshold used, raw units (NaN for points).
    info : dict
        Detector facts: windows seen, flat and saturated blocks, noise floor.
    """

    start: np.ndarray
    stop: np.ndarray
    t_start: np.ndarray
    t_stop: np.ndarray
    n: np.ndarray
    mean: np.ndarray
    std: np.ndarray
    temperature: np.ndarray
    pose: np.ndarray
    units: str = "unknown"
    threshold: float = float("nan")
    info: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.n.shape[0])

    @property
    def duration(self) -> np.ndarray:
        """Length of each period, s."""
        return self.t_stop - self.t_start

    def select(self, mask: np.ndarray) -> StillPeriods:
        """The rows where `mask` (boolean or index array) selects."""
        pick = {k: getattr(self, k)[mask] for k in _COLUMNS}
        return StillPeriods(**pick, units=self.units, threshold=self.threshold, info=self.info)

    def to_columns(self) -> dict[str, np.ndarray]:
        """Flat columns for a table writer (``mean_x``, ``std_x``, ...)."""
        out: dict[str, np.ndarray] = {
            "start": self.start, "stop": self.stop, "t_start": self.t_start,
            "t_stop": self.t_stop, "n": self.n,
        }
        for j, ax in enumerate("xyz"):
            out[f"mean_{ax}"] = self.mean[:, j]
        for j, ax in enumerate("xyz"):
            out[f"std_{ax}"] = self.std[:, j]
        out["temperature"] = self.temperature
        out["pose"] = np.array([POSE_NAMES[p] if p >= 0 else "" for p in self.pose])
        return out


_COLUMNS = ("start", "stop", "t_start", "t_stop", "n", "mean", "std", "temperature", "pose")


def still_from_points(
    points: np.ndarray,
    *,
    units: str = "unknown",
    n: np.ndarray | None = None,
    std: np.ndarray | None = None,
    temperature: np.ndarray | None = None,
    pose: np.ndarray | None = None,
) -> StillPeriods:
    """Treat each row of a table of static observations as one still period.

    Parameters
    ----------
    points : (k, 3) array, raw units
        One averaged reading per pose (a firmware log, Magneto-style point sets).
    n, std : optional
        Samples per row and per-axis standard deviation, when known (they set the weights).
    """
    pts = np.asarray(points, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise InputError(f"`points` must be an (k, 3) array, got shape {pts.shape}")
    if not np.all(np.isfinite(pts)):
        raise InputError("`points` holds NaN or infinite values; remove those rows")
    k = pts.shape[0]
    for name, arr, shape in (("n", n, (k,)), ("std", std, (k, 3)),
                             ("temperature", temperature, (k,)), ("pose", pose, (k,))):
        if arr is not None and np.shape(arr) != shape:
            raise InputError(f"`{name}` must have shape {shape} (one per point), "
                             f"got {np.shape(arr)}")
    if pose is not None and not np.all((np.asarray(pose) >= -1) & (np.asarray(pose) <= 5)):
        raise InputError("`pose` codes must be -1 (unknown) or 0..5 (+x, -x, +y, -y, +z, -z)")
    idx = np.arange(k)
    return StillPeriods(
        start=idx, stop=idx + 1, t_start=idx.astype(float), t_stop=idx + 1.0,
        n=np.ones(k, dtype=np.int64) if n is None else np.asarray(n, dtype=np.int64),
        mean=pts,
        std=np.full((k, 3), np.nan) if std is None else np.asarray(std, dtype=float),
        temperature=np.full(k, np.nan) if temperature is None else np.asarray(temperature, float),
        pose=np.full(k, -1, np.int8) if pose is None else np.asarray(pose, dtype=np.int8),
        units=units,
        info={"source": "points"},
    )
