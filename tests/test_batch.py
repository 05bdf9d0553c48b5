"""`accelcal.batch`: many files on a Dask cluster, resumable, with a summary table.

Most tests share one in-process LocalCluster (threads, 2 workers) for speed; one runs the
default process-based local cluster, one a separately started `dask scheduler` and
`dask worker` on loopback.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

distributed = pytest.importorskip("distributed")
pl = pytest.importorskip("polars")

import accelcal  # noqa: E402
from accelcal import simulate  # noqa: E402
from accelcal._errors import InputError  # noqa: E402
from accelcal.batch import BatchProgress, batch, exit_code, expand_inputs  # noqa: E402
from accelcal.cli.batch import _ProgressPrinter  # noqa: E402
from accelcal.cli.batch import register as register_cli  # noqa: E402
from accelcal.io import read, write_table  # noqa: E402
from accelcal.model import Calibration  # noqa: E402
from helpers import local_client  # noqa: E402

GOOD = ("lab1.csv", "lab2.parquet", "lab3.csv")
BAD = {"corrupt.csv": "failed", "empty.csv": "failed", "few.csv": "refused"}


def _write_lab(path: Path, seed: int, n_poses: int = 16) -> None:
    write_table(path, simulate.lab_session(n_poses=n_poses, rng=seed).recording)


@pytest.fixture(scope="module")
def source(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("recordings")
    for seed, name in enumerate(GOOD, start=1):
        _write_lab(d / name, seed)
    _write_lab(d / "few.csv", 9, n_poses=3)  # too few poses: refused
    (d / "corrupt.csv").write_bytes(np.random.default_rng(0).bytes(4000))
    (d / "empty.csv").write_bytes(b"")
    return d


@pytest.fixture
def data(source: Path, tmp_path: Path) -> Path:
    """A private copy of the recordings (tests change them)."""
    d = tmp_path / "in"
    shutil.copytree(source, d)
    return d


@pytest.fixture(scope="module")
def client():
    with local_client(2) as c:
        yield c


def _events(store: list[BatchProgress]):
    return store.append


def _computed(events: list[BatchProgress]) -> list[str]:
    return [e.file for e in events if e.file is not None]


# ---------------------------------------------------------------------------------------
def test_batch_matches_single_file_calibration_and_reports_bad_files(data, tmp_path, client):
    out = tmp_path / "out"
    df = batch([str(data / "*.csv"), data / "lab2.parquet"], out, scheduler=client)
    assert isinstance(df, pl.DataFrame)
    verdicts = dict(zip((Path(f).name for f in df["file"]), df["verdict"], strict=True))
    assert verdicts == {**dict.fromkeys(GOOD, "ok"), **BAD}
    assert exit_code(df) == 4
    for name in GOOD:
        path = data / name
        single = accelcal.calibrate(path)
        doc = json.loads((out / f"{path.stem}.cal.json").read_text())
        cal = Calibration.from_dict(doc)
        np.testing.assert_allclose(cal.matrix, single.calibration.matrix, rtol=0, atol=1e-12)
        np.testing.assert_allclose(cal.offset, single.calibration.offset, rtol=0, atol=1e-12)
        np.testing.assert_allclose(doc["uncertainty"]["offset"], single.uncertainty.offset,
                                   rtol=0, atol=1e-12)
        assert doc["provenance"]["sha256"] == single.provenance["sha256"]
        row = df.filter(pl.col("file") == str(path.resolve())).row(0, named=True)
        assert row["samples"] == single.provenance["samples"]
        assert row["still_periods"] == single.diagnostics.n_periods
        assert row["error_after_mg"] == pytest.approx(single.diagnostics.rms_after_mg, 1e-12)
        assert row["error_before_mg"] > row["error_after_mg"]
        assert row["uncertainty_mg"] == pytest.approx(
            1000 * float(np.max(single.uncertainty.offset)), 1e-12)
        assert row["sha256"] == single.provenance["sha256"]
        assert row["hours"] == pytest.approx(row["samples"] / 100.0 / 3600, rel=1e-6)
    messages = dict(zip((Path(f).name for f in df["file"]), df["message"], strict=True))
    assert "binary" in messages["corrupt.csv"]
    assert "empty" in messages["empty.csv"]
    assert "still periods" in messages["few.csv"]
    for name in BAD:
        assert not (out / f"{Path(name).stem}.cal.json").exists()
    on_disk = pl.read_parquet(out / "summary.parquet")
    assert on_disk.sort("file").equals(df.sort("file"))
    assert pl.read_csv(out / "summary.csv").height == len(df)
    assert not list(out.glob(".*.tmp"))


def test_rerun_skips_done_files_and_redoes_changed_ones(data, tmp_path, client):
    out = tmp_path / "out"
    pattern = str(data / "*")
    batch(pattern, out, scheduler=client)
    stamps = {p.name: p.stat().st_mtime_ns for p in out.glob("*.cal.json")}

    events: list[BatchProgress] = []
    df = batch(pattern, out, scheduler=client, progress=_events(events))
    assert _computed(events) == []
    assert events[0].skipped == events[0].total == len(GOOD) + len(BAD)
    assert {p.name: p.stat().st_mtime_ns for p in out.glob("*.cal.json")} == stamps
    assert exit_code(df) == 4

    # touched but the same bytes: a worker checks the hash, nothing is computed again
    st = (data / "lab1.csv").stat()
    os.utime(data / "lab1.csv", ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))
    events.clear()
    df = batch(pattern, out, scheduler=client, progress=_events(events))
    assert _computed(events) == [str((data / "lab1.csv").resolve())]
    assert (out / "lab1.cal.json").stat().st_mtime_ns == stamps["lab1.cal.json"]
    row = df.filter(pl.col("file").str.ends_with("lab1.csv")).row(0, named=True)
    assert row["mtime_ns"] == st.st_mtime_ns + 10**9

    # new content: computed again, the others skipped
    _write_lab(data / "lab3.csv", 42)
    events.clear()
    df = batch(pattern, out, scheduler=client, progress=_events(events))
    assert _computed(events) == [str((data / "lab3.csv").resolve())]
    assert events[0].skipped == len(GOOD) + len(BAD) - 1
    single = accelcal.calibrate(data / "lab3.csv")
    cal = Calibration.load(out / "lab3.cal.json")
    np.testing.assert_allclose(cal.matrix, single.calibration.matrix, rtol=0, atol=1e-12)

    # other options: everything again; --retry-failed: the failed and refused ones
    events.clear()
    df = batch(pattern, out, scheduler=client, model="gain", progress=_events(events))
    assert len(_computed(events)) == len(GOOD) + len(BAD)
    assert json.loads(df["options"][0])["model"] == "gain"
    events.clear()
    batch(pattern, out, scheduler=client, model="gain", retry_failed=True,
          progress=_events(events))
    assert sorted(Path(f).name for f in _computed(events)) == sorted(BAD)


def test_a_file_that_becomes_unreadable_loses_its_json(data, tmp_path, client):
    out = tmp_path / "out"
    df = batch(data / "lab1.csv", out, scheduler=client)
    assert exit_code(df) == 0
    (data / "lab1.csv").write_bytes(b"\x00\x01garbage")
    df = batch(data / "lab1.csv", out, scheduler=client)
    assert df["verdict"].to_list() == ["failed"]
    assert not (out / "lab1.cal.json").exists()


def test_apply_writes_calibrated_parquet(data, tmp_path, client):
    out = tmp_path / "out"
    batch([data / "lab1.csv", data / "lab2.parquet"], out, scheduler=client)
    assert not list(out.glob("*.calibrated.parquet"))
    events: list[BatchProgress] = []
    df = batch([data / "lab1.csv", data / "lab2.parquet"], out, scheduler=client, apply=True,
               progress=_events(events))
    assert len(_computed(events)) == 2  # asked for outputs they did not have
    assert df["calibrated"].to_list() == ["lab1.calibrated.parquet", "lab2.calibrated.parquet"]
    for name in ("lab1.csv", "lab2.parquet"):
        raw = read(data / name)
        cal = Calibration.load(out / f"{Path(name).stem}.cal.json")
        got = pl.read_parquet(out / f"{Path(name).stem}.calibrated.parquet")
        np.testing.assert_allclose(got.select("x", "y", "z").to_numpy(), cal.apply(raw.acc),
                                   rtol=0, atol=1e-12)
        np.testing.assert_allclose(got["time"].to_numpy(), raw.time, rtol=0, atol=1e-12)
    events.clear()
    batch([data / "lab1.csv", data / "lab2.parquet"], out, scheduler=client, apply=True,
          progress=_events(events))
    assert _computed(events) == []


def test_interrupt_keeps_finished_rows_and_no_partial_files(data, tmp_path, client):
    out = tmp_path / "out"

    def stop_after_first(p: BatchProgress) -> None:
        if p.file is not None:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        batch(str(data / "*"), out, scheduler=client, progress=stop_after_first)
    done = pl.read_parquet(out / "summary.parquet")
    assert 1 <= len(done) < len(GOOD) + len(BAD)
    time.sleep(0.5)  # tasks already running on the workers finish their atomic writes
    assert not list(out.glob(".*.tmp"))
    events: list[BatchProgress] = []
    df = batch(str(data / "*"), out, scheduler=client, progress=_events(events))
    assert events[0].skipped >= len(done)
    assert len(df) == len(GOOD) + len(BAD)


def test_names_unique_and_stable_and_own_outputs_excluded(tmp_path, client):
    for sub in ("a", "b"):
        (tmp_path / sub).mkdir()
        _write_lab(tmp_path / sub / "rec.csv", 1 if sub == "a" else 2)
    out = tmp_path / "out"
    df = batch(str(tmp_path / "*" / "rec.csv"), out, scheduler=client, apply=True)
    names = df["name"].to_list()
    assert names[0] == "rec" and names[1].startswith("rec-") and len(set(names)) == 2
    # globbing the output folder too does not feed the outputs back in
    df2 = batch([str(tmp_path / "*" / "rec.csv"), str(out / "*")], out, scheduler=client)
    assert df2["name"].to_list() == names
    from accelcal.io.files import _temp_prefix

    gone = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True).stdout.strip()
    stale = out / f"{_temp_prefix(out / 'rec.cal.json', gone)}x1y2z3w4.tmp"  # a killed worker's
    live = out / f"{_temp_prefix(out / 'rec.cal.json', os.getpid())}a1b2c3d4.tmp"  # still writing
    other = out / ".notes.cal.json.backup.tmp"  # not accelcal's
    for f in (stale, live, other):
        f.write_text("half")
    batch(str(tmp_path / "*" / "rec.csv"), out, scheduler=client)
    assert not stale.exists() and live.exists() and other.exists()


def test_input_and_option_errors(tmp_path):
    with pytest.raises(InputError, match="no files match"):
        expand_inputs([str(tmp_path / "*.csv")])
    with pytest.raises(InputError, match="no such file"):
        expand_inputs([tmp_path / "missing.csv"])
    with pytest.raises(InputError, match="is a folder"):
        expand_inputs([tmp_path])
    (tmp_path / "x.csv").write_text("x,y,z\n")
    assert expand_inputs([tmp_path / "x.csv", str(tmp_path / "*.csv")]) == [
        str((tmp_path / "x.csv").resolve())]
    with pytest.raises(InputError, match="`model`"):
        batch(tmp_path / "x.csv", tmp_path / "out", model="cubic")
    with pytest.raises(InputError, match="`fs`"):
        batch(tmp_path / "x.csv", tmp_path / "out", fs=-1)
    with pytest.raises(InputError, match="`workers`"):
        batch(tmp_path / "x.csv", tmp_path / "out", workers=0)
    with pytest.raises(InputError, match="with a scheduler"):
        batch(tmp_path / "x.csv", tmp_path / "out", workers=2, scheduler="tcp://x:1")
    (tmp_path / "afile").write_text("")
    with pytest.raises(InputError, match="is a file"):
        batch(tmp_path / "x.csv", tmp_path / "afile")


def test_folder_in_use_is_refused(tmp_path):
    fcntl = pytest.importorskip("fcntl")
    (tmp_path / "x.csv").write_text("x,y,z\n")
    out = tmp_path / "out"
    out.mkdir()
    with (out / ".accelcal-batch.lock").open("a") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        with pytest.raises(InputError, match="another accelcal batch"):
            batch(tmp_path / "x.csv", out)


def test_missing_dask_says_how_to_install(tmp_path, monkeypatch):
    (tmp_path / "x.csv").write_text("x,y,z\n")
    monkeypatch.setitem(sys.modules, "distributed", None)
    with pytest.raises(InputError, match=r"accelcal\[batch\]"):
        batch(tmp_path / "x.csv", tmp_path / "out")


def test_unreachable_scheduler(tmp_path):
    (tmp_path / "x.csv").write_text("x,y,z\n")
    import dask

    with dask.config.set({"distributed.comm.timeouts.connect": "1s"}), \
            pytest.raises(InputError, match="cannot reach the Dask scheduler"):
        batch(tmp_path / "x.csv", tmp_path / "out", scheduler="tcp://127.0.0.1:1")


# ---------------------------------------------------------------------------------------
def _cli(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="accelcal")
    register_cli(parser.add_subparsers())
    return parser.parse_args(argv)


def test_cli(data, tmp_path, client, capsys):
    out = tmp_path / "out"
    addr = client.scheduler.address
    args = _cli(["batch", str(data / "lab*"), "--out", str(out), "--scheduler", addr,
                 "--apply", "--model", "gain", "--units", "m/s^2"])
    assert args.func(args) == 0
    shown = capsys.readouterr()
    assert "3 files: 3 ok" in shown.out
    assert "3/3 files, 3 calibrated, 0 failed, 0 remaining" in shown.err  # pipe: plain lines
    cal = Calibration.load(out / "lab1.cal.json")
    assert cal.model == "gain" and cal.units == "m/s^2"
    assert (out / "lab1.calibrated.parquet").exists()
    args = _cli(["batch", str(data / "*.csv"), "--out", str(out), "--scheduler", addr])
    assert args.func(args) == 4
    err = capsys.readouterr().err
    assert "corrupt.csv: failed:" in err and "few.csv: refused:" in err
    args = _cli(["batch", str(data / "lab1.csv"), "--out", str(out), "--scheduler", addr,
                 "--workers", "2"])
    with pytest.raises(InputError, match="with a scheduler"):
        args.func(args)


def test_progress_printer_terminal_and_pipe():
    def ev(rem, verdict=None):
        return BatchProgress(4, 1, 3 - rem, 0, 0, rem, 2.0, 1.0 * rem, "f.csv", verdict, "m")

    class Tty(io.StringIO):
        def isatty(self) -> bool:
            return True

    tty = Tty()
    p = _ProgressPrinter(tty)
    for rem in (2, 1, 0):
        p(ev(rem, "ok"))
        time.sleep(0.21)
    p.close()
    text = tty.getvalue()
    assert "\r" in text and "ETA 2s" in text and text.endswith("\n")
    assert "4/4 files, 3 calibrated, 0 failed, 1 up to date, 0 remaining" in text
    pipe = io.StringIO()
    p = _ProgressPrinter(pipe, every=60.0)
    for rem in (2, 1, 0):
        p(ev(rem, "ok" if rem else "failed"))
    lines = pipe.getvalue().splitlines()
    assert "\r" not in pipe.getvalue()
    assert lines[-2] == "accelcal: f.csv: failed: m" and lines[-1].endswith("0 remaining")
    assert len(lines) == 3  # first, the failure, last: quiet in between


# ---------------------------------------------------------------------------------------
def test_default_local_cluster_of_processes(data, tmp_path):
    out = tmp_path / "out"
    df = batch([data / "lab1.csv", data / "lab2.parquet", data / "corrupt.csv"], out,
               workers=2)
    assert df["verdict"].to_list() == ["ok", "ok", "failed"]
    single = accelcal.calibrate(data / "lab2.parquet")
    cal = Calibration.load(out / "lab2.cal.json")
    np.testing.assert_allclose(cal.matrix, single.calibration.matrix, rtol=0, atol=1e-12)


@pytest.mark.parametrize("workers, cpus, preset, want", [
    (2, 2, None, "1"), (1, 2, None, "2"), (2, 8, None, "4"), (3, 2, None, "1"),
    (2, 2, "3", "3")])
def test_local_workers_share_the_cpus_among_their_kernel_threads(
        data, tmp_path, monkeypatch, workers, cpus, preset, want):
    """Each worker process of the local cluster gets its share of the CPUs as its kernel
    threads (ACCELCAL_THREADS), unless the user set that already."""
    import distributed

    from accelcal import batch as batch_module

    seen = {}

    def fake_cluster(**kw):
        seen.update(kw)
        raise RuntimeError("no cluster in this test")

    monkeypatch.setattr(distributed, "LocalCluster", fake_cluster)
    monkeypatch.setattr(batch_module, "usable_cpus", lambda: cpus)
    if preset is None:
        monkeypatch.delenv("ACCELCAL_THREADS", raising=False)
    else:
        monkeypatch.setenv("ACCELCAL_THREADS", preset)
    files = [data / "lab1.csv", data / "lab2.parquet", data / "corrupt.csv"]
    with pytest.raises(InputError, match="cannot start a local Dask cluster"):
        batch(files, tmp_path / "out", workers=workers)
    assert seen["n_workers"] == workers and seen["env"] == {"ACCELCAL_THREADS": want}


@contextlib.contextmanager
def _dask_process(args: list[str], log: Path):
    with log.open("w") as fh:
        proc = subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_" + args[0],
                                 *args[1:]], stdout=fh, stderr=subprocess.STDOUT)
    try:
        yield proc
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def test_separately_started_scheduler_and_worker(data, tmp_path):
    info = tmp_path / "scheduler.json"
    with contextlib.ExitStack() as stack:
        stack.enter_context(_dask_process(
            ["scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
             "--scheduler-file", str(info)], tmp_path / "scheduler.log"))
        deadline = time.monotonic() + 30
        while not (info.exists() and info.stat().st_size) and time.monotonic() < deadline:
            time.sleep(0.1)
        if not (info.exists() and info.stat().st_size):
            pytest.skip("dask scheduler did not start within 30 s")
        address = json.loads(info.read_text())["address"]
        stack.enter_context(_dask_process(
            ["worker", address, "--nworkers", "1", "--nthreads", "1", "--no-dashboard"],
            tmp_path / "worker.log"))
        with distributed.Client(address, timeout="30s") as c:
            try:
                c.wait_for_workers(1, timeout=30)
            except TimeoutError:
                pytest.skip("dask worker did not start within 30 s")
        out = tmp_path / "out"
        df = batch([data / "lab1.csv", data / "few.csv"], out, scheduler=address)
        assert df["verdict"].to_list() == ["ok", "refused"]
        single = accelcal.calibrate(data / "lab1.csv")
        cal = Calibration.load(out / "lab1.cal.json")
        np.testing.assert_allclose(cal.offset, single.calibration.offset, rtol=0, atol=1e-12)


# ---------------------------------------------------------------------------------------
# resuming from the outputs themselves (what a kill leaves behind, simulated)
def _stamps(out: Path) -> dict[str, int]:
    """Modification times of the per-file outputs (not the summary, not hidden files)."""
    return {p.name: p.stat().st_mtime_ns for p in out.iterdir()
            if not p.name.startswith((".", "summary."))}


def _cut(path: Path) -> None:
    """Truncate `path` to half its bytes, as a write cut short would."""
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


@pytest.mark.parametrize("damage", ["deleted", "one row", "corrupt"])
def test_lost_summary_is_rebuilt_from_the_outputs_without_computing(
        data, tmp_path, client, damage):
    """Killed after the workers wrote their outputs but before the driver wrote their rows:
    the rerun trusts the outputs (calibrations and the refused and failed records)."""
    out = tmp_path / "out"
    pattern = str(data / "*")
    first = batch(pattern, out, scheduler=client, apply=True)
    assert sorted(p.name for p in out.glob("*.json")) == [
        "corrupt.failed.json", "empty.failed.json", "few.refused.json",
        "lab1.cal.json", "lab2.cal.json", "lab3.cal.json"]
    before = _stamps(out)
    summary = out / "summary.parquet"
    if damage == "deleted":
        summary.unlink()
        (out / "summary.csv").unlink()
    elif damage == "one row":
        first.head(1).write_parquet(summary)
    else:
        _cut(summary)
    events: list[BatchProgress] = []
    df = batch(pattern, out, scheduler=client, apply=True, progress=_events(events))
    assert _computed(events) == []
    assert events[-1].skipped == len(GOOD) + len(BAD)
    assert _stamps(out) == before  # nothing written again
    assert df.equals(first)
    assert pl.read_parquet(summary).sort("file").equals(first.sort("file"))
    assert pl.read_csv(out / "summary.csv").height == len(first)


def test_damaged_or_foreign_outputs_are_computed_again(data, tmp_path, client):
    out = tmp_path / "out"
    files = [data / "lab1.csv", data / "lab2.parquet", data / "lab3.csv", data / "few.csv"]
    batch(files, out, scheduler=client, apply=True)
    _cut(out / "lab1.calibrated.parquet")        # a hand-truncated calibrated recording
    _cut(out / "lab2.cal.json")                  # a calibration cut short
    shutil.copy(out / "lab1.cal.json", out / "lab3.cal.json")  # another input's
    _cut(out / "few.refused.json")               # a refusal cut short
    events: list[BatchProgress] = []
    df = batch(files, out, scheduler=client, apply=True, progress=_events(events))
    assert sorted(_computed(events)) == sorted(str(f.resolve()) for f in files)
    assert events[-1].rewritten == len(files)
    assert df["verdict"].to_list() == ["ok", "ok", "ok", "refused"]
    import pyarrow.parquet as pq

    for f in files[:3]:
        single = accelcal.calibrate(f)
        cal = Calibration.load(out / f"{f.stem}.cal.json")
        np.testing.assert_allclose(cal.matrix, single.calibration.matrix, rtol=0, atol=1e-12)
        rows = pq.ParquetFile(out / f"{f.stem}.calibrated.parquet").metadata.num_rows
        assert rows == single.provenance["samples"]
    doc = json.loads((out / "few.refused.json").read_text())
    assert doc["batch"]["verdict"] == "refused"
    assert doc["batch"]["sha256"] == df["sha256"][3]
    events.clear()
    batch(files, out, scheduler=client, apply=True, progress=_events(events))
    assert _computed(events) == []


def test_a_truncated_calibrated_recording_is_not_listed_without_apply(data, tmp_path, client):
    out = tmp_path / "out"
    batch(data / "lab1.csv", out, scheduler=client, apply=True)
    _cut(out / "lab1.calibrated.parquet")
    events: list[BatchProgress] = []
    df = batch(data / "lab1.csv", out, scheduler=client, progress=_events(events))
    assert _computed(events) == []  # the calibration itself is whole
    assert df["calibration"].to_list() == ["lab1.cal.json"]
    assert df["calibrated"].to_list() == [None]


def test_outcome_records_follow_the_verdict(data, tmp_path, client):
    """A file that turns from refused to calibrated and back keeps exactly one record."""
    out = tmp_path / "out"
    rec = data / "rec.csv"
    shutil.copy(data / "few.csv", rec)
    assert batch(rec, out, scheduler=client)["verdict"].to_list() == ["refused"]
    shutil.copy(data / "lab1.csv", rec)
    assert batch(rec, out, scheduler=client)["verdict"].to_list() == ["ok"]
    assert sorted(p.name for p in out.glob("rec.*")) == ["rec.cal.json"]
    shutil.copy(data / "corrupt.csv", rec)
    assert batch(rec, out, scheduler=client)["verdict"].to_list() == ["failed"]
    assert sorted(p.name for p in out.glob("rec.*")) == ["rec.failed.json"]
    doc = json.loads((out / "rec.failed.json").read_text())["batch"]  # names its input
    assert doc["file"] == str(rec.resolve()) and "binary" in doc["message"]


def test_a_rerun_words_the_read_back_rows_as_the_first_run_did(data, tmp_path, client,
                                                               capsys):
    """The rows of files up to date come from their records: their texts keep their hints,
    so the command line still writes them as flags, not as the library's keywords."""
    out = tmp_path / "out"
    argv = ["batch", str(data / "lab1.csv"), str(data / "lab2.parquet"), "--out", str(out),
            "--scheduler", client.scheduler.address, "--threshold", "0.00001"]
    args = _cli(argv)
    assert args.func(args) == 4
    assert "2 computed, 0 up to date" in capsys.readouterr().out
    first = pl.read_csv(out / "summary.csv")
    assert first["verdict"].to_list() == ["refused", "refused"]
    assert all("--threshold RAW" in m and "threshold=" not in m for m in first["message"])
    args = _cli(argv)
    assert args.func(args) == 4
    assert "0 computed, 2 up to date" in capsys.readouterr().out
    again = pl.read_csv(out / "summary.csv")
    for column in ("message", "reason", "warnings"):
        assert again[column].to_list() == first[column].to_list()


