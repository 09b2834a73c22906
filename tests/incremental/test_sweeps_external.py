"""run_sweep on an external scheduler whose processes cannot import the caller's script.

A real ``dask scheduler`` and ``dask worker`` (separate processes, started here with
``python -m distributed.cli.dask_*`` in an empty directory) and a sweep function, shared input,
items and results whose classes live in a module that only this (client) process can import: a
temporary file on the client's ``sys.path``, as a benchmark script's sibling module is. Before
the fix the scheduler failed to deserialise the task graph (``ModuleNotFoundError``). ~4 s.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from blockgraph.analysis.sweeps import SweepError, run_sweep

distributed = pytest.importorskip("distributed")

SCRIPT_MODULE = """
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Shared:
    scale: float
    table: np.ndarray


@dataclass(frozen=True)
class Item:
    k: int


@dataclass(frozen=True)
class Out:
    k: int
    value: float


def helper(shared, k):
    return shared.scale * float(shared.table[k])


class ScriptError(Exception):
    pass


def f(shared, item):
    if item.k < 0:
        raise ScriptError(f"negative k {item.k}")
    return Out(item.k, helper(shared, item.k))
"""


def _start(args: list[str], cwd: Path, log: Path) -> subprocess.Popen[bytes]:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    with open(log, "wb") as fh:
        return subprocess.Popen([sys.executable, "-m", *args], cwd=cwd, env=env, stdout=fh, stderr=subprocess.STDOUT)  # fmt: skip


def _stop(proc: subprocess.Popen[bytes]) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=5)


@pytest.fixture(scope="module")
def external_scheduler(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    """Address of a scheduler with 2 single-threaded workers (nanny processes), none of which
    has the client's script module on its path."""
    root = tmp_path_factory.mktemp("dask_external")
    empty = root / "cwd"
    empty.mkdir()
    sched_file = root / "scheduler.json"
    scheduler = "distributed.cli.dask_scheduler --host 127.0.0.1 --port 0 --no-dashboard"
    scheduler += " --dashboard-address 127.0.0.1:0"  # its HTTP server: not on 8787, maybe taken
    procs = [_start([*scheduler.split(), "--scheduler-file", str(sched_file)], empty, root / "scheduler.log")]  # fmt: skip
    try:
        t0 = time.monotonic()
        while not sched_file.is_file() or not sched_file.read_text().strip():
            if procs[0].poll() is not None or time.monotonic() - t0 > 30:
                pytest.fail("dask scheduler did not start: " + (root / "scheduler.log").read_text()[-2000:])  # fmt: skip
            time.sleep(0.05)
        time.sleep(0.1)  # the file is written in one go, but be safe
        address = json.loads(sched_file.read_text())["address"]
        worker = "distributed.cli.dask_worker --nworkers 2 --nthreads 1 --no-dashboard"
        procs.append(_start([*worker.split(), "--scheduler-file", str(sched_file)], empty, root / "worker.log"))  # fmt: skip
        with distributed.Client(address) as client:
            client.wait_for_workers(2, timeout=60)
        yield address
    finally:
        for p in reversed(procs):
            _stop(p)


@pytest.fixture()
def script_module(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Any:
    """A module importable by this process only (its directory is on the client's sys.path)."""
    name = f"bg_sweep_script_{uuid.uuid4().hex[:10]}"
    (tmp_path / f"{name}.py").write_text(SCRIPT_MODULE)
    monkeypatch.syspath_prepend(str(tmp_path))
    mod = __import__(name)
    yield mod
    sys.modules.pop(name, None)


def test_script_functions_run_on_an_external_scheduler(external_scheduler: str, script_module: Any) -> None:  # fmt: skip
    import numpy as np

    mod = script_module
    # The failure this guards against is real here: shipping the script's function as Dask does
    # by default (plain pickle, by reference) fails on the scheduler, which cannot import it.
    with distributed.Client(external_scheduler) as client:
        with pytest.raises(Exception, match="deserializ|No module named"):
            client.submit(mod.f, mod.Shared(1.0, np.ones(3)), mod.Item(0), pure=False).result(timeout=30)  # fmt: skip

    shared = mod.Shared(2.0, np.arange(10.0))
    items = [mod.Item(k) for k in (3, 1, 4, 1, 5, 9, 2, 6)]
    res = run_sweep(mod.f, shared, items, address=external_scheduler)
    assert res.workers == 2 and res.address == external_scheduler
    assert res.results == [mod.Out(it.k, 2.0 * it.k) for it in items]
    assert all(type(r) is mod.Out for r in res.results)  # the client's own class, not a copy


def test_external_scheduler_failure_names_the_item(external_scheduler: str, script_module: Any) -> None:  # fmt: skip
    import numpy as np

    mod = script_module
    items = [mod.Item(k) for k in (0, 1, -7, 2)]
    with pytest.raises(SweepError, match=r"item 2 \(Item\(k=-7\)\) failed: ScriptError: negative k -7") as ei:  # fmt: skip
        run_sweep(mod.f, mod.Shared(1.0, np.arange(3.0)), items, address=external_scheduler)
    assert ei.value.index == 2 and ei.value.item == mod.Item(-7) and not ei.value.worker_died
    assert type(ei.value.__cause__) is mod.ScriptError  # the script's exception class, rebuilt
    assert "in f" in ei.value.remote_traceback


def test_only_modules_that_are_not_installed_go_by_value(script_module: Any) -> None:
    import json as stdlib_module

    import numpy

    from blockgraph.analysis import sweeps

    by_value = {m.__name__ for m in sweeps._script_modules()}
    assert script_module.__name__ in by_value
    assert __name__ in by_value  # this test module: the workers need not have the tests
    assert not by_value & {numpy.__name__, stdlib_module.__name__, "blockgraph", sweeps.__name__}
