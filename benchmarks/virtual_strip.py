"""Virtual strips on simulated ZiYuan-3-like strips: strip scene vs virtual strip vs standard scenes.

The experiment of the virtual-strip paper (ZiYuan-3), on a simulated block with known truth
(:func:`blockgraph.simulation.satellite.simulate_zy3_block`): two adjacent descending passes of
7 and 12 triplet scenes (forward / nadir / backward), a dense pool of GCPs, independent check
points and tie points. The delivered RPC of every scene is fitted to the rigorous model perturbed by
one smooth navigation error per pass (attitude and ephemeris offsets and drifts) plus a boresight
offset per camera, so the bias of adjacent scenes of one strip is one continuous field.

Three ways of compensating the bias, all with an affine image-space bias (Grodecki & Dial):

* **strip scene**: one RPC per strip (pass × view), fitted to the whole perturbed strip model over
  its full extent (:func:`blockgraph.sensors.rpc.fit.fit_rpc`), the scene observations mapped to
  strip coordinates (``row + first_strip_row``), one affine per strip;
* **virtual strip**: the standard scenes' RPCs, one affine per strip shared by its scenes through
  the shifts derived from the RPCs (``BiasScope.VIRTUAL_STRIP``);
* **standard scenes**: one affine per scene (``BiasScope.SCENE``); also run with a weak zero-mean
  prior on the bias parameters (``--prior-sigma``, default 30 px), because with a few GCPs most
  scenes have none.

GCP sets (per pass, chosen from the pool in ground space near targets on the pass's nadir strip,
among GCPs seen by all three cameras of the pass): ``4`` corners (3 % inset), ``8`` corners plus
edge midpoints, ``all`` the whole pool. Accuracy is always evaluated on the same independent check
points: image residuals (measured − projection of the surveyed point through the adjusted model,
px) and ground errors (forward intersection through the adjusted models − surveyed, X east, Y
north, H up, m), as in :mod:`blockgraph.analysis.accuracy`; plus the truth error (adjusted model at
the TRUE point − TRUE image position), which contains neither image nor survey noise.

Run: ``python benchmarks/virtual_strip.py [--quick] [--seed N] [--replicate N ...] [--prior-sigma PX]
[--out DIR]``; writes ``benchmarks/results/virtual_strip{,_quick}.{json,md,png}`` and prints the
table. Non-default ``--seed`` / ``--replicate`` / ``--prior-sigma`` add ``_seedN_R...`` /
``_priorPX`` to the name (the committed results are only replaced by a default run).
"""

from __future__ import annotations

import os

# The reduced systems are small; OpenBLAS's thread pool only costs on a shared 2-core machine.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from dataclasses import dataclass, replace  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402
from numpy.typing import NDArray  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks._util

from benchmarks._util import machine_line, record_machine  # noqa: E402
from blockgraph.analysis.accuracy import PointErrors, point_errors  # noqa: E402
from blockgraph.analysis.satellite import (  # noqa: E402
    SatelliteAdjustment,
    SatelliteOptions,
    adjust_satellite,
)
from blockgraph.errors import UnderconstrainedError  # noqa: E402
from blockgraph.factors.bias import BiasModel  # noqa: E402
from blockgraph.graphs.observations import ImageObservations, PointRole  # noqa: E402
from blockgraph.graphs.satellite_block import BiasScope, SatelliteBlock  # noqa: E402
from blockgraph.sensors.base import ImageExtent  # noqa: E402
from blockgraph.sensors.rpc.fit import fit_rpc  # noqa: E402
from blockgraph.simulation.satellite import (  # noqa: E402
    ObservationSpec,
    SatelliteView,
    Zy3BlockSpec,
    simulate_zy3_block,
)
from blockgraph.simulation.satellite import SatelliteBlock as SimulatedBlock  # noqa: E402

F64 = NDArray[np.float64]
RESULTS = Path(__file__).resolve().parent / "results"

#: GCP target positions on a pass's nadir strip, as fractions (u across, v along) of its extent.
CORNERS = ((0.03, 0.03), (0.97, 0.03), (0.03, 0.97), (0.97, 0.97))
EDGES = ((0.5, 0.03), (0.5, 0.97), (0.03, 0.5), (0.97, 0.5))
PATTERNS: dict[str, tuple[tuple[float, float], ...] | None] = {
    "4": CORNERS,
    "8": CORNERS + EDGES,
    "all": None,
}
CASES = (
    "strip scene",
    "virtual strip",
    "standard scenes",
    "standard scenes + prior",
    "strip scene, no ties",
    "virtual strip, no ties",
    "standard scenes, no ties",
)


