"""GCP distribution on a simulated Kompsat-3A-like scene: 9 zones, all 511 non-empty zone subsets.

The experiment of the Kompsat-3A GCP-distribution paper, on a simulated scene with known truth
(:func:`blockgraph.simulation.satellite.simulate_kompsat3a_block`: 24000 × 24000 px at 0.55 m, the
delivered RPC fitted to the rigorous model perturbed by attitude/ephemeris offsets and drifts, a
bias of ~20 px). The image is cut into a 3 × 3 grid of zones (zone ``z = 3 * grid_row + grid_col``,
grid rows along the image rows); ``--per-zone`` GCPs (default 3) are drawn at random (seeded) in
each zone from the simulated GCP pool. For every non-empty subset of zones the scene's affine RPC
bias is adjusted with the GCPs of those zones (:func:`blockgraph.analysis.satellite.adjust_satellite`
on ONE :class:`~blockgraph.graphs.satellite_block.SatelliteBlock`, reused through ``gcp_ids``) and
scored on the same independent check points spread over the whole image:

* check RMSE / max (px): measured − projection of the surveyed check point through the adjusted
  model (contains the check points' own image and survey noise, as on real data);
* truth RMSE / max (px): adjusted model at the TRUE point − TRUE image position (no noise);
* plane RMSE (m): single image, so the check observation is mono-plotted at the surveyed height.

3-zone subsets are classified as ``row`` / ``column`` / ``diagonal`` (the eight straight lines of the
grid), ``spread`` (the triangles of maximal area: three corner zones, or two corner zones and the
opposite edge's middle zone) and ``other``.

:func:`run_subset` is a pure function of ``(ZoneBlock, zones)`` so the sweep can be distributed
(a later issue runs it with Dask). Robust loss: plain least squares (the simulation has no
blunders, and a 1-zone subset has no redundancy for IRLS to work with).

Run: ``python benchmarks/gcp_distribution.py [--quick] [--seed N] [--per-zone K] [--draws D]
[--out DIR]``; writes ``gcp_distribution{,_quick}.{json,md,png}`` to ``DIR`` (default
``benchmarks/results``) and prints the tables.
"""

from __future__ import annotations

import os

# The per-run systems are tiny; OpenBLAS's thread pool only costs on a shared 2-core machine.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import itertools  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from collections.abc import Iterable, Sequence  # noqa: E402
from dataclasses import dataclass, replace  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402
from numpy.typing import NDArray  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks._util

from benchmarks._util import machine, machine_line  # noqa: E402
from blockgraph.analysis.satellite import SatelliteOptions, adjust_satellite  # noqa: E402
from blockgraph.errors import InvalidInputError, UnderconstrainedError  # noqa: E402
from blockgraph.factors.bias import BiasModel  # noqa: E402
from blockgraph.factors.robust import RobustLoss  # noqa: E402
from blockgraph.graphs.observations import PointRole  # noqa: E402
from blockgraph.graphs.satellite_block import SatelliteBlock  # noqa: E402
from blockgraph.simulation.satellite import (  # noqa: E402
    Kompsat3aSpec,
    ObservationSpec,
    simulate_kompsat3a_block,
)
from blockgraph.simulation.satellite import SatelliteBlock as SimulatedBlock  # noqa: E402

F64 = NDArray[np.float64]
RESULTS = Path(__file__).resolve().parent / "results"
CATEGORIES = ("row", "column", "diagonal", "spread", "other")
_POINT_FIELDS = ("ids", "roles", "lon_deg", "lat_deg", "h_m", "surveyed_lon_deg", "surveyed_lat_deg",
                 "surveyed_h_m", "sigma_xy_m", "sigma_h_m")  # fmt: skip


@dataclass(frozen=True)
class ZoneBlock:
    """Everything :func:`run_subset` needs, immutable: the block, the zone GCPs and the check truth.

    ``zone_gcps[z]``: GCP ids of zone ``z`` (0..8); ``check_ids``: the fixed check set;
    ``check_obs_*``: the check observations (image, true lon/lat/h, true col/row), for the truth
    error; ``options``: the adjustment options (``gcp_ids`` is set per subset).
    """

    block: SatelliteBlock
    zone_gcps: tuple[tuple[str, ...], ...]
    check_ids: frozenset[str]
    check_obs_image: tuple[str, ...]
    check_true_lonlath: F64
    check_true_uv_px: F64
    options: SatelliteOptions


