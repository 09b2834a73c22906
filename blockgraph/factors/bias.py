"""Image-space bias models for RPC images (Grodecki & Dial 2003), vectorised, with Jacobians.

Parameterisation
----------------
A bias *group* owns one parameter vector ``theta`` and may be shared by several images (a
virtual strip: scenes of one strip share one affine). Image ``i`` of a group maps its pixel
coordinates into the group's image coordinates by a fixed, known offset ``offset_px = (sx_i, sy_i)``
(zero for a group of one image)::

    (c_g, r_g) = (col, row) + offset_px                  # group image coordinates, px
    u = (c_g - frame.col0_px) / frame.scale_px            # normalised, about [-1, 1] over the image
    v = (r_g - frame.row0_px) / frame.scale_px

    Δcol = Σ_n a_n · φ_n(u, v)        Δrow = Σ_n b_n · φ_n(u, v)

``(col, row)`` is the RPC projection of the ground point (so ``RPC + bias`` stays a
ground→image model that can be written back into RPC coefficients). The basis ``φ`` per model:

==============  ==========================  ===================================
model           basis φ(u, v)               parameter names (theta order)
==============  ==========================  ===================================
SHIFT           1                           a0, b0
SHIFT_DRIFT     1, v                        a0, a2, b0, b2
AFFINE          1, u, v                     a0, a1, a2, b0, b1, b2
POLY2           1, u, v, u·v, u², v²        a0..a5, b0..b5
==============  ==========================  ===================================

``theta = [a..., b...]``: first all column coefficients, then all row coefficients. Every
parameter is in **pixels** (the displacement it causes at normalised coordinate 1, i.e. about the
image edge), so all parameters are of the same magnitude and the normal matrix is well
conditioned. Shift-drift is the shift plus a linear drift of both coordinates along the row
(= time) axis of a pushbroom scene. Index names follow the affine coefficient they equal
(``a2`` is the coefficient of ``v`` in every model), so a SHIFT_DRIFT ``a2`` and an AFFINE ``a2``
mean the same thing.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

import numpy as np
from numpy.typing import ArrayLike, NDArray

from blockgraph.errors import InvalidInputError, closest_key_hint

F64 = NDArray[np.float64]

__all__ = ["BiasModel", "BiasFrame", "BiasGroup", "bias_basis", "evaluate_bias"]


class BiasModel(Enum):
    """Image-space bias model (see the module docstring for the exact basis)."""

    SHIFT = "shift"
    SHIFT_DRIFT = "shift-drift"
    AFFINE = "affine"
    POLY2 = "poly2"

    @classmethod
    def parse(cls, text: str) -> BiasModel:
        """Parse ``shift|shift-drift|affine|poly2`` (case-insensitive, ``_`` accepted for ``-``)."""
        key = text.strip().lower().replace("_", "-")
        for m in cls:
            if m.value == key:
                return m
        raise InvalidInputError(
            f"unknown bias model {text!r}; expected one of {[m.value for m in cls]}"
            + closest_key_hint(key, [m.value for m in cls])
        )

    @property
    def basis_names(self) -> tuple[str, ...]:
        """Index suffix of each basis function (``"0"`` for 1, ``"1"`` for u, ...)."""
        return _BASIS_INDEX[self]

    @property
    def basis_functions(self) -> tuple[str, ...]:
        """The basis functions φ(u, v) in parameter order, as text (``"1"``, ``"u"``, ``"u*v"``,
        ``"u^2"``...): what report.json ``images.*.bias_frame.basis`` says."""
        return tuple(_BASIS_FUNCTIONS[s] for s in _BASIS_INDEX[self])

    @property
    def n_basis(self) -> int:
        return len(_BASIS_INDEX[self])

    @property
    def n_params(self) -> int:
        """Length of ``theta`` (column and row coefficients)."""
        return 2 * self.n_basis

    @property
    def param_names(self) -> tuple[str, ...]:
        return tuple(f"a{s}" for s in self.basis_names) + tuple(f"b{s}" for s in self.basis_names)


#: the function of each basis index (the affine's coefficient names: a0 · 1, a1 · u, a2 · v, ...)
_BASIS_FUNCTIONS = {"0": "1", "1": "u", "2": "v", "3": "u*v", "4": "u^2", "5": "v^2"}

_BASIS_INDEX: dict[BiasModel, tuple[str, ...]] = {
    BiasModel.SHIFT: ("0",),
    BiasModel.SHIFT_DRIFT: ("0", "2"),
    BiasModel.AFFINE: ("0", "1", "2"),
    BiasModel.POLY2: ("0", "1", "2", "3", "4", "5"),
}


@dataclass(frozen=True)
class BiasFrame:
    """Normalisation of a group's image coordinates: ``u = (c_g - col0_px) / scale_px`` etc."""

    col0_px: float
    row0_px: float
    scale_px: float

    def __post_init__(self) -> None:
        vals = (self.col0_px, self.row0_px, self.scale_px)
        if not np.all(np.isfinite(vals)):
            raise InvalidInputError(f"BiasFrame values must be finite, got {vals}")
        if self.scale_px <= 0:
            raise InvalidInputError(f"BiasFrame.scale_px must be positive, got {self.scale_px}")

    @classmethod
    def for_extent(
        cls, col_min: float, col_max: float, row_min: float, row_max: float
    ) -> BiasFrame:
        """Centre of the extent, scale = half its larger side (so |u|, |v| <= 1 inside)."""
        return cls(
            col0_px=0.5 * (col_min + col_max),
            row0_px=0.5 * (row_min + row_max),
            scale_px=0.5 * max(col_max - col_min, row_max - row_min),
        )