@dataclass(frozen=True)
class Config:
    """Size of the experiment (``full`` for the committed run, ``quick`` for a smoke run)."""

    spec: Zy3BlockSpec
    seed: int
    prior_sigma_px: float = 30.0
    strip_fit_n_xy: tuple[int, int] = (11, 41)

    @classmethod
    def full(cls, seed: int = 1) -> Config:
        obs = ObservationSpec(n_gcp=4000, n_check=300, n_tie=4000, sigma_px=0.3)
        return cls(Zy3BlockSpec(scenes_per_pass=(7, 12), observations=obs), seed)

    @classmethod
    def quick(cls, seed: int = 1) -> Config:
        """Two short passes (2 and 3 scenes), two cameras, coarse terrain: seconds, same ordering."""
        obs = ObservationSpec(n_gcp=400, n_check=120, n_tie=600, sigma_px=0.3)
        spec = Zy3BlockSpec(
            scenes_per_pass=(2, 3),
            views=(SatelliteView.FORWARD, SatelliteView.NADIR),
            terrain_spacing_m=400.0,
            observations=obs,
        )
        return cls(spec, seed, strip_fit_n_xy=(11, 15))


# ------------------------------------------------------------------------------ blocks
@dataclass(frozen=True)
class Prepared:
    """One adjustment input with the truth needed to score it.

    ``true_col_px, true_row_px (K,)``: true image position of each of ``block.observations``
    (in that block's image coordinates); ``raw``: check-point errors of the unadjusted RPCs.
    """

    block: SatelliteBlock
    true_col_px: F64
    true_row_px: F64
    raw: PointErrors
    info: dict[str, Any]


def _raw_errors(block: SatelliteBlock) -> PointErrors:
    raw = {m.name: m for m in block.models}
    return point_errors(
        raw, block.points, block.observations, block.frame, roles=(PointRole.CHECK,)
    )


def without_ties(prep: Prepared) -> Prepared:
    """The same block without its tie-point observations (GCPs and check points only)."""
    b = prep.block
    roles = dict(zip(b.points.ids, b.points.roles, strict=True))
    keep = np.array([roles[p] is not PointRole.TIE for p in b.observations.point], dtype=bool)
    block = SatelliteBlock(b.models, b.points, b.observations.select(keep), b.strips)
    return Prepared(block, prep.true_col_px[keep], prep.true_row_px[keep], prep.raw, prep.info)


def scene_block(sim: SimulatedBlock) -> Prepared:
    """The standard scenes as delivered: one RPC per scene (used by virtual strip and standard scenes)."""
    o = sim.observations
    block = SatelliteBlock(
        sim.rpcs,
        sim.points.delivered(),
        o.delivered(sim.image_names, sim.points.ids),
        sim.strips,
    )
    return Prepared(
        block, o.col_true_px, o.row_true_px, _raw_errors(block), {"images": len(sim.scenes)}
    )


