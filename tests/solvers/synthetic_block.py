"""Synthetic RPC blocks with known truth for solver tests and benchmarks.

A strip of ``n_scenes`` overlapping scene footprints along latitude; each scene is seen by
``views`` images (different along/across-track view angles, so heights are determined). Each RPC
is a near-affine ground→image map with a little curvature. Ground points are uniform over the
strip with heights ±200 m; an image observes a point when it projects inside the image. Truth
biases (given :class:`BiasModel`) are added to the RPC projections, then Gaussian noise.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from blockgraph.factors.bias import BiasModel
from blockgraph.factors.ground_prior import GroundPrior
from blockgraph.frames.geodesy import LocalFrame
from blockgraph.graphs.problem import RpcBlockProblem
from blockgraph.sensors.rpc.model import RpcModel
from blockgraph.solvers.intersection import forward_intersection

LON0, LAT0, H0 = 13.4, 52.5, 300.0
LON_SCALE, LAT_SCALE, H_SCALE = 0.03, 0.02, 400.0


def synthetic_view_rpc(
    rng: np.random.Generator,
    lon_off: float,
    lat_off: float,
    view: int,
    size_px: float,
    curvature: float,
    name: str,
) -> RpcModel:
    """A near-affine RPC; ``view`` picks the viewing direction (height coefficients)."""
    col_num, row_num = np.zeros(20), np.zeros(20)
    col_den, row_den = np.zeros(20), np.zeros(20)
    kappa = rng.normal(scale=0.02)
    # view angles: alternate forward/backward and left/right looks → parallax in row and col
    h_col = (0.08, -0.06, 0.02, -0.03)[view % 4] + rng.normal(scale=0.005)
    h_row = (0.10, -0.12, -0.05, 0.07)[view % 4] + rng.normal(scale=0.005)
    col_num[1], col_num[2], col_num[3] = np.cos(kappa), np.sin(kappa), h_col
    row_num[1], row_num[2], row_num[3] = np.sin(kappa), -np.cos(kappa), h_row
    col_num[4:10] = rng.normal(scale=curvature, size=6)
    row_num[4:10] = rng.normal(scale=curvature, size=6)
    col_num[10:] = rng.normal(scale=0.2 * curvature, size=10)
    row_num[10:] = rng.normal(scale=0.2 * curvature, size=10)
    col_den[0] = row_den[0] = 1.0
    col_den[1:4] = rng.normal(scale=curvature, size=3)
    row_den[1:4] = col_den[1:4]
    return RpcModel(
        col_num=col_num, col_den=col_den, row_num=row_num, row_den=row_den,
        lon_off=lon_off, lon_scale=LON_SCALE, lat_off=lat_off, lat_scale=LAT_SCALE, h_off=H0, h_scale=H_SCALE,
        col_off=size_px / 2, col_scale=size_px / 2 * 0.9, row_off=size_px / 2, row_scale=size_px / 2 * 0.9, name=name,
    )  # fmt: skip


def truth_theta(rng: np.random.Generator, model: BiasModel, shift_px: float) -> np.ndarray:
    """Truth bias: shifts ~ ±shift_px, linear terms ~ 2 px, quadratic ~ 0.5 px at the image edge."""
    n = model.n_basis
    mag = {"0": shift_px, "1": 2.0, "2": 2.0, "3": 0.5, "4": 0.5, "5": 0.5}
    scales = np.array([mag[s] for s in model.basis_names])
    a = rng.uniform(-1, 1, n) * scales
    b = rng.uniform(-1, 1, n) * scales
    a[0] = shift_px * rng.choice([-1, 1]) * rng.uniform(0.6, 1.0)
    b[0] = shift_px * rng.choice([-1, 1]) * rng.uniform(0.6, 1.0)
    return np.concatenate([a, b])


@dataclass(frozen=True)
class SyntheticBlock:
    problem: RpcBlockProblem
    theta_true: tuple[np.ndarray, ...]
    points_true: np.ndarray
    gcp_mask: np.ndarray
    blunder_mask: np.ndarray
    gcp_blunder: int | None
    noise_px: float


def make_block(
    rng: np.random.Generator,
    *,
    n_scenes: int = 2,
    views: int = 2,
    n_points: int = 200,
    n_gcp: int = 8,
    bias_model: BiasModel = BiasModel.AFFINE,
    shift_px: float = 10.0,
    noise_px: float = 0.5,
    size_px: float = 6000.0,
    curvature: float = 2e-3,
    blunder_fraction: float = 0.0,
    blunder_px: tuple[float, float] = (10.0, 50.0),
    gcp_blunder_m: float | None = None,
    gcp_sigma_xy_m: float = 0.3,
    gcp_sigma_h_m: float = 0.5,
    init: str = "intersect",
) -> SyntheticBlock:
    frame = LocalFrame(LON0, LAT0 + (n_scenes - 1) * 0.9 * LAT_SCALE, H0)
    models = []
    for s in range(n_scenes):
        lat_off = LAT0 + s * 1.8 * LAT_SCALE
        for v in range(views):
            models.append(
                synthetic_view_rpc(
                    rng,
                    LON0 + rng.normal(scale=0.01 * LON_SCALE),
                    lat_off + rng.normal(scale=0.01 * LAT_SCALE),
                    v,
                    size_px,
                    curvature,
                    f"s{s}v{v}",
                )
            )
    lon = rng.uniform(LON0 - 0.85 * LON_SCALE, LON0 + 0.85 * LON_SCALE, n_points)
    lat = rng.uniform(
        LAT0 - 0.85 * LAT_SCALE,
        LAT0 + (n_scenes - 1) * 1.8 * LAT_SCALE + 0.85 * LAT_SCALE,
        n_points,
    )
    h = H0 + rng.uniform(-200, 200, n_points)
    pts_true = frame.enu_from_geodetic(lon, lat, h)
    thetas = [truth_theta(rng, bias_model, shift_px) for _ in models]
    ii, pj, uv = [], [], []
    problem0 = RpcBlockProblem.one_group_per_image(
        frame,
        models,
        bias_model,
        np.zeros(0, np.int64),
        np.zeros(0, np.int64),
        np.zeros((0, 2)),
        1.0,
        pts_true,
    )
    groups = problem0.groups
    for i, m in enumerate(models):
        c, r = m.image_from_ground(lon, lat, h)
        inside = np.isfinite(c) & (c > 0) & (c < size_px - 1) & (r > 0) & (r < size_px - 1)
        idx = np.flatnonzero(inside)
        ii.append(np.full(idx.size, i))
        pj.append(idx)
        uv.append(np.stack([c[idx], r[idx]], axis=1))
    ii_a, pj_a, uv_a = np.concatenate(ii), np.concatenate(pj), np.concatenate(uv)
    from blockgraph.factors.rpc_reprojection import RpcReprojection

    obs_true = RpcReprojection(
        frame, problem0.observations.images, groups, ii_a, pj_a, uv_a, np.ones(ii_a.size)
    )
    uv_meas = obs_true.predict(pts_true, thetas, jacobians=False).predicted_px + rng.normal(
        scale=noise_px, size=uv_a.shape
    )
    n_rays = np.bincount(pj_a, minlength=n_points)
    seen = np.flatnonzero(n_rays >= 2)
    gcp_idx = (
        rng.choice(seen, size=min(n_gcp, seen.size), replace=False)
        if n_gcp
        else np.zeros(0, np.int64)
    )
    gcp_mask = np.zeros(n_points, dtype=bool)
    gcp_mask[gcp_idx] = True
    # keep only points seen twice (or GCPs)
    keep_pt = (n_rays >= 2) | gcp_mask
    keep_obs = keep_pt[pj_a]
    blunder = np.zeros(ii_a.size, dtype=bool)
    if blunder_fraction > 0:
        cand = np.flatnonzero(keep_obs & ~gcp_mask[pj_a])
        pick = rng.choice(cand, size=int(round(blunder_fraction * cand.size)), replace=False)
        ang = rng.uniform(0, 2 * np.pi, pick.size)
        mag = rng.uniform(*blunder_px, pick.size)
        uv_meas[pick] += np.stack([np.cos(ang), np.sin(ang)], axis=1) * mag[:, None]
        blunder[pick] = True
    remap = -np.ones(n_points, dtype=np.int64)
    kept_points = np.flatnonzero(keep_pt)
    remap[kept_points] = np.arange(kept_points.size)
    ii_k, pj_k, uv_k = ii_a[keep_obs], remap[pj_a[keep_obs]], uv_meas[keep_obs]
    pts_true_k = pts_true[kept_points]
    gcp_k = gcp_mask[kept_points]
    gq = np.flatnonzero(gcp_k)
    surveyed = pts_true_k[gq] + rng.normal(size=(gq.size, 3)) * np.array(
        [gcp_sigma_xy_m, gcp_sigma_xy_m, gcp_sigma_h_m]
    )
    gcp_blunder = None
    if gcp_blunder_m is not None and gq.size:
        surveyed[0, 0] += gcp_blunder_m
        gcp_blunder = 0
    gcp = GroundPrior(gq, surveyed, gcp_sigma_xy_m, gcp_sigma_h_m) if gq.size else None
    names = [f"{'g' if gcp_k[j] else 't'}{j}" for j in range(kept_points.size)]
    prob = RpcBlockProblem.one_group_per_image(
        frame,
        models,
        bias_model,
        ii_k,
        pj_k,
        uv_k,
        noise_px,
        np.zeros((kept_points.size, 3)),
        names,
        gcp,
    )
    if init == "intersect":
        p0, _ = forward_intersection(prob.observations, prob.thetas0, prob.n_points)
        if gcp is not None:
            p0[gq] = surveyed
    else:
        p0 = pts_true_k.copy()
    prob = prob.replace(points_enu0=p0)
    return SyntheticBlock(
        prob, tuple(thetas), pts_true_k, gcp_k, blunder[keep_obs], gcp_blunder, noise_px
    )


def subset_problem(
    problem: RpcBlockProblem, keep_obs: np.ndarray, keep_gcp: np.ndarray | None = None
) -> tuple[RpcBlockProblem, np.ndarray]:
    """The problem restricted to some observations (and GCP priors); points left with fewer
    than two rays and no prior are dropped with their observations. Returns it and the kept
    point indices (into the original problem)."""
    from blockgraph.factors.rpc_reprojection import RpcReprojection

    obs = problem.observations
    keep = np.asarray(keep_obs, dtype=bool).copy()
    gcp = problem.gcp
    if gcp is not None and keep_gcp is not None:
        gcp = gcp.subset(np.asarray(keep_gcp, dtype=bool))
    has_prior = np.zeros(problem.n_points, dtype=bool)
    if gcp is not None:
        has_prior[gcp.point_index] = True
    while True:
        n = np.bincount(obs.point_index[keep], minlength=problem.n_points)
        bad = keep & ((n < 2) & ~has_prior)[obs.point_index]
        if not bad.any():
            break
        keep &= ~bad
    used = np.unique(np.concatenate([obs.point_index[keep], np.flatnonzero(has_prior)]))
    remap = -np.ones(problem.n_points, np.int64)
    remap[used] = np.arange(used.size)
    new_obs = RpcReprojection(
        obs.frame,
        obs.images,
        obs.groups,
        obs.image_index[keep],
        remap[obs.point_index[keep]],
        obs.uv_px[keep],
        obs.sigma_px[keep],
    )
    if gcp is not None:
        gcp = GroundPrior(remap[gcp.point_index], gcp.points_enu, gcp.sigma_xy_m, gcp.sigma_h_m)
    prob = RpcBlockProblem(
        new_obs,
        tuple(problem.point_names[j] for j in used),
        problem.points_enu0[used],
        problem.thetas0,
        gcp,
        problem.bias_prior,
    )
    return prob, used
