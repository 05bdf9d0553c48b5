"""The gyroscope calibration: Monte Carlo of its stated uncertainty, and imu_tk side by side.

Run on demand (not in CI):

    python benchmarks/bench_gyro.py                       # Monte Carlo (40 sessions) + real data
    python benchmarks/bench_gyro.py --sessions 100        # a longer Monte Carlo
    python benchmarks/bench_gyro.py --imu-tk /tmp/imutk/out/test_imu_calib   # imu_tk built

1. Monte Carlo: `accelcal.gyro.imu_session` (24 hand-held poses, counts, random gains,
   misalignments and biases) calibrated by `accelcal.calibrate` then
   `accelcal.gyro.calibrate_gyro`; per parameter the z-score (fitted - true) / stated 1-sigma,
   the truth taken in the fitted accelerometer's frame (`ImuSimulation.gyro_truth_in`).
   Honest sigmas give z-scores of standard deviation 1. Beside it, per session, the RMS of
   the per-move residual of the fitted calibration and of the true one.
2. Real data: imu_tk's own Xsens session (../shared/realdata/imu_tk, 100 Hz raw counts).
   accelcal: ``accelcal.read`` of both files, ``accelcal.calibrate(units="m/s^2",
   gravity=9.81744)`` (as imu_tk's test app), ``calibrate_gyro`` (model "full", the 12
   parameters as imu_tk's, and "full+g", with the g-sensitivity). imu_tk: its test app
   (``test_imu_calib``, built by ../shared/tools/build_imu_tk.sh: Ceres, its own still
   detector, RK4 quaternion integration, the gyro bias from the first 50 s). Both pairs of
   calibrations are judged on the same moves (between accelcal's still periods) by the same
   integrator (`accelcal.gyro.move_residuals`): the per-move gravity angle RMS. accelcal's is
   also given held out (fitted on the first half of the session, judged on the second, and
   the other way round), since imu_tk is judged on moves it did not fit exactly. Whole
   process time: each program run in a fresh process from reading the files to the result,
   best of --repeats (accelcal reads the two text files with ``np.loadtxt``, as imu_tk
   reads them itself).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

import accelcal
from accelcal.gyro import GyroCalibration, calibrate_gyro, imu_session, move_residuals

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "realdata" / "imu_tk"
ACCELCAL_RUN = """
import numpy as np, accelcal
from accelcal.gyro import calibrate_gyro
a, g = np.loadtxt({acc!r}), np.loadtxt({gyro!r})
acc = accelcal.Recording(a[:, 1:], fs=100.0, units="counts", time=a[:, 0])
res = accelcal.calibrate(acc, units="m/s^2", gravity=9.81744)
calibrate_gyro(acc, g[:, 1:], res, raw_units="counts", model={model!r})
"""


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.asarray(x) ** 2)))


def monte_carlo(sessions: int) -> None:
    zs, fitted, true, secs = [], [], [], []
    for seed in range(sessions):
        sim = imu_session(rng=1000 + seed)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", accelcal.AccelcalWarning)
            acc = accelcal.calibrate(sim.recording)
            t0 = time.perf_counter()
            res = calibrate_gyro(sim.recording, sim.gyro, acc)
            secs.append(time.perf_counter() - t0)
        truth = sim.gyro_truth_in(acc)
        unc = res.uncertainty
        zs.append(np.concatenate([
            ((res.calibration.matrix - truth.matrix) / unc.matrix).ravel(),
            (res.calibration.offset - truth.offset) / unc.offset]))
        fitted.append(res.diagnostics.rms_deg)
        true.append(_rms(move_residuals(sim.recording, sim.gyro, acc, truth)))
    z = np.array(zs)
    diag, off = [0, 4, 8], [1, 2, 3, 5, 6, 7]
    print(f"Monte Carlo: {sessions} simulated sessions (24 poses, counts), z = (fit - truth)"
          " / stated 1-sigma")
    print(f"  {'parameters':<28} {'std of z':>9} {'mean z':>8} {'|z| < 2':>8}")
    for name, cols in (("gains (M_xx, M_yy, M_zz)", diag), ("misalignment (6 terms)", off),
                       ("offsets (B_x, B_y, B_z)", [9, 10, 11]), ("all 12", list(range(12)))):
        part = z[:, cols].ravel()
        print(f"  {name:<28} {part.std():9.2f} {part.mean():+8.2f} "
              f"{np.mean(np.abs(part) < 2):8.1%}")
    print(f"  per-move residual RMS, deg: fitted {np.mean(fitted):.4f} (mean over sessions), "
          f"true calibration {np.mean(true):.4f}; ratio {np.mean(np.array(fitted) / true):.3f}")
    print(f"  calibrate_gyro: {np.median(secs) * 1e3:.0f} ms per session (median)")


def _read_imu_tk_calib(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """imu_tk's calibration file: T (3x3), K (3x3), bias (3); calibrated = T K (raw - b)."""
    v = np.array(path.read_text().split(), dtype=float)
    return v[:9].reshape(3, 3), v[9:18].reshape(3, 3), v[18:21]


