"""benchmarks/gcp_distribution.py and dask_sweep.py: argument checks, ``--out``, the table header
(the experiments themselves are stubbed out: < 1 s)."""

from __future__ import annotations

import sys
from pathlib import Path
from types import ModuleType
from typing import Any

import pytest

from blockgraph.errors import InvalidInputError
from tests.bench_modules import BENCH, load_benchmark, module_name


@pytest.fixture()
def bench(monkeypatch: pytest.MonkeyPatch) -> Any:
    """Loader of a benchmark script as a module (sys.path and sys.modules restored after)."""
    monkeypatch.syspath_prepend(str(BENCH))  # dask_sweep imports gcp_distribution from there
    loaded: list[str] = []

    def load(name: str) -> ModuleType:
        loaded.append(module_name(name))
        return load_benchmark(name)

    yield load
    for name in [*loaded, "gcp_distribution"]:
        sys.modules.pop(name, None)


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--per-zone", "0"], "--per-zone: must be >= 1, got 0"),
        (["--per-zone", "-1"], "--per-zone: must be >= 1, got -1"),
        (["--draws", "0"], "--draws: must be >= 1, got 0"),
        (["--draws", "-2"], "--draws: must be >= 1, got -2"),
        (["--draws", "two"], "--draws: expected an integer, got 'two'"),
        (["--seed", "-1"], "--seed: must be >= 0, got -1"),
    ],
)
def test_gcp_distribution_rejects_bad_counts(bench: Any, capsys: pytest.CaptureFixture[str], argv: list[str], message: str) -> None:  # fmt: skip
    gd = bench("gcp_distribution")
    gd.run_experiment = lambda cfg: pytest.fail("must not run")  # type: ignore[assignment]
    with pytest.raises(SystemExit) as ei:
        gd.main(argv)
    assert ei.value.code == 2 and message in capsys.readouterr().err


def test_gcp_distribution_writes_to_out_and_reports_too_few_gcps(bench: Any, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:  # fmt: skip
    gd = bench("gcp_distribution")
    seen: list[Any] = []

    def fake_run(cfg: Any) -> dict[str, Any]:
        seen.append(cfg)
        return {"cfg": cfg.per_zone}

    gd.run_experiment, gd.markdown = fake_run, lambda res: "table\n"
    gd.plot = lambda res, path: path.write_text("png")
    assert (
        gd.main(["--quick", "--draws", "2", "--per-zone", "4", "--out", str(tmp_path / "o")]) == 0
    )
    assert (seen[0].draws, seen[0].per_zone) == (2, 4)
    names = sorted(p.name for p in (tmp_path / "o").iterdir())
    assert names == [f"gcp_distribution_quick.{e}" for e in ("json", "md", "png")]

    def too_many(cfg: Any) -> Any:
        raise InvalidInputError("zone 4 holds 9 GCPs, fewer than --per-zone 40: raise n_gcp")

    gd.run_experiment = too_many
    with pytest.raises(SystemExit) as ei:
        gd.main(["--per-zone", "40", "--out", str(tmp_path)])
    assert ei.value.code == 2 and "fewer than --per-zone 40" in capsys.readouterr().err


def _fake_sweep_result(workers: int, address: str | None) -> dict[str, Any]:
    row = {"n_tasks": 4, "serial_s": 2.0, "dask_s": 1.0, "speedup": 2.0, "identical": True,
           "dask_workers": workers, "results": []}  # fmt: skip
    return {"quick": True, "address": address, "machine": {"cpus": 2},
            "gcp_distribution": dict(row), "monte_carlo": dict(row)}  # fmt: skip


def test_dask_sweep_header_says_how_many_workers_and_out_is_used(bench: Any, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:  # fmt: skip
    ds = bench("dask_sweep")
    assert "| Dask 3 workers (s) |" in ds.markdown(_fake_sweep_result(3, None))
    md = ds.markdown(_fake_sweep_result(1, "tcp://h:8786"))
    assert "| Dask 1 worker (s) |" in md and "at tcp://h:8786" in md
    calls: list[tuple[Any, ...]] = []

    def fake_run(*args: Any) -> dict[str, Any]:
        calls.append(args)
        return _fake_sweep_result(args[1], args[2])

    ds.run = fake_run
    assert ds.main(["--quick", "--workers", "3", "--out", str(tmp_path)]) == 0
    assert calls == [(True, 3, None, 3, None, 1)]  # quick, workers, address, seed, chunk, repeats
    assert ds.main(["--workers", "2", "--chunk-size", "8", "--repeats", "2", "--out", str(tmp_path)]) == 0  # fmt: skip
    assert calls[-1] == (False, 2, None, 3, 8, 2)
    row = _fake_sweep_result(2, None)
    row["machine"]["parallel_ceiling"] = {"ceiling": 1.6, "alone_s": 0.4, "together_s": 0.5}
    for k in ("gcp_distribution", "monte_carlo"):
        row[k] |= {"repeats": 2, "serial_runs_s": [1.9, 2.1], "dask_runs_s": [0.9, 1.2],
                   "dask_tasks": 2, "dask_chunk_size": 2}  # fmt: skip
    md = ds.markdown(row)
    assert (
        "Parallel ceiling of this machine: 1.60x" in md
        and "| 2 (2) | 2.0 (1.9–2.1) | 1.0 (0.9–1.2) |" in md
    )
    assert "median (range) of 2 runs" in md
    assert "| Dask 3 workers (s) |" in (tmp_path / "dask_sweep_quick.md").read_text()
    assert (tmp_path / "dask_sweep_quick.json").is_file()
    with pytest.raises(SystemExit) as ei:
        ds.main(["--workers", "0"])
    assert ei.value.code == 2 and "--workers: must be >= 1, got 0" in capsys.readouterr().err
