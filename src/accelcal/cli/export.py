"""`accelcal export`: a calibration in another tool's format."""

from __future__ import annotations

import json
import sys
from typing import Any

from .._errors import InputError
from .._format import raw_name
from .._hints import message_of
from ._flags import flagged
from ._options import json_flag, output_flag, print_json, rostopic_flag

__all__ = ["register"]


class _Formats:
    """The `--format` choices, from `accelcal.export` when argparse first asks (a check or
    the help): building every command's parser does not load the exporters."""

    def _names(self) -> tuple[str, ...]:
        from ..export import FORMATS, IMU_FORMATS

        return (*FORMATS, *(f for f in IMU_FORMATS if f not in FORMATS))

    def __iter__(self):
        return iter(self._names())

    def __contains__(self, name: object) -> bool:
        return name in self._names()

    def __len__(self) -> int:
        return len(self._names())


def register(sub: Any) -> None:
    """Add `export` to the `accelcal` sub-parsers `sub`."""
    e = sub.add_parser("export", help="write a calibration in another tool's format")
    e.add_argument("calibration", help="calibration JSON")
    # choices set after add_argument, whose check of the usage text would list them now
    e.add_argument("--format", required=True).choices = _Formats()
    e.add_argument("--sensor", choices=("acc", "gyro", "mag", "imu"), default="acc",
                   help="which sensor's calibration to write (gyro: the file's gyroscope "
                        "section, as c, imu_tk, kalibr or json; mag: its magnetometer, as "
                        "ardupilot, px4, c, magneto or json; imu: every sensor the file "
                        "holds, in one file; default acc)")
    e.add_argument("--instance", type=int, default=None,
                   help="with --sensor mag or imu, for ardupilot and px4: the sensors' "
                        "instance, 0 the first (ArduPilot's COMPASS_OFS2_X, INS_ACC2OFFS_X "
                        "for 1; PX4's CAL_MAG1_*)")
    output_flag(e, "-o", "--output", help="file to write (default: print)")
    e.add_argument("--noise", help="noise JSON from `accelcal noise --json` (kalibr needs it)")
    rostopic_flag(e)
    e.add_argument("--filename",
                   help="for ggir: the recording's file name GGIR matches the row to "
                        "(default: the calibration's input)")
    json_flag(e, "what was written (output, format, warnings)")
    e.set_defaults(func=_cmd_export)


def _cmd_export(args: Any) -> int:
    from ..io.files import atomic_write_text, check_paths

    check_paths({"the calibration": args.calibration, "--noise": args.noise},
                {"-o": args.output})
    res = _export(args)
    for w in res.warnings:
        print(f"accelcal: warning: {flagged(w)}", file=sys.stderr)
    if args.output:
        atomic_write_text(args.output, res.text)
        if not args.json:
            print(f"wrote {args.format} export -> {args.output}", file=sys.stderr)
    elif not args.json:
        sys.stdout.write(res.text if res.text.endswith("\n") else res.text + "\n")
    if args.json:
        out = {"output": args.output, "format": res.format, "sensor": args.sensor,
               "lossy": res.lossy, "loss_mg": res.loss_mg, "warnings": list(res.warnings)}
        if not args.output:
            out["text"] = res.text
        print_json(out)
    return 0


