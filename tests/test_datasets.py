"""The documentation's example files: written from fixed seeds, readable, and what the
documented commands say they are."""

from __future__ import annotations

import json

import numpy as np
import pytest

from accelcal import Calibration, InputError, calibrate, read
from accelcal.cli import run
from accelcal.datasets import EXAMPLES, SEED_ROWS, write_examples


def test_the_seed_rows_are_the_seed_documents_and_too_few(tmp_path, capsys):
    (path,) = write_examples(tmp_path, only=["seed_rows.csv"])
    np.testing.assert_array_equal(read(path, fs=1.0).acc, SEED_ROWS)  # every digit kept
    assert run(["calibrate", str(path), "--points", "--units", "m/s^2"]) == 3
    assert "4 still periods cannot determine" in capsys.readouterr().err


def test_the_lab_session_calibrates_to_its_truth(tmp_path):
    session, truth = write_examples(tmp_path, only=["session.csv"])
    res = calibrate(session)
    true = Calibration.from_dict(json.loads(truth.read_text()))
    assert res.status.value == "ok"
    err = res.calibration.canonical().offset - true.canonical().offset
    assert np.all(np.abs(err) < 5 * res.uncertainty.offset), (err, res.uncertainty.offset)


def test_the_same_files_on_every_run(tmp_path):
    a = write_examples(tmp_path / "a", only=["session.csv", "imu.csv"])
    b = write_examples(tmp_path / "b", only=["session.csv", "imu.csv"])
    assert [p.read_bytes() for p in a] == [p.read_bytes() for p in b]


def test_the_cli_writes_them_all(tmp_path, capsys):
    assert run(["demo", "--files", str(tmp_path / "ex"), "--json"]) == 0
    files = json.loads(capsys.readouterr().out)["files"]
    names = {p.split("/")[-1] for p in files}
    assert set(EXAMPLES) <= names and "truth.json" in names
    assert read(tmp_path / "ex" / "wrist.cwa").fs == pytest.approx(25.0, rel=1e-5)


@pytest.mark.parametrize(("where", "message"), [
    ("missing/examples", "is not a folder: give a folder whose parent exists"),
    ("afile", "is a file, not a folder"),
])
def test_bad_folders_are_one_line(tmp_path, where, message):
    (tmp_path / "afile").write_text("x")
    with pytest.raises(InputError, match=message):
        write_examples(tmp_path / where)


def test_an_unknown_example_is_named(tmp_path):
    with pytest.raises(InputError, match=r"no example named 'nope\.csv': the examples are"):
        write_examples(tmp_path, only=["nope.csv"])
