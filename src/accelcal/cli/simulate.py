"""`accelcal simulate`: write a simulated recording and its truth."""

from __future__ import annotations

import argparse
import json
import math
from typing import Any

import numpy as np

from .._errors import InputError
from ._options import check_paths, json_flag, output_flag, plural, print_json

__all__ = ["check_seed", "register"]


def register(sub: Any) -> None:
    """Add `simulate` to the `accelcal` sub-parsers `sub`."""
    m = sub.add_parser("simulate", help="write a simulated recording and its truth")
    m.add_argument("scenario", choices=list(_SIM_OPTIONS),
                   help="lab (poses), tumble (six faces, pose labels), free-living (a day of "
                        "wrist wear), rest (a sensor lying still: known noise, for `noise`), "
                        "imu (poses joined by hand rotations, with a gyroscope: gx, gy, gz; "
                        "--mag adds a magnetometer: mx, my, mz), mag (a magnetometer alone, "
                        "turned through a spiral of orientations)")
    output_flag(m, "-o", "--output", help="recording to write (.csv, .parquet)")
    m.add_argument("--stream", action="store_true",
                   help="write the recording to stdout as CSV lines at its real rate (for "
                        "`accelcal live -`), instead of -o")
    m.add_argument("--speed", type=float, default=1.0,
                   help="with --stream: this many times faster than real time (0: at once)")
    output_flag(m, "--truth", help="write the truth here (JSON): the true calibration; for "
                                   "rest, the true noise")
    m.add_argument("--units", choices=["g", "m/s^2", "counts"], default="g",
                   help="raw units of the simulated sensor (default g; rest: g or m/s^2)")
    m.add_argument("--fs", type=float, help="sample rate, Hz (default 100)")
    m.add_argument("--hours", type=float,
                   help="free-living and rest only: length, hours (default 24 and 1)")
    m.add_argument("--poses", type=int, help="lab and imu only: number of poses (default 24)")
    m.add_argument("--noise-mg", type=float,
                   help="white noise per sample, mg (default 4; rest: 100 ug/sqrt(Hz))")
    m.add_argument("--seed", type=int, default=None, help="random seed (default: fresh)")
    g = m.add_argument_group("magnetometer (mag, and imu with --mag)")
    g.add_argument("--mag", action="store_true",
                   help="imu only: add a magnetometer (hard and soft iron, axes turned from "
                        "the accelerometer's, 48 uT at a dip of 60 degrees)")
    g.add_argument("--mag-units", choices=["uT", "nT", "G", "mG", "counts"], default="uT",
                   help="what the magnetometer reports (default uT; counts: 0.15 uT each)")
    g.add_argument("--cap-deg", type=float,
                   help="mag only: the field's direction stays within this angle of one "
                        "direction (default 180: the whole sphere)")
    g.add_argument("--interference", type=int,
                   help="samples disturbed by bursts of 30-60 %% of the field (default 0)")
    json_flag(m, "what was written")
    m.set_defaults(func=_cmd_simulate, own_ranges=True)


# simulate: the options each scenario takes with their defaults (None: the simulator's
# own), and the ranges of the numbers
_SIM_OPTIONS: dict[str, dict[str, float | None]] = {
    "lab": {"fs": 100.0, "poses": 24, "noise_mg": 4.0},
    "tumble": {"fs": 100.0, "noise_mg": 4.0},
    "free-living": {"fs": 100.0, "hours": 24.0, "noise_mg": 4.0},
    "rest": {"fs": 100.0, "hours": 1.0, "noise_mg": None},  # 100 ug/sqrt(Hz), 50 ug
    "imu": {"fs": 100.0, "poses": 24, "interference": 0},
    "mag": {"fs": 50.0, "cap_deg": 180.0, "interference": 0},
}
_SIM_RANGES: dict[str, tuple[str, float, float, str]] = {
    "fs": ("--fs", 1.0, 10_000.0, "Hz"),
    "hours": ("--hours", 0.01, 168.0, "hours"),
    "poses": ("--poses", 1, 10_000, "poses"),
    "noise_mg": ("--noise-mg", 0.0, 1000.0, "mg"),
    "cap_deg": ("--cap-deg", 1.0, 180.0, "degrees"),
    "interference": ("--interference", 0, 100_000, "samples"),
}
_SIM_MAX_SAMPLES = 32_000_000  # about a week at 50 Hz: some 5 GB while simulating


