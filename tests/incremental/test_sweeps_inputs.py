"""run_sweep's argument checks and its refusal of a sweep at a script's top level (no cluster
is started by any of these tests; ~2 s, most of it one subprocess importing blockgraph)."""

from __future__ import annotations

import ast
import multiprocessing
import subprocess
import sys
import textwrap
from pathlib import Path
from typing import Any

import pytest

from blockgraph.analysis import sweeps
from blockgraph.analysis.sweeps import run_sweep
from blockgraph.errors import InvalidInputError

pytest.importorskip("distributed")


def square(shared: Any, x: int) -> int:
    return x * x


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"workers": 2.5}, "workers must be an int >= 0, got 2.5"),
        ({"workers": "2"}, "workers must be an int >= 0, got '2'"),
        ({"workers": True}, "workers must be an int"),
        ({"workers": -1}, "workers must be >= 0, got -1"),
        ({"threads_per_worker": 0}, "threads_per_worker must be >= 1"),
        ({"chunk_size": 0}, "chunk_size must be >= 1, got 0"),
        ({"chunk_size": 2.0}, "chunk_size must be an int >= 1, got 2.0"),
        ({"items": None}, "items must be a sequence .* got NoneType"),
        ({"items": 5}, "items must be a sequence .* got int"),
        ({"items": "abc"}, "items must be a sequence .* got str"),
        ({"fn": None}, "fn must be callable"),
        ({"address": ""}, "address must be a scheduler address"),
        ({"address": 8786}, "address must be a scheduler address"),
        ({"address": "not-a-host"}, "address 'not-a-host'"),
    ],
)
def test_bad_arguments_are_named(kwargs: dict[str, Any], match: str) -> None:
    args = {"fn": square, "shared": None, "items": [1, 2]} | kwargs
    fn, shared, items = args.pop("fn"), args.pop("shared"), args.pop("items")
    with pytest.raises(InvalidInputError, match=match):
        run_sweep(fn, shared, items, **args)


def test_numpy_integers_and_generators_are_accepted() -> None:
    import numpy as np

    res = run_sweep(square, None, (i for i in range(4)), workers=np.int64(0))
    assert res.results == [0, 1, 4, 9] and res.workers == 0
    assert run_sweep(square, None, [], workers=2).results == []  # no cluster for nothing


def test_an_unpicklable_input_fails_before_any_cluster_starts() -> None:
    with pytest.raises(InvalidInputError, match="fn and shared must be picklable.*generator"):
        run_sweep(square, (i for i in range(3)), [1], workers=2)
    with pytest.raises(InvalidInputError, match="item 1 is not picklable"):
        run_sweep(square, None, [1, (i for i in range(3))], workers=2)


def test_guard_detection_follows_the_module_structure() -> None:
    src = textwrap.dedent(
        """\
        import x
        run()                                   # 2
        if __name__ == "__main__":
            run()                               # 4
            for i in range(3):
                run()                           # 6
        else:
            run()                               # 8
        try:
            if "__main__" == __name__:
                run()                           # 11
        finally:
            pass
        class C:
            v = run()                           # 15
        with ctx():
            run()                               # 17
        if __name__ == "__main__" and ok:
            run()                               # 19
        if __name__ in ("__main__",):
            run()                               # 21
        """
    )
    body = ast.parse(src).body
    guarded = {n: sweeps._guarded(body, n) for n in (2, 4, 6, 8, 11, 15, 17, 19, 21)}
    # (19, 21: guards in other forms, refused before — found in review)
    assert guarded == {
        2: False,
        4: True,
        6: True,
        8: False,
        11: True,
        15: False,
        17: False,
        19: True,
        21: True,
    }


def test_a_script_calling_run_sweep_at_its_top_level_is_told_to_add_the_guard(tmp_path: Path) -> None:  # fmt: skip
    script = tmp_path / "noguard.py"
    script.write_text(
        "from blockgraph.analysis.sweeps import run_sweep\n"
        "def sq(s, x):\n    return x * x\n"
        "print(run_sweep(sq, None, [1, 2, 3], workers=2).results)\n"
    )
    p = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=120)
    assert p.returncode != 0
    last = p.stderr.strip().splitlines()[-1]
    assert "InvalidInputError: run_sweep is called at the top level of" in last
    assert "noguard.py (line 4)" in last and 'if __name__ == "__main__":' in last
    assert "Nanny" not in p.stderr.replace("('Nanny failed to start')", "")  # no cluster started


def test_a_worker_process_being_spawned_refuses_to_start_a_sweep(monkeypatch: pytest.MonkeyPatch) -> None:  # fmt: skip
    # What a spawned worker sees when it re-runs an unguarded script that the parent-side check
    # could not see through (multiprocessing sets _inheriting while it imports the main module).
    monkeypatch.setattr(multiprocessing.current_process(), "_inheriting", True, raising=False)
    with pytest.raises(InvalidInputError, match="while a Dask worker process was starting"):
        run_sweep(square, None, [1], workers=2)


def test_a_scheduler_without_workers_is_reported(monkeypatch: pytest.MonkeyPatch) -> None:
    import distributed

    monkeypatch.setattr(sweeps, "WAIT_FOR_WORKERS_S", 0.5)
    with distributed.LocalCluster(n_workers=0, processes=False, dashboard_address=None,
                                  scheduler_kwargs={"dashboard_address": "127.0.0.1:0"}) as c:  # fmt: skip
        with pytest.raises(TimeoutError, match="no worker joined the Dask scheduler at .* 0.5 s"):
            run_sweep(square, None, [1], address=c.scheduler_address)


def test_an_unreachable_scheduler_is_named_within_the_connect_timeout(monkeypatch: pytest.MonkeyPatch) -> None:  # fmt: skip
    import socket
    import time

    monkeypatch.setattr(sweeps, "CONNECT_TIMEOUT_S", 1.0)
    with socket.socket() as sock:  # a free port nothing listens on
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    t0 = time.perf_counter()
    with pytest.raises(OSError, match=rf"cannot reach the Dask scheduler at 'tcp://127.0.0.1:{port}' within 1 s"):  # fmt: skip
        run_sweep(square, None, [1], address=f"tcp://127.0.0.1:{port}")
    assert time.perf_counter() - t0 < 10.0  # distributed's own default waits 30 s