def _best_time(cmd: list[str], repeats: int, cwd: str | None = None) -> float:
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True, capture_output=True, cwd=cwd)
        best = min(best, time.perf_counter() - t0)
    return best


def _held_out(acc, gyro, acc_res, model: str) -> np.ndarray:
    """accelcal's gyroscope fitted on one half of the still periods (and their moves),
    judged on the other half's moves; both ways."""
    still = acc_res.still.select(np.argsort(acc_res.still.start))
    k = len(still)
    halves = [np.arange(k) < k // 2, np.arange(k) >= k // 2]
    out = []
    for fit_on, judge_on in (halves, halves[::-1]):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", accelcal.AccelcalWarning)
            res = calibrate_gyro(acc, gyro, acc_res, still=still.select(fit_on), model=model)
        out.append(move_residuals(acc, gyro, acc_res, res.calibration,
                                  still=still.select(judge_on)))
    return np.concatenate(out)


def real_data(imu_tk: Path | None, repeats: int) -> None:
    if not DATA.exists():
        print("real data: ../shared/realdata/imu_tk is absent; skipped")
        return
    acc = accelcal.read(DATA / "xsens_acc.mat", units="counts")
    gyro = np.loadtxt(DATA / "xsens_gyro.mat")[:, 1:]
    acc_res = accelcal.calibrate(acc, units="m/s^2", gravity=9.81744)
    print(f"\nReal data: imu_tk's Xsens session, {len(acc)} samples, {len(acc_res.still) - 1} "
          f"moves between accelcal's {len(acc_res.still)} still periods")
    print(f"  {'calibration':<36} {'move RMS deg':>12} {'max deg':>8} {'process s':>10}")
    results = {}
    for model in ("full", "full+g"):
        res = calibrate_gyro(acc, gyro, acc_res, raw_units="counts", model=model)
        results[model] = res
        ours = move_residuals(acc, gyro, acc_res, res.calibration)
        held = _held_out(acc, gyro, acc_res, model)
        script = ACCELCAL_RUN.format(acc=str(DATA / "xsens_acc.mat"),
                                     gyro=str(DATA / "xsens_gyro.mat"), model=model)
        t_ours = _best_time([sys.executable, "-c", script], repeats)
        name = f"accelcal acc + gyro {model}"
        print(f"  {name:<36} {_rms(ours):12.3f} {np.max(ours):8.3f} {t_ours:10.2f}")
        name = f"accelcal {model}, held out (2 halves)"
        print(f"  {name:<36} {_rms(held):12.3f} {np.max(held):8.3f}")
    res = results["full"]
    if imu_tk is None or not imu_tk.exists():
        print("  imu_tk: not built (give --imu-tk PATH/test_imu_calib; see "
              "../shared/tools/build_imu_tk.sh)")
        return
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [str(imu_tk), str(DATA / "xsens_acc.mat"), str(DATA / "xsens_gyro.mat")]
        t_tk = _best_time(cmd, repeats, cwd=tmp)
        ta, ka, ba = _read_imu_tk_calib(Path(tmp) / "test_imu_acc.calib")
        tg, kg, bg = _read_imu_tk_calib(Path(tmp) / "test_imu_gyro.calib")
    ma, mg = ta @ ka, tg @ kg
    tk_acc = accelcal.Calibration(ma, -ma @ ba, units="m/s^2", gravity=9.81744)
    tk_gyro = GyroCalibration(mg, -mg @ bg, "rad/s", "counts")
    theirs = move_residuals(acc, gyro, tk_acc, tk_gyro, still=acc_res.still)
    mixed = move_residuals(acc, gyro, acc_res, tk_gyro)
    print(f"  {'imu_tk acc + gyro':<36} {_rms(theirs):12.3f} {np.max(theirs):8.3f} "
          f"{t_tk:10.2f}")
    print(f"  {'accelcal acc + imu_tk gyro':<36} {_rms(mixed):12.3f} {np.max(mixed):8.3f}")
    k = 1.0 / res.calibration.gains
    print(f"  counts per rad/s: accelcal {np.round(k, 1)}, imu_tk {np.round(1 / np.diag(kg), 1)}")
    for res in results.values():
        print(str(res))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sessions", type=int, default=40, help="Monte Carlo sessions")
    ap.add_argument("--imu-tk", type=Path, default=Path("/tmp/imutk/out/test_imu_calib"),
                    help="imu_tk's test_imu_calib binary")
    ap.add_argument("--repeats", type=int, default=3, help="timing runs (best of)")
    args = ap.parse_args()
    if args.sessions:
        monte_carlo(args.sessions)
    real_data(args.imu_tk, args.repeats)


if __name__ == "__main__":
    main()
