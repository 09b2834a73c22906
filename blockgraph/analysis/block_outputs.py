"""The output folder parts every image-block adjustment writes alike (satellite RPC, rigorous
pushbroom): the solve's part of report.json, residuals.csv, points.csv, rpc/<image>_RPC.TXT and
the residual plots.

* residuals.csv: every observation of the block (solve and check), measured − predicted through
  the adjusted models, at the adjusted coordinates of solved tie points and GCPs and the surveyed
  ones of check points;
* points.csv: adjusted tie and GCP points with their sigmas, and check points by forward
  intersection through the adjusted models.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from blockgraph.analysis.accuracy import PointErrors
from blockgraph.frames.geodesy import LocalFrame
from blockgraph.graphs.observations import GroundPoints, ImageObservations, PointRole
from blockgraph.sensors.base import SensorModel
from blockgraph.sensors.rpc.model import RpcModel
from blockgraph.solvers.result import BlockSolution

logger = logging.getLogger(__name__)

__all__ = ["fmt_number", "solution_report", "write_block_files"]


def fmt_number(v: float) -> str:
    """Full double precision text of a number (empty for NaN)."""
    v = float(v)
    return repr(v) if np.isfinite(v) else ""


def solution_report(
    sol: BlockSolution,
    observations: ImageObservations,
    obs_index: NDArray[np.int64],
    gcp_ids: Sequence[str],
    dropped_points: Sequence[str],
) -> dict[str, Any]:
    """The report.json keys of the solve, ``termination`` to ``outliers`` (in this order);
    ``obs_index`` the block's observation of every solve observation, ``gcp_ids`` the GCPs in
    solve order."""
    o = observations
    outliers: list[dict[str, Any]] = [
        {"image": o.image[obs_index[k]], "point": o.point[obs_index[k]]}
        for k in np.flatnonzero(sol.outliers)
    ]
    outliers += [
        {"image": None, "point": gcp_ids[int(q)]} for q in np.flatnonzero(sol.gcp_outliers)
    ]
    return {
        "termination": sol.termination.value,
        "iterations": sol.iterations,
        "initial_cost": sol.initial_cost,
        "final_cost": sol.final_cost,
        "stages": [
            {
                "loss": s.loss.value,
                "threshold": s.threshold,
                "termination": s.termination.value,
                "iterations": s.iterations,
                "initial_cost": s.initial_cost,
                "final_cost": s.final_cost,
            }
            for s in sol.stages
        ],
        "sigma0": float(np.sqrt(sol.sigma0_squared)),
        "redundancy": sol.redundancy,
        "n_observations": int(obs_index.size),
        "n_points": len(sol.point_names),
        "dropped_points": list(dropped_points),
        "outliers": outliers,
    }


def _tie_rows(
    observations: ImageObservations, obs_index: NDArray[np.int64], roles: Mapping[str, PointRole]
) -> NDArray[np.bool_]:
    """Mask of the solve's observations (``obs_index`` into ``observations``) of tie points."""
    return np.array([roles.get(observations.point[int(k)]) is PointRole.TIE for k in obs_index], dtype=bool)  # fmt: skip


def tie_summary(
    sol: BlockSolution,
    observations: ImageObservations,
    obs_index: NDArray[np.int64],
    roles: Mapping[str, PointRole],
) -> dict[str, Any]:
    """report.json's ``ties``: the tie points' image residuals after the solve (the only accuracy
    figure of a block without check points): ``count`` points, ``n_observations``, ``rmse_px`` and
    ``max_px`` (radial) over the rays the robust loss kept (weight > 0.5), ``n_outliers``."""
    o = observations
    tie = _tie_rows(o, obs_index, roles)
    if not tie.any():
        return {"count": 0, "n_observations": 0, "rmse_px": None, "max_px": None, "n_outliers": 0}
    rad = np.hypot(sol.residuals_px[tie, 0], sol.residuals_px[tie, 1])
    kept = sol.weights[tie] > 0.5
    return {
        "count": len({o.point[int(k)] for k in obs_index[tie]}),
        "n_observations": int(tie.sum()),
        "rmse_px": float(np.sqrt(np.mean(rad[kept] ** 2))) if kept.any() else None,
        "max_px": float(rad[kept].max()) if kept.any() else None,
        "n_outliers": int(np.count_nonzero(sol.outliers[tie])),
    }


