"""Errors of delivered satellite geometry and the image-space bias they cause.

A :class:`PerturbationSpec` gives the magnitude ranges of the navigation errors a vendor's
geometry carries; :func:`draw_pass_errors` and :func:`draw_view_offset` draw them (uniform
magnitudes, random signs) as the terms of a :class:`~blockgraph.sensors.pushbroom.PushbroomCorrection`
(orbital frame, ``tau = (t - t_ref) / t_scale``). :func:`affine_bias_truth` measures the bias
field a perturbed model's RPC has relative to the true model.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from blockgraph.errors import InvalidInputError
from blockgraph.sensors.pushbroom import PushbroomModel
from blockgraph.sensors.rpc.model import RpcModel

F64 = NDArray[np.float64]

__all__ = [
    "PerturbationSpec",
    "draw_pass_errors",
    "draw_view_offset",
    "affine_bias_truth",
    "check_range",
]


def check_range(name: str, r: tuple[float, float]) -> None:
    if len(r) != 2 or not np.isfinite(r).all() or not (0 <= r[0] <= r[1]):
        raise InvalidInputError(f"{name} must be (low, high) with 0 <= low <= high, got {r}")


@dataclass(frozen=True)
class PerturbationSpec:
    """Errors of the delivered geometry: magnitudes uniform in ``(low, high)``, random signs.

    ``attitude_offset_urad``: per view, roll and pitch boresight offsets (µrad; 1 µrad ≈ 0.5 m
    from 505 km); ``yaw_offset_urad``: per view yaw offset (a skew/rotation of the scene);
    ``attitude_drift_urad``: per pass, roll/pitch change from the pass centre to its end;
    ``position_offset_m``: per pass along/across/radial ephemeris offsets;
    ``position_drift_m``: per pass along/across ephemeris change from the pass centre to its end.
    """

    attitude_offset_urad: tuple[float, float] = (10.0, 40.0)
    yaw_offset_urad: tuple[float, float] = (50.0, 300.0)
    attitude_drift_urad: tuple[float, float] = (2.0, 10.0)
    position_offset_m: tuple[float, float] = (1.0, 8.0)
    position_drift_m: tuple[float, float] = (0.5, 4.0)

    def __post_init__(self) -> None:
        for name in (
            "attitude_offset_urad",
            "yaw_offset_urad",
            "attitude_drift_urad",
            "position_offset_m",
            "position_drift_m",
        ):
            check_range(f"PerturbationSpec.{name}", getattr(self, name))

    @classmethod
    def none(cls) -> PerturbationSpec:
        """No perturbation: the delivered RPCs fit the true geometry."""
        z = (0.0, 0.0)
        return cls(z, z, z, z, z)


def _signed_uniform(rng: np.random.Generator, r: tuple[float, float], size: int) -> F64:
    return rng.uniform(r[0], r[1], size) * rng.choice([-1.0, 1.0], size)


def draw_pass_errors(
    rng: np.random.Generator, p: PerturbationSpec, t_ref_s: float, t_scale_s: float
) -> tuple[F64, F64]:
    """Per-pass attitude drift (rad, (3,2)) and ephemeris offset+drift (m, (3,2))."""
    att = np.zeros((3, 2))
    att[:2, 1] = _signed_uniform(rng, p.attitude_drift_urad, 2) * 1e-6
    pos = np.zeros((3, 2))
    pos[:, 0] = _signed_uniform(rng, p.position_offset_m, 3)
    pos[:2, 1] = _signed_uniform(rng, p.position_drift_m, 2)
    return att, pos


def draw_view_offset(rng: np.random.Generator, p: PerturbationSpec) -> F64:
    """Per-view boresight offset (roll, pitch, yaw) in rad."""
    rp = _signed_uniform(rng, p.attitude_offset_urad, 2)
    yaw = _signed_uniform(rng, p.yaw_offset_urad, 1)
    return np.concatenate([rp, yaw]) * 1e-6


def affine_bias_truth(
    true_model: PushbroomModel, rpc: RpcModel, h_m: float, n: int = 15
) -> tuple[F64, F64, float, F64]:
    """Affine fit of the bias field ``true − rpc`` over an ``n × n`` image grid at height ``h_m``.

    Ground points: the grid localised through the TRUE model. Returns ``(a (3,), b (3,),
    residual_rms_px, mean (2,))`` in the :class:`~blockgraph.factors.bias.BiasFrame` normalisation
    of the image extent, evaluated at the RPC projection.
    """
    e = true_model.extent()
    cc, rr = np.meshgrid(np.linspace(e.col_min, e.col_max, n), np.linspace(e.row_min, e.row_max, n))
    c_true, r_true = cc.ravel(), rr.ravel()
    lon, lat = true_model.ground_from_image(c_true, r_true, h_m)
    c_rpc, r_rpc = rpc.image_from_ground(lon, lat, h_m)
    ok = np.isfinite(c_rpc) & np.isfinite(r_rpc)
    col0, row0 = 0.5 * (e.col_min + e.col_max), 0.5 * (e.row_min + e.row_max)
    scale = 0.5 * max(e.width_px, e.height_px)
    basis = np.column_stack(
        [np.ones(ok.sum()), (c_rpc[ok] - col0) / scale, (r_rpc[ok] - row0) / scale]
    )
    dc, dr = (c_true - c_rpc)[ok], (r_true - r_rpc)[ok]
    a = np.linalg.lstsq(basis, dc, rcond=None)[0]
    b = np.linalg.lstsq(basis, dr, rcond=None)[0]
    res = np.hypot(dc - basis @ a, dr - basis @ b)
    return a, b, float(np.sqrt(np.mean(res**2))), np.array([dc.mean(), dr.mean()])
