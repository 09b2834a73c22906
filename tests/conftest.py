"""Shared test fixtures.

Real third-party datasets live in ``../shared/data`` next to the repository (not in it: their
licences differ). Tests that need them take the ``shared_data`` fixture and are skipped cleanly
when the folder is absent, as in a user's clone. ``BLOCKGRAPH_SHARED_DATA`` overrides the path.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]


def shared_data_path() -> Path:
    env = os.environ.get("BLOCKGRAPH_SHARED_DATA")
    return Path(env) if env else REPO_ROOT.parent / "shared" / "data"


@pytest.fixture(scope="session")
def shared_data() -> Path:
    path = shared_data_path()
    if not (path / "INDEX.md").is_file():
        pytest.skip(f"real datasets not available at {path}")
    return path


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    # Every test using the shared_data fixture is a real-data test.
    for item in items:
        if "shared_data" in getattr(item, "fixturenames", ()):
            item.add_marker(pytest.mark.realdata)
