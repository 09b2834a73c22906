"""RPC models corrected by an image-space bias, and writing the correction back into RPC00B.

A corrected model is ``image = RPC(ground) + Δ(RPC(ground))``: the bias ``Δ (dcol, drow)`` is a
function of the RPC-projected coordinates (as in :mod:`blockgraph.factors.bias`).

Write-back (:func:`write_back`) is exact where the algebra allows:

* a correction that moves each axis along itself only — a shift, or the affine's ``a1`` / ``b2``
  terms (``Δcol = a0 + a1·u``, ``Δrow = b0 + b2·v``; the bias models' bases are in
  :mod:`blockgraph.factors.bias`): new offsets and scales, always exact;
* a full affine when line and sample share one denominator: the numerators mix, exact;
* otherwise (different denominators, second-order polynomials) the corrected model is refitted
  over a 3-D grid with :func:`blockgraph.sensors.rpc.fit.fit_rpc`.

In every case the result is checked against the corrected model on a dense 3-D check grid and the
maximum difference in pixels is returned.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from blockgraph.errors import InvalidInputError
from blockgraph.sensors.base import ImageExtent, as_float_arrays
from blockgraph.sensors.rpc.model import RpcModel

F64 = NDArray[np.float64]
BiasFunction = Callable[[F64, F64], tuple[F64, F64]]

__all__ = ["CorrectedRpc", "affine_bias", "rpc_with_image_affine", "write_back", "WriteBack"]


def affine_bias(affine_px: ArrayLike) -> BiasFunction:
    """A bias function from ``affine_px (2, 3)``: ``[dcol, drow] = affine_px @ [1, col, row]``."""
    a = np.asarray(affine_px, dtype=float)
    if a.shape != (2, 3) or not np.isfinite(a).all():
        raise InvalidInputError(f"affine_px must be a finite (2, 3) array, got shape {a.shape}")

    def bias(col: F64, row: F64) -> tuple[F64, F64]:
        return a[0, 0] + a[0, 1] * col + a[0, 2] * row, a[1, 0] + a[1, 1] * col + a[1, 2] * row

    return bias


@dataclass(frozen=True)
class CorrectedRpc:
    """A SensorModel: ``rpc`` followed by the image-space correction ``bias``.

    ``affine_px`` (2, 3) is kept when the bias is affine so that write-back can be exact.
    """

    rpc: RpcModel
    bias: BiasFunction
    affine_px: F64 | None = None
    name: str = ""
    image_extent: ImageExtent | None = None  #: the image's pixel domain (default: the RPC's box)

    def __post_init__(self) -> None:
        if not self.name:
            object.__setattr__(self, "name", self.rpc.name)

    @classmethod
    def from_affine(
        cls,
        rpc: RpcModel,
        affine_px: ArrayLike,
        name: str = "",
        image_extent: ImageExtent | None = None,
    ) -> CorrectedRpc:
        a = np.asarray(affine_px, dtype=float)
        return cls(rpc=rpc, bias=affine_bias(a), affine_px=a, name=name, image_extent=image_extent)

    def extent(self) -> ImageExtent:
        return self.image_extent if self.image_extent is not None else self.rpc.extent()

    def image_from_ground(
        self, lon_deg: ArrayLike, lat_deg: ArrayLike, h_m: ArrayLike
    ) -> tuple[F64, F64]:
        col, row = self.rpc.image_from_ground(lon_deg, lat_deg, h_m)
        dc, dr = self.bias(col, row)
        return col + dc, row + dr

    def uncorrect(
        self, col: ArrayLike, row: ArrayLike, *, tol_px: float = 1e-10, max_iterations: int = 50
    ) -> tuple[F64, F64]:
        """RPC coordinates ``(c0, r0)`` with ``(c0, r0) + Δ(c0, r0) = (col, row)`` (fixed point)."""
        c, r = as_float_arrays(col, row)
        c0, r0 = c.copy(), r.copy()
        for _ in range(max_iterations):
            dc, dr = self.bias(c0, r0)
            c1, r1 = c - dc, r - dr
            step = np.nanmax(np.abs(np.concatenate([c1 - c0, r1 - r0]))) if c.size else 0.0
            c0, r0 = c1, r1
            if not step > tol_px:
                break
        return c0, r0

    def ground_from_image(self, col: ArrayLike, row: ArrayLike, h_m: ArrayLike) -> tuple[F64, F64]:
        c0, r0 = self.uncorrect(col, row)
        return self.rpc.ground_from_image(c0, r0, h_m)


def rpc_with_image_affine(rpc: RpcModel, affine_px: ArrayLike) -> RpcModel | None:
    """The RPC equal to ``rpc + affine`` exactly, or None when the algebra does not allow it."""
    a = np.asarray(affine_px, dtype=float)
    (a0, a1, a2), (b0, b1, b2) = a
    if a2 == 0.0 and b1 == 0.0:  # each axis corrected along itself only: offsets and scales
        if 1.0 + a1 == 0.0 or 1.0 + b2 == 0.0:
            return None
        return rpc.replace(
            col_off=(1.0 + a1) * rpc.col_off + a0, col_scale=(1.0 + a1) * rpc.col_scale,
            row_off=(1.0 + b2) * rpc.row_off + b0, row_scale=(1.0 + b2) * rpc.row_scale,
        )  # fmt: skip
    if not np.array_equal(rpc.col_den, rpc.row_den):
        return None
    # col' = (1+a1)·col + a2·row + a0 with col = cs·Nc/D + co and row = rs·Nr/D + ro:
    # col' = [(1+a1)·cs·Nc + a2·rs·Nr] / D + (1+a1)·co + a2·ro + a0; keep scale cs.
    cs, rs = rpc.col_scale, rpc.row_scale
    col_num = ((1.0 + a1) * cs * rpc.col_num + a2 * rs * rpc.row_num) / cs
    row_num = (b1 * cs * rpc.col_num + (1.0 + b2) * rs * rpc.row_num) / rs
    return rpc.replace(
        col_num=col_num, row_num=row_num,
        col_off=(1.0 + a1) * rpc.col_off + a2 * rpc.row_off + a0,
        row_off=b1 * rpc.col_off + (1.0 + b2) * rpc.row_off + b0,
    )  # fmt: skip


@dataclass(frozen=True)
class WriteBack:
    """An adjusted RPC and how well it reproduces the corrected model (max over a 3-D check grid)."""

    rpc: RpcModel
    exact: bool
    max_error_px: float
    rms_error_px: float


def _check_grid(model: CorrectedRpc, n_xy: int = 21, n_h: int = 5) -> tuple[F64, F64, F64]:
    e = model.extent()
    cc, rr, hh = np.meshgrid(
        np.linspace(e.col_min, e.col_max, n_xy), np.linspace(e.row_min, e.row_max, n_xy),
        np.linspace(e.h_min_m, e.h_max_m, n_h), indexing="ij",
    )  # fmt: skip
    lon, lat = model.rpc.ground_from_image(cc.ravel(), rr.ravel(), hh.ravel())
    ok = np.isfinite(lon) & np.isfinite(lat)
    return lon[ok], lat[ok], hh.ravel()[ok]


def write_back(model: CorrectedRpc, *, name: str | None = None) -> WriteBack:
    """Write the correction into RPC00B coefficients (exactly when possible, else by refitting)."""
    rpc = None
    if model.affine_px is not None:
        rpc = rpc_with_image_affine(model.rpc, model.affine_px)
    exact = rpc is not None
    if rpc is None:
        from blockgraph.sensors.rpc.fit import fit_rpc

        rpc = fit_rpc(model, n_xy=21, n_h=7, name=name or model.name).rpc
    # The vendor image→ground RFM no longer matches the corrected image coordinates: drop it.
    rpc = rpc.replace(name=name or model.name, inverse=None)
    lon, lat, h = _check_grid(model)
    c1, r1 = model.image_from_ground(lon, lat, h)
    c2, r2 = rpc.image_from_ground(lon, lat, h)
    err = np.hypot(c2 - c1, r2 - r1)
    return WriteBack(
        rpc=rpc,
        exact=exact,
        max_error_px=float(np.max(err)),
        rms_error_px=float(np.sqrt(np.mean(err**2))),
    )