def zone_of(col: F64, row: F64, width: float, height: float) -> NDArray[np.int64]:
    """Zone index ``3 * grid_row + grid_col`` of image points (internal pixel convention)."""
    gc = np.clip(((np.asarray(col) + 0.5) * 3 / width).astype(int), 0, 2)
    gr = np.clip(((np.asarray(row) + 0.5) * 3 / height).astype(int), 0, 2)
    return 3 * gr + gc


def category(zones: Sequence[int]) -> str:
    """Pattern of a 3-zone subset (see the module docstring); ``""`` for other sizes."""
    if len(zones) != 3:
        return ""
    rc = [(z // 3, z % 3) for z in zones]
    rows, cols = {r for r, _ in rc}, {c for _, c in rc}
    if len(rows) == 1:
        return "row"
    if len(cols) == 1:
        return "column"
    if set(zones) in ({0, 4, 8}, {2, 4, 6}):
        return "diagonal"
    (r0, c0), (r1, c1), (r2, c2) = rc
    area = abs((r1 - r0) * (c2 - c0) - (r2 - r0) * (c1 - c0)) / 2
    return "spread" if area >= 2 else "other"


def zone_blocks(sim: SimulatedBlock, per_zone: int, seed: int, draws: int = 1, robust: RobustLoss = RobustLoss.L2) -> list[ZoneBlock]:  # fmt: skip
    """``draws`` random GCP selections (``per_zone`` per zone each) sharing ONE SatelliteBlock.

    The block holds the GCPs of all draws and the check points only (pool GCPs that no draw uses
    would be scored as extra check points in every run, for nothing).
    """
    if len(sim.scenes) != 1:
        raise InvalidInputError("the GCP-distribution experiment needs a single-scene block")
    o, pts = sim.observations, sim.points
    e = sim.scenes[0].rpc.extent()
    zk = zone_of(o.col_px, o.row_px, e.width_px, e.height_px)
    gcp_obs = np.flatnonzero(pts.roles[o.point_index] == PointRole.GCP.value)
    rng = np.random.default_rng(seed)
    selections: list[tuple[tuple[str, ...], ...]] = []
    for _ in range(draws):
        zones: list[tuple[str, ...]] = []
        for z in range(9):
            cand = np.unique(o.point_index[gcp_obs[zk[gcp_obs] == z]])
            if cand.size < per_zone:
                raise InvalidInputError(
                    f"zone {z} holds {cand.size} GCPs, fewer than --per-zone {per_zone}: raise n_gcp"
                )
            pick = np.sort(rng.choice(cand, per_zone, replace=False))
            zones.append(tuple(pts.ids[pick].tolist()))
        selections.append(tuple(zones))
    used = {p for sel in selections for z in sel for p in z}
    used |= set(pts.ids[pts.roles == PointRole.CHECK.value].tolist())
    keep_pt = np.array([p in used for p in pts.ids], dtype=bool)
    sub_o = o.select(keep_pt[o.point_index])
    remap = np.cumsum(keep_pt) - 1
    sub_o = replace(sub_o, point_index=remap[sub_o.point_index])
    sub_p = type(pts)(*[getattr(pts, f)[keep_pt] for f in _POINT_FIELDS])
    block = SatelliteBlock(sim.rpcs, sub_p.delivered(), sub_o.delivered(sim.image_names, sub_p.ids))
    chk = np.flatnonzero(pts.roles[o.point_index] == PointRole.CHECK.value)
    j = o.point_index[chk]
    first = ZoneBlock(
        block=block,
        zone_gcps=selections[0],
        check_ids=frozenset(pts.ids[pts.roles == PointRole.CHECK.value].tolist()),
        check_obs_image=tuple(np.asarray(sim.image_names, dtype=object)[o.image_index[chk]]),
        check_true_lonlath=np.column_stack([pts.lon_deg[j], pts.lat_deg[j], pts.h_m[j]]),
        check_true_uv_px=np.column_stack([o.col_true_px[chk], o.row_true_px[chk]]),
        # An experiment measures every subset, however ill-conditioned: no sigma cut-off.
        options=SatelliteOptions(bias=BiasModel.AFFINE, robust=robust, max_bias_sigma_px=None),
    )
    return [replace(first, zone_gcps=sel) for sel in selections]


def _rms(a: F64) -> float:
    a = a[np.isfinite(a)]
    return float(np.sqrt(np.mean(a**2))) if a.size else float("nan")


def run_subset(zb: ZoneBlock, zones: Sequence[int]) -> dict[str, Any]:
    """Adjust with the GCPs of ``zones`` and score the fixed check set. Pure: no state is kept."""
    zones = tuple(sorted(int(z) for z in zones))
    ids = tuple(p for z in zones for p in zb.zone_gcps[z])
    base = {"zones": list(zones), "n_zones": len(zones), "n_gcps": len(ids), "category": category(zones)}  # fmt: skip
    t0 = time.perf_counter()
    try:
        adj = adjust_satellite(zb.block, replace(zb.options, gcp_ids=ids), write_back_rpcs=False)
    except UnderconstrainedError as exc:
        return base | {"status": "under-determined", "free": list(exc.free)[:12], "time_s": time.perf_counter() - t0}  # fmt: skip
    e = adj.errors
    om = np.array([p in zb.check_ids for p in e.obs_point], dtype=bool)
    pm = np.array([p in zb.check_ids for p in e.point_ids], dtype=bool)
    radial = np.hypot(e.dcol_px[om], e.drow_px[om])
    truth = np.empty(len(zb.check_obs_image))
    img = np.array(zb.check_obs_image, dtype=object)
    for name in dict.fromkeys(zb.check_obs_image):
        m = img == name
        c, r = adj.models[name].image_from_ground(*zb.check_true_lonlath[m].T)
        truth[m] = np.hypot(c - zb.check_true_uv_px[m, 0], r - zb.check_true_uv_px[m, 1])
    r = adj.result
    return base | {
        "status": "ok",
        "termination": r.termination.value,
        "iterations": r.iterations,
        "rmse_col_px": _rms(e.dcol_px[om]),
        "rmse_row_px": _rms(e.drow_px[om]),
        "rmse_px": _rms(radial),
        "max_px": float(np.nanmax(radial)),
        "rmse_plane_m": _rms(np.hypot(e.dx_m[pm], e.dy_m[pm])),
        "truth_rmse_px": _rms(truth),
        "truth_max_px": float(np.nanmax(truth)),
        "max_bias_sigma_px": float(np.nanmax(np.concatenate([b.sigmas for b in r.bias]))),
        "gcp_rmse_px": adj.gcps.rmse_px,
        "solve_s": adj.timing["solve_s"],
        "time_s": time.perf_counter() - t0,
    }


def all_subsets(sizes: Iterable[int] = range(1, 10)) -> list[tuple[int, ...]]:
    """Non-empty subsets of the 9 zones with the given sizes (all sizes: 511 subsets)."""
    return [c for k in sizes for c in itertools.combinations(range(9), k)]


# ------------------------------------------------------------------------------ experiment
@dataclass(frozen=True)
class Config:
    spec: Kompsat3aSpec
    seed: int
    per_zone: int = 3
    draws: int = 3
    sizes: tuple[int, ...] = tuple(range(1, 10))

    @classmethod
    def full(cls, seed: int = 3, per_zone: int = 3, draws: int = 3) -> Config:
        obs = ObservationSpec(n_gcp=270, n_check=100, n_tie=0, sigma_px=0.3)
        return cls(Kompsat3aSpec(observations=obs), seed, per_zone, draws)

    @classmethod
    def quick(cls, seed: int = 3, per_zone: int = 3, draws: int = 1) -> Config:
        """Fewer points, coarse terrain, subsets of 1, 3 and 9 zones (94 runs per draw)."""
        obs = ObservationSpec(n_gcp=90, n_check=40, n_tie=0, sigma_px=0.3)
        spec = Kompsat3aSpec(terrain_spacing_m=120.0, observations=obs)
        return cls(spec, seed, per_zone, draws, (1, 3, 9))


def summarise(runs: list[dict[str, Any]], key: str, group: str) -> dict[str, dict[str, float]]:
    out: dict[str, dict[str, float]] = {}
    for g in dict.fromkeys(r[group] for r in runs if r[group] != ""):
        v = np.array([r[key] for r in runs if r[group] == g and r["status"] == "ok"], dtype=float)
        n_bad = sum(1 for r in runs if r[group] == g and r["status"] != "ok")
        out[str(g)] = {
            "subsets": int(v.size + n_bad),
            "under_determined": n_bad,
            "median": float(np.median(v)) if v.size else float("nan"),
            "mean": float(np.mean(v)) if v.size else float("nan"),
            "p10": float(np.percentile(v, 10)) if v.size else float("nan"),
            "p90": float(np.percentile(v, 90)) if v.size else float("nan"),
            "min": float(v.min()) if v.size else float("nan"),
            "max": float(v.max()) if v.size else float("nan"),
        }
    return out


def run_experiment(cfg: Config) -> dict[str, Any]:
    m0 = machine()
    t_all = time.perf_counter()
    t0 = time.perf_counter()
    sim = simulate_kompsat3a_block(cfg.spec, seed=cfg.seed)
    t_sim = time.perf_counter() - t0
    zbs = zone_blocks(sim, cfg.per_zone, cfg.seed, cfg.draws)
    subsets = all_subsets(cfg.sizes)
    t0 = time.perf_counter()
    runs = [run_subset(zb, z) | {"draw": d} for d, zb in enumerate(zbs) for z in subsets]
    t_sweep = time.perf_counter() - t0
    three = [r for r in runs if r["n_zones"] == 3]
    bias = np.hypot(sim.rpc_bias_col_px, sim.rpc_bias_row_px)
    s = sim.scenes[0]
    res = {
        "experiment": "gcp_distribution",
        "seed": cfg.seed,
        "spec": {
            "image_px": [cfg.spec.n_cols, cfg.spec.n_rows],
            "gsd_m": 0.55,
            "n_gcp_pool": cfg.spec.observations.n_gcp,
            "n_check": len(zbs[0].check_ids),
            "per_zone": cfg.per_zone,
            "draws": cfg.draws,
            "sigma_px": cfg.spec.observations.sigma_px,
            "gcp_sigma_xy_m": cfg.spec.observations.gcp_sigma_xy_m,
            "gcp_sigma_h_m": cfg.spec.observations.gcp_sigma_h_m,
            "bias_model": "affine",
            "robust": "none (plain least squares)",
            "sizes": list(cfg.sizes),
        },
        "simulated_rpc_bias_px": {
            "rms": float(np.sqrt(np.mean(bias**2))),
            "max": float(bias.max()),
            "affine_col_px": s.bias_affine_col_px.tolist(),
            "affine_row_px": s.bias_affine_row_px.tolist(),
            "affine_residual_px": s.bias_affine_residual_px,
        },
        "zone_gcps": [[list(z) for z in zb.zone_gcps] for zb in zbs],
        "by_zone_count": {
            k: summarise(runs, k, "n_zones") for k in ("rmse_px", "max_px", "truth_rmse_px")
        },
        "three_zone": {
            k: summarise(three, k, "category") for k in ("rmse_px", "max_px", "truth_rmse_px")
        },
        "three_zone_by_draw": [
            summarise([r for r in three if r["draw"] == d], "truth_rmse_px", "category")
            for d in range(cfg.draws)
        ],
        "runs": runs,
        "timing_s": {
            "simulate": t_sim,
            "sweep": t_sweep,
            "runs": len(runs),
            "runs_per_s": len(runs) / t_sweep,
            "solve_s_total": float(sum(r.get("solve_s", 0.0) for r in runs)),
            "total": time.perf_counter() - t_all,
        },
        "machine": m0 | {"load_avg_1_5_15_end": [round(x, 2) for x in os.getloadavg()]},
    }
    return res


# ------------------------------------------------------------------------------ output
def _f(v: float, nd: int = 2) -> str:
    return f"{v:.{nd}f}" if np.isfinite(v) else "–"


def _load(machine: dict[str, Any]) -> str:
    if "load_avg_1_5_15_start" not in machine:
        return ""
    a, b = machine["load_avg_1_5_15_start"][0], machine["load_avg_1_5_15_end"][0]
    return f"; 1-min load average {a:.2f} at the start, {b:.2f} at the end"


def markdown(res: dict[str, Any]) -> str:
    s, b = res["spec"], res["simulated_rpc_bias_px"]
    lines = [
        f"Simulated Kompsat-3A-like scene, seed {res['seed']}: {s['image_px'][0]} × {s['image_px'][1]} px, "
        f"{s['per_zone']} GCPs per zone (3 × 3 zones; {s['draws']} random GCP draws × {len(res['runs']) // s['draws']} zone subsets), {s['n_check']} independent check points, image "
        f"noise {s['sigma_px']} px, survey noise {s['gcp_sigma_xy_m']} m / {s['gcp_sigma_h_m']} m "
        f"(≈ {s['gcp_sigma_xy_m'] / s['gsd_m']:.1f} px per axis at 0.55 m GSD); simulated RPC bias "
        f"RMS {b['rms']:.1f} px (max {b['max']:.1f}), affine to {b['affine_residual_px']:.3f} px. "
        "Affine bias, least squares. Check RMSE = measured − adjusted projection of the surveyed "
        "point (radial, px); truth = adjusted model vs true geometry (px).",
        "",
        "| zones | runs (subsets × draws) | check RMSE median (px) | p10–p90 | worst | max error median (px) | worst max | truth RMSE median (px) | worst truth | under-determined |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    bz = res["by_zone_count"]
    for k in bz["rmse_px"]:
        a, m, t = bz["rmse_px"][k], bz["max_px"][k], bz["truth_rmse_px"][k]
        lines.append(
            f"| {k} | {a['subsets']} | {_f(a['median'])} | {_f(a['p10'])}–{_f(a['p90'])} | {_f(a['max'])} | "
            f"{_f(m['median'])} | {_f(m['max'])} | {_f(t['median'], 3)} | {_f(t['max'], 3)} | {a['under_determined']} |"
        )
    lines += [
        "",
        "3-zone subsets by pattern:",
        "",
        "| pattern | runs | check RMSE mean (px) | min–max | max error mean (px) | truth RMSE mean (px) | truth min–max |",
        "|---|---|---|---|---|---|---|",
    ]
    tz = res["three_zone"]
    for cat in CATEGORIES:
        if cat not in tz["rmse_px"]:
            continue
        a, m, t = tz["rmse_px"][cat], tz["max_px"][cat], tz["truth_rmse_px"][cat]
        lines.append(
            f"| {cat} | {a['subsets']} | {_f(a['mean'])} | {_f(a['min'])}–{_f(a['max'])} | {_f(m['mean'])} | "
            f"{_f(t['mean'], 3)} | {_f(t['min'], 3)}–{_f(t['max'], 3)} |"
        )
    if len(res["three_zone_by_draw"]) > 1:
        draws = res["three_zone_by_draw"]
        lines += [
            "",
            "3-zone truth RMSE mean (px) per GCP draw (the same zones, other GCPs in them):",
            "",
            "| pattern | " + " | ".join(f"draw {d}" for d in range(len(draws))) + " |",
            "|---|" + "---|" * len(draws),
        ]
        for cat in CATEGORIES:
            if cat in draws[0]:
                lines.append(
                    f"| {cat} | " + " | ".join(_f(d[cat]["mean"], 2) for d in draws) + " |"
                )
    t = res["timing_s"]
    lines += [
        "",
        f"Timing: {t['runs']} subsets in {t['sweep']:.1f} s ({t['runs_per_s']:.2f} runs/s; "
        f"solver {t['solve_s_total']:.1f} s of it, the rest is building each subset's problem, "
        f"adjust_satellite's accuracy evaluation and the truth scoring), simulation "
        f"{t['simulate']:.1f} s, total {t['total']:.1f} s, one process on "
        f"{res['machine'].get('cores', res['machine'].get('cpus'))} cores "
        f"({res['machine']['platform']}){_load(res['machine'])}.",
    ]
    return "\n".join(lines) + "\n"


def plot(res: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs = [r for r in res["runs"] if r["status"] == "ok"]
    ks = sorted({r["n_zones"] for r in runs})
    fig, axes = plt.subplots(1, 3, figsize=(16, 4.8))
    for ax, key, label in (
        (axes[0], "rmse_px", "check RMSE (px)"),
        (axes[1], "max_px", "check max error (px)"),
    ):
        data = [[r[key] for r in runs if r["n_zones"] == k] for k in ks]
        ax.boxplot(data, positions=ks, widths=0.6, showfliers=True, flierprops={"markersize": 3})
        truth = [np.median([r["truth_rmse_px"] for r in runs if r["n_zones"] == k]) for k in ks]
        if key == "rmse_px":
            ax.plot(ks, truth, "o-", color="tab:green", ms=4, label="truth RMSE (median)")
            ax.axhline(1.0, color="k", lw=0.8, ls="--", label="1 px")
            ax.legend(fontsize=8)
        ax.set_yscale("log")
        ax.set_xlabel("number of zones with GCPs")
        ax.set_ylabel(label)
        ax.grid(True, axis="y", alpha=0.3)
    three = [r for r in runs if r["n_zones"] == 3]
    cats = [c for c in CATEGORIES if any(r["category"] == c for r in three)]
    ax = axes[2]
    data = [[r["rmse_px"] for r in three if r["category"] == c] for c in cats]
    ax.boxplot(data, widths=0.6, showfliers=False)
    for i, (c, d) in enumerate(zip(cats, data, strict=True), start=1):
        jit = np.full(len(d), i) + np.linspace(-0.15, 0.15, len(d))
        ax.plot(jit, d, ".", color="tab:red", ms=4, label="check RMSE" if i == 1 else None)
        t = [r["truth_rmse_px"] for r in three if r["category"] == c]
        ax.plot(jit, t, "x", color="tab:green", ms=4, label="truth RMSE" if i == 1 else None)
    ax.legend(fontsize=8)
    ax.set_xticks(range(1, len(cats) + 1))
    ax.set_xticklabels([f"{c}\n(n={len(d)})" for c, d in zip(cats, data, strict=True)])
    ax.set_yscale("log")
    ax.set_ylabel("RMSE (px); boxes: check RMSE")
    ax.set_title("3-zone subsets by pattern")
    ax.grid(True, axis="y", alpha=0.3)
    fig.suptitle(
        f"GCP distribution, simulated Kompsat-3A scene ({res['spec']['per_zone']} GCPs per zone, affine bias)"
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def int_at_least(minimum: int) -> Any:
    """argparse type: an int >= ``minimum`` (argparse reports anything else as a usage error)."""

    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if v < minimum:
            raise argparse.ArgumentTypeError(f"must be >= {minimum}, got {v}")
        return v

    return parse


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog="Sets OPENBLAS_NUM_THREADS=1 and OMP_NUM_THREADS=1 unless already set "
                                 "(single-threaded BLAS).")  # fmt: skip
    ap.add_argument(
        "--quick", action="store_true", help="fewer points; subsets of 1, 3 and 9 zones"
    )
    ap.add_argument("--seed", type=int_at_least(0), default=3)
    ap.add_argument("--per-zone", type=int_at_least(1), default=3, help="GCPs per zone (default 3)")  # fmt: skip
    ap.add_argument(
        "--draws", type=int_at_least(1), default=None, help="random GCP draws (default 3; 1 with --quick)"
    )  # fmt: skip
    ap.add_argument("--out", type=Path, default=RESULTS, metavar="DIR",
                    help="directory for the .json/.md/.png results (default: benchmarks/results)")  # fmt: skip
    args = ap.parse_args(argv)
    make = Config.quick if args.quick else Config.full
    draws = args.draws if args.draws is not None else (1 if args.quick else 3)
    cfg = make(args.seed, args.per_zone, draws)
    try:
        print(machine_line(machine()), flush=True)
        res = run_experiment(cfg)
    except InvalidInputError as exc:  # e.g. --per-zone above what a zone holds
        ap.error(str(exc))
    res["quick"] = bool(args.quick)
    stem = "gcp_distribution_quick" if args.quick else "gcp_distribution"
    if not args.out.is_dir():
        args.out.mkdir(parents=True)
        print(f"created output directory {args.out}", file=sys.stderr)
    (args.out / f"{stem}.json").write_text(json.dumps(res, indent=1) + "\n")
    md = markdown(res)
    (args.out / f"{stem}.md").write_text(md)
    plot(res, args.out / f"{stem}.png")
    print(md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
