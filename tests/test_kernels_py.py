"""The numpy kernels against the compiled ones, bit for bit, and the choice between them.

Every kernel of `accelcal._kernels_py` runs beside its C namesake on the same arguments
(hypothesis draws them: NaN, inf, the extremes of every type, empty and one-row inputs,
odd strides) and must leave the same bytes in every buffer, return the same value, or
refuse with the same error. Then the still periods of the detector's cases (lab, counts,
hand-held, free-living, GGIR windows, saturated, NaN, flat, float32 and int16 samples in
chunks, real files) must be the same on either path.
"""

from __future__ import annotations

import itertools
import re
from dataclasses import fields, replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

import accelcal
from accelcal import InputError, _blocks, _kernel_path, _kernels_py, simulate
from accelcal._kernel_path import KERNELS_ENV, kernels
from accelcal.io import read
from accelcal.still import StillPeriods, find_still
from helpers import needs_real, real
from sessions import hand_held

KERNELS = ("block_keep", "block_mean", "block_stats", "range_median", "run_sums",
           "window_std")
# kernels that only the extension has, on purpose: their callers fall back to numpy code
# of their own when `hasattr(kernels, name)` is false
COMPILED_ONLY: frozenset[str] = frozenset({  # the device decoders (accelcal.io): their
    "cwa_check", "cwa_times", "cwa_decode",  # numpy readers are the references they
    "cwa_stats",  # (cwa_stats: the chunked decoder and the detector's block kernels)
    "bin_pages", "bin_samples", "bin_stats",  # are tested against (test_io_compiled.py)
    "gt3x_starts", "gt3x_activity",
    "gt3x_stats",  # (as cwa_stats: the chunks and the detector's block kernels)
})


def _compiled():
    return pytest.importorskip("accelcal._kernels", reason="the compiled extension is not "
                               "built")


@pytest.fixture(autouse=True)
def _fresh_choice():
    """Each test picks the kernels anew (the choice is cached per setting)."""
    _kernel_path._pick.cache_clear()
    yield
    _kernel_path._pick.cache_clear()


def _same_call(name: str, *args: Any, signed_zeros: bool = True) -> Any:
    """Kernel `name` of both modules on copies of `args`: the same return value and the
    same bytes in every array argument afterwards (outputs, rails updated in place), or
    the same exception with the same message; -0.0 and 0.0 count as one value where not
    `signed_zeros`. Returns the compiled one's result."""
    c = _compiled()
    done = []
    for module in (c, _kernels_py):
        copies = [a.copy() if isinstance(a, np.ndarray) and a.flags.c_contiguous else a
                  for a in args]
        try:
            done.append((getattr(module, name)(*copies), copies, None))
        except (ValueError, TypeError) as exc:
            done.append((None, copies, (type(exc), str(exc))))
    (r_c, a_c, e_c), (r_p, a_p, e_p) = done
    assert e_p == e_c, f"{name}: numpy {e_p}, compiled {e_c}"
    assert r_p == r_c and type(r_p) is type(r_c), name
    for i, (x, y) in enumerate(zip(a_c, a_p, strict=True)):
        if isinstance(x, np.ndarray):
            assert np.array_equal(x, y, equal_nan=x.dtype.kind == "f"), (name, i)
            if not signed_zeros and x.dtype.kind == "f":
                x, y = x + x.dtype.type(0.0), y + y.dtype.type(0.0)  # -0.0 + 0.0 is 0.0
            assert x.tobytes() == y.tobytes(), (name, i)  # signed zeros and NaNs too
    return r_c


def _floats(dtype=np.float64) -> st.SearchStrategy:
    return st.floats(width=np.dtype(dtype).itemsize * 8)


def _garbage(shape, dtype, seed: int) -> np.ndarray:
    """An output buffer of random bytes: items a kernel must not write stay as they are."""
    nbytes = int(np.prod(shape)) * np.dtype(dtype).itemsize
    raw = np.random.default_rng(seed).integers(0, 256, nbytes, dtype=np.uint8)
    return raw.view(dtype).reshape(shape)


