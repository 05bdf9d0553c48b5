"""The documentation site's examples, and the README's, run as they are written.

Every ``console`` block of the README and of every page under docs/ runs line by line in
one folder per page (holding the example files `accelcal demo --files` writes): each
``$ accelcal ...`` command exits 0, or non-zero when the block shows it failing
(``accelcal: error: ...``), and every line the block shows under a command is a line that
command prints (``...`` stands for lines left out). Every ``python`` block runs after the
page's commands, in the same folder, and prints what its ``# comments`` say. The command
reference is the parsers' own.
"""

from __future__ import annotations

import contextlib
import importlib.util
import io
import re
import shlex
import shutil
import warnings
from pathlib import Path

import pytest

import accelcal
from accelcal.cli import run
from accelcal.datasets import write_examples

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
PAGES = [ROOT / "README.md", *sorted(DOCS.rglob("*.md"))] if DOCS.is_dir() else []
_BLOCK = re.compile(r"^```(\w*)\n(.*?)^```", re.S | re.M)


def _blocks(page: Path, lang: str) -> list[str]:
    return [m.group(2) for m in _BLOCK.finditer(page.read_text(encoding="utf-8"))
            if m.group(1) == lang]


def _commands(block: str) -> list[tuple[str, list[str]]]:
    """The block's commands, each with the lines shown under it."""
    out: list[tuple[str, list[str]]] = []
    for line in block.splitlines():
        if line.startswith("$ "):
            out.append((line[2:], []))
        elif out and line.strip():
            out[-1][1].append(line)
    return out


@pytest.fixture(scope="module")
def examples(tmp_path_factory):
    folder = tmp_path_factory.mktemp("examples")
    write_examples(folder)
    return folder


def _page_folder(examples: Path, tmp_path: Path) -> Path:
    for f in examples.iterdir():
        shutil.copy(f, tmp_path / f.name)
    return tmp_path


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_documented_command_runs_as_shown(page, examples, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(_page_folder(examples, tmp_path))
    for block in _blocks(page, "console"):
        for command, shown in _commands(block):
            words = shlex.split(command)
            assert words[0] == "accelcal", f"{page.name}: {command!r} is not an accelcal command"
            code = run(words[1:])
            got = capsys.readouterr()
            printed = {ln.rstrip() for ln in (got.out + got.err).splitlines()}
            fails = bool(shown) and shown[0].startswith("accelcal: error:")
            assert (code != 0) == fails, (page.name, command, code, got.err)
            assert "Traceback" not in got.err, (page.name, command, got.err)
            missing = [ln for ln in shown if ln.strip() != "..." and ln.rstrip() not in printed]
            assert not missing, (page.name, command, missing)
    for code in _blocks(page, "python"):
        expected = [m.group(1) for m in re.finditer(r"^print\(.*\)\s+#\s*(.+)$", code, re.M)]
        buf = io.StringIO()
        with warnings.catch_warnings(), contextlib.redirect_stdout(buf):
            warnings.simplefilter("ignore", accelcal.AccelcalWarning)
            exec(compile(code, str(page), "exec"), {})
        if expected:
            assert buf.getvalue().splitlines() == expected, page.name


def test_the_pages_have_runnable_examples():
    """The getting-started page shows commands (so the test above is not vacuous)."""
    if not PAGES:
        pytest.skip("docs/ is absent")
    assert _commands(_blocks(DOCS / "getting-started.md", "console")[0])


def _hook():
    spec = importlib.util.spec_from_file_location("cli_reference",
                                                  DOCS / "hooks" / "cli_reference.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_the_command_reference_is_every_commands_help(capsys, monkeypatch):
    """The generated reference holds, for every command, exactly what `--help` prints."""
    if not (DOCS / "hooks" / "cli_reference.py").exists():
        pytest.skip("docs/ is absent")
    hook = _hook()
    text = hook.reference_markdown()
    monkeypatch.setenv("COLUMNS", "80")
    for command in ("demo", "calibrate", "apply", "still", "info", "plan", "live",
                    "simulate", "noise", "export", "report", "batch"):
        assert f"## `accelcal {command}`" in text, command
        assert run([command, "--help"]) == 0
        help_text = capsys.readouterr().out.rstrip()
        assert help_text.startswith(f"usage: accelcal {command}")
        assert "```text\n" + help_text + "\n```" in text, command
    page = "# x\n\n" + hook.MARKER + "\n"
    assert hook.on_page_markdown(page) == "# x\n\n" + text + "\n"
    assert hook.on_page_markdown("no marker") == "no marker"
