"""The gyroscope against its Cramer-Rao bound, and beside a plain fit of imu_tk's method.

Run on demand (not in CI):

    python benchmarks/bench_gyro_bound.py                    # 40 sessions, raw deg/s
    python benchmarks/bench_gyro_bound.py --raw-units counts --sessions 20

Sessions shaped as a person records them by hand: 100 Hz, 30 still poses of 4 s in random
orientations, each reached by a 2-s turn whose rate rises and falls as sin^2 (slow start,
slow stop), the sensor 10 cm from the point it turns about (so the accelerometer sees the
turn's own acceleration, little where it starts); gyroscope white noise 0.05 deg/s per
sample, gains about 1 % off, axes about 0.35 degree, bias 0.5 deg/s
(`accelcal.gyro.imu_session(profile="sin2", lever_arm_m=0.1)`).

Per session:

1. **Efficiency**: the gyroscope fitted (`accelcal.gyro.calibrate_gyro`) on the true
   accelerometer calibration, its errors over the bound of `accelcal.bounds.
   gyro_cramer_rao_bound` (the moves' residuals with both sensors' noise, and the still
   periods' rates), as z = error / bound sigma; efficiency = 1 / mean(z^2) per group
   (3 relative gains, 6 axis terms, 3 biases). 1 is the bound.
2. **End to end**: the same with accelcal's own accelerometer calibration (the truth taken
   in its frame), as a user runs it: the accelerometer's own (bound-level) error is carried
   into the gyroscope's frame, so efficiency against the gyroscope-only bound is lower.
   Against the bound of that sequential estimate (`accelcal.bounds.imu_cramer_rao_bound`:
   the accelerometer at its bound from the still periods, then the gyroscope holding it)
   it is the fit's own; against the joint bound (both sensors from all the data at once)
   it says what a joint fit could still gain. "stated" is mean((error / stated sigma)^2):
   1 when the gyroscope's stated 1-sigma (which carries the accelerometer's) is honest.
3. **Beside a plain method**: imu_tk's method written plainly (bias: the mean rate of the
   still periods; then least squares of the gravity direction carried from the last
   sample of one still period to the first of the next, exact rotations sample by sample),
   given accelcal's accelerometer calibration and still periods, and given the true still
   ranges (what the data allow without a still detector's errors).
"""

from __future__ import annotations

import argparse
import math
import time
import warnings

import numpy as np

import accelcal
from accelcal.bounds import (
    GYRO_GROUPS,
    gyro_cramer_rao_bound,
    gyro_errors,
    gyro_sigmas,
    imu_cramer_rao_bound,
)
from accelcal.gyro import GyroCalibration, calibrate_gyro, imu_session, random_gyro, so3


def session(seed: int, raw_units: str):
    gen = np.random.default_rng(seed)
    gyro = random_gyro(raw_units, rng=gen, gain_error=0.01, misalignment_deg=0.35,
                       bias_dps=0.5)
    return imu_session(n_poses=30, fs=100.0, pose_seconds=(4.0, 4.0), move_seconds=(2.0, 2.0),
                       raw_units=raw_units, gyro=gyro, gyro_noise_dps=0.05, profile="sin2",
                       lever_arm_m=0.1, rng=gen)


def bound_of(sim):
    """The bounds at the session's truth (true still ranges and directions): the
    gyroscope's with the accelerometer known, and those of `imu_cramer_rao_bound`."""
    t = sim.gyro_truth
    c = -np.linalg.solve(t.matrix, t.offset)
    raw = np.linalg.solve(t.matrix, sim.rates.T).T + c  # noiseless raw rates
    n = sim.still[:, 1] - sim.still[:, 0]
    acc_noise = sim.accel.noise * float(np.mean(np.diag(sim.accel.truth.matrix)))
    gyro_only = gyro_cramer_rao_bound(t, raw, sim.recording.time, sim.still,
                                      sim.poses[:, 2, :], acc_noise**2 / n, sim.gyro_noise)
    imu = imu_cramer_rao_bound(sim.accel.truth, t, raw, sim.recording.time, sim.still,
                               sim.poses[:, 2, :], sim.accel.noise, sim.gyro_noise)
    return gyro_only, imu


def stated_sigmas(res) -> dict[str, np.ndarray]:
    """The fit's own 1-sigma of the errors `gyro_errors` gives (first order)."""
    u = res.uncertainty
    return {"gain": u.gain_pct / 100.0,
            "axis": np.radians(u.misalignment_deg.ravel()[[1, 2, 3, 5, 6, 7]]),
            "bias": np.radians(u.bias_dps)}


def plain(sim, acc_cal, still: np.ndarray, scale: float) -> GyroCalibration:
    """imu_tk's method, plainly: 60 lines."""
    from scipy.optimize import least_squares

    g = np.asarray(sim.gyro, float)
    t = sim.recording.time
    idx = np.concatenate([np.arange(a, b) for a, b in still])
    c0 = g[idx].mean(axis=0)
    f = np.array([acc_cal.apply(sim.recording.acc[a:b].mean(axis=0, keepdims=True))[0]
                  for a, b in still])
    u = f / np.linalg.norm(f, axis=1, keepdims=True)
    moves = [(still[i][1] - 1, still[i + 1][0]) for i in range(len(still) - 1)]

    def residual(p):
        mg, c = p[:9].reshape(3, 3) * scale, c0 + p[9:]
        out = []
        for i, (a, b) in enumerate(moves):
            w = (0.5 * (g[a:b] + g[a + 1:b + 1]) - c) @ mg.T
            r = np.eye(3)
            for k, wk in enumerate(w):
                r = r @ so3.exp_so3(wk * (t[a + k + 1] - t[a + k]))
            out.append(np.cross(r.T @ u[i], u[i + 1]))
        return np.concatenate(out)

    sol = least_squares(residual, np.concatenate([np.eye(3).ravel(), np.zeros(3)]),
                        method="lm")
    mg = sol.x[:9].reshape(3, 3) * scale
    return GyroCalibration(mg, -mg @ (c0 + sol.x[9:]), "rad/s", sim.gyro_truth.raw_units)


