"""run_sweep's failures name the item; a worker dying mid-sweep is recovered or named (~5 s).

One single-worker ``LocalCluster`` (a nanny process that restarts its worker) for the Dask cases,
with ``allowed-failures`` 1: an item may kill its worker once and be re-run; twice fails it.
"""

from __future__ import annotations

import os
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from blockgraph.analysis.sweeps import SweepError, run_sweep

distributed = pytest.importorskip("distributed")
dask = pytest.importorskip("dask")


def inverse(shared: float, x: int) -> float:
    return shared / (x - 3)


class NeedsKeyword(Exception):
    def __init__(self, *, code: int) -> None:  # pickle cannot rebuild it from its args
        super().__init__(f"code {code}")


def raise_needs_keyword(shared: Any, x: int) -> int:
    if x == 2:
        raise NeedsKeyword(code=7)
    return x


def crash_then_run(marker_dir: str, x: int) -> int:
    """Kills its worker process the first time it sees item 3, then runs normally."""
    marker = Path(marker_dir) / f"crashed-{x}"
    if x == 3 and not marker.exists():
        marker.touch()
        os._exit(1)
    return 10 * x


def always_crash_on_3(shared: Any, x: int) -> int:
    if x == 3:
        # Not at once: item 10 must be reported finished before the worker dies, or Dask (which
        # fails every item still on a dying worker) blames it too and the message lists both.
        time.sleep(0.2)
        os._exit(1)
    return x


@pytest.fixture(scope="module")
def address() -> Iterator[str]:
    with dask.config.set({"distributed.scheduler.allowed-failures": 1}):
        cluster = distributed.LocalCluster(
            n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None,
            scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
        )  # fmt: skip
    try:
        yield cluster.scheduler_address
    finally:
        cluster.close()


def test_serial_failure_names_the_item() -> None:
    with pytest.raises(SweepError, match=r"item 2 \(3\) failed: ZeroDivisionError") as ei:
        run_sweep(inverse, 1.0, [1, 2, 3, 4], workers=0)
    e = ei.value
    assert (e.index, e.item, e.worker_died) == (2, 3, False)
    assert isinstance(e.__cause__, ZeroDivisionError)


def test_dask_failure_names_the_item_and_keeps_the_cause(address: str) -> None:
    with pytest.raises(SweepError, match=r"item 2 \(3\) failed: ZeroDivisionError") as ei:
        run_sweep(inverse, 1.0, [1, 2, 3, 4], address=address)
    e = ei.value
    assert (e.index, e.item, e.worker_died) == (2, 3, False)
    assert isinstance(e.__cause__, ZeroDivisionError)
    assert "in inverse" in e.remote_traceback and "ZeroDivisionError" in e.remote_traceback
    # An exception the client cannot rebuild still says what it was.
    with pytest.raises(SweepError, match=r"item 1 \(2\) failed: NeedsKeyword: code 7"):
        run_sweep(raise_needs_keyword, None, [1, 2, 3], address=address)


def test_a_worker_dying_mid_sweep_is_recovered(address: str, tmp_path: Path) -> None:
    # The only worker dies with the shared input (and the finished results) on it: the scheduler
    # re-runs the shared-input task on the restarted worker (before: scattered data lost, every
    # task "cancelled ... already forgotten").
    res = run_sweep(crash_then_run, str(tmp_path), [1, 2, 3, 4, 5], address=address)
    assert (tmp_path / "crashed-3").exists()
    assert res.results == [10, 20, 30, 40, 50]


def test_an_item_that_keeps_killing_its_worker_is_named(address: str) -> None:
    with pytest.raises(SweepError, match=r"a worker died while running item 1 \(3\)") as ei:
        run_sweep(always_crash_on_3, None, [10, 3], address=address)
    assert ei.value.index == 1 and ei.value.worker_died


def test_chunked_failures_name_the_item_and_not_its_chunk(address: str, tmp_path: Path) -> None:
    """Items run in chunks (several per task): an exception names its own item, an item that
    keeps killing its worker is found by re-running its chunk one item per task (not its
    innocent chunk neighbours), and a chance death is recovered with every result in place."""
    with pytest.raises(SweepError, match=r"item 2 \(3\) failed: ZeroDivisionError") as ei:
        run_sweep(inverse, 1.0, [1, 2, 3, 4, 5], address=address, chunk_size=2)
    assert (ei.value.index, ei.value.item) == (2, 3)
    with pytest.raises(SweepError, match=r"a worker died while running item 2 \(3\) \(") as ej:
        run_sweep(always_crash_on_3, None, [10, 11, 3, 12], address=address, chunk_size=4)
    assert ej.value.candidates == (2,) and ej.value.worker_died
    res = run_sweep(crash_then_run, str(tmp_path), [1, 2, 3, 4, 5, 6, 7], address=address, chunk_size=3)  # fmt: skip
    assert res.results == [10, 20, 30, 40, 50, 60, 70]
    assert res.info["chunk_size"] == 3 and res.info["tasks"] == 3
