"""`check_still`: the Allan deviation reads noise only from a recording that is one still
stretch; refuse any other, with the still periods it holds and the span to analyse instead.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np

from .._errors import AccelcalWarning, InsufficientDataError, Notice
from .._format import raw_name
from .._hints import Hint, hinted
from ..recording import Recording
from ..still import StillPeriods, find_still

__all__ = ["check_still"]

_MAX_MOVING = 0.10  # refuse a span more than 10 % of which is not still
_TURN = 10.0  # a new pose when neighbouring still means differ by 10 thresholds


def check_still(rec: Recording, *, window: float = 1.0, threshold: float | None = None,
                min_duration: float = 2.0, times: Any = None) -> StillPeriods:
    """Refuse a recording that is not one still stretch; warn when a small part moves.

    The Allan deviation reads noise only when nothing else moves the signal: a pose change
    is a step of up to 1 g and a few seconds of handling outweigh hours of noise at long
    cluster times. The still periods of `rec` are found as `accelcal.still.find_still`
    finds them (with `window`, `threshold`, `min_duration`); the samples outside every
    period are *moving*.
    The recording is refused when

    * it is shorter than `window` or `min_duration` (nothing to check it with),
    * no still period is found,
    * more than 10 % of its samples are moving, or
    * two consecutive still periods differ in mean by more than 10 thresholds on an axis
      (the sensor was turned: a new pose; a slow drift splits a period into pieces that
      differ by about 2-4 thresholds).

    Otherwise, when more than `window` seconds are moving, an `AccelcalWarning` says how
    much and where. The messages name the still periods and the span to analyse instead,
    in s on the times given (`times`; by default from the start of the recording):
    ``start=... stop=...``. The warning carries a `Notice` of kind ``"motion"``
    whose `fix` is that span; its text writes it as the noise command's flags.

    Parameters
    ----------
    rec : Recording
        The samples to analyse, raw units.
    window, threshold, min_duration
        As in `accelcal.still.find_still` (s, raw units, s).
    times : (n,) array_like of float, s, optional
        Time of each sample for the messages, on the clock the caller shows times in (the
        recording's own seconds, as `accelcal still` prints them); default
        ``arange(n) / fs``.

    Returns
    -------
    StillPeriods
        The still periods found.

    Raises
    ------
    InsufficientDataError
        When the recording is refused (the message says why and which stretch to take).

    Examples
    --------
    >>> from accelcal.noise import check_still, simulate_rest
    >>> rec = simulate_rest(0.1, 100.0, rng=2)
    >>> len(check_still(rec))
    1
    """
    n = len(rec)
    t = np.arange(n) / rec.fs if times is None else np.asarray(times, dtype=float)
    span = _Span(t, rec.fs)
    if n / rec.fs < max(window, min_duration):
        raise InsufficientDataError(span.too_short(window, min_duration))
    periods = find_still(rec, window=window, threshold=threshold, min_duration=min_duration)
    if len(periods) == 0:
        raise InsufficientDataError(span.none_still(periods))
    moving = n - int(periods.n.sum())
    step = np.abs(np.diff(periods.mean, axis=0)).max(axis=1, initial=0.0)
    turned = np.flatnonzero(step > _TURN * periods.threshold)
    if moving > _MAX_MOVING * n or turned.size:
        raise InsufficientDataError(span.refusal(periods, moving / n, turned))
    if moving / rec.fs > window:
        warnings.warn(span.motion(periods, moving), AccelcalWarning, stacklevel=2)
    return periods


@dataclass(frozen=True, eq=False)
class _Span:
    """Sample indices to times (s, on the caller's clock), and the messages of `check_still`
    that name them."""

    t: np.ndarray
    fs: float

    def at(self, i: Any) -> float:
        """Time of sample `i`; one past the last sample for ``i == n``."""
        i = int(i)
        return float(self.t[i]) if i < len(self.t) else float(self.t[-1]) + 1.0 / self.fs

    def text(self, i: Any, j: Any) -> str:
        return f"{self.at(i):.2f}-{self.at(j):.2f} s"

    def too_short(self, window: float, min_duration: float) -> str:
        n = len(self.t)
        return (f"the span {self.text(0, n)} lasts {n / self.fs:.3g} s: too short to check "
                f"that the sensor is still ({window:g}-s windows, still periods of "
                f"{min_duration:g} s or more); give a longer span")

    def none_still(self, p: StillPeriods) -> str:
        return hinted(f"the span {self.text(0, len(self.t))} holds no still period "
                      f"(threshold {p.threshold:.3g} {raw_name(p.units)}): the sensor moves "
                      "throughout, and the Allan deviation needs it at rest; record it lying "
                      "still, or give ", Hint("threshold"), " (raw units) if it is this noisy "
                      "at rest")

    def refusal(self, p: StillPeriods, moving: float, turned: np.ndarray) -> str:
        """Why the span is not one still stretch (`moving`: the fraction not still;
        `turned`: the periods after which the sensor turns)."""
        why = [f"{len(p)} still periods cover only {100 * (1 - moving):.0f} % of it"
               ] if moving > _MAX_MOVING else []
        if turned.size:
            why.append(f"the sensor turns between the still periods ending at "
                       f"{self.at(p.stop[turned[0]]):.2f} s and starting at "
                       f"{self.at(p.start[turned[0] + 1]):.2f} s")
        return (f"the span {self.text(0, len(self.t))} is not one still stretch: "
                f"{' and '.join(why)}; the Allan deviation needs the sensor at rest throughout: "
                "analyse one still stretch, " + self.hint(p))

    def motion(self, p: StillPeriods, moving: int) -> Notice:
        """The warning that `moving` samples of a span otherwise still are not still."""
        n = len(self.t)
        text = (f"{moving / self.fs:.3g} s of the span {self.text(0, n)} "
                f"({100 * moving / n:.2g} %) is not still ({self.gaps(p)}): the readings "
                "include that motion; to leave it out analyse one still stretch, "
                + self.hint(p))
        return Notice(text, kind="motion", fix="analyse one still stretch, " + self.hint(p))

    def hint(self, p: StillPeriods) -> str:
        """``start=``/``stop=`` around the longest still period, and the next longest two."""
        order = np.argsort(-p.n, kind="stable")
        k = int(order[0])
        a = math.floor(self.at(p.start[k]) * 100) / 100
        b = math.ceil(self.at(p.stop[k]) * 100) / 100
        text = hinted("e.g. ", Hint("start", a, f"{a:.2f}"), " ",
                      Hint("stop", b, f"{b:.2f}"))
        if len(p) == 1:
            return text + " (the still period found)"
        others = ", ".join(self.text(p.start[o], p.stop[o]) for o in order[1:3])
        return text + f" (the longest of {len(p)} still periods; others: {others})"

    def gaps(self, p: StillPeriods) -> str:
        """The longest three moving stretches between and around the periods, in time order."""
        a = np.r_[0, p.stop]
        b = np.r_[p.start, len(self.t)]
        keep = np.flatnonzero(b > a)
        keep = np.sort(keep[np.argsort(a[keep] - b[keep], kind="stable")[:3]])
        more = "" if len(np.flatnonzero(b > a)) <= 3 else ", ..."
        return "at " + ", ".join(self.text(a[g], b[g]) for g in keep) + more
