"""Bad input to the commands, as a careful tester gives it: output paths that are inputs,
batch runs that cannot start (schedulers that refuse, stay silent or speak another
protocol, named pipes, unusable folders, Ctrl-C while the local cluster starts), live
sources that are not sources, and the exit of the process itself.

Each ends in one line and the command's exit code (2 bad input, 130 interrupted), with no
traceback, no partial output, no folder left behind, and the inputs untouched.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from accelcal import simulate
from accelcal.cli import run
from accelcal.cli._main import _parser
from accelcal.cli._options import output_flags
from accelcal.io import write_table
from helpers import REAL, cli_call, sha256


def _one_error_line(err: str) -> str:
    """The single line of stderr, checked to be accelcal's error (no traceback)."""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("accelcal: error: "), err
    return lines[0]


@pytest.fixture(scope="module")
def originals(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A recording, its calibration and a noise file, made once (copied per test)."""
    d = tmp_path_factory.mktemp("originals")
    write_table(d / "rec.csv", simulate.lab_session(n_poses=16, rng=1).recording)
    assert run(["calibrate", str(d / "rec.csv"), "-o", str(d / "cal.json")]) == 0
    (d / "noise.json").write_text('{"units": "g", "axes": {"x": {}}}\n')
    (d / "sections.json").write_text("[]\n")
    return d


@pytest.fixture
def inputs(originals: Path, tmp_path: Path) -> Path:
    d = tmp_path / "in"
    shutil.copytree(originals, d)
    return d


# ---------------------------------------------------------------------------------------
# live sources
@pytest.mark.parametrize("source, message", [
    ("udp://[::1:5005", "not a valid source (Invalid IPv6 URL)"),
    ("udp://127.0.0.1:99999", "not a valid source (Port out of range"),
    ("udp://127.0.0.1", "give the port to listen on"),
    ("serial:///dev/x?baud=abc", "baud must be one positive whole number"),
    ("serial:///dev/x?baud=-1", "baud must be one positive whole number"),
    ("serial:///dev/x?baud=0", "baud must be one positive whole number"),
    ("serial:///dev/x?baud=9600&baud=115200", "baud must be one positive whole number"),
    ("serial:///dev/x?speed=9600", "a serial source takes only baud=N"),
    ("serial://dev/ttyUSB0", "three slashes"),
    ("tcp://127.0.0.1:5005", "not a live source"),
    ("recording.csv", "not a live source"),
])
def test_live_refuses_a_source_that_is_not_one_saying_what_one_looks_like(
        capsys, source, message):
    code, _, err = cli_call(capsys, "live", source, "--fs", "100")
    line = _one_error_line(err)
    assert code == 2 and message in line, line
    assert "serial:///dev/ttyUSB0?baud=115200" in line or "udp://" in line, line


def test_live_sources_parse_as_they_are_written():
    from accelcal.cli.live import source_of

    assert source_of("-").kind == "stdin"
    s = source_of("serial:///dev/ttyACM0?baud=921600")
    assert (s.kind, s.path, s.baud) == ("serial", "/dev/ttyACM0", 921600)
    assert source_of("serial:///dev/ttyACM0").baud == 115200
    u = source_of("udp://[::1]:5005")
    assert (u.kind, u.host, u.port) == ("udp", "::1", 5005)
    assert source_of("udp://:5005").host == "0.0.0.0"


# ---------------------------------------------------------------------------------------
# the exit of the process: Arrow's threads never hold a Python object
def _whitespace_text(path: Path, rows: int) -> Path:
    """imu_tk's layout: ``t x y z`` separated by runs of blanks."""
    rng = np.random.default_rng(0)
    data = np.column_stack([0.03 + np.arange(rows) / 100.0,
                            33_000 + 300 * rng.standard_normal((rows, 3))])
    np.savetxt(path, data, fmt="%15.7e", delimiter="")
    return path


def test_whitespace_text_reaches_arrow_as_arrows_own_buffers(tmp_path, monkeypatch):
    """pyarrow's streaming reader over a Python file object let an Arrow thread release
    the file while the interpreter exited: 'terminate called without an active
    exception', exit 134, about once in 300 runs of `accelcal info` on such a file."""
    import pyarrow as pa
    import pyarrow.csv as pacsv

    from accelcal.io import read

    given = []
    for name in ("open_csv", "read_csv"):
        real = getattr(pacsv, name)
        monkeypatch.setattr(pacsv, name, lambda source, *a, _real=real, **kw: (
            given.append(source), _real(source, *a, **kw))[1])
    path = _whitespace_text(tmp_path / "session.mat", 30_000)  # 1.6 MB: two blocks
    rec = read(path)
    assert len(rec) == 30_000
    np.testing.assert_allclose(rec.acc[-1], np.loadtxt(path)[-1, 1:])
    assert given and all(isinstance(s, pa.NativeFile) and not isinstance(s, pa.PythonFile)
                         for s in given), given


@pytest.mark.slow
def test_info_exits_cleanly_every_time(tmp_path):
    """40 processes of `accelcal info` on a whitespace-separated file (imu_tk's Xsens
    recording when present): every one exits 0 (benchmarks/bench_exit.py runs 300)."""
    exe = shutil.which("accelcal")
    if exe is None:
        pytest.skip("the accelcal command is not installed")
    real = REAL / "imu_tk" / "xsens_acc.mat"
    path = real if real.exists() else _whitespace_text(tmp_path / "xsens.mat", 51_175)

    def once(_: int) -> tuple[int, str]:
        done = subprocess.run([exe, "info", str(path)], capture_output=True, text=True)
        return done.returncode, done.stderr

    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(2) as pool:
        results = list(pool.map(once, range(40)))
    failed = [(code, err) for code, err in results if code]
    assert not failed, failed[0]