@dataclass(frozen=True)
class BiasGroup:
    """One bias parameter vector: its ``name`` (for reports and errors), model and frame."""

    name: str
    model: BiasModel
    frame: BiasFrame

    def __post_init__(self) -> None:
        if not isinstance(self.model, BiasModel):
            raise InvalidInputError(
                f"BiasGroup {self.name!r}: model must be a BiasModel, got {self.model!r}"
            )

    @property
    def n_params(self) -> int:
        return self.model.n_params

    @property
    def param_names(self) -> tuple[str, ...]:
        """Qualified names ``"<group>.<param>"`` in theta order."""
        return tuple(f"{self.name}.{p}" for p in self.model.param_names)


def bias_basis(model: BiasModel, u: ArrayLike, v: ArrayLike) -> tuple[F64, F64, F64]:
    """Basis ``φ (N, n)`` and its derivatives ``dφ/du (N, n)``, ``dφ/dv (N, n)``."""
    u = np.asarray(u, dtype=float)
    v = np.asarray(v, dtype=float)
    one, zero = np.ones_like(u), np.zeros_like(u)
    if model is BiasModel.SHIFT:
        cols = [(one, zero, zero)]
    elif model is BiasModel.SHIFT_DRIFT:
        cols = [(one, zero, zero), (v, zero, one)]
    elif model is BiasModel.AFFINE:
        cols = [(one, zero, zero), (u, one, zero), (v, zero, one)]
    elif model is BiasModel.POLY2:
        cols = [
            (one, zero, zero), (u, one, zero), (v, zero, one),
            (u * v, v, u), (u * u, 2 * u, zero), (v * v, zero, 2 * v),
        ]  # fmt: skip
    else:  # pragma: no cover - exhaustive over the enum
        raise InvalidInputError(f"unsupported bias model {model!r}")
    phi = np.stack([c[0] for c in cols], axis=-1)
    dphi_du = np.stack([c[1] for c in cols], axis=-1)
    dphi_dv = np.stack([c[2] for c in cols], axis=-1)
    return phi, dphi_du, dphi_dv