def strip_block(sim: SimulatedBlock, n_xy: tuple[int, int] = (11, 41)) -> Prepared:
    """Strip products: one RPC per strip fitted to the whole perturbed strip; observations in strip rows.

    The strip model is the first scene's model extended to the strip's rows (scenes are windows of
    one strip: ``split_strip``). A point seen in the overlap of two consecutive scenes gives the same
    strip pixel twice (independent noise): the first scene's observation is kept.
    """
    h_lo, h_hi = sim.terrain.height_range_m
    models, fits = [], {}
    by_strip: dict[str, list[int]] = {}
    for i, s in enumerate(sim.scenes):
        by_strip.setdefault(s.strip, []).append(i)
    t0 = time.perf_counter()
    for strip, idx in by_strip.items():
        scenes = sorted((sim.scenes[i] for i in idx), key=lambda s: s.first_strip_row)
        n_rows = scenes[-1].first_strip_row + scenes[-1].perturbed_model.n_rows
        perturbed = replace(scenes[0].perturbed_model, n_rows=n_rows, name=strip)
        e = perturbed.extent()
        ext = ImageExtent(e.col_min, e.col_max, e.row_min, e.row_max, h_lo - 200.0, h_hi + 200.0)
        fit = fit_rpc(perturbed, extent=ext, n_xy=n_xy, n_h=5, name=strip)
        models.append(fit.rpc)
        fits[strip] = {
            "rows": n_rows,
            "cols": perturbed.n_cols,
            "scenes": len(scenes),
            "fit_max_px": fit.fit_max_px,
            "check_max_px": fit.check_max_px,
        }
    fit_s = time.perf_counter() - t0
    o = sim.observations
    strip_of = np.array([s.strip for s in sim.scenes], dtype=object)[o.image_index]
    offset = np.array([s.first_strip_row for s in sim.scenes], dtype=float)[o.image_index]
    seen: set[tuple[str, int]] = set()
    keep = np.zeros(o.size, dtype=bool)
    for k in np.lexsort((offset, o.point_index)):  # per point, earliest scene first
        key = (strip_of[k], int(o.point_index[k]))
        if key not in seen:
            seen.add(key)
            keep[k] = True
    k = np.flatnonzero(keep)
    obs = ImageObservations(
        tuple(strip_of[k].tolist()),
        tuple(sim.points.ids[o.point_index[k]].tolist()),
        o.col_px[k],
        o.row_px[k] + offset[k],
        o.sigma_px[k],
    )
    block = SatelliteBlock(tuple(models), sim.points.delivered(), obs, None)
    info = {
        "images": len(models),
        "fit_s": fit_s,
        "strips": fits,
        "overlap_duplicates_dropped": int(o.size - k.size),
    }
    return Prepared(block, o.col_true_px[k], o.row_true_px[k] + offset[k], _raw_errors(block), info)


def pick_gcps(sim: SimulatedBlock, pattern: str) -> tuple[tuple[str, ...], list[dict[str, Any]]]:
    """GCP ids of a pattern (per pass; see the module docstring) and where each was found."""
    pts = sim.points
    gcp = np.flatnonzero(pts.roles == PointRole.GCP.value)
    targets = PATTERNS[pattern]
    if targets is None:
        return tuple(pts.ids[gcp].tolist()), []
    from blockgraph.frames.geodesy import LocalFrame

    frame = LocalFrame(float(np.mean(pts.lon_deg)), float(np.mean(pts.lat_deg)), 0.0)
    en = frame.enu_from_geodetic(pts.lon_deg[gcp], pts.lat_deg[gcp], pts.h_m[gcp])[:, :2]
    o = sim.observations
    strip_of = np.array([s.strip for s in sim.scenes], dtype=object)
    chosen: list[str] = []
    where: list[dict[str, Any]] = []
    h_ref = float(np.mean(pts.h_m[gcp]))
    for p in sorted({s.pass_index for s in sim.scenes}):
        strips = sorted({s.strip for s in sim.scenes if s.pass_index == p})
        # GCPs seen by every camera of the pass.
        seen = np.ones(gcp.size, dtype=bool)
        for strip in strips:
            imgs = np.flatnonzero(strip_of == strip)
            in_strip = np.isin(o.point_index[np.isin(o.image_index, imgs)], gcp)
            ids_in = set(o.point_index[np.isin(o.image_index, imgs)][in_strip].tolist())
            seen &= np.array([j in ids_in for j in gcp], dtype=bool)
        nadir = sorted(
            (s for s in sim.scenes if s.pass_index == p and s.view is SatelliteView.NADIR),
            key=lambda s: s.first_strip_row,
        ) or sorted((s for s in sim.scenes if s.pass_index == p), key=lambda s: s.first_strip_row)
        n_rows = nadir[-1].first_strip_row + nadir[-1].true_model.n_rows
        model = replace(nadir[0].true_model, n_rows=n_rows)
        e = model.extent()
        for u, v in targets:
            c = e.col_min + u * (e.col_max - e.col_min)
            r = e.row_min + v * (e.row_max - e.row_min)
            lon, lat = model.ground_from_image(np.array([c]), np.array([r]), h_ref)
            t = frame.enu_from_geodetic(lon, lat, np.array([h_ref]))[0, :2]
            d = np.hypot(*(en - t).T)
            d[~seen] = np.inf
            d[np.isin(pts.ids[gcp], chosen)] = np.inf
            q = int(np.argmin(d))
            chosen.append(str(pts.ids[gcp[q]]))
            where.append({"pass": p, "u": u, "v": v, "id": chosen[-1], "distance_m": float(d[q])})
    return tuple(chosen), where


