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
:func:`_run_chunk`, which the scheduler and the workers import from their blockgraph install (they
need blockgraph and what ``fn`` imports from installed packages, not the script); results come
back as cloudpickle bytes. (Dask pickles a graph with plain pickle first, which pickles a script
module's function *by reference*, so ``cloudpickle.register_pickle_by_value`` alone does not reach
it: the scheduler then fails with ``ModuleNotFoundError`` while deserialising the graph.)

The payload is not scattered: it is one task of the graph (:func:`_payload`) on which every item
task depends, so it is sent once, each worker fetches it once and unpickles it once per sweep, and
when a worker dies with it the scheduler re-runs that task elsewhere instead of losing the sweep
(scattered data cannot be recomputed: every task needing it was cancelled, "already forgotten").
Items go to the workers in chunks of consecutive items (one task each, about
:data:`CHUNKS_PER_WORKER` per worker: Dask's per-task cost is ~10 ms, as long as a GCP-subset
run). Items running on a dying worker are re-run too (a chunk that keeps dying is re-run one item
at a time, so that only the culprit fails); an item whose workers keep dying
(``distributed.scheduler.allowed-failures`` + 1 times, 4 by default: a crash, ``os._exit`` or the
OOM killer in ``fn``) ends the sweep with a :class:`SweepError` saying that a worker died while
running item *i*. An exception raised by ``fn`` ends it with a :class:`SweepError` naming the item
(index and a short repr), serially as on Dask; the original exception is its ``__cause__`` (with
the worker's traceback in ``remote_traceback``).

Each worker pins BLAS to one thread (two processes on two cores must not each start a BLAS pool).

Dask is optional (``pip install blockgraph[distributed]``); the serial path never imports it.
"""

from __future__ import annotations

import ast
import dataclasses
import logging
import os
import pickle
import reprlib
import site
import sys
import sysconfig
import threading
import time
import traceback
import uuid
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any, TypeVar

from blockgraph.errors import BlockgraphError, InvalidInputError
from blockgraph.features.progress import Progress, ProgressLine

logger = logging.getLogger(__name__)

S = TypeVar("S")
T = TypeVar("T")

__all__ = ["WAIT_FOR_WORKERS_S", "SweepError", "SweepResult", "run_sweep", "same_results"]


@dataclass(frozen=True)
class SweepResult:
    """Results in item order, wall time (s) of the sweep itself, and where it ran."""

    results: list[Any]
    wall_s: float
    workers: int
    address: str | None
    scatter_s: float = 0.0  # shipping the shared input: pickling fn + shared, submitting them
    info: dict[str, Any] = field(default_factory=dict)  # Dask: tasks_per_worker


class SweepError(BlockgraphError, RuntimeError):
    """An item of a sweep failed: ``index`` (in ``items``) and ``item`` say which.

    ``worker_died``: its worker process died while running it (Dask's ``KilledWorker``, or data
    lost with a worker) rather than ``fn`` raising; otherwise ``__cause__`` is the exception
    ``fn`` raised and ``remote_traceback`` its traceback on the worker (``""`` serially).
    ``candidates``: the indices of every item Dask failed with it for the same deaths (it blames
    all items running or queued on a dying worker); ``(index,)`` when there is no doubt.
    """

    def __init__(self, message: str, *, index: int = -1, item: Any = None, worker_died: bool = False, remote_traceback: str = "") -> None:  # fmt: skip
        super().__init__(message)
        self.index = index
        self.item = item
        self.worker_died = worker_died
        self.remote_traceback = remote_traceback
        self.candidates: tuple[int, ...] = (index,)

    def __reduce__(self) -> Any:
        kw = {"index": self.index, "item": self.item, "worker_died": self.worker_died,
              "remote_traceback": self.remote_traceback}  # fmt: skip
        return (_rebuild_sweep_error, (str(self), kw, self.candidates))


def _rebuild_sweep_error(message: str, kw: dict[str, Any], candidates: tuple[int, ...]) -> SweepError:  # fmt: skip
    err = SweepError(message, **kw)
    err.candidates = candidates
    return err


_REPR = reprlib.Repr()
_REPR.maxstring = _REPR.maxother = 60
_REPR.maxlist = _REPR.maxtuple = _REPR.maxset = 8
_REPR.maxdict = 4


def _short(item: Any) -> str:
    """A repr of ``item`` for messages (at most ~80 characters)."""
    try:
        text = _REPR.repr(item)
    except Exception:  # a broken __repr__ must not hide the real error
        text = f"<{type(item).__name__}>"
    return text if len(text) <= 80 else text[:77] + "..."


def _item_failed(index: int, item: Any, exc: BaseException, remote_traceback: str = "") -> SweepError:  # fmt: skip
    return SweepError(
        f"run_sweep: item {index} ({_short(item)}) failed: {type(exc).__name__}: {exc}",
        index=index,
        item=item,
        remote_traceback=remote_traceback,
    )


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


class _TaskFailure(Exception):
    """Raised on a worker in place of ``fn``'s exception, with only importable contents:
    ``(pickled exception or b"", "Type: message", traceback text, what failed[, the item's place
    in its chunk])``."""

    def __str__(self) -> str:
        return str(self.args[1]) + (f" (while {self.args[3]})" if self.args[3] else "")

    def __repr__(self) -> str:  # what the worker's "Compute Failed" log shows
        return f"{type(self).__name__}({str(self)!r})"


def _failure(exc: BaseException, stage: str) -> _TaskFailure:
    import cloudpickle

    text = "".join(traceback.format_exception(type(exc), exc, exc.__traceback__))
    try:  # without its frames (they are in the text): tblib would pickle them all
        blob = cloudpickle.dumps(exc.with_traceback(None), protocol=pickle.HIGHEST_PROTOCOL)
        pickle.loads(blob)  # an exception class whose __init__ its args cannot rebuild
    except Exception:
        blob = b""
    return _TaskFailure(blob, f"{type(exc).__name__}: {exc}", text, stage)


def _payload(data: bytes) -> bytes:
    """The graph task holding the sweep's pickled ``(fn, shared)``: re-runnable, unlike scattered
    data, when the worker holding its result dies."""
    return data


def _run_item(payload: bytes, token: str, item: bytes) -> bytes:
    """One item on a worker: ``fn(shared, item)``, its result pickled with cloudpickle."""
    import cloudpickle

    try:
        fn, shared = _load_payload(token, payload)
        arg = pickle.loads(item)
    except Exception as exc:
        raise _failure(exc, "unpickling the sweep's function, shared input or item on the worker") from None  # fmt: skip
    try:
        out = fn(shared, arg)
    except Exception as exc:
        raise _failure(exc, "") from None
    try:
        return cloudpickle.dumps(out, protocol=pickle.HIGHEST_PROTOCOL)
    except Exception as exc:
        raise _failure(exc, "pickling its result on the worker") from None


def _run_chunk(payload: bytes, token: str, items: list[bytes]) -> list[bytes]:
    """The task every worker runs: :func:`_run_item` on consecutive items, in order; a failure
    carries the failing item's place in the chunk (``_TaskFailure.args[4]``)."""
    out = []
    for q, item in enumerate(items):
        try:
            out.append(_run_item(payload, token, item))
        except _TaskFailure as exc:
            raise _TaskFailure(*exc.args[:4], q) from None
    return out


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


def _dask_error(future: Any, chunk: int, spans: list[range], items: list[Any], futures: list[Any]) -> SweepError:  # fmt: skip
    """The :class:`SweepError` for chunk ``chunk`` (items ``spans[chunk]``) whose future did not
    finish: the item ``fn`` raised on, or the chunk's first item when its worker died (the
    caller re-runs a longer dead chunk item by item first, see :func:`run_sweep`)."""
    from distributed.scheduler import KilledWorker

    index = spans[chunk].start
    item = items[index]
    where = f"item {index} ({_short(item)})"
    try:
        exc = None if future.status == "cancelled" else future.exception()
    except Exception:  # a cancelled future may raise instead
        exc = None
    if exc is None:
        return SweepError(
            f"run_sweep: {where} was cancelled by the Dask scheduler: most often a worker died "
            "and took data with it that the scheduler could not recompute (the scheduler's log "
            "says more)",
            index=index, item=item, worker_died=True,
        )  # fmt: skip
    if isinstance(exc, _TaskFailure):
        blob, text, remote_tb, stage = exc.args[:4]
        if len(exc.args) > 4:
            index = spans[chunk].start + int(exc.args[4])
            item = items[index]
            where = f"item {index} ({_short(item)})"
        cause: BaseException | None = None
        if blob:
            try:
                cause = pickle.loads(blob)
            except Exception:  # the client cannot rebuild it: keep its text
                cause = None
        msg = f"run_sweep: {where} failed" + (f" while {stage}" if stage else "") + f": {text}"
        err = SweepError(msg, index=index, item=item, remote_traceback=remote_tb)
        if cause is not None:
            if hasattr(cause, "add_note"):  # Python >= 3.11: the traceback prints with it
                cause.add_note(f"Traceback on the Dask worker:\n{remote_tb.rstrip()}")
            err.__cause__ = cause
        return err
    if isinstance(exc, KilledWorker):
        # Dask blames every item running *or queued* on a worker that dies, so an item queued
        # behind the culprit (or finished just before the death) may be failed with it.
        time.sleep(0.1)  # items failed by the same death are reported together
        blamed = list(spans[chunk])
        for c, g in enumerate(futures):
            if c != chunk and g.status == "error" and isinstance(g.exception(), KilledWorker):
                blamed.extend(spans[c])
        blamed.sort()
        which = " or ".join(f"item {j} ({_short(items[j])})" for j in blamed)
        n_died = exc.allowed_failures + 1
        why = (f"{n_died} worker processes died while it was on them" if len(blamed) == 1 else
               "Dask fails every item running or queued on a worker that dies, and "
               f"{n_died} worker processes died while these were on them")  # fmt: skip
        err = SweepError(
            f"run_sweep: a worker died while running {which} ({why}): a crash, os._exit or the "
            "OOM killer in fn? The workers' logs say more.",
            index=blamed[0], item=items[blamed[0]], worker_died=True,
        )  # fmt: skip
        err.candidates = tuple(blamed)
        err.__cause__ = exc
        return err
    err = SweepError(f"run_sweep: {where} failed: {type(exc).__name__}: {exc}", index=index, item=item)  # fmt: skip
    err.__cause__ = exc
    return err


def _count(name: str, value: Any, minimum: int) -> int:
    """``value`` as an int >= ``minimum`` (ints and numpy integers; not bools, floats, strings)."""
    if isinstance(value, bool) or not hasattr(value, "__index__"):
        raise InvalidInputError(f"run_sweep: {name} must be an int >= {minimum}, got {value!r}")
    n = int(value.__index__())
    if n < minimum:
        raise InvalidInputError(f"run_sweep: {name} must be >= {minimum}, got {n}")
    return n


def _is_main_guard(test: ast.expr) -> bool:
    """A test that involves ``__name__`` (``__name__ == "__main__"`` either way round, combined
    with other conditions, ``__name__ in (...)``, ...): taken as a guard (no false refusal of a
    guarded script; a test that lets a spawned worker through is still caught at run time, by the
    check inside the spawning worker)."""
    return any(isinstance(x, ast.Name) and x.id == "__name__" for x in ast.walk(test))


def _guarded(stmts: list[ast.stmt], line: int) -> bool:
    """Whether ``line`` of a module lies under an ``if __name__ == "__main__":`` block."""
    for st in stmts:
        if not st.lineno <= line <= (st.end_lineno or st.lineno):
            continue
        if isinstance(st, ast.If) and _is_main_guard(st.test):
            if st.body and st.body[0].lineno <= line <= (st.body[-1].end_lineno or line):
                return True
            return _guarded(st.orelse, line)
        children: list[ast.stmt] = []
        for name in ("body", "orelse", "finalbody"):
            children += getattr(st, name, None) or []
        for h in getattr(st, "handlers", None) or []:
            children += h.body
        return _guarded(children, line)
    return False


def _unguarded_main_call() -> tuple[str, int] | None:
    """(file, line) of the script's top-level statement running this call when it is not under
    ``if __name__ == "__main__":`` and spawned processes would re-run it; else None."""
    main = sys.modules.get("__main__")
    spec_name = getattr(getattr(main, "__spec__", None), "name", None)
    if main is None or (spec_name is not None and spec_name.split(".")[-1] == "__main__"):
        return None  # interactive, or ``python -m pkg``: multiprocessing does not re-import it
    path = getattr(main, "__file__", None)
    if not isinstance(path, str) or not os.path.isfile(path):
        return None  # ``python -c``, a notebook, a frozen app
    frame = sys._getframe(1)
    while frame is not None and not (frame.f_code.co_name == "<module>" and frame.f_globals is vars(main)):  # fmt: skip
        frame = frame.f_back  # type: ignore[assignment]
    if frame is None:
        return None  # called from a function the script runs later (a thread, atexit, ...)
    try:
        with open(path, encoding="utf-8") as fh:
            tree = ast.parse(fh.read())
    except (OSError, SyntaxError, ValueError, UnicodeDecodeError):
        return None
    line = frame.f_lineno
    return None if _guarded(tree.body, line) else (path, line)


_GUARD_ADVICE = (
    "the LocalCluster's worker processes are spawned and re-import the script, so the sweep would "
    "start again in each of them ('Nanny failed to start'). Put it under "
    '`if __name__ == "__main__":`, or pass address= to use a running scheduler'
)


def _check_main_guard() -> None:
    """Refuse to start a LocalCluster that would re-run this call in its worker processes."""
    import multiprocessing

    import dask

    if getattr(multiprocessing.current_process(), "_inheriting", False):
        raise InvalidInputError(
            "run_sweep was called while a Dask worker process was starting, at the top level of "
            "the script it re-imports: " + _GUARD_ADVICE
        )
    if dask.config.get("distributed.worker.multiprocessing-method", "spawn") == "fork":
        return  # forked workers do not re-import the script
    where = _unguarded_main_call()
    if where is not None:
        raise InvalidInputError(
            f"run_sweep is called at the top level of {where[0]} (line {where[1]}), not under "
            '`if __name__ == "__main__":`: ' + _GUARD_ADVICE
        )


#: How long a sweep on an external scheduler waits for its first worker (s).
WAIT_FOR_WORKERS_S = 60.0
#: the automatic chunk size aims at this many tasks per worker: enough for the load to balance
#: (the last chunks finish within one chunk's time of each other), few enough that Dask's
#: per-task cost (~10 ms of scheduling, transfers and pickling) stays small next to the items
#: (measured: 511 GCP-subset runs of ~13 ms, one item per task 1.23x on 2 workers)
CHUNKS_PER_WORKER = 16
#: seconds to reach a scheduler given by ``address`` (distributed's own default is 30 s)
CONNECT_TIMEOUT_S = 10.0


def run_sweep(
    fn: Callable[[S, T], Any],
    shared: S,
    items: Iterable[T],
    *,
    workers: int = 2,
    address: str | None = None,
    threads_per_worker: int = 1,
    chunk_size: int | None = None,
    progress: ProgressLine | None = None,
) -> SweepResult:
    """``[fn(shared, item) for item in items]``, serially (``workers=0``) or on Dask.

    ``progress`` receives a line ``"sweep fn: done/total items (elapsed s)"`` after each tenth of
    the items or every 10 s, and one when the sweep is done (default: the callback of
    :func:`~blockgraph.features.progress.reporting_to`, else silent); e.g. ``progress=print``.

    On Dask each task runs ``chunk_size`` consecutive items (default: enough for about
    :data:`CHUNKS_PER_WORKER` tasks per worker, at least one item each), so that short items do
    not pay Dask's per-task cost each; a chunk whose worker died is re-run one item at a time
    before the sweep gives up, so that the error names the item that kills its worker.

    With ``address`` (``"tcp://host:8786"``) the tasks go to that scheduler (``workers`` is not
    used; the sweep waits up to :data:`WAIT_FOR_WORKERS_S` for a first worker); otherwise a
    ``LocalCluster`` of ``workers`` processes with ``threads_per_worker`` threads each is
    started for the sweep and closed after it. A script that starts one must call ``run_sweep``
    under ``if __name__ == "__main__":`` (its worker processes re-import the script); a call at
    the script's top level is refused with an :class:`~blockgraph.errors.InvalidInputError`
    saying so.

    Raises :class:`SweepError` naming the item when ``fn`` raises or its worker dies, and
    :class:`~blockgraph.errors.InvalidInputError` for bad arguments (naming them) or when ``fn``,
    ``shared`` or an item cannot be pickled for the workers.
    """
    if not callable(fn):
        raise InvalidInputError(f"run_sweep: fn must be callable as fn(shared, item), got {fn!r}")
    workers = _count("workers", workers, 0)
    threads_per_worker = _count("threads_per_worker", threads_per_worker, 1)
    if chunk_size is not None:
        chunk_size = _count("chunk_size", chunk_size, 1)
    if address is not None and (not isinstance(address, str) or not address.strip()):
        raise InvalidInputError(
            f"run_sweep: address must be a scheduler address such as 'tcp://host:8786', got {address!r}"
        )
    if items is None or isinstance(items, (str, bytes)) or not isinstance(items, Iterable):
        raise InvalidInputError(
            f"run_sweep: items must be a sequence (or iterable) of items, got {type(items).__name__}"
        )
    if progress is not None and not callable(progress):
        raise InvalidInputError(f"run_sweep: progress must be callable with one line of text, got {progress!r}")  # fmt: skip
    items = list(items)
    if not items:
        return SweepResult([], 0.0, 0, address)
    label = str(getattr(fn, "__name__", "sweep")).replace("<", "").replace(">", "")
    bar = Progress(f"sweep {label}", len(items), "items", progress)
    if workers == 0 and address is None:
        t0 = time.perf_counter()
        out = []
        for i, it in enumerate(items):
            try:
                out.append(fn(shared, it))
            except Exception as exc:
                raise _item_failed(i, it, exc) from exc
            bar.update(i + 1)
        bar.finish()
        return SweepResult(out, time.perf_counter() - t0, 0, None)
    try:
        import dask
        from distributed import Client, LocalCluster
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise InvalidInputError(
            "Dask sweeps need the distributed extra: pip install 'blockgraph[distributed]'"
        ) from exc
    if address is None:
        _check_main_guard()
    t0 = time.perf_counter()
    payload, blobs = _pickle_for_workers(fn, shared, items)  # before any cluster: fail fast
    t_pickle = time.perf_counter() - t0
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
        try:
            if cluster is not None:
                client = Client(cluster)
            else:
                client = Client(address, timeout=CONNECT_TIMEOUT_S)
        except ValueError as exc:  # "missing port number in address ..."
            raise InvalidInputError(f"run_sweep: address {address!r}: {exc}") from exc
        except OSError as exc:  # unreachable within CONNECT_TIMEOUT_S
            raise OSError(
                f"run_sweep: cannot reach the Dask scheduler at {address!r} within "
                f"{CONNECT_TIMEOUT_S:g} s (is `dask scheduler` running there?): {exc}"
            ) from exc
        with client:
            if address is not None:
                try:
                    client.wait_for_workers(1, timeout=WAIT_FOR_WORKERS_S)
                except TimeoutError:
                    raise TimeoutError(
                        f"run_sweep: no worker joined the Dask scheduler at {address} within "
                        f"{WAIT_FOR_WORKERS_S:g} s: start some with `dask worker {address}`"
                    ) from None
            n_workers = len(client.scheduler_info()["workers"])
            t1 = time.perf_counter()
            token = uuid.uuid4().hex
            name = label
            # A task the scheduler can re-run, not scattered data (lost for good with its worker).
            # It is in the graph once, however large: no "large graph" warning for it.
            with dask.config.set({"distributed.admin.large-graph-warning-threshold": "1 PiB"}):
                payload_f = client.submit(_payload, payload, key=f"{name}-shared-{token}")
            t_scatter = t_pickle + time.perf_counter() - t1
            n = len(items)
            size = chunk_size or max(1, -(-n // (CHUNKS_PER_WORKER * max(n_workers, 1))))
            spans = [range(a, min(a + size, n)) for a in range(0, n, size)]
            out = [None] * n
            done = _run_chunks(client, payload_f, token, f"{name}-{token}", spans, blobs, items, out, bar)  # fmt: skip
            bar.finish()
            wall = t_pickle + time.perf_counter() - t1
            where = client.who_has(done)
            per_worker: dict[str, int] = {}
            for f in done:
                for w in where.get(f.key, ())[:1]:
                    per_worker[w] = per_worker.get(w, 0) + 1
    finally:
        if cluster is not None:
            cluster.close()
    return SweepResult(out, wall, n_workers, address, t_scatter,
                       {"tasks_per_worker": per_worker, "chunk_size": size, "tasks": len(spans)})  # fmt: skip


def _run_chunks(client: Any, payload_f: Any, token: str, prefix: str, spans: list[range],
                blobs: list[bytes], items: list[Any], out: list[Any], bar: Progress) -> list[Any]:  # fmt: skip
    """Run the chunks ``spans`` of ``items`` (pickled: ``blobs``) on ``client``, their results
    into ``out``; returns the finished futures. A chunk of several items whose worker died is
    re-run one item at a time (the culprit then dies alone and is named; a chance death is
    recovered); any other failure raises the :class:`SweepError` naming the item."""
    from distributed import as_completed

    m = len(spans)
    futures = client.map(_run_chunk, [payload_f] * m, [token] * m, [blobs[r.start : r.stop] for r in spans],
                         key=[f"{prefix}-{r.start}" for r in spans])  # fmt: skip
    chunk_of = {f.key: c for c, f in enumerate(futures)}
    done = []
    for f in as_completed(futures):
        c = chunk_of[f.key]
        if f.status == "finished":
            done.append(f)
            bar.update(bar.done + len(spans[c]))
            continue
        err = _dask_error(f, c, spans, items, futures)
        if err.worker_died and len(spans[c]) > 1:
            # one at a time: Dask fails every task queued on a dying worker, so items re-run
            # side by side would be blamed with the culprit
            for i in spans[c]:
                done += _run_chunks(client, payload_f, token, f"{prefix}-{c}-single", [range(i, i + 1)], blobs, items, out, bar)  # fmt: skip
            continue
        client.cancel(futures)
        raise err
    mine = [f for f in done if f.key in chunk_of]  # (the re-run singles filled theirs)
    for f, blobs_out in zip(mine, client.gather(mine), strict=True):
        start = spans[chunk_of[f.key]].start
        for q, b in enumerate(blobs_out):
            out[start + q] = pickle.loads(b)
    return done


def same_results(a: Sequence[Any], b: Sequence[Any], ignore: Sequence[str] = ()) -> bool:
    """Whether two result lists are identical, value for value and bit for bit.

    Compared recursively, element by element (``ignore``: dict keys skipped at every level):

    * dicts: the same keys, then their values; lists and tuples (interchangeably): the same
      length, then their elements; dataclass instances: the same type, then their fields;
    * numpy arrays: the same shape and dtype, then every element as below (``object`` arrays
      element by element, datetimes by their integer value so NaT equals NaT);
    * floats and complex numbers (Python or numpy scalars, array elements of any precision):
      the same type and bit-identical, so ``-0.0`` differs from ``0.0``, except that NaN equals
      NaN whatever its sign or payload (complex: per component);
    * anything else: the same type and ``==`` (so ``1`` is not ``1.0`` and ``True`` is not
      ``1``: a sweep whose results differ in type is not reproduced).
    """
    import numpy as np

    skip = set(ignore)

    def floats_eq(x: Any, y: Any) -> bool:  # arrays of one float dtype and shape
        same = (x == y) & (np.signbit(x) == np.signbit(y))
        return bool(np.all(same | (np.isnan(x) & np.isnan(y))))

    def arrays_eq(x: Any, y: Any) -> bool:
        if x.shape != y.shape or x.dtype != y.dtype:
            return False
        kind = x.dtype.kind
        if kind == "f":
            return floats_eq(x, y)
        if kind == "c":
            return floats_eq(x.real, y.real) and floats_eq(x.imag, y.imag)
        if kind in "mM":
            return bool(np.array_equal(x.view(np.int64), y.view(np.int64)))
        if kind == "O":
            return all(eq(u, v) for u, v in zip(x.flat, y.flat, strict=True))
        return bool(np.array_equal(x, y))

    def eq(x: Any, y: Any) -> bool:
        if isinstance(x, dict) and isinstance(y, dict):
            kx = set(x) - skip
            return kx == set(y) - skip and all(eq(x[k], y[k]) for k in kx)
        if isinstance(x, (list, tuple)) and isinstance(y, (list, tuple)):
            return len(x) == len(y) and all(eq(u, v) for u, v in zip(x, y, strict=True))
        if type(x) is not type(y):
            return False
        if isinstance(x, np.ndarray):
            return arrays_eq(x, y)
        if dataclasses.is_dataclass(x) and not isinstance(x, type):
            return all(eq(getattr(x, f.name), getattr(y, f.name)) for f in dataclasses.fields(x))
        if isinstance(x, (float, complex, np.floating, np.complexfloating)):
            return arrays_eq(np.asarray(x), np.asarray(y))
        if isinstance(x, np.generic):
            return arrays_eq(np.asarray(x), np.asarray(y))
        return bool(x == y)

    return len(a) == len(b) and all(eq(x, y) for x, y in zip(a, b, strict=True))