def _z(truth, fitted, sig) -> dict[str, np.ndarray]:
    err = gyro_errors(truth, fitted)
    return {k: err[k] / sig[k] for k in GYRO_GROUPS}


def _in_frame(sim, acc_cal) -> GyroCalibration:
    return sim.gyro_truth_in(acc_cal)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sessions", type=int, default=40)
    ap.add_argument("--raw-units", default="deg/s", choices=("deg/s", "counts"))
    ap.add_argument("--plain", type=int, default=10,
                    help="sessions also fitted by the plain method (slow: a Python loop)")
    args = ap.parse_args()
    scale = {"deg/s": math.pi / 180.0, "counts": 1.0 / 4778.0}[args.raw_units]
    rows = ("true", "end", "end_seq", "end_joint", "stated")
    zs = {r: {k: [] for k in GYRO_GROUPS} for r in rows}
    gain_ratio, acc_ratio = [], []
    gain = {"accelcal": [], "plain, accelcal's periods": [], "plain, true still ranges": []}
    axis = {k: [] for k in gain}
    secs = []
    for seed in range(args.sessions):
        sim = session(seed, args.raw_units)
        gyro_only, imu = bound_of(sim)
        sig = gyro_sigmas(sim.gyro_truth, gyro_only)
        seq, joint = gyro_sigmas(imu.gyro, imu.sequential), gyro_sigmas(imu.gyro, imu.joint)
        gain_ratio.append(seq["gain"] ** 2 / joint["gain"] ** 2)
        acc_ratio.append(np.diag(imu.accel) / np.diag(imu.joint_accel))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", accelcal.AccelcalWarning)
            acc = accelcal.calibrate(sim.recording)
            known = calibrate_gyro(sim.recording, sim.gyro, sim.accel.truth, still=acc.still,
                                   raw_units=args.raw_units)
            t0 = time.perf_counter()
            res = calibrate_gyro(sim.recording, sim.gyro, acc, raw_units=args.raw_units)
            secs.append(time.perf_counter() - t0)
        for k, v in _z(sim.gyro_truth, known.calibration, sig).items():
            zs["true"][k].append(v)
        truth = _in_frame(sim, acc)
        for key, s_ in (("end", sig), ("end_seq", seq), ("end_joint", joint),
                        ("stated", stated_sigmas(res))):
            for k, v in _z(truth, res.calibration, s_).items():
                zs[key][k].append(v)
        fits = {"accelcal": res.calibration}
        if seed < args.plain:
            order = np.argsort(acc.still.start)
            det = np.column_stack([acc.still.start[order], acc.still.stop[order]])
            fits["plain, accelcal's periods"] = plain(sim, acc.calibration, det, scale)
            fits["plain, true still ranges"] = plain(sim, acc.calibration, sim.still, scale)
        for name, cal in fits.items():
            e = gyro_errors(truth, cal)
            gain[name].append(np.mean(np.abs(e["gain"])) * 100)
            axis[name].append(np.degrees(np.mean(np.abs(e["axis"]))))
    print(f"{args.sessions} sessions (raw {args.raw_units}); efficiency = 1 / mean(z^2), "
          "z = error / Cramer-Rao sigma")
    print(f"{'':38s}" + "".join(f"{k:>10s}" for k in GYRO_GROUPS))
    for label, key in (("given the true accelerometer", "true"),
                       ("end to end, gyroscope-only bound", "end"),
                       ("end to end, sequential bound", "end_seq"),
                       ("end to end, joint bound", "end_joint")):
        eff = [1.0 / np.mean(np.concatenate(zs[key][k]) ** 2) for k in GYRO_GROUPS]
        print(f"{label:38s}" + "".join(f"{e:10.3f}" for e in eff))
    spread = [np.mean(np.concatenate(zs["stated"][k]) ** 2) for k in GYRO_GROUPS]
    print(f"{'end to end, mean (error/stated)^2':38s}" + "".join(f"{e:10.3f}" for e in spread))
    print(f"\na joint fit's bound against the sequential one: gain variance / "
          f"{np.mean(gain_ratio):.2f}; the accelerometer's variance / "
          f"{np.mean(acc_ratio):.2f} (mean over its 9 terms)")
    print(f"\nmean |error| (end to end; the plain method on the first {args.plain} sessions)")
    print(f"{'':30s}{'gain (%)':>12s}{'axis (deg)':>12s}")
    for name in gain:
        print(f"{name:30s}{np.mean(gain[name]):12.4f}{np.mean(axis[name]):12.4f}")
    print(f"\naccelcal's gyroscope fit: median {np.median(secs):.2f} s a session")


if __name__ == "__main__":
    main()