def strip_shift_check(sim: SimulatedBlock, block: SatelliteBlock) -> dict[str, Any]:
    """Shifts derived from the RPCs (virtual strip) vs the true ones (``(0, first_strip_row)``)."""
    true = {s.name: (0.0, float(s.first_strip_row)) for s in sim.scenes}
    err, dev = [], []
    for st in block.strip_shifts():
        for name, sh in zip(st.images, st.shift_px, strict=True):
            err.append(float(np.hypot(sh[0] - true[name][0], sh[1] - true[name][1])))
        dev += [p.max_dev_px for p in st.pairs]
    return {
        "strips": len(block.strip_shifts()),
        "max_error_vs_truth_px": max(err),
        "rms_error_vs_truth_px": float(np.sqrt(np.mean(np.square(err)))),
        "max_pair_grid_deviation_px": max(dev) if dev else 0.0,
    }


# ------------------------------------------------------------------------------ scoring
def _rms(a: F64) -> float:
    a = a[np.isfinite(a)]
    return float(np.sqrt(np.mean(a**2))) if a.size else float("nan")


def check_summary(errors: PointErrors, check_ids: set[str]) -> dict[str, float]:
    """RMSEs of the fixed check set (same definitions as :func:`blockgraph.analysis.accuracy.summarise`)."""
    om = np.array([p in check_ids for p in errors.obs_point], dtype=bool)
    pm = np.array([p in check_ids for p in errors.point_ids], dtype=bool)
    dc, dr = errors.dcol_px[om], errors.drow_px[om]
    dx, dy, dh = errors.dx_m[pm], errors.dy_m[pm], errors.dh_m[pm]
    radial = np.hypot(dc, dr)
    plane = np.hypot(dx, dy)
    return {
        "points": int(pm.sum()),
        "observations": int(om.sum()),
        "rmse_col_px": _rms(dc),
        "rmse_row_px": _rms(dr),
        "rmse_px": _rms(radial),
        "max_px": float(np.nanmax(radial)),
        "rmse_x_m": _rms(dx),
        "rmse_y_m": _rms(dy),
        "rmse_plane_m": _rms(plane),
        "rmse_h_m": _rms(dh),
        "max_plane_m": float(np.nanmax(plane)),
        "max_h_m": float(np.nanmax(np.abs(dh))),
    }


def truth_error(adj: SatelliteAdjustment, prep: Prepared, sim: SimulatedBlock, check_ids: set[str]) -> dict[str, float]:  # fmt: skip
    """Adjusted model at the TRUE check point − TRUE image position (no image or survey noise)."""
    o = prep.block.observations
    sel = np.array([p in check_ids for p in o.point], dtype=bool)
    j = sim.points.delivered().index_of([o.point[k] for k in np.flatnonzero(sel)])
    img = np.array(o.image, dtype=object)[sel]
    err = np.full(sel.sum(), np.nan)
    tc, tr = prep.true_col_px[sel], prep.true_row_px[sel]
    for name in dict.fromkeys(img.tolist()):
        m = img == name
        c, r = adj.models[name].image_from_ground(
            sim.points.lon_deg[j[m]], sim.points.lat_deg[j[m]], sim.points.h_m[j[m]]
        )
        err[m] = np.hypot(c - tc[m], r - tr[m])
    return {"truth_rmse_px": _rms(err), "truth_max_px": float(np.nanmax(err))}


