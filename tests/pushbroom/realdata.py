"""Real physical models adjusted against GCPs simulated from a reference (the file's own RPC, or
the model itself for the usgscsm ISDs) after a known attitude perturbation (shared by
tests/pushbroom/test_realdata.py and benchmarks/pushbroom_realdata.py)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from blockgraph.analysis.pushbroom import PushbroomAdjustment, PushbroomOptions, adjust_pushbroom
from blockgraph.graphs.observations import GroundPoints, ImageObservations, PointRole
from blockgraph.graphs.pushbroom_block import PushbroomBlock
from blockgraph.sensors.pushbroom import PushbroomModel

F64 = NDArray[np.float64]

#: The perturbation (µrad): roll, pitch, yaw offsets and their drifts over the image (tau**1).
PERTURBATION_URAD = np.array([[30.0, -20.0, 50.0], [4.0, -3.0, 6.0]])


@dataclass(frozen=True)
class RealRun:
    adjustment: PushbroomAdjustment
    perturbation_urad: F64  # (3 * (order + 1),) in theta order
    recovered_urad: F64  # estimated theta (should be -perturbation)
    sigmas_urad: F64
    reference_vs_model_px: float  # RMS of reference - unperturbed model at the GCPs


def run_real(
    model: PushbroomModel,
    reference: Callable[[F64, F64, F64], tuple[F64, F64]],
    h_range_m: tuple[float, float],
    *,
    order: int = 1,
    n_gcp: int = 5,
    n_check: int = 6,
    seed: int = 0,
    image_sigma_px: float = 0.05,
    noise_px: float = 0.0,
) -> RealRun:
    """GCPs on an ``n_gcp``² image grid (random heights in ``h_range_m``), check points on an
    ``n_check``² grid, image coordinates from ``reference(lon, lat, h)`` (plus ``noise_px``), the
    model perturbed by :data:`PERTURBATION_URAD` (first ``order + 1`` rows), adjusted at ``order``."""
    rng = np.random.default_rng(seed)

    def grid(n: int, margin: float) -> tuple[F64, F64]:
        c = np.linspace(margin, 1 - margin, n) * (model.n_cols - 1)
        r = np.linspace(margin, 1 - margin, n) * (model.n_rows - 1)
        cc, rr = np.meshgrid(c, r)
        return cc.ravel(), rr.ravel()

    cg, rg = grid(n_gcp, 0.03)
    cc, rc = grid(n_check, 0.1)
    col = np.concatenate([cg, cc])
    row = np.concatenate([rg, rc])
    h = rng.uniform(*h_range_m, col.size)
    lon, lat = model.ground_from_image(col, row, h)
    c_ref, r_ref = reference(lon, lat, h)
    c_ref = (
        np.asarray(c_ref, float) + rng.normal(0, noise_px, col.size)
        if noise_px
        else np.asarray(c_ref, float)
    )
    r_ref = (
        np.asarray(r_ref, float) + rng.normal(0, noise_px, col.size)
        if noise_px
        else np.asarray(r_ref, float)
    )
    c_mod, r_mod = model.image_from_ground(lon, lat, h)
    ref_vs_model = float(np.sqrt(np.mean((c_ref - c_mod) ** 2 + (r_ref - r_mod) ** 2)))
    n = col.size
    ids = tuple(f"g{k}" if k < cg.size else f"c{k}" for k in range(n))
    roles = tuple(PointRole.GCP if k < cg.size else PointRole.CHECK for k in range(n))
    pts = GroundPoints(ids, roles, lon, lat, h, np.full(n, 0.01), np.full(n, 0.01))
    obs = ImageObservations((model.name,) * n, ids, c_ref, r_ref, np.full(n, image_sigma_px))
    pert = PERTURBATION_URAD[: order + 1]
    base = model.identity_correction(order, 0)
    vec = base.to_vector()
    vec[: 3 * (order + 1)] = pert.ravel() * 1e-6
    perturbed = model.with_correction(base.with_vector(vec))
    block = PushbroomBlock((perturbed,), pts, obs)
    adj = adjust_pushbroom(block, PushbroomOptions(attitude_order=order,
                                                   gcp_sigma_xy_m=0.01, gcp_sigma_h_m=0.01))  # fmt: skip
    est = adj.solution.estimates[0]
    return RealRun(
        adj,
        pert.ravel(),
        est.values[: 3 * (order + 1)],
        est.sigmas[: 3 * (order + 1)],
        ref_vs_model,
    )
