"""Numbers as people read them: aligned matrices, named units, a short print(result)."""

from __future__ import annotations

import dataclasses
import re
import warnings

import numpy as np
import pytest

import accelcal
from accelcal import simulate
from accelcal._format import matrix_lines
from accelcal.summary import format_still


def _fit(units_raw: str, units: str, rng: int = 3):
    sim = simulate.lab_session(simulate.random_sensor(units_raw, rng=rng), rng=rng)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", accelcal.AccelcalWarning)
        return accelcal.calibrate(sim.recording, units=units), sim


@pytest.mark.parametrize("scale", [1.0, 2.4e-4, 9.80665, 3e4])
def test_matrix_rows_align_in_one_format(scale):
    m = np.array([[1.0217, 0.0039, 0.0233], [0.0, 0.9888, 0.0011], [0.0, 0.0, 1.0118]]) * scale
    s = np.array([[8e-5, 1.2e-4, 1.3e-4], [0, 8e-5, 1.2e-4], [0, 0, 7e-5]]) * scale
    lines = matrix_lines(m, s, fixed=(m == 0))
    assert len({len(row) for row in lines}) == 1, lines  # columns line up
    cells = [c for row in lines for c in row.split("+-")[0].split()]
    assert len({("e" in c, len(c.split(".")[-1].split("e")[0])) for c in cells}) == 1, cells
    assert lines[2].split("+-")[1].split()[:2] == ["-", "-"]  # not fitted
    back = np.array([float(c) for c in cells]).reshape(3, 3)
    np.testing.assert_allclose(back, m, rtol=1e-5, atol=1e-6 * scale)


@pytest.mark.parametrize(("raw", "units", "err"), [("g", "g", "mg"), ("counts", "m/s^2", "mm/s^2"),
                                                   ("m/s^2", "m/s^2", "mm/s^2")])
def test_details_name_units_and_use_the_natural_error_unit(raw, units, err):
    res, _ = _fit(raw, units)
    text = res.details()
    assert "unknown" not in text and "counts/" not in text
    assert f"after {res.diagnostics.rms_after_mg * (1 if err == 'mg' else 9.80665):.3f} {err}" \
        in text
    if err != "mg":
        assert " mg" not in text


def test_print_of_a_result_is_short_and_details_has_the_rest():
    res, _ = _fit("g", "g")
    short = str(res)
    assert len(short.splitlines()) <= 8 and "array(" not in short
    assert "ok" in short and f"{res.diagnostics.rms_after_mg:.3f} mg" in short
    assert len(res.details().splitlines()) > len(short.splitlines())
    assert "+-" in res.details() and "+-" not in short


def test_still_table_names_raw_units():
    rec = simulate.lab_session(simulate.random_sensor("counts", rng=2), rng=2).recording
    rec = type(rec)(**{**rec.__dict__, "units": "unknown"})
    text = format_still(accelcal.find_still(rec))
    assert "unknown" not in text and re.search(r"threshold \S+ raw units", text)


def test_still_table_shows_dated_periods_on_their_clock():
    """Epoch-second periods show as clock times with the offset and their length; a device
    clock of unknown zone says so; seconds since the start stay numbers."""
    rec = simulate.lab_session(rng=3).recording
    per = accelcal.find_still(rec)
    dated = dataclasses.replace(per, t_start=per.t_start + 1_600_000_000.0,
                                t_stop=per.t_stop + 1_600_000_000.0)
    first = per.t_start[0]
    utc = format_still(dated).splitlines()
    assert "start" in utc[1] and "length s" in utc[1]
    stamp = f"2020-09-13 12:26:{40 + first:06.3f}Z"
    assert utc[2].split()[1:3] == stamp.split() and utc[2].split()[3] == \
        f"{per.t_stop[0] - first:.2f}"
    zoned = format_still(dated, {"zone": "+09:00"}).splitlines()[2]
    assert zoned.split()[1:3] == ["2020-09-13", f"21:26:{40 + first:06.3f}+09:00"]
    local = format_still(dated, {"time_is_local": True})
    assert local.splitlines()[0].endswith("times on the device's clock, its zone not stated")
    assert "t_start" in format_still(per).splitlines()[1]


@pytest.mark.parametrize("units", ["g", "m/s^2", "counts"])
def test_still_table_writes_each_column_in_one_format(units):
    """Every mean reads with the same decimals (not 0.951 beside 0.949598), std_max too,
    and each cell is its value to those decimals."""
    rec = simulate.lab_session(simulate.random_sensor(units, rng=4), rng=4).recording
    per = accelcal.find_still(rec)
    rows = format_still(per).splitlines()[2:]
    assert len(rows) == len(per)
    cells = np.array([r.split()[4:8] for r in rows])  # mean_x, mean_y, mean_z, std_max
    for block, values in ((cells[:, :3], per.mean), (cells[:, 3:], per.std.max(axis=1)[:, None])):
        decimals = {len(c.partition(".")[2]) for c in block.ravel()}
        assert len(decimals) == 1 and "e" not in "".join(block.ravel()), block
        d = decimals.pop()
        np.testing.assert_allclose(block.astype(float), values, rtol=0, atol=0.51 * 10.0**-d)
    assert len({len(r.rstrip()) for r in rows}) == 1  # the columns line up


def test_column_spec_gives_the_largest_value_its_digits():
    from accelcal._format import column_spec

    assert column_spec([0.951, -0.949598]) == ".6f"
    assert column_spec([32292.0, 36350.7]) == ".1f" and column_spec([4e6, 1.0]) == ".0f"
    assert column_spec([4.1e-3, 3.9e-3], digits=4) == ".6f"
    assert column_spec([2e-9]) == ".5e" and column_spec([3e12]) == ".5e"
    assert column_spec([0.0, np.nan]) == ".5f"