def run_case(prep: Prepared, sim: SimulatedBlock, scope: BiasScope, gcp_ids: tuple[str, ...], check_ids: set[str],
             prior_sigma_px: float | None = None) -> dict[str, Any]:  # fmt: skip
    """One adjustment (affine bias, Tukey schedule) scored on the fixed check set."""
    opts = SatelliteOptions(
        bias=BiasModel.AFFINE, scope=scope, gcp_ids=gcp_ids, bias_prior_sigma_px=prior_sigma_px
    )
    t0 = time.perf_counter()
    try:
        adj = adjust_satellite(prep.block, opts, write_back_rpcs=False)
    except UnderconstrainedError as exc:
        free = list(getattr(exc, "free", []) or [])
        return {
            "status": "under-determined",
            "message": str(exc)[:400],
            "free_parameters": free[:40],
            "n_free": len(free),
            "time_s": time.perf_counter() - t0,
        }
    r = adj.result
    sig = np.concatenate([b.sigmas for b in r.bias])
    out: dict[str, Any] = {
        "status": "ok",
        "termination": r.termination.value,
        "iterations": r.iterations,
        "stages": [(s.loss.value, s.termination.value, s.iterations) for s in r.stages],
        "sigma0": float(np.sqrt(r.sigma0_squared)),
        "n_gcps": len(adj.info.gcp_ids),
        "bias_groups": len(r.bias),
        "max_bias_sigma_px": float(np.nanmax(sig)),
        "gcp_rmse_px": adj.gcps.rmse_px,
        "time_s": time.perf_counter() - t0,
        "solve_s": adj.timing["solve_s"],
    }
    out.update(check_summary(adj.errors, check_ids))
    out.update(truth_error(adj, prep, sim, check_ids))
    return out


# ------------------------------------------------------------------------------ experiment
def run_experiment(cfg: Config, patterns: tuple[str, ...] = ("4", "8", "all"), cases: tuple[str, ...] = CASES) -> dict[str, Any]:  # fmt: skip
    """Simulate, build the two blocks, run every case × GCP pattern; JSON-ready results."""
    t_all = time.perf_counter()
    t0 = time.perf_counter()
    sim = simulate_zy3_block(cfg.spec, seed=cfg.seed)
    t_sim = time.perf_counter() - t0
    t0 = time.perf_counter()
    scenes = scene_block(sim)
    _ = scenes.block.intersection
    strips = strip_block(sim, cfg.strip_fit_n_xy)
    _ = strips.block.intersection
    scenes_nt, strips_nt = without_ties(scenes), without_ties(strips)
    t_blocks = time.perf_counter() - t0
    check_ids = set(sim.points.ids[sim.points.roles == PointRole.CHECK.value].tolist())
    bias = np.hypot(sim.rpc_bias_col_px, sim.rpc_bias_row_px)
    runs: list[dict[str, Any]] = []
    raw = {
        "strip scene": check_summary(strips.raw, check_ids),
        "scenes": check_summary(scenes.raw, check_ids),
    }
    for pattern in patterns:
        ids, where = pick_gcps(sim, pattern)
        for case in cases:
            prep, scope, prior = {
                "strip scene": (strips, BiasScope.SCENE, None),
                "virtual strip": (scenes, BiasScope.VIRTUAL_STRIP, None),
                "standard scenes": (scenes, BiasScope.SCENE, None),
                "standard scenes + prior": (scenes, BiasScope.SCENE, cfg.prior_sigma_px),
                "strip scene, no ties": (strips_nt, BiasScope.SCENE, None),
                "virtual strip, no ties": (scenes_nt, BiasScope.VIRTUAL_STRIP, None),
                "standard scenes, no ties": (scenes_nt, BiasScope.SCENE, None),
            }[case]
            res = run_case(prep, sim, scope, ids, check_ids, prior)
            res.update({"case": case, "gcps": pattern, "n_gcp_ids": len(ids)})
            if where:
                res["gcp_placement"] = where
            runs.append(res)
            print(_row(res), flush=True)
    return {
        "experiment": "virtual_strip",
        "seed": cfg.seed,
        "spec": {
            "scenes_per_pass": list(cfg.spec.scenes_per_pass),
            "views": [v.value for v in cfg.spec.views],
            "scene_rows": cfg.spec.scene_rows,
            "nadir_cols": cfg.spec.nadir_cols,
            "nadir_gsd_m": cfg.spec.nadir_gsd_m,
            "overlap_rows": cfg.spec.overlap_rows,
            "n_gcp_pool": cfg.spec.observations.n_gcp,
            "n_check": cfg.spec.observations.n_check,
            "n_tie": cfg.spec.observations.n_tie,
            "sigma_px": cfg.spec.observations.sigma_px,
            "gcp_sigma_xy_m": cfg.spec.observations.gcp_sigma_xy_m,
            "gcp_sigma_h_m": cfg.spec.observations.gcp_sigma_h_m,
            "prior_sigma_px": cfg.prior_sigma_px,
            "bias_model": "affine",
            "robust": "tukey (L2 -> Huber -> Tukey schedule)",
        },
        "simulated_rpc_bias_px": {
            "rms": float(np.sqrt(np.mean(bias**2))),
            "max": float(bias.max()),
        },
        "scene_block": scenes.info | {"strip_shifts": strip_shift_check(sim, scenes.block)},
        "strip_block": strips.info,
        "unadjusted_checks": raw,
        "runs": runs,
        "timing_s": {
            "simulate": t_sim,
            "blocks": t_blocks,
            "runs": float(sum(r["time_s"] for r in runs)),
            "total": time.perf_counter() - t_all,
        },
    }


