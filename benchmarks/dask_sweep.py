"""Dask sweeps (issue 6): the GCP-distribution experiment and Monte-Carlo runs, serial vs Dask.

* GCP distribution: :func:`gcp_distribution.run_subset` (a pure function of one shared
  :class:`gcp_distribution.ZoneBlock` and a zone subset) over all 511 zone subsets (``--quick``:
  the 94 subsets of 1, 3 and 9 zones), serially and on a ``--workers``-process ``LocalCluster``
  (default 2; or the scheduler at ``--address``), results compared for identity (everything
  except the timing fields).
* Monte Carlo: :func:`monte_carlo_run` simulates a small ZY-3-like block with one seed and adjusts
  it (check RMSE); a list of seeds, serially and on Dask.
* The machine's parallel ceiling (:func:`parallel_ceiling`, local clusters only): how much faster
  ``--workers`` independent processes run a CPU load than one — below the worker count on a VM
  with shared cores, and the bound for both speed-ups.

Run: ``python benchmarks/dask_sweep.py [--quick] [--workers 2] [--address tcp://...] [--chunk-size N]
[--repeats R] [--out DIR]``;
writes ``dask_sweep{,_quick}.{json,md}`` to ``DIR`` (default ``benchmarks/results``).
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))

import gcp_distribution as gd  # noqa: E402

from benchmarks._util import machine, machine_line  # noqa: E402  (gcp_distribution put the repo on the path)
from blockgraph.analysis.satellite import SatelliteOptions, adjust_satellite  # noqa: E402
from blockgraph.analysis.sweeps import run_sweep, same_results  # noqa: E402
from blockgraph.errors import InvalidInputError  # noqa: E402
from blockgraph.graphs.satellite_block import SatelliteBlock  # noqa: E402
from blockgraph.simulation.satellite import (  # noqa: E402
    ObservationSpec,
    Zy3BlockSpec,
    simulate_kompsat3a_block,
    simulate_zy3_block,
)

RESULTS = Path(__file__).resolve().parent / "results"
TIMING_KEYS = ("solve_s", "time_s", "wall_s")


def monte_carlo_run(spec: Zy3BlockSpec, seed: int) -> dict[str, Any]:
    """Simulate ``spec`` with ``seed`` and adjust it (affine, Tukey): check RMSE. Pure."""
    t0 = time.perf_counter()
    sim = simulate_zy3_block(spec, seed=seed)
    block = SatelliteBlock(sim.rpcs, sim.points.delivered(),
                           sim.observations.delivered(sim.image_names, list(sim.points.ids)), sim.strips)  # fmt: skip
    adj = adjust_satellite(block, SatelliteOptions(), write_back_rpcs=False)
    c = adj.checkpoints
    return {"seed": seed, "check_rmse_px": c.rmse_px, "check_rmse_plane_m": c.rmse_plane_m,
            "check_rmse_h_m": c.rmse_h_m, "iterations": adj.result.iterations,
            "time_s": time.perf_counter() - t0}  # fmt: skip


def _timed_pair(fn: Any, shared: Any, items: list[Any], workers: int, address: str | None,
                chunk_size: int | None = None, repeats: int = 1) -> dict[str, Any]:  # fmt: skip
    """Serial and Dask runs of one sweep, alternately ``repeats`` times: median wall times (the
    VM's core speed drifts), every Dask run compared with the first serial one."""
    import statistics

    serial_s, dask_s, identical = [], [], True
    serial = par = None
    for _ in range(repeats):
        s = run_sweep(fn, shared, items, workers=0)
        serial = serial or s
        serial_s.append(s.wall_s)
        par = run_sweep(fn, shared, items, workers=workers, address=address, chunk_size=chunk_size)
        dask_s.append(par.wall_s)
        identical &= same_results(serial.results, par.results, ignore=TIMING_KEYS)
    assert serial is not None and par is not None  # repeats >= 1
    t_s, t_d = statistics.median(serial_s), statistics.median(dask_s)
    return {
        "n_tasks": len(items),
        "repeats": repeats,
        "serial_s": t_s,
        "dask_s": t_d,
        "serial_runs_s": serial_s,
        "dask_runs_s": dask_s,
        "dask_scatter_s": par.scatter_s,
        "dask_workers": par.workers,
        "dask_tasks": par.info.get("tasks"),
        "dask_chunk_size": par.info.get("chunk_size"),
        "speedup": t_s / t_d,
        "identical": identical,
        "serial": serial.results,
        "dask": par.results,
    }


def _spin(n: int) -> float:
    """A pure-Python CPU load (no BLAS, no I/O); its wall time (s)."""
    t0 = time.perf_counter()
    s = 0
    for i in range(n):
        s += i
    return time.perf_counter() - t0


def parallel_ceiling(workers: int, n: int = 10_000_000, repeats: int = 5) -> dict[str, float]:
    """The speed-up this machine gives ``workers`` independent processes: one CPU load alone (in
    this process), then ``workers`` copies at once in their own processes, alternately
    ``repeats`` times (medians: the cores of a VM are shared, their speed drifts by 30 % within
    seconds here); ``ceiling = workers · alone / slowest``. A sweep cannot beat it."""
    import statistics
    from concurrent.futures import ProcessPoolExecutor

    alone, together = [], []
    with ProcessPoolExecutor(workers) as pool:
        list(pool.map(_spin, [1000] * workers))  # the processes up first
        for _ in range(repeats):
            alone.append(_spin(n))
            together.append(max(pool.map(_spin, [n] * workers)))
    a, t = statistics.median(alone), statistics.median(together)
    return {"alone_s": a, "together_s": t, "ceiling": workers * a / t}


def run(
    quick: bool,
    workers: int,
    address: str | None,
    seed: int,
    chunk_size: int | None = None,
    repeats: int = 1,
) -> dict[str, Any]:
    m0 = machine("dask", "distributed")
    print(machine_line(m0), flush=True)
    ceiling = parallel_ceiling(workers) if address is None else None
    t0 = time.perf_counter()
    cfg = gd.Config.quick(seed=seed) if quick else gd.Config.full(seed=seed, draws=1)
    sim = simulate_kompsat3a_block(cfg.spec, seed=cfg.seed)
    zb = gd.zone_blocks(sim, cfg.per_zone, cfg.seed, draws=1)[0]
    subsets = gd.all_subsets(cfg.sizes)
    t_sim = time.perf_counter() - t0
    gcp = _timed_pair(gd.run_subset, zb, subsets, workers, address, chunk_size, repeats)
    mc_spec = Zy3BlockSpec(scenes_per_pass=(2,),
                           observations=ObservationSpec(n_gcp=12, n_check=30, n_tie=300))  # fmt: skip
    seeds = list(range(4 if quick else 8))
    mc = _timed_pair(monte_carlo_run, mc_spec, seeds, workers, address, chunk_size, repeats)
    return {
        "benchmark": "dask_sweep",
        "quick": quick,
        "address": address,
        "machine": m0
        | {
            "load_avg_1_5_15_end": [round(x, 2) for x in os.getloadavg()],
            "parallel_ceiling": ceiling,
            "parallel_ceiling_end": parallel_ceiling(workers) if address is None else None,
        },
        "simulate_s": t_sim,
        "gcp_distribution": {k: v for k, v in gcp.items() if k not in ("serial", "dask")}
        | {"results": gcp["dask"]},
        "monte_carlo": {k: v for k, v in mc.items() if k not in ("serial", "dask")}
        | {"results": mc["dask"]},
    }


def _median_range(r: dict[str, Any], key: str, runs: str) -> str:
    got = r.get(runs) or []
    return f"{r[key]:.1f}" + (f" ({min(got):.1f}–{max(got):.1f})" if len(got) > 1 else "")


def markdown(res: dict[str, Any]) -> str:
    n = sorted({res[k]["dask_workers"] for k in ("gcp_distribution", "monte_carlo")})
    workers = "/".join(map(str, n)) + (" worker" if n == [1] else " workers")
    where = f" at {res['address']}" if res.get("address") else ""
    m = res["machine"]
    load = ""
    if "load_avg_1_5_15_start" in m:
        load = f"; 1-min load average {m['load_avg_1_5_15_start'][0]:.2f} at the start, {m['load_avg_1_5_15_end'][0]:.2f} at the end"  # fmt: skip
    lines = [
        f"Dask sweeps ({'quick' if res['quick'] else 'full'}; {m.get('cores', m.get('cpus'))} cores{where}{load})",
        "",
    ]
    pc, pc_end = m.get("parallel_ceiling"), m.get("parallel_ceiling_end")
    if pc:
        end = f", {pc_end['ceiling']:.2f}x at the end" if pc_end else ""
        lines += [
            f"Parallel ceiling of this machine: {pc['ceiling']:.2f}x at the start{end} ({n[-1]} processes of a "
            f"pure-Python load at once: the slowest {pc['together_s']:.2f} s vs {pc['alone_s']:.2f} s alone) — "
            "what a sweep could reach at best here.",
            "",
        ]  # fmt: skip
    lines += [
        f"| sweep | items | Dask tasks (items each) | serial (s) | Dask {workers} (s) | speed-up | identical |",
        "|---|---:|---:|---:|---:|---:|---|",
    ]
    reps = 1
    for name in ("gcp_distribution", "monte_carlo"):
        r = res[name]
        reps = max(reps, int(r.get("repeats", 1)))
        tasks = f"{r['dask_tasks']} ({r['dask_chunk_size']})" if r.get("dask_tasks") else "-"

        lines.append(f"| {name} | {r['n_tasks']} | {tasks} | {_median_range(r, 'serial_s', 'serial_runs_s')} | "
                     f"{_median_range(r, 'dask_s', 'dask_runs_s')} | {r['speedup']:.2f}x | {r['identical']} |")  # fmt: skip
    if reps > 1:
        lines += ["", f"Times: the median (range) of {reps} runs, serial and Dask alternately; identical: every Dask run."]  # fmt: skip
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog="Sets OPENBLAS_NUM_THREADS=1 and OMP_NUM_THREADS=1 unless already set "
                                 "(single-threaded BLAS).")  # fmt: skip
    ap.add_argument("--quick", action="store_true", help="94 zone subsets, 4 Monte-Carlo seeds")
    ap.add_argument("--workers", type=gd.int_at_least(1), default=2,
                    help="LocalCluster worker processes (default 2; ignored with --address)")  # fmt: skip
    ap.add_argument(
        "--address", help="dask scheduler address (default: an in-process LocalCluster)"
    )
    ap.add_argument("--seed", type=gd.int_at_least(0), default=3)
    ap.add_argument("--chunk-size", type=gd.int_at_least(1), default=None, metavar="N",
                    help="items per Dask task (default: about 16 tasks per worker)")  # fmt: skip
    ap.add_argument("--repeats", type=gd.int_at_least(1), default=None, metavar="R",
                    help="serial and Dask runs, alternately; median times (default 3, 1 with --quick)")  # fmt: skip
    ap.add_argument("--out", type=Path, default=RESULTS, metavar="DIR",
                    help="directory for the .json/.md results (default: benchmarks/results)")  # fmt: skip
    a = ap.parse_args(argv)
    repeats = a.repeats or (1 if a.quick else 3)
    if a.out.exists() and not a.out.is_dir():
        ap.error(f"--out {a.out} is not a directory")
    try:
        res = run(a.quick, a.workers, a.address, a.seed, a.chunk_size, repeats)
    except (InvalidInputError, OSError) as exc:
        if a.address is None:
            raise
        ap.error(f"--address {a.address}: {str(exc).splitlines()[0]}")
    if not a.out.is_dir():
        a.out.mkdir(parents=True)
        print(f"created output directory {a.out}", file=sys.stderr)
    stem = "dask_sweep_quick" if a.quick else "dask_sweep"
    (a.out / f"{stem}.json").write_text(json.dumps(res, indent=2, default=float) + "\n")
    md = markdown(res)
    (a.out / f"{stem}.md").write_text(md)
    print(md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