def _same_size_new_bytes(path: Path) -> None:
    """Change one digit of a CSV, keeping its size and modification time."""
    st = path.stat()
    text = bytearray(path.read_bytes())
    i = text.rindex(b"\n", 0, len(text) // 2) - 1  # the last digit of a line mid-file
    assert chr(text[i]).isdigit()
    text[i] = ord("1") if text[i] != ord("1") else ord("2")
    path.write_bytes(bytes(text))
    os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns))
    assert path.stat().st_size == st.st_size


def test_cli_verify_says_what_was_computed_verified_and_rewritten(data, tmp_path, client,
                                                                  capsys):
    out = tmp_path / "out"
    argv = ["batch", str(data / "lab1.csv"), str(data / "lab2.parquet"), str(data / "few.csv"),
            "--out", str(out), "--scheduler", client.scheduler.address, "--apply"]
    summary = out / "summary.csv"
    args = _cli(argv)
    assert args.func(args) == 4
    assert (f"3 files: 2 ok, 1 refused; 3 computed, 0 up to date, 0 rewritten -> {summary}"
            in capsys.readouterr().out)
    before = _stamps(out)
    args = _cli([*argv, "--verify"])
    assert args.func(args) == 4
    shown = capsys.readouterr()
    assert (f"3 files: 2 ok, 1 refused; 0 computed, 3 up to date (3 verified by SHA-256), "
            f"0 rewritten -> {summary}") in shown.out
    assert "3/3 files, 0 calibrated, 0 failed, 3 up to date, 0 remaining" in shown.err
    assert "refused:" not in shown.err  # not computed again: nothing new to announce
    assert _stamps(out) == before

    _same_size_new_bytes(data / "lab1.csv")
    args = _cli(argv)  # size and time unchanged: up to date without --verify
    assert args.func(args) == 4
    assert "0 computed, 3 up to date, 0 rewritten" in capsys.readouterr().out
    args = _cli([*argv, "--verify"])
    assert args.func(args) == 4
    assert ("1 computed, 2 up to date (2 verified by SHA-256), 1 rewritten"
            in capsys.readouterr().out)
    after = _stamps(out)
    assert {n for n in before if after[n] != before[n]} == {
        "lab1.cal.json", "lab1.calibrated.parquet"}
    single = accelcal.calibrate(data / "lab1.csv")
    cal = Calibration.load(out / "lab1.cal.json")
    np.testing.assert_allclose(cal.offset, single.calibration.offset, rtol=0, atol=1e-12)


