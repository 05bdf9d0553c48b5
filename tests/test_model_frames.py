"""`Calibration.apply` on data frames: the frame type, index and other columns kept, the
axis columns (found by the readers' naming rules) calibrated as the array path does."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import polars as pl
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from accelcal import Calibration, InputError, TemperatureTerms

pd = pytest.importorskip("pandas")

_M = np.array([[1.02, 0.01, -0.03], [0.02, 0.98, 0.015], [-0.01, 0.04, 1.01]])
_B = np.array([0.02, -0.01, 0.03])
_TEMP = TemperatureTerms(21.5, np.array([1e-3, -2e-3, 5e-4]), np.array([2e-4, -1e-4, 3e-4]))


def _cal(temperature: bool = False, matrix: np.ndarray = _M, offset: np.ndarray = _B
         ) -> Calibration:
    return Calibration(matrix, offset, model="full", units="g", gravity=1.0, raw_units="g",
                       temperature=_TEMP if temperature else None)


def _samples(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    return rng.normal(0.0, 1.0, (n, 3)), rng.uniform(10.0, 35.0, n)


def _close(got: np.ndarray, cal: Calibration, acc: np.ndarray,
           temp: np.ndarray | None = None) -> None:
    """Equal to the array path to rounding: polars sums the three products without a fused
    multiply-add, so each value may differ by a few units in the last place of the sizes
    summed (the terms' magnitudes, not the result's, which may cancel)."""
    want = cal.apply(acc, temp)
    size = np.abs(acc) @ np.abs(cal.matrix).T
    if temp is not None and cal.temperature is not None:
        dt = np.abs(temp - cal.temperature.t0)[:, None]
        t = cal.temperature
        size = size * (1 + dt * np.abs(t.gain_tc)) + dt * np.abs(t.offset_tc)
    size = size + np.abs(cal.offset)
    np.testing.assert_array_less(np.abs(got - want), 8 * np.finfo(float).eps * size + 1e-300)


# -- pandas --------------------------------------------------------------------------------


def test_pandas_keeps_index_columns_and_matches_the_array_path_exactly() -> None:
    acc, temp = _samples(500)
    index = pd.date_range("2024-01-01", periods=500, freq="20ms", name="when")
    frame = pd.DataFrame({"acc_x": acc[:, 0], "label": "walk", "acc_y": acc[:, 1],
                          "acc_z": acc[:, 2], "temperature": temp}, index=index)
    before = frame.copy()
    cal = _cal(temperature=True)
    out = cal.apply(frame)
    assert type(out) is pd.DataFrame
    assert out.index.equals(index) and out.index.name == "when"
    assert list(out.columns) == list(frame.columns)
    assert [str(out[c].dtype) for c in ("acc_x", "acc_y", "acc_z")] == ["float64"] * 3
    np.testing.assert_array_equal(out[["acc_x", "acc_y", "acc_z"]].to_numpy(),
                                  cal.apply(acc, temp))
    pd.testing.assert_series_equal(out["label"], frame["label"])
    pd.testing.assert_series_equal(out["temperature"], frame["temperature"])
    pd.testing.assert_frame_equal(frame, before)  # the caller's frame is left alone


def test_pandas_integer_counts_give_float64_and_non_string_labels_work() -> None:
    counts = np.array([[0, 0, 4096], [4096, 0, 0], [0, -4096, 0]], dtype=np.int16)
    frame = pd.DataFrame({"x": counts[:, 0], "y": counts[:, 1], "z": counts[:, 2], 7: [1, 2, 3]})
    cal = Calibration(np.eye(3) / 4096, np.zeros(3), raw_units="counts")
    out = cal.apply(frame)
    assert out.dtypes.tolist()[:3] == [np.float64] * 3
    np.testing.assert_array_equal(out[["x", "y", "z"]].to_numpy(), np.eye(3)[[2, 0, 1]] *
                                  [[1, 1, 1], [1, 1, 1], [1, -1, 1]])
    assert out[7].tolist() == [1, 2, 3]


def test_pandas_missing_temperatures_are_refused_as_for_arrays() -> None:
    acc, temp = _samples(4)
    temp[2] = np.nan
    frame = pd.DataFrame({"x": acc[:, 0], "y": acc[:, 1], "z": acc[:, 2], "temp": temp})
    with pytest.raises(InputError, match=r"^1 temperatures are missing .*first at sample 2"):
        _cal(temperature=True).apply(frame)


# -- polars --------------------------------------------------------------------------------


def _polars_frame(n: int, seed: int = 0) -> tuple[pl.DataFrame, np.ndarray, np.ndarray]:
    acc, temp = _samples(n, seed)
    frame = pl.DataFrame({"time": np.arange(n) / 50.0, "ax": acc[:, 0], "ay": acc[:, 1],
                          "az": acc[:, 2], "temperature": temp, "note": ["a"] * n})
    return frame, acc, temp


@pytest.mark.parametrize("temperature", [False, True])
def test_polars_with_a_time_column_keeps_its_columns(temperature: bool) -> None:
    frame, acc, temp = _polars_frame(300)
    cal = _cal(temperature)
    out = cal.apply(frame)
    assert type(out) is pl.DataFrame
    assert out.columns == frame.columns
    assert out.schema["ax"] == out.schema["ay"] == out.schema["az"] == pl.Float64
    _close(out.select("ax", "ay", "az").to_numpy(), cal, acc, temp if temperature else None)
    assert out.drop("ax", "ay", "az").equals(frame.drop("ax", "ay", "az"))


@pytest.mark.parametrize("temperature", [False, True])
def test_lazy_frame_stays_lazy_and_collects_to_the_eager_result(temperature: bool) -> None:
    frame, acc, temp = _polars_frame(300, seed=1)
    cal = _cal(temperature)
    lazy = cal.apply(frame.lazy())
    assert isinstance(lazy, pl.LazyFrame)
    assert lazy.collect_schema().names() == frame.columns
    collected = lazy.collect()
    assert collected.equals(cal.apply(frame))  # one set of expressions for both
    _close(collected.select("ax", "ay", "az").to_numpy(), cal, acc,
           temp if temperature else None)


def test_lazy_frame_is_not_computed_before_collect() -> None:
    runs: list[int] = []

    def source(df: pl.DataFrame) -> pl.DataFrame:
        runs.append(df.height)
        return df

    upstream = pl.LazyFrame({"x": [1.0, 2.0], "y": [0.0, 0.0], "z": [0.0, 0.0]})
    lazy = _cal().apply(upstream.map_batches(source))
    assert runs == []  # building the calibrated query computed nothing
    assert lazy.collect().height == 2
    assert sum(runs) == 2


def test_lazy_frame_without_a_temperature_calibrates_to_null() -> None:
    frame = pl.LazyFrame({"x": [0.0, 0.1, 0.2], "y": [0.0] * 3, "z": [1.0] * 3,
                          "temperature": [20.0, None, float("nan")]})
    out = _cal(temperature=True).apply(frame).collect()
    assert out["x"].is_null().to_list() == [False, True, True]
    with pytest.raises(InputError, match=r"^2 temperatures are missing .*first at sample 1"):
        _cal(temperature=True).apply(frame.collect())


def test_polars_nulls_stay_null_and_counts_become_float64() -> None:
    frame = pl.DataFrame({"x": [0, None, 4096], "y": [0, 0, 0], "z": [4096, 4096, 0]},
                         schema={"x": pl.Int32, "y": pl.Int16, "z": pl.Int64})
    cal = Calibration(np.eye(3) / 4096, np.zeros(3), raw_units="counts")
    out = cal.apply(frame)
    assert out.schema == pl.Schema({"x": pl.Float64, "y": pl.Float64, "z": pl.Float64})
    # every output axis depends on every raw axis (M r): a missing x leaves the row unknown
    assert out.rows() == [(0.0, 0.0, 1.0), (None, None, None), (1.0, 0.0, 0.0)]


# -- every frame type against the array path -----------------------------------------------

_matrices = arrays(np.float64, (3, 3), elements=st.floats(-0.2, 0.2)).map(
    lambda e: np.eye(3) + e)
_samples_strategy = arrays(np.float64, st.tuples(st.integers(0, 40), st.just(3)),
                           elements=st.floats(-1e4, 1e4))


@settings(max_examples=60, deadline=None)
@given(m=_matrices, b=arrays(np.float64, 3, elements=st.floats(-5, 5)), acc=_samples_strategy,
       kind=st.sampled_from(["pandas", "polars", "lazy"]))
def test_frames_round_trip_against_the_array_path(
    m: np.ndarray, b: np.ndarray, acc: np.ndarray, kind: str
) -> None:
    cal = Calibration(m, b)
    data = {"t": np.arange(len(acc), dtype=float), "X (g)": acc[:, 0], "Y (g)": acc[:, 1],
            "Z (g)": acc[:, 2]}
    want = cal.apply(acc)
    axes = ["X (g)", "Y (g)", "Z (g)"]
    if kind == "pandas":
        out = cal.apply(pd.DataFrame(data, index=np.arange(len(acc)) * 2))
        np.testing.assert_array_equal(out[axes].to_numpy(), want)
        np.testing.assert_array_equal(out.index, np.arange(len(acc)) * 2)
        back = cal.invert(out[axes].to_numpy())
    else:
        frame = pl.DataFrame(data)
        out = cal.apply(frame.lazy() if kind == "lazy" else frame)
        out = out.collect() if kind == "lazy" else out
        _close(out.select(axes).to_numpy(), cal, acc)
        back = cal.invert(out.select(axes).to_numpy())
        assert out["t"].to_list() == data["t"].tolist()
    np.testing.assert_allclose(back, acc, rtol=1e-9, atol=1e-9)


def test_zero_rows_give_zero_rows() -> None:
    cal = _cal()
    assert cal.apply(pl.DataFrame(schema={"x": pl.Float64, "y": pl.Float64,
                                          "z": pl.Float64})).height == 0
    assert len(cal.apply(pd.DataFrame({"x": [], "y": [], "z": []}))) == 0


# -- columns and refusals ------------------------------------------------------------------


def test_columns_by_name_when_the_rules_do_not_find_them() -> None:
    frame = pl.DataFrame({"a": [1.0], "b": [0.0], "c": [0.0], "deg": [21.5]})
    cal = _cal(temperature=True)
    out = cal.apply(frame, columns={"x": "a", "y": "b", "z": "c", "temperature": "deg"})
    _close(out.select("a", "b", "c").to_numpy(), cal, np.array([[1.0, 0, 0]]), np.array([21.5]))
    with pytest.raises(InputError, match="cannot find acceleration column"):
        cal.apply(frame)


def test_frame_refusals_are_one_line_input_errors() -> None:
    frame = pl.DataFrame({"x": [1.0], "y": [0.0], "z": [0.0]})
    cases = [
        (lambda: _cal(temperature=True).apply(frame), "no temperature column"),
        (lambda: _cal().apply(frame, out=np.empty((1, 3))), "`out` applies to arrays"),
        (lambda: _cal().apply(frame, [20.0]), "temperature is its column"),
        (lambda: _cal().apply(np.zeros((1, 3)), columns="x,y,z"), "`columns` names the"),
        (lambda: _cal().apply(frame.with_columns(pl.col("y").cast(pl.String))),
         "column 'y' (y) holds non-numbers (String)"),
        (lambda: _cal().apply(pd.DataFrame({"x": ["1"], "y": [0.0], "z": [0.0]})),
         "column 'x' (x) holds non-numbers"),
        (lambda: _cal().apply(pl.DataFrame({"x": [1.0], "ax": [1.0], "y": [0.0], "z": [0.0]})),
         "several columns could be x"),
        (lambda: _cal().apply(pl.Series([1.0, 2.0, 3.0])), "must be an (n, 3) array"),
        (lambda: _cal(temperature=True).apply(np.zeros((2, 3)), ["a", "b"]),
         "`temperature` must hold numbers"),
    ]
    for call, fragment in cases:
        with pytest.raises(InputError) as info:
            call()
        assert fragment in str(info.value) and "\n" not in str(info.value), str(info.value)


def test_pandas_is_imported_only_for_a_pandas_frame() -> None:
    code = ("import sys, numpy as np, accelcal\n"
            "cal = accelcal.Calibration(np.eye(3), np.zeros(3))\n"
            "cal.apply(np.zeros((2, 3)))\n"
            "print('pandas' in sys.modules)\n")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                            check=True)
    assert result.stdout.strip() == "False"


def test_pandas_with_repeated_labels_of_other_columns() -> None:
    frame = pd.DataFrame([[1.0, 0.0, 0.0, "a", "b"]], columns=["x", "y", "z", "n", "n"])
    out = _cal().apply(frame)
    assert list(out.columns) == ["x", "y", "z", "n", "n"]
    np.testing.assert_array_equal(out[["x", "y", "z"]].to_numpy(),
                                  _cal().apply(np.array([[1.0, 0.0, 0.0]])))
