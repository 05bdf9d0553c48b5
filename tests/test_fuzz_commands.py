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
# every output flag of every command, given the path of one of the command's inputs
def _base(d: Path) -> dict[str, tuple[list[str], list[Path]]]:
    """Per command: a command line naming its inputs, and those inputs (the paths an
    output flag is given in turn)."""
    rec, cal, noise = d / "rec.csv", d / "cal.json", d / "noise.json"
    return {
        "calibrate": (["calibrate", rec, "--gyro", noise, "--sections", d / "sections.json"],
                      [rec, noise, d / "sections.json"]),
        "apply": (["apply", cal, rec], [cal, rec]),
        "still": (["still", rec], [rec]),
        "live": (["live", f"serial://{rec}"], [rec]),
        "simulate": (["simulate", "lab"], []),
        "demo": (["demo"], []),
        "noise": (["noise", rec, "--calibration", cal], [rec, cal]),
        "export": (["export", cal, "--format", "json", "--noise", noise], [cal, noise]),
        "report": (["report", rec], [rec]),
        "batch": (["batch", rec], [rec]),
    }


# outputs a command needs besides the one under test (fresh names in the output folder)
_REQUIRED = {"apply": {"-o": "applied.csv"}, "report": {"-o": "report.html"},
             "batch": {"--out": "results"}}


def _output_flags() -> dict[str, list[str]]:
    """Per command, its output flags, as its parser declares them (`output_flag`)."""
    parser = _parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return {name: [a.option_strings[0] for a in output_flags(p)]
            for name, p in sub.choices.items()}


def _cases() -> list[tuple[str, str, int]]:
    flags = _output_flags()
    n_inputs = {cmd: len(ins) for cmd, (_, ins) in _base(Path()).items()}
    return [(cmd, flag, i) for cmd, fl in flags.items() for flag in fl
            for i in range(n_inputs.get(cmd, 0))]


def test_the_parsers_declare_every_output_flag():
    flags = _output_flags()
    expected = {"demo": {"--files"}, "calibrate": {"-o", "--report"}, "apply": {"-o"},
                "still": {"-o"},
                "live": {"-o", "--report"}, "simulate": {"-o", "--truth"},
                "noise": {"--plot", "--kalibr"}, "export": {"-o"},
                "report": {"-o", "--calibration-out"}, "batch": {"--out", "--ggir-coefficients"}}
    for cmd, want in expected.items():
        assert want <= set(flags[cmd]), (cmd, flags[cmd])
    assert set(_base(Path())) >= {cmd for cmd, fl in flags.items() if fl}  # all covered


def _argv(cmd: str, d: Path, out: Path, given: dict[str, Path]) -> list[str]:
    argv, _ = _base(d)[cmd]
    required = {flag: out / name for flag, name in _REQUIRED.get(cmd, {}).items()}
    return [str(a) for a in argv] + [str(x) for flag, path in {**required, **given}.items()
                                     for x in (flag, path)]


def _snapshot(*folders: Path) -> dict[Path, str]:
    return {p: sha256(p) for f in folders for p in sorted(f.rglob("*")) if p.is_file()}


@pytest.mark.parametrize("cmd, flag, which", _cases())
def test_an_output_flag_given_an_inputs_path_is_refused_before_any_work(
        inputs, tmp_path, capsys, cmd, flag, which):
    out = tmp_path / "out"
    out.mkdir()
    target = _base(inputs)[cmd][1][which]
    before = _snapshot(inputs)
    code, _, err = cli_call(capsys, *_argv(cmd, inputs, out, {flag: target}))
    line = _one_error_line(err)
    assert code == 2 and str(target.name) in line, line
    assert "would overwrite" in line or (flag == "--out" and "is a file" in line), line
    assert _snapshot(inputs) == before  # the inputs untouched
    assert not list(out.iterdir())  # nothing written, not even a temporary


@pytest.mark.parametrize("cmd, flags", [(cmd, fl) for cmd, fl in _output_flags().items()
                                        if len(fl) >= 2])
