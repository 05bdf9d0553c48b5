"""The report's figures: pure functions, data in, `matplotlib.figure.Figure` out.

Nothing here saves, shows or touches pyplot (so no backend and no global state is
involved); `accelcal.report.html` renders the figures. matplotlib is an optional extra
(``pip install 'accelcal[plot]'``) and is imported inside the functions only.

The data preparation (`envelope`, `equal_area`, `time_scale`) needs numpy only.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from .._blocks import block_extremes
from .._errors import InputError
from ..recording import Recording, RecordingStream

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.figure import Figure

__all__ = [
    "MAX_POINTS",
    "SignalEnvelope",
    "allan_figure",
    "coverage_figure",
    "envelope",
    "equal_area",
    "gyro_moves_figure",
    "mag_dip_figure",
    "mag_residual_figure",
    "mag_sphere_figure",
    "norm_error_figure",
    "overview_envelope",
    "require_matplotlib",
    "signal_figure",
    "temperature_figure",
    "time_scale",
]

# points per plotted line of the signal (min/max envelope): the axes are about 1 000
# pixels wide, so that each column of pixels draws the extremes of two or more bins,
# as the whole signal would draw it (more points only slow the drawing)
MAX_POINTS = 5_000
_SCATTER_POINTS = 20_000  # points of a scatter of samples (a thinned selection)
_AXIS_COLOURS = ("#d62728", "#2ca02c", "#1f77b4")  # x red, y green, z blue
_STILL_COLOUR = "#f2c14e"
_FLAG_COLOUR = "#d62728"
_WIDTH = 11.0  # inches; rendered at 100 dpi -> 1100 px


def require_matplotlib() -> type[Figure]:
    """The `Figure` class; `InputError` with the install hint when matplotlib is missing."""
    try:
        from matplotlib.figure import Figure
    except ImportError:
        raise InputError("the report needs matplotlib: pip install 'accelcal[plot]'") from None
    return Figure


def _figure(figure_cls: type[Figure], height: float, *, left: float = 0.85,
            right: float = 0.25, bottom: float = 0.6, top: float = 0.4, wspace: float = 0.25,
            hspace: float = 0.3) -> Figure:
    """A figure `_WIDTH` by `height` inches with fixed margins, in inches (labels need the
    same room whatever the figure's size). Fixed margins instead of a layout engine: the
    constrained layout measures every label twice per figure, about half of the report's
    drawing time."""
    fig = figure_cls(figsize=(_WIDTH, height))
    fig.subplots_adjust(left=left / _WIDTH, right=1.0 - right / _WIDTH, bottom=bottom / height,
                        top=1.0 - top / height, wspace=wspace, hspace=hspace)
    return fig


# ---------------------------------------------------------------------------------------
# Data preparation (numpy only)
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class SignalEnvelope:
    """A recording shrunk for plotting: per block of samples, the minimum and maximum.

    Attributes
    ----------
    time : (b,) array, s
        Time of each block's first sample, relative to the recording's first sample.
    lo, hi : (b, c) arrays
        Per block and channel the smallest and largest value (equal for blocks of one).
    channels : tuple of str
        Names of the c channels (``x``, ``y``, ``z`` and the norm).
    t0 : float
        Time of the first sample in the recording's own time base (s; epoch seconds for
        device files).
    block : int
        Samples per block.
    norm_of : int
        Samples per value of the norm channel: 1 when it is the norm of every sample, more
        when it is the norm of each detector block's mean (`overview_envelope`).
    """

    time: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    channels: tuple[str, ...]
    t0: float
    block: int
    norm_of: int = 1

    def line(self, c: int) -> tuple[np.ndarray, np.ndarray]:
        """Channel `c` as one zig-zag line through every block's minimum and maximum
        (at most 2 b points; b points when the blocks hold one sample)."""
        if self.block == 1:
            return self.time, self.lo[:, c]
        t = np.repeat(self.time, 2)
        y = np.column_stack([self.lo[:, c], self.hi[:, c]]).ravel()
        return t, y


def envelope(
    recording: Recording | RecordingStream,
    *,
    norm: Callable[[Recording], np.ndarray] | None = None,
    max_points: int = MAX_POINTS,
) -> SignalEnvelope:
    """Shrink a recording to at most `max_points` points per channel (min/max per block).

    Parameters
    ----------
    recording : Recording or RecordingStream
        Read chunk by chunk; memory stays proportional to `max_points`.
    norm : callable, optional
        Maps a chunk (a `Recording` of n samples) to the (n,) values of the fourth channel
        (e.g. the norm of the calibrated signal). Default: the norm of the raw samples.
    max_points : int
        Upper bound of the points per plotted line.

    Examples
    --------
    >>> import numpy as np
    >>> from accelcal import Recording
    >>> rec = Recording(np.ones((100_000, 3)), fs=100.0, units="g")
    >>> env = envelope(rec, max_points=1000)
    >>> env.lo.shape, env.block, round(float(env.hi[0, 3]), 3)
    ((500, 4), 200, 1.732)
    """
    norm = norm or (lambda c: np.linalg.norm(np.asarray(c.acc, dtype=float), axis=1))
    chunks, n_total = _chunks_of(recording)
    if n_total is None:  # a stream of unknown length: count first (it restarts)
        n_total = sum(len(c) for c in chunks())
    if n_total == 0:
        raise InputError("the recording holds no samples: nothing to plot")
    block = max(1, -(-n_total // max(1, max_points // 2)))
    parts_t, parts_lo, parts_hi = [], [], []
    carry: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None  # acc, norm, time
    offset = 0
    fs = recording.fs
    for chunk in chunks():
        acc = np.asarray(chunk.acc)
        if acc.shape[0] == 0:
            continue
        t = (np.asarray(chunk.time, dtype=float) if chunk.time is not None
             else (offset + np.arange(len(acc))) / fs)
        offset += len(acc)
        v = np.asarray(norm(chunk), dtype=float)
        if carry is not None:  # complete the block begun in the chunk before
            fill = min(block - len(carry[0]), len(acc))
            carry = (np.concatenate([np.asarray(carry[0], float), acc[:fill]]),
                     np.concatenate([carry[1], v[:fill]]), np.concatenate([carry[2], t[:fill]]))
            acc, v, t = acc[fill:], v[fill:], t[fill:]
            if len(carry[0]) < block:
                continue
            _reduce(*carry, block, parts_t, parts_lo, parts_hi)
            carry = None
        whole = (len(acc) // block) * block
        if whole:
            _reduce(acc[:whole], v[:whole], t[:whole], block, parts_t, parts_lo, parts_hi)
        if whole < len(acc):
            carry = (acc[whole:], v[whole:], t[whole:])
    if carry is not None:
        _reduce(*carry, len(carry[0]), parts_t, parts_lo, parts_hi)
    time = np.concatenate(parts_t)
    t0 = float(time[0])
    return SignalEnvelope(time - t0, np.concatenate(parts_lo), np.concatenate(parts_hi),
                          ("x", "y", "z", "norm"), t0, block)


def overview_envelope(overview: Any, calibration: Any) -> SignalEnvelope:
    """The envelope of a recording from the detector's pass (`accelcal._overview`), with
    no sample read again: the raw axes' minimum and maximum per bin of whole detector
    blocks (exactly those of the samples, as `envelope` gives them for bins of that
    size), and the calibrated norm of each block's mean, its minimum and maximum per bin
    (a block's mean smooths the moves within it: ``norm_of`` says over how many samples).

    Parameters
    ----------
    overview : accelcal._overview.Overview
        Of the pass that found the still periods (finished).
    calibration : Calibration
        Applied to the block means (at their mean temperatures; the calibration's own
        reference temperature where a block has none).
    """
    lo, hi, t = overview.bins()
    if not len(t):
        raise InputError("the recording holds no samples: nothing to plot")
    means = np.asarray(overview.means(), dtype=np.float64)
    temp = None
    if calibration.temperature is not None:
        temp = np.asarray(overview.temperatures(), dtype=np.float64)
        temp = np.where(np.isfinite(temp), temp, calibration.temperature.t0)
    f = calibration.apply(means, temp)
    norm = np.sqrt(np.einsum("ij,ij->i", f, f))
    at = np.arange(0, len(norm), overview.per_bin)[:len(t)]
    lo4 = np.column_stack([lo, np.fmin.reduceat(norm, at)])
    hi4 = np.column_stack([hi, np.fmax.reduceat(norm, at)])
    t0 = float(t[0])
    return SignalEnvelope(t - t0, lo4, hi4, ("x", "y", "z", "norm"), t0,
                          overview.per_bin * overview.size, norm_of=overview.size)


def _chunks_of(rec: Recording | RecordingStream) -> tuple[Callable[[], Iterable[Recording]],
                                                          int | None]:
    if isinstance(rec, Recording):
        return (lambda: rec.chunks(1_000_000)), len(rec)
    if isinstance(rec, RecordingStream):
        return (lambda: iter(rec)), rec.n_samples
    raise InputError(f"`recording` must be a Recording or RecordingStream, got "
                     f"{type(rec).__name__}")


def _reduce(acc, norm, t, block, out_t, out_lo, out_hi) -> None:
    """The extremes of whole blocks of `block` samples: the axes' by the block kernel
    (`accelcal._blocks.block_extremes`), the norm's by numpy."""
    lo, hi = block_extremes(acc, block)
    v = norm.reshape(-1, block)
    out_t.append(t[::block])
    out_lo.append(np.column_stack([lo, v.min(axis=1)]))
    out_hi.append(np.column_stack([hi, v.max(axis=1)]))


def time_scale(span_s: float) -> tuple[float, str]:
    """Divisor and unit name for a time axis spanning `span_s` seconds.

    >>> time_scale(90.0), time_scale(4000.0), time_scale(3 * 86400.0)
    ((1.0, 's'), (60.0, 'min'), (3600.0, 'h'))
    """
    if span_s <= 600.0:
        return 1.0, "s"
    if span_s <= 6 * 3600.0:
        return 60.0, "min"
    return 3600.0, "h"


def equal_area(u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Lambert azimuthal equal-area coordinates of unit vectors, one hemisphere each.

    Parameters
    ----------
    u : (k, 3) array
        Unit vectors (sensor frame).

    Returns
    -------
    px, py : (k,) arrays
        Position in the disc of radius 1 (the equator) of the vector's own hemisphere,
        centred on +z for ``z >= 0`` and on -z otherwise; x to the right and y up in both.
    upper : (k,) bool array
        True for the hemisphere ``z >= 0``.

    Examples
    --------
    >>> import numpy as np
    >>> px, py, up = equal_area(np.array([[0, 0, 1.0], [1.0, 0, 0], [0, 0.6, -0.8]]))
    >>> np.round(px, 3).tolist(), np.round(py, 3).tolist(), up.tolist()
    ([0.0, 1.0, 0.0], [0.0, 0.0, 0.447], [True, True, False])
    """
    u = np.asarray(u, dtype=float)
    upper = u[:, 2] >= 0
    cos_pole = np.abs(u[:, 2])
    r = np.sqrt(np.maximum(1.0 - cos_pole, 0.0))  # 2 sin(theta/2) / sqrt(2)
    h = np.hypot(u[:, 0], u[:, 1])
    safe = np.where(h > 0, h, 1.0)
    return r * u[:, 0] / safe, r * u[:, 1] / safe, upper


# ---------------------------------------------------------------------------------------
# Figures
# ---------------------------------------------------------------------------------------
def signal_figure(
    env: SignalEnvelope | None,
    spans: np.ndarray,
    *,
    raw_units: str,
    norm_label: str,
    flagged: np.ndarray | None = None,
    period_norm: np.ndarray | None = None,
) -> Figure:
    """The recording over time with its still periods shaded.

    Parameters
    ----------
    env : SignalEnvelope or None
        From `envelope`. Without it (no recording at hand) the figure shows each period's
        mean norm (`period_norm`) as a bar at its place in time.
    spans : (k, 2) array, s
        Start and stop of each still period, relative to the recording's first sample.
    raw_units : str
        Units of the three axes.
    norm_label : str
        Label of the norm channel (e.g. "|f| calibrated (g)").
    flagged : (k,) bool array, optional
        Periods to mark (outliers of the fit), drawn in red.
    period_norm : (k,) array, optional
        The mean norm of each period (used when `env` is None).
    """
    figure_cls = require_matplotlib()
    spans = np.asarray(spans, dtype=float).reshape(-1, 2)
    span_s = float(env.time[-1]) if env is not None and len(env.time) else 0.0
    span_s = max(span_s, float(spans[:, 1].max()) if len(spans) else 0.0, 1e-9)
    div, unit = time_scale(span_s)
    fig = _figure(figure_cls, 5.6, hspace=0.08)
    if env is None:
        ax = fig.add_subplot(1, 1, 1)
        _shade(ax, spans / div, flagged)
        if period_norm is not None and len(spans):
            ax.hlines(period_norm, spans[:, 0] / div, spans[:, 1] / div, color="k", lw=2.5)
        ax.set_ylabel(norm_label)
        ax.set_title("Still periods (no recording given: mean norm of each period)",
                     loc="left", fontsize=11)
        ax.set_xlabel(f"time ({unit})")
        ax.grid(alpha=0.3)
        return fig
    top, bottom = fig.subplots(2, 1, sharex=True, height_ratios=(3, 2))
    for c, (name, col) in enumerate(zip("xyz", _AXIS_COLOURS, strict=True)):
        t, y = env.line(c)
        top.plot(t / div, y, color=col, lw=0.6, label=name)
    t, y = env.line(3)
    bottom.plot(t / div, y, color="k", lw=0.6)
    for ax in (top, bottom):
        _shade(ax, spans / div, flagged)
        ax.grid(alpha=0.3)
        ax.margins(x=0.005)
    top.set_ylabel(f"raw ({raw_units})")
    top.legend(loc="upper right", ncol=3, fontsize=9, framealpha=0.9)
    thin = f"; min/max per {env.block} samples" if env.block > 1 else ""
    if env.norm_of > 1:
        thin += f"; the norm of each mean of {env.norm_of} samples"
    top.set_title(f"Signal and the {len(spans)} still periods (shaded{thin})",
                  loc="left", fontsize=11)
    bottom.set_ylabel(norm_label)
    bottom.set_xlabel(f"time since the first sample ({unit})")
    return fig


def _shade(ax: Any, spans: np.ndarray, flagged: np.ndarray | None) -> None:
    if not len(spans):
        return
    flag = np.zeros(len(spans), bool) if flagged is None else np.asarray(flagged, bool)
    for mask, colour, alpha in ((~flag, _STILL_COLOUR, 0.45), (flag, _FLAG_COLOUR, 0.35)):
        if np.any(mask):
            bars = [(a, max(b - a, 0.0)) for a, b in spans[mask]]
            ax.broken_barh(bars, (0, 1), transform=ax.get_xaxis_transform(),
                           facecolor=colour, alpha=alpha, edgecolor="none", zorder=0)


def coverage_figure(
    directions: np.ndarray,
    values: np.ndarray | None = None,
    *,
    label: str = "norm error (mg)",
    flagged: np.ndarray | None = None,
    suggested: np.ndarray | None = None,
) -> Figure:
    """Directions of the still periods on the sphere: two equal-area hemispheres.

    Parameters
    ----------
    directions : (k, 3) array
        Direction of "up" (the mean specific force) in the sensor frame, any length.
    values : (k,) array, optional
        Colour of each point (e.g. the norm error after calibration, mg), on a diverging
        scale symmetric about 0. Without it the points are drawn in one colour.
    label : str
        Colour-bar label.
    flagged : (k,) bool array, optional
        Periods drawn as crosses (outliers of the fit).
    suggested : (s, 3) array, optional
        Poses to take next (directions, any length), drawn as numbered stars in the order
        given, with a legend.
    """
    figure_cls = require_matplotlib()
    from matplotlib.colors import Normalize

    d = np.asarray(directions, dtype=float).reshape(-1, 3)
    n = np.linalg.norm(d, axis=1)
    u = d / np.where(n > 0, n, 1.0)[:, None]
    px, py, upper = equal_area(u)
    flag = np.zeros(len(u), bool) if flagged is None else np.asarray(flagged, bool)
    fig = _figure(figure_cls, 5.4, left=0.3, right=0.3, bottom=0.2, wspace=0.08)
    axes = fig.subplots(1, 2)
    norm = None
    if values is not None and len(u):
        vals = np.asarray(values, dtype=float)
        lim = float(np.nanpercentile(np.abs(vals), 98)) if np.any(np.isfinite(vals)) else 1.0
        norm = Normalize(-(lim or 1.0), lim or 1.0)
    mappable = None
    for ax, hemi, title in ((axes[0], upper, "upper hemisphere: +z up (seen from above)"),
                            (axes[1], ~upper, "lower hemisphere: -z up (seen from above)")):
        _hemisphere_grid(ax, "+z" if ax is axes[0] else "-z")
        for mask, marker in ((hemi & ~flag, "o"), (hemi & flag, "X")):
            if not np.any(mask):
                continue
            kw: dict[str, Any] = {"s": 70, "marker": marker, "edgecolors": "k",
                                  "linewidths": 0.6, "zorder": 3}
            if norm is not None:
                mappable = ax.scatter(px[mask], py[mask], c=np.asarray(values)[mask],
                                      cmap="coolwarm", norm=norm, **kw)
            else:
                ax.scatter(px[mask], py[mask], color="#1f77b4", **kw)
        ax.set_title(f"{title}: {int(np.sum(hemi))} periods", fontsize=10)
    if suggested is not None and len(np.atleast_2d(suggested)):
        _mark_suggested(axes, np.atleast_2d(np.asarray(suggested, dtype=float)))
    if mappable is not None:
        fig.colorbar(mappable, ax=list(axes), shrink=0.85, label=label)
    return fig


_NEXT_COLOUR = "#8e24aa"


def _mark_suggested(axes: Any, d: np.ndarray) -> None:
    """Numbered stars at the suggested directions, on their hemisphere, and a legend."""
    from matplotlib.lines import Line2D

    u = d / np.linalg.norm(d, axis=1, keepdims=True)
    px, py, upper = equal_area(u)
    for k, (x, y, up) in enumerate(zip(px, py, upper, strict=True), start=1):
        ax = axes[0] if up else axes[1]
        ax.scatter([x], [y], s=320, marker="*", color=_NEXT_COLOUR, edgecolors="k",
                   linewidths=0.8, zorder=5)
        ax.annotate(str(k), (x, y), xytext=(7, 7), textcoords="offset points",
                    fontsize=11, fontweight="bold", color=_NEXT_COLOUR, zorder=6)
    handle = Line2D([], [], ls="none", marker="*", ms=15, color=_NEXT_COLOUR, mec="k",
                    label=f"next pose{'s' if len(u) > 1 else ''} (1 = first to take)")
    axes[1].legend(handles=[handle], loc="lower right", fontsize=9, framealpha=0.9,
                   bbox_to_anchor=(1.0, -0.04))


def _hemisphere_grid(ax: Any, centre: str) -> None:
    t = np.linspace(0, 2 * np.pi, 361)
    for deg in (30, 60, 90):  # rings at 30/60/90 degrees from the pole (equal-area radius)
        r = np.sqrt(1 - np.cos(np.deg2rad(deg)))
        ax.plot(r * np.cos(t), r * np.sin(t), color="0.55" if deg == 90 else "0.85",
                lw=1.2 if deg == 90 else 0.8, zorder=1)
        if deg < 90:
            ax.text(r * np.cos(np.deg2rad(60)), r * np.sin(np.deg2rad(60)), f"{deg}°",
                    fontsize=8, color="0.5", ha="left", va="bottom")
    for ang in range(0, 360, 45):
        a = np.deg2rad(ang)
        ax.plot([0, np.cos(a)], [0, np.sin(a)], color="0.88", lw=0.8, zorder=1)
    for (x, y), name in zip(((1.1, 0), (-1.1, 0), (0, 1.1), (0, -1.1)),
                            ("+x", "-x", "+y", "-y"), strict=True):
        ax.text(x, y, name, ha="center", va="center", fontsize=11, fontweight="bold")
    ax.text(0.03, 0.03, centre, fontsize=10, color="0.35", ha="left", va="bottom")
    ax.set_xlim(-1.22, 1.22)
    ax.set_ylim(-1.22, 1.22)
    ax.set_aspect("equal")
    ax.set_axis_off()


def norm_error_figure(
    t_mid: np.ndarray,
    after_mg: np.ndarray,
    before_mg: np.ndarray | None = None,
    *,
    flagged: np.ndarray | None = None,
    rms_mg: tuple[float, float] | None = None,
) -> Figure:
    """The norm error |f| - g of every still period, before and after calibration.

    One row per state (before, when known; after): a histogram and the error against
    time. The rows have their own scales (before is typically 100 times larger).

    Parameters
    ----------
    t_mid : (k,) array, s
        Middle of each period, relative to the first sample.
    after_mg, before_mg : (k,) arrays, mg
    flagged : (k,) bool array, optional
        Outliers of the fit, drawn as red crosses.
    rms_mg : (before, after), optional
        The fit's weighted RMS values for the titles (default: the plain RMS of the data).
    """
    figure_cls = require_matplotlib()
    rows = ([("before calibration", np.asarray(before_mg, float), "#7f7f7f")]
            if before_mg is not None else [])
    rows.append(("after calibration", np.asarray(after_mg, float), "#1f77b4"))
    t = np.asarray(t_mid, dtype=float)
    div, unit = time_scale(float(t.max()) if len(t) else 1.0)
    flag = np.zeros(len(t), bool) if flagged is None else np.asarray(flagged, bool)
    fig = _figure(figure_cls, 2.9 * len(rows) + 0.4, wspace=0.22, hspace=0.55)
    grid = fig.subplots(len(rows), 2, squeeze=False, width_ratios=(1, 2))
    given = list(rms_mg)[-len(rows):] if rms_mg is not None else [None] * len(rows)
    for (name, err, colour), (hist_ax, time_ax), rms in zip(rows, grid, given, strict=True):
        ok = np.isfinite(err)
        kind = "weighted RMS"
        if rms is None or not np.isfinite(rms):
            rms = float(np.sqrt(np.mean(err[ok] ** 2))) if np.any(ok) else float("nan")
            kind = "RMS"
        hist_ax.hist(err[ok], bins=max(5, min(40, int(np.sqrt(ok.sum())) * 2)),
                     color=colour, edgecolor="white")
        hist_ax.axvline(0, color="k", lw=0.8)
        hist_ax.set_xlabel("|f| − g (mg)")
        hist_ax.set_ylabel("periods")
        hist_ax.set_title(f"{name}: {kind} {rms:.3g} mg", loc="left", fontsize=10)
        time_ax.axhline(0, color="k", lw=0.8)
        time_ax.scatter(t[~flag] / div, err[~flag], s=18, color=colour, zorder=3)
        if np.any(flag):
            time_ax.scatter(t[flag] / div, err[flag], s=40, marker="X", color=_FLAG_COLOUR,
                            zorder=4, label="outlier (> 3 σ)")
            time_ax.legend(loc="upper right", fontsize=9)
        time_ax.set_xlabel(f"time since the first sample ({unit})")
        time_ax.set_ylabel("|f| − g (mg)")
        time_ax.set_title(f"{name}, per period against time", loc="left", fontsize=10)
        for ax in (hist_ax, time_ax):
            ax.grid(alpha=0.3)
    return fig


def allan_figure(noise: Mapping[str, Any]) -> Figure:
    """Allan deviation per axis with its confidence band and the IEEE Std 952 lines.

    Parameters
    ----------
    noise : mapping
        ``{"units": ..., "axes": {name: {"tau", "adev", "adev_low", "adev_high",
        "noise_density", "bias_instability", "random_walk"}}}`` (the ``to_dict()`` of an
        `accelcal.noise` report); readings may be None.
    """
    figure_cls = require_matplotlib()
    units = str(noise.get("units", ""))
    fig = _figure(figure_cls, 4.8)
    ax = fig.add_subplot(1, 1, 1)
    colours = dict(zip("xyz", _AXIS_COLOURS, strict=True))
    for k, (name, entry) in enumerate(dict(noise.get("axes", {})).items()):
        col = colours.get(name, f"C{k}")
        tau = np.asarray(entry.get("tau", []), dtype=float)
        adev = np.asarray(entry.get("adev", []), dtype=float)
        ok = np.isfinite(tau) & np.isfinite(adev) & (tau > 0) & (adev > 0)
        if not np.any(ok):
            continue
        ax.loglog(tau[ok], adev[ok], "o-", ms=3, lw=1.4, color=col, label=f"{name}")
        lo, hi = entry.get("adev_low"), entry.get("adev_high")
        if lo is not None and hi is not None and len(lo) == len(tau) == len(hi):
            lo_a, hi_a = np.asarray(lo, float), np.asarray(hi, float)
            band = ok & np.isfinite(lo_a) & np.isfinite(hi_a) & (lo_a > 0)
            ax.fill_between(tau[band], lo_a[band], hi_a[band], color=col, alpha=0.15, lw=0)
        span = tau[ok]
        nd, k_rw = entry.get("noise_density"), entry.get("random_walk")
        if _positive(nd):
            ax.loglog(span, nd / np.sqrt(span), ":", color=col, lw=1)  # N / sqrt(tau)
        if _positive(k_rw):
            ax.loglog(span, k_rw * np.sqrt(span / 3.0), "--", color=col, lw=1)  # K sqrt(tau/3)
        bi, bi_tau = entry.get("bias_instability"), entry.get("bias_instability_tau")
        if _positive(bi) and _positive(bi_tau):
            ax.plot([bi_tau], [0.664 * bi], marker="v", ms=9, color=col, mec="k")
    ax.set_xlabel("cluster time τ (s)")
    ax.set_ylabel(f"Allan deviation ({units})")
    ax.set_title("Allan deviation (band: confidence interval; dotted: white noise N/√τ, "
                 "dashed: random walk K√(τ/3), ▼: bias-instability minimum)",
                 loc="left", fontsize=10)
    ax.grid(True, which="both", alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(title="axis", fontsize=9)
    return fig


def _positive(x: Any) -> bool:
    return isinstance(x, (int, float)) and np.isfinite(x) and x > 0


def temperature_figure(
    temperature: np.ndarray,
    after_mg: np.ndarray,
    before_mg: np.ndarray | None = None,
) -> Figure:
    """Norm error of each still period against its mean temperature.

    A flat cloud after calibration means the temperature terms took the drift out.

    Parameters
    ----------
    temperature : (k,) array, degC
    after_mg, before_mg : (k,) arrays, mg
    """
    figure_cls = require_matplotlib()
    temp = np.asarray(temperature, dtype=float)
    rows = [("before calibration", before_mg, "#7f7f7f")] if before_mg is not None else []
    rows.append(("after calibration (with temperature terms)", after_mg, "#1f77b4"))
    fig = _figure(figure_cls, 3.6, wspace=0.22)
    axes = fig.subplots(1, len(rows), squeeze=False)[0]
    for ax, (name, err, colour) in zip(axes, rows, strict=True):
        e = np.asarray(err, dtype=float)
        ax.axhline(0, color="k", lw=0.8)
        ax.scatter(temp, e, s=22, color=colour, zorder=3)
        ok = np.isfinite(temp) & np.isfinite(e)
        if ok.sum() >= 3 and np.ptp(temp[ok]) > 0:
            slope, icpt = np.polyfit(temp[ok], e[ok], 1)
            ts = np.array([temp[ok].min(), temp[ok].max()])
            ax.plot(ts, icpt + slope * ts, "--", color="k", lw=1,
                    label=f"trend {round(slope, 3) + 0.0:+.3f} mg/°C")
            ax.legend(loc="upper right", fontsize=9)
        ax.set_xlabel("mean temperature of the period (°C)")
        ax.set_ylabel("|f| − g (mg)")
        ax.set_title(name, loc="left", fontsize=10)
        ax.grid(alpha=0.3)
    return fig


def gyro_moves_figure(
    residual_deg: np.ndarray,
    turned_deg: np.ndarray,
    *,
    rms_deg: float | None = None,
    kind: str = "move",
) -> Figure:
    """The gyroscope fit per move: its residual angle, and the turning about each axis.

    Parameters
    ----------
    residual_deg : (m,) array, degrees
        Per move (or turn) the residual angle of the gyroscope fit.
    turned_deg : (3,) array, degrees
        Angle turned about the calibrated x, y and z axes over all moves.
    rms_deg : float, optional
        The fit's RMS, drawn as a line (default: the RMS of `residual_deg`).
    kind : str
        What one residual belongs to ("move", or "turn" for the Ferraris protocol).
    """
    figure_cls = require_matplotlib()
    res = np.asarray(residual_deg, dtype=float).ravel()
    turned = np.asarray(turned_deg, dtype=float).ravel()
    ok = np.isfinite(res)
    if rms_deg is None or not np.isfinite(rms_deg):
        rms_deg = float(np.sqrt(np.mean(res[ok] ** 2))) if np.any(ok) else float("nan")
    fig = _figure(figure_cls, 3.8, wspace=0.22)
    left, right = fig.subplots(1, 2, width_ratios=(3, 1))
    idx = np.arange(1, len(res) + 1)
    left.vlines(idx, 0, res, color="#1f77b4", lw=1.5, zorder=2)
    left.scatter(idx, res, s=24, color="#1f77b4", zorder=3)
    if np.isfinite(rms_deg):
        left.axhline(rms_deg, color="k", ls="--", lw=1, label=f"RMS {rms_deg:.3g}°")
        left.legend(loc="upper right", fontsize=9)
    left.set_xlabel(f"{kind} (in time order)")
    left.set_ylabel("residual angle (°)")
    left.set_title(f"Gyroscope fit: residual angle of each of the {len(res)} {kind}s",
                   loc="left", fontsize=10)
    left.set_ylim(bottom=0)
    from matplotlib.ticker import MaxNLocator

    left.xaxis.set_major_locator(MaxNLocator(integer=True))
    left.grid(alpha=0.3)
    right.bar(list("xyz")[:len(turned)], turned, color=list(_AXIS_COLOURS)[:len(turned)])
    right.set_ylabel("turned (°)")
    right.set_title("turned about each axis", loc="left", fontsize=10)
    right.grid(alpha=0.3, axis="y")
    return fig


# ---------------------------------------------------------------------------------------
# The magnetometer
# ---------------------------------------------------------------------------------------
_COVERED_COLOUR = "#a5d6a7"
_MAX_DOTS = 3000  # samples drawn on the sphere (evenly thinned)


def _thin(n: int, most: int) -> np.ndarray:
    """Indices of at most `most` of `n` samples, evenly spaced."""
    return np.arange(n) if n <= most else np.linspace(0, n - 1, most).astype(np.int64)


def _sections_drawn(ax: Any, covered: np.ndarray, lower: bool) -> None:
    """The 50 equal-area sections of one hemisphere (`accelcal.mag.section_of`'s cap, ring
    of 15 and ring of 34) in its equal-area disc, the covered ones filled."""
    from matplotlib.patches import Circle, Wedge

    # the rings' edges in the disc: sin(latitude) 1 - 2/100 and 1 - 32/100 (equal areas)
    r_cap, r_mid = float(np.sqrt(2.0 / 100.0)), float(np.sqrt(32.0 / 100.0))
    edge = {"edgecolor": "0.6", "lw": 0.7, "zorder": 1}
    cap, ring15, ring34 = (99, 84, 50) if lower else (0, 1, 16)
    ax.add_patch(Circle((0, 0), r_cap, facecolor=_COVERED_COLOUR if covered[cap] else "white",
                        **edge))
    for first, n, outer, inner in ((ring15, 15, r_mid, r_cap), (ring34, 34, 1.0, r_mid)):
        step = 360.0 / n
        for k in range(n):  # longitude from -x (180 degrees) round through -y
            a = 180.0 + k * step
            ax.add_patch(Wedge((0, 0), outer, a, a + step, width=outer - inner,
                               facecolor=_COVERED_COLOUR if covered[first + k] else "white",
                               **edge))


def mag_sphere_figure(
    rows: Sequence[tuple[str, np.ndarray, np.ndarray]],
    *,
    min_per_section: int = 3,
) -> Figure:
    """The magnetometer's samples on the sphere, one row of two equal-area hemispheres per
    state (before and after calibration), over the 100 equal-area sections of
    `accelcal.mag.coverage_of`, those covered filled.

    Parameters
    ----------
    rows : sequence of (title, directions, counts)
        Per row: its title, the samples' directions ((n, 3), any length; at most
        3000 are drawn) and the samples per section ((100,) int).
    min_per_section : int
        Samples that make a section covered.
    """
    figure_cls = require_matplotlib()
    fig = _figure(figure_cls, 5.1 * len(rows), left=0.3, right=0.3, bottom=0.2, top=0.7,
                  wspace=0.08, hspace=0.3)
    grid = fig.subplots(len(rows), 2, squeeze=False)
    for (title, directions, counts), axes in zip(rows, grid, strict=True):
        d = np.asarray(directions, dtype=float).reshape(-1, 3)
        d = d[_thin(len(d), _MAX_DOTS)]
        n = np.linalg.norm(d, axis=1)
        u = d / np.where(n > 0, n, 1.0)[:, None]
        px, py, upper = equal_area(u)
        covered = np.asarray(counts) >= min_per_section
        for ax, hemi, lower in ((axes[0], upper, False), (axes[1], ~upper, True)):
            _sections_drawn(ax, covered, lower)
            _hemisphere_grid(ax, "-z" if lower else "+z")
            ax.scatter(px[hemi], py[hemi], s=3, color="#1f4e9c", alpha=0.5, lw=0,
                       zorder=3)
            half = covered[50:] if lower else covered[:50]
            ax.set_title(f"{'-z' if lower else '+z'} hemisphere (seen from above): "
                         f"{int(half.sum())} of 50 sections", fontsize=10)
        top = axes[0].get_position().y1 + 0.36 / fig.get_figheight()  # above the titles
        fig.text(0.3 / _WIDTH, top, f"{title}: {int(covered.sum())} of {len(covered)} "
                                    "sections covered (filled)", fontsize=11, ha="left",
                 va="bottom")
    return fig


def mag_residual_figure(
    t: np.ndarray | None,
    after_pct: np.ndarray,
    before_pct: np.ndarray | None = None,
    *,
    flagged: np.ndarray | None = None,
    rms_pct: tuple[float, float] | None = None,
) -> Figure:
    """The magnetometer's |m| residual against time, in percent of the field: before
    calibration (the raw norm about its mean) and after (|m| about the field).

    Parameters
    ----------
    t : (n,) array, s, or None
        Each sample's time since the first (None: the samples are numbered).
    after_pct, before_pct : (n,) arrays, %
    flagged : (n,) bool array, optional
        Interference (samples far off the field), drawn in red.
    rms_pct : (before, after), optional
        The RMS values for the titles (default: the RMS of the data shown).
    """
    figure_cls = require_matplotlib()
    rows = ([("before calibration: |raw| about its mean", np.asarray(before_pct, float),
              "#7f7f7f")] if before_pct is not None else [])
    rows.append(("after calibration: |m| about the field", np.asarray(after_pct, float),
                 "#1f77b4"))
    n = len(rows[-1][1])
    if t is None:
        x, label = np.arange(n, dtype=float), "sample"
    else:
        tt = np.asarray(t, dtype=float)
        div, unit = time_scale(float(tt.max()) if n else 1.0)
        x, label = tt / div, f"time since the first sample ({unit})"
    flag = np.zeros(n, bool) if flagged is None else np.asarray(flagged, bool)
    pick = _thin(n, _SCATTER_POINTS)
    fig = _figure(figure_cls, 2.5 * len(rows) + 0.5, hspace=0.45)
    axes = fig.subplots(len(rows), 1, squeeze=False, sharex=True)[:, 0]
    given = list(rms_pct)[-len(rows):] if rms_pct is not None else [None] * len(rows)
    for (name, err, colour), ax, rms in zip(rows, axes, given, strict=True):
        ok = np.isfinite(err) & ~flag
        if rms is None or not np.isfinite(rms):
            rms = float(np.sqrt(np.mean(err[ok] ** 2))) if np.any(ok) else float("nan")
        keep = pick[~flag[pick]]
        ax.axhline(0, color="k", lw=0.8)
        ax.scatter(x[keep], err[keep], s=3, color=colour, lw=0, zorder=3)
        bad = np.flatnonzero(flag)
        if len(bad) and colour != "#7f7f7f":
            ax.scatter(x[bad], err[bad], s=14, marker="x", color=_FLAG_COLOUR, zorder=4,
                       label=f"interference ({len(bad)} samples)")
            ax.legend(loc="lower right", fontsize=9)
        ax.set_ylabel("% of the field")
        ax.set_title(f"{name}: RMS {rms:.3g} %", loc="left", fontsize=10)
        ax.grid(alpha=0.3)
        ax.margins(x=0.005)
    axes[-1].set_xlabel(label)
    return fig


def mag_dip_figure(
    t_mid: np.ndarray,
    dip_deg: np.ndarray,
    fitted_deg: float,
    sigma_deg: float,
) -> Figure:
    """The dip (the angle of the field below the horizontal) in every still period, and
    the fitted one with its 1-sigma band.

    Parameters
    ----------
    t_mid : (k,) array, s
        Middle of each still period, since the first sample.
    dip_deg : (k,) array, degrees
    fitted_deg, sigma_deg : float
        The fitted dip and its 1-sigma, degrees.
    """
    figure_cls = require_matplotlib()
    t = np.asarray(t_mid, dtype=float)
    d = np.asarray(dip_deg, dtype=float)
    div, unit = time_scale(float(t.max()) if len(t) else 1.0)
    fig = _figure(figure_cls, 3.4)
    ax = fig.add_subplot(1, 1, 1)
    lo, hi = (float(t.min()) / div, float(t.max()) / div) if len(t) else (0.0, 1.0)
    ax.axhspan(fitted_deg - sigma_deg, fitted_deg + sigma_deg, color="#1f77b4", alpha=0.2,
               lw=0)
    ax.axhline(fitted_deg, color="#1f77b4", lw=1.2,
               label=f"fitted {fitted_deg:.2f}° ± {sigma_deg:.2g}° (1 σ)")
    ax.scatter(t / div, d, s=24, color="#1f77b4", edgecolors="k", linewidths=0.5, zorder=3)
    ax.set_xlim(lo - 0.02 * (hi - lo + 1e-9), hi + 0.02 * (hi - lo + 1e-9))
    ax.set_xlabel(f"time since the first sample ({unit})")
    ax.set_ylabel("dip (°)")
    rms = float(np.sqrt(np.mean((d - fitted_deg) ** 2))) if len(d) else float("nan")
    ax.set_title(f"Dip of the field in each of the {len(d)} still periods "
                 f"(RMS about the fit {rms:.2g}°)", loc="left", fontsize=10)
    ax.legend(loc="upper right", fontsize=9)
    ax.grid(alpha=0.3)
    return fig
