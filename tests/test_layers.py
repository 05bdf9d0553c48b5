"""Imports run one way: the contracts of `.importlinter` hold (import-linter)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / ".importlinter"


def test_import_contracts_hold():
    pytest.importorskip("importlinter")
    if not CONFIG.exists():
        pytest.skip("no .importlinter beside the tests (an installed copy)")
    run = subprocess.run([sys.executable, "-c", "from importlinter.cli import lint_imports_command;"
                          " lint_imports_command()", str(CONFIG), "--no-cache"],
                         cwd=ROOT, capture_output=True, text=True)
    kept = [ln for ln in run.stdout.splitlines() if ln.rstrip().endswith(("KEPT", "BROKEN"))]
    assert run.returncode == 0 and len(kept) == 4, run.stdout[-3000:] + run.stderr[-2000:]
    assert not any(ln.rstrip().endswith("BROKEN") for ln in kept)
