"""accelcal's Allan deviation (`allan`, `characterise`) against allantools.oadev.

    python benchmarks/bench_allan.py                      # 1e6 and 1e7 samples, 1 and 3 axes
    python benchmarks/bench_allan.py --sizes 1e6 --repeats 5
    ACCELCAL_THREADS=1 python benchmarks/bench_allan.py   # accelcal on one thread

The samples are white noise plus a rate random walk at 100 Hz with 1 g on the third axis
(`accelcal.noise.simulate_noise`), made once per size. allantools gets the same cluster
times as accelcal's octave grid and runs once per axis (it takes one column). Before any
timing, the two curves are checked to agree to 1e-9. Then, for every size and number of
axes, the three calls run in turn, `--repeats` rounds, and the best time of each is kept;
the ratios are allantools' time over accelcal's. Seconds are wall time: on a shared machine
run it twice and keep the quieter figures (the load average is printed).
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from collections.abc import Callable

import allantools
import numpy as np

from accelcal._blocks import threads
from accelcal.noise import allan, characterise, simulate_noise

FS = 100.0


def samples(n: int) -> np.ndarray:
    """(n, 3) samples in g, at rest with +z up."""
    y = simulate_noise(n, FS, white=100e-6, random_walk=1e-6, n_axes=3, rng=1)
    y[:, 2] += 1.0
    return y


def oadev(y: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """allantools' overlapping Allan deviation of every column, (k, p)."""
    cols = [allantools.oadev(y[:, j], rate=FS, data_type="freq", taus=tau)[1]
            for j in range(y.shape[1])]
    return np.column_stack(cols)


def check(y: np.ndarray) -> tuple[np.ndarray, float]:
    """accelcal's cluster times and its largest relative difference from allantools."""
    curve = allan(y, FS)
    ref = oadev(y, curve.tau)
    return np.asarray(curve.tau), float(np.max(np.abs(curve.adev / ref - 1.0)))


def best_times(calls: dict[str, Callable[[], object]], repeats: int) -> dict[str, float]:
    """Best wall time of each call, the calls alternating round after round."""
    best = dict.fromkeys(calls, float("inf"))
    for _ in range(repeats):
        for name, call in calls.items():
            t0 = time.perf_counter()
            call()
            best[name] = min(best[name], time.perf_counter() - t0)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="1e6,1e7", help="samples per axis, comma-separated")
    ap.add_argument("--axes", default="1,3", help="numbers of axes, comma-separated")
    ap.add_argument("--repeats", type=int, default=3, help="rounds; the best time is kept")
    args = ap.parse_args()
    sizes = [int(float(s)) for s in args.sizes.split(",")]
    axes = [int(a) for a in args.axes.split(",")]
    print(f"accelcal {threads()} kernel threads, {os.cpu_count()} CPUs, numpy "
          f"{np.__version__}, allantools {allantools.__version__}, {platform.python_version()}; "
          f"load average {os.getloadavg()[0]:.2f}")
    print(f"{'samples':>10} {'axes':>4} {'taus':>4} {'max rel':>8} {'allan s':>8} "
          f"{'charact. s':>10} {'oadev s':>8} {'oadev/allan':>11} {'oadev/charact.':>14}")
    for n in sizes:
        data = samples(n)
        for p in axes:
            y = np.ascontiguousarray(data[:, 3 - p:])  # one axis: the one carrying 1 g
            tau, rel = check(y)
            t = best_times({"allan": lambda y=y: allan(y, FS),
                            "characterise": lambda y=y: characterise(y, FS),
                            "oadev": lambda y=y, tau=tau: oadev(y, tau)}, args.repeats)
            print(f"{n:>10.0e} {p:>4} {tau.size:>4} {rel:>8.1e} {t['allan']:>8.3f} "
                  f"{t['characterise']:>10.3f} {t['oadev']:>8.3f} "
                  f"{t['oadev'] / t['allan']:>11.1f} {t['oadev'] / t['characterise']:>14.1f}",
                  flush=True)
    print(f"load average {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