def _whole(path: Path) -> bool:
    """True when an output of ours reads completely."""
    import pyarrow.parquet as pq

    if path.name.endswith(".parquet"):
        pq.read_table(path)
    elif path.name.endswith(".cal.json"):
        Calibration.load(path)
    else:
        json.loads(path.read_text())
    return True


@pytest.mark.skipif(not hasattr(os, "killpg"), reason="needs POSIX process groups")
def test_sigkill_mid_batch_leaves_whole_files_and_the_rerun_computes_only_the_rest(
        data, tmp_path, client):
    inputs = tmp_path / "many"
    inputs.mkdir()
    for i in range(8):
        shutil.copy(data / GOOD[i % 3], inputs / f"r{i}{Path(GOOD[i % 3]).suffix}")
    shutil.copy(data / "few.csv", inputs / "few.csv")
    out = tmp_path / "out"
    code = "import sys; from accelcal.cli import main; main(sys.argv[1:])"
    argv = ["batch", str(inputs / "*"), "--out", str(out), "--workers", "1", "--apply"]
    with (tmp_path / "batch.log").open("w") as log:
        proc = subprocess.Popen([sys.executable, "-c", code, *argv], stdout=log,
                                stderr=subprocess.STDOUT, start_new_session=True)
    try:
        deadline = time.monotonic() + 60
        while not list(out.glob("*.cal.json")) and proc.poll() is None \
                and time.monotonic() < deadline:
            time.sleep(0.005)
    finally:  # the driver, its cluster and its workers at once
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, 9)
        proc.wait(timeout=30)
    assert list(out.glob("*.cal.json")), (tmp_path / "batch.log").read_text()
    names = [p for p in out.iterdir() if not p.name.startswith(".")]
    assert all(_whole(p) for p in names if p.name != "summary.csv")
    done = {p.name.split(".")[0] for p in out.glob("*.json")}
    events: list[BatchProgress] = []
    df = batch(str(inputs / "*"), out, scheduler=client, apply=True,
               progress=_events(events))
    computed = {Path(f).stem for f in _computed(events)}
    assert computed == {Path(f).stem for f in df["file"]} - done
    assert df["verdict"].to_list() == ["refused"] + ["ok"] * 8
    assert not list(out.glob(".*.tmp"))
    assert pl.read_parquet(out / "summary.parquet").height == 9


