"""`BatchRow`: a batch's row as a dataclass, its summary and records the same, byte for byte,
as those every earlier accelcal batch wrote (tests/data/batch_v1: `accelcal batch` of its
``in`` folder, written before the rows were a dataclass)."""

from __future__ import annotations

import csv
import io
import json
import os
import shutil
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

pytest.importorskip("distributed")
pl = pytest.importorskip("polars")

from accelcal._batch_row import GGIR_COLUMNS, BatchRow, columns, frame, schema  # noqa: E402
from accelcal._hints import Hint, Hinted, hinted, parts_of  # noqa: E402
from accelcal.batch import batch  # noqa: E402
from helpers import local_client  # noqa: E402

V1 = Path(__file__).parent / "data" / "batch_v1"
V1_ROOT = "/tmp/plg/bv1"  # where the folder was when its outputs were written
# what a run cannot repeat: when and how long (and the provenance's date)
VOLATILE = {"seconds", "finished", "date"}


def _masked(value):
    if isinstance(value, dict):
        return {k: "<volatile>" if k in VOLATILE else _masked(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_masked(v) for v in value]
    return value


def _csv_rows(text: str) -> list[dict[str, str]]:
    rows = list(csv.DictReader(io.StringIO(text)))
    return [{k: "<volatile>" if k in VOLATILE else v for k, v in r.items()} for r in rows]


@pytest.fixture(scope="module")
def rerun(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str]:
    """The batch of tests/data/batch_v1/in run again today, and its folder's root."""
    root = tmp_path_factory.mktemp("bv1")
    shutil.copytree(V1 / "in", root / "in")
    with (V1 / "out" / "summary.csv").open(newline="") as f:
        for r in csv.DictReader(f):  # the inputs' modification times then
            t = int(r["mtime_ns"])
            os.utime(root / "in" / Path(r["file"]).name, ns=(t, t))
    with local_client(1) as c:
        batch(str(root / "in" / "*"), root / "out", scheduler=c)
    return root / "out", str(root)


def test_the_summary_csv_is_the_earlier_one(rerun):
    out, root = rerun
    old = (V1 / "out" / "summary.csv").read_text().replace(V1_ROOT, root)
    new = (out / "summary.csv").read_text()
    assert new.splitlines()[0] == old.splitlines()[0]  # the columns, in their order
    assert _csv_rows(new) == _csv_rows(old)


# fields added to the records since batch_v1 was written, on purpose: the fit's choice of
# the cross-axis terms (accelcal.fit.CrossAxisChoice) and the still detector's choices
# (accelcal.fit.ThresholdRaised, WindowsShortened). Everything else is as it was.
ADDED = {"lab.cal.json": {"fit": {"cross_axis_choice", "still_choices"}}}


@pytest.mark.parametrize("name", ["lab.cal.json", "few.refused.json", "empty.failed.json"])
def test_each_record_is_the_earlier_one(rerun, name):
    out, root = rerun
    old = json.loads((V1 / "out" / name).read_text().replace(V1_ROOT, root))
    new = json.loads((out / name).read_text())
    for section, keys in ADDED.get(name, {}).items():
        assert keys <= set(new[section]), (section, keys)  # the additions are there
        new[section] = {k: v for k, v in new[section].items() if k not in keys}
    assert _masked(new) == _masked(old)
    batch_of = (lambda d: d["provenance"]["batch"]) if name.endswith(".cal.json") \
        else (lambda d: d["batch"])
    assert list(batch_of(new)) == list(batch_of(old))  # the keys in their order


def test_the_parquet_summary_holds_the_schema_and_the_csvs_values(rerun):
    out, _ = rerun
    df = pl.read_parquet(out / "summary.parquet")
    assert dict(df.schema) == schema()
    again = pl.read_csv(out / "summary.csv", schema=schema())
    assert df.equals(again)


def test_the_rows_read_back_from_the_records_are_the_rows(rerun):
    out, _ = rerun
    df = pl.read_parquet(out / "summary.parquet")
    for r in df.to_dicts():
        row = BatchRow.from_summary(r)
        doc = json.loads(next(out.glob(f"{row.name}.*.json")).read_text())
        record = doc["batch"] if "batch" in doc else doc["provenance"]["batch"]
        assert BatchRow.from_record(record) == row
        assert frame([row]).to_dicts() == [r]


def test_the_columns_are_the_fields_in_order_with_ggirs_last():
    names = [c.name for c in columns()]
    assert names[: 3] == ["file", "device", "serial"]
    assert tuple(names[-len(GGIR_COLUMNS):]) == GGIR_COLUMNS
    assert all(c.meaning for c in columns())
    assert {c.type for c in columns()} == {str, int, float}


def test_a_record_of_wrong_types_or_missing_keys_is_no_row():
    good = BatchRow(file="a.csv", name="a", options="{}", verdict="ok", samples=10,
                    fs=25, ggir_windows=3).to_record()
    assert BatchRow.from_record(good) == BatchRow.from_summary(good)
    assert BatchRow.from_record({**good, "samples": 1.5}) is None
    assert BatchRow.from_record({**good, "samples": True}) is None
    assert BatchRow.from_record({**good, "samples": 2**63}) is None
    assert BatchRow.from_record({**good, "message": 3}) is None
    assert BatchRow.from_record({**good, "name": None}) is None
    assert BatchRow.from_record([good]) is None
    assert BatchRow.from_record({**good, "extra": 1}) == BatchRow.from_summary(good)


_WORDS = st.text(alphabet="abc =.()-", max_size=6)
_HINTS = st.builds(Hint, st.sampled_from(["fs", "model", "min_duration"]),
                   st.one_of(st.just(...), st.just(True), st.sampled_from(["gain", "x,y"]),
                             st.floats(-1e6, 1e6), st.integers(-5, 5)),
                   st.one_of(st.none(), st.just("48.00")))


@given(st.lists(st.one_of(_WORDS, _HINTS), max_size=6), st.lists(_WORDS, max_size=2))
def test_a_records_texts_keep_their_hints_through_json(parts, plain):
    """What a record holds of a hinted text reads back as the same words and hints (JSON
    between), and renders as the first run's flags; a plain text stays plain."""
    text = Hinted(parts)
    row = BatchRow(file="a.csv", name="a", options="{}", verdict="refused", message=text,
                   reason="".join(plain))
    back = BatchRow.from_record(json.loads(json.dumps(row.to_record(hints=True))))
    assert back == row
    assert isinstance(back.message, Hinted) == bool(text.hints)
    assert parts_of(back.message) == parts_of(text) or not text.hints
    flag = lambda h: f"--{h.name}"  # noqa: E731
    assert (back.message.render(flag) if text.hints else back.message) == (
        text.render(flag) if text.hints else str(text))
    assert not isinstance(back.reason, Hinted)


def test_a_records_hints_that_disagree_with_its_text_are_left_out():
    text = hinted("give ", Hint("fs"), " now")
    record = json.loads(json.dumps(BatchRow(file="a.csv", name="a", options="{}",
                                            verdict="refused", message=text)
                                   .to_record(hints=True)))
    assert record["hints"]["message"] == ["give ", {"hint": "fs"}, " now"]
    assert BatchRow.from_record(record).message.hints == (Hint("fs"),)
    for bad in ({"message": ["give ", {"hint": "rate"}, " now"]},  # other words
                {"message": ["give ", {"hint": "fs", "value": [1]}, " now"]},
                {"message": "give fs=... now"}, [1]):
        back = BatchRow.from_record({**record, "hints": bad})
        assert back.message == str(text) and not isinstance(back.message, Hinted)
    assert "hints" not in BatchRow(file="a.csv", message="plain").to_record(hints=True)
    assert "hints" not in row_record(text)


def row_record(text):
    return BatchRow(file="a.csv", name="a", options="{}", verdict="refused",
                    message=text).to_record()


def test_update_takes_summary_columns_and_refuses_others():
    row = BatchRow()
    row.update({"ggir.scale_x": 1.01, "verdict": "ok"})
    assert (row.ggir_scale_x, row.verdict) == (1.01, "ok")
    with pytest.raises(KeyError, match="ggir_scale_x"):
        row.update({"ggir_scale_x": 1.0})  # the field's name is not its column
