"""Shared fixtures."""

from __future__ import annotations

import os
from pathlib import Path

# A message that names a parameter keeps it as a hint (accelcal._hints): with this set, one
# put into an f-string (which would drop its hints) raises, in every test and subprocess.
os.environ.setdefault("ACCELCAL_STRICT_HINTS", "1")

import pytest
from hypothesis import settings

# In CI (CI=true) the property and fuzz tests draw the same examples on every run, so a
# submission's result does not depend on luck; on a developer's machine they explore anew.
settings.register_profile("ci", derandomize=True)
if os.environ.get("CI"):
    settings.load_profile("ci")


@pytest.fixture
def realdata() -> Path:
    """The folder of real recordings beside the repository; skip when it is absent."""
    path = Path(__file__).resolve().parents[1].parent / "shared" / "realdata"
    if not path.is_dir():
        pytest.skip("../shared/realdata is absent")
    return path

