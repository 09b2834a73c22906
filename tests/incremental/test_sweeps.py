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
    serial = run_sweep(subset_run, small_block, items, workers=0)
    par = run_sweep(subset_run, small_block, items, workers=2)
    assert par.workers == 2
    assert [r["n_gcps"] for r in par.results] == items
    assert same_results(serial.results, par.results)


def test_same_results_ignores_only_the_named_keys() -> None:
    a = [{"x": 1.0, "time_s": 1.0, "y": [float("nan")]}]
    b = [{"x": 1.0, "time_s": 2.0, "y": [float("nan")]}]
    assert same_results(a, b, ignore=("time_s",))
    assert not same_results(a, b)
    assert not same_results(a, [{"x": 1.0 + 1e-15, "time_s": 1.0, "y": [float("nan")]}])