def test_two_outputs_on_one_name_are_refused(inputs, tmp_path, capsys, cmd, flags):
    out = tmp_path / "out"
    out.mkdir()
    same = out / "same.json"
    code, _, err = cli_call(capsys, *_argv(cmd, inputs, out, dict.fromkeys(flags[:2], same)))
    line = _one_error_line(err)
    assert code == 2, line
    assert "name the same file" in line or "is the results' folder" in line, line
    assert not list(out.iterdir())


def test_live_refuses_to_overwrite_the_file_on_standard_input(inputs, capsys, monkeypatch):
    rec = inputs / "rec.csv"
    before = sha256(rec)
    with rec.open() as fh:
        monkeypatch.setattr(sys, "stdin", fh)
        code, _, err = cli_call(capsys, "live", "-", "--fs", "100", "-o", rec)
    assert code == 2 and "-o would overwrite the standard input" in _one_error_line(err)
    assert sha256(rec) == before


# ---------------------------------------------------------------------------------------
# batch: its folder, its inputs and GGIR's table, checked before any work
@pytest.fixture
def no_work(monkeypatch: pytest.MonkeyPatch) -> None:
    """Fail the test if the batch gets as far as running anything."""
    from accelcal import batch as batch_module

    def run_jobs(*args, **kwargs):
        raise AssertionError("the batch started working")

    monkeypatch.setattr(batch_module, "_run", run_jobs)


@pytest.mark.parametrize("table, message", [
    ("rec.csv", "--ggir-coefficients {rec} would overwrite the input"),
    ("/dev/null", "is a character device"),
    ("results/summary.csv", "is the name of one of the batch's own outputs"),
    ("results/rec.cal.json", "is the name of one of the batch's own outputs"),
    ("results", "is the results' folder"),
    ("", "the name of GGIR's coefficient table is empty"),
    ("no/such/g.csv", "its folder does not exist"),
])
def test_batch_refuses_a_ggir_table_it_cannot_or_must_not_write(
        inputs, capsys, no_work, table, message):
    rec = inputs / "rec.csv"
    before = sha256(rec)
    target = table if table in ("", "/dev/null") else str(inputs / table)
    code, _, err = cli_call(capsys, "batch", rec, "--out", inputs / "results",
                            "--ggir-coefficients", target)
    line = _one_error_line(err)
    assert code == 2 and message.format(rec=rec.resolve()) in line, line
    assert sha256(rec) == before
    assert not (inputs / "results").exists()


def test_an_earlier_ggir_table_matched_again_is_left_out_another_file_is_refused(inputs):
    from accelcal._errors import InputError
    from accelcal.batch import _without_ggir_table, expand_inputs
    from accelcal.ggir import COLUMNS

    table = inputs / "coefficients.csv"
    table.write_text(",".join(COLUMNS) + "\nrec.csv,FALSE\n")
    files = expand_inputs(str(inputs / "*.csv"))
    assert str(table.resolve()) in files
    assert _without_ggir_table(files, table.resolve()) == [str((inputs / "rec.csv").resolve())]
    with pytest.raises(InputError, match="would overwrite the input"):
        _without_ggir_table(files, (inputs / "rec.csv").resolve())


@pytest.mark.parametrize("out, message", [
    ("", "the name of the results' folder is empty"),
    ("rec.csv/sub", "rec.csv is a file, not a folder"),
    ("no/such/deep/folder", "does not exist; give a folder in an existing one"),
    ("rec.csv", "is a file; give a folder"),
])
def test_batch_refuses_an_output_folder_it_cannot_make(inputs, capsys, no_work, out, message):
    before = _snapshot(inputs)
    code, _, err = cli_call(capsys, "batch", inputs / "rec.csv", "--out",
                            out and inputs / out)
    line = _one_error_line(err)
    assert code == 2 and message in line, line
    assert _snapshot(inputs) == before and not (inputs / "no").exists()


