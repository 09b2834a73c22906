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
from blockgraph.graphs.observations import check_sigmas
from blockgraph.sensors.rpc.model import RpcModel

F64 = NDArray[np.float64]

__all__ = ["RpcBlockProblem", "check_problem_layout"]


def _check_finite_starts(names: Sequence[str], points_enu0: F64) -> None:
    """Every start ``(J, 3)`` finite, else an error naming the first point that is not."""
    if not np.isfinite(points_enu0).all():
        bad = int(np.flatnonzero(~np.isfinite(points_enu0).all(axis=1))[0])
        raise InvalidInputError(f"initial coordinates of point {names[bad]!r} are not finite")


def check_problem_layout(
    point_names: Sequence[str],
    points_enu0: ArrayLike,
    image_index: NDArray[np.int64],
    point_index: NDArray[np.int64],
    gcp: GroundPrior | None,
) -> F64:
    """The starts ``(J, 3)`` as floats, after checking the layout every adjustment problem shares:
    ``J`` finite starts with unique names, observation and GCP point indices in range, no
    (image, point) pair observed twice."""
    pts = np.asarray(points_enu0, dtype=float)
    j = len(point_names)
    if pts.shape != (j, 3):
        raise InvalidInputError(
            f"points_enu0 must be ({j}, 3) for {j} point names, got {pts.shape}"
        )
    _check_finite_starts(point_names, pts)
    if len(set(point_names)) != j:
        raise InvalidInputError("point names must be unique")
    if point_index.size and point_index.max() >= j:
        raise InvalidInputError(
            f"observation point_index {int(point_index.max())} out of range for {j} points"
        )
    pairs = image_index * max(j, 1) + point_index
    if np.unique(pairs).size != pairs.size:
        k = int(np.flatnonzero(np.bincount(np.unique(pairs, return_inverse=True)[1]) > 1)[0])
        raise InvalidInputError(
            f"duplicate observation (image, point) pair {divmod(int(np.unique(pairs)[k]), max(j, 1))}"
        )
    if gcp is not None and gcp.size and gcp.point_index.max() >= j:
        raise InvalidInputError("GCP point_index out of range")
    return pts


