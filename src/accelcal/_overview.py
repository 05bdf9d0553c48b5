"""The recording at a glance, gathered in the detector's pass: what a report draws of a long
recording without reading it a second time.

While `collecting` is active, every pass of the still detector (`accelcal._blocks._Blocks`)
also keeps an `Overview` of all the blocks it reads, still or moving: each block's mean and
mean temperature (float32: 16 bytes a block, 37 MB for a week at 100 Hz in blocks of 26
samples), and per bin of `per_bin` consecutive blocks (about `BINS` bins for the whole
recording) the extremes of the raw samples on each axis and the time of the bin's first
sample. A figure of the signal takes the raw axes' envelope from the bins and the
calibrated norm from the block means, once the calibration is known
(`accelcal.report.figures.overview_envelope`).
"""

from __future__ import annotations

import contextlib
import contextvars
from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np

__all__ = ["BINS", "Overview", "collecting", "started"]

BINS = 2_500  # bins of the raw extremes over a recording: two points each when drawn, about
#               two bins per column of pixels of a report's figure

_active: contextvars.ContextVar[list[Overview] | None] = contextvars.ContextVar(
    "accelcal_overviews", default=None)


@contextlib.contextmanager
def collecting() -> Iterator[list[Overview]]:
    """Keep an `Overview` of each detector pass run inside (in this thread): the list
    yielded holds them, in the order the passes began."""
    found: list[Overview] = []
    token = _active.set(found)
    try:
        yield found
    finally:
        _active.reset(token)


def started(expect: int | None, size: int, fs: float) -> Overview | None:
    """A new pass's `Overview` while `collecting` (else None): bins of enough blocks that
    `expect` blocks (when known) make at most `BINS` of them; one block a bin otherwise
    (then `finish` merges them)."""
    found = _active.get()
    if found is None:
        return None
    per_bin = max(1, -(-int(expect) // BINS)) if expect else 1
    ov = Overview(per_bin=per_bin, size=size, fs=fs)
    found.append(ov)
    return ov


@dataclass
class Overview:
    """Every block of one pass (see the module's text).

    Attributes
    ----------
    per_bin : int
        Blocks per bin of the extremes.
    size : int
        Samples per block (the last block may hold fewer).
    fs : float
        Sample rate, Hz.
    """

    per_bin: int
    size: int
    fs: float
    samples: int = 0
    _means: list[np.ndarray] = field(default_factory=list, repr=False)
    _temps: list[np.ndarray] = field(default_factory=list, repr=False)
    _lo: list[np.ndarray] = field(default_factory=list, repr=False)
    _hi: list[np.ndarray] = field(default_factory=list, repr=False)
    _t0: list[np.ndarray] = field(default_factory=list, repr=False)
    _open: tuple[np.ndarray, np.ndarray, float, int] | None = field(default=None, repr=False)

    def add(self, mean: np.ndarray, lo: np.ndarray, hi: np.ndarray, t0: np.ndarray,
            temp: np.ndarray | None, samples: int) -> None:
        """The next `len(mean)` blocks, in order: their means, raw minima and maxima ((nb,
        3) each), the times of their first samples and mean temperatures ((nb,); None: no
        temperature), holding `samples` samples."""
        nb = len(mean)
        if nb == 0:
            return
        self.samples += int(samples)
        self._means.append(np.asarray(mean, dtype=np.float32))
        self._temps.append(np.full(nb, np.nan, np.float32) if temp is None
                           else np.asarray(temp, dtype=np.float32))
        lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
        t0 = np.asarray(t0, dtype=np.float64)
        i = 0
        if self._open is not None:  # complete the bin begun by the blocks before
            olo, ohi, ot0, count = self._open
            take = min(self.per_bin - count, nb)
            olo = np.fmin(olo, np.fmin.reduce(lo[:take], axis=0))
            ohi = np.fmax(ohi, np.fmax.reduce(hi[:take], axis=0))
            i = take
            if count + take < self.per_bin:
                self._open = (olo, ohi, ot0, count + take)
                return
            self._push(olo[None], ohi[None], np.array([ot0]))
            self._open = None
        whole = (nb - i) // self.per_bin * self.per_bin
        if whole:
            at = np.arange(i, i + whole, self.per_bin)
            self._push(np.fmin.reduceat(lo[i:i + whole], at - i, axis=0),
                       np.fmax.reduceat(hi[i:i + whole], at - i, axis=0), t0[at])
        if i + whole < nb:
            j = i + whole
            self._open = (np.fmin.reduce(lo[j:], axis=0), np.fmax.reduce(hi[j:], axis=0),
                          float(t0[j]), nb - j)

    def _push(self, lo: np.ndarray, hi: np.ndarray, t0: np.ndarray) -> None:
        self._lo.append(lo)
        self._hi.append(hi)
        self._t0.append(t0)

    def finish(self) -> None:
        """Close the last bin, and merge bins (a recording of unknown length) until at most
        `BINS` remain."""
        if self._open is not None:
            olo, ohi, ot0, _ = self._open
            self._push(olo[None], ohi[None], np.array([ot0]))
            self._open = None
        lo, hi, t0 = self.bins()
        if len(t0) > BINS:
            k = -(-len(t0) // BINS)
            at = np.arange(0, len(t0), k)
            lo, hi, t0 = (np.fmin.reduceat(lo, at, axis=0), np.fmax.reduceat(hi, at, axis=0),
                          t0[at])
            self.per_bin *= k
        self._lo, self._hi, self._t0 = [lo], [hi], [t0]

    def bins(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The bins closed so far: raw minima, maxima ((k, 3)) and first times ((k,))."""
        if not self._t0:
            return np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0)
        return np.concatenate(self._lo), np.concatenate(self._hi), np.concatenate(self._t0)

    def means(self) -> np.ndarray:
        """Every block's mean ((n_blocks, 3), float32), in order."""
        return np.concatenate(self._means) if self._means else np.zeros((0, 3), np.float32)

    def temperatures(self) -> np.ndarray:
        """Every block's mean temperature ((n_blocks,), float32; NaN for none)."""
        return np.concatenate(self._temps) if self._temps else np.zeros(0, np.float32)