def test_a_summary_row_does_not_take_a_name_whose_outputs_are_another_files(tmp_path,
                                                                            client):
    """The outputs on disk own their names: an older summary row naming the same output
    (here: copied in from another folder) gives its file a new name, not those outputs."""
    for sub, seed in (("a", 1), ("b", 2)):
        (tmp_path / sub).mkdir()
        _write_lab(tmp_path / sub / "rec.csv", seed)
    a, b = tmp_path / "a" / "rec.csv", tmp_path / "b" / "rec.csv"
    batch(a, tmp_path / "other", scheduler=client)
    out = tmp_path / "out"
    batch(b, out, scheduler=client)
    shutil.copy(tmp_path / "other" / "summary.parquet", out / "summary.parquet")
    before = _stamps(out)
    events: list[BatchProgress] = []
    df = batch([a, b], out, scheduler=client, progress=_events(events))
    assert _computed(events) == [str(a.resolve())]
    names = df["name"].to_list()
    assert names[1] == "rec" and names[0].startswith("rec-")
    assert all(_stamps(out)[n] == t for n, t in before.items())
    for f, name in zip((a, b), names, strict=True):
        single = accelcal.calibrate(f)
        cal = Calibration.load(out / f"{name}.cal.json")
        np.testing.assert_allclose(cal.offset, single.calibration.offset, rtol=0, atol=1e-12)