# ------------------------------------------------------------------------------ output
def _fmt(v: Any, nd: int = 2) -> str:
    return f"{v:.{nd}f}" if isinstance(v, float) and np.isfinite(v) else "–"


def _row(r: dict[str, Any]) -> str:
    head = f"{r['case']:24s} {r['gcps']:>4s}"
    if r["status"] != "ok":
        return f"{head}  under-determined ({r['n_free']} free parameters)"
    return (
        f"{head} {r['n_gcps']:5d} {_fmt(r['rmse_x_m'])!s:>7} {_fmt(r['rmse_y_m'])!s:>7} {_fmt(r['rmse_plane_m'])!s:>7} "
        f"{_fmt(r['rmse_h_m'])!s:>7} {_fmt(r['rmse_px'], 3)!s:>7} {_fmt(r['max_px'])!s:>7} {_fmt(r['truth_rmse_px'], 3)!s:>7} "
        f"{_fmt(r['max_bias_sigma_px'], 3)!s:>8} {r['termination']:>6s} {r['time_s']:6.1f}"
    )


HEADER = (
    f"{'case':24s} {'GCPs':>4s} {'n':>5s} {'X m':>7s} {'Y m':>7s} {'plane':>7s} {'H m':>7s} {'px':>7s} "
    f"{'max px':>7s} {'truth':>7s} {'σbias':>8s} {'term':>6s} {'s':>6s}"
)


