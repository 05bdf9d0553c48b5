"""A batch worker hashes its input beside the calibration's pass (`accelcal.batch._run_job`),
as `accelcal calibrate` does, not in a pass of its own first; the row is what hashing first
gave: the same digest, and the hash's error (with nothing read) when the file does not hash.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

pytest.importorskip("distributed")

from accelcal import batch as B
from accelcal import simulate
from accelcal._spec import CalibrateSpec
from accelcal.io import write_table
from accelcal.pipeline import sha256_of


def _job(path: Path, out: Path, **kw) -> B._Job:
    spec = CalibrateSpec.from_arguments({})
    return B._Job(str(path), path.stem, str(out), spec, False, **kw)


@pytest.fixture
def lab(tmp_path: Path) -> Path:
    p = tmp_path / "lab.parquet"
    write_table(p, simulate.lab_session(n_poses=16, rng=1).recording)
    (tmp_path / "out").mkdir()
    return p


def test_digest_is_the_file_s_in_the_row_and_the_record(lab):
    out = lab.parent / "out"
    row = B._run_job(_job(lab, out))
    assert row.verdict == "ok" and row.sha256 == sha256_of(lab)
    doc = json.loads((out / "lab.cal.json").read_text())
    assert doc["provenance"]["sha256"] == row.sha256 == doc["provenance"]["batch"]["sha256"]


def test_a_file_that_does_not_hash_fails_with_the_hash_s_error(lab, monkeypatch):
    class Broken:
        def result(self):
            raise PermissionError(13, "Permission denied", str(lab))

        def cancel(self):
            pass

    monkeypatch.setattr(B, "sha256_soon", lambda path: Broken())
    out = lab.parent / "out"
    row = B._run_job(_job(lab, out))
    assert row.verdict == "failed" and "Permission denied" in row.message
    assert row.sha256 is None and row.samples is None and row.fs is None  # nothing read
    assert row.warnings is None and (out / "lab.failed.json").exists()


def test_an_expected_digest_is_checked_before_any_work(lab, monkeypatch):
    calls = []
    monkeypatch.setattr(B, "_calibrate_file", lambda *a: calls.append(a))
    row = B._run_job(_job(lab, lab.parent / "out", expect_sha256=sha256_of(lab)))
    assert row.verdict == B._UNCHANGED and calls == []