def test_a_task_whose_worker_died_is_recorded_as_failed(tmp_path):
    """The driver records a lost task itself (its worker wrote nothing) and removes the
    stale calibration of an earlier run."""
    from distributed.scheduler import KilledWorker

    from accelcal._spec import CalibrateSpec
    from accelcal.batch import _collect, _Job

    out = tmp_path / "out"
    out.mkdir()
    (out / "rec.cal.json").write_text("{}")

    class Worker:
        address = "tcp://127.0.0.1:1"

    class Lost:
        def result(self):
            raise KilledWorker("accelcal-rec-1", Worker(), 0)

    spec = CalibrateSpec.from_arguments({"model": "gain"})
    job = _Job(str(tmp_path / "rec.csv"), "rec", str(out), spec, False)
    row, unchanged = _collect(Lost(), job, None)
    assert not unchanged and row.verdict == "failed"
    assert row.message.startswith("the worker died while calibrating this file")
    assert sorted(p.name for p in out.iterdir()) == ["rec.failed.json"]
    doc = json.loads((out / "rec.failed.json").read_text())
    assert doc["format"] == "accelcal-batch-record"
    assert doc["batch"]["file"] == job.path and doc["batch"]["message"] == row.message


def _edit_record(key: str, value):
    def edit(doc: dict) -> dict:
        row = doc["provenance"]["batch"] if "provenance" in doc else doc["batch"]
        row[key] = value
        return doc
    return edit


