"""Embarrassingly parallel experiment sweeps on ``dask.distributed`` (issue 6).

The GCP-distribution experiment (511 zone subsets × draws) and Monte-Carlo runs are many
independent calls of one *pure* function ``fn(shared, item) -> dict`` on one shared, immutable
input (a block). :func:`run_sweep` runs them

* serially (``workers=0``: a plain loop, the reference), or
* on a ``dask.distributed`` cluster: an in-process :class:`~distributed.LocalCluster` with
  ``workers`` single-threaded worker processes by default, or the scheduler at ``address`` when a
  sweep outgrows one machine (``dask scheduler`` / ``dask worker ADDRESS`` on other hosts).

The shared input is scattered to every worker once (``broadcast=True``), not pickled per task;
results come back in the order of ``items``. Functions defined in a script (not an installed
module) are shipped by value (``cloudpickle.register_pickle_by_value``) so workers need not import
the script. Each worker pins BLAS to one thread (two processes on two cores must not each start
a BLAS pool).

Dask is optional (``pip install blockgraph[distributed]``); the serial path never imports it.
"""

from __future__ import annotations

import logging
import os
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, TypeVar

from blockgraph.errors import InvalidInputError

logger = logging.getLogger(__name__)

S = TypeVar("S")
T = TypeVar("T")

__all__ = ["SweepResult", "run_sweep", "same_results"]


@dataclass(frozen=True)
class SweepResult:
    """Results in item order, wall time (s) of the sweep itself, and where it ran."""

    results: list[Any]
    wall_s: float
    workers: int
    address: str | None
    scatter_s: float = 0.0
    info: dict[str, Any] = field(default_factory=dict)


def _pin_blas() -> None:  # runs on each worker
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[var] = "1"
    try:  # threadpoolctl ships with scipy's wheels' dependencies in most installs
        from threadpoolctl import threadpool_limits

        threadpool_limits(1)
    except ImportError:  # pragma: no cover - optional
        pass


def _ship_by_value(fn: Callable[..., Any]) -> None:
    mod = sys.modules.get(getattr(fn, "__module__", "") or "")
    if mod is None or getattr(fn, "__module__", "") == "__main__":
        return  # cloudpickle already pickles __main__ functions by value
    path = getattr(mod, "__file__", "") or ""
    if "site-packages" in path or mod.__name__.startswith("blockgraph."):
        return  # importable on every worker
    import cloudpickle

    cloudpickle.register_pickle_by_value(mod)


def run_sweep(
    fn: Callable[[S, T], Any],
    shared: S,
    items: Sequence[T],
    *,
    workers: int = 2,
    address: str | None = None,
    threads_per_worker: int = 1,
) -> SweepResult:
    """``[fn(shared, item) for item in items]``, serially (``workers=0``) or on Dask.

    With ``address`` the tasks go to that scheduler (``workers`` is then only reported);
    otherwise a ``LocalCluster`` of ``workers`` processes is started for the sweep and closed
    after it.
    """
    if workers < 0:
        raise InvalidInputError(f"workers must be >= 0, got {workers}")
    items = list(items)
    if workers == 0 and address is None:
        t0 = time.perf_counter()
        out = [fn(shared, it) for it in items]
        return SweepResult(out, time.perf_counter() - t0, 0, None)
    try:
        from distributed import Client, LocalCluster
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise InvalidInputError(
            "Dask sweeps need the distributed extra: pip install 'blockgraph[distributed]'"
        ) from exc
    _ship_by_value(fn)
    cluster = None
    if address is None:
        cluster = LocalCluster(
            n_workers=workers,
            threads_per_worker=threads_per_worker,
            processes=True,
            dashboard_address=None,
            env={"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"},
        )
    try:
        with Client(cluster if cluster is not None else address) as client:
            client.run(_pin_blas)
            n_workers = len(client.scheduler_info()["workers"])
            t0 = time.perf_counter()
            shared_f = client.scatter(shared, broadcast=True)
            t_scatter = time.perf_counter() - t0
            futures = client.map(fn, [shared_f] * len(items), items, pure=False)
            out = client.gather(futures)
            wall = time.perf_counter() - t0
    finally:
        if cluster is not None:
            cluster.close()
    return SweepResult(list(out), wall, n_workers, address, t_scatter)


def same_results(a: Sequence[Any], b: Sequence[Any], ignore: Sequence[str] = ()) -> bool:
    """Whether two result lists are identical (dicts compared key by key, ``ignore`` keys skipped;
    floats compared exactly, NaN equal to NaN)."""

    def eq(x: Any, y: Any) -> bool:
        if isinstance(x, dict) and isinstance(y, dict):
            kx = set(x) - set(ignore)
            return kx == set(y) - set(ignore) and all(eq(x[k], y[k]) for k in kx)
        if isinstance(x, (list, tuple)) and isinstance(y, (list, tuple)):
            return len(x) == len(y) and all(eq(u, v) for u, v in zip(x, y, strict=True))
        if isinstance(x, float) and isinstance(y, float):
            return x == y or (x != x and y != y)
        return bool(x == y)

    return len(a) == len(b) and all(eq(x, y) for x, y in zip(a, b, strict=True))