def _simulate_settings(args: argparse.Namespace) -> dict[str, Any]:
    """The simulation's settings: options of other scenarios refused, defaults filled in,
    every number checked against its range."""
    takes = _SIM_OPTIONS[args.scenario]
    for dest, (flag, *_) in _SIM_RANGES.items():
        if getattr(args, dest) is not None and dest not in takes:
            which = [k for k, v in _SIM_OPTIONS.items() if dest in v]
            raise InputError(f"{flag} applies to the {' and '.join(which)} scenario"
                             f"{'s' if len(which) > 1 else ''} only, not {args.scenario}; "
                             "drop it")
    got = {k: default if getattr(args, k) is None else getattr(args, k)
           for k, default in takes.items()}
    for dest, value in got.items():
        flag, low, high, unit = _SIM_RANGES[dest]
        if value is not None and not low <= value <= high:
            raise InputError(f"{flag} must be within {low:g}..{high:g} {unit}, got {value:g}")
    if args.scenario == "rest" and args.units == "counts":
        raise InputError("the rest scenario simulates g or m/s^2; give --units g or m/s^2")
    if args.scenario == "imu" and args.units == "m/s^2":
        raise InputError("the imu scenario simulates counts (both sensors) or g with the "
                         "gyroscope in deg/s; give --units counts or g")
    if args.mag and args.scenario != "imu":
        raise InputError("--mag adds a magnetometer to the imu scenario; the mag scenario has "
                         "one already: drop --mag")
    if args.scenario == "imu" and args.interference is not None and not args.mag:
        raise InputError("--interference disturbs the magnetometer: add --mag")
    if args.scenario == "mag" and args.units != "g":
        raise InputError("the mag scenario's units are --mag-units (uT, nT, G, mG, counts); "
                         "drop --units")
    check_seed(args.seed)
    _check_sim_size(args.scenario, got)
    return got


def _check_sim_size(scenario: str, got: dict[str, Any]) -> None:
    """Refuse a simulation too large for memory (the most samples it can have)."""
    what = "--poses" if scenario in ("lab", "imu") else "--hours" if "hours" in got else None
    seconds = {"--poses": 11.0 * got.get("poses", 0),  # the longest poses and moves
               "--hours": 3600.0 * got.get("hours", 0), None: 6 * 13.0}[what]
    n = seconds * got["fs"]
    if what and n > _SIM_MAX_SAMPLES:
        raise InputError(f"{what} {got[what[2:]]:g} at --fs {got['fs']:g} Hz makes up to "
                         f"{n:.3g} samples, more than {_SIM_MAX_SAMPLES:.3g} (about a week at "
                         "50 Hz); lower either")


def check_seed(seed: int | None) -> None:
    if seed is not None and seed < 0:
        raise InputError(f"--seed must be a whole number >= 0, got {seed}")


def _simulated(args: argparse.Namespace, got: dict[str, Any]) -> tuple[Any, int, str]:
    """The recording, its number of still intervals and its truth as JSON text."""
    from .. import simulate as sim

    rng = np.random.default_rng(args.seed)
    if args.scenario == "rest":
        return _simulated_rest(args, got, rng)
    if args.scenario == "imu":
        return _simulated_imu(args, got, rng)
    if args.scenario == "mag":
        return _simulated_mag(args, got, rng)
    sensor = sim.random_sensor(args.units, rng=rng, noise_mg=got["noise_mg"])
    if args.scenario == "lab":
        s = sim.lab_session(sensor, n_poses=got["poses"], fs=got["fs"], rng=rng)
    elif args.scenario == "tumble":
        s = sim.tumble(sensor, fs=got["fs"], rng=rng)
    else:
        s = sim.free_living(sensor, hours=got["hours"], fs=got["fs"], rng=rng)
    return s.recording, len(s.still), s.truth.to_json()


def _simulated_rest(args: argparse.Namespace, got: dict[str, Any],
                    rng: np.random.Generator) -> tuple[Any, int, str]:
    """A sensor lying at rest (+z up) with noise of known N and B; its truth is that noise
    (in the samples' units), and the samples carry times so that no --fs is needed."""
    from dataclasses import replace

    from ..noise import simulate_rest

    noise = {} if got["noise_mg"] is None else {"white": got["noise_mg"] / 1000.0
                                                / math.sqrt(got["fs"])}
    rec = simulate_rest(got["hours"], got["fs"], units=args.units, rng=rng, **noise)
    rec = replace(rec, time=np.arange(len(rec)) / rec.fs)
    truth = {k: rec.metadata[k] for k in ("noise_density", "bias_instability", "random_walk",
                                          "up")}
    return rec, 1, json.dumps({"units": args.units, "fs": rec.fs, **truth}, indent=2) + "\n"