def test_batch_refuses_a_folder_it_cannot_write_in(inputs, capsys, no_work):
    out = inputs / "results"
    (out / ".accelcal-batch.lock").mkdir(parents=True)  # root writes anywhere: not here
    code, _, err = cli_call(capsys, "batch", inputs / "rec.csv", "--out", out)
    line = _one_error_line(err)
    assert code == 2 and "cannot write in the output folder" in line, line
    assert sorted(p.name for p in out.iterdir()) == [".accelcal-batch.lock"]  # as it was


def test_batch_refuses_a_named_pipe_and_leaves_no_folder(inputs, capsys, no_work):
    if not hasattr(os, "mkfifo"):
        pytest.skip("no named pipes here")
    fifo = inputs / "live.csv"
    os.mkfifo(fifo)
    code, _, err = cli_call(capsys, "batch", fifo, inputs / "rec.csv", "--out",
                            inputs / "results")
    line = _one_error_line(err)
    assert code == 2 and "is a named pipe (FIFO)" in line, line
    assert not (inputs / "results").exists()


def test_batch_refuses_an_input_named_like_its_own_output(inputs, capsys, no_work):
    out = inputs / "results"
    out.mkdir()
    shutil.copy(inputs / "rec.csv", out / "summary.csv")  # a recording of that name
    before = sha256(out / "summary.csv")
    code, _, err = cli_call(capsys, "batch", inputs / "rec.csv", out / "summary.csv",
                            "--out", out)
    assert code == 2 and "is the name of one of the batch's own outputs" in \
        _one_error_line(err)
    assert sha256(out / "summary.csv") == before


# ---------------------------------------------------------------------------------------
# batch: schedulers that cannot serve
@contextlib.contextmanager
def _server(answer: bytes | None) -> Iterator[str]:
    """A TCP port on loopback: it answers every connection with `answer`, or, for None,
    accepts connections (the kernel's backlog) and never answers."""
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(16)
    stop = threading.Event()

    def serve() -> None:
        srv.settimeout(0.1)
        while not stop.is_set():
            try:
                conn, _ = srv.accept()
            except OSError:
                continue
            with conn:
                conn.sendall(answer)

    thread = threading.Thread(target=serve, daemon=True)
    if answer is not None:
        thread.start()
    try:
        yield f"tcp://127.0.0.1:{srv.getsockname()[1]}"
    finally:
        stop.set()
        if thread.is_alive():
            thread.join()
        srv.close()


def _closed_port() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp://127.0.0.1:{s.getsockname()[1]}"


@pytest.mark.parametrize("answer, message", [
    (None, "accepted the connection but sent nothing within 0.5 s"),
    (b"HTTP/1.1 400 Bad Request\r\nContent-Length: 0\r\n\r\n" + b"\xff" * 64,
     "does not speak Dask's protocol (it sent 'HTTP/1.1 400 Bad Request')"),
    (b"", "closed the connection without answering"),
])
def test_batch_refuses_a_scheduler_that_is_silent_or_not_dask(inputs, capsys, answer, message):
    pytest.importorskip("distributed")
    with _server(answer) as address:
        code, _, err = cli_call(capsys, "batch", inputs / "rec.csv", "--out",
                                inputs / "results", "--scheduler", address, "--timeout", "0.5")
    line = _one_error_line(err)
    assert code == 2 and f"cannot reach the Dask scheduler at {address}: " in line, line
    assert message in line and "Unable to allocate" not in line, line
    assert not (inputs / "results").exists()  # the folder it made is gone again


@pytest.mark.parametrize("address, message", [
    (_closed_port(), "(connection refused)"),
    ("tcp://127.0.0.1", "missing port number"),
    ("tcp://no-such-host.invalid:8786", "unknown host no-such-host.invalid"),
])
def test_batch_refuses_a_scheduler_it_cannot_reach(inputs, capsys, address, message):
    pytest.importorskip("distributed")
    code, _, err = cli_call(capsys, "batch", inputs / "rec.csv", "--out", inputs / "results",
                            "--scheduler", address, "--timeout", "2")
    line = _one_error_line(err)
    assert code == 2 and message in line, line
    assert not (inputs / "results").exists()