def evaluate_bias(
    model: BiasModel,
    frame_col0_px: ArrayLike,
    frame_row0_px: ArrayLike,
    frame_scale_px: ArrayLike,
    cr_group_px: ArrayLike,
    theta: ArrayLike,
    *,
    jacobians: bool = True,
) -> tuple[F64, F64 | None, F64 | None]:
    """Bias at N points of possibly different groups sharing one model.

    ``frame_*`` broadcast against N (per-observation frame of its group), ``cr_group_px (N, 2)``
    are group image coordinates (col, row), ``theta (N, 2n)`` each observation's group parameters.

    Returns ``delta_px (N, 2)`` (Δcol, Δrow), ``d_delta_d_theta (N, 2, 2n)`` and
    ``d_delta_d_cr (N, 2, 2)`` (rows Δcol, Δrow; columns col, row) — the last two None when
    ``jacobians`` is False.
    """
    cr = np.asarray(cr_group_px, dtype=float)
    th = np.asarray(theta, dtype=float)
    n = model.n_basis
    if cr.ndim != 2 or cr.shape[1] != 2:
        raise InvalidInputError(f"cr_group_px must have shape (N, 2), got {cr.shape}")
    if th.shape != (cr.shape[0], 2 * n):
        raise InvalidInputError(
            f"theta must have shape ({cr.shape[0]}, {2 * n}) for {model.value}, got {th.shape}"
        )
    s = np.asarray(frame_scale_px, dtype=float)
    u = (cr[:, 0] - np.asarray(frame_col0_px, dtype=float)) / s
    v = (cr[:, 1] - np.asarray(frame_row0_px, dtype=float)) / s
    if model is BiasModel.AFFINE:
        return _evaluate_affine(u, v, s, th, jacobians)
    phi, du, dv = bias_basis(model, u, v)
    a, b = th[:, :n], th[:, n:]
    delta = np.stack([np.einsum("kn,kn->k", a, phi), np.einsum("kn,kn->k", b, phi)], axis=-1)
    if not jacobians:
        return delta, None, None
    k = cr.shape[0]
    d_theta = np.zeros((k, 2, 2 * n))
    d_theta[:, 0, :n] = phi
    d_theta[:, 1, n:] = phi
    inv_s = np.broadcast_to(1.0 / s, (k,))
    d_cr = np.empty((k, 2, 2))
    d_cr[:, 0, 0] = np.einsum("kn,kn->k", a, du) * inv_s
    d_cr[:, 0, 1] = np.einsum("kn,kn->k", a, dv) * inv_s
    d_cr[:, 1, 0] = np.einsum("kn,kn->k", b, du) * inv_s
    d_cr[:, 1, 1] = np.einsum("kn,kn->k", b, dv) * inv_s
    return delta, d_theta, d_cr


def _evaluate_affine(u: F64, v: F64, s: F64, th: F64, jacobians: bool) -> tuple[F64, F64 | None, F64 | None]:  # fmt: skip
    """:func:`evaluate_bias` of the affine model written out (basis ``1, u, v``): the most used
    model, 3x faster than the generic basis products over 32k rows (measured)."""
    k = u.shape[0]
    delta = np.empty((k, 2))
    delta[:, 0] = th[:, 0] + th[:, 1] * u + th[:, 2] * v
    delta[:, 1] = th[:, 3] + th[:, 4] * u + th[:, 5] * v
    if not jacobians:
        return delta, None, None
    d_theta = np.zeros((k, 2, 6))
    d_theta[:, 0, 0] = 1.0
    d_theta[:, 0, 1] = u
    d_theta[:, 0, 2] = v
    d_theta[:, 1, 3] = 1.0
    d_theta[:, 1, 4] = u
    d_theta[:, 1, 5] = v
    inv_s = np.broadcast_to(1.0 / s, (k,))
    d_cr = np.empty((k, 2, 2))
    d_cr[:, 0, 0] = th[:, 1] * inv_s
    d_cr[:, 0, 1] = th[:, 2] * inv_s
    d_cr[:, 1, 0] = th[:, 4] * inv_s
    d_cr[:, 1, 1] = th[:, 5] * inv_s
    return delta, d_theta, d_cr
