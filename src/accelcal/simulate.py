r"""Simulated accelerometers with known truth: lab poses, tumble tests, free-living days.

A simulated sensor is defined by its *true* calibration (`Calibration`, output units g):
the sensor reports

.. math::

    r = M^{-1} \big(f - B(T, t)\big) + \varepsilon, \qquad \varepsilon \sim N(0, \sigma^2 I)

(raw units), then quantised and clipped at its range. `f` is gravity rotated into the
sensor frame plus the linear acceleration of motion. Every scenario returns the recording and
the truth, so tests can check what a fit recovers against what was put in. `write_cwa` (from
`accelcal.io.cwa_writer`) writes one as an Axivity .cwa file, `write_gt3x` (from
`accelcal.io.gt3x_writer`) as an ActiGraph .gt3x file.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from ._errors import InputError
from ._units import STANDARD_GRAVITY, gravity_for_units
from .model import Calibration, TemperatureTerms
from .recording import Recording

if TYPE_CHECKING:  # at run time the writers come through __getattr__ (below), when used
    from .io.cwa_writer import write_cwa
    from .io.gt3x_writer import write_gt3x

__all__ = [
    "Sensor",
    "Simulation",
    "free_living",
    "lab_session",
    "random_directions",
    "random_sensor",
    "tumble",
    "write_cwa",
    "write_gt3x",
]



def __getattr__(name: str) -> Any:
    """`write_cwa` and `write_gt3x`, from `accelcal.io.cwa_writer` and `gt3x_writer` when
    first asked for: importing the io package loads pyarrow, which `import accelcal.simulate`
    (and `accelcal --help`) should not."""
    if name == "write_cwa":
        from .io.cwa_writer import write_cwa

        return write_cwa
    if name == "write_gt3x":
        from .io.gt3x_writer import write_gt3x

        return write_gt3x
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


_RAW_SCALE = {"g": 1.0, "m/s^2": STANDARD_GRAVITY, "counts": 4096.0}  # raw units per g
_COUNTS_CENTRE = 32768.0
POSE_DIRECTIONS = np.array(
    [[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=float
)


def _rng(rng: np.random.Generator | int | None) -> np.random.Generator:
    return rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)


@dataclass(frozen=True)
class Sensor:
    """A simulated accelerometer.

    Attributes
    ----------
    truth : Calibration
        The true calibration (raw -> g), the thing a fit should recover.
    noise : float
        White noise per sample, raw units.
    raw_units : str
        "g", "m/s^2" or "counts".
    range_g : float
        Full scale in g; raw values are clipped at the raw reading of +-range_g.
    lsb : float
        Quantisation step in raw units (0 for none).
    bias_walk : float
        Random-walk drift of the offset, g/sqrt(s) (0 for none).
    """

    truth: Calibration
    noise: float
    raw_units: str = "g"
    range_g: float = 8.0
    lsb: float = 0.0
    bias_walk: float = 0.0

    def raw_from_force(
        self,
        f: np.ndarray,
        rng: np.random.Generator,
        temperature: np.ndarray | None = None,
        fs: float = 100.0,
    ) -> np.ndarray:
        """Raw readings ((n, 3), raw units) for true specific force `f` ((n, 3), g)."""
        g = f - self.truth.offset
        temp = self.truth.temperature
        if temp is not None and temperature is not None:
            dt = temperature[:, None] - temp.t0
            g = (g - dt * temp.offset_tc) / (1.0 + dt * temp.gain_tc)
        if self.bias_walk > 0:
            steps = rng.normal(0.0, self.bias_walk / np.sqrt(fs), size=f.shape)
            g = g - np.cumsum(steps, axis=0)
        raw = np.linalg.solve(self.truth.matrix, g.T).T
        raw += rng.normal(0.0, self.noise, size=raw.shape)
        if self.lsb > 0:
            raw = np.round(raw / self.lsb) * self.lsb
        centre = self.truth.centre
        scale = _RAW_SCALE[self.raw_units]
        return np.clip(raw, centre - self.range_g * scale, centre + self.range_g * scale)


def random_sensor(
    units: str = "g",
    *,
    rng: np.random.Generator | int | None = None,
    noise_mg: float = 4.0,
    offset_mg: float = 60.0,
    gain_error: float = 0.02,
    misalignment_deg: float = 1.0,
    temperature: bool = False,
    bias_walk: float = 0.0,
) -> Sensor:
    """A sensor with random, realistic calibration errors.

    Parameters
    ----------
    units : {"g", "m/s^2", "counts"}
        Raw units. Counts mimic a 16-bit part: 4096 counts per g around 32768.
    noise_mg : float
        White noise per sample, mg.
    offset_mg, gain_error, misalignment_deg : float
        Scale (1 sigma) of the offsets, the relative gain errors and the axis
        non-orthogonality. The true matrix is a full matrix (triangular times a rotation of
        a few degrees), as a real sensor is.
    temperature : bool
        Give the sensor offset and gain drift with temperature.
    """
    if units not in _RAW_SCALE:
        raise InputError(f"`units` must be one of {sorted(_RAW_SCALE)}, got {units!r}")
    gen = _rng(rng)
    scale = _RAW_SCALE[units]
    mis = np.deg2rad(misalignment_deg)
    tri = np.eye(3) + np.triu(gen.normal(0.0, mis, (3, 3)), 1)
    tri[np.diag_indices(3)] = 1.0 + gen.normal(0.0, gain_error, 3)
    q = _small_rotation(gen, np.deg2rad(3.0))
    matrix = q @ tri / scale
    offset = gen.normal(0.0, offset_mg / 1000.0, 3)
    if units == "counts":
        offset = offset - matrix @ np.full(3, _COUNTS_CENTRE)
    temp = None
    if temperature:
        temp = TemperatureTerms(
            t0=25.0,
            offset_tc=gen.normal(0.0, 0.5e-3, 3),  # 0.5 mg/degC
            gain_tc=gen.normal(0.0, 1e-4, 3),  # 0.01 %/degC
        )
    truth = Calibration(matrix, offset, model="full", units="g", gravity=1.0,
                        raw_units=units, temperature=temp)
    lsb = 1.0 if units == "counts" else 0.0
    return Sensor(truth, noise=noise_mg / 1000.0 * scale, raw_units=units, lsb=lsb,
                  bias_walk=bias_walk)


def _small_rotation(gen: np.random.Generator, sigma: float) -> np.ndarray:
    w = gen.normal(0.0, sigma, 3)
    k = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
    u, _, vt = np.linalg.svd(np.eye(3) + k)
    return u @ vt


def random_directions(n: int, rng: np.random.Generator | int | None = None) -> np.ndarray:
    """`n` unit vectors spread over the sphere ((n, 3)): a Fibonacci lattice, shuffled."""
    gen = _rng(rng)
    i = np.arange(n) + gen.uniform(0.2, 0.8)
    z = 1.0 - 2.0 * i / n
    phi = np.pi * (3.0 - np.sqrt(5.0)) * np.arange(n) + gen.uniform(0, 2 * np.pi)
    r = np.sqrt(1.0 - z * z)
    d = np.column_stack([r * np.cos(phi), r * np.sin(phi), z])
    rot = _small_rotation(gen, np.pi)
    return gen.permutation(d @ rot.T)  # no order: poses follow each other in any direction


@dataclass(frozen=True, eq=False)
class Simulation:
    """A simulated recording and its truth.

    Attributes
    ----------
    recording : Recording
    sensor : Sensor
        The truth: `sensor.truth` is the calibration a fit should recover.
    still : (k, 2) int array
        Sample index ranges ``[start, stop)`` where the sensor was truly still.
    directions : (k, 3) array
        The true gravity direction (sensor frame) of each still interval.
    """

    recording: Recording
    sensor: Sensor
    still: np.ndarray
    directions: np.ndarray
    extra: dict = field(default_factory=dict)

    @property
    def truth(self) -> Calibration:
        return self.sensor.truth


def _slerp(u0: np.ndarray, u1: np.ndarray, s: np.ndarray) -> np.ndarray:
    dot = float(np.clip(u0 @ u1, -1.0, 1.0))
    if dot > 0.9999:
        v = u0 + s[:, None] * (u1 - u0)
    else:
        if dot < -0.999:  # antipodal: go through any perpendicular direction
            perp = np.cross(u0, [1.0, 0.0, 0.0])
            if np.linalg.norm(perp) < 0.1:
                perp = np.cross(u0, [0.0, 1.0, 0.0])
            u1 = -u0 * 1e-3 + perp / np.linalg.norm(perp)
            u1 /= np.linalg.norm(u1)
            dot = float(u0 @ u1)
        om = np.arccos(dot)
        v = (np.sin((1 - s) * om)[:, None] * u0 + np.sin(s * om)[:, None] * u1) / np.sin(om)
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def _motion(u0, u1, n, gen, accel_g):
    """Specific force (g) of a move from direction u0 to u1 over n samples."""
    s = 0.5 - 0.5 * np.cos(np.linspace(0.0, np.pi, n))
    f = _slerp(u0, u1, s)
    bump = np.sin(np.linspace(0.0, np.pi, n))[:, None]
    wiggle = gen.normal(0.0, 1.0, (n, 3))
    k = max(1, n // 20)
    wiggle = np.apply_along_axis(lambda c: np.convolve(c, np.ones(k) / k, "same"), 0, wiggle)
    return f + accel_g * (bump * gen.normal(0, 1, 3) + 0.5 * wiggle)


def _assemble(sensor, segments, fs, gen, temperature=None, t0=0.0, pose=None, metadata=None):
    """Turn (force, still?, direction) segments into a Simulation."""
    forces, still, dirs = [], [], []
    pos = 0
    for f, is_still, d in segments:
        forces.append(f)
        if is_still:
            still.append((pos, pos + len(f)))
            dirs.append(d)
        pos += len(f)
    f = np.concatenate(forces)
    temp_arr = None if temperature is None else temperature(np.arange(len(f)) / fs)
    raw = sensor.raw_from_force(f, gen, temp_arr, fs)
    rec = Recording(
        acc=raw,
        fs=fs,
        units=sensor.raw_units,
        time=t0 + np.arange(len(f)) / fs,
        temperature=temp_arr,
        pose=pose,
        metadata=dict(metadata or {}, source="accelcal.simulate"),
    )
    return Simulation(rec, sensor, np.array(still, dtype=int).reshape(-1, 2),
                      np.array(dirs).reshape(-1, 3))


def lab_session(
    sensor: Sensor | None = None,
    *,
    n_poses: int = 24,
    fs: float = 100.0,
    pose_seconds: tuple[float, float] = (4.0, 8.0),
    move_seconds: tuple[float, float] = (1.5, 3.0),
    tremor_mg: float = 0.0,
    directions: np.ndarray | None = None,
    temperature: tuple[float, float] | None = None,
    rng: np.random.Generator | int | None = None,
) -> Simulation:
    """A lab session: still poses in many orientations with moves between them.

    Parameters
    ----------
    sensor : Sensor, optional
        Default: `random_sensor("g", rng=rng)`.
    n_poses : int
        Number of still poses, spread over the sphere (ignored with `directions`).
    tremor_mg : float
        Hand-held tremor during poses (white, mg, per axis); 0 for a sensor on a table.
    directions : (k, 3) array, optional
        Gravity directions of the poses (sensor frame).
    temperature : (start, end) degC, optional
        A linear temperature ramp over the session.
    """
    gen = _rng(rng)
    sensor = sensor or random_sensor("g", rng=gen)
    dirs = random_directions(n_poses, gen) if directions is None else np.asarray(directions)
    dirs = dirs / np.linalg.norm(dirs, axis=1, keepdims=True)
    segments = []
    prev = dirs[0]
    for k, d in enumerate(dirs):
        if k:
            n_move = int(gen.uniform(*move_seconds) * fs)
            segments.append((_motion(prev, d, n_move, gen, 0.3), False, None))
        n_pose = int(gen.uniform(*pose_seconds) * fs)
        f = np.tile(d, (n_pose, 1)) + gen.normal(0.0, tremor_mg / 1000.0, (n_pose, 3))
        segments.append((f, True, d))
        prev = d
    temp_fn = None
    if temperature is not None:
        total = sum(len(s[0]) for s in segments) / fs
        t_a, t_b = temperature
        temp_fn = lambda t: t_a + (t_b - t_a) * t / total  # noqa: E731
    return _assemble(sensor, segments, fs, gen, temperature=temp_fn)


def tumble(
    sensor: Sensor | None = None,
    *,
    fs: float = 100.0,
    tilt_deg: float = 1.0,
    pose_seconds: float = 10.0,
    repeats: int = 1,
    rng: np.random.Generator | int | None = None,
) -> Simulation:
    """A six-position tumble test with pose labels (each axis up, then down).

    The recording's `pose` holds the label of every sample (0..5 for +x, -x, +y, -y, +z,
    -z up; -1 while moving). `tilt_deg` is how far each face really is from the axis.
    """
    gen = _rng(rng)
    sensor = sensor or random_sensor("g", rng=gen)
    order = np.tile(np.arange(6), repeats)
    segments, labels = [], []
    prev = POSE_DIRECTIONS[0]
    for k, code in enumerate(order):
        d = POSE_DIRECTIONS[code] + gen.normal(0.0, np.deg2rad(tilt_deg), 3)
        d /= np.linalg.norm(d)
        if k:
            n_move = int(gen.uniform(2.0, 3.0) * fs)
            segments.append((_motion(prev, d, n_move, gen, 0.3), False, None))
            labels.append(np.full(n_move, -1, dtype=np.int8))
        n_pose = int(pose_seconds * fs)
        segments.append((np.tile(d, (n_pose, 1)), True, d))
        labels.append(np.full(n_pose, code, dtype=np.int8))
        prev = d
    return _assemble(sensor, segments, fs, gen, pose=np.concatenate(labels))


def free_living(
    sensor: Sensor | None = None,
    *,
    hours: float = 24.0,
    fs: float = 50.0,
    still_fraction: float = 0.3,
    temperature: tuple[float, float] | None = None,
    t0: float = 1.7e9,
    rng: np.random.Generator | int | None = None,
) -> Simulation:
    """A day of wrist-worn free-living data: mostly motion, with rest bouts of any length.

    Motion is a random walk of the gravity direction plus linear acceleration; rest bouts
    (a few seconds to an hour, `still_fraction` of the time) sit in random orientations
    with a bias towards the wrist's usual postures.
    """
    gen = _rng(rng)
    sensor = sensor or random_sensor("g", rng=gen)
    total = int(hours * 3600 * fs)
    segments = []
    pos = 0
    d = np.array([0.0, 0.0, 1.0])
    while pos < total:
        n_move = int(gen.exponential(120.0 * (1 - still_fraction) / max(still_fraction, 1e-3))
                     * fs) + int(2 * fs)
        n_move = min(n_move, total - pos)
        d_next = random_directions(1, gen)[0]
        segments.append((_free_motion(d, d_next, n_move, gen, fs), False, None))
        pos += n_move
        d = d_next
        if pos >= total:
            break
        n_rest = min(int(gen.exponential(120.0) * fs) + int(5 * fs), total - pos)
        segments.append((np.tile(d, (n_rest, 1)), True, d))
        pos += n_rest
    temp_fn = None
    if temperature is not None:
        t_a, t_b = temperature
        span = total / fs
        temp_fn = lambda t: t_a + (t_b - t_a) * 0.5 * (1 - np.cos(2 * np.pi * t / span))  # noqa: E731
    return _assemble(sensor, segments, fs, gen, temperature=temp_fn, t0=t0)


def _free_motion(u0, u1, n, gen, fs):
    """Everyday motion: wandering orientation, steps and gestures (g)."""
    k = max(1, int(0.5 * fs))
    steps = gen.normal(0.0, 0.15, (n, 3))
    walk = np.cumsum(steps, axis=0) / np.sqrt(np.arange(1, n + 1))[:, None]
    base = _slerp(u0, u1, np.linspace(0.0, 1.0, n))
    dirs = base + np.apply_along_axis(lambda c: np.convolve(c, np.ones(k) / k, "same"), 0, walk)
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    t = np.arange(n) / fs
    gait = 0.25 * np.sin(2 * np.pi * 1.8 * t)[:, None] * gen.normal(0, 1, 3)
    return dirs + gait + gen.normal(0.0, 0.05, (n, 3))


def with_truth(sim: Simulation, **changes) -> Simulation:
    """A copy of `sim` with fields of its sensor replaced (for tests)."""
    return replace(sim, sensor=replace(sim.sensor, **changes))


def gravity_of(units: str) -> float:
    """Standard gravity in the output `units`."""
    return gravity_for_units(units)
