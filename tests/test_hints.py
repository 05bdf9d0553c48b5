"""Messages keep the parameters they name as hints (accelcal._hints), and the command line
writes those hints as flags: no words are parsed out of prose (issue 23: `as_flags` as a
regex over the library's messages is gone)."""

from __future__ import annotations

import ast
import os
import pickle
import re
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from accelcal import InputError, InsufficientDataError, Notice, simulate
from accelcal._hints import Hint, Hinted, hinted, joined, message_of, renamed, squeezed
from accelcal.cli._flags import FLAGS, flag, flagged, worded
from accelcal.io import write_table
from helpers import cli_call

SRC = Path(__file__).resolve().parents[1] / "src" / "accelcal"

_names = st.sampled_from([*sorted(FLAGS), "accel", "gyro_raw_units"])
_values = st.one_of(st.just(...), st.just(True), st.text("abc/_-", min_size=1, max_size=6),
                    st.floats(0.01, 1e4, allow_nan=False), st.integers(0, 9))
_hint = st.builds(Hint, _names, _values)
_parts = st.lists(st.one_of(st.text(max_size=8), _hint), max_size=6)


def _keyword_text(parts: list) -> str:
    return "".join(p if isinstance(p, str) else p.keyword() for p in parts)


@given(_parts, _parts)
def test_a_hinted_text_reads_as_keywords_and_keeps_its_hints_through_plus(a, b) -> None:
    x, y = Hinted(a), Hinted(b)
    assert x == _keyword_text(a)
    assert x.hints == tuple(p for p in a if isinstance(p, Hint))
    both = x + y
    assert both == _keyword_text(a) + _keyword_text(b)
    assert both.hints == x.hints + y.hints
    assert ("w: " + x).hints == x.hints and (x + " w").hints == x.hints
    back = pickle.loads(pickle.dumps(both))
    assert back == both and back.parts == both.parts
    # the command line's words: each hint as its flag, the words between as they are
    words = [p for p in both.parts if isinstance(p, str)]
    shown = flagged(both)
    assert all(w in shown for w in words)
    assert shown == "".join(p if isinstance(p, str) else flag(p) for p in both.parts)


def test_flags_of_hints() -> None:
    text = hinted("or use ", Hint("model", "sphere"), "; give ", Hint("fs"), " or drop ",
                  Hint("temperature", True), ", ", Hint("window", 0.25), " ",
                  Hint("start", 40.5, "40.50"), "; ", Hint("accel"))
    assert text == ("or use model='sphere'; give fs=... or drop temperature=True, "
                    "window=0.25 start=40.50; accel=...")
    assert flagged(text) == ("or use --model sphere; give --fs HZ or drop --temperature, "
                             "--window 0.25 --start 40.50; accel=...")
    # plain words are never rewritten, whatever they look like
    assert flagged("a file named model='sphere'.csv") == "a file named model='sphere'.csv"
    assert flagged(renamed(hinted("choose ", Hint("topic", "/m")), {"topic": "mag_topic"})) \
        == "choose --mag-topic /m"
    # a renamed hint keeps how its value is shown
    assert renamed(hinted(Hint("start", 40.5, "40.50")), {"start": "stop"}).hints == (
        Hint("stop", 40.5, "40.50"),)
    assert renamed(hinted(Hint("start", 40.5, "40.50")), {"start": "stop"}) == "stop=40.50"


def test_joined_and_squeezed_keep_hints() -> None:
    j = joined(" | ", ["a", hinted("b ", Hint("fs")), Hint("model", "gain")])
    assert j == "a | b fs=... | model='gain'" and len(j.hints) == 2
    s = squeezed(hinted("  give \n\t ", Hint("fs"), "   now  "))
    assert s == "give fs=... now" and s.hints == (Hint("fs"),)
    assert squeezed(" a \n b ") == "a b"


def test_notices_and_refusals_carry_hints_across_processes() -> None:
    n = Notice(hinted("give ", Hint("fs")), kind="k", fix=hinted("use ", Hint("model", "gain")))
    back = pickle.loads(pickle.dumps(n))
    assert (back, back.kind, back.hints, back.fix.hints) == (n, "k", n.hints, n.fix.hints)
    assert worded(back) == "give --fs HZ" and worded(back).fix == "use --model gain"
    assert worded(back).kind == "k"
    exc = InsufficientDataError(hinted("add poses, or ", Hint("model", "gain")),
                                reason="few", periods=3)
    again = pickle.loads(pickle.dumps(exc))
    assert message_of(again).hints == (Hint("model", "gain"),) and again.reason == "few"
    assert flagged(message_of(again)) == "add poses, or --model gain"


