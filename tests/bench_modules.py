"""A benchmarks/ script loaded as a module, for the tests that run or reuse benchmark code (the
scripts are not a package: they are loaded from their files)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

#: the project's benchmarks/ folder
BENCH = Path(__file__).resolve().parents[1] / "benchmarks"


def module_name(name: str) -> str:
    """The ``sys.modules`` name :func:`load_benchmark` registers ``benchmarks/<name>.py`` under."""
    return f"_bench_{name}"


def load_benchmark(name: str) -> ModuleType:
    """``benchmarks/<name>.py`` executed as the module :func:`module_name` (registered in
    ``sys.modules``: dataclasses resolve their module by name)."""
    spec = importlib.util.spec_from_file_location(module_name(name), BENCH / f"{name}.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod
