"""The registry of input formats (`accelcal.io._formats`): each record's recognition, its
readers' keywords and its entry points, and the front door that only follows the records."""

from __future__ import annotations

import dataclasses
import inspect
import sys
import types
from pathlib import Path

import numpy as np
import pytest

from accelcal import io as aio
from accelcal._errors import InputError
from accelcal.io import _formats
from accelcal.io._formats import INPUT_FORMATS, InputFormat, entry, input_format, table_format
from accelcal.io._sniff import sniff
from accelcal.io.fileinfo import input_kind

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("fmt", INPUT_FORMATS, ids=lambda f: f.name)
def test_every_entry_point_is_a_function_taking_the_keywords_of_its_record(fmt):
    read, scan = fmt.reader(whole=True), fmt.reader(whole=False)
    assert read is entry(fmt.read) and callable(read) and callable(scan)
    for fn, extra in ((read, ()), (scan, ("chunk_size",))):
        params = inspect.signature(fn).parameters
        wanted = {k for k in fmt.takes if k != "chunk_size" or fn is scan} | set(extra)
        assert wanted <= set(params), (fn.__name__, wanted - set(params))
    if fmt.info is not None:
        assert list(inspect.signature(entry(fmt.info)).parameters) == ["path"]
    if fmt.kind == "table":
        assert list(inspect.signature(entry(fmt.source)).parameters) == ["p", "columns"]
    else:
        assert fmt.source is None


def test_the_extras_named_by_the_records_are_the_packages_own():
    tomllib = pytest.importorskip("tomllib")
    pyproject = ROOT / "pyproject.toml"
    if not pyproject.exists():
        pytest.skip("no pyproject.toml beside the tests (an installed copy)")
    extras = tomllib.loads(pyproject.read_text())["project"]["optional-dependencies"]
    named = {f.extra for f in INPUT_FORMATS if f.extra is not None}
    assert named == {"robotics", "devices"} and named <= set(extras)


def _file(path: Path, data: bytes) -> Path:
    path.write_bytes(data)
    return path


def test_each_file_goes_to_the_first_format_that_recognises_it(tmp_path):
    bag2 = tmp_path / "bag2"
    bag2.mkdir()
    (bag2 / "metadata.yaml").write_text("rosbag2_bagfile_information: {}\n")
    cases = {
        _file(tmp_path / "log.ulg", b"not even a log"): "ulog",  # by its name
        _file(tmp_path / "log.csv", _formats.ULOG_MAGIC + b"\x01"): "ulog",  # by its bytes
        tmp_path / "missing.ulg": "ulog",
        _file(tmp_path / "a.bag", b"#ROSBAG V2.0\n"): "ros bag",
        bag2: "ros bag",
        _file(tmp_path / "a.mcap", b"\x89MCAP0\r\n"): "ros bag",
        _file(tmp_path / "a.CWA", b"MD"): "device",  # any content: the device reader judges
        _file(tmp_path / "a.agdc", b""): "device",
        _file(tmp_path / "a.npy", b"\x93NUMPY\x01\x00"): "npy",
        _file(tmp_path / "a.dat", b"PAR1...."): "parquet",  # by its bytes, whatever its name
        _file(tmp_path / "a.csv", b"x,y,z\n0,0,1\n"): "text",
        _file(tmp_path / "bad.npy", b"x,y,z\n"): "text",  # refused by the table reader
    }
    for path, name in cases.items():
        fmt = input_format(path)
        assert fmt.name == name, path.name
        assert input_kind(path) == fmt.kind


def test_a_table_is_told_by_its_bytes_and_one_misnamed_is_refused(tmp_path):
    assert table_format(tmp_path / "x.parquet", b"\x93NUMPY\x01\x00").name == "npy"
    assert table_format(tmp_path / "x.npy", b"PAR1abcd").name == "parquet"
    assert table_format(tmp_path / "x.txt", b"1,2,3\n").name == "text"
    for name in ("x.npy", "x.PARQUET", "x.pq"):
        with pytest.raises(InputError, match=r"not a valid \.\w+ file \(bad magic bytes\)"):
            table_format(tmp_path / name, b"1,2,3\n")
    path = _file(tmp_path / "rows.npy", b"t,x,y,z\n0,0,0,1\n")
    with pytest.raises(InputError, match=r"rows\.npy: not a valid \.npy file"):
        aio.read(path)