def points_geojson(rows: Sequence[tuple[str, str, tuple[float, ...]]], points: GroundPoints,
                   errors: PointErrors, rejected: set[str]) -> dict[str, Any]:  # fmt: skip
    """points.geojson (RFC 7946: WGS84 lon/lat, ellipsoidal height as the third coordinate): one
    Point per row of points.csv (``rows``: id, role, lon, lat, h, sigma_x/y/h m) — adjusted tie
    points and GCPs, intersected check points — with its sigmas and, for check points and GCPs,
    the survey, the error intersected − surveyed (``errors``: dx, dy, dh m in the ENU frame at the
    surveyed point, as report.json's check-point figures, and the rays) and whether the robust loss
    rejected the GCP. A GCP's geometry is its adjusted position (its survey prior included), its
    error that of its rays alone (their intersection through the adjusted models): the two differ
    by what the prior pulled; check points that no two rays intersect sit at their survey
    (``intersected`` false; their plane error is the mono-plot's at the surveyed height)."""
    from blockgraph.io.outputs import geojson_points

    err = {p: q for q, p in enumerate(errors.point_ids)}
    xyz: list[Sequence[float]] = []
    props: list[dict[str, Any]] = []
    seen: set[str] = set()

    def survey(p: str) -> dict[str, Any]:
        q = err.get(p)
        if q is None:
            return {}
        j = int(points.index_of([p])[0])
        return {"surveyed_lon_deg": points.lon_deg[j], "surveyed_lat_deg": points.lat_deg[j],
                "surveyed_h_m": points.h_m[j], "dx_m": errors.dx_m[q], "dy_m": errors.dy_m[q],
                "dh_m": errors.dh_m[q], "n_rays": int(errors.n_rays[q])}  # fmt: skip

    for p, role, vals in rows:
        seen.add(p)
        pr: dict[str, Any] = {"id": p, "role": role, "sigma_x_m": vals[3], "sigma_y_m": vals[4],
                              "sigma_h_m": vals[5]}  # fmt: skip
        if role in ("gcp", "check"):
            pr |= survey(p)
        if role == "check":
            pr["intersected"] = True
        if role == "gcp":
            pr["rejected"] = p in rejected
        xyz.append(vals[:3])
        props.append(pr)
    for p, r in zip(errors.point_ids, errors.roles, strict=True):
        if p not in seen and r is PointRole.CHECK:
            j = int(points.index_of([p])[0])
            xyz.append((points.lon_deg[j], points.lat_deg[j], points.h_m[j]))
            props.append({"id": p, "role": "check", **survey(p), "intersected": False})
    return geojson_points(np.array(xyz, dtype=float).reshape(-1, 3), props)


#: the plots :func:`write_block_files` writes
PLOT_FILES = ("residuals.png", "residuals_hist.png")


def geojson_skipped(frame: LocalFrame) -> str | None:
    """Why ``points.geojson`` is not written for a block on ``frame``'s body, or None (Earth).
    GeoJSON is WGS84 by definition (RFC 7946): none for another body (a Mars CTX block; before,
    it was left out without a word while --help promised it)."""
    e = frame.ellipsoid
    if e.name == "WGS84" or abs(e.a_m - 6378137.0) < 1.0:
        return None
    return (f"points.geojson is not written: GeoJSON coordinates are WGS84 (Earth) by definition, and this "
            f"block is on another body ({e.name}, a {e.a_m:.1f} m); points.csv holds the points in that "
            "body's geodetic coordinates")  # fmt: skip


def previous_outputs(out_dir: Path) -> list[str]:
    """The files the previous satellite / pushbroom run wrote in ``out_dir`` that a new run may
    not write again: its adjusted RPCs (``rpc/<image>_RPC.TXT``, one per image of its report.json)
    and its plots (report.json ``plots``); none when there is no such report. Handed to
    :func:`~blockgraph.io.outputs.staged_output`, which removes those the new run does not write."""
    import json

    try:
        rep = json.loads((Path(out_dir) / "report.json").read_text())
    except (OSError, ValueError):
        return []
    if not isinstance(rep, dict) or rep.get("blockgraph_report") not in ("satellite", "pushbroom"):
        return []
    images = rep.get("images")
    plots = rep.get("plots")
    # the images it wrote an RPC for (satellite: rpc_writeback; pushbroom: rpc_fit — an image whose
    # fit failed got none), and only the plots this writer makes (review: any listed name went)
    wrote = [str(n) for n, e in (images.items() if isinstance(images, dict) else ())
             if isinstance(e, dict) and ("rpc_writeback" in e or "rpc_fit" in e)
             and "/" not in str(n) and "\\" not in str(n)]  # fmt: skip
    kept = [p for p in (plots if isinstance(plots, list) else []) if p in PLOT_FILES]
    return [f"rpc/{n}_RPC.TXT" for n in wrote] + kept