def _simulated_imu(args: argparse.Namespace, got: dict[str, Any],
                   rng: np.random.Generator) -> tuple[Any, int, str]:
    """An IMU session with its gyroscope's samples in the recording; the truth holds both
    sensors' calibrations (the gyroscope's in rad/s, in the true accelerometer's axes)."""
    from dataclasses import replace

    from ..gyro import imu_session

    gyro_units = "counts" if args.units == "counts" else "deg/s"
    if args.mag:
        from ..mag import imu_mag_session

        m = imu_mag_session(n_poses=int(got["poses"]), fs=got["fs"], raw_units=args.mag_units,
                            gyro_raw_units=gyro_units, interference=int(got["interference"]),
                            rng=rng)
        s = m.imu
        rec = m.recording
    else:
        s = imu_session(n_poses=int(got["poses"]), fs=got["fs"], raw_units=gyro_units, rng=rng)
        rec = replace(s.recording, gyro=s.gyro)
    truth = {"accelerometer": s.accel.truth.to_dict(), "gyroscope": s.gyro_truth.to_dict(),
             "gyro_raw_units": gyro_units}
    if args.mag:
        truth["magnetometer"] = m.truth.to_dict()
    return rec, len(s.still), json.dumps(truth, indent=2) + "\n"


def _simulated_mag(args: argparse.Namespace, got: dict[str, Any],
                   rng: np.random.Generator) -> tuple[Any, int, str]:
    """A magnetometer alone, its readings in x, y, z (written as mx, my, mz); the truth is
    its calibration (uT, a symmetric fit finds its symmetric part)."""
    from ..mag import mag_session

    m = mag_session(fs=got["fs"], raw_units=args.mag_units, cap_deg=got["cap_deg"],
                    interference=int(got["interference"]), rng=rng)
    truth = {"magnetometer": m.truth.to_dict(),
             "symmetric": {"matrix": m.truth.soft_iron.tolist(),
                           "hard_iron": m.truth.hard_iron.tolist()}}
    return m.recording, 0, json.dumps(truth, indent=2) + "\n"


def _cmd_simulate(args: argparse.Namespace) -> int:
    from ..io.files import atomic_write_text
    from ..io.writers import output_format, write_table

    if (args.output is None) == (not args.stream):
        raise InputError("give -o FILE to write the recording, or --stream to send it to "
                         "stdout (not both)")
    if not (args.speed >= 0 and math.isfinite(args.speed)):
        raise InputError(f"--speed must be 0 or more, got {args.speed:g}")
    check_paths({}, {"-o": args.output, "--truth": args.truth})
    if args.stream:
        rec, still, truth = _simulated(args, _simulate_settings(args))
        if args.truth is not None:
            atomic_write_text(args.truth, truth)
        return _stream(rec, args.units, args.speed)
    output_format(args.output)
    rec, still, truth = _simulated(args, _simulate_settings(args))
    # unit-suffixed names ("x (g)") keep the raw units through CSV
    names = tuple(f"{a} ({args.units})" for a in "xyz")
    if args.scenario == "mag":
        names = tuple(f"m{a} ({args.mag_units})" for a in "xyz")
    write_table(args.output, rec, names=names)
    if args.truth is not None:
        atomic_write_text(args.truth, truth)
    if args.json:
        print_json({"output": args.output, "samples": len(rec), "units": args.units,
                    "fs": rec.fs, "duration_s": rec.duration, "still_intervals": still,
                    "truth": args.truth})
    else:
        print(f"wrote {len(rec)} samples ({rec.duration:.0f} s, "
              f"{plural(still, 'still interval')}) -> {args.output}")
    return 0


def _stream(rec: Any, units: str, speed: float) -> int:
    """The recording as CSV lines on stdout, paced at `speed` times real time (with gx, gy,
    gz after x, y, z when it has a gyroscope)."""
    import sys
    import time

    t = np.arange(len(rec)) / rec.fs if rec.time is None else np.asarray(rec.time, float)
    out = sys.stdout
    head = f"time,x ({units}),y ({units}),z ({units})"
    cols = [t, np.asarray(rec.acc, float)]
    if rec.gyro is not None:
        head += ",gx,gy,gz"
        cols.append(np.asarray(rec.gyro, float))
    out.write(head + "\n")
    data = np.column_stack(cols)
    start = time.monotonic()
    block = max(1, int(rec.fs // 10))  # a tenth of a second per write
    for i in range(0, len(rec), block):
        if speed > 0:
            due = (t[i] - t[0]) / speed - (time.monotonic() - start)
            if due > 0:
                time.sleep(due)
        out.write("".join(",".join(map(repr, r)) + "\n" for r in data[i:i + block].tolist()))
        out.flush()
    return 0
