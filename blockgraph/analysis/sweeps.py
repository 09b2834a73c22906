"""Embarrassingly parallel experiment sweeps on ``dask.distributed`` (issue 6).

The GCP-distribution experiment (511 zone subsets × draws) and Monte-Carlo runs are many
independent calls of one *pure* function ``fn(shared, item) -> dict`` on one shared, immutable
input (a block). :func:`run_sweep` runs them

* serially (``workers=0``: a plain loop, the reference), or
* on a ``dask.distributed`` cluster: an in-process :class:`~distributed.LocalCluster` with
  ``workers`` single-threaded worker processes by default, or the scheduler at ``address`` when a
  sweep outgrows one machine (``dask scheduler`` / ``dask worker ADDRESS`` on other hosts).

Results come back in the order of ``items``. Neither the scheduler nor the workers import the
caller's script: ``fn`` and ``shared`` are pickled together on the client with cloudpickle, *by
value* for every module that is not installed (anything outside the standard library,
site-packages and ``blockgraph``: the script, its sibling modules, test modules), into one bytes
payload, and each item likewise. The task graph then holds only bytes and blockgraph's own
:func:`_run_item`, which the scheduler and the workers import from their blockgraph install (they
need blockgraph and what ``fn`` imports from installed packages, not the script); results come
back as cloudpickle bytes. (Dask pickles a graph with plain pickle first, which pickles a script
module's function *by reference*, so ``cloudpickle.register_pickle_by_value`` alone does not reach
it: the scheduler then fails with ``ModuleNotFoundError`` while deserialising the graph.)

The payload is scattered to every worker once (``broadcast=True``), not pickled per task; each
worker unpickles it once per sweep. Each worker pins BLAS to one thread (two processes on two cores
must not each start a BLAS pool).

Dask is optional (``pip install blockgraph[distributed]``); the serial path never imports it.
"""

from __future__ import annotations

import logging
import os
import pickle
import site
import sys
import sysconfig
import threading
import time
import uuid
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


def _pin_blas() -> None:  # runs on each worker, before its first task
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[var] = "1"
    try:  # threadpoolctl ships with scipy's wheels' dependencies in most installs
        from threadpoolctl import threadpool_limits

        threadpool_limits(1)
    except ImportError:  # pragma: no cover - optional
        pass


# ------------------------------------------------------------------ worker side (importable)
_LOCK = threading.Lock()
_PINNED = False
# token -> (fn, shared) of the latest sweeps (two, for two clients sharing a cluster), oldest first
_LOADED: dict[str, tuple[Callable[..., Any], Any]] = {}


def _load_payload(token: str, payload: bytes) -> tuple[Callable[..., Any], Any]:
    """``(fn, shared)`` of sweep ``token``, unpickled once per worker process."""
    global _PINNED
    with _LOCK:
        if not _PINNED:
            _pin_blas()
            _PINNED = True
        got = _LOADED.get(token)
        if got is None:
            while len(_LOADED) >= 2:  # release older sweeps' inputs
                del _LOADED[next(iter(_LOADED))]
            got = pickle.loads(payload)
            _LOADED[token] = got
    return got


def _run_item(payload: bytes, token: str, item: bytes) -> bytes:
    """The task every worker runs: ``fn(shared, item)``, its result pickled with cloudpickle."""
    import cloudpickle

    fn, shared = _load_payload(token, payload)
    return cloudpickle.dumps(fn(shared, pickle.loads(item)), protocol=pickle.HIGHEST_PROTOCOL)


# ------------------------------------------------------------------ client side
def _installed_prefixes() -> tuple[str, ...]:
    """Directories whose modules every worker of this environment imports by itself."""
    dirs: set[str] = set()
    for vars_ in (None, {"base": sys.base_prefix, "platbase": sys.base_exec_prefix}):
        paths = sysconfig.get_paths(vars=vars_) if vars_ else sysconfig.get_paths()
        dirs.update(paths[k] for k in ("stdlib", "platstdlib", "purelib", "platlib") if k in paths)
    try:
        dirs.update(site.getsitepackages())
        dirs.add(site.getusersitepackages())
    except AttributeError:  # pragma: no cover - old virtualenv's site module
        pass
    out = {os.path.join(os.path.abspath(d), "") for d in dirs if d}
    out |= {os.path.join(os.path.realpath(d), "") for d in dirs if d}
    return tuple(sorted(out))


def _script_modules() -> list[Any]:
    """Loaded pure-Python modules that are not installed: cloudpickle ships them by value.

    ``__main__`` is always pickled by value by cloudpickle; blockgraph is imported on the workers.
    """
    prefixes = _installed_prefixes()
    out = []
    for name, mod in list(sys.modules.items()):
        if mod is None or name in ("__main__", "__mp_main__") or name.split(".")[0] == "blockgraph":
            continue
        path = getattr(mod, "__file__", None)
        if not isinstance(path, str) or not path.endswith(".py") or getattr(mod, "__name__", None) != name:  # fmt: skip
            continue
        path = os.path.abspath(path)
        parts = path.split(os.sep)
        if "site-packages" in parts or "dist-packages" in parts or path.startswith(prefixes):
            continue
        out.append(mod)
    return out


def _pickle_for_workers(fn: Callable[..., Any], shared: Any, items: list[Any]) -> tuple[bytes, list[bytes]]:  # fmt: skip
    """cloudpickle bytes of ``(fn, shared)`` and of each item, script modules by value."""
    try:
        import cloudpickle
    except ImportError as exc:  # pragma: no cover - distributed depends on cloudpickle
        raise InvalidInputError(
            "Dask sweeps need cloudpickle (a dependency of distributed)"
        ) from exc
    registered = set(cloudpickle.list_registry_pickle_by_value())
    added = [m for m in _script_modules() if m.__name__ not in registered]
    for mod in added:
        cloudpickle.register_pickle_by_value(mod)
    try:
        try:
            payload = cloudpickle.dumps((fn, shared), protocol=pickle.HIGHEST_PROTOCOL)
        except Exception as exc:
            raise InvalidInputError(
                f"run_sweep: fn and shared must be picklable to go to Dask workers: {type(exc).__name__}: {exc}"
            ) from exc
        blobs = []
        for i, it in enumerate(items):
            try:
                blobs.append(cloudpickle.dumps(it, protocol=pickle.HIGHEST_PROTOCOL))
            except Exception as exc:
                raise InvalidInputError(
                    f"run_sweep: item {i} is not picklable: {type(exc).__name__}: {exc}"
                ) from exc
    finally:
        for mod in added:
            cloudpickle.unregister_pickle_by_value(mod)
    return payload, blobs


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
    cluster = None
    if address is None:
        cluster = LocalCluster(
            n_workers=workers,
            threads_per_worker=threads_per_worker,
            processes=True,
            dashboard_address=None,  # no dashboard; its HTTP server (health, metrics) on a free
            scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},  # port, not 8787 (may be taken)
            env={"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"},
        )
    try:
        with Client(cluster if cluster is not None else address) as client:
            n_workers = len(client.scheduler_info()["workers"])
            t0 = time.perf_counter()
            payload, blobs = _pickle_for_workers(fn, shared, items)
            token = uuid.uuid4().hex
            payload_f = client.scatter(payload, broadcast=True)
            t_scatter = time.perf_counter() - t0
            n = len(items)
            futures = client.map(_run_item, [payload_f] * n, [token] * n, blobs, pure=False)
            out = [pickle.loads(b) for b in client.gather(futures)]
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