def test_strict_mode_refuses_a_hinted_text_in_an_f_string() -> None:
    assert os.environ.get("ACCELCAL_STRICT_HINTS") == "1"  # set by conftest for the suite
    text = hinted("give ", Hint("fs"))
    with pytest.raises(TypeError, match="put into an f-string"):
        f"{text}"
    with pytest.raises(TypeError, match="put into an f-string"):
        f"{InputError(text)}"
    assert f"{Hinted(['no hints'])}" == "no hints" and f"{InputError('plain')}" == "plain"


# ------------------------------------------------------------------ the library's source
def _library_files() -> list[Path]:
    return [p for p in sorted(SRC.rglob("*.py")) if "cli" not in p.relative_to(SRC).parts]


def _docstrings(tree: ast.AST) -> set[int]:
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            body = node.body
            if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
                out.add(id(body[0].value))
    return out


def test_no_library_message_writes_a_flagged_parameter_as_words() -> None:
    """Every ``name=value`` of a parameter the command line has a flag for is a `Hint` in
    the library's messages, never words (which the command line would show as they are)."""
    names = "|".join(FLAGS)
    literal = re.compile(rf"(?<![\w.-])({names})=('|[-+]?[0-9]|True\b|\.\.\.)")
    before_value = re.compile(rf"(?<![\w.-])({names})=$")
    found = []
    for p in _library_files():
        tree = ast.parse(p.read_text())
        docs = _docstrings(tree)
        for node in ast.walk(tree):
            if (isinstance(node, ast.Constant) and isinstance(node.value, str)
                    and id(node) not in docs and literal.search(node.value)):
                found.append(f"{p.name}:{node.lineno}: {node.value[:60]!r}")
            if isinstance(node, ast.JoinedStr):
                for a, b in zip(node.values, node.values[1:], strict=False):
                    if (isinstance(a, ast.Constant) and isinstance(b, ast.FormattedValue)
                            and before_value.search(a.value)):
                        found.append(f"{p.name}:{node.lineno}: {a.value[-40:]!r}{{...}}")
    assert found == []


def test_every_hint_the_library_gives_is_a_flag_or_a_keyword_of_the_library_only() -> None:
    library_only = {"accel"}  # mag fit's accelerometer calibration: no flag (it is fitted)
    named = set()
    for p in _library_files():
        for node in ast.walk(ast.parse(p.read_text())):
            if (isinstance(node, ast.Call) and getattr(node.func, "id", None) == "Hint"
                    and node.args and isinstance(node.args[0], ast.Constant)):
                named.add(node.args[0].value)
    assert len(named) > 20
    assert sorted(named - set(FLAGS) - library_only) == []
    assert "as_flags" not in (SRC / "cli" / "_flags.py").read_text()
    assert "import re" not in (SRC / "cli" / "_flags.py").read_text()  # no prose parsed


@pytest.mark.parametrize("command", ["calibrate", "report", "still"])
def test_a_readers_units_are_the_command_lines_raw_units(tmp_path, capsys, command) -> None:
    """The reader's `units` is `--raw-units` at the command line (its `--units` are the
    output's): a device file given raw units it cannot have says so in those words."""
    sim = simulate.free_living(simulate.random_sensor("g", rng=1), hours=0.1, fs=25.0, rng=1)
    path = simulate.write_cwa(tmp_path / "wrist.cwa", sim.recording)
    out = tmp_path / ("out.html" if command == "report" else "out.json")
    argv = [command, path, "--raw-units", "counts"] + ([] if command == "still" else ["-o", out])
    code, _out, err = cli_call(capsys, *argv)
    assert code == 2 and "--raw-units counts is not available for device files" in err
    assert "--units" not in err.replace("--raw-units", "") and not out.exists()


def test_the_outputs_units_keep_their_flag(tmp_path, capsys) -> None:
    lab = tmp_path / "lab.csv"
    write_table(lab, simulate.lab_session(n_poses=8, rng=2).recording)
    code, _out, err = cli_call(capsys, "calibrate", lab, "--units", "m/s^2", "--gravity",
                               "1.0", "-o", tmp_path / "c.json")
    assert code == 2 and "(--units UNITS)" in err and "--raw-units" not in err
