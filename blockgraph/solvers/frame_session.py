"""Incremental GCPs on a UAV frame block (issue 6): :class:`FrameSession`, iSAM2 on GTSAM built-ins."""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import replace
from typing import Any

import gtsam
import numpy as np
from numpy.typing import ArrayLike, NDArray

from blockgraph.solvers.session_report import UpdateReport

F64 = NDArray[np.float64]

__all__ = ["FrameSession"]


class FrameSession:
    """Incremental GCPs on a UAV frame block: iSAM2 directly on its GTSAM built-in factors.

    The frame engine's factors are C++ built-ins (no Python callback, so none of the ``Values``
    copies that make ``CustomFactor``\\ s slow in iSAM2): the batch solution of
    :func:`~blockgraph.solvers.frame_adjust.adjust_frame_block` seeds an ``ISAM2`` with the
    final robust stage's graph (one full elimination at the start), and :meth:`add_gcps` adds
    the new ``PriorFactorPoint3``\\ s (and the projections of points that were check points) as
    new factors; iSAM2 relinearises the variables that moved (``relinearize_threshold``) — their
    robust noise models re-weight at each relinearisation — for ``extra_updates`` more updates.
    """

    def __init__(
        self,
        block: Any,
        options: Any = None,
        *,
        relinearize_threshold: float = 1e-3,
        extra_updates: int = 3,
    ) -> None:
        from blockgraph.graphs.frame_block import build_frame_graph, initial_values
        from blockgraph.solvers.frame_adjust import (
            FrameAdjustOptions,
            adjust_frame_block,
            stage_losses,
        )

        self.options = options or FrameAdjustOptions()
        t0 = time.perf_counter()
        self.batch = adjust_frame_block(block, self.options)
        self.batch_s = time.perf_counter() - t0
        self.block = block
        self.losses = stage_losses(self.options)[-1]
        fg = build_frame_graph(block, self.losses)
        self._used = fg.point_used.copy()
        adjusted = self.batch.adjusted_block()
        values = initial_values(adjusted, fg)
        params = gtsam.ISAM2Params()
        params.setRelinearizeThreshold(relinearize_threshold)
        params.relinearizeSkip = 1
        self._isam = gtsam.ISAM2(params)
        self._isam.update(fg.graph, values)
        self.extra_updates = extra_updates
        self._cal = None
        from blockgraph.factors.frame import calibration_from_intrinsics

        self._cals = [calibration_from_intrinsics(c, m) for c, m in zip(block.cameras, fg.calibration_models, strict=True)]  # fmt: skip
        self.history: list[UpdateReport] = []

    def add_gcps(self, point_index: Sequence[int], control_enu: ArrayLike, sigma_h_m: ArrayLike, sigma_v_m: ArrayLike) -> UpdateReport:  # fmt: skip
        """Make block points ``point_index`` GCPs (surveyed ENU, sigmas); a check point's image
        observations join the graph with it."""
        from blockgraph.factors.frame import gcp_prior_factor, projection_factor, robust_noise
        from blockgraph.graphs.frame_block import PointRole, point_key, pose_key

        t0 = time.perf_counter()
        b = self.block
        pj = [int(j) for j in point_index]
        xyz = np.asarray(control_enu, dtype=float).reshape(-1, 3)
        sh = np.broadcast_to(np.asarray(sigma_h_m, dtype=float), (len(pj),))
        sv = np.broadcast_to(np.asarray(sigma_v_m, dtype=float), (len(pj),))
        graph = gtsam.NonlinearFactorGraph()
        values = gtsam.Values()
        lo = self.losses
        for q, j in enumerate(pj):
            graph.add(
                gcp_prior_factor(
                    point_key(j), xyz[q], float(sh[q]), float(sv[q]), lo.gcp, lo.threshold
                )
            )
            if not self._used[j]:
                values.insert(point_key(j), xyz[q])
                self._used[j] = True
                for k in np.flatnonzero(b.obs_point == j).tolist():
                    i = int(b.obs_image[k])
                    noise = robust_noise(
                        gtsam.noiseModel.Isotropic.Sigma(2, float(b.obs_sigma_px[k])),
                        lo.image,
                        lo.threshold,
                    )
                    graph.add(projection_factor(b.obs_uv_px[k], noise, pose_key(i), point_key(j), self._cals[int(b.camera_index[i])]))  # fmt: skip
        roles = list(b.point_roles)
        ctrl = b.control_enu.copy()
        csh, csv = b.control_sigma_h_m.copy(), b.control_sigma_v_m.copy()
        for q, j in enumerate(pj):
            roles[j] = PointRole.GCP
            ctrl[j], csh[j], csv[j] = xyz[q], sh[q], sv[q]
        self.block = replace(
            b,
            point_roles=tuple(roles),
            control_enu=ctrl,
            control_sigma_h_m=csh,
            control_sigma_v_m=csv,
        )
        t1 = time.perf_counter()
        self._isam.update(graph, values)
        for _ in range(self.extra_updates):
            self._isam.update()
        self.estimate = self._isam.calculateBestEstimate()
        t_isam = time.perf_counter() - t1
        rep = UpdateReport("add_gcps", 1 + self.extra_updates, len(pj), 0, True, float("nan"), float("nan"),
                           time.perf_counter() - t0, t_isam)  # fmt: skip
        self.history.append(rep)
        return rep

    def poses_points(self) -> tuple[F64, F64, F64]:
        """Current ``world_from_cam_rotation (I, 3, 3)``, ``centre_enu (I, 3)``, ``points_enu (J, 3)`` (NaN unused)."""
        from blockgraph.graphs.frame_block import point_key, pose_key

        est = getattr(self, "estimate", None) or self._isam.calculateBestEstimate()
        n_i, n_j = self.block.n_images, self.block.n_points
        rot = np.array([est.atPose3(pose_key(i)).rotation().matrix() for i in range(n_i)])
        cen = np.array([est.atPose3(pose_key(i)).translation() for i in range(n_i)])
        pts = np.full((n_j, 3), np.nan)
        for j in np.flatnonzero(self._used).tolist():
            pts[j] = est.atPoint3(point_key(j))
        return rot, cen, pts
