"""`Recording`: what the readers produce and the detector consumes.

A recording is a block of samples: acceleration (n, 3) in the sensor's raw units, optional
time (s), temperature (degC), angular rate (a gyroscope's (n, 3), in its own raw units) and
magnetic field (a magnetometer's (n, 3), in its own raw units),
the sample rate and a free metadata mapping (device serial, range, ...). Readers yield
recordings in chunks; `concat` joins chunks back into one.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

__all__ = ["RAW_UNITS", "Recording", "RecordingStream", "concat"]

RawUnits = Literal["g", "m/s^2", "counts", "unknown"]
RAW_UNITS: tuple[str, ...] = ("g", "m/s^2", "counts", "unknown")


@dataclass(frozen=True, eq=False)
class Recording:
    """Samples of a three-axis accelerometer.

    Parameters
    ----------
    acc : (n, 3) array of float64, float32, int16 or int32, raw units
        The samples as the sensor reports them; the still detector reads these four types in
        place (any memory layout), other types are converted to float64 as they are read.
    fs : float
        Sample rate in Hz.
    units : {"g", "m/s^2", "counts", "unknown"}
        Units of `acc`.
    time : (n,) float64 array, s, optional
        Sample times in seconds (since the epoch for device files, else since the start).
    temperature : (n,) float64 array, degC, optional
        Sensor temperature per sample.
    pose : (n,) int8 array, optional
        Reference direction label per sample for tumble tests: 0..5 for +x, -x, +y, -y, +z,
        -z pointing up; -1 where unknown. See `accelcal._units.POSE_NAMES`.
    metadata : mapping
        Anything the reader knows: ``path``, ``device``, ``serial``, ``range_g``,
        ``gyro_units`` (the units of `gyro`: "rad/s", "deg/s", "counts" or "unknown"), ...
    gyro : (n, 3) array, gyroscope raw units, optional
        The angular rate of the same IMU at the same sample times (device files with a
        gyroscope, tables with gyro columns, robot logs).
    mag : (n, 3) array, magnetometer raw units, optional
        The magnetic field of the same IMU at the same sample times (tables with mx, my,
        mz columns); ``metadata["mag_units"]`` says its units. A file of the magnetometer
        alone is read with the field in `acc` and ``metadata["sensor"] ==
        "magnetometer"``.
    """

    acc: np.ndarray
    fs: float
    units: str = "unknown"
    time: np.ndarray | None = None
    temperature: np.ndarray | None = None
    pose: np.ndarray | None = None
    metadata: Mapping[str, Any] = field(default_factory=dict)
    gyro: np.ndarray | None = None
    mag: np.ndarray | None = None

    def __len__(self) -> int:
        return int(self.acc.shape[0])

    @property
    def duration(self) -> float:
        """Length of the recording in seconds (n / fs)."""
        return len(self) / self.fs

    def slice(self, start: int, stop: int) -> Recording:
        """Return samples ``start:stop`` as a new recording sharing the metadata."""

        def cut(a: np.ndarray | None) -> np.ndarray | None:
            return None if a is None else a[start:stop]

        return Recording(
            acc=self.acc[start:stop],
            fs=self.fs,
            units=self.units,
            time=cut(self.time),
            temperature=cut(self.temperature),
            pose=cut(self.pose),
            metadata=self.metadata,
            gyro=cut(self.gyro),
            mag=cut(self.mag),
        )

    def chunks(self, size: int) -> Iterator[Recording]:
        """Yield consecutive pieces of at most `size` samples."""
        for start in range(0, len(self), size):
            yield self.slice(start, start + size)


@dataclass(frozen=True, eq=False)
class RecordingStream:
    """A recording read piece by piece: the header now, the samples on iteration.

    Parameters
    ----------
    open_chunks : callable returning an iterator of Recording
        Called once per pass; each call starts at the beginning of the data.
    fs, units, metadata
        As in `Recording`.
    n_samples : int, optional
        Total number of samples when the reader knows it (for progress bars).
    n_estimate : int, optional
        An estimate of the number of samples where it is not known exactly (a text file's
        size over its first lines' length): for progress bars only.
    """

    open_chunks: Any
    fs: float
    units: str = "unknown"
    metadata: Mapping[str, Any] = field(default_factory=dict)
    n_samples: int | None = None
    n_estimate: int | None = None

    def __iter__(self) -> Iterator[Recording]:
        return iter(self.open_chunks())


def concat(chunks: Iterable[Recording]) -> Recording:
    """Join chunks of one recording into a single `Recording`."""
    parts = list(chunks)
    if not parts:
        raise ValueError("`chunks` is empty")
    first = parts[0]

    def join(name: str) -> np.ndarray | None:
        arrays = [getattr(p, name) for p in parts]
        if any(a is None for a in arrays):
            return None
        return np.concatenate(arrays)

    return Recording(
        acc=np.ascontiguousarray(np.concatenate([p.acc for p in parts])),  # C order
        fs=first.fs,
        units=first.units,
        time=join("time"),
        temperature=join("temperature"),
        pose=join("pose"),
        metadata=first.metadata,
        gyro=join("gyro"),
        mag=join("mag"),
    )
