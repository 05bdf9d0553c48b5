"""Device clocks and time zones: the zone each device file states, and `apply` writing
time-zone-aware timestamps (Parquet timestamp[us, tz], CSV ISO 8601 with offset) and the
`imputed` column.

References: ActiLife's CSV export of read.gt3x's file shows the device's clock (Start Time
18:40:00 on 9/17/2019, the float time read as UTC), its info.txt says TimeZone -04:00:00;
GGIRread reads GENEActiv_testfile.bin's first sample as the instant 1369905174.5
(2013-05-30 10:12:54.5 Europe/London) while the device clock says 10:12:54.5 and the
header's Time Zone is GMT +01:00; pygt3x's tests say ISM_Enabled.gt3x's samples in
1616169537..1616169574 are constant (idle sleep, filled in).
"""

from __future__ import annotations

import datetime as dt
import gzip
import json
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from hypothesis import given
from hypothesis import strategies as st

from accelcal._clock import Clock, check_zone, zone_of_minutes, zone_of_text
from accelcal._errors import InputError
from accelcal.io.devices import read_device, scan_device
from accelcal.io.writers import write_table
from accelcal.recording import Recording
from helpers import cli_call, real

ISM = "pygt3x/ISM_Enabled.gt3x"
GENEACTIV = "GGIRread/GENEActiv_testfile.bin"
READ_GT3X = "read.gt3x/TAS1H30182785_2019-09-17.gt3x"

# the real files are partly damaged or fill idle sleep in, and say so: not the subject here
pytestmark = pytest.mark.filterwarnings("ignore::accelcal._errors.AccelcalWarning")


def _refusal(capsys: pytest.CaptureFixture[str], *argv: object) -> str:
    code, _, err = cli_call(capsys, *argv)
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and "Traceback" not in err, err
    return lines[0].removeprefix("accelcal: error: ")


@pytest.fixture()
def cal(tmp_path: Path) -> Path:
    """The identity calibration in g (the output is the input, time passes through)."""
    p = tmp_path / "identity.json"
    p.write_text(json.dumps({"matrix": np.eye(3).tolist(), "offset": [0, 0, 0],
                             "units": "g", "raw_units": "g"}), encoding="utf-8")
    return p


def _times(rel: str) -> np.ndarray:
    return np.concatenate([c.time for c in scan_device(real(rel)).open_chunks()])


def _us(parquet: Path) -> tuple[pa.DataType, np.ndarray]:
    """The Parquet time column's type and its instants in microseconds since the epoch."""
    col = pq.read_table(parquet).column("time")
    return col.type, col.combine_chunks().cast(pa.int64()).to_numpy()


# ---------------------------------------------------------------------------------------
# parsing zones


def test_zone_texts_of_the_devices() -> None:
    assert zone_of_text("-05:00:00") == "-05:00"  # ActiGraph info.txt
    assert zone_of_text("GMT +01:00") == "+01:00"  # GENEActiv header
    assert zone_of_text("GMT -05:00") == "-05:00"
    assert zone_of_text("+0530") == "+05:30"
    assert zone_of_text("-00:00") == "+00:00"
    assert zone_of_text("UTC") == "+00:00"
    for none in (None, "", "local", "+25:00", "+01:75"):
        assert zone_of_text(none) is None


def test_actigraph_writes_zones_east_of_utc_without_a_sign() -> None:
    """info.txt's TimeZone is a .NET TimeSpan: "-04:00:00" west of UTC, "02:00:00" east."""
    assert zone_of_text("02:00:00") == "+02:00"
    assert zone_of_text("-04:00:00") == "-04:00"
    assert zone_of_text("05:30:00") == "+05:30" == check_zone("05:30")
    assert zone_of_text("00:00:00") == "+00:00"
    for none in ("2", "0200", "15:00:00", "02:00:30", "02:75:00"):  # no sign: the colon form
        assert zone_of_text(none) is None, none


@given(st.integers(-14 * 60, 14 * 60).filter(lambda m: m != -1))  # -1: the .cwa "unknown"
def test_minutes_round_trip(minutes: int) -> None:
    text = zone_of_minutes(minutes)
    assert text is not None and len(text) == 6
    sign = -1 if text[0] == "-" else 1
    assert sign * (int(text[1:3]) * 60 + int(text[4:6])) == minutes
    assert zone_of_text(text) == text == check_zone(text)


