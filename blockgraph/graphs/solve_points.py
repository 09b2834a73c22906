"""Which ground points and observations enter an adjustment, and where the points start.

Shared by every block kind (satellite RPC, rigorous pushbroom): for a run with a given GCP subset,

* check points and their observations never enter the solve;
* GCPs enter with every observation, start at their surveyed coordinates and get a ground prior
  (per-point sigmas, the run's defaults where the table gives none);
* tie points enter when their rays intersect (≥ 2 observations), starting at the intersection;
  the others are dropped and listed.

The intersection is asked for only when some tie point has two or more observations, so a
GCP-only block never intersects anything.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from blockgraph.factors.ground_prior import GroundPrior
from blockgraph.frames.geodesy import LocalFrame
from blockgraph.graphs.observations import GroundPoints, ImageObservations, PointRole
from blockgraph.sensors.intersection import IntersectionResult

__all__ = ["SolvePoints", "select_solve_points"]

I64 = NDArray[np.int64]


@dataclass(frozen=True)
class SolvePoints:
    """The points and observations of one run.

    ``obs_index (K,)`` rows of the block's observations in the solve; ``image_index (K,)`` and
    ``point_index (K,)`` their image and (solve) point indices; ``point_names (J,)``,
    ``points_enu0 (J, 3)`` start values; ``gcp`` the ground priors; ``gcp_ids`` the GCPs in solve
    order; ``dropped`` tie points that could not be intersected.
    """

    obs_index: I64
    image_index: I64
    point_index: I64
    point_names: tuple[str, ...]
    points_enu0: NDArray[np.float64]
    gcp: GroundPrior | None
    gcp_ids: tuple[str, ...]
    dropped: tuple[str, ...]


def select_solve_points(
    points: GroundPoints,
    observations: ImageObservations,
    image_index: Mapping[str, int],
    frame: LocalFrame,
    intersection: Callable[[], IntersectionResult],
    *,
    gcp_ids: Sequence[str] | None,
    default_sigma_xy_m: float,
    default_sigma_h_m: float,
) -> SolvePoints:
    """See the module docstring; ``intersection()`` intersects every observed point of the block."""
    roles = list(points.with_gcp_subset(gcp_ids).roles)
    obs = observations
    pj_all = points.index_of(list(obs.point))
    in_solve = np.array([roles[j] is not PointRole.CHECK for j in pj_all], dtype=bool)
    n_img = np.bincount(pj_all[in_solve], minlength=len(points))
    need_ties = any(
        roles[j] is PointRole.TIE and n_img[j] >= 2 for j in set(pj_all[in_solve].tolist())
    )
    inter = intersection() if need_ties else None
    inter_index = {pid: k for k, pid in enumerate(inter.point_ids)} if inter is not None else {}
    solve: list[int] = []
    dropped: list[str] = []
    for j in dict.fromkeys(pj_all[in_solve].tolist()):
        pid = points.ids[j]
        if roles[j] is PointRole.GCP or (
            inter is not None and n_img[j] >= 2 and inter.ok[inter_index[pid]]
        ):
            solve.append(j)
        else:
            dropped.append(pid)
    local = {j: q for q, j in enumerate(solve)}
    obs_index = np.flatnonzero(in_solve & np.array([j in local for j in pj_all], dtype=bool))
    p0 = np.empty((len(solve), 3))
    for q, j in enumerate(solve):
        if roles[j] is PointRole.GCP:
            p0[q] = frame.enu_from_geodetic(points.lon_deg[j], points.lat_deg[j], points.h_m[j])
        else:
            assert inter is not None  # ties are kept only when intersected
            p0[q] = inter.points_enu[inter_index[points.ids[j]]]
    gcp_rows = [q for q, j in enumerate(solve) if roles[j] is PointRole.GCP]
    gcp = None
    if gcp_rows:
        gj = np.array([solve[q] for q in gcp_rows])
        sxy = np.where(
            np.isfinite(points.sigma_xy_m[gj]), points.sigma_xy_m[gj], default_sigma_xy_m
        )
        sh = np.where(np.isfinite(points.sigma_h_m[gj]), points.sigma_h_m[gj], default_sigma_h_m)
        gcp = GroundPrior(np.array(gcp_rows), p0[gcp_rows], sxy, sh)
    names = tuple(points.ids[j] for j in solve)
    return SolvePoints(
        obs_index=obs_index,
        image_index=np.array([image_index[obs.image[k]] for k in obs_index], dtype=np.int64),
        point_index=np.array([local[int(pj_all[k])] for k in obs_index], dtype=np.int64),
        point_names=names,
        points_enu0=p0,
        gcp=gcp,
        gcp_ids=tuple(names[q] for q in gcp_rows),
        dropped=tuple(dropped),
    )
