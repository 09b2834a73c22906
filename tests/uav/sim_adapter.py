"""Turn the shared simulator's :class:`~blockgraph.simulation.uav.UavBlock` into a FrameBlock."""

from __future__ import annotations

import numpy as np

from blockgraph.graphs.frame_block import FrameBlock, PointRole
from blockgraph.simulation.uav import UavBlock


def frame_block_from_simulation(
    sim: UavBlock, seed: int = 0, perturb_m: float = 2.0, perturb_deg: float = 1.0
) -> tuple[FrameBlock, np.ndarray]:
    """A block with perturbed initial poses/points (GPS and surveyed values as delivered) and the
    TRUE points ``(J, 3)`` ENU."""
    rng = np.random.default_rng(seed)
    f = sim.frame
    p = sim.points
    truth = f.enu_from_geodetic(p.lon_deg, p.lat_deg, p.h_m)
    surveyed = f.enu_from_geodetic(p.surveyed_lon_deg, p.surveyed_lat_deg, p.surveyed_h_m)
    roles = tuple(PointRole(r) for r in p.roles.tolist())
    ctrl = np.array([r is not PointRole.TIE for r in roles])
    control = np.where(ctrl[:, None], surveyed, np.nan)
    rot = np.array([c.world_from_cam_rotation for c in sim.cameras])
    cen = np.array([c.centre_enu for c in sim.cameras])
    w = np.deg2rad(rng.normal(0, perturb_deg, (len(rot), 3)))
    import gtsam

    rot0 = np.array([gtsam.Rot3.Expmap(v).matrix() @ r for v, r in zip(w, rot, strict=True)])
    o = sim.observations
    n = len(sim.cameras)
    return (
        FrameBlock(
            frame=f,
            image_names=sim.image_names,
            cameras=(sim.intrinsics,),
            camera_index=np.zeros(n, np.int64),
            world_from_cam_rotation=rot0,
            centre_enu=cen + rng.normal(0, perturb_m, cen.shape),
            point_names=tuple(p.ids.tolist()),
            point_roles=roles,
            points_enu=truth + rng.normal(0, perturb_m, truth.shape),
            control_enu=control,
            control_sigma_h_m=np.where(ctrl, p.sigma_xy_m, np.nan),
            control_sigma_v_m=np.where(ctrl, p.sigma_h_m, np.nan),
            obs_image=o.image_index,
            obs_point=o.point_index,
            obs_uv_px=np.column_stack([o.col_px, o.row_px]),
            obs_sigma_px=np.ones(o.image_index.size),
            gps_enu=sim.gps_enu,
            gps_sigma_h_m=np.full(n, sim.spec.gps_sigma_h_m),
            gps_sigma_v_m=np.full(n, sim.spec.gps_sigma_v_m),
        ),  # fmt: skip
        truth,
    )
