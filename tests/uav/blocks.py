"""Small synthetic UAV blocks with known truth for the tests (independent of the simulator).

A nadir grid flight over gently rolling terrain: ``n_strips × n_per_strip`` images, a frame
camera with (optionally) Brown distortion, tie points seen by every image they project into,
GCPs and check points among them, GPS at the camera centres. Everything in a local ENU frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from blockgraph.factors.frame import intrinsics_vector, project_points
from blockgraph.frames.geodesy import LocalFrame
from blockgraph.frames.helmert import Similarity3
from blockgraph.graphs.frame_assembly import FrameModelParts
from blockgraph.graphs.frame_block import FrameBlock, PointRole
from blockgraph.sensors.frame import BrownDistortion, FrameIntrinsics, world_from_cam_nadir

FRAME = LocalFrame(13.40, 52.52, 40.0)


@dataclass(frozen=True)
class Truth:
    block: FrameBlock  # the block with *true* poses and points as initial values
    rotations: np.ndarray  # (I, 3, 3)
    centres: np.ndarray  # (I, 3)
    points: np.ndarray  # (J, 3)


def make_block(
    seed: int = 0,
    n_strips: int = 4,
    n_per_strip: int = 8,
    altitude_m: float = 100.0,
    n_points: int = 600,
    n_gcp: int = 6,
    n_check: int = 8,
    noise_px: float = 0.3,
    gps_noise_h_m: float = 0.02,
    gps_noise_v_m: float = 0.03,
    gps_sigma_h_m: float = 0.03,
    gps_sigma_v_m: float = 0.05,
    distortion: BrownDistortion | None = None,
    perturb_pose_m: float = 1.0,
    perturb_rot_deg: float = 0.5,
    perturb_point_m: float = 1.0,
) -> Truth:
    rng = np.random.default_rng(seed)
    cam = FrameIntrinsics(1200, 900, 1000.0, 1000.0, 601.3, 448.7, distortion or BrownDistortion())
    footprint_x = cam.width_px / cam.fx_px * altitude_m  # across track (camera x) at nadir
    footprint_y = cam.height_px / cam.fy_px * altitude_m
    base = 0.2 * footprint_y  # 80 % forward overlap
    spacing = 0.6 * footprint_x  # 40 % side overlap
    rots, cens = [], []
    for s in range(n_strips):
        heading = 0.0 if s % 2 == 0 else 180.0
        for t in range(n_per_strip):
            yy = t * base if s % 2 == 0 else (n_per_strip - 1 - t) * base
            rots.append(world_from_cam_nadir(heading, rng.normal(0, 1.0), rng.normal(0, 1.0)))
            cens.append([s * spacing, yy, altitude_m + rng.normal(0, 0.5)])
    rot = np.array(rots)
    cen = np.array(cens)
    n_img = len(cen)
    lo = cen[:, :2].min(0) - 0.3 * np.array([footprint_x, footprint_y])
    hi = cen[:, :2].max(0) + 0.3 * np.array([footprint_x, footprint_y])
    xy = rng.uniform(lo, hi, size=(n_points, 2))
    z = 5.0 * np.sin(xy[:, 0] / 40.0) * np.cos(xy[:, 1] / 55.0)
    pts = np.column_stack([xy, z])
    # Observations: every (image, point) pair that projects inside the image.
    ii, jj = np.meshgrid(np.arange(n_img), np.arange(n_points), indexing="ij")
    ii, jj = ii.ravel(), jj.ravel()
    q = np.repeat(intrinsics_vector(cam)[None], ii.size, axis=0)
    uv, depth = project_points(rot[ii], cen[ii], pts[jj], q)
    inside = (depth > 0) & cam.inside(uv[:, 0], uv[:, 1], margin_px=5.0)
    ii, jj, uv = ii[inside], jj[inside], uv[inside]
    counts = np.bincount(jj, minlength=n_points)
    # Control: well-observed points spread over the block.
    order = np.flatnonzero(counts >= 3)
    rng.shuffle(order)
    gcp = order[:n_gcp]
    chk = order[n_gcp : n_gcp + n_check]
    roles = [PointRole.TIE] * n_points
    for j in gcp:
        roles[j] = PointRole.GCP
    for j in chk:
        roles[j] = PointRole.CHECK
    control = np.full((n_points, 3), np.nan)
    control[gcp] = pts[gcp]
    control[chk] = pts[chk]
    uv_meas = uv + rng.normal(0, noise_px, uv.shape)
    gps = cen + rng.normal(0, 1, cen.shape) * np.array(
        [gps_noise_h_m, gps_noise_h_m, gps_noise_v_m]
    )
    truth_block = FrameBlock(
        frame=FRAME,
        image_names=tuple(f"img_{i:03d}.jpg" for i in range(n_img)),
        cameras=(cam,),
        camera_index=np.zeros(n_img, np.int64),
        world_from_cam_rotation=rot,
        centre_enu=cen,
        point_names=tuple(f"p{j}" for j in range(n_points)),
        point_roles=tuple(roles),
        points_enu=pts,
        control_enu=control,
        control_sigma_h_m=np.full(n_points, 0.02),
        control_sigma_v_m=np.full(n_points, 0.05),
        obs_image=ii,
        obs_point=jj,
        obs_uv_px=uv_meas,
        obs_sigma_px=np.ones(ii.size),
        gps_enu=gps,
        gps_sigma_h_m=np.full(n_img, gps_sigma_h_m),
        gps_sigma_v_m=np.full(n_img, gps_sigma_v_m),
    )
    # Perturbed start.
    drot = []
    for _ in range(n_img):
        w = np.deg2rad(rng.normal(0, perturb_rot_deg, 3))
        th = np.linalg.norm(w)
        kx = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]]) / max(th, 1e-15)
        drot.append(np.eye(3) + np.sin(th) * kx + (1 - np.cos(th)) * kx @ kx)
    rot0 = np.einsum("iab,ibc->iac", np.array(drot), rot)
    cen0 = cen + rng.normal(0, perturb_pose_m, cen.shape)
    pts0 = pts + rng.normal(0, perturb_point_m, pts.shape)
    return Truth(truth_block.with_poses(rot0, cen0, pts0), rot, cen, pts)


def add_blunders(
    truth: Truth,
    seed: int = 1,
    tie_fraction: float = 0.2,
    gps_fraction: float = 0.1,
    gps_jump_m: float = 10.0,
):
    """One 10–50 px blunder observation in ``tie_fraction`` of the tie points (tracks of ≥ 3
    rays) and ``gps_jump_m`` jumps in ``gps_fraction`` of the GPS positions.

    Returns ``(block, blunder_obs (K,) bool, gps_jump (I,) bool)``.
    """
    from dataclasses import replace

    rng = np.random.default_rng(seed)
    b = truth.block
    counts = np.bincount(b.obs_point, minlength=b.n_points)
    ties = np.flatnonzero(b.tie_mask & (counts >= 3))
    n_bad = int(round(tie_fraction * b.tie_mask.sum()))
    bad_pts = rng.choice(ties, size=min(n_bad, ties.size), replace=False)
    uv = b.obs_uv_px.copy()
    blunder = np.zeros(b.obs_image.size, bool)
    for j in bad_pts:
        ks = np.flatnonzero(b.obs_point == j)
        k = rng.choice(ks)
        ang = rng.uniform(0, 2 * np.pi)
        step = rng.uniform(10, 50) * np.array([np.cos(ang), np.sin(ang)])
        cam = b.cameras[int(b.camera_index[b.obs_image[k]])]
        size = np.array([cam.width_px, cam.height_px], float)
        # a wrong match lies inside its image (COLMAP/OpenSfM readers refuse keypoints outside):
        # a step that leaves it goes the other way along each axis it leaves by
        moved = uv[k] + step
        out = (moved < -0.5) | (moved > size - 0.5)
        step[out] = -step[out]
        uv[k] += step
        blunder[k] = True
    gps = b.gps_enu.copy()
    n_jump = max(1, int(round(gps_fraction * b.n_images)))
    jump_idx = rng.choice(b.n_images, size=n_jump, replace=False)
    ang = rng.uniform(0, 2 * np.pi, n_jump)
    gps[jump_idx, 0] += gps_jump_m * np.cos(ang)
    gps[jump_idx, 1] += gps_jump_m * np.sin(ang)
    jump = np.zeros(b.n_images, bool)
    jump[jump_idx] = True
    return replace(b, obs_uv_px=uv, gps_enu=gps), blunder, jump


def tie_model_parts(b: FrameBlock, world_from_cam: np.ndarray, centres_enu: np.ndarray,
                    points_enu: np.ndarray, model_from_enu: Similarity3) -> FrameModelParts:  # fmt: skip
    """An SfM model of block ``b``'s tie points and their rays, the poses and points (given in ENU:
    ``(I, 3, 3)``, ``(I, 3)``, ``(J, 3)``) taken into a model frame by ``model_from_enu``."""
    tie = b.tie_mask[b.obs_point]
    new = np.cumsum(b.tie_mask) - 1
    return FrameModelParts(
        b.image_names, b.cameras, b.camera_index, model_from_enu.apply_rotation(world_from_cam),
        model_from_enu.apply(centres_enu), tuple(n for n, k in zip(b.point_names, b.tie_mask, strict=True) if k),
        model_from_enu.apply(points_enu[b.tie_mask]), b.obs_image[tie], new[b.obs_point[tie]], b.obs_uv_px[tie],
    )  # fmt: skip
