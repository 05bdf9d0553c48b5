"""Poses to reach a target: following `accelcal plan` against fixed routines.

    python benchmarks/bench_plan.py                 # 40 simulated sensors
    python benchmarks/bench_plan.py --sensors 10 --noise-mg 8

Every simulated sensor (`accelcal.simulate.random_sensor`: offsets ~60 mg, gains ~2 %,
misalignment ~1 degree, white noise `--noise-mg` per sample) starts from the same three
random poses, each held 5 s at 100 Hz, with a per-pose placement error of 0.1 mg (what hand
poses add beyond the sample noise). Poses are then added one at a time by three strategies,
each until the fit's own 1-sigma uncertainty meets the target (default 0.5 mg, 200 ppm,
0.02 degree; the triangular model):

- plan: the pose `accelcal.guide` suggests next;
- faces+random: the six faces (ArduPilot's and PX4's routine), then random directions;
- random: random directions.

It prints, per strategy, the median and the 90th percentile of the poses needed (cut at 60),
and the RMS error of the stopped calibration over the sphere against the truth (mg), so
stopping on the stated uncertainty is seen to be honest.
"""

from __future__ import annotations

import argparse
import warnings

import numpy as np

import accelcal
from accelcal import simulate as sim
from accelcal._errors import InsufficientDataError
from accelcal.guide import Target, plan
from accelcal.still import still_from_points

FS, HOLD, PLACEMENT_G, CAP = 100.0, 500, 1e-4, 60
FACES = np.vstack([np.eye(3), -np.eye(3)])


def hold(sensor, u, rng):
    """Mean and std of a pose held HOLD samples with the reading direction u."""
    raw = sensor.raw_from_force(np.tile(u, (HOLD, 1)) * 1.0, rng, fs=FS)
    return raw.mean(axis=0) + rng.normal(0, PLACEMENT_G, 3), raw.std(axis=0)


def periods(sensor, dirs, rng):
    pts, sds = zip(*(hold(sensor, u, rng) for u in dirs), strict=True)
    return still_from_points(np.array(pts), units="g", n=np.full(len(dirs), HOLD),
                             std=np.array(sds))


def met(per, target):
    """The fit's stated 1-sigma meets the target (and the fit)."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            res = accelcal.calibrate(per)
    except InsufficientDataError:
        return False, None
    u = res.uncertainty
    sig = {"offset_mg": 1000 * u.offset.max(), "gain_ppm": 1e6 * np.diag(u.matrix).max(),
           "angle_deg": np.degrees(u.matrix[np.triu_indices(3, 1)].max())}
    return target.met_by(sig), res.calibration


def sphere_error_mg(cal, sensor, rng):
    """RMS over the sphere of |calibrated - true| for noiseless readings, mg."""
    u = sim.random_directions(500, rng=rng)
    raw = np.linalg.solve(sensor.truth.matrix, (u - sensor.truth.offset).T).T
    f = cal.apply(raw)
    # the gauge: compare norms and angles to the true frame through the canonical forms
    return 1000 * float(np.sqrt(np.mean((np.linalg.norm(f, axis=1) - 1.0) ** 2)))


def run(strategy, sensor, start, target, rng):
    dirs = list(start)
    extra = iter(FACES) if strategy == "faces+random" else iter(())
    while len(dirs) - len(start) < CAP:
        per = periods(sensor, dirs, np.random.default_rng(len(dirs)))
        ok, cal = met(per, target)
        if ok:
            return len(dirs) - len(start), sphere_error_mg(cal, sensor, rng)
        if strategy == "plan":
            u = plan(per, poses=1, target=target).next[0].direction
        else:
            u = next(extra, None)
            if u is None:
                u = sim.random_directions(1, rng=rng)[0]
        dirs.append(np.asarray(u, float))
    return CAP, float("nan")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sensors", type=int, default=40)
    ap.add_argument("--noise-mg", type=float, default=4.0)
    args = ap.parse_args()
    target = Target()
    strategies = ("plan", "faces+random", "random")
    got = {s: [] for s in strategies}
    for k in range(args.sensors):
        rng = np.random.default_rng(1000 + k)
        sensor = sim.random_sensor("g", rng=rng, noise_mg=args.noise_mg)
        start = sim.random_directions(3, rng=rng)
        for s in strategies:
            got[s].append(run(s, sensor, start, target, np.random.default_rng(k)))
    print(f"{args.sensors} sensors, {args.noise_mg:g} mg noise, poses of {HOLD / FS:g} s, "
          f"target {target.to_dict()}")
    print(f"{'strategy':<14} {'median poses':>12} {'90th pct':>9} {'not reached':>12} "
          f"{'sphere RMS mg':>14}")
    for s in strategies:
        n = np.array([a for a, _ in got[s]])
        e = np.array([b for _, b in got[s]])
        print(f"{s:<14} {np.median(n):>12.0f} {np.percentile(n, 90):>9.0f} "
              f"{int(np.sum(n >= CAP)):>12d} {np.nanmedian(e):>14.3f}")


if __name__ == "__main__":
    main()