def test_unknown_minutes_and_names() -> None:
    assert zone_of_minutes(-1) is None  # the .cwa header's "unknown"
    assert check_zone("Europe/London") == "Europe/London"
    with pytest.raises(InputError, match=r"^unknown time zone 'Mars/Olympus_Mons': give an "):
        check_zone("Mars/Olympus_Mons")


# ---------------------------------------------------------------------------------------
# what the real files state


@pytest.mark.parametrize(("rel", "zone"), [
    ("pygt3x/small.gt3x", "-05:00"), (ISM, "-05:00"), (READ_GT3X, "-04:00"),
    ("pygt3x/neo.gt3x", "-06:00"), ("wristpy/example_actigraph_idle_sleep_mode.gt3x", "-06:00"),
    ("GGIR/actigraph_testfile.gt3x", "+02:00"),  # info.txt: TimeZone 02:00:00
    (GENEACTIV, "+01:00"), ("wristpy/example_geneactiv.bin", "-05:00"),
])  # fmt: skip
def test_the_zone_each_file_states(rel: str, zone: str) -> None:
    meta = scan_device(real(rel)).metadata
    assert meta["zone"] == zone and meta["time_is_local"] is True
    assert zone_of_text(meta["timezone"]) == zone  # the file's own text is kept beside it


@pytest.mark.parametrize("rel", ["GGIRread/ax3_testfile.cwa", "GGIRread/ax6_testfile.cwa"])
def test_cwa_states_no_zone(rel: str) -> None:
    """The .cwa header's time zone field holds -1 (unknown) in both files; the streamed and
    the whole-file readers agree."""
    for meta in (scan_device(real(rel)).metadata, read_device(real(rel)).metadata):
        assert "zone" not in meta and meta["time_is_local"] is True


def test_whole_file_reader_states_the_same_zone() -> None:
    assert read_device(real(GENEACTIV)).metadata["zone"] == "+01:00"
    assert read_device(real("pygt3x/neo.gt3x")).metadata["zone"] == "-06:00"


def test_actigraph_times_are_the_device_clock() -> None:
    """ActiLife's export of the file starts at 18:40:00 on 9/17/2019: the float times are
    that clock reading taken as UTC, and info.txt's zone is -04:00."""
    with gzip.open(real("read.gt3x/TAS1H30182785_2019-09-17.csv.gz"), "rt") as f:
        head = [next(f) for _ in range(4)]
    assert head[2].strip() == "Start Time 18:40:00" and head[3].strip() == "Start Date 9/17/2019"
    t0 = _times(READ_GT3X)[0]
    assert dt.datetime.fromtimestamp(t0, dt.timezone.utc) == dt.datetime(
        2019, 9, 17, 18, 40, tzinfo=dt.timezone.utc)


# ---------------------------------------------------------------------------------------
# apply: Parquet and CSV timestamps