def _export(args: Any) -> Any:
    """The export the flags ask for, of the accelerometer or the gyroscope."""
    from ..export import GYRO_FORMATS, export, export_gyro, still_means, still_temperatures
    from ..imu_calibration import ImuCalibration
    from ..model import calibration_file

    doc = calibration_file(args.calibration)  # its errors name the file already
    try:
        imu = ImuCalibration.from_dict(doc)
        cal, gyro = imu.accelerometer, imu.gyroscope
        means = still_means(doc)
        temps = still_temperatures(doc) if means is not None else None
    except InputError as exc:
        raise InputError(f"{args.calibration}: " + message_of(exc)) from None
    if args.rostopic is not None and args.format != "kalibr":
        raise InputError("--rostopic names the topic in kalibr's imu.yaml: use it with "
                         "--format kalibr")
    noise = _noise_arg(args.noise, args.rostopic) if args.noise else None
    if args.filename is not None and args.format != "ggir":
        raise InputError("--filename names the recording of a GGIR row: use it with "
                         "--format ggir")
    if args.instance is not None and args.sensor not in ("mag", "imu"):
        raise InputError("--instance numbers the sensors of a firmware's whole-IMU file: use "
                         "it with --sensor imu (or mag)")
    if args.sensor in ("mag", "imu"):
        return _export_imu(args, imu, means, noise)
    if cal is None:
        raise InputError(f"{args.calibration} holds a magnetometer's calibration alone: export "
                         "it with --sensor mag")
    if args.sensor == "gyro":
        if gyro is None:
            raise InputError(f"{args.calibration} has no gyroscope section: calibrate the "
                             "IMU with --gyro, or export --sensor acc")
        if args.format not in GYRO_FORMATS:
            raise InputError(f"--format {args.format} has no gyroscope form: use one of "
                             f"{', '.join(GYRO_FORMATS)} with --sensor gyro")
        return export_gyro(gyro, args.format, accel=cal if args.format == "c" else None,
                           noise=noise, wording=flagged)
    source = args.filename or ((doc.get("provenance") or {}).get("input")
                               if args.format == "ggir" else None)
    both = args.format in ("c", "json", "kalibr")
    return export(cal, args.format, noise=noise, still_means=means,
                  still_temperature=temps, source=source or None,
                  gyro=gyro if both else None, wording=flagged)


def _export_imu(args: Any, imu: Any, means: Any, noise: Any) -> Any:
    """The magnetometer alone (--sensor mag) or every sensor of the file (--sensor imu)."""
    from ..export import IMU_FORMATS, export_imu
    from ..imu_calibration import ImuCalibration

    if args.sensor == "mag":
        if imu.magnetometer is None:
            raise InputError(f"{args.calibration} has no magnetometer section: calibrate a "
                             "recording with mx, my, mz columns, or export --sensor acc")
        if args.format == "kalibr":
            raise InputError("kalibr has no magnetometer (its imu.yaml describes the "
                             "accelerometer and the gyroscope): export the magnetometer with "
                             f"--format {', '.join(IMU_FORMATS)}")
        imu, means = ImuCalibration(None, None, imu.magnetometer), None
    if args.instance is not None and args.format not in ("ardupilot", "px4"):
        raise InputError(f"--instance numbers a firmware's sensors (ardupilot, px4); the "
                         f"{args.format} format has none: drop --instance")
    return export_imu(imu, args.format, instance=args.instance or 0, still_means=means,
                      noise=noise, wording=flagged)


def _noise_arg(path: str, rostopic: str | None) -> dict[str, Any]:
    """The kalibr fields of a noise file: the worst axis of each reading, None (with the
    reason, and the random walk's bound) where no axis determined it; the gyroscope's too
    when the file has them; its rate, and the topic (`rostopic` over the file's)."""
    from ..export import kalibr_noise
    from ..io.files import read_text

    try:
        d = json.loads(read_text(path))
    except json.JSONDecodeError as exc:
        raise InputError(f"{path}: not valid JSON: " + message_of(exc)) from None
    if not isinstance(d, dict) or not isinstance(d.get("axes"), dict) or not d["axes"]:
        raise InputError(f"{path}: not a noise file; make one with `accelcal noise --json`")
    units = d.get("units")
    if units not in ("g", "m/s^2"):
        raise InputError(f"{path}: the noise readings are in {raw_name(str(units))}; kalibr needs "
                         "g or m/s^2: run `accelcal noise --calibration CAL.json --json` on the "
                         "still recording")
    try:
        return kalibr_noise(d, rostopic=rostopic)
    except InputError as exc:
        raise InputError(f"{path}: " + message_of(exc)) from None