def markdown(res: dict[str, Any]) -> str:
    s = res["spec"]
    lines = [
        f"Simulated ZY-3-like block, seed {res['seed']}: passes of {s['scenes_per_pass']} scenes × "
        f"{len(s['views'])} cameras, GCP pool {s['n_gcp_pool']}, {s['n_check']} independent check "
        f"points, {s['n_tie']} tie points, image noise {s['sigma_px']} px, survey noise "
        f"{s['gcp_sigma_xy_m']} m / {s['gcp_sigma_h_m']} m; simulated RPC bias RMS "
        f"{res['simulated_rpc_bias_px']['rms']:.1f} px (max {res['simulated_rpc_bias_px']['max']:.1f}). "
        "GCP counts are per pass (two passes); check-point RMSEs on the fixed check set: "
        "X/Y/plane/H from forward intersection (m), px = image residual (radial), truth = adjusted "
        "model vs true geometry at the check points (px), σbias = largest posterior sigma of a bias "
        "parameter (px).",
        "",
        "| case | GCPs/pass | GCPs | X (m) | Y (m) | plane (m) | H (m) | RMSE (px) | max (px) | truth RMSE (px) | max σbias (px) | termination |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, raw in res["unadjusted_checks"].items():
        lines.append(
            f"| no adjustment ({name} RPCs) | – | 0 | {_fmt(raw['rmse_x_m'])} | {_fmt(raw['rmse_y_m'])} | "
            f"{_fmt(raw['rmse_plane_m'])} | {_fmt(raw['rmse_h_m'])} | {_fmt(raw['rmse_px'], 3)} | {_fmt(raw['max_px'])} | – | – | – |"
        )
    for r in res["runs"]:
        per_pass = {"4": "4 corners", "8": "8", "all": "all"}[r["gcps"]]
        if r["status"] != "ok":
            lines.append(
                f"| {r['case']} | {per_pass} | {r['n_gcp_ids']} | under-determined: {r['n_free']} free parameters | | | | | | | | |"
            )
            continue
        lines.append(
            f"| {r['case']} | {per_pass} | {r['n_gcps']} | {_fmt(r['rmse_x_m'])} | {_fmt(r['rmse_y_m'])} | "
            f"{_fmt(r['rmse_plane_m'])} | {_fmt(r['rmse_h_m'])} | {_fmt(r['rmse_px'], 3)} | {_fmt(r['max_px'])} | "
            f"{_fmt(r['truth_rmse_px'], 3)} | {_fmt(r['max_bias_sigma_px'], 3)} | {r['termination']} ({r['iterations']}) |"
        )
    if res.get("replicates"):
        seeds = [res["seed"]] + [r["seed"] for r in res["replicates"]]
        lines += [
            "",
            "Replication (other seeds: other terrain, perturbation, points): check RMSE (px) / height RMSE (m)",
            "",
            "| case | GCPs/pass | " + " | ".join(f"seed {k}" for k in seeds) + " |",
            "|---|---|" + "---|" * len(seeds),
        ]
        all_runs = [res["runs"]] + [r["runs"] for r in res["replicates"]]
        for i, r0 in enumerate(res["runs"]):
            cells = []
            for runs in all_runs:
                r = runs[i]
                cells.append(
                    f"{_fmt(r['rmse_px'])} / {_fmt(r['rmse_h_m'], 1)}"
                    if r["status"] == "ok"
                    else "under-determined"
                )
            lines.append(f"| {r0['case']} | {r0['gcps']} | " + " | ".join(cells) + " |")
    d = [g["distance_m"] for r in res["runs"] if r["case"] == "virtual strip" for g in r.get("gcp_placement", [])]  # fmt: skip
    if d:
        sp, dflt = res["spec"], Zy3BlockSpec()
        gsd = sp.get("nadir_gsd_m", dflt.nadir_gsd_m)
        width_km = sp.get("nadir_cols", dflt.nadir_cols) * gsd / 1e3
        lengths = [(n * (sp["scene_rows"] - sp["overlap_rows"]) + sp["overlap_rows"]) * gsd / 1e3 for n in sp["scenes_per_pass"]]  # fmt: skip
        span = f"{min(lengths):.0f}" + ("" if len(set(lengths)) == 1 else f"–{max(lengths):.0f}")
        lines += [
            "",
            f"GCP placement: the chosen pool GCPs (seen by every camera of the pass) lie {np.mean(d) / 1e3:.1f} km "
            f"on average (max {max(d) / 1e3:.1f} km) from their targets (3 % inset corners / edge midpoints of a "
            f"~{width_km:.0f} km wide, {span} km long pass).",
        ]
    sh = res["scene_block"]["strip_shifts"]
    fits = res["strip_block"]["strips"].values()
    lines += [
        "",
        f"Virtual-strip shifts derived from the scene RPCs ({sh['strips']} strips): max error vs the true "
        f"shift {sh['max_error_vs_truth_px']:.1e} px (RMS {sh['rms_error_vs_truth_px']:.1e}), max "
        f"deviation over a pair's overlap grid {sh['max_pair_grid_deviation_px']:.1e} px. Strip-scene "
        f"RPC fits: max error {max(f['check_max_px'] for f in fits):.1e} px on the check grid "
        f"(strips of up to {max(f['rows'] for f in fits)} rows).",
    ]
    t = res["timing_s"]
    lines += [
        "",
        f"Timing: simulate {t['simulate']:.1f} s, blocks (strip RPC fits, intersections) {t['blocks']:.1f} s, "
        f"{len(res['runs'])} adjustments {t['runs']:.1f} s, total {t['total']:.1f} s for seed {res['seed']}"
        + "".join(
            f"; seed {r['seed']} {r['timing_s']['total']:.1f} s" for r in res.get("replicates", [])
        )
        + ".",
    ]
    if "machine" in res:
        lines.append(machine_line(res["machine"]))
    return "\n".join(lines) + "\n"


def plot(res: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    patterns = list(dict.fromkeys(r["gcps"] for r in res["runs"]))
    cases = list(dict.fromkeys(r["case"] for r in res["runs"]))
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.6))
    width = 0.8 / len(cases)
    metrics = (
        ("rmse_px", "check RMSE (px)"),
        ("rmse_plane_m", "check plane RMSE (m)"),
        ("rmse_h_m", "check height RMSE (m)"),
    )
    for ax, (key, label) in zip(axes, metrics, strict=True):
        for ci, case in enumerate(cases):
            vals = []
            for p in patterns:
                r = next(x for x in res["runs"] if x["case"] == case and x["gcps"] == p)
                vals.append(r[key] if r["status"] == "ok" else np.nan)
            x = np.arange(len(patterns)) + (ci - (len(cases) - 1) / 2) * width
            ax.bar(x, vals, width, label=case)
            for xi, v in zip(x, vals, strict=True):
                if not np.isfinite(v):
                    ax.text(xi, 0.03, "under-determined", transform=ax.get_xaxis_transform(),
                            rotation=90, ha="center", va="bottom", fontsize=7)  # fmt: skip
        if key == "rmse_px":
            ax.axhline(1.0, color="k", lw=0.8, ls="--")
        ax.set_yscale("log")
        ax.set_xticks(np.arange(len(patterns)))
        ax.set_xticklabels(
            [{"4": "4 corners", "8": "8", "all": "all"}[p] + " / pass" for p in patterns]
        )
        ax.set_ylabel(label)
        ax.grid(True, axis="y", alpha=0.3)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=len(cases), fontsize=8)
    fig.suptitle(
        f"Virtual strip vs strip scene vs standard scenes (simulated ZY-3, passes of {res['spec']['scenes_per_pass']} scenes)"
    )
    fig.tight_layout(rect=(0, 0.07, 1, 1))
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="Sets OPENBLAS_NUM_THREADS=1 and OMP_NUM_THREADS=1 unless already set "
        "(single-threaded BLAS).",
    )
    ap.add_argument("--quick", action="store_true", help="small block (2 and 3 scenes, 2 cameras)")
    ap.add_argument("--seed", type=int, default=1, help="seed of the main table (default 1)")
    ap.add_argument(
        "--replicate",
        type=int,
        nargs="*",
        default=None,
        help="further seeds for the replication table (default 2 3; none with --quick)",
    )
    ap.add_argument(
        "--prior-sigma",
        type=float,
        default=Config.prior_sigma_px,
        metavar="PX",
        help="sigma of the weak bias prior of the 'standard scenes + prior' case "
        f"(default {Config.prior_sigma_px:g} px)",
    )
    ap.add_argument("--out", type=Path, default=RESULTS)
    args = ap.parse_args(argv)
    if not args.prior_sigma > 0:
        ap.error(f"--prior-sigma must be > 0 px, got {args.prior_sigma:g}")
    base_make = Config.quick if args.quick else Config.full

    def make(seed: int) -> Config:
        return replace(base_make(seed), prior_sigma_px=args.prior_sigma)

    replicate = args.replicate if args.replicate is not None else ([] if args.quick else [2, 3])
    machine = record_machine()
    print(HEADER)
    res = run_experiment(make(args.seed)) | {"machine": machine}
    res["quick"] = bool(args.quick)
    res["replicates"] = []
    for seed in replicate:
        print(f"-- replicate, seed {seed}")
        rr = run_experiment(make(seed))
        keys = ("case", "gcps", "status", "rmse_px", "max_px", "rmse_plane_m", "rmse_h_m", "truth_rmse_px", "max_bias_sigma_px", "n_free")  # fmt: skip
        res["replicates"].append(
            {
                "seed": seed,
                "simulated_rpc_bias_px": rr["simulated_rpc_bias_px"],
                "runs": [{k: r[k] for k in keys if k in r} for r in rr["runs"]],
                "timing_s": rr["timing_s"],
            }
        )
    stem = "virtual_strip_quick" if args.quick else "virtual_strip"
    if args.seed != 1 or args.replicate is not None:
        stem += f"_seed{args.seed}" + "".join(f"_{r}" for r in replicate)
    if args.prior_sigma != Config.prior_sigma_px:
        stem += f"_prior{args.prior_sigma:g}"
    if not args.out.is_dir():
        args.out.mkdir(parents=True)
        print(f"created output folder {args.out}")
    (args.out / f"{stem}.json").write_text(json.dumps(res, indent=1, default=float) + "\n")
    md = markdown(res)
    (args.out / f"{stem}.md").write_text(md)
    plot(res, args.out / f"{stem}.png")
    print()
    print(md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
