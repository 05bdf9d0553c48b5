r"""Simulated IMU sessions with known truth: still poses joined by smooth hand rotations.

The body's orientation :math:`C(t)` (body to world) is held at pose :math:`C_i`, then turned
to :math:`C_{i+1}` along

.. math::

    C(t) = C_i \exp([s(t)\,\phi_i]_\times) \exp([b(t)\,\psi_i]_\times),

with :math:`\exp([\phi_i]_\times) = C_i^\top C_{i+1}`, `s` a smooth step from 0 to 1 and `b`
a bump (zero at both ends) about a random axis :math:`\psi_i`, so that the axis of the turn
wanders. The body rate is then exactly
:math:`\omega = \exp(-[b\psi]_\times)\,\dot s\,\phi + \dot b\,\psi` and gravity in body axes
:math:`C^\top e_z`; the accelerometer (`accelcal.simulate.Sensor`) and the gyroscope
(``raw = Mg^{-1} (w - Bg) + noise``) report them with their errors.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .._errors import InputError
from ..model import Calibration
from ..recording import Recording
from ..simulate import Sensor, random_directions, random_sensor
from . import so3
from .model import GyroCalibration

__all__ = ["ImuSimulation", "ferraris_session", "imu_session", "random_gyro"]

_GYRO_SCALE = {"rad/s": 1.0, "deg/s": math.pi / 180.0, "counts": 1.0 / 4778.0}  # rad/s per raw
_COUNTS_ZERO = 32768.0


@dataclass(frozen=True, eq=False)
class ImuSimulation:
    """A simulated IMU session and its truth.

    Attributes
    ----------
    recording : Recording
        The accelerometer's samples (raw units, with time).
    gyro : (n, 3) array, raw units
        The gyroscope's samples at the same times.
    accel : Sensor
        The accelerometer; `accel.truth` its true calibration (output g, body axes).
    gyro_truth : GyroCalibration
        The true gyroscope calibration, rad/s in the body axes (the true accelerometer frame).
    gyro_noise : float
        White noise of the gyroscope per sample, raw units.
    still : (k, 2) int array
        Sample ranges ``[start, stop)`` where the sensor is truly still.
    poses : (k, 3, 3) array
        Orientation (body to world) of each still pose.
    rates : (n, 3) array, rad/s
        True body rates.
    """

    recording: Recording
    gyro: np.ndarray
    accel: Sensor
    gyro_truth: GyroCalibration
    gyro_noise: float
    still: np.ndarray
    poses: np.ndarray
    rates: np.ndarray

    def gyro_truth_in(self, accel: Calibration) -> GyroCalibration:
        """The true gyroscope calibration in the frame of the accelerometer calibration
        `accel` (a fit's triangular frame is the true one rotated): what a gyroscope fit on
        top of `accel` should find."""
        q = self.accel.truth.rotation_to(getattr(accel, "calibration", accel))
        t = self.gyro_truth
        g = None if t.g_sensitivity is None else q @ t.g_sensitivity @ q.T
        return GyroCalibration(q @ t.matrix, q @ t.offset, t.units, t.raw_units, g)


def random_gyro(raw_units: str = "counts", *, rng: np.random.Generator | int | None = None,
                gain_error: float = 0.01, misalignment_deg: float = 1.0,
                bias_dps: float = 0.5, g_sensitivity_dps: float = 0.0) -> GyroCalibration:
    """A gyroscope with random gains (relative 1-sigma `gain_error`), a full misalignment
    matrix (`misalignment_deg` per term), biases (`bias_dps`) and, when
    `g_sensitivity_dps` > 0, g-sensitivity terms of that size (deg/s per g), in rad/s."""
    if raw_units not in _GYRO_SCALE:
        raise InputError(f"`raw_units` must be one of {sorted(_GYRO_SCALE)}, got {raw_units!r}")
    gen = np.random.default_rng(rng)
    mis = gen.normal(0.0, math.radians(misalignment_deg), (3, 3))
    np.fill_diagonal(mis, 1.0 + gen.normal(0.0, gain_error, 3))
    matrix = mis * _GYRO_SCALE[raw_units]
    bias = gen.normal(0.0, math.radians(bias_dps), 3)  # rad/s read at rest
    offset = -bias - (matrix @ np.full(3, _COUNTS_ZERO) if raw_units == "counts" else 0.0)
    g = (gen.normal(0.0, math.radians(g_sensitivity_dps), (3, 3)) if g_sensitivity_dps > 0
         else None)
    return GyroCalibration(matrix, offset, "rad/s", raw_units, g)


def _pose(up: np.ndarray, heading: float) -> np.ndarray:
    """The orientation (body to world) with body direction `up` pointing up, turned by
    `heading` about the vertical."""
    axis = np.cross(up, [0.0, 0.0, 1.0])
    s, c = np.linalg.norm(axis), up[2]
    tilt = np.arctan2(s, c) * axis / s if s > 1e-12 else np.array([np.pi * (c < 0), 0, 0])
    return so3.exp_so3(np.array([0.0, 0.0, heading])) @ so3.exp_so3(tilt)


def _poses(n: int, turn_axis: str | None, gen: np.random.Generator) -> np.ndarray:
    """Orientations (body to world) of the still poses."""
    if turn_axis is None:
        up = random_directions(n, gen)  # gravity directions in body axes, well spread
        heading = gen.uniform(0, 2 * np.pi, n)
        return np.array([_pose(u, h) for u, h in zip(up, heading, strict=True)])
    e = np.eye(3)["xyz".index(turn_axis)]
    first = so3.exp_so3(gen.normal(0.0, 0.6, 3))
    angles = gen.choice([-1.0, 1.0], n) * gen.uniform(np.pi / 3, np.pi * 0.9, n)
    return np.array([first @ so3.exp_so3(e * a) for a in np.cumsum(angles)])


PROFILES: tuple[str, ...] = ("cosine", "sin2")


def _step(t: np.ndarray, dur: float, profile: str) -> tuple[np.ndarray, np.ndarray]:
    """A smooth step s(t) from 0 to 1 over `dur` and its rate: "cosine" (the rate rises as
    sin(pi t / dur)) or "sin2" (as sin^2(pi t / dur): a slow start and a slow end, as a
    hand moves)."""
    x = t / dur
    if profile == "sin2":
        return x - np.sin(2 * np.pi * x) / (2 * np.pi), (1.0 - np.cos(2 * np.pi * x)) / dur
    return 0.5 - 0.5 * np.cos(np.pi * x), 0.5 * np.pi / dur * np.sin(np.pi * x)


def _move(c0: np.ndarray, c1: np.ndarray, n: int, fs: float, gen: np.random.Generator,
          wobble: float, profile: str = "cosine") -> tuple[np.ndarray, np.ndarray]:
    """Orientations (n, 3, 3) and body rates (n, 3) of a smooth turn from c0 to c1."""
    phi = so3.log_so3(c0.T @ c1)
    t = np.arange(n) / fs
    dur = (n - 1) / fs  # the last sample reaches c1, at rest
    s, s_dot = _step(t, dur, profile)
    psi = gen.normal(0.0, 1.0, 3)
    psi *= wobble / np.linalg.norm(psi)
    b = np.sin(np.pi * t / dur) ** 2
    b_dot = np.pi / dur * np.sin(2 * np.pi * t / dur)
    wob = so3.exp_so3(b[:, None] * psi)
    orient = c0 @ so3.exp_so3(s[:, None] * phi) @ wob
    rates = np.einsum("nba,nb->na", wob, s_dot[:, None] * phi) + b_dot[:, None] * psi
    return orient, rates


def imu_session(
    *,
    n_poses: int = 24,
    fs: float = 100.0,
    pose_seconds: tuple[float, float] = (3.0, 6.0),
    move_seconds: tuple[float, float] = (1.5, 3.0),
    raw_units: str = "counts",
    gyro: GyroCalibration | None = None,
    gyro_noise_dps: float = 0.2,
    turn_axis: str | None = None,
    profile: str = "cosine",
    accel: Sensor | None = None,
    lever_arm_m: float | None = None,
    rng: np.random.Generator | int | None = None,
) -> ImuSimulation:
    """A hand-held IMU session: still poses joined by smooth rotations about varied axes.

    Parameters
    ----------
    n_poses : int
        Still poses (gravity directions spread over the sphere, random headings).
    pose_seconds, move_seconds : (min, max) s
        Length of each pose and move (uniform).
    raw_units : {"counts", "deg/s", "rad/s"}
        The gyroscope's raw units (the accelerometer reports counts too with "counts",
        else g).
    gyro : GyroCalibration, optional
        The true gyroscope (default `random_gyro(raw_units)`).
    gyro_noise_dps : float
        White noise of the gyroscope per sample, deg/s.
    turn_axis : {"x", "y", "z"}, optional
        Every move turns about this body axis only (a session that cannot determine the
        other axes' gains); default: varied axes.
    profile : {"cosine", "sin2"}
        How each turn's rate rises and falls: as sin(pi t / T), or as sin^2(pi t / T), the
        slow start and stop of a hand (the first tenth of a 2-s turn covers 0.2 % of its
        angle, below what a still detector can see).
    accel : Sensor, optional
        The accelerometer (default `accelcal.simulate.random_sensor` in counts with
        counts, else in g).
    lever_arm_m : float, optional
        The sensor turns about a point this far away (m, in a random body direction), and
        the accelerometer reads the motion that follows from it (tangential and centripetal
        acceleration: small where the turn starts slowly). Default: 0.05 g of random hand
        acceleration on every moving sample, which any detector sees.
    """
    gen = np.random.default_rng(rng)
    if turn_axis is not None and turn_axis not in ("x", "y", "z"):
        raise InputError(f"`turn_axis` must be 'x', 'y', 'z' or None, got {turn_axis!r}")
    if profile not in PROFILES:
        raise InputError(f"`profile` must be one of {', '.join(map(repr, PROFILES))}, got "
                         f"{profile!r}")
    acc_sensor = accel or random_sensor("counts" if raw_units == "counts" else "g", rng=gen)
    truth = gyro or random_gyro(raw_units, rng=gen)
    poses = _poses(n_poses, turn_axis, gen)
    segments = []
    for i, c in enumerate(poses):
        if i:
            n_move = int(gen.uniform(*move_seconds) * fs)
            segments.append(_move(poses[i - 1], c, n_move, fs, gen, 0.0 if turn_axis else 0.4,
                                  profile))
        segments.append(_hold(c, int(gen.uniform(*pose_seconds) * fs)))
    arm = None
    if lever_arm_m is not None:
        arm = gen.normal(0.0, 1.0, 3)
        arm *= lever_arm_m / np.linalg.norm(arm)
    return _record(segments, poses, acc_sensor, truth, gyro_noise_dps, raw_units, fs, gen,
                   arm)


def _hold(c: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    return np.broadcast_to(c, (n, 3, 3)), np.zeros((n, 3))


def _turn(c: np.ndarray, n: int, fs: float, angle: float) -> tuple[np.ndarray, np.ndarray]:
    """A turn by `angle` about the vertical from pose c: gravity stays put in body axes, the
    body rate is the turn's rate about the body's up direction."""
    t = np.arange(n) / fs
    dur = (n - 1) / fs  # the last sample completes the turn, at rest
    theta = angle * (t / dur - np.sin(2 * np.pi * t / dur) / (2 * np.pi))
    theta_dot = angle / dur * (1.0 - np.cos(2 * np.pi * t / dur))
    orient = so3.exp_so3(theta[:, None] * np.array([0.0, 0.0, 1.0])) @ c
    return orient, theta_dot[:, None] * c[2][None, :]


def _record(segments, poses, acc_sensor: Sensor, truth: GyroCalibration, noise_dps: float,
            raw_units: str, fs: float, gen: np.random.Generator,
            arm: np.ndarray | None = None) -> ImuSimulation:
    """The sensors' readings of a sequence of (orientations, body rates) segments; the
    segments without motion are the still ranges. With `arm` (m, body axes) the sensor sits
    that far from the point it turns about, and reads the acceleration of its path; else
    0.05 g of random hand acceleration while it moves."""
    still, pos = [], 0
    for _, w in segments:
        if not np.any(w):
            still.append((pos, pos + len(w)))
        pos += len(w)
    orient_all = np.concatenate([o for o, _ in segments])
    w_all = np.concatenate([w for _, w in segments])
    f = orient_all[:, 2, :]  # C^T e_z: gravity in body axes, g
    moving = np.linalg.norm(w_all, axis=1) > 0
    if arm is None:
        f = f + moving[:, None] * gen.normal(0.0, 0.05, f.shape)  # hand accelerations
    else:  # the path's acceleration, world axes, into body axes (1 g = 9.80665 m/s^2)
        path = orient_all @ arm
        a = np.gradient(np.gradient(path, 1.0 / fs, axis=0), 1.0 / fs, axis=0)
        f = f + np.einsum("nba,nb->na", orient_all, a) / 9.80665
    acc = acc_sensor.raw_from_force(f, gen, None, fs)
    noise = math.radians(noise_dps) / _GYRO_SCALE[raw_units]
    raw_g = truth.invert(w_all, f) + gen.normal(0.0, noise, w_all.shape)
    if raw_units == "counts":
        raw_g = np.round(raw_g)
    rec = Recording(acc=acc, fs=fs, units=acc_sensor.raw_units, time=np.arange(len(f)) / fs,
                    metadata={"source": "accelcal.gyro.simulate"})
    return ImuSimulation(rec, raw_g, acc_sensor, truth, float(noise),
                         np.array(still, dtype=np.int64), np.asarray(poses), w_all)


def ferraris_session(
    *,
    fs: float = 100.0,
    raw_units: str = "counts",
    gyro: GyroCalibration | None = None,
    gyro_noise_dps: float = 0.2,
    turn_seconds: float = 6.0,
    rng: np.random.Generator | int | None = None,
) -> tuple[ImuSimulation, dict[str, tuple[int, int]]]:
    """A Ferraris session: the six faces (x up, x down, ... 5 s each), then a full turn
    about the vertical with x, y and z up in turn; returns the simulation and its section
    list (``{name: (start, end)}``, as `accelcal.gyro.ferraris` reads it)."""
    gen = np.random.default_rng(rng)
    acc_sensor = random_sensor("counts" if raw_units == "counts" else "g", rng=gen)
    truth = gyro or random_gyro(raw_units, rng=gen)
    eye = np.eye(3)
    faces = [_pose(sign * eye[k], gen.uniform(0, 2 * np.pi)) for k in range(3)
             for sign in (1.0, -1.0)]
    plan = [(name, c) for name, c in zip(("x_p", "x_a", "y_p", "y_a", "z_p", "z_a"), faces,
                                         strict=True)]
    plan += [(name, faces[2 * k]) for k, name in enumerate(("x_rot", "y_rot", "z_rot"))]
    segments, sections, pos, prev = [], {}, 0, None
    for name, c in plan:
        if prev is not None:
            segments.append(_move(prev, c, int(2.0 * fs), fs, gen, 0.3))
            pos += len(segments[-1][1])
        if name.endswith("_rot"):
            parts = [_hold(c, int(fs)), _turn(c, int(turn_seconds * fs), fs,
                                              gen.choice([-2 * np.pi, 2 * np.pi])),
                     _hold(c, int(fs))]
        else:
            parts = [_hold(c, int(5 * fs))]
        n = sum(len(w) for _, w in parts)
        sections[name] = (pos, pos + n)
        segments += parts
        pos += n
        prev = c
    sim = _record(segments, faces, acc_sensor, truth, gyro_noise_dps, raw_units, fs, gen)
    return sim, sections