def write_block_files(
    stage: Path,
    sol: BlockSolution,
    observations: ImageObservations,
    obs_index: NDArray[np.int64],
    points: GroundPoints,
    frame: LocalFrame,
    models: Mapping[str, SensorModel],
    rpcs: Mapping[str, RpcModel],
    errors: PointErrors,
    *,
    plots: bool,
    gcp_ids: Sequence[str] = (),
) -> list[str]:
    """Write residuals.csv, points.csv, rpc/<image>_RPC.TXT (``rpcs``) and, with ``plots``,
    residuals.png and residuals_hist.png into ``stage``; returns the plot files written.

    ``points``: the block's points with the roles of the run; ``models``: the adjusted models;
    ``gcp_ids``: the GCPs in solve order (``sol.gcp_outliers``), for residuals.csv's
    ``prior_outlier`` column.
    """
    from blockgraph.io import write_rpc_txt
    from blockgraph.io.outputs import write_json
    from blockgraph.io.tables import atomic_write_text
    from blockgraph.sensors.intersection import intersect

    f = fmt_number
    o = observations
    roles = points.role_of()
    pid = {p: q for q, p in enumerate(sol.point_names)}
    lonlath = np.empty((len(o), 3))
    for k in range(len(o)):
        p = o.point[k]
        if p in pid and roles[p] is not PointRole.CHECK:
            lonlath[k] = sol.points_lonlath[pid[p]]
        else:
            j = int(points.index_of([p])[0])
            lonlath[k] = (points.lon_deg[j], points.lat_deg[j], points.h_m[j])
    pred = np.full((len(o), 2), np.nan)
    for name in o.image_names:
        ks = np.flatnonzero(np.array(o.image) == name)
        c, r = models[name].image_from_ground(lonlath[ks, 0], lonlath[ks, 1], lonlath[ks, 2])
        pred[ks, 0], pred[ks, 1] = c, r
    # GCP rows also against the surveyed coordinates (report.json's gcps figures), and whether
    # the robust loss rejected the GCP's ground prior (report.json outliers with image null)
    surv = np.full((len(o), 2), np.nan)
    gk = np.flatnonzero(np.array([roles[p] is PointRole.GCP for p in o.point], dtype=bool))
    if gk.size:
        jg = points.index_of([o.point[int(k)] for k in gk])
        for name in dict.fromkeys(o.image[int(k)] for k in gk):
            sel = gk[np.array([o.image[int(k)] == name for k in gk])]
            js = jg[np.isin(gk, sel)]
            c, r = models[name].image_from_ground(
                points.lon_deg[js], points.lat_deg[js], points.h_m[js]
            )
            surv[sel, 0], surv[sel, 1] = o.col[sel] - c, o.row[sel] - r
    prior_out = (
        {gcp_ids[int(q)] for q in np.flatnonzero(sol.gcp_outliers)} if len(gcp_ids) else set()
    )
    solve_pos = {int(k): q for q, k in enumerate(obs_index)}
    lines = [
        "image,point,role,dcol_px,drow_px,weight,outlier,dcol_surveyed_px,drow_surveyed_px,prior_outlier"
    ]
    for k in range(len(o)):
        q = solve_pos.get(k)
        w = float(sol.weights[q]) if q is not None else 0.0
        flag = bool(sol.outliers[q]) if q is not None else False
        is_gcp = roles[o.point[k]] is PointRole.GCP
        extra = (
            f"{f(surv[k, 0])},{f(surv[k, 1])},{str(o.point[k] in prior_out).lower()}"
            if is_gcp
            else ",,"
        )
        lines.append(f"{o.image[k]},{o.point[k]},{roles[o.point[k]].value},{f(o.col[k] - pred[k, 0])},"
                     f"{f(o.row[k] - pred[k, 1])},{f(w)},{str(flag).lower()},{extra}")  # fmt: skip
    atomic_write_text(stage / "residuals.csv", "\n".join(lines) + "\n")
    pl = ["id,role,lon_deg,lat_deg,h_m,sigma_x_m,sigma_y_m,sigma_h_m"]
    rows: list[
        tuple[str, str, tuple[float, ...]]
    ] = []  # (id, role, lon, lat, h, sigmas) as points.csv
    for q, p in enumerate(sol.point_names):
        rows.append((p, roles[p].value, (*sol.points_lonlath[q], *sol.points_sigma_enu[q])))
    chk = [k for k in range(len(o)) if roles[o.point[k]] is PointRole.CHECK]
    if chk:
        res = intersect(models, [o.image[k] for k in chk], [o.point[k] for k in chk], o.col[chk],
                        o.row[chk], sigma_px=o.sigma_px[chk], frame=frame)  # fmt: skip
        for q, p in enumerate(res.point_ids):
            if res.ok[q]:
                rows.append(
                    (p, "check", (res.lon_deg[q], res.lat_deg[q], res.h_m[q], *res.sigma_enu_m[q]))
                )
    pl += [",".join([p, role] + [f(v) for v in vals]) for p, role, vals in rows]
    atomic_write_text(stage / "points.csv", "\n".join(pl) + "\n")
    # GCPs the robust loss rejected (their ground prior, or every one of their marks)
    kept_mark = {o.point[k] for k, q in solve_pos.items() if not sol.outliers[q]}
    rejected = prior_out | {
        p for p in errors.point_ids if roles[p] is PointRole.GCP and p not in kept_mark
    }
    skipped = geojson_skipped(frame)
    if skipped is None:
        write_json(stage / "points.geojson", points_geojson(rows, points, errors, rejected))
    else:
        logger.warning("%s", skipped)
    if rpcs:
        (stage / "rpc").mkdir()
        for name, rpc in rpcs.items():
            write_rpc_txt(rpc, stage / "rpc" / f"{name}_RPC.TXT")
    if not plots:
        return []
    from blockgraph.analysis.plots import residual_histogram, residual_vector_map

    e = errors
    jp = points.index_of(list(e.point_ids))
    en = frame.enu_from_geodetic(points.lon_deg[jp], points.lat_deg[jp], points.h_m[jp])[:, :2]
    # the rejected GCPs are drawn apart: before, a GCP the solve ignored looked like one it fitted
    # (real SPOT-6: 43 of 44)
    labels = [("gcp (rejected)" if p in rejected else r.value) if r is PointRole.GCP else r.value
              for p, r in zip(e.point_ids, e.roles, strict=True)]  # fmt: skip
    # footprints at the height of the points each image sees (before: the middle of the model's
    # height range, 4250 m for a Pleiades DIMAP: 0.85 km off the points)
    # (one pass over the observations, grouped by image)
    h_of = dict(zip(points.ids, points.h_m.tolist(), strict=True))
    per_image: dict[str, list[float]] = {}
    for i, p in zip(o.image, o.point, strict=True):
        h = h_of.get(p, np.nan)
        if np.isfinite(h):
            per_image.setdefault(i, []).append(h)
    heights = {name: float(np.median(per_image[name])) for name in models if per_image.get(name)}
    residual_vector_map(stage / "residuals.png", models, frame, en, np.column_stack([e.dx_m, e.dy_m]),
                        labels, title="check points and GCPs: intersected − surveyed", heights_m=heights)  # fmt: skip
    radial = np.hypot(e.dcol_px, e.drow_px)
    series = {rl.value: radial[np.array([roles[p] is rl for p in e.obs_point], dtype=bool)]
              for rl in (PointRole.CHECK, PointRole.GCP)}  # fmt: skip
    # the tie points' rays the solve kept (its residuals): a tie-only block's only figure
    tie = _tie_rows(o, obs_index, roles) & (sol.weights > 0.5)
    if tie.any():
        series["tie (solve residuals)"] = np.hypot(
            sol.residuals_px[tie, 0], sol.residuals_px[tie, 1]
        )
    residual_histogram(stage / "residuals_hist.png", series,
                       title="image residuals: check points and GCPs (surveyed), tie points (px)")  # fmt: skip
    return ["residuals.png", "residuals_hist.png"]
