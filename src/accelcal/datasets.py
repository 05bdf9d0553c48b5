"""The example files the documentation's commands read, written on demand.

`write_examples(folder)` writes them (``accelcal demo --files DIR`` does the same from the
command line), so every documented command runs on a fresh machine: the seed document's
four averaged readings, a simulated lab session with its truth, a simulated IMU session
(accelerometer and gyroscope) and a day of simulated wrist wear as an Axivity ``.cwa``
file. Everything is simulated from fixed seeds: the same files on every machine.

>>> import tempfile
>>> with tempfile.TemporaryDirectory() as d:
...     sorted(p.name for p in write_examples(d, only=("seed_rows.csv",)))
['seed_rows.csv']
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterable
from pathlib import Path

import numpy as np

from ._errors import InputError

__all__ = ["EXAMPLES", "SEED_ROWS", "write_examples"]

#: The seed document's four averaged readings (m/s^2, one pose per row): too few for any
#: model but the sphere, which is what its refusal example shows.
SEED_ROWS = np.array([[0.686143985, 9.693013241, 0.146230973],
                      [0.307313184, -9.555131822, 0.121707371],
                      [10.20588166, 0.146627372, 0.293913142],
                      [-9.235730337, 0.149835656, -0.153514714]])


def _seed_rows(folder: Path) -> list[Path]:
    from .io.files import atomic_write_text

    text = "x,y,z\n" + "".join(",".join(repr(float(v)) for v in row) + "\n"
                               for row in SEED_ROWS)
    atomic_write_text(folder / "seed_rows.csv", text)
    return [folder / "seed_rows.csv"]


def _session(folder: Path) -> list[Path]:
    from .io.files import atomic_write_text
    from .io.writers import write_table
    from .simulate import lab_session, random_sensor

    rng = np.random.default_rng(2020)
    sim = lab_session(random_sensor("g", rng=rng), n_poses=24, rng=rng)
    write_table(folder / "session.csv", sim.recording, names=("x (g)", "y (g)", "z (g)"))
    truth = json.dumps(sim.truth.to_dict(), indent=2) + "\n"
    atomic_write_text(folder / "truth.json", truth)
    return [folder / "session.csv", folder / "truth.json"]


def _imu(folder: Path) -> list[Path]:
    from .gyro import imu_session
    from .io.writers import write_table

    sim = imu_session(rng=np.random.default_rng(2020))
    write_table(folder / "imu.csv", sim.recording)
    return [folder / "imu.csv"]


def _wrist(folder: Path) -> list[Path]:
    from .simulate import free_living, random_sensor, write_cwa

    free = free_living(random_sensor("g", rng=4), hours=24.0, fs=25.0, rng=4)
    write_cwa(folder / "wrist.cwa", free.recording)
    return [folder / "wrist.cwa"]


#: Each example's name and the function that writes it (with the files beside it).
EXAMPLES: dict[str, Callable[[Path], list[Path]]] = {
    "seed_rows.csv": _seed_rows,
    "session.csv": _session,
    "imu.csv": _imu,
    "wrist.cwa": _wrist,
}


def write_examples(folder: str | Path, *, only: Iterable[str] | None = None) -> list[Path]:
    """Write the documentation's example files into `folder` (created if its parent exists).

    Parameters
    ----------
    folder
        Where to write; existing files of the same names are replaced (each written to a
        temporary file first, then renamed).
    only
        Names from `EXAMPLES` to write (default: all of them).

    Returns
    -------
    list of Path
        The files written, in `EXAMPLES` order.
    """
    folder = Path(folder)
    names = list(EXAMPLES) if only is None else list(only)
    unknown = [n for n in names if n not in EXAMPLES]
    if unknown:
        raise InputError(f"no example named {unknown[0]!r}: the examples are "
                         + ", ".join(EXAMPLES))
    if not folder.parent.is_dir():
        raise InputError(f"{folder.parent} is not a folder: give a folder whose parent exists")
    if folder.exists() and not folder.is_dir():
        raise InputError(f"{folder} is a file, not a folder: give a folder for the examples")
    folder.mkdir(exist_ok=True)
    written: list[Path] = []
    for name in EXAMPLES:
        if name in names:
            written += EXAMPLES[name](folder)
    return written
