"""Collinearity factors of rigorous pushbroom images: vectorised residuals and Jacobians.

For observation k of ground point j in image i (correction group g = group of i)::

    model_i(theta_g) = model_i with correction  base_i + M theta_g     (PushbroomCorrection vector)
    (col, row)       = model_i(theta_g).image_from_ecef(ecef_from_enu(X_j))
    residual_k       = (measured_k - (col, row)) / sigma_k               # whitened, order (col, row)

Variables and tangent order:

* ``X_j``: ground point in the block's :class:`~blockgraph.frames.geodesy.LocalFrame` (ENU metres;
  tangent order E, N, U);
* ``theta_g`` (:class:`CorrectionSet` order, well-scaled units): attitude polynomial coefficients
  ``roll_0, pitch_0, yaw_0, roll_1, …, yaw_N`` in **µrad** (coefficient k multiplies ``tau**k``,
  ``tau`` the group's time normalised to [-1, 1] over its images), then optionally the
  position bias ``along, across, radial`` in **m** (orbital frame, radial up), then optionally the
  look-angle scale in **ppm**. All are increments on the model's own correction ``base_i`` (the
  identity for vendor or nominal models), so the adjusted model is ``base_i + M theta_g``.

Residuals are exact (the model's own ground→image solver). Jacobians use the collinearity
geometry at the solved line time ``t`` and column ``c``: with the camera-frame direction
``d = R(t)ᵀ (P − S(t))`` and tangents ``tx = d_x/d_z, ty = d_y/d_z`` the image point satisfies
``F = [tx − s·ta(c), ty − s·tc(c)] = 0`` (``s`` = 1 + look-angle scale), so by the implicit
function theorem ``d(c, t)/dz = −A⁻¹ ∂F/∂z`` with ``A = ∂F/∂(c, t)`` and ``d row = dt / line
period``. ``∂F/∂P`` (``∂(tx, ty)/∂d · Rᵀ``), the attitude derivatives (rotation about the orbital
axes: ``∂d/∂a = −Rᵀ (Ω_a × (P − S))``; coefficient k's derivative is ``tau**k`` times the
constant's), the position derivatives (``∂d/∂S = −Rᵀ``) and ``∂F/∂s = −[ta, tc]`` are analytic;
``∂F/∂t`` is a central difference of the vectorised pose (two pose evaluations). Velocity aberration and refraction (when the model applies them) are
ignored in the Jacobians only — a relative error ~1e-5 that changes the LM path, not the optimum.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from blockgraph.errors import InvalidInputError
from blockgraph.factors.linearized import LinearizedFamily
from blockgraph.frames.geodesy import LocalFrame
from blockgraph.sensors.pushbroom import PushbroomCorrection, PushbroomModel, orbital_frame_ecef

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]

__all__ = [
    "CorrectionSet",
    "PushbroomImage",
    "PushbroomReprojection",
    "PushbroomPrediction",
    "CorrectionPrior",
    "pushbroom_custom_factor",
    "project_from_guess",
    "URAD",
    "PPM",
]

URAD = 1e-6  #: rad per µrad (attitude parameters)
PPM = 1e-6  #: look-angle scale per ppm

_ATT = ("roll", "pitch", "yaw")
_POS = ("along", "across", "radial")
_H_TIME_S = 1e-3  # central-difference step of the time derivative of the pose


@dataclass(frozen=True)
class CorrectionSet:
    """Which correction parameters are estimated (the layout of every group's theta).

    ``attitude_order``: roll/pitch/yaw polynomials of degree 0..N in normalised time (0 =
    constant offsets); ``position``: a constant along/across/radial position bias (m);
    ``look_scale``: a look-angle (focal length) scale (ppm).
    """

    attitude_order: int = 0
    position: bool = False
    look_scale: bool = False

    def __post_init__(self) -> None:
        if int(self.attitude_order) != self.attitude_order or not 0 <= self.attitude_order <= 8:
            raise InvalidInputError(
                f"CorrectionSet.attitude_order must be an integer in [0, 8], got {self.attitude_order}"
            )
        object.__setattr__(self, "attitude_order", int(self.attitude_order))

    @property
    def n_attitude(self) -> int:
        return 3 * (self.attitude_order + 1)

    @property
    def n_params(self) -> int:
        return self.n_attitude + 3 * self.position + self.look_scale

    @property
    def param_names(self) -> tuple[str, ...]:
        names = [f"{a}_{k}_urad" for k in range(self.attitude_order + 1) for a in _ATT]
        if self.position:
            names += [f"{p}_m" for p in _POS]
        if self.look_scale:
            names.append("look_scale_ppm")
        return tuple(names)

    def base_correction(self, time_ref_s: float, time_scale_s: float) -> PushbroomCorrection:
        """The identity correction this set adds to (orders large enough, the given time frame)."""
        return PushbroomCorrection.identity(time_ref_s, time_scale_s, self.attitude_order, 0)

    def embedding(self, base: PushbroomCorrection) -> F64:
        """``M (len(base.to_vector()), n_params)``: correction vector increment per theta (SI units)."""
        if base.attitude_order < self.attitude_order:
            raise InvalidInputError(
                f"base correction has attitude order {base.attitude_order} < {self.attitude_order}"
            )
        n_att_base = 3 * (base.attitude_order + 1)
        n_pos_base = 3 * (base.position_order + 1)
        m = np.zeros((n_att_base + n_pos_base + 1, self.n_params))
        m[np.arange(self.n_attitude), np.arange(self.n_attitude)] = URAD
        q = self.n_attitude
        if self.position:
            m[n_att_base + np.arange(3), q + np.arange(3)] = 1.0
            q += 3
        if self.look_scale:
            m[-1, q] = PPM
        return m


@dataclass(frozen=True)
class PushbroomImage:
    """An image of the block: its model, correction group and the correction it starts from.

    ``base`` must use the group's time frame (``time_ref_s``, ``time_scale_s``) so that scenes of
    one strip share polynomials; the model's own correction is replaced by ``base + M theta``.
    """

    model: PushbroomModel
    group: int
    base: PushbroomCorrection

    @property
    def name(self) -> str:
        return self.model.name


@dataclass(frozen=True)
class PushbroomPrediction:
    """``predicted_px (K, 2)`` (col, row), ``valid (K,)``; optionally ``jac_point_px (K, 2, 3)``
    (px per ENU metre) and ``jac_theta (K, 2, p)`` (px per theta unit)."""

    predicted_px: F64
    valid: NDArray[np.bool_]
    jac_point_px: F64 | None = None
    jac_theta: F64 | None = None


def _tangents_of_pose(points_ecef: F64, position: F64, rot: F64) -> tuple[F64, F64, F64]:
    """Camera-frame direction ``d (K, 3)`` and its tangents ``tx, ty`` for poses ``(K,3), (K,3,3)``."""
    d = np.einsum("kji,kj->ki", rot, points_ecef - position)
    with np.errstate(divide="ignore", invalid="ignore"):
        return d, d[:, 0] / d[:, 2], d[:, 1] / d[:, 2]


def _a_matrix(model: PushbroomModel, pe: F64, t: F64, col: F64) -> F64:
    """``A = dF/d(c, t) (K, 2, 2)`` of the collinearity condition (see the module docstring)."""
    s = 1.0 + model.correction.look_angle_scale
    _, _, dta, dtc = model.detector.tangents(col)
    pp, pm = model.pose_at_time(t + _H_TIME_S), model.pose_at_time(t - _H_TIME_S)
    _, txp, typ = _tangents_of_pose(pe, pp.position_ecef, pp.ecef_from_camera)
    _, txm, tym = _tangents_of_pose(pe, pm.position_ecef, pm.ecef_from_camera)
    a = np.empty((t.size, 2, 2))
    a[:, 0, 0], a[:, 1, 0] = -s * dta, -s * dtc
    a[:, 0, 1] = (txp - txm) / (2 * _H_TIME_S)
    a[:, 1, 1] = (typ - tym) / (2 * _H_TIME_S)
    return a


def project_from_guess(
    model: PushbroomModel,
    points_ecef: F64,
    guess_uv_px: F64,
    max_iterations: int = 12,
    a_matrix: F64 | None = None,
) -> tuple[F64, F64, NDArray[np.bool_]]:
    """Ground→image by Newton (chord) iterations on ``F(c, t) = 0`` from image guesses ``(K, 2)``.

    Exact for models without velocity aberration and refraction (callers use
    ``image_from_ecef`` for the others). Returns ``(col, row, converged)``; converged points
    agree with ``model.image_from_ecef`` to ~1e-8 px (the float noise of the condition).
    Costs ~3 + iterations pose evaluations instead of the bracketing scan's ~20; ``a_matrix``
    (``dF/d(c, t)`` near the solution, e.g. from the previous linearisation) saves two.
    """
    col = np.array(guess_uv_px[:, 0], dtype=float)
    t = model.time_from_row(guess_uv_px[:, 1]).astype(float)
    ok = np.isfinite(col) & np.isfinite(t)
    col, t = np.where(ok, col, 0.0), np.where(ok, t, model.time_from_row(np.zeros(1))[0])
    s = 1.0 + model.correction.look_angle_scale
    period = model.line_time.line_period_at(np.zeros(1))[0]
    with np.errstate(divide="ignore", invalid="ignore"):
        a = _a_matrix(model, points_ecef, t, col) if a_matrix is None else a_matrix
        det = a[:, 0, 0] * a[:, 1, 1] - a[:, 0, 1] * a[:, 1, 0]
        conv = np.zeros(col.shape, dtype=bool)
        for _ in range(max_iterations):
            pose = model.pose_at_time(t)
            _, tx, ty = _tangents_of_pose(points_ecef, pose.position_ecef, pose.ecef_from_camera)
            ta, tc, _, _ = model.detector.tangents(col)
            f0, f1 = tx - s * ta, ty - s * tc
            dc = -(a[:, 1, 1] * f0 - a[:, 0, 1] * f1) / det
            dt = -(-a[:, 1, 0] * f0 + a[:, 0, 0] * f1) / det
            col, t = col + dc, t + dt
            conv = (np.abs(dc) < 1e-7) & (np.abs(dt) < 1e-8 * period)  # float noise ~1e-8 px
            if np.all(conv | ~np.isfinite(dc) | ~np.isfinite(dt)):
                break
    row = np.atleast_1d(model.line_time.row_from_time(t))
    ok &= conv & np.isfinite(col) & np.isfinite(row)
    return col, row, ok


@dataclass(frozen=True)
class PushbroomReprojection:
    """K pushbroom observations of a block (see the module docstring for the residual).

    ``images``: the block's images (``group`` = global parameter block); ``n_groups``: number of
    correction groups; ``corrections``: the estimated parameter layout (shared by all groups);
    ``image_index (K,)``, ``point_index (K,)``, ``uv_px (K, 2)`` measured (col, row) in the
    internal convention, ``sigma_px (K,)`` isotropic image sigmas.
    """

    frame: LocalFrame
    images: tuple[PushbroomImage, ...]
    n_groups: int
    corrections: CorrectionSet
    image_index: I64
    point_index: I64
    uv_px: F64
    sigma_px: F64
    _by_image: tuple[I64, ...] = field(init=False, repr=False, compare=False)
    _embed: tuple[F64, ...] = field(init=False, repr=False, compare=False)
    # Last solution per image (K_i, 2): the warm start of the next projection (not data).
    _warm: dict[int, F64] = field(init=False, repr=False, compare=False)
    _warm_a: dict[int, F64] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        ii = np.asarray(self.image_index, dtype=np.int64).reshape(-1)
        k = ii.shape[0]
        pj = np.asarray(self.point_index, dtype=np.int64).reshape(-1)
        uv = np.asarray(self.uv_px, dtype=float)
        sg = np.broadcast_to(np.asarray(self.sigma_px, dtype=float), (k,)).copy()
        if pj.shape != (k,) or uv.shape != (k, 2):
            raise InvalidInputError(
                f"observations: image_index (K,), point_index (K,), uv_px (K, 2) expected, got {ii.shape}, {pj.shape}, {uv.shape}"
            )
        if k and (ii.min() < 0 or ii.max() >= len(self.images)):
            raise InvalidInputError(
                f"observations: image_index out of range [0, {len(self.images)})"
            )
        if k and pj.min() < 0:
            raise InvalidInputError("observations: negative point_index")
        if not np.isfinite(uv).all():
            raise InvalidInputError("observations: measured (col, row) must be finite")
        if not (np.isfinite(sg).all() and (sg > 0).all()):
            raise InvalidInputError("observations: sigma_px must be positive and finite")
        for i, im in enumerate(self.images):
            if not 0 <= im.group < self.n_groups:
                raise InvalidInputError(
                    f"image {i} ({im.name!r}): group {im.group} out of range [0, {self.n_groups})"
                )
            if im.model.ellipsoid != self.frame.ellipsoid:
                raise InvalidInputError(
                    f"image {im.name!r}: its ellipsoid {im.model.ellipsoid.name!r} differs from the block frame's {self.frame.ellipsoid.name!r}"
                )
        for name, arr in (("image_index", ii), ("point_index", pj), ("uv_px", uv), ("sigma_px", sg)):  # fmt: skip
            object.__setattr__(self, name, arr)
        order = np.argsort(ii, kind="stable")
        bounds = np.searchsorted(ii[order], np.arange(len(self.images) + 1))
        by_image = tuple(order[bounds[i] : bounds[i + 1]] for i in range(len(self.images)))
        object.__setattr__(self, "_by_image", by_image)
        object.__setattr__(
            self, "_embed", tuple(self.corrections.embedding(im.base) for im in self.images)
        )
        object.__setattr__(self, "_warm", {})
        object.__setattr__(self, "_warm_a", {})

    @property
    def size(self) -> int:
        return int(self.image_index.shape[0])

    @property
    def group_index(self) -> I64:
        """Correction group (= parameter block) of each observation, ``(K,)``."""
        groups = np.array([im.group for im in self.images], dtype=np.int64)
        return groups[self.image_index] if self.size else np.zeros(0, np.int64)

    def correction(self, image: int, theta: ArrayLike) -> PushbroomCorrection:
        """The correction of image ``image`` for its group's parameters ``theta`` (theta units)."""
        im = self.images[image]
        th = np.asarray(theta, dtype=float).reshape(-1)
        if th.shape != (self.corrections.n_params,):
            raise InvalidInputError(
                f"theta of image {im.name!r}: expected {self.corrections.n_params} values, got {th.shape}"
            )
        return im.base.with_vector(im.base.to_vector() + self._embed[image] @ th)

    def corrected_model(self, image: int, theta: ArrayLike) -> PushbroomModel:
        return self.images[image].model.with_correction(self.correction(image, theta))

    def predict(
        self, points_enu: ArrayLike, thetas: Sequence[ArrayLike], *, jacobians: bool = True
    ) -> PushbroomPrediction:
        """Predicted (col, row) of every observation for ground points ``(J, 3)`` and group thetas."""
        pts_ecef = self.frame.ecef_from_enu(np.asarray(points_enu, dtype=float).reshape(-1, 3))
        k, p = self.size, self.corrections.n_params
        pred = np.full((k, 2), np.nan)
        jac_x = np.full((k, 2, 3), np.nan) if jacobians else None
        jac_t = np.full((k, 2, p), np.nan) if jacobians else None
        for i, idx in enumerate(self._by_image):
            if idx.size == 0:
                continue
            model = self.corrected_model(i, thetas[self.images[i].group])
            pe = pts_ecef[self.point_index[idx]]
            col, row = self._project(i, model, pe, idx)
            pred[idx, 0], pred[idx, 1] = col, row
            if jacobians and jac_x is not None and jac_t is not None:
                jx, jt = self._jacobians(i, model, pe, col, row)
                jac_x[idx], jac_t[idx] = jx, jt
        valid = np.isfinite(pred).all(axis=1)
        if jac_x is not None and jac_t is not None:
            valid &= np.isfinite(jac_x).all(axis=(1, 2)) & np.isfinite(jac_t).all(axis=(1, 2))
        return PushbroomPrediction(pred, valid, jac_x, jac_t)

    def _project(self, i: int, model: PushbroomModel, pe: F64, idx: I64) -> tuple[F64, F64]:
        """Exact ground→image: warm-started Newton where valid, the model's solver elsewhere."""
        if model.velocity_aberration or model.atmospheric_refraction:
            return model.image_from_ecef(pe)
        guess = self._warm.get(i)
        if guess is None or guess.shape != (idx.size, 2):
            guess = self.uv_px[idx]
        a = self._warm_a.get(i)
        if a is not None and (a.shape != (idx.size, 2, 2) or not np.isfinite(a).all()):
            a = None
        col, row, ok = project_from_guess(model, pe, guess, a_matrix=a)
        if not ok.all():
            bad = np.flatnonzero(~ok)
            col[bad], row[bad] = model.image_from_ecef(pe[bad])
        good = np.isfinite(col) & np.isfinite(row)
        self._warm[i] = np.where(good[:, None], np.column_stack([col, row]), guess)
        return col, row

    def _jacobians(
        self, i: int, model: PushbroomModel, pe: F64, col: F64, row: F64
    ) -> tuple[F64, F64]:
        """``d(col,row)/dX_enu (K,2,3)`` and ``d(col,row)/dtheta (K,2,p)`` (see the module docstring)."""
        cs = self.corrections
        t = model.time_from_row(np.where(np.isfinite(row), row, 0.0))
        pose = model.pose_at_time(t)
        d, tx, ty = _tangents_of_pose(pe, pose.position_ecef, pose.ecef_from_camera)
        c_ok = np.where(np.isfinite(col), col, 0.0)
        ta, tc, _, _ = model.detector.tangents(c_ok)
        a = _a_matrix(model, pe, t, c_ok)  # dF/d(c, t)
        self._warm_a[i] = a  # the next projection's chord matrix
        with np.errstate(divide="ignore", invalid="ignore"):
            det = a[:, 0, 0] * a[:, 1, 1] - a[:, 0, 1] * a[:, 1, 0]
            a_inv = (
                np.stack(
                    [
                        np.stack([a[:, 1, 1], -a[:, 0, 1]], axis=1),
                        np.stack([-a[:, 1, 0], a[:, 0, 0]], axis=1),
                    ],
                    axis=1,
                )
                / det[:, None, None]
            )
        # dF/dP (K,2,3): d(tx,ty)/dd · R^T, then ENU.
        with np.errstate(divide="ignore", invalid="ignore"):
            dz = d[:, 2]
            dtan = np.zeros((t.size, 2, 3))
            dtan[:, 0, 0] = 1.0 / dz
            dtan[:, 1, 1] = 1.0 / dz
            dtan[:, 0, 2] = -d[:, 0] / dz**2
            dtan[:, 1, 2] = -d[:, 1] / dz**2
        dfdp = np.einsum("kab,kcb->kac", dtan, pose.ecef_from_camera)  # d/dP_ecef
        dfdx = dfdp @ self.frame.enu_from_ecef_rotation.T
        # dF/dtheta (K,2,p), analytic. The corrected rotation is O R(rpy) Oᵀ R0 (O the orbital
        # frame of the uncorrected ephemeris), so d rot / d angle_a = [O w_a]x rot with
        # w_roll = Rz Ry e_x, w_pitch = Rz e_y, w_yaw = e_z (orbital frame), hence
        # d d / d angle_a = -rotᵀ ((O w_a) x v), v = P - S; position: d d / d offset = -rotᵀ dS.
        # Coefficient k of a polynomial is tau**k times its constant term.
        base = model.correction
        tau = (t - base.time_ref_s) / base.time_scale_s
        dfdth = np.zeros((t.size, 2, cs.n_params))
        pos0, vel0 = model.ephemeris.state_at(t)
        orb = orbital_frame_ecef(pos0, vel0)
        rpy = base.attitude_rpy_at(t)
        cp, sp, cy, sy = np.cos(rpy[1]), np.sin(rpy[1]), np.cos(rpy[2]), np.sin(rpy[2])
        zero, one = np.zeros_like(cp), np.ones_like(cp)
        w = (
            np.stack([cy * cp, sy * cp, -sp], 1),
            np.stack([-sy, cy, zero], 1),
            np.stack([zero, zero, one], 1),
        )
        v = pe - pose.position_ecef
        rot = pose.ecef_from_camera
        for ax in range(3):
            omega = np.einsum("kij,kj->ki", orb, w[ax])
            dd = -np.einsum("kji,kj->ki", rot, np.cross(omega, v)) * URAD  # per µrad
            g = np.einsum("kab,kb->ka", dtan, dd)
            for order in range(cs.attitude_order + 1):
                dfdth[:, :, 3 * order + ax] = g * (tau**order)[:, None]
        q = cs.n_attitude
        if cs.position:
            for ax, sign in (
                (0, 1.0),
                (1, 1.0),
                (2, -1.0),
            ):  # along x_orb, across y_orb, radial -z_orb
                dd = -sign * np.einsum("kji,kj->ki", rot, orb[:, :, ax])
                dfdth[:, :, q + ax] = np.einsum("kab,kb->ka", dtan, dd)
            q += 3
        if cs.look_scale:
            dfdth[:, 0, q] = -ta * PPM
            dfdth[:, 1, q] = -tc * PPM
        period = model.line_time.line_period_at(np.where(np.isfinite(row), row, 0.0))
        to_px = np.zeros((t.size, 2, 2))  # d(col, row)/d(c, t)
        to_px[:, 0, 0] = 1.0
        to_px[:, 1, 1] = 1.0 / period
        g_cr = -np.einsum("kab,kbc->kac", to_px, a_inv)
        return g_cr @ dfdx, g_cr @ dfdth

    def residual_px(self, points_enu: ArrayLike, thetas: Sequence[ArrayLike]) -> F64:
        """``measured - predicted`` in px, ``(K, 2)`` (NaN where the projection failed)."""
        return self.uv_px - self.predict(points_enu, thetas, jacobians=False).predicted_px

    def linearize(
        self, points_enu: ArrayLike, thetas: Sequence[ArrayLike], *, jacobians: bool = True
    ) -> list[LinearizedFamily]:
        """One whitened family ``"pushbroom"`` (block index = correction group); invalid rows zeroed."""
        pred = self.predict(points_enu, thetas, jacobians=jacobians)
        inv_s = 1.0 / self.sigma_px
        res = (self.uv_px - pred.predicted_px) * inv_s[:, None]
        ok = pred.valid & np.isfinite(res).all(axis=1)
        r = np.where(ok[:, None], res, 0.0)
        jp = jt = None
        if jacobians and pred.jac_point_px is not None and pred.jac_theta is not None:
            jp = np.where(ok[:, None, None], -pred.jac_point_px * inv_s[:, None, None], 0.0)
            jt = np.where(ok[:, None, None], -pred.jac_theta * inv_s[:, None, None], 0.0)
        return [
            LinearizedFamily(
                name="pushbroom",
                residual=r,
                point_index=self.point_index if jp is not None else None,
                jac_point=jp,
                block_index=self.group_index if jt is not None else None,
                jac_block=jt,
                robust=True,
                valid=ok,
            )
        ]


@dataclass(frozen=True)
class CorrectionPrior:
    """Priors on single correction parameters: ``block_index (Q,)``, ``param_index (Q,)``,
    ``mean (Q,)`` and ``sigma (Q,)`` in theta units (µrad, m, ppm).

    ``residual_q = (mean_q - theta[block_q][param_q]) / sigma_q`` (whitened, one component);
    Jacobian ``-1/sigma_q`` at the parameter. Never robust.
    """

    block_index: I64
    param_index: I64
    mean: F64
    sigma: F64
    n_params: int

    def __post_init__(self) -> None:
        b = np.asarray(self.block_index, dtype=np.int64).reshape(-1)
        q = b.shape[0]
        pi = np.asarray(self.param_index, dtype=np.int64).reshape(q)
        mu = np.broadcast_to(np.asarray(self.mean, dtype=float), (q,)).copy()
        sg = np.broadcast_to(np.asarray(self.sigma, dtype=float), (q,)).copy()
        if q and (pi.min() < 0 or pi.max() >= self.n_params):
            raise InvalidInputError(
                f"CorrectionPrior: param_index out of range [0, {self.n_params})"
            )
        if not (np.isfinite(mu).all() and np.isfinite(sg).all() and (sg > 0).all()):
            raise InvalidInputError("CorrectionPrior: means must be finite and sigmas positive")
        for name, arr in (("block_index", b), ("param_index", pi), ("mean", mu), ("sigma", sg)):
            object.__setattr__(self, name, arr)

    @classmethod
    def on(
        cls, n_blocks: int, corrections: CorrectionSet, sigmas: dict[str, float]
    ) -> CorrectionPrior:
        """Zero-mean priors on every block for the parameters named in ``sigmas`` (theta names;
        a key ``"attitude"`` applies to every attitude coefficient)."""
        names = corrections.param_names
        blocks, params, sig = [], [], []
        for q, n in enumerate(names):
            s = sigmas.get(n, sigmas.get("attitude") if n.endswith("_urad") else None)
            if s is None:
                continue
            for b in range(n_blocks):
                blocks.append(b)
                params.append(q)
                sig.append(float(s))
        return cls(np.array(blocks, np.int64), np.array(params, np.int64), np.zeros(len(sig)),
                   np.array(sig), corrections.n_params)  # fmt: skip

    @property
    def size(self) -> int:
        return int(self.block_index.shape[0])

    def linearize(self, thetas: Sequence[ArrayLike], *, jacobians: bool = True) -> LinearizedFamily:
        th = np.array([np.asarray(thetas[b], dtype=float)[q] for b, q in zip(self.block_index, self.param_index, strict=True)])  # fmt: skip
        r = ((self.mean - th) / self.sigma)[:, None] if self.size else np.zeros((0, 1))
        jb = None
        if jacobians:
            jb = np.zeros((self.size, 1, self.n_params))
            jb[np.arange(self.size), 0, self.param_index] = -1.0 / self.sigma
        return LinearizedFamily(
            name="correction_prior",
            residual=r,
            block_index=self.block_index if jacobians else None,
            jac_block=jb,
            robust=False,
        )


def pushbroom_custom_factor(
    observations: PushbroomReprojection,
    k: int,
    theta_key: int,
    point_key: int,
):  # -> gtsam.CustomFactor (gtsam imported lazily: factors must import without it)
    """Observation ``k`` of ``observations`` as a ``gtsam.CustomFactor`` on
    ``(theta_key: Vector p, point_key: Point3 in the block's ENU frame)``.

    Error ``predicted - measured`` (px, GTSAM's ``h(x) - z``) with an isotropic noise model of the
    observation's sigma; Jacobians ``[d/dtheta (2, p), d/dX (2, 3)]`` from the vectorised factor.
    Slow inside GTSAM's C++ optimizers (a Python callback per factor, see DEVELOPERS.md): for
    references and small graphs only.
    """
    import gtsam

    image = observations.images[int(observations.image_index[k])]
    one = PushbroomReprojection(
        observations.frame, (PushbroomImage(image.model, 0, image.base),), 1,
        observations.corrections, np.zeros(1, np.int64), np.zeros(1, np.int64),
        observations.uv_px[k : k + 1], observations.sigma_px[k : k + 1],
    )  # fmt: skip
    z = observations.uv_px[k]

    def error(this: gtsam.CustomFactor, values: gtsam.Values, jacobians: list | None) -> F64:
        theta = values.atVector(theta_key)
        x = np.asarray(values.atPoint3(point_key), dtype=float).reshape(1, 3)
        pred = one.predict(x, [theta], jacobians=jacobians is not None)
        if jacobians is not None and pred.jac_theta is not None and pred.jac_point_px is not None:
            jacobians[0] = pred.jac_theta[0]
            jacobians[1] = pred.jac_point_px[0]
        return pred.predicted_px[0] - z

    noise = gtsam.noiseModel.Isotropic.Sigma(2, float(observations.sigma_px[k]))
    return gtsam.CustomFactor(noise, [theta_key, point_key], error)
