"""Noise of known IEEE Std 952 coefficients (white, flicker, random walk) and recordings
of a sensor at rest that carry it: the truth the readings are tested against.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.fft

from .._errors import InputError
from .._units import POSE_NAMES, POSE_VECTORS, gravity_for_units
from ..recording import Recording
from ._validate import _as_count, _as_nonnegative, _as_positive, _as_rng

__all__ = ["simulate_noise", "simulate_rest"]


def simulate_noise(
    n: int,
    fs: float,
    *,
    white: float = 0.0,
    flicker: float = 0.0,
    random_walk: float = 0.0,
    n_axes: int | None = None,
    rng: np.random.Generator | int | None = None,
) -> np.ndarray:
    r"""Coloured noise of known IEEE Std 952 coefficients N, B and K.

    Parameters
    ----------
    n : int
        Number of samples.
    fs : float
        Sample rate, Hz.
    white : float, optional
        Velocity random walk :math:`N`, units/sqrt(Hz): samples of standard deviation
        :math:`N\sqrt{f_s}`, so :math:`\sigma^2(\tau) = N^2/\tau` exactly.
    flicker : float, optional
        Bias instability :math:`B`, units: noise of one-sided spectral density
        :math:`S(f) = B^2/(\pi f)` (the two-sided :math:`B^2/(2\pi f)` of [IEEE952]_) for
        :math:`1/T \lesssim f \le f_s/2`, made by shaping white noise in the Fourier domain.
        Its Allan deviation is flat at :math:`\sqrt{2\ln 2/\pi}\,B = 0.664\,B` for
        :math:`\tau_0 \ll \tau \ll T` (it falls off as :math:`\tau` nears the record
        length :math:`T`, which holds no lower frequencies).
    random_walk : float, optional
        Rate random walk :math:`K`, units/sqrt(s): each sample is the mean, over its
        sample interval, of a Wiener process of diffusion :math:`K^2`, so
        :math:`\sigma^2(\tau) = K^2\tau/3` exactly.
    n_axes : int, optional
        With an integer, return (n, n_axes) independent columns; default (n,).
    rng : numpy.random.Generator, int or None
        Random source or seed (no global state is used). The three components come from
        independent streams, so switching one on leaves the others unchanged.

    Returns
    -------
    (n,) or (n, n_axes) array, units
        Zero-mean noise.

    Examples
    --------
    >>> from accelcal.noise import simulate_noise
    >>> y = simulate_noise(10_000, 50.0, white=1e-3, flicker=1e-4, n_axes=3, rng=0)
    >>> y.shape
    (10000, 3)
    """
    n = _as_count(n, "n", minimum=1)
    fs = _as_positive(fs, "fs")
    white = _as_nonnegative(white, "white")
    flicker = _as_nonnegative(flicker, "flicker")
    random_walk = _as_nonnegative(random_walk, "random_walk")
    p = 1 if n_axes is None else _as_count(n_axes, "n_axes", minimum=1)
    gen = _as_rng(rng)
    seeds = gen.integers(0, 2**63 - 1, size=3)
    shape = (n, p)
    y = np.zeros(shape)
    if white > 0.0:
        y += white * math.sqrt(fs) * np.random.default_rng(seeds[0]).standard_normal(shape)
    if flicker > 0.0:
        y += _flicker(n, p, fs, flicker, np.random.default_rng(seeds[1]))
    if random_walk > 0.0:
        y += _random_walk(n, p, fs, random_walk, np.random.default_rng(seeds[2]))
    return y[:, 0] if n_axes is None else y


def simulate_rest(
    hours: float,
    fs: float = 100.0,
    *,
    white: float = 100e-6,
    flicker: float = 50e-6,
    random_walk: float = 0.0,
    units: str = "g",
    up: str = "+z",
    rng: np.random.Generator | int | None = None,
) -> Recording:
    r"""A recording of an accelerometer lying at rest, with noise of known N, B and K.

    Gravity along one axis plus the three-axis noise of `simulate_noise`: what
    ``accelcal noise`` reads its coefficients back from.

    Parameters
    ----------
    hours : float
        Length, hours.
    fs : float, optional
        Sample rate, Hz.
    white, flicker, random_walk : float, optional
        Velocity random walk :math:`N` in g/sqrt(Hz), bias instability :math:`B` in g and
        rate random walk :math:`K` in g/sqrt(s), on every axis (see `simulate_noise`);
        always in g, converted when `units` is m/s^2. The defaults, 100 ug/sqrt(Hz) and
        50 ug, are a good consumer MEMS accelerometer.
    units : {"g", "m/s^2"}, optional
        Units of the samples.
    up : {"+x", "-x", "+y", "-y", "+z", "-z"}, optional
        The axis that points up (reads +1 g).
    rng : numpy.random.Generator, int or None
        Random source or seed.

    Returns
    -------
    Recording
        (n, 3) samples in `units`, n = round(hours * 3600 * fs), no time column; its
        `metadata` holds the truth in the samples' units: ``noise_density``,
        ``bias_instability``, ``random_walk`` and ``up``.

    Examples
    --------
    >>> from accelcal.noise import characterise, simulate_rest
    >>> rec = simulate_rest(0.5, 100.0, flicker=0.0, rng=4)
    >>> rec.acc.shape, rec.units, rec.metadata["noise_density"]
    ((180000, 3), 'g', 0.0001)
    >>> round(characterise(rec.acc, rec.fs).axes["z"].noise_density.value, 5)
    0.0001
    """
    hours = _as_positive(hours, "hours")
    fs = _as_positive(fs, "fs")
    scale = gravity_for_units(units)  # the truth is given in g
    if not (isinstance(up, str) and up in POSE_NAMES):
        raise InputError(f"`up` must be one of {', '.join(POSE_NAMES)}, got {up!r}")
    n = round(hours * 3600.0 * fs)
    if n < 3:
        raise InputError(f"`hours` * 3600 * `fs` must give at least 3 samples, got {n}")
    truth = {"noise_density": _as_nonnegative(white, "white") * scale,
             "bias_instability": _as_nonnegative(flicker, "flicker") * scale,
             "random_walk": _as_nonnegative(random_walk, "random_walk") * scale}
    acc = simulate_noise(n, fs, white=truth["noise_density"], flicker=truth["bias_instability"],
                         random_walk=truth["random_walk"], n_axes=3, rng=rng)
    acc += POSE_VECTORS[POSE_NAMES.index(up)] * scale
    return Recording(acc, fs, units, metadata={**truth, "up": up, "source": "simulate_rest"})


def _flicker(n: int, p: int, fs: float, b: float, rng: np.random.Generator) -> np.ndarray:
    """Flicker noise of one-sided PSD B^2/(pi f) by Fourier shaping of white noise."""
    length = scipy.fft.next_fast_len(2 * n, real=True)  # padding: no wrap-around
    f = np.fft.rfftfreq(length, d=1.0 / fs)
    gain = np.zeros_like(f)
    # unit white noise has one-sided PSD 2/fs; scale it to B^2 / (pi f)
    gain[1:] = np.sqrt(b**2 / (math.pi * f[1:]) * fs / 2.0)
    white = rng.standard_normal((length, p))
    spec = scipy.fft.rfft(white, axis=0) * gain[:, None]
    y = scipy.fft.irfft(spec, n=length, axis=0)[:n]
    return y - y.mean(axis=0)


def _random_walk(n: int, p: int, fs: float, k: float, rng: np.random.Generator) -> np.ndarray:
    """Interval means of a Wiener process of diffusion K^2 (exact sigma^2 = K^2 tau / 3)."""
    dt = 1.0 / fs
    step = k * math.sqrt(dt) * rng.standard_normal((n, p))
    bridge = k * math.sqrt(dt / 12.0) * rng.standard_normal((n, p))
    level = np.cumsum(step, axis=0) - step  # W at the start of each interval
    return level + 0.5 * step + bridge