def test_sniff_names_a_file_by_the_signatures_of_the_records(tmp_path):
    for fmt in INPUT_FORMATS:
        for k, sig in enumerate(fmt.signatures):
            path = _file(tmp_path / f"{fmt.name.replace(' ', '_')}{k}.bin2", sig.magic + b"\x00")
            found = sniff(path)
            assert (found.kind, found.label) == ("recording", sig.label)


@pytest.mark.parametrize(("suffix", "keyword", "message"), [
    (".csv", {"topic": "/imu"}, "topic=... applies to ROS bags and ULog logs"),
    (".csv", {"instance": 1}, r"instance=... applies to ULog logs"),
    (".bag", {"instance": 1}, r"instance=... applies to ULog logs"),
    (".cwa", {"columns": "a,b,c"}, r"columns=... applies to tables \(CSV, Parquet\)"),
    (".ulg", {"columns": "a,b,c"}, r"columns=... applies to tables; a log names its topics"),
    (".ulg", {"fs": 100.0}, "the log's timestamps give the sample rate"),
    (".bag", {"units": "g"}, "a log's accelerations are in m/s.2 by definition"),
])
def test_a_keyword_its_format_does_not_take_is_refused_before_the_file_is_read(
        tmp_path, suffix, keyword, message):
    path = tmp_path / f"missing{suffix}"  # never opened: the refusal comes first
    for front in (aio.read, aio.scan):
        with pytest.raises(InputError, match=message):
            front(path, **keyword)


def test_a_log_takes_its_own_units_and_passes_only_what_was_given(monkeypatch, tmp_path):
    calls = []
    fake = types.ModuleType("fake_ulog_reader")
    fake.read = lambda path, **kw: calls.append(("read", kw)) or "R"  # type: ignore[attr-defined]
    fake.scan = lambda path, **kw: calls.append(("scan", kw)) or "S"  # type: ignore[attr-defined]
    monkeypatch.setitem(sys.modules, "fake_ulog_reader", fake)
    ulog = next(f for f in INPUT_FORMATS if f.name == "ulog")
    patched = dataclasses.replace(ulog, read="fake_ulog_reader:read",
                                  scan="fake_ulog_reader:scan")
    monkeypatch.setattr(_formats, "INPUT_FORMATS", (patched, *INPUT_FORMATS[1:]))
    path = tmp_path / "f.ulg"
    assert aio.read(path, units="m/s^2", instance=2) == "R"
    assert aio.scan(path, topic="sensor_accel") == "S"
    assert calls == [("read", {"instance": 2}), ("scan", {"topic": "sensor_accel"})]


def test_a_new_format_is_one_more_record(monkeypatch, tmp_path):
    """A format of its own (name, recognition, readers) is read through the front doors and
    described by file_info, with no change to them."""
    from accelcal.io.fileinfo import file_info
    from accelcal.recording import Recording, RecordingStream

    fake = types.ModuleType("fake_imu_reader")

    def read(path, *, fs=None):
        n = 50
        return Recording(acc=np.tile([0.0, 0.0, 1.0], (n, 1)), fs=fs or 10.0, units="g",
                         metadata={"path": str(path), "format": "fake"})

    def scan(path, *, fs=None, chunk_size=None):
        rec = read(path, fs=fs)
        return RecordingStream(lambda: rec.chunks(chunk_size or 7), rec.fs, rec.units,
                                   rec.metadata, len(rec))

    fake.read, fake.scan = read, scan  # type: ignore[attr-defined]
    monkeypatch.setitem(sys.modules, "fake_imu_reader", fake)
    new = InputFormat("fake", "fake", "fake log", "fake_imu_reader:read",
                      "fake_imu_reader:scan", suffixes=(".fk",), by_name=True, takes=("fs",))
    monkeypatch.setattr(_formats, "INPUT_FORMATS", (new, *INPUT_FORMATS))
    path = _file(tmp_path / "a.fk", b"\x00")
    assert aio.read(path, fs=20.0).fs == 20.0
    assert [len(c) for c in aio.scan(path)] == [7] * 7 + [1]
    info = file_info(path)
    assert info["input"] == "fake" and info["samples"] == 50 and info["format"] == "fake"
    with pytest.raises(InputError, match=r"a\.fk: columns=... does not apply to a fake log"):
        aio.read(path, columns="a,b,c")
