"""The curated public API: every name resolves, and importing blockgraph is side-effect free."""

from __future__ import annotations

import subprocess
import sys

import blockgraph


def test_every_public_name_resolves() -> None:
    for name in blockgraph.__all__:
        assert getattr(blockgraph, name) is not None, name


def test_import_is_cheap_and_loads_no_heavy_modules() -> None:
    code = "import sys, blockgraph; print(sorted(m for m in ('gtsam', 'scipy', 'matplotlib', 'cv2', 'rasterio') if m in sys.modules))"
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    ).stdout.strip()
    assert out == "[]"