def test_apply_geneactiv_instants_equal_ggirread(tmp_path: Path, cal: Path,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "g.parquet"
    code, stdout, err = cli_call(capsys, "apply", cal, real(GENEACTIV), "-o", out)
    assert code == 0, err
    assert stdout == f"calibrated 5031 samples -> {out} (g; time in +01:00)\n"
    kind, us = _us(out)
    assert kind == pa.timestamp("us", tz="+01:00")
    assert us[0] == 1369905174_500000  # GGIRread's first time, as an instant
    np.testing.assert_array_equal(us, np.round((_times(GENEACTIV) - 3600) * 1e6))


def test_apply_parquet_is_the_clock_in_its_zone(tmp_path: Path, cal: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "ism.parquet"
    code, stdout, err = cli_call(capsys, "apply", cal, real(ISM), "-o", out, "--json")
    assert code == 0, err
    d = json.loads(stdout)
    assert d["timezone"] == "-05:00" and d["imputed"] is True and d["samples"] == 9000
    kind, us = _us(out)
    assert kind == pa.timestamp("us", tz="-05:00")
    np.testing.assert_array_equal(us, np.round((_times(ISM) + 5 * 3600) * 1e6))
    assert pq.read_table(out).column_names == ["time", "x", "y", "z", "imputed"]


def test_apply_csv_iso_with_offset(tmp_path: Path, cal: Path,
                                   capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "ism.csv"
    code, _, err = cli_call(capsys, "apply", cal, real(ISM), "-o", out)
    assert code == 0, err
    lines = out.read_text(encoding="utf-8").splitlines()
    assert lines[0] == "time,x,y,z,imputed"
    first = lines[1].split(",")[0].strip('"')
    assert first == "2021-03-19T15:57:00.000000-05:00"
    stamps = [dt.datetime.fromisoformat(r.split(",")[0].strip('"')) for r in lines[1:]]
    got = np.array([s.timestamp() for s in stamps])
    np.testing.assert_allclose(got, _times(ISM) + 5 * 3600, rtol=0, atol=1e-6)


def test_timezone_override_reads_the_clock_in_that_zone(
        tmp_path: Path, cal: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """--timezone names the device clock's zone: New York was on -04:00 on 2021-03-19."""
    out = tmp_path / "ny.parquet"
    code, _, err = cli_call(capsys, "apply", cal, real(ISM), "-o", out,
                            "--timezone", "America/New_York")
    assert code == 0, err
    kind, us = _us(out)
    assert kind == pa.timestamp("us", tz="America/New_York")
    np.testing.assert_array_equal(us, np.round((_times(ISM) + 4 * 3600) * 1e6))


def test_bad_timezone_is_one_line_and_writes_nothing(
        tmp_path: Path, cal: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "x.parquet"
    msg = _refusal(capsys, "apply", cal, real(ISM), "-o", out, "--timezone", "Mars/Base")
    assert msg == ("--timezone: unknown time zone 'Mars/Base': give an IANA name such as "
                   "Europe/London or an offset from UTC such as +01:00")
    assert not out.exists()


def _epoch_table(path: Path) -> np.ndarray:
    """A CSV of UTC epoch seconds: one sample in July, one in January."""
    t = np.array([1593561600.0, 1609459200.25])  # 2020-07-01 00:00Z, 2021-01-01 00:00:00.25Z
    path.write_text("time,x,y,z\n" + "".join(f"{float(v)!r},0,0,1\n" for v in t), encoding="utf-8")
    return t


def test_epoch_seconds_are_shown_in_the_zone(tmp_path: Path, cal: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    """A table's times are UTC already: --timezone only chooses how they are written, and
    without it the float seconds are written as before."""
    t = _epoch_table(tmp_path / "in.csv")
    out = tmp_path / "out.csv"
    code, _, err = cli_call(capsys, "apply", cal, tmp_path / "in.csv", "-o", out,
                            "--timezone", "Europe/London")
    assert code == 0, err
    rows = out.read_text(encoding="utf-8").splitlines()
    assert [r.split(",")[0].strip('"') for r in rows[1:]] == [
        "2020-07-01T01:00:00.000000+01:00", "2021-01-01T00:00:00.250000+00:00"]
    plain = tmp_path / "plain.parquet"
    code, _, err = cli_call(capsys, "apply", cal, tmp_path / "in.csv", "-o", plain)
    assert code == 0, err
    col = pq.read_table(plain).column("time")
    assert col.type == pa.float64() and col.to_pylist() == t.tolist()


def test_npy_keeps_float_seconds(tmp_path: Path, cal: Path,
                                 capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "ism.npy"
    code, stdout, err = cli_call(capsys, "apply", cal, real(ISM), "-o", out, "--json")
    assert code == 0, err
    assert "timezone" not in json.loads(stdout)
    np.testing.assert_array_equal(np.load(out)[:, 0], _times(ISM))


def test_a_device_clock_keeps_its_offset_across_summer_time(tmp_path: Path) -> None:
    """A device set in London on winter time runs on through the night the clocks go
    forward (2021-03-28 01:00Z): its readings stay uniform, so do the instants (no 1-h
    jump), and the zone shows them as +00:00 before and +01:00 after the change."""
    start = dt.datetime(2021, 3, 27, 23, 0, tzinfo=dt.timezone.utc).timestamp()
    t = start + np.arange(5) * 3600.0  # readings 23:00 ... 03:00, one an hour
    out = tmp_path / "dst.parquet"
    write_table(out, Recording(acc=np.zeros((5, 3)), fs=1 / 3600, time=t),
                clock=Clock("Europe/London", local=True))
    kind, us = _us(out)
    assert kind == pa.timestamp("us", tz="Europe/London")
    np.testing.assert_array_equal(us, np.round(t * 1e6))  # GMT: the readings are UTC
    shown = [v.isoformat() for v in pq.read_table(out).column("time").to_pylist()]
    assert shown == ["2021-03-27T23:00:00+00:00", "2021-03-28T00:00:00+00:00",
                     "2021-03-28T02:00:00+01:00", "2021-03-28T03:00:00+01:00",
                     "2021-03-28T04:00:00+01:00"]
    csv = tmp_path / "dst.csv"
    write_table(csv, Recording(acc=np.zeros((5, 3)), fs=1 / 3600, time=t),
                clock=Clock("Europe/London", local=True))
    assert csv.read_text().splitlines()[3].startswith('"2021-03-28T02:00:00.000000+01:00"')


def test_a_clock_set_in_the_repeated_hour_takes_the_earlier_offset(tmp_path: Path) -> None:
    """01:30 happened twice in London on 2021-10-31 (BST, then GMT): a clock whose first
    reading is 01:30 is taken to run on BST (+01:00), for the whole recording."""
    first = dt.datetime(2021, 10, 31, 1, 30, tzinfo=dt.timezone.utc).timestamp()
    t = np.array([first, first + 7200.0])
    out = tmp_path / "back.parquet"
    write_table(out, Recording(acc=np.zeros((2, 3)), fs=1 / 7200, time=t),
                clock=Clock("Europe/London", local=True))
    _, us = _us(out)
    np.testing.assert_array_equal(us, np.round((t - 3600.0) * 1e6))


# ---------------------------------------------------------------------------------------
# the imputed column


def test_imputed_column_marks_idle_sleep(tmp_path: Path, cal: Path,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    """pygt3x: ISM_Enabled's samples in 1616169537..1616169574 are constant (filled in):
    they are all marked, and every marked run repeats the sample before it."""
    out = tmp_path / "ism.parquet"
    code, _, err = cli_call(capsys, "apply", cal, real(ISM), "-o", out)
    assert code == 0, err
    table = pq.read_table(out)
    imputed = table.column("imputed").to_numpy()
    acc = np.column_stack([table.column(c).to_numpy() for c in "xyz"])
    t = _times(ISM)
    assert imputed.sum() == scan_device(real(ISM)).metadata["n_imputed"] == 6810
    assert imputed[(t >= 1616169537) & (t < 1616169575)].all()
    edges = np.flatnonzero(np.diff(np.concatenate([[0], imputed.astype(np.int8), [0]])))
    for start, stop in zip(edges[::2], edges[1::2], strict=True):
        assert start > 0 and (acc[start:stop] == acc[start - 1]).all()


def test_imputed_column_from_each_chunks_ranges(tmp_path: Path) -> None:
    chunks = [Recording(acc=np.zeros((4, 3)), fs=1.0, time=np.arange(4.0) + 4 * k,
                        metadata={"imputed_ranges": ranges})
              for k, ranges in enumerate([[(1, 3)], [], [(0, 1), (3, 4)]])]
    out = tmp_path / "c.parquet"
    write_table(out, chunks, imputed=True)
    got = pq.read_table(out).column("imputed").to_pylist()
    assert got == [False, True, True, False] + [False] * 4 + [True, False, False, True]
    with pytest.raises(InputError, match="must not reuse imputed"):
        write_table(tmp_path / "d.parquet", chunks, names=("imputed", "y", "z"), imputed=True)


@pytest.mark.parametrize(("rel", "shown"), [
    (ISM, "2021-03-19 15:57:00 -05:00"),  # info.txt: TimeZone -05:00:00
    (GENEACTIV, "2013-05-30 10:12:54 +01:00"),  # header: Time Zone GMT +01:00
    ("GGIR/actigraph_testfile.gt3x", "2020-08-26 10:09:00 +02:00"),  # TimeZone 02:00:00
])
def test_info_shows_the_device_clock_with_its_stated_offset(
        rel: str, shown: str, capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = cli_call(capsys, "info", real(rel))
    assert code == 0, err
    assert f" from {shown}" in out and "UTC" not in out


def test_batch_summary_states_an_eastern_actigraph_zone() -> None:
    """The batch summary's start, end and timezone of a file whose info.txt says
    TimeZone 02:00:00 (UTC+2): ISO 8601 with +02:00, as its device clock showed 10:09."""
    from accelcal._batch_cohort import Seen

    seen = Seen()
    for _ in seen.watch(scan_device(real("GGIR/actigraph_testfile.gt3x"))):
        pass
    f = seen.fields()
    assert f["timezone"] == "+02:00"
    assert f["start"] == "2020-08-26T10:09:00.000+02:00"
    assert f["end"].endswith("+02:00")


def test_info_timezone_names_the_clocks_zone(capsys: pytest.CaptureFixture[str]) -> None:
    """The same clock reading, in the zone given: New York kept -04:00 on 2021-03-19."""
    code, out, err = cli_call(capsys, "info", real(ISM), "--json", "--timezone",
                              "America/New_York")
    assert code == 0, err
    info = json.loads(out)
    assert info["start_time"] == "2021-03-19T15:57:00.000-04:00"
    assert info["metadata"]["zone"] == "America/New_York"
    assert info["metadata"]["timezone"] == "-05:00:00"  # the file's own text stays


def test_epoch_seconds_show_in_utc_and_in_a_zone_given(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    _epoch_table(tmp_path / "in.csv")
    code, out, _ = cli_call(capsys, "info", tmp_path / "in.csv")
    assert code == 0 and " from 2020-07-01 00:00:00 UTC" in out
    code, out, _ = cli_call(capsys, "info", tmp_path / "in.csv", "--timezone", "Asia/Tokyo")
    assert code == 0 and " from 2020-07-01 09:00:00 +09:00" in out


def test_report_shows_the_device_clock_in_its_zone(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The HTML report of small.gt3x (info.txt: TimeZone -05:00:00) states its start (the
    first sample, as the detector saw it) on the device's clock with that offset, never as
    UTC; --timezone names another zone."""
    import re

    src = real("pygt3x/small.gt3x")
    pages = {}
    for zone in (None, "+02:00"):
        page = tmp_path / f"r{zone}.html"
        extra = () if zone is None else ("--timezone", zone)
        code, _, err = cli_call(capsys, "calibrate", src, "-o", tmp_path / "cal.json",
                                "--report", page, *extra)
        assert code == 0, err
        pages[zone] = page.read_text(encoding="utf-8")
    start = re.compile(r"Start</td><td>([^<]*)<")
    assert start.search(pages[None]).group(1) == "2019-05-06 11:38:38 -05:00"
    assert start.search(pages["+02:00"]).group(1) == "2019-05-06 11:38:38 +02:00"


@pytest.mark.parametrize("method", ["accelcal", "ggir"])
def test_the_zone_given_to_calibrate_reaches_its_report(tmp_path: Path, method: str) -> None:
    """calibrate(..., timezone=) records the zone in the provenance, for either method, and
    the report shows the start there even beside the recording (which states -05:00)."""
    import re

    import accelcal
    from accelcal.report import write_report

    rec = read_device(real("pygt3x/small.gt3x"))
    res = accelcal.calibrate(rec, timezone="+03:00", method=method)
    assert res.provenance["metadata"]["zone"] == "+03:00"
    write_report(tmp_path / "r.html", res, recording=rec)
    page = (tmp_path / "r.html").read_text(encoding="utf-8")
    assert re.search(r"Start</td><td>2019-05-06 11:38:38 \+03:00<", page)


@pytest.mark.parametrize("fmt", ["csv", "parquet"])
def test_date_times_without_an_offset_are_a_clocks_readings(tmp_path: Path, fmt: str,
                                                            cal: Path, capsys) -> None:
    """A table's date-times without an offset (text, or a Parquet timestamp without a zone)
    are what a clock read, in a zone the file does not state: --timezone names that zone
    (21:04 stays 21:04, in Berlin's winter offset) and does not shift them; with an offset
    they are instants, shown in the zone given."""
    naive = ["2019-12-23 21:04:06.000", "2019-12-23 21:04:06.500"]
    src = tmp_path / f"naive.{fmt}"
    if fmt == "csv":
        src.write_text("time,x,y,z\n" + "".join(f"{t},0,0,1\n" for t in naive))
    else:
        stamps = pa.array([dt.datetime.fromisoformat(t) for t in naive], pa.timestamp("us"))
        pq.write_table(pa.table({"time": stamps, "x": [0.0] * 2, "y": [0.0] * 2,
                                 "z": [1.0] * 2}), src)
    code, out, _ = cli_call(capsys, "info", src)
    assert code == 0 and " from 2019-12-23 21:04:06 (device clock, zone not stated)" in out
    code, out, _ = cli_call(capsys, "info", src, "--timezone", "Europe/Berlin")
    assert code == 0 and " from 2019-12-23 21:04:06 +01:00" in out
    got = tmp_path / f"out-{fmt}.parquet"
    code, _, err = cli_call(capsys, "apply", cal, src, "-o", got, "--timezone", "Europe/Berlin")
    assert code == 0, err
    first = pq.read_table(got).column("time")[0].as_py()
    assert first.isoformat() == "2019-12-23T21:04:06+01:00"
    aware = tmp_path / "aware.csv"
    aware.write_text("time,x,y,z\n2019-12-23T21:04:06+00:00,0,0,1\n"
                     "2019-12-23T21:04:06.5+00:00,0,0,1\n")
    code, out, _ = cli_call(capsys, "info", aware, "--timezone", "Europe/Berlin")
    assert code == 0 and " from 2019-12-23 22:04:06 +01:00" in out


@given(t=st.floats(1.0e9, 2.0e9), lag=st.floats(0.0, 3.0e7),
       zone=st.sampled_from([None, "+00:00", "-05:00", "+05:45", "Europe/London",
                             "America/New_York", "Australia/Lord_Howe"]),
       local=st.booleans())
def test_a_printed_time_reads_back_to_the_clocks_seconds(t: float, lag: float,
                                                         zone: str | None, local: bool) -> None:
    """`reading_of` inverts `instant_text` (what info, still and the summary print) for
    epoch seconds and device clocks alike, months after the first reading, summer time or
    not; to the millisecond the text holds."""
    from accelcal._clock import instant_text, reading_of

    text = instant_text(t + lag, local=local, zone=zone, first=t)
    assert reading_of(text, local=local, zone=zone, first=t) == pytest.approx(t + lag,
                                                                              abs=5e-4)


def test_still_and_apply_agree_through_the_night_the_clocks_go_forward(
        tmp_path: Path, cal: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A device set in London at 00:45 GMT, moving for 1.5 h, then held still: its still
    periods begin after the clocks went forward (its clock reads 02:15, London 03:15).
    `still` shows them at the instant `apply` writes for the same sample (the clock's one
    offset, from its first reading), not an hour off."""
    from accelcal.simulate import lab_session, write_cwa

    fs = 25.0
    rng = np.random.default_rng(0)
    d = rng.normal(size=(int(1.5 * 3600 * fs), 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    move = Recording(acc=d + rng.normal(scale=0.4, size=d.shape), fs=fs, units="g")
    lab = Recording(acc=lab_session(fs=fs, rng=1).recording.acc, fs=fs, units="g")
    src = tmp_path / "dst.cwa"
    write_cwa(src, [move, lab], t0=dt.datetime(2021, 3, 28, 0, 45,
                                               tzinfo=dt.timezone.utc).timestamp())
    zone = ("--timezone", "Europe/London")
    code, out, err = cli_call(capsys, "still", src, "--json", *zone)
    assert code == 0, err
    first = json.loads(out)["periods"][0]
    code, text, err = cli_call(capsys, "still", src, *zone)
    assert code == 0, err
    shown = dt.datetime.fromisoformat(text.splitlines()[2].split()[1] + "T"
                                      + text.splitlines()[2].split()[2])
    code, _, err = cli_call(capsys, "apply", cal, src, "-o", tmp_path / "o.parquet", *zone)
    assert code == 0, err
    written = pq.read_table(tmp_path / "o.parquet").column("time")[first["start"]].as_py()
    assert shown.utcoffset() == dt.timedelta(hours=1)  # after the change: BST
    assert abs((shown - written).total_seconds()) < 1e-3


def test_a_zoned_parquet_that_apply_wrote_reads_back_in_its_zone(
        tmp_path: Path, cal: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """apply's timestamps carry the zone; reading the file back shows its times there (the
    same text as the device file's), not in UTC."""
    out = tmp_path / "ism.parquet"
    code, _, err = cli_call(capsys, "apply", cal, real(ISM), "-o", out,
                            "--timezone", "America/Chicago")
    assert code == 0, err
    for src in (real(ISM), out):
        code, text, err = cli_call(capsys, "info", src, "--json", "--timezone",
                                   "America/Chicago")
        assert code == 0, err
        assert json.loads(text)["start_time"] == "2021-03-19T15:57:00.000-05:00"
    code, text, err = cli_call(capsys, "info", out, "--json")
    assert code == 0 and json.loads(text)["start_time"] == "2021-03-19T15:57:00.000-05:00"