def _check_sigmas(
    observations: RpcReprojection,
    point_names: Sequence[str],
    gcp: GroundPrior | None,
    bias_prior: BiasPrior | None,
    first_row: int = 0,
) -> None:
    """The sigmas of the observation rows from ``first_row`` on, of the GCP priors and of the bias
    priors no smaller than a measurement can be (:func:`~blockgraph.graphs.observations.check_sigmas`;
    the factors accept any positive sigma, and 1e-300 overflowed the normal equations), each
    named by its image and point, GCP or bias group."""
    o = observations

    def row(q: int) -> str:
        k = first_row + q
        img = o.images[int(o.image_index[k])].name
        return f"observation ({img!r}, {point_names[int(o.point_index[k])]!r}): sigma_px"

    check_sigmas(o.sigma_px[first_row:], "px", row)
    if gcp is not None and gcp.size:
        pj = gcp.point_index
        check_sigmas(gcp.sigma_xy_m, "m", lambda q: f"GCP {point_names[int(pj[q])]!r}: sigma_xy_m")
        check_sigmas(gcp.sigma_h_m, "m", lambda q: f"GCP {point_names[int(pj[q])]!r}: sigma_h_m")
    if bias_prior is not None:
        for g, sg in zip(bias_prior.groups, bias_prior.sigmas, strict=True):
            name = o.groups[g].name if 0 <= g < len(o.groups) else str(g)
            check_sigmas(sg, "px", f"the bias prior on {name!r}: its sigma")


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
        obs = self.observations
        pts = check_problem_layout(self.point_names, self.points_enu0, obs.image_index, obs.point_index, self.gcp)  # fmt: skip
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
        if self.bias_prior is not None:
            for g, m in zip(self.bias_prior.groups, self.bias_prior.means, strict=False):
                if not 0 <= g < len(obs.groups) or m.shape != (obs.groups[g].n_params,):
                    raise InvalidInputError(
                        f"bias prior on group {g}: group out of range or wrong size {m.shape}"
                    )
        _check_sigmas(obs, self.point_names, self.gcp, self.bias_prior)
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

    def extended(
        self,
        observations: RpcReprojection,
        new_point_names: Sequence[str],
        new_points_enu0: ArrayLike,
        gcp: GroundPrior | None,
    ) -> RpcBlockProblem:
        """This problem grown by points appended after its own and observations appended after
        its own (``observations`` = ``self.observations.appended(...)``), and a new ``gcp``.

        Validates what is new (finite starts, unique names, in-range indices, no duplicate
        (image, point) pair among the new rows or with an old row) in time proportional to the
        new rows; the old part is not re-checked (it was when this problem was built).
        """
        k0, j0 = self.observations.size, self.n_points
        if (
            observations.size < k0
            or observations.groups is not self.observations.groups
            or observations.images is not self.observations.images
        ):
            raise InvalidInputError(
                "extended: observations must be the problem's own with rows appended"
            )
        names = tuple(self.point_names) + tuple(new_point_names)
        new_pts = np.asarray(new_points_enu0, dtype=float).reshape(-1, 3)
        if new_pts.shape[0] != len(new_point_names):
            raise InvalidInputError(
                f"extended: {len(new_point_names)} new point names but {new_pts.shape[0]} starts"
            )
        _check_finite_starts(new_point_names, new_pts)
        old_names = set(self.point_names)
        clash = [n for n in new_point_names if n in old_names]
        if clash or len(set(new_point_names)) != len(new_point_names):
            raise InvalidInputError(f"point names must be unique: {clash or list(new_point_names)}")
        j = len(names)
        ii, pj = observations.image_index[k0:], observations.point_index[k0:]
        if pj.size and pj.max() >= j:
            raise InvalidInputError(
                f"observation point_index {int(pj.max())} out of range for {j} points"
            )
        pairs = ii * max(j, 1) + pj
        imgs = observations.images

        def pair(q: int) -> str:
            return f"({imgs[int(ii[q])].name!r}, {names[int(pj[q])]!r})"

        u, first, counts = np.unique(pairs, return_index=True, return_counts=True)
        if (counts > 1).any():
            q = int(first[np.flatnonzero(counts > 1)[0]])
            raise InvalidInputError(f"observation {pair(q)} is given twice among the new observations")  # fmt: skip
        old_pts = np.unique(pj[pj < j0])
        if old_pts.size:
            rows = np.flatnonzero(np.isin(self.observations.point_index, old_pts))
            old_pairs = (
                self.observations.image_index[rows] * max(j, 1)
                + self.observations.point_index[rows]
            )
            again = np.flatnonzero(np.isin(pairs, old_pairs))
            if again.size:
                raise InvalidInputError(
                    f"observation {pair(int(again[0]))} is already in the block"
                    + (f" (and {again.size - 1} more)" if again.size > 1 else "")
                    + ": new observations add (image, point) pairs; to change a mark, re-solve"
                )  # fmt: skip
        # a mark far outside its image's RPC box (a typo), as the satellite block refuses it
        # (images whose observations lie mostly outside their box: crop RPCs, not tested)
        uv_new = observations.uv_px[k0:]
        for i in np.unique(ii).tolist():
            m = imgs[i].model
            sel = np.flatnonzero(ii == i)
            old = self.observations._by_image[i] if i < len(self.observations._by_image) else np.zeros(0, np.int64)  # fmt: skip
            if old.size:
                uo = self.observations.uv_px[old]
                if not m.box_describes(uo[:, 0], uo[:, 1]):
                    continue
            bad = sel[m.far_outside_box(uv_new[sel, 0], uv_new[sel, 1])]
            if bad.size:
                q = int(bad[0])
                raise InvalidInputError(
                    f"observation {pair(q)}: col {uv_new[q, 0]:.1f}, row {uv_new[q, 1]:.1f} lies far "
                    f"outside image {m.name!r} (its RPC describes {m.box_text()}): a mistyped "
                    "coordinate, col/row swapped or the wrong image"
                )  # fmt: skip
        if gcp is not None and gcp.size and gcp.point_index.max() >= j:
            raise InvalidInputError("GCP point_index out of range")
        _check_sigmas(observations, names, gcp, None, first_row=k0)
        out = object.__new__(RpcBlockProblem)
        put = object.__setattr__
        put(out, "observations", observations)
        put(out, "point_names", names)
        put(out, "points_enu0", np.concatenate([self.points_enu0, new_pts]))
        put(out, "thetas0", self.thetas0)
        put(out, "gcp", gcp)
        put(out, "bias_prior", self.bias_prior)
        return out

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
