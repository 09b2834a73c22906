"""Dask sweep == serial sweep (GCP subsets of one block on a 2-worker LocalCluster)."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from blockgraph.analysis.sweeps import run_sweep, same_results
from blockgraph.graphs.observations import PointRole
from blockgraph.solvers.adjust import SolverOptions, adjust

pytest.importorskip("distributed")


def subset_run(block: Any, n_gcps: int) -> dict[str, Any]:
    """Pure: adjust ``block`` with its first ``n_gcps`` GCPs; bias parameters and RMS."""
    gcps = [
        p for p, r in zip(block.points.ids, block.points.roles, strict=True) if r is PointRole.GCP
    ]
    prob, _ = block.problem(gcp_ids=gcps[:n_gcps])
    res = adjust(prob, SolverOptions(compute_covariance=False))
    return {"n_gcps": n_gcps, "theta": np.concatenate(res.thetas).tolist(), "rms_px": res.rms_px,
            "iterations": res.iterations}  # fmt: skip


def test_dask_sweep_is_identical_to_serial(small_block) -> None:
    items = [6, 9, 12, 18]
    lines_serial: list[str] = []
    lines_par: list[str] = []
    serial = run_sweep(subset_run, small_block, items, workers=0, progress=lines_serial.append)
    par = run_sweep(subset_run, small_block, items, workers=2, progress=lines_par.append)
    assert par.workers == 2
    # progress: a line at least when done, counting the items
    for lines in (lines_serial, lines_par):
        assert lines and lines[-1].startswith("sweep subset_run: 4/4 items"), lines
    assert [r["n_gcps"] for r in par.results] == items
    assert same_results(serial.results, par.results)


def test_same_results_ignores_only_the_named_keys() -> None:
    a = [{"x": 1.0, "time_s": 1.0, "y": [float("nan")]}]
    b = [{"x": 1.0, "time_s": 2.0, "y": [float("nan")]}]
    assert same_results(a, b, ignore=("time_s",))
    assert not same_results(a, b)
    assert not same_results(a, [{"x": 1.0 + 1e-15, "time_s": 1.0, "y": [float("nan")]}])


def test_same_results_compares_arrays_and_floats_bit_for_bit() -> None:
    from dataclasses import dataclass

    def same(x: Any, y: Any) -> bool:
        return same_results([{"v": x}], [{"v": y}])

    nan32 = np.float32("nan")
    assert same(np.arange(3.0), np.arange(3.0))
    assert same(np.array([1.0, np.nan, -np.nan]), np.array([1.0, -np.nan, np.nan]))  # any NaN
    assert same(nan32, np.float32("nan")) and same(float("nan"), -float("nan"))
    assert same(np.array([1 + 1j, complex(np.nan, 2)]), np.array([1 + 1j, complex(np.nan, 2)]))
    assert same(np.array(["2020-01-01", "NaT"], dtype="M8[s]"), np.array(["2020-01-01", "NaT"], dtype="M8[s]"))  # fmt: skip
    assert same(np.array([{"a": np.zeros(2)}], dtype=object), np.array([{"a": np.zeros(2)}], dtype=object))  # fmt: skip
    assert not same(-0.0, 0.0) and not same(np.array([0.0]), np.array([-0.0]))
    assert not same(np.arange(3.0), np.array([0.0, 1.0, np.nextafter(2.0, 3.0)]))
    assert not same(np.arange(3.0), np.arange(3.0, dtype=np.float32))  # dtype
    assert not same(np.zeros((2, 3)), np.zeros((3, 2))) and not same(np.zeros(3), [0.0, 0.0, 0.0])
    assert not same(1, 1.0) and not same(True, 1) and not same(np.float64(1.0), 1.0)
    assert not same(nan32, 1.0) and not same(np.array([np.nan]), np.array([1.0]))

    @dataclass
    class R:
        x: np.ndarray
        y: float

    assert same(R(np.ones(2), float("nan")), R(np.ones(2), float("nan")))
    assert not same(R(np.ones(2), 0.0), R(np.ones(2), -0.0))
    assert same_results([{"t": 1.0, "r": {"t": 5, "a": np.ones(1)}}], [{"t": 2.0, "r": {"t": 6, "a": np.ones(1)}}], ignore=("t",))  # fmt: skip


def test_sweep_progress_lines_count_the_items_and_a_bad_callback_is_named(monkeypatch) -> None:
    from blockgraph.errors import InvalidInputError

    lines: list[str] = []
    clock = iter(range(0, 1000, 20))  # 20 s between calls: every item gets its line

    import blockgraph.analysis.sweeps as sw

    real = sw.Progress

    def fake(*a: Any, **k: Any) -> Any:
        return real(*a, clock=lambda: float(next(clock)), **k)

    monkeypatch.setattr(sw, "Progress", fake)
    res = run_sweep(lambda shared, x: shared + x, 10, [1, 2, 3], workers=0, progress=lines.append)
    assert res.results == [11, 12, 13]
    assert [ln.split(" (")[0] for ln in lines] == [
        "sweep lambda: 1/3 items",
        "sweep lambda: 2/3 items",
        "sweep lambda: 3/3 items",
    ]
    with pytest.raises(InvalidInputError, match="progress must be callable"):
        run_sweep(lambda shared, x: x, None, [1], workers=0, progress="stderr")  # type: ignore[arg-type]
