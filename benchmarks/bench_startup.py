"""Start-up: the whole-process time of `accelcal --version` and `--help` beside `import numpy`.

Run on demand (not in CI):  python benchmarks/bench_startup.py [--repeat 7]

Each command runs in a fresh process, the commands alternating so that the machine's load
falls on all of them alike; the best of `--repeat` runs is reported with its ratio to
`python -c "import numpy"` (the floor: every accelcal command needs numpy). Then the
modules that `import accelcal` spends most on, from `python -X importtime`.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import time

_ACCELCAL = shutil.which("accelcal") or sys.exit("the accelcal command is not installed")

COMMANDS = {
    "python -c 'import numpy'": [sys.executable, "-c", "import numpy"],
    "python -c 'import numpy, scipy.optimize'": [sys.executable, "-c",
                                                 "import numpy, scipy.optimize"],
    "accelcal --version": [_ACCELCAL, "--version"],
    "accelcal --help": [_ACCELCAL, "--help"],
    "python -c 'import accelcal'": [sys.executable, "-c", "import accelcal"],
}


def best_times(repeat: int) -> dict[str, float]:
    best = dict.fromkeys(COMMANDS, float("inf"))
    for _ in range(repeat):
        for name, argv in COMMANDS.items():
            t0 = time.perf_counter()
            subprocess.run(argv, check=True, stdout=subprocess.DEVNULL)
            best[name] = min(best[name], time.perf_counter() - t0)
    return best


def heaviest_imports(n: int = 12) -> list[tuple[int, str]]:
    """(cumulative microseconds, module) of the `n` costliest imports of `import accelcal`
    below the package itself."""
    err = subprocess.run([sys.executable, "-X", "importtime", "-c", "import accelcal"],
                         check=True, capture_output=True, text=True).stderr
    rows = []
    for line in err.splitlines()[1:]:
        _, _self_us, cum_us, name = (part.strip() for part in line.replace("|", ":", 2)
                                    .split(":", 3))
        rows.append((int(cum_us), name))
    return sorted((r for r in rows if r[1] != "accelcal"), reverse=True)[:n]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=7)
    args = ap.parse_args()
    best = best_times(args.repeat)
    floor = best["python -c 'import numpy'"]
    print(f"| command | best of {args.repeat} (s) | ratio to import numpy |")
    print("|---|---|---|")
    for name, t in best.items():
        print(f"| `{name}` | {t:.3f} | {t / floor:.1f}x |")
    print("\ncostliest imports of `import accelcal` (cumulative ms):")
    for us, name in heaviest_imports():
        print(f"  {us / 1000:8.1f}  {name}")


if __name__ == "__main__":
    main()