def test_a_connection_that_never_completes_times_out(monkeypatch):
    from accelcal import _scheduler

    def black_hole(address, timeout):
        raise TimeoutError  # what a dropped SYN (10.255.255.1, a firewall) comes to

    monkeypatch.setattr(_scheduler.socket, "create_connection", black_hole)
    assert _scheduler._first_answer("10.255.255.1", 8786, 0.5).startswith(
        "no connection within 0.5 s (the host is down")


@pytest.mark.parametrize("timeout", ["0", "-1", "nan", "inf"])
def test_batch_timeout_must_be_a_positive_number(inputs, capsys, no_work, timeout):
    code, _, err = cli_call(capsys, "batch", inputs / "rec.csv", "--out", inputs / "results",
                            "--timeout", timeout)
    assert code == 2 and "--timeout SECONDS must be a positive number" in _one_error_line(err)


# ---------------------------------------------------------------------------------------
# Ctrl-C while the local cluster starts
def test_interrupts_are_held_until_the_block_ends_and_children_keep_them_blocked():
    from accelcal._scheduler import interrupts_deferred

    if not hasattr(signal, "pthread_sigmask"):
        pytest.skip("signals cannot be blocked here")
    probe = "import signal; print(signal.SIGINT in signal.pthread_sigmask(signal.SIG_BLOCK, []))"
    handler = signal.getsignal(signal.SIGINT)
    with pytest.raises(KeyboardInterrupt), interrupts_deferred():
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.05)  # would raise here, were it not held
        child = subprocess.run([sys.executable, "-c", probe], capture_output=True,
                               text=True, check=True).stdout.strip()
        reached_the_end = True
    assert reached_the_end and child == "True"
    assert signal.getsignal(signal.SIGINT) is handler
    assert signal.SIGINT not in signal.pthread_sigmask(signal.SIG_BLOCK, [])


def _children(pid: int) -> list[str]:
    kids = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        with contextlib.suppress(OSError):
            kids += (task / "children").read_text().split()
    return kids


def _alive_in_group(pgid: int) -> list[str]:
    found = subprocess.run(["pgrep", "-g", str(pgid)], capture_output=True, text=True)
    alive = []
    for pid in found.stdout.split():
        with contextlib.suppress(OSError):
            state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
            if state != "Z":  # a zombie is gone, its parent just has not reaped it
                alive.append(pid)
    return alive


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/task").exists() or shutil.which("pgrep") is None,
                    reason="needs Linux's /proc and pgrep")
def test_ctrl_c_while_the_local_cluster_starts_says_one_line(inputs):
    """A terminal's Ctrl-C reaches the whole process group: the driver and the worker
    processes it is starting. It once printed 'Nanny failed to start' and
    'AssertionError: Status.init' tracebacks and left the lock in a new folder."""
    pytest.importorskip("distributed")
    exe = shutil.which("accelcal")
    if exe is None:
        pytest.skip("the accelcal command is not installed")
    proc = subprocess.Popen(
        [exe, "batch", str(inputs / "rec.csv"), "--out", str(inputs / "results"),
         "--workers", "1"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        start_new_session=True, preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        deadline = time.monotonic() + 120
        while proc.poll() is None and not _children(proc.pid) and time.monotonic() < deadline:
            time.sleep(0.01)
        assert proc.poll() is None, "the batch ended before it started its workers"
        os.killpg(proc.pid, signal.SIGINT)  # workers are starting: the cluster is half up
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 130 and err.strip() == "accelcal: interrupted", err
    assert not (inputs / "results").exists()
    deadline = time.monotonic() + 20
    while _alive_in_group(proc.pid) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not _alive_in_group(proc.pid)  # no worker outlives the batch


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
    """16 processes of `accelcal info` on a whitespace-separated file (imu_tk's Xsens
    recording when present): every one exits 0. The abort this guards against came about
    once in 300 runs; `test_whitespace_text_reaches_arrow_as_arrows_own_buffers` checks its
    cause on every run, and benchmarks/bench_exit.py runs 300 processes."""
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
        results = list(pool.map(once, range(16)))
    failed = [(code, err) for code, err in results if code]
    assert not failed, failed[0]
