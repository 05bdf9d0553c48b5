"""Simulated sensors whose truth lies in a given model's family (for recovery tests)."""

from __future__ import annotations

import contextlib
import hashlib
import tracemalloc
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from accelcal import simulate
from accelcal.model import Calibration


def sensor_in_model(model: str, units: str = "g", *, rng: int = 0, noise_mg: float = 4.0,
                    temperature: bool = False) -> simulate.Sensor:
    """A random sensor whose true calibration the `model` can express exactly."""
    s = simulate.random_sensor(units, rng=rng, noise_mg=noise_mg, temperature=temperature)
    t = s.truth
    if model == "full":
        return s
    base = replace(t, temperature=None).canonical()
    m = base.matrix
    if model == "gain":
        m = np.diag(np.diag(m))
    elif model == "sphere":
        m = np.eye(3) * np.mean(np.diag(m))
    centre = t.centre
    truth = Calibration(m, -m @ centre, model=model, units="g", gravity=1.0,
                        raw_units=units, temperature=t.temperature)
    return replace(s, truth=truth)


def params(cal: Calibration) -> np.ndarray:
    """Matrix entries then offsets (12,)."""
    return np.concatenate([cal.matrix.ravel(), cal.offset])


def sigmas(res) -> np.ndarray:
    """1-sigma of the same 12 numbers."""
    return np.concatenate([res.uncertainty.matrix.ravel(), res.uncertainty.offset])


# -- real recordings beside the repository (../shared/realdata) and streamed memory ------
REAL = Path(__file__).resolve().parents[2] / "shared" / "realdata"
needs_real = pytest.mark.skipif(not REAL.is_dir(), reason="../shared/realdata is absent")


def real(rel: str) -> Path:
    """A file of ../shared/realdata; skip the test when it is absent."""
    p = REAL / rel
    if not p.exists():
        pytest.skip(f"{rel} is absent")
    return p


def traced_pass(open_stream) -> tuple[Any, int, Any, int, int]:
    """Open a stream and read it through under tracemalloc: (stream, samples, last chunk,
    peak while opening, peak while iterating), peaks in bytes."""
    tracemalloc.start()
    try:
        stream = open_stream()
        _, open_peak = tracemalloc.get_traced_memory()
        tracemalloc.reset_peak()
        n, last = 0, None
        for chunk in stream:
            n += len(chunk)
            last = chunk
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    return stream, n, last, open_peak, peak


# -- the command line in tests ------------------------------------------------------------
def cli_call(capsys: pytest.CaptureFixture[str], *argv: object) -> tuple[int, str, str]:
    """Run `accelcal` with `argv`: (exit code, stdout, stderr)."""
    from accelcal.cli import run

    code = run([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def sha256(path: Path) -> str:
    """The SHA-256 of a file (to show an input unchanged)."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


@contextlib.contextmanager
def local_client(n_workers: int) -> Iterator[Any]:
    """A Dask client of an in-process cluster of `n_workers` one-thread workers (batch
    tests). Its workers are threads of this process, which share the warning filters: a
    module whose files raise warnings takes one worker."""
    distributed = pytest.importorskip("distributed")
    cluster = distributed.LocalCluster(
        n_workers=n_workers, threads_per_worker=1, processes=False, dashboard_address=None,
        scheduler_kwargs={"dashboard": False, "dashboard_address": "127.0.0.1:0"})
    c = distributed.Client(cluster)
    try:
        yield c
    finally:
        c.close()
        cluster.close()


# -- kalibr's imu.yaml ------------------------------------------------------------------
def kalibr_noise_arg(units: str = "g", **over: Any) -> dict[str, Any]:
    """A complete `noise` argument of a kalibr export: both sensors' readings and the rate."""
    d: dict[str, Any] = {
        "noise_density": 1e-4, "random_walk": 2e-6, "units": units, "update_rate": 200.0,
        "gyroscope": {"noise_density": 2e-4, "random_walk": 3e-6, "units": "rad/s"}}
    d.update(over)
    return d


KALIBR_KEYS = ("rostopic", "update_rate", "accelerometer_noise_density",
               "accelerometer_random_walk", "gyroscope_noise_density", "gyroscope_random_walk")


def kalibr_load(text: str) -> dict[str, Any]:
    """Load an imu.yaml as kalibr's ``ImuParameters`` does (kalibr_common/ConfigReader.py,
    restated here): PyYAML's safe loader; every one of the six keys present; `rostopic` a
    string; `update_rate` and the four noise values positive numbers. Returns the values
    and, as kalibr derives them, the discrete-time sigmas ``density / sqrt(1 / rate)``."""
    yaml = pytest.importorskip("yaml")
    data = yaml.safe_load(text)
    assert isinstance(data, dict), f"kalibr reads a mapping, got {data!r}"
    missing = [k for k in KALIBR_KEYS if k not in data]
    assert not missing, f"kalibr: Field {missing} missing in file"
    assert isinstance(data["rostopic"], str), "kalibr: rostopic has to be a string"
    for key in KALIBR_KEYS[1:]:
        v = data[key]
        assert isinstance(v, (int, float)) and not isinstance(v, bool), f"{key} = {v!r}"
        assert v > 0.0, f"kalibr: invalid {key}"
    rate = data["update_rate"]
    return {**data,
            "accelerometer_discrete": data["accelerometer_noise_density"] / (1.0 / rate) ** 0.5,
            "gyroscope_discrete": data["gyroscope_noise_density"] / (1.0 / rate) ** 0.5}
