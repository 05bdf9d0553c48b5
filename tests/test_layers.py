"""Imports run one way: the contracts of `.importlinter` hold (import-linter)."""

from __future__ import annotations

import ast
import configparser
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / ".importlinter"


CONTRACTS = ("No import cycles among the modules of the package and of its subpackages",
             "Layers (DESIGN.md section 12): each imports only those below it",
             "Sensors and the still detector do no file I/O, reports or plots")


def test_import_contracts_hold():
    pytest.importorskip("importlinter")
    if not CONFIG.exists():
        pytest.skip("no .importlinter beside the tests (an installed copy)")
    run = subprocess.run([sys.executable, "-c", "from importlinter.cli import lint_imports_command;"
                          " lint_imports_command()", str(CONFIG), "--no-cache"],
                         cwd=ROOT, capture_output=True, text=True)
    kept = [ln for ln in run.stdout.splitlines() if ln.rstrip().endswith(("KEPT", "BROKEN"))
            or " KEPT (" in ln]
    assert run.returncode == 0 and len(kept) == len(CONTRACTS), (run.stdout[-3000:]
                                                                 + run.stderr[-2000:])
    assert not any(" BROKEN" in ln for ln in kept)
    assert [next(c for c in CONTRACTS if ln.startswith(c)) for ln in kept] == list(CONTRACTS)


def _layers() -> list[list[str]]:
    """The layers of the `.importlinter` layers contract, top first, each its modules."""
    parser = configparser.ConfigParser(inline_comment_prefixes=(";",))
    parser.read(CONFIG)
    section = parser["importlinter:contract:layers"]
    assert section["type"] == "layers" and section["containers"].strip() == "accelcal"
    return [[m.strip() for m in re.split(r"[:|]", line)]
            for line in section["layers"].strip().splitlines() if line.strip()]


def test_every_module_has_one_layer_of_at_least_five():
    """The layers contract has the stack of DESIGN.md section 12 (at least 5 layers, cli on
    top, the core at the bottom), and every module and subpackage of `accelcal` is in
    exactly one layer: a new module has to be given its place."""
    if not CONFIG.exists() or not SRC.is_dir():
        pytest.skip("no .importlinter and source beside the tests (an installed copy)")
    layers = _layers()
    assert len(layers) >= 5 and layers[0] == ["cli"] and "_errors" in layers[-1]
    assert "estimate" in layers[-2] and "fit" in layers[3] and "gyro" in layers[3]
    named = [m for layer in layers for m in layer]
    assert len(named) == len(set(named))
    present = {p.stem for p in SRC.glob("*.py") if p.stem != "__init__"}
    present |= {p.parent.name for p in SRC.glob("*/__init__.py")}
    assert sorted(present - set(named)) == [] and sorted(set(named) - present) == []


SRC = ROOT / "src" / "accelcal"


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(SRC.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _private_crossings(text: str, me: str, is_package: bool) -> list[str]:
    """The imports in the source `text` of module `me` of a private name (``_x``) from
    another package's module, and of a private module (``pkg._mod``) from outside the
    package ``pkg`` it belongs to."""
    here = me if is_package else me.rpartition(".")[0]
    out = []
    for node in ast.walk(ast.parse(text)):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                up = here.split(".")[: len(here.split(".")) - node.level + 1]
                stem = ".".join(up + ([node.module] if node.module else []))
            else:
                stem = node.module or ""
            targets = [(stem, a.name) for a in node.names]
        elif isinstance(node, ast.Import):
            targets = [(a.name, "") for a in node.names]
        else:
            continue
        for stem, name in targets:
            if not stem.startswith("accelcal"):
                continue
            parts = stem.split(".")
            for i, part in enumerate(parts):  # a private module is its package's own
                owner = ".".join(parts[:i])
                if _private(part) and here != owner and not here.startswith(owner + "."):
                    out.append(f"{me}: {stem} is private to {owner}")
            target = SRC.parent.joinpath(*parts)
            home = stem if (target / "__init__.py").exists() else stem.rpartition(".")[0]
            is_module = (target / f"{name}.py").exists() or (target / name).is_dir()
            if _private(name) and not is_module and home != here:
                out.append(f"{me}: {name} from {stem} (private to {home})")
    return out


def _private(name: str) -> bool:
    return name.startswith("_") and not name.startswith("__")


def test_no_private_name_is_imported_across_packages():
    """A name ``_x`` is its own package's (the folder it is in); a private module
    ``pkg._mod`` is the package ``pkg``'s and its subpackages'. Others import what the
    package makes public."""
    if not SRC.is_dir():
        pytest.skip("no source tree beside the tests (an installed copy)")
    found = [c for p in sorted(SRC.rglob("*.py"))
             for c in _private_crossings(p.read_text(encoding="utf-8"), _module_name(p),
                                         p.name == "__init__.py")]
    assert not found, "\n".join(found)


def test_the_scan_sees_a_private_name_cross():
    """The scan itself: a module of `accelcal.cli` importing `_x` of `accelcal.io.tables`
    and the private module `accelcal.fit._kernel` is caught, its own package's are not."""
    if not SRC.is_dir():
        pytest.skip("no source tree beside the tests (an installed copy)")
    text = ("from ..io.tables import _HEAD_ROWS\nfrom ..fit._kernel import fit_checked\n"
            "from ._options import output_flag\nfrom .._units import to_mg\n"
            "import accelcal.io._sniff\n")
    assert _private_crossings(text, "accelcal.cli.probe", False) == [
        "accelcal.cli.probe: _HEAD_ROWS from accelcal.io.tables (private to accelcal.io)",
        "accelcal.cli.probe: accelcal.fit._kernel is private to accelcal.fit",
        "accelcal.cli.probe: accelcal.io._sniff is private to accelcal.io"]
