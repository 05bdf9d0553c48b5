"""Shared fixtures."""

from __future__ import annotations

import os
from pathlib import Path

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


@pytest.fixture(scope="session")
def client():
    """A Dask client of an in-process cluster (two one-thread workers) for batch tests."""
    distributed = pytest.importorskip("distributed")
    cluster = distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None,
        scheduler_kwargs={"dashboard": False, "dashboard_address": "127.0.0.1:0"})
    c = distributed.Client(cluster)
    yield c
    c.close()
    cluster.close()