@pytest.mark.parametrize("target, damage", [
    ("lab1.cal.json", b"\x00\xff not JSON"),
    ("lab1.cal.json", b"[" * 100_000 + b"]" * 100_000),  # nested past the parser's depth
    ("lab1.cal.json", _edit_record("sha256", "0" * 64)),  # disagrees with its provenance
    ("lab1.cal.json", _edit_record("samples", "many")),
    ("lab1.cal.json", _edit_record("mtime_ns", 2**70)),
    ("lab1.cal.json", _edit_record("verdict", "refused")),  # a refusal is not a calibration
    ("lab1.cal.json", lambda doc: {**doc, "matrix": [[1, 0], [0, 1]]}),
    ("few.refused.json", lambda doc: {**doc, "format": "someone-else"}),
    ("few.refused.json", _edit_record("verdict", "failed")),
    ("few.refused.json", _edit_record("name", "lab1")),
    ("few.refused.json", _edit_record("size", True)),
])
def test_a_hand_edited_record_is_not_trusted(data, tmp_path, client, target, damage):
    out = tmp_path / "out"
    files = [data / "lab1.csv", data / "few.csv"]
    first = batch(files, out, scheduler=client)
    path = out / target
    if isinstance(damage, bytes):
        path.write_bytes(damage)
    else:
        path.write_text(json.dumps(damage(json.loads(path.read_text()))))
    events: list[BatchProgress] = []
    df = batch(files, out, scheduler=client, progress=_events(events))
    assert [Path(f).name for f in _computed(events)] == [f"{target.split('.')[0]}.csv"]
    assert df.drop("seconds", "finished").equals(first.drop("seconds", "finished"))


@pytest.mark.parametrize("kw", [{"model": "cube"}, {"window": 0.0}, {"gravity": 9.81},
                                {"raw_units": "volts"}, {"fs": -1.0}, {"threshold": -2.0}])
def test_options_are_refused_with_calibrates_own_message(tmp_path, kw):
    """One rule for both front doors: batch refuses an option before any work, in the
    words of `calibrate`."""
    with pytest.raises(InputError) as by_batch:
        batch(tmp_path / "none*.csv", tmp_path / "out", **kw)
    with pytest.raises(InputError) as by_calibrate:
        accelcal.calibrate(np.zeros((10, 3)), **{"fs": 1.0, **kw})
    assert str(by_batch.value) == str(by_calibrate.value)
    assert not (tmp_path / "out").exists()
