"""The still detector on the two recordings of issue 23: hours at rest whose level wanders,
and a sensor turned by hand with short pauses.

Run on demand (not in CI):

    python benchmarks/bench_still.py [--rests 40] [--sessions 20]

* rests: 3 h at 100 Hz (`accelcal.noise.simulate_rest`), white noise 80-150 ug/sqrt(Hz)
  and rate random walk 15-30 ug/sqrt(s) drawn per rest, in g and as counts (1024 per g, an
  offset, rounded): the still periods found with the defaults, the share of the samples
  they hold, whether `check_still` (what `accelcal noise` runs) accepts the rest, and the
  detector's seconds.
* sessions: 110 poses held by hand for 0.5-1 s, turns of 1-2 s that start and end slowly
  (`simulate.lab_session`), tremor 1-4 mg, g or counts: `calibrate` with the defaults, its
  periods, its norm residual and its own held-out error, and the RMS norm error on 24
  poses of 4-8 s of the same sensor never seen by the fit beside the true calibration's
  (their noise floor).
"""

from __future__ import annotations

import argparse
import time
import warnings

import numpy as np

import accelcal
from accelcal import AccelcalWarning, Recording, simulate
from accelcal.noise import check_still, simulate_rest
from accelcal.still import find_still


def _rests(n: int) -> None:
    rng = np.random.default_rng(123)
    rows = []
    for seed in range(n):
        white, walk = rng.uniform(80e-6, 150e-6), rng.uniform(15e-6, 30e-6)
        rec = simulate_rest(3.0, 100.0, white=white, flicker=0.0, random_walk=walk,
                            up=("+x", "-x", "+y", "-y", "+z", "-z")[seed % 6], rng=seed)
        for units in ("g", "counts"):
            r = rec if units == "g" else Recording(
                np.round(rec.acc * 1024.0 + [3.0, -40.0, 25.0]), 100.0, "counts")
            t = time.perf_counter()
            p = find_still(r)
            seconds = time.perf_counter() - t
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", AccelcalWarning)
                try:
                    check_still(r)
                    accepted = True
                except accelcal.InsufficientDataError:
                    accepted = False
            rows.append((len(p), p.n.sum() / len(r), accepted, seconds))
    periods, share, accepted, seconds = (np.array(c) for c in zip(*rows, strict=True))
    print(f"rests: {len(rows)} of 3 h (g and counts, {n} seeds)")
    print(f"  one still period: {np.sum(periods == 1)} of {len(rows)}")
    print(f"  share of the samples in it: min {share.min():.6f}, mean {share.mean():.6f}; "
          f"whole: {np.sum(share == 1.0)} of {len(rows)}")
    print(f"  noise (check_still) accepts: {np.sum(accepted)} of {len(rows)}")
    print(f"  find_still seconds: median {np.median(seconds):.3f}, max {seconds.max():.3f}")


def _rms_mg(cal: accelcal.Calibration, periods: accelcal.StillPeriods) -> float:
    """RMS of | |f| - 1 g | over the periods' means, mg."""
    f = cal.apply(periods.mean)
    return float(np.sqrt(np.mean((np.linalg.norm(f, axis=1) - 1.0) ** 2)) * 1e3)


def _sessions(n: int) -> None:
    rows = []
    for seed in range(n):
        units, tremor = ("g", "counts")[seed % 2], (1.0, 2.0, 4.0)[seed % 3]
        sensor = simulate.random_sensor(units, rng=seed)
        sim = simulate.lab_session(sensor, n_poses=110, pose_seconds=(0.5, 1.0),
                                   move_seconds=(1.0, 2.0), tremor_mg=tremor, rng=seed)
        default = len(find_still(sim.recording))
        with warnings.catch_warnings(record=True) as seen:
            warnings.simplefilter("always")
            try:
                res = accelcal.calibrate(sim.recording)
            except accelcal.InsufficientDataError:
                rows.append((default, 0, np.nan, np.nan, np.nan, np.nan, False))
                continue
        said = any(getattr(w.message, "kind", "") == "windows_shortened" for w in seen)
        held = find_still(simulate.lab_session(sensor, n_poses=24, rng=100 + seed).recording)
        rows.append((default, len(res.still), res.diagnostics.rms_after_mg,
                     res.diagnostics.held_out_mg, _rms_mg(res.calibration, held),
                     _rms_mg(sim.truth, held), said))
    default, found, after, own, held, floor, said = (np.array(c, dtype=float)
                                                     for c in zip(*rows, strict=True))
    ok = found > 0
    print(f"sessions: {n} turned by hand, pauses of 0.5-1 s")
    print(f"  periods with the default windows: max {int(default.max())}")
    print(f"  calibrated with the defaults: {int(ok.sum())} of {n}, said so: "
          f"{int(said.sum())}; periods found: median {np.median(found[ok]):.0f}")
    print(f"  norm residual: median {np.nanmedian(after):.3f} mg; own held-out: median "
          f"{np.nanmedian(own):.3f} mg")
    print(f"  held-out poses: median {np.nanmedian(held):.3f} mg beside the truth's "
          f"{np.nanmedian(floor):.3f} mg (ratio median {np.nanmedian(held / floor):.2f}, "
          f"max {np.nanmax(held / floor):.2f})")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rests", type=int, default=40)
    ap.add_argument("--sessions", type=int, default=20)
    args = ap.parse_args()
    _rests(args.rests)
    _sessions(args.sessions)


if __name__ == "__main__":
    main()