_SAMPLE_TYPES = (np.float64, np.float32, np.int16, np.int32)


def _elements(dtype) -> st.SearchStrategy:
    if np.dtype(dtype).kind == "f":
        return _floats(dtype)
    info = np.iinfo(dtype)
    return st.integers(int(info.min), int(info.max))


def _layout(base: np.ndarray, layout: str) -> np.ndarray:
    m = len(base) - 7
    return {"C": lambda: base[:m], "Fortran": lambda: np.asfortranarray(base)[3:m + 3],
            "reversed": lambda: base[::-1][:m],
            "column slice": lambda: np.column_stack([base, base])[:m, 2:5]}[layout]()


@settings(max_examples=200, deadline=None)
@given(data=st.data(), dtype=st.sampled_from(_SAMPLE_TYPES), m=st.integers(0, 90),
       size=st.integers(1, 25), layout=st.sampled_from(["C", "Fortran", "reversed",
                                                        "column slice"]))
def test_block_stats(data, dtype, m, size, layout):
    base = data.draw(arrays(dtype, (m + 7, 3), elements=_elements(dtype)))
    if base.dtype.kind == "f":  # NaN and inf in most examples
        for i, j, x in data.draw(st.lists(st.tuples(st.integers(0, m + 6), st.integers(0, 2),
                                                     st.sampled_from([np.nan, np.inf, -np.inf])),
                                           max_size=3)):
            base[i, j] = x
    nb = -(-m // size)
    outs = [_garbage((nb, 3), np.float64, k) for k in range(4)]
    _same_call("block_stats", _layout(base, layout), m, size, *outs)


@settings(max_examples=60, deadline=None)
@given(m=st.integers(1, 300), size=st.integers(1, 40), offset=st.sampled_from([0.0, 3e4]),
       seed=st.integers(0, 2**32 - 1))
def test_block_stats_of_noise_about_an_offset(m, size, offset, seed):
    acc = offset + np.random.default_rng(seed).normal(0.0, 0.01, (m, 3))
    nb = -(-m // size)
    _same_call("block_stats", acc, m, size, *(np.empty((nb, 3)) for _ in range(4)))


def _block_table(data, nb: int) -> tuple[np.ndarray, ...]:
    """mean, m2, lo, hi of nb blocks: levels on a coarse grid (ties: rails), flat blocks,
    float32-rounding values, NaN, inf and huge values."""
    grid = st.sampled_from([-1.5, -1.0, -0.0, 0.0, 0.5, 1.0, 1.0 + 1e-9, 3e38, 1e300])
    value = st.one_of(grid, _floats(), st.sampled_from([np.nan, np.inf, -np.inf]))
    cols = [data.draw(arrays(np.float64, (nb, 3), elements=value)) for _ in range(4)]
    if nb and data.draw(st.booleans()):
        cols[3][: nb // 2] = cols[2][: nb // 2]  # flat blocks
    return tuple(cols)


@settings(max_examples=200, deadline=None)
@given(data=st.data(), nb=st.integers(0, 40), chunks=st.integers(1, 3),
       bound=st.sampled_from([0.0, 1e-4, 1.0, np.inf, np.nan]))
def test_block_keep(data, nb, chunks, bound):
    mean, m2, lo, hi = _block_table(data, nb)
    rails = [np.repeat([-np.inf, np.inf], 3), np.zeros(6, np.int64), np.zeros(6)]
    if data.draw(st.booleans()):  # rails from earlier chunks
        rails = [data.draw(arrays(np.float64, 6, elements=st.sampled_from(
                     [-1.0, 0.0, -0.0, 1.0, 0.5, np.inf, -np.inf]))),
                 data.draw(arrays(np.int64, 6, elements=st.integers(0, 9))),
                 data.draw(arrays(np.float64, 6, elements=st.sampled_from([0.0, 1e-3, 2.0])))]
    c = _compiled()
    state = {"c": [r.copy() for r in rails], "p": [r.copy() for r in rails]}
    for a, z in itertools.pairwise(np.linspace(0, nb, chunks + 1).astype(int)):
        k = int(z - a)
        parts = [np.ascontiguousarray(x[a:z]) for x in (mean, m2, lo, hi)]
        got = {}
        for key, module in (("c", c), ("p", _kernels_py)):
            table = [_garbage((k, 3), np.float64, 1), _garbage((k, 3), np.float32, 2),
                     _garbage((k, 3), np.float32, 3), _garbage((k, 3), np.float32, 4),
                     np.zeros(k, np.bool_), _garbage(k, np.int64, 5)]
            r = module.block_keep(*parts, k, bound, *state[key], *table)
            got[key] = (r, table)
        assert got["p"][0] == got["c"][0]
        for x, y in zip(got["c"][1], got["p"][1], strict=True):
            assert x.tobytes() == y.tobytes()
        for x, y in zip(state["c"], state["p"], strict=True):
            assert x.tobytes() == y.tobytes()


def _ranges(data, nb: int, k: int) -> tuple[np.ndarray, np.ndarray]:
    """k ranges of blocks: disjoint and sorted (as the detector gives), or any (also bad
    ones, for the refusals)."""
    kind = data.draw(st.sampled_from(["disjoint", "any", "bad"]))
    if kind == "disjoint" and 2 * k <= nb + 1:
        cuts = np.sort(data.draw(st.lists(st.integers(0, nb), min_size=2 * k, max_size=2 * k,
                                          unique=True))).astype(np.int64)
        return np.ascontiguousarray(cuts[0::2]), np.ascontiguousarray(cuts[1::2])
    lo = np.array(data.draw(st.lists(st.integers(0, max(nb - 1, 0)), min_size=k, max_size=k)),
                  np.int64)
    hi = np.minimum(lo + np.array(data.draw(st.lists(st.integers(1, 12), min_size=k,
                                                     max_size=k)), np.int64), nb)
    if kind == "bad" and k:
        i = data.draw(st.integers(0, k - 1))
        lo[i], hi[i] = data.draw(st.sampled_from([(-1, 1), (2, 2), (0, nb + 1), (3, 1)]))
    return lo, hi


@settings(max_examples=200, deadline=None)
@given(data=st.data(), nb=st.integers(1, 50), k=st.integers(0, 5),
       temp=st.sampled_from(["none", "some", "all"]))
def test_run_sums(data, nb, k, temp):
    n = data.draw(arrays(np.int32, nb, elements=st.integers(1, 300)))
    mean = data.draw(st.sampled_from([0.0, 3e4])) + data.draw(
        arrays(np.float64, (nb, 3), elements=st.floats(-10.0, 10.0)))
    m2 = data.draw(arrays(np.float32, (nb, 3), elements=st.floats(0.0, 1e3, width=32)))
    t = data.draw(arrays(np.float32, nb, elements=st.floats(-40.0, 80.0, width=32)))
    t[np.random.default_rng(nb).random(nb) < {"none": 1.0, "some": 0.4, "all": 0.0}[temp]] \
        = np.nan
    if data.draw(st.booleans()):  # NaN, inf and extremes anywhere
        mean.flat[data.draw(st.integers(0, 3 * nb - 1))] = data.draw(_floats())
        m2.flat[data.draw(st.integers(0, 3 * nb - 1))] = data.draw(_floats(np.float32))
        t[data.draw(st.integers(0, nb - 1))] = data.draw(_floats(np.float32))
    lo, hi = _ranges(data, nb, k)
    rows = int(np.clip(hi - lo, 0, None).sum())
    outs = [_garbage(rows + 1, np.float64, 1), _garbage((rows + 1, 3), np.float64, 2),
            _garbage((rows + 1, 3), np.float64, 3), _garbage(rows + 1, np.float64, 4),
            _garbage(rows + 1, np.float64, 5)]
    _same_call("run_sums", n, mean, m2, t, lo, hi, k, *outs)


@settings(max_examples=200, deadline=None)
@given(data=st.data(), nb=st.integers(1, 60), k=st.integers(0, 6))
def test_range_median(data, nb, k):
    value = st.one_of(st.sampled_from([0.0, 0.5, 0.25]), st.floats(0.0, 1.0, width=32),
                      _floats(np.float32))
    m2 = data.draw(arrays(np.float32, (nb, 3), elements=value))
    n = data.draw(arrays(np.int32, nb, elements=st.sampled_from([0, 1, 2, 3, 24, 25, 2**30])))
    lo, hi = _ranges(data, nb, k)
    # which of several -0.0 and 0.0 is the middle one follows the C's selection order:
    # the values are those of np.median (the detector's squared deviations are never -0.0)
    _same_call("range_median", m2, n, lo, hi, k, _garbage((k, 3), np.float64, 0),
               signed_zeros=False)


@settings(max_examples=150, deadline=None)
@given(data=st.data(), m=st.integers(0, 120), size=st.integers(1, 30))
def test_block_mean(data, m, size):
    x = data.draw(arrays(np.float64, m, elements=st.one_of(
        st.floats(-50.0, 50.0), _floats(), st.sampled_from([np.nan, np.inf, -0.0]))))
    _same_call("block_mean", x, m, size, _garbage(-(-m // size), np.float64, m))


@settings(max_examples=150, deadline=None)
@given(data=st.data(), nb=st.integers(1, 40), w=st.integers(1, 8),
       offset=st.sampled_from([0.0, 3e4]))
def test_window_std(data, nb, w, offset):
    n = data.draw(arrays(np.int32, nb, elements=st.sampled_from([1, 2, 24, 25, 250])))
    mean = offset + data.draw(arrays(np.float64, (nb, 3), elements=st.floats(-1.0, 1.0)))
    m2 = data.draw(arrays(np.float32, (nb, 3), elements=st.floats(0.0, 10.0, width=32)))
    if data.draw(st.booleans()):
        mean.flat[data.draw(st.integers(0, 3 * nb - 1))] = data.draw(_floats())
        m2.flat[data.draw(st.integers(0, 3 * nb - 1))] = data.draw(_floats(np.float32))
    w = min(w, nb)
    _same_call("window_std", n, mean, m2, nb, w, _garbage((nb - w + 1, 3), np.float32, 0))


def test_the_refusals_are_the_compiled_ones():
    """Short buffers, bad sizes, bad sample types and read-only outputs: the same error
    and message on both paths."""
    z3, f3 = np.zeros((4, 3)), np.zeros((4, 3), np.float32)
    acc = np.zeros((10, 3))
    rails = (np.zeros(6), np.zeros(6, np.int64), np.zeros(6))
    cases = [
        ("block_stats", acc, 10, 5, np.empty((1, 3)), *(np.empty((2, 3)) for _ in range(3))),
        ("block_stats", acc, 11, 5, *(np.empty((3, 3)) for _ in range(4))),
        ("block_stats", acc, 2**62, 4, *(np.empty((3, 3)) for _ in range(4))),
        ("block_stats", acc, -1, 4, *(np.empty((3, 3)) for _ in range(4))),
        ("block_stats", acc, 10, 0, *(np.empty((3, 3)) for _ in range(4))),
        ("block_stats", acc, 10, 5, bytes(48), *(np.empty((2, 3)) for _ in range(3))),
        ("block_stats", acc, 10.0, 5, *(np.empty((2, 3)) for _ in range(4))),
        ("block_mean", np.zeros(4), 4, 0, np.empty(4)),
        ("block_mean", np.zeros(4), 5, 2, np.empty(4)),
        ("block_mean", np.zeros(8)[::2], 4, 2, np.empty(4)),
        ("window_std", np.zeros(2, np.int32), np.zeros((3, 3)), f3[:3], 3, 2,
         np.empty((2, 3), np.float32)),
        ("window_std", np.zeros(3, np.int32), np.zeros((3, 3)), f3[:3], 3, 4,
         np.empty((2, 3), np.float32)),
        ("block_keep", z3, z3, z3, z3, 4, 1.0, *rails, z3, f3[:3], f3, f3,
         np.zeros(4, np.bool_), np.zeros(4, np.int64)),
        ("block_keep", z3, z3, z3, z3, 4, 1.0, rails[0], np.zeros(5, np.int64), rails[2],
         z3, f3, f3, f3, np.zeros(4, np.bool_), np.zeros(4, np.int64)),
        ("block_keep", z3, z3, z3, z3, -1, 1.0, *rails, z3, f3, f3, f3,
         np.zeros(4, np.bool_), np.zeros(4, np.int64)),
        ("range_median", f3, np.full(4, 5, np.int32), np.array([3]), np.array([5]), 1,
         np.empty((1, 3))),
        ("range_median", f3, np.full(4, 5, np.int32), np.array([0]), np.array([4]), 2,
         np.empty((2, 3))),
        ("range_median", f3, np.full(4, 5, np.int32), np.array([0]), np.array([4]), -1,
         np.empty((1, 3))),
        ("run_sums", np.ones(4, np.int32), z3, f3, np.zeros(4, np.float32), np.array([0]),
         np.array([4]), -1, *(np.empty(5) for _ in range(5))),
        ("run_sums", np.ones(4, np.int32), z3, f3, np.zeros(4, np.float32), np.array([2]),
         np.array([1]), 1, *(np.empty(5) for _ in range(5))),
        ("run_sums", np.ones(4, np.int32), z3, f3, np.zeros(3, np.float32), np.array([0]),
         np.array([4]), 1, *(np.empty(15) for _ in range(5))),
        ("run_sums", np.ones(4, np.int32), z3, f3, np.zeros(4, np.float32), np.array([0]),
         np.array([4]), 1, np.empty(4), *(np.empty(15) for _ in range(4))),
    ]
    wrong = [acc.astype(t) for t in (np.float16, np.uint16, np.int64, ">f8", ">i2")]
    wrong += [acc[:, :2], np.frombuffer(np.zeros(121, np.uint8).data, np.float32, 30, 1)
              .reshape(10, 3)]
    cases += [("block_stats", w, 10, 5, *(np.empty((2, 3)) for _ in range(4))) for w in wrong]
    c = _compiled()
    for name, *args in cases:
        with pytest.raises((ValueError, TypeError)) as want:
            getattr(c, name)(*args)
        with pytest.raises(want.type) as got:
            getattr(_kernels_py, name)(*args)
        assert str(got.value) == str(want.value) or want.type is TypeError, (name, got.value)


# ----------------------------------------------------------------------------- the choice
def test_the_numpy_kernels_are_the_compiled_ones_by_name():
    c = _compiled()
    have = {n for n in dir(c) if not n.startswith("_")}
    assert set(KERNELS) <= have and set(_kernels_py.__all__) == set(KERNELS)
    missing = have - set(KERNELS) - COMPILED_ONLY
    assert not missing, (f"the compiled kernels {sorted(missing)} have no numpy twin in "
                         "accelcal._kernels_py: add one (the same results to the bit), or "
                         "list them in COMPILED_ONLY when their callers fall back to numpy "
                         "code of their own")


def test_every_module_takes_the_kernels_from_the_one_place():
    """A module that imported `accelcal._kernels` itself would fail to import where the
    extension is not built: all take `kernels` from `accelcal._kernel_path`."""
    direct = re.compile(r"^\s*(from\s+\.+\s+import\s+([\w\s,()]*\b)?_kernels\b(?!_)|"
                        r"(from|import)\s+accelcal\._kernels\b(?!_))", re.M)
    root = Path(accelcal.__file__).parent
    found = [str(p.relative_to(root)) for p in sorted(root.rglob("*.py"))
             if p.name != "_kernel_path.py" and direct.search(p.read_text(encoding="utf-8"))]
    assert not found, (f"{found} import accelcal._kernels directly: write `from "
                       "._kernel_path import kernels as _kernels` (with `..` in a subpackage)")


def test_the_setting_picks_the_kernels(monkeypatch):
    monkeypatch.setenv(KERNELS_ENV, "numpy")
    assert kernels.block_stats is _kernels_py.block_stats
    assert _kernel_path.describe() == "numpy; ACCELCAL_KERNELS=numpy"
    monkeypatch.setenv(KERNELS_ENV, " NumPy ")
    assert _kernel_path.describe() == "numpy; ACCELCAL_KERNELS=numpy"
    monkeypatch.setenv(KERNELS_ENV, "fortran")
    with pytest.raises(InputError, match=r"ACCELCAL_KERNELS='fortran': give numpy"):
        kernels.block_stats  # noqa: B018
    with pytest.raises(InputError, match="ACCELCAL_KERNELS='fortran'"):
        find_still(np.zeros((1000, 3)), fs=100.0)
    c = _compiled()  # where the extension is built, it runs unless numpy is asked for
    for setting in ("", "auto", "compiled"):
        monkeypatch.setenv(KERNELS_ENV, setting)
        assert kernels.block_stats is c.block_stats
        assert _kernel_path.describe() == "compiled C"


def test_without_the_extension_numpy_runs_and_says_so(monkeypatch):
    monkeypatch.setitem(__import__("sys").modules, "accelcal._kernels", None)  # ImportError
    monkeypatch.delenv(KERNELS_ENV, raising=False)
    assert _kernel_path.describe() == "numpy; no compiled extension"
    assert kernels.window_std is _kernels_py.window_std
    assert len(find_still(simulate.lab_session(n_poses=6, rng=1).recording)) == 6
    monkeypatch.setenv(KERNELS_ENV, "compiled")
    with pytest.raises(InputError, match=r"ACCELCAL_KERNELS=compiled, but accelcal's "
                                         r"compiled extension is not built .*unset"):
        kernels.block_stats  # noqa: B018


def test_a_kernel_only_the_extension_has_is_a_clear_error(monkeypatch):
    monkeypatch.setenv(KERNELS_ENV, "numpy")
    assert not hasattr(kernels, "cwa_decode")  # callers with a fallback ask first
    with pytest.raises(AttributeError, match=r"the numpy kernels have no 'cwa_decode': it "
                                             "needs accelcal's compiled extension"):
        kernels.cwa_decode  # noqa: B018
    assert set(KERNELS) <= set(dir(kernels))


# ---------------------------------------------------------------- still periods on either path
def _same_periods(a: StillPeriods, b: StillPeriods) -> None:
    """Every column to the bit, the threshold and the detector's facts."""
    assert len(a) > 0
    for f in fields(StillPeriods):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray):
            assert x.dtype == y.dtype and x.tobytes() == y.tobytes(), f.name
        elif isinstance(x, float):
            assert np.float64(x).tobytes() == np.float64(y).tobytes(), f.name
        else:
            assert x == y or (x != x and y != y), f.name


def _cases() -> dict[str, tuple[Any, dict[str, Any]]]:
    lab = simulate.lab_session(n_poses=16, temperature=(20.0, 30.0), rng=2).recording
    sat = simulate.lab_session(replace(simulate.random_sensor("g", rng=6), range_g=0.9),
                               n_poses=16, rng=6).recording
    with_nan, flat = lab.acc.copy(), lab.acc.copy()
    with_nan[5000:5003] = np.nan
    flat[200:3000] = flat[200]
    free = simulate.free_living(hours=1, fs=50, rng=8).recording
    counts = np.clip(np.round(lab.acc * 4096), -32768, 32767).astype(np.int16)
    return {
        "lab": (lab, {}),
        "lab m/s^2": (simulate.lab_session(simulate.random_sensor("m/s^2", rng=1), n_poses=20,
                                           rng=2).recording, {}),
        "counts": (simulate.lab_session(simulate.random_sensor("counts", rng=1), n_poses=12,
                                        rng=3).recording, {}),
        "hand-held g": (hand_held("g"), {}),
        "hand-held counts": (hand_held("counts"), {}),
        "free-living": (free, {}),
        "ggir windows": (free, {"window": 10.0, "threshold": 0.013, "min_duration": 0.0,
                                "merge": False}),
        "saturated": (sat, {}),
        "nan": (replace(lab, acc=with_nan), {}),
        "flat": (replace(lab, acc=flat), {}),
        "float32 in chunks": (list(replace(lab, acc=lab.acc.astype(np.float32)).chunks(997)),
                              {}),
        "int16 in chunks": (list(replace(lab, acc=counts, units="counts").chunks(4099)), {}),
        "fortran array": (np.asfortranarray(lab.acc), {"fs": lab.fs}),
    }


CASES = _cases()


@pytest.mark.parametrize("name", sorted(CASES))
def test_still_periods_are_the_same_on_the_numpy_path(name, monkeypatch):
    _compiled()
    data, kw = CASES[name]
    monkeypatch.setenv(KERNELS_ENV, "compiled")
    want = find_still(data, **kw)
    monkeypatch.setenv(KERNELS_ENV, "numpy")
    _same_periods(find_still(data, **kw), want)


def test_threaded_numpy_kernels_and_a_calibration_are_the_compiled_ones(monkeypatch):
    _compiled()
    rec = simulate.free_living(hours=1.0, rng=4).recording
    lab = simulate.lab_session(n_poses=16, rng=3).recording
    monkeypatch.setenv(KERNELS_ENV, "compiled")
    want, cal = find_still(rec), accelcal.calibrate(lab).calibration
    monkeypatch.setattr(_blocks, "_PARALLEL_ROWS", 1000)
    monkeypatch.setattr(_blocks, "threads", lambda: 3)
    monkeypatch.setenv(KERNELS_ENV, "numpy")
    _same_periods(find_still(rec), want)
    got = accelcal.calibrate(lab).calibration
    assert got.matrix.tobytes() == cal.matrix.tobytes()
    assert got.offset.tobytes() == cal.offset.tobytes()


@needs_real
@pytest.mark.parametrize("rel", ["imu_tk/xsens_acc.mat", "openmovement/example-610-steps.cwa"])
def test_real_files_give_the_same_periods_on_the_numpy_path(rel, monkeypatch):
    _compiled()
    rec = read(real(rel))
    monkeypatch.setenv(KERNELS_ENV, "compiled")
    want = find_still(list(rec.chunks(4099)))
    monkeypatch.setenv(KERNELS_ENV, "numpy")
    _same_periods(find_still(list(rec.chunks(4099))), want)


def test_version_says_which_kernels_run(monkeypatch, capsys):
    from accelcal.cli import run

    monkeypatch.setenv(KERNELS_ENV, "numpy")
    assert run(["--version"]) == 0
    assert capsys.readouterr().out == \
        f"accelcal {accelcal.__version__} (kernels: numpy; ACCELCAL_KERNELS=numpy)\n"
    monkeypatch.setitem(__import__("sys").modules, "accelcal._kernels", None)
    monkeypatch.delenv(KERNELS_ENV)
    _kernel_path._pick.cache_clear()
    assert run(["--version"]) == 0
    assert capsys.readouterr().out.endswith("(kernels: numpy; no compiled extension)\n")
    monkeypatch.setenv(KERNELS_ENV, "fast")
    assert run(["--version"]) == 2
    out = capsys.readouterr()
    assert out.out == "" and out.err == ("accelcal: error: ACCELCAL_KERNELS='fast': give numpy "
                                         "(the pure-numpy kernels), compiled (the C extension) "
                                         "or auto, or leave it unset\n")
    monkeypatch.undo()
    _kernel_path._pick.cache_clear()
    if _kernel_path.active()[0] is not _kernels_py:
        assert run(["--version"]) == 0
        assert capsys.readouterr().out.endswith(" (kernels: compiled C)\n")
