"""accelcal's default beside the GGIR method on simulated free-living days.

Run on demand (not in CI):

    python benchmarks/bench_freeliving.py            # 14 days, one change each (~5 min)
    python benchmarks/bench_freeliving.py --hours 6  # shorter days

Each row is one simulated day of wrist data (`simulate.free_living`, 30 % of the time at rest
by default) from a random sensor (`simulate.random_sensor`: about 60 mg offsets, 2 % gain
errors, 1 degree of axis misalignment, 4 mg noise) with one thing changed: the sample rate,
the quantisation step, the noise, the share of rest, a random-walk bias, the misalignment
or a temperature drift. Both calibrations are scored with GGIR's figure, mean
| |f| - 1 g | in mg, on two sets of still data: the GGIR method's own 10-s windows (every
axis' standard deviation below 13 mg) and the simulation's true rest intervals.
"""

from __future__ import annotations

import argparse
import warnings
from dataclasses import replace

import numpy as np

import accelcal
from accelcal import simulate
from accelcal.still import find_still

CASES: list[tuple[str, dict]] = [
    ("12.5 Hz", {"fs": 12.5}), ("25 Hz", {"fs": 25.0}), ("30 Hz", {"fs": 30.0}),
    ("85.7 Hz", {"fs": 85.7}), ("100 Hz", {"fs": 100.0}),
    ("3.9 mg steps (256/g)", {"lsb": 1 / 256}),
    ("2.9 mg steps, 30 Hz", {"fs": 30.0, "lsb": 1 / 341}),
    ("8 mg noise", {"noise_mg": 8.0}), ("1.5 mg noise", {"noise_mg": 1.5}),
    ("8 % at rest", {"still": 0.08}), ("bias random walk", {"bias_walk": 2e-6}),
    ("0.4-1.1 mg/degC drift, 18-34 degC", {"temperature": (18.0, 34.0)}),
    ("0.2 deg misalignment", {"misalign": 0.2}), ("2.5 deg misalignment", {"misalign": 2.5}),
]


def mean_abs_mg(cal: accelcal.Calibration, means: np.ndarray, temp: np.ndarray | None) -> float:
    f = cal.apply(means, temp) if cal.temperature is not None else cal.apply(means)
    return float(np.mean(np.abs(np.linalg.norm(f, axis=1) - 1.0)) * 1000.0)


def one_day(case: dict, hours: float, seed: int) -> dict:
    rng = np.random.default_rng(seed)
    sensor = simulate.random_sensor("g", rng=rng, noise_mg=case.get("noise_mg", 4.0),
                                    misalignment_deg=case.get("misalign", 1.0),
                                    bias_walk=case.get("bias_walk", 0.0),
                                    temperature="temperature" in case)
    if "lsb" in case:
        sensor = replace(sensor, lsb=case["lsb"])
    sim = simulate.free_living(sensor, hours=hours, fs=case.get("fs", 50.0),
                               still_fraction=case.get("still", 0.3),
                               temperature=case.get("temperature"), rng=rng)
    rec = sim.recording
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", accelcal.AccelcalWarning)
        ours = accelcal.calibrate(rec)
        ggir = accelcal.calibrate(rec, method="ggir")
    windows = find_still(rec, window=10.0, threshold=0.013, min_duration=0.0, merge=False)
    rest = np.array([rec.acc[a:b].mean(axis=0) for a, b in sim.still])
    rest_t = None if rec.temperature is None else \
        np.array([rec.temperature[a:b].mean() for a, b in sim.still])
    return {
        "windows": len(windows),
        "ours_windows": mean_abs_mg(ours.calibration, windows.mean, windows.temperature),
        "ggir_windows": mean_abs_mg(ggir.calibration, windows.mean, windows.temperature),
        "ours_rest": mean_abs_mg(ours.calibration, rest, rest_t),
        "ggir_rest": mean_abs_mg(ggir.calibration, rest, rest_t),
        "before": mean_abs_mg(accelcal.Calibration(np.eye(3), np.zeros(3)), windows.mean, None),
        "temperature_terms": ours.calibration.temperature is not None,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--hours", type=float, default=24.0)
    ap.add_argument("--seed", type=int, default=100)
    args = ap.parse_args()
    print(f"one simulated day of {args.hours:g} h per row (50 Hz unless stated); mean "
          "| |f| - 1 g |, mg")
    print("| day | GGIR windows | before | accelcal | GGIR method | true rests: accelcal | "
          "GGIR method | temperature terms |")
    print("|---|---|---|---|---|---|---|---|")
    for i, (name, case) in enumerate(CASES):
        r = one_day(case, args.hours, args.seed + i)
        print(f"| {name} | {r['windows']} | {r['before']:.1f} | {r['ours_windows']:.2f} | "
              f"{r['ggir_windows']:.2f} | {r['ours_rest']:.2f} | {r['ggir_rest']:.2f} | "
              f"{'yes' if r['temperature_terms'] else 'no'} |", flush=True)


if __name__ == "__main__":
    main()
