r"""Simulated magnetometers with known truth: alone (a hand turning it through a spiral of
orientations, or only a cap of them), or beside an accelerometer and a gyroscope.

The world field is :math:`h = F (\cos I, 0, -\sin I)` (north, east, up; `I` the dip,
positive downward). A body held at orientation `C` (body to world) sees :math:`C^\top h`,
and the magnetometer reports

.. math::

    r = M_m^{-1} (C^\top h - B_m) + \varepsilon ,

with :math:`M_m = R S` (soft iron `S` symmetric, `R` its axes turned from the
accelerometer's), the hard iron :math:`B_m`, white noise, and optionally interference
(bursts of a disturbing field) and a field strength that drifts with time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from .._errors import InputError
from ..gyro import so3
from .model import MAG_RAW_UNITS, MagCalibration

__all__ = ["MagSimulation", "imu_mag_session", "mag_session", "random_mag"]

_UT_PER_RAW = {"uT": 1.0, "nT": 1e-3, "G": 100.0, "mG": 0.1, "counts": 0.15}


@dataclass(frozen=True, eq=False)
class MagSimulation:
    """A simulated magnetometer session and its truth.

    Attributes
    ----------
    raw : (n, 3) array, raw units
        The magnetometer's readings.
    time : (n,) array, s
    truth : MagCalibration
        The true calibration (output uT, in the body's axes: the true accelerometer's).
    noise : float
        White noise per sample, raw units.
    interference : (n,) bool array
        The samples a disturbing field was added to.
    directions : (n, 3) array
        The true field direction in body axes.
    imu : ImuSimulation, optional
        The accelerometer and gyroscope of the same session (`imu_mag_session`).
    """

    raw: np.ndarray
    time: np.ndarray
    truth: MagCalibration
    noise: float
    interference: np.ndarray
    directions: np.ndarray
    imu: object = None

    @property
    def recording(self):
        """The session as one Recording: the accelerometer's samples with the gyroscope's
        and the magnetometer's (`imu_mag_session`), or the magnetometer alone in `acc`
        (``metadata["sensor"] == "magnetometer"``)."""
        from ..recording import Recording

        units = {"mag_units": self.truth.raw_units}
        if self.imu is None:
            return Recording(acc=self.raw, fs=1.0 / float(self.time[1] - self.time[0]),
                             time=self.time, metadata={"sensor": "magnetometer", **units})
        rec = self.imu.recording
        return replace(rec, gyro=self.imu.gyro, mag=self.raw,
                       metadata={**dict(rec.metadata), **units})

    def truth_in(self, accel) -> MagCalibration:
        """The true calibration in the frame of the accelerometer calibration `accel` (a
        fit's triangular frame is the true one rotated): what a fit on top of `accel`
        should find."""
        q = self.imu.accel.truth.rotation_to(getattr(accel, "calibration", accel))
        t = self.truth
        return replace(t, matrix=q @ t.matrix, offset=q @ t.offset)


def random_mag(raw_units: str = "uT", *, rng: np.random.Generator | int | None = None,
               field_ut: float = 48.0, dip_deg: float = 60.0, hard_iron_ut: float = 20.0,
               soft_iron: float = 0.05, rotation_deg: float = 5.0,
               axes: np.ndarray | None = None) -> MagCalibration:
    """A magnetometer with a hard iron of `hard_iron_ut` (a random direction), soft iron
    ``S = I + E`` (E symmetric, each term of 1-sigma `soft_iron`) and axes turned from the
    accelerometer's by the signed permutation `axes` (default the identity) and a random
    rotation of `rotation_deg`: ``m = R S r' + B`` in uT, `r'` the readings in uT."""
    if raw_units not in _UT_PER_RAW:
        raise InputError(f"`raw_units` must be one of {sorted(_UT_PER_RAW)}, got {raw_units!r}")
    gen = np.random.default_rng(rng)
    e = gen.normal(0.0, soft_iron, (3, 3))
    s = np.eye(3) + (e + e.T) / 2.0
    turn = gen.normal(0.0, 1.0, 3)
    turn *= math.radians(rotation_deg) / np.linalg.norm(turn)
    r = (np.eye(3) if axes is None else np.asarray(axes, float)) @ so3.exp_so3(turn)
    m = r @ s * _UT_PER_RAW[raw_units]
    centre_ut = gen.normal(0.0, 1.0, 3)
    centre_ut *= hard_iron_ut / np.linalg.norm(centre_ut)
    centre = centre_ut / _UT_PER_RAW[raw_units]
    return MagCalibration(m, -m @ centre, "uT", raw_units, field_ut, dip_deg, None,
                          "accelerometer")


def _spiral(n: int, cap_deg: float, turns: float, gen: np.random.Generator) -> np.ndarray:
    """Directions (n, 3) along a spiral from a pole out to `cap_deg` from it (180: the
    whole sphere), equal area per turn, with a slow wobble, turned at random."""
    s = np.linspace(0.0, 1.0, n)
    cos_t = 1.0 - (1.0 - math.cos(math.radians(cap_deg))) * s
    phi = 2 * math.pi * turns * s + 0.3 * np.sin(2 * math.pi * 3.7 * s)
    sin_t = np.sqrt(np.clip(1.0 - cos_t ** 2, 0.0, 1.0))
    u = np.column_stack([sin_t * np.cos(phi), sin_t * np.sin(phi), cos_t])
    return u @ so3.exp_so3(gen.normal(0.0, 1.0, 3)).T


def _readings(truth: MagCalibration, u: np.ndarray, t: np.ndarray, noise_ut: float,
              interference: int, drift_pct: float, avoid: np.ndarray | None,
              gen: np.random.Generator) -> tuple[np.ndarray, np.ndarray, float]:
    """Raw readings of the body-frame directions `u`, with noise, interference bursts (away
    from the samples `avoid` marks) and a drifting field strength."""
    f = truth.field * (1.0 + drift_pct / 100.0 * (t - t[0]) / max(t[-1] - t[0], 1e-9))
    m = u * f[:, None]
    bad = np.zeros(len(u), dtype=bool)
    free = np.flatnonzero(~avoid) if avoid is not None else np.arange(len(u))
    left = interference
    while left > 0 and len(free):
        burst = min(left, int(gen.integers(3, 12)))
        start = int(gen.choice(free))
        idx = np.arange(start, min(start + burst, len(u)))
        idx = idx[~avoid[idx]] if avoid is not None else idx
        d = gen.normal(0.0, 1.0, 3)
        m[idx] += d / np.linalg.norm(d) * gen.uniform(0.3, 0.6) * truth.field
        bad[idx] = True
        left -= max(len(idx), 1)
    per_raw = _UT_PER_RAW[truth.raw_units]
    raw = truth.invert(m) + gen.normal(0.0, noise_ut / per_raw, m.shape)
    if truth.raw_units == "counts":
        raw = np.round(raw)
    return raw, bad, noise_ut / per_raw


def mag_session(*, n: int = 3000, fs: float = 50.0, raw_units: str = "uT",
                truth: MagCalibration | None = None, noise_ut: float = 0.3,
                cap_deg: float = 180.0, turns: float = 15.0, interference: int = 0,
                drift_pct: float = 0.0, rng: np.random.Generator | int | None = None
                ) -> MagSimulation:
    """A magnetometer turned by hand through a spiral of orientations.

    Parameters
    ----------
    n, fs : int, float
        Samples and their rate, Hz.
    raw_units : {"uT", "nT", "G", "mG", "counts"}
        What the magnetometer reports (counts: 0.15 uT each).
    truth : MagCalibration, optional
        The true calibration (default `random_mag(raw_units)`).
    noise_ut : float
        White noise per sample and axis, uT.
    cap_deg : float
        The field's direction stays within this angle of one direction (180: the whole
        sphere; 60: a cap of a quarter of it).
    turns : float
        Turns of the spiral.
    interference : int
        Samples disturbed by bursts of 30-60 % of the field (a motor, a steel table).
    drift_pct : float
        The field strength grows by this much over the session.
    """
    if not 0 < cap_deg <= 180:
        raise InputError(f"`cap_deg` must be within 0..180 degrees, got {cap_deg}")
    gen = np.random.default_rng(rng)
    truth = truth or random_mag(raw_units, rng=gen)
    u = _spiral(n, cap_deg, turns, gen)
    t = np.arange(n) / fs
    raw, bad, noise = _readings(truth, u, t, noise_ut, interference, drift_pct, None, gen)
    return MagSimulation(raw, t, truth, noise, bad, u)


def _orientations(imu) -> np.ndarray:
    """Orientation (body to world) of every sample of an IMU simulation: its poses where
    it is still, its true rates integrated from the pose before during the moves."""
    n = len(imu.rates)
    dt = 1.0 / imu.recording.fs
    out = np.empty((n, 3, 3))
    still = imu.still
    for i, (a, b) in enumerate(still):
        out[a:b] = imu.poses[i]
        end = still[i + 1][0] if i + 1 < len(still) else n
        if end > b:
            steps = so3.exp_so3(imu.rates[b - 1:end - 1] * dt)
            c = imu.poses[i]
            for k, e in enumerate(steps):
                c = c @ e
                out[b + k] = c
    return out


def imu_mag_session(*, n_poses: int = 24, fs: float = 100.0, raw_units: str = "uT",
                    gyro_raw_units: str = "counts", truth: MagCalibration | None = None,
                    noise_ut: float = 0.3, interference: int = 0, drift_pct: float = 0.0,
                    axes: np.ndarray | None = None,
                    rng: np.random.Generator | int | None = None, **imu: object
                    ) -> MagSimulation:
    """A hand-held IMU session (`accelcal.gyro.imu_session`: still poses joined by turns)
    with a magnetometer whose axes are turned from the accelerometer's.

    Parameters are those of `mag_session` and `accelcal.gyro.imu_session` (`imu` passes
    the latter's keywords on); `axes` is the magnetometer's signed permutation against the
    accelerometer (`random_mag`). The truth is in the true accelerometer's axes, with its
    dip; interference stays out of the still periods.
    """
    from ..gyro import imu_session

    if raw_units not in MAG_RAW_UNITS or raw_units == "unknown":
        raise InputError(f"`raw_units` must be one of {sorted(_UT_PER_RAW)}, got {raw_units!r}")
    gen = np.random.default_rng(rng)
    sim = imu_session(n_poses=n_poses, fs=fs, raw_units=gyro_raw_units, rng=gen, **imu)
    truth = truth or random_mag(raw_units, rng=gen, axes=axes)
    orient = _orientations(sim)
    dip = math.radians(truth.dip_deg if truth.dip_deg is not None else 60.0)
    h = np.array([math.cos(dip), 0.0, -math.sin(dip)])
    u = np.einsum("nab,a->nb", orient, h)  # C^T h
    still = np.zeros(len(u), dtype=bool)
    for a, b in sim.still:
        still[a:b] = True
    t = np.arange(len(u)) / fs
    raw, bad, noise = _readings(truth, u, t, noise_ut, interference, drift_pct, still, gen)
    return MagSimulation(raw, t, truth, noise, bad, u, sim)
