"""The adjustment problem the solvers see: factor families, variables and their names.

:class:`RpcBlockProblem` is pure data (frozen): the RPC observations, the initial ground points
(local ENU metres) and bias parameters, the GCP priors and optional bias priors. A Block
(issue 3's next step) builds one of these; several runs (other GCP subsets, other robust
schedules) reuse it via :meth:`RpcBlockProblem.replace`.

Variable layout used by the solvers: parameter blocks are the bias groups (global block index =
group index, dimension ``groups[g].n_params``), points are indexed ``0..J-1``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from blockgraph.errors import InvalidInputError
from blockgraph.factors.bias import BiasFrame, BiasGroup, BiasModel
from blockgraph.factors.bias_prior import BiasPrior
from blockgraph.factors.ground_prior import GroundPrior
from blockgraph.factors.linearized import LinearizedFamily
from blockgraph.factors.rpc_reprojection import RpcImage, RpcReprojection
from blockgraph.frames.geodesy import LocalFrame
from blockgraph.sensors.rpc.model import RpcModel

F64 = NDArray[np.float64]

__all__ = ["RpcBlockProblem"]


@dataclass(frozen=True)
class RpcBlockProblem:
    """Everything one RPC bias adjustment needs (see the module docstring)."""

    observations: RpcReprojection
    point_names: tuple[str, ...]
    points_enu0: F64
    thetas0: tuple[F64, ...]
    gcp: GroundPrior | None = None
    bias_prior: BiasPrior | None = None

    def __post_init__(self) -> None:
        pts = np.asarray(self.points_enu0, dtype=float)
        j = len(self.point_names)
        if pts.shape != (j, 3):
            raise InvalidInputError(
                f"points_enu0 must be ({j}, 3) for {j} point names, got {pts.shape}"
            )
        if not np.isfinite(pts).all():
            bad = int(np.flatnonzero(~np.isfinite(pts).all(axis=1))[0])
            raise InvalidInputError(
                f"initial coordinates of point {self.point_names[bad]!r} are not finite"
            )
        if len(set(self.point_names)) != j:
            raise InvalidInputError("point names must be unique")
        obs = self.observations
        if obs.size and obs.point_index.max() >= j:
            raise InvalidInputError(
                f"observation point_index {int(obs.point_index.max())} out of range for {j} points"
            )
        pairs = obs.image_index * max(j, 1) + obs.point_index
        if np.unique(pairs).size != pairs.size:
            k = int(np.flatnonzero(np.bincount(np.unique(pairs, return_inverse=True)[1]) > 1)[0])
            raise InvalidInputError(
                f"duplicate observation (image, point) pair {divmod(int(np.unique(pairs)[k]), max(j, 1))}"
            )
        if len(self.thetas0) != len(obs.groups):
            raise InvalidInputError(
                f"thetas0: expected {len(obs.groups)} groups, got {len(self.thetas0)}"
            )
        th = []
        for g, (grp, t) in enumerate(zip(obs.groups, self.thetas0, strict=False)):
            a = np.asarray(t, dtype=float).ravel()
            if a.shape != (grp.n_params,):
                raise InvalidInputError(
                    f"thetas0[{g}] ({grp.name!r}): expected {grp.n_params} params, got {a.shape}"
                )
            th.append(a)
        if self.gcp is not None and self.gcp.size and self.gcp.point_index.max() >= j:
            raise InvalidInputError("GCP point_index out of range")
        if self.bias_prior is not None:
            for g, m in zip(self.bias_prior.groups, self.bias_prior.means, strict=False):
                if not 0 <= g < len(obs.groups) or m.shape != (obs.groups[g].n_params,):
                    raise InvalidInputError(
                        f"bias prior on group {g}: group out of range or wrong size {m.shape}"
                    )
        object.__setattr__(self, "points_enu0", pts)
        object.__setattr__(self, "thetas0", tuple(th))
        object.__setattr__(self, "point_names", tuple(self.point_names))

    # ------------------------------------------------------------------ construction helpers
    @classmethod
    def one_group_per_image(
        cls,
        frame: LocalFrame,
        models: Sequence[RpcModel],
        bias_model: BiasModel,
        image_index: ArrayLike,
        point_index: ArrayLike,
        uv_px: ArrayLike,
        sigma_px: ArrayLike,
        points_enu0: ArrayLike,
        point_names: Sequence[str] | None = None,
        gcp: GroundPrior | None = None,
        bias_prior: BiasPrior | None = None,
    ) -> RpcBlockProblem:
        """The common case: each image its own bias group (named after the image), zero start."""
        groups = []
        for m in models:
            e = m.extent()
            groups.append(
                BiasGroup(
                    m.name,
                    bias_model,
                    BiasFrame.for_extent(e.col_min, e.col_max, e.row_min, e.row_max),
                )
            )
        images = tuple(RpcImage(m, i) for i, m in enumerate(models))
        pts = np.asarray(points_enu0, dtype=float)
        names = (
            tuple(point_names)
            if point_names is not None
            else tuple(f"p{j}" for j in range(pts.shape[0]))
        )
        obs = RpcReprojection(
            frame,
            images,
            tuple(groups),
            np.asarray(image_index),
            np.asarray(point_index),
            np.asarray(uv_px),
            np.asarray(sigma_px),
        )
        return cls(obs, names, pts, tuple(np.zeros(g.n_params) for g in groups), gcp, bias_prior)

    def replace(self, **changes: object) -> RpcBlockProblem:
        """A copy with fields changed (e.g. another ``gcp`` subset or ``bias_prior``)."""
        return dataclasses.replace(self, **changes)  # type: ignore[arg-type]

    # ------------------------------------------------------------------ layout
    @property
    def frame(self) -> LocalFrame:
        return self.observations.frame

    @property
    def groups(self) -> tuple[BiasGroup, ...]:
        return self.observations.groups

    @property
    def n_points(self) -> int:
        return len(self.point_names)

    @property
    def block_dims(self) -> tuple[int, ...]:
        return tuple(g.n_params for g in self.groups)

    @property
    def param_names(self) -> tuple[str, ...]:
        """Qualified names of all bias parameters in solver order (group by group)."""
        return tuple(n for g in self.groups for n in g.param_names)

    def families(
        self, points_enu: ArrayLike, thetas: Sequence[ArrayLike], *, jacobians: bool = True
    ) -> list[LinearizedFamily]:
        """All factor families linearised at ``(points_enu, thetas)``: RPC, then GCP, then bias priors."""
        fams = self.observations.linearize(points_enu, thetas, jacobians=jacobians)
        if self.gcp is not None and self.gcp.size:
            fams.append(self.gcp.linearize(points_enu, jacobians=jacobians))
        if self.bias_prior is not None:
            fams.extend(self.bias_prior.linearize(thetas, jacobians=jacobians))
        return fams
