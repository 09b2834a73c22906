"""Synthetic RPC00B models for tests: a near-affine ground→image map with mild curvature."""

from __future__ import annotations

import numpy as np

from blockgraph.sensors.rpc.model import RpcModel


def synthetic_rpc(
    rng: np.random.Generator,
    *,
    lon0: float = 13.4,
    lat0: float = 52.5,
    h0: float = 100.0,
    size_px: float = 20000.0,
    curvature: float = 1e-3,
    name: str = "synthetic",
) -> RpcModel:
    col_num = np.zeros(20)
    row_num = np.zeros(20)
    col_den = np.zeros(20)
    row_den = np.zeros(20)
    col_num[1], col_num[2], col_num[3] = 1.0, 0.05, 0.02
    row_num[1], row_num[2], row_num[3] = -0.04, -1.0, 0.15
    col_num[4:] = rng.normal(scale=curvature, size=16)
    row_num[4:] = rng.normal(scale=curvature, size=16)
    col_den[0] = row_den[0] = 1.0
    col_den[1:4] = rng.normal(scale=curvature, size=3)
    row_den[1:4] = rng.normal(scale=curvature, size=3)
    return RpcModel(
        col_num=col_num, col_den=col_den, row_num=row_num, row_den=row_den,
        lon_off=lon0, lon_scale=0.1, lat_off=lat0, lat_scale=0.08, h_off=h0, h_scale=500.0,
        col_off=size_px / 2, col_scale=size_px / 2, row_off=size_px / 2, row_scale=size_px / 2,
        name=name,
    )  # fmt: skip
