"""Truth containers of simulated satellite blocks: scenes, the block, strip products, RPC bias.

Built by :mod:`blockgraph.simulation.satellite`; written to disk by
:mod:`blockgraph.simulation.writers`. Conventions (bias sign, affine normalisation) are stated
in :mod:`blockgraph.simulation.satellite`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from enum import Enum
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from blockgraph.errors import InvalidInputError
from blockgraph.sensors.pushbroom import PushbroomCorrection, PushbroomModel
from blockgraph.sensors.rpc.fit import RpcFitResult
from blockgraph.sensors.rpc.model import RpcModel
from blockgraph.simulation.observations import SimulatedObservations, SimulatedPoints
from blockgraph.simulation.perturbation import check_range
from blockgraph.simulation.terrain import SyntheticTerrain

if TYPE_CHECKING:  # the specs live with the builders, which import this module
    from blockgraph.graphs import satellite_block as graphs_block
    from blockgraph.simulation.satellite import Kompsat3aSpec, Zy3BlockSpec

F64 = NDArray[np.float64]

__all__ = [
    "SatelliteView",
    "ObservationSpec",
    "SceneTruth",
    "SatelliteBlock",
    "rpc_bias_at_observations",
]


class SatelliteView(Enum):
    """Camera of a along-track stereo satellite: forward, nadir, backward (and single-camera)."""

    FORWARD = "fwd"
    NADIR = "nad"
    BACKWARD = "bwd"


@dataclass(frozen=True)
class ObservationSpec:
    """Ground points and image measurements of a satellite block.

    ``n_gcp, n_check`` surveyed points (survey noise drawn at ``gcp_sigma_xy_m, gcp_sigma_h_m``),
    ``n_tie`` tie points seen in at least ``min_tie_views`` images; ``sigma_px`` image noise;
    ``tie_blunder_fraction`` of the tie points and ``gcp_blunder_count`` GCPs get one blunder
    observation of magnitude ``blunder_px``; ``image_margin_px`` keeps observations off the border.
    """

    n_gcp: int = 100
    n_check: int = 50
    n_tie: int = 2000
    min_tie_views: int = 2
    gcp_sigma_xy_m: float = 0.5
    gcp_sigma_h_m: float = 1.0
    sigma_px: float = 0.3
    tie_blunder_fraction: float = 0.0
    gcp_blunder_count: int = 0
    blunder_px: tuple[float, float] = (5.0, 30.0)
    image_margin_px: float = 5.0

    def __post_init__(self) -> None:
        if (
            min(self.n_gcp, self.n_check, self.n_tie, self.gcp_blunder_count) < 0
            or self.min_tie_views < 2
        ):
            raise InvalidInputError("ObservationSpec counts must be >= 0 and min_tie_views >= 2")
        if not (self.sigma_px > 0 and self.gcp_sigma_xy_m > 0 and self.gcp_sigma_h_m > 0):
            raise InvalidInputError("ObservationSpec sigmas must be > 0")
        if not 0 <= self.tie_blunder_fraction <= 1:
            raise InvalidInputError("ObservationSpec.tie_blunder_fraction must be in [0, 1]")
        if self.gcp_blunder_count > self.n_gcp:
            raise InvalidInputError("ObservationSpec.gcp_blunder_count exceeds n_gcp")
        check_range("ObservationSpec.blunder_px", self.blunder_px)


@dataclass(frozen=True)
class SceneTruth:
    """One scene: its TRUE model, the perturbed model its RPC was fitted to, and the RPC.

    ``strip``: the strip (pass × view) it belongs to; ``first_strip_row``: strip row of its
    row 0 (so scene ``(col, row)`` is strip ``(col, row + first_strip_row)``);
    ``bias_affine_col_px, bias_affine_row_px (3,)``: affine fit of the RPC bias field (see the
    module docstring) and ``bias_affine_residual_px`` its RMS residual; ``bias_mean_px (2,)``
    the mean (col, row) bias over the scene.
    """

    name: str
    strip: str
    pass_index: int
    view: SatelliteView
    first_strip_row: int
    true_model: PushbroomModel
    perturbed_model: PushbroomModel
    rpc: RpcModel
    fit: RpcFitResult
    bias_affine_col_px: F64
    bias_affine_row_px: F64
    bias_affine_residual_px: float
    bias_mean_px: F64

    def __post_init__(self) -> None:
        if not (
            isinstance(self.true_model, PushbroomModel)
            and isinstance(self.perturbed_model, PushbroomModel)
            and isinstance(self.rpc, RpcModel)
        ):
            raise InvalidInputError(f"SceneTruth {self.name!r}: wrong model types")
        for f in ("bias_affine_col_px", "bias_affine_row_px", "bias_mean_px"):
            a = np.asarray(getattr(self, f), dtype=float)
            if a.shape != ((3,) if "affine" in f else (2,)) or not np.isfinite(a).all():
                raise InvalidInputError(f"SceneTruth {self.name!r}: bad {f} {a}")
            object.__setattr__(self, f, a)


@dataclass(frozen=True)
class SatelliteBlock:
    """A simulated satellite block with its truth.

    ``scenes (I,)``; ``points`` (J) and ``observations`` (K) with truth; ``rpc_bias_col_px,
    rpc_bias_row_px (K,)`` = true projection − delivered RPC projection of the TRUE ground point
    for each observation; ``corrections`` the perturbation of each strip (name → correction);
    ``strip_products`` one :class:`SceneTruth` per strip (the whole strip as one image, its RPC
    fitted to the perturbed strip model), see :meth:`as_strip_products`.
    """

    spec: Zy3BlockSpec | Kompsat3aSpec
    seed: int
    terrain: SyntheticTerrain
    scenes: tuple[SceneTruth, ...]
    points: SimulatedPoints
    observations: SimulatedObservations
    rpc_bias_col_px: F64
    rpc_bias_row_px: F64
    corrections: dict[str, PushbroomCorrection]
    strip_products: tuple[SceneTruth, ...] = ()

    def __post_init__(self) -> None:
        k = self.observations.size
        for f in ("rpc_bias_col_px", "rpc_bias_row_px"):
            a = np.asarray(getattr(self, f), dtype=float)
            if a.shape != (k,) or not np.isfinite(a).all():
                raise InvalidInputError(f"SatelliteBlock.{f} must be finite with shape ({k},)")
            a.setflags(write=False)
            object.__setattr__(self, f, a)
        names = [s.name for s in self.scenes]
        if len(set(names)) != len(names):
            raise InvalidInputError("SatelliteBlock scene names must be unique")
        if k and (
            self.observations.image_index.max() >= len(names)
            or self.observations.point_index.max() >= self.points.size
        ):
            raise InvalidInputError("SatelliteBlock observations index unknown scenes or points")

    @property
    def image_names(self) -> tuple[str, ...]:
        return tuple(s.name for s in self.scenes)

    @property
    def rpcs(self) -> tuple[RpcModel, ...]:
        return tuple(s.rpc for s in self.scenes)

    @property
    def strips(self) -> dict[str, str]:
        """Image name → strip name (the content of ``strips.csv``)."""
        return {s.name: s.strip for s in self.scenes}

    def delivered(self) -> graphs_block.SatelliteBlock:
        """What a user of this block receives, as the block to adjust: the delivered RPCs, the
        points as surveyed (roles, delivered coordinates and sigmas), the measured image
        observations (noise and blunders included) and the strips table, without the truth —
        ``adjust_satellite(sim.delivered())``."""
        from blockgraph.graphs.satellite_block import SatelliteBlock as Block

        return Block(
            self.rpcs,
            self.points.delivered(),
            self.observations.delivered(self.image_names, list(self.points.ids)),
            strips=self.strips,  # (virtual-strip scope needs them)
        )

    def as_strip_products(self) -> SatelliteBlock:
        """The same block delivered as strip products: one image (and RPC) per strip.

        Scene observations move to strip coordinates (``row + first_strip_row``); a point seen
        in the overlap of two scenes of one strip keeps the observation of the first scene.
        Points, noise and blunders are the scene block's; the RPC bias is recomputed against the
        strip RPCs. Raises if the block has no strip products.
        """
        if not self.strip_products:
            raise InvalidInputError("this satellite block has no strip products (single scenes)")
        strip_index = {p.name: i for i, p in enumerate(self.strip_products)}
        o = self.observations
        img = np.array(
            [strip_index[self.scenes[i].strip] for i in o.image_index.tolist()], dtype=np.int64
        )
        shift = np.array(
            [self.scenes[i].first_strip_row for i in o.image_index.tolist()], dtype=float
        )
        key = img * (int(o.point_index.max(initial=0)) + 1) + o.point_index
        _, first = np.unique(key, return_index=True)
        k = np.sort(first)
        moved = SimulatedObservations(
            img[k], o.point_index[k], o.col_px[k], o.row_px[k] + shift[k], o.col_true_px[k],
            o.row_true_px[k] + shift[k], o.sigma_px[k], o.blunder_col_px[k], o.blunder_row_px[k],
        )  # fmt: skip
        order = np.lexsort((moved.point_index, moved.image_index))
        moved = moved.select(order)
        bias_c, bias_r = rpc_bias_at_observations(self.strip_products, self.points, moved)
        return SatelliteBlock(
            self.spec,
            self.seed,
            self.terrain,
            self.strip_products,
            self.points,
            moved,
            bias_c,
            bias_r,
            self.corrections,
        )


def rpc_bias_at_observations(
    scenes: Sequence[SceneTruth], points: SimulatedPoints, obs: SimulatedObservations
) -> tuple[F64, F64]:
    """RPC bias at each observation: true projection − delivered RPC of the true ground point."""
    bias_c = np.empty(obs.size)
    bias_r = np.empty(obs.size)
    for i, s in enumerate(scenes):
        k = np.flatnonzero(obs.image_index == i)
        j = obs.point_index[k]
        c, r = s.rpc.image_from_ground(points.lon_deg[j], points.lat_deg[j], points.h_m[j])
        bias_c[k] = obs.col_true_px[k] - c
        bias_r[k] = obs.row_true_px[k] - r
    return bias_c, bias_r
