"""RPC reprojection factors with image-space bias: vectorised residuals, analytic Jacobians, GTSAM adapter.

For observation k of ground point j in image i (bias group g = group of i)::

    (col, row) = RPC_i(lon, lat, h),  (lon, lat, h) = geodetic_from_enu(X_j)
    predicted  = (col, row) + Δ_g((col, row) + offset_i; theta_g)      # px
    residual_k = (measured_k - predicted) / sigma_k                     # whitened, order (col, row)

Variables and tangent order:

* ``X_j``: ground point in the block's :class:`~blockgraph.frames.geodesy.LocalFrame` (ENU metres;
  tangent order E, N, U; never degrees);
* ``theta_g``: the bias group's parameters in :class:`~blockgraph.factors.bias.BiasModel` order, px.

Jacobians: ``d predicted / d X = (I + dΔ/d(col,row)) · dRPC/d(lon,lat,h) · d(lon,lat,h)/dX`` and
``d predicted / d theta = dΔ/dtheta``; the family's Jacobians are ``-(1/sigma)`` times these.

:class:`RpcReprojection` evaluates all K observations in one vectorised pass (one RPC call per
image). :func:`rpc_custom_factor` wraps one observation as a ``gtsam.CustomFactor`` so the same
model can sit in a ``gtsam.NonlinearFactorGraph`` (slow: see DEVELOPERS.md; used for references
and small graphs only). The GTSAM error is ``predicted - measured`` in px (GTSAM's ``h(x) - z``
convention), whitened by the factor's isotropic noise model.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from blockgraph.errors import InvalidInputError
from blockgraph.factors.bias import BiasGroup, BiasModel, evaluate_bias
from blockgraph.factors.linearized import LinearizedFamily
from blockgraph.frames.geodesy import LocalFrame
from blockgraph.sensors.rpc.model import RpcModel, project_many

# rows per image (on average over the images with rows) up to which the RPC stage is one
# vectorised pass over all images (project_many) rather than a call per image: measured here
# on 60 images, 11x faster at 100 rows, 2x at 2 000, equal at ~5 000 (~80 per image); at most
# SMALL_ROWS_MAX rows (its gathered coefficients, ~1.6 kB a row, stay small)
SMALL_ROWS_PER_IMAGE = 64
SMALL_ROWS_MAX = 8192

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]

__all__ = ["RpcImage", "RpcReprojection", "RpcPrediction", "rpc_custom_factor", "predict_one"]


@dataclass(frozen=True)
class RpcImage:
    """An image of the block: its RPC, the index of its bias group and its offset into the group.

    ``offset_px = (sx, sy)`` maps the image's (col, row) into the group's image coordinates
    (virtual strip); zero when the image is its own group.
    """

    model: RpcModel
    group: int
    offset_px: tuple[float, float] = (0.0, 0.0)

    @property
    def name(self) -> str:
        return self.model.name


@dataclass(frozen=True)
class RpcPrediction:
    """Predicted image coordinates of K observations and, optionally, their Jacobians.

    ``predicted_px (K, 2)`` (col, row); ``jac_point_px (K, 2, 3)`` d predicted / d X_enu (px/m);
    ``jac_theta (K, 2, p_k)`` is returned per bias model as ``{model: (index (K_m,), (K_m, 2, p))}``;
    ``valid (K,)`` False where the RPC could not be evaluated.
    """

    predicted_px: F64
    valid: NDArray[np.bool_]
    jac_point_px: F64 | None = None
    jac_theta: dict[BiasModel, tuple[I64, F64]] | None = None


@dataclass(frozen=True)
class RpcReprojection:
    """K RPC observations of a block (see the module docstring for the residual).

    * ``images``: the block's images; ``groups``: the bias groups (global block index = position);
    * ``image_index (K,)``, ``point_index (K,)``: which image and ground point each observation is;
    * ``uv_px (K, 2)``: measured (col, row) in the internal pixel convention;
    * ``sigma_px (K,)``: isotropic image sigma per observation.
    """

    frame: LocalFrame
    images: tuple[RpcImage, ...]
    groups: tuple[BiasGroup, ...]
    image_index: I64
    point_index: I64
    uv_px: F64
    sigma_px: F64
    _by_image: tuple[I64, ...] = field(init=False, repr=False, compare=False)
    _group_index: I64 = field(init=False, repr=False, compare=False)
    _offset: F64 = field(init=False, repr=False, compare=False)
    _by_model: dict[BiasModel, I64] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        ii = np.asarray(self.image_index, dtype=np.int64)
        pj = np.asarray(self.point_index, dtype=np.int64)
        uv = np.asarray(self.uv_px, dtype=float)
        sg = np.broadcast_to(np.asarray(self.sigma_px, dtype=float), ii.shape).copy()
        k = ii.shape[0]
        if ii.ndim != 1 or pj.shape != (k,) or uv.shape != (k, 2):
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
            bad = int(np.flatnonzero(~np.isfinite(uv).all(axis=1))[0])
            raise InvalidInputError(
                f"observation {bad}: measured (col, row) is not finite: {uv[bad]}"
            )
        if not (np.isfinite(sg).all() and (sg > 0).all()):
            raise InvalidInputError("observations: sigma_px must be positive and finite")
        for i, im in enumerate(self.images):
            if not 0 <= im.group < len(self.groups):
                raise InvalidInputError(
                    f"image {i} ({im.name!r}): group {im.group} out of range [0, {len(self.groups)})"
                )
        for name, arr in (
            ("image_index", ii),
            ("point_index", pj),
            ("uv_px", uv),
            ("sigma_px", sg),
        ):
            object.__setattr__(self, name, arr)
        order = np.argsort(ii, kind="stable")
        bounds = np.searchsorted(ii[order], np.arange(len(self.images) + 1))
        object.__setattr__(
            self,
            "_by_image",
            tuple(order[bounds[i] : bounds[i + 1]] for i in range(len(self.images))),
        )
        gi = (
            np.array([im.group for im in self.images], dtype=np.int64)[ii]
            if k
            else np.zeros(0, np.int64)
        )
        object.__setattr__(self, "_group_index", gi)
        offs = np.array([im.offset_px for im in self.images], dtype=float).reshape(-1, 2)
        object.__setattr__(self, "_offset", offs[ii] if k else np.zeros((0, 2)))
        models = list(BiasModel)
        code = np.array([models.index(g.model) for g in self.groups], dtype=np.int64)
        by_model = {}
        for c, m in enumerate(models):
            sel = np.flatnonzero(code[gi] == c) if k else np.zeros(0, np.int64)
            if sel.size:
                by_model[m] = sel
        object.__setattr__(self, "_by_model", by_model)

    def appended(
        self, image_index: ArrayLike, point_index: ArrayLike, uv_px: ArrayLike, sigma_px: ArrayLike
    ) -> RpcReprojection:
        """These observations followed by new rows (validated like a new instance), in time
        proportional to the new rows plus a copy of the arrays: no re-sorting of the old rows
        (an incremental session grows its block a few observations at a time)."""
        new = RpcReprojection(self.frame, self.images, self.groups, np.asarray(image_index),
                              np.asarray(point_index), np.asarray(uv_px),
                              np.broadcast_to(np.asarray(sigma_px, dtype=float),
                                              np.shape(np.asarray(image_index))))  # fmt: skip
        k = self.size
        out = object.__new__(RpcReprojection)
        put = object.__setattr__
        for name in ("frame", "images", "groups"):
            put(out, name, getattr(self, name))
        for name in ("image_index", "point_index", "uv_px", "sigma_px", "_group_index", "_offset"):
            put(out, name, np.concatenate([getattr(self, name), getattr(new, name)]))
        put(out, "_by_image", tuple(np.concatenate([a, b + k]) for a, b in zip(self._by_image, new._by_image, strict=True)))  # fmt: skip
        by_model = {m: v.copy() for m, v in self._by_model.items()}
        for m, v in new._by_model.items():
            by_model[m] = np.concatenate([by_model[m], v + k]) if m in by_model else v + k
        put(out, "_by_model", by_model)
        return out

    @property
    def size(self) -> int:
        return int(self.image_index.shape[0])

    @property
    def group_index(self) -> I64:
        """Bias group (= global parameter block) of each observation, ``(K,)``."""
        return self._group_index

    def predict(
        self, points_enu: ArrayLike, thetas: Sequence[ArrayLike], *, jacobians: bool = True
    ) -> RpcPrediction:
        """Predicted (col, row) of every observation for ground points ``(J, 3)`` and group params."""
        cr, valid, jac_img = self.project_rpc(points_enu, jacobians=jacobians)
        return self.apply_bias(cr, valid, jac_img, thetas, jacobians=jacobians, reuse=True)

    def project_rpc(
        self, points_enu: ArrayLike, *, jacobians: bool = True
    ) -> tuple[F64, NDArray[np.bool_], F64 | None]:
        """The RPC stage alone: each observation's (col, row) ``(K, 2)`` through its image's RPC
        (no bias), ``valid (K,)`` and d(col, row)/dX_enu ``(K, 2, 3)`` (None without Jacobians)."""
        pts = np.asarray(points_enu, dtype=float)
        k = self.size
        lon, lat, h = self.frame.geodetic_from_enu(pts)
        jac_geo_enu = self.frame.jacobian_geodetic_from_enu(lon, lat, h) if jacobians else None
        if k <= min(
            SMALL_ROWS_MAX, SMALL_ROWS_PER_IMAGE * sum(1 for ix in self._by_image if ix.size)
        ):
            # few rows (a session's new tracks, their central-difference neighbours): one
            # vectorised pass over all images instead of one RPC call per image
            pj = self.point_index
            proj = project_many(tuple(im.model for im in self.images), self.image_index,
                                lon[pj], lat[pj], h[pj], jacobian=jacobians)  # fmt: skip
            cr = np.stack([proj.col, proj.row], axis=1)
            jac_many = None
            if jacobians and proj.jac_geodetic is not None and jac_geo_enu is not None:
                jac_many = np.matmul(proj.jac_geodetic, jac_geo_enu[pj])
            return cr, proj.valid, jac_many
        cr = np.full((k, 2), np.nan)
        valid = np.zeros(k, dtype=bool)
        jac_img = np.full((k, 2, 3), np.nan) if jacobians else None
        for i, idx_i in enumerate(self._by_image):
            if idx_i.size == 0:
                continue
            # observations stored image by image: write a slice, not a scattered index
            contiguous = int(idx_i[-1]) - int(idx_i[0]) + 1 == idx_i.size
            idx = slice(int(idx_i[0]), int(idx_i[-1]) + 1) if contiguous else idx_i
            pj = self.point_index[idx]
            proj = self.images[i].model.project(lon[pj], lat[pj], h[pj], jacobian=jacobians)
            cr[idx, 0] = proj.col
            cr[idx, 1] = proj.row
            valid[idx] = proj.valid
            if jac_img is not None and proj.jac_geodetic is not None and jac_geo_enu is not None:
                jac_img[idx] = np.matmul(proj.jac_geodetic, jac_geo_enu[pj])
        return cr, valid, jac_img

    def apply_bias(
        self,
        cr_px: F64,
        valid: NDArray[np.bool_],
        jac_img: F64 | None,
        thetas: Sequence[ArrayLike],
        *,
        jacobians: bool = True,
        reuse: bool = False,
    ) -> RpcPrediction:
        """The bias stage: the prediction from the RPC stage's :meth:`project_rpc` outputs (or a
        first-order prediction of them, as an incremental session keeps) and the group params.

        ``reuse``: the returned point Jacobian may be ``jac_img`` itself, updated in place.
        """
        k = self.size
        cr = cr_px
        predicted = cr.copy()
        jac_point = None
        if jacobians and jac_img is not None:
            jac_point = jac_img if reuse else jac_img.copy()
        jac_theta: dict[BiasModel, tuple[I64, F64]] | None = {} if jacobians else None
        for model, sel in self._by_model.items():
            ix = _rows(sel, k)
            g = self._group_index[ix]
            th = _gather_theta(
                thetas,
                g,
                model.n_params,
                [q for q, grp in enumerate(self.groups) if grp.model is model],
            )
            fr = np.array(
                [(q.frame.col0_px, q.frame.row0_px, q.frame.scale_px) for q in self.groups]
            )[g]
            f0, f1, fs = fr[:, 0], fr[:, 1], fr[:, 2]
            delta, d_th, d_cr = evaluate_bias(
                model, f0, f1, fs, cr[ix] + self._offset[ix], th, jacobians=jacobians
            )
            predicted[ix] += delta
            if (
                jacobians
                and jac_point is not None
                and d_cr is not None
                and d_th is not None
                and jac_theta is not None
            ):
                jac_point[ix] += np.matmul(d_cr, jac_point[ix])
                jac_theta[model] = (sel, d_th)
        return RpcPrediction(
            predicted_px=predicted, valid=valid, jac_point_px=jac_point, jac_theta=jac_theta
        )

    def residual_px(self, points_enu: ArrayLike, thetas: Sequence[ArrayLike]) -> F64:
        """``measured - predicted`` in px, ``(K, 2)`` (NaN where the RPC is invalid)."""
        return self.uv_px - self.predict(points_enu, thetas, jacobians=False).predicted_px

    def linearize(
        self, points_enu: ArrayLike, thetas: Sequence[ArrayLike], *, jacobians: bool = True
    ) -> list[LinearizedFamily]:
        """Whitened families, one per bias model present (all of one model share ``p``).

        Each family's ``block_index`` is the bias group index; invalid rows are zeroed and
        flagged in ``valid``.
        """
        return self.families_from(self.predict(points_enu, thetas, jacobians=jacobians))

    def families_from(self, pred: RpcPrediction) -> list[LinearizedFamily]:
        """:meth:`linearize`'s whitened families from a prediction of every observation."""
        jacobians = pred.jac_point_px is not None
        inv_s = 1.0 / self.sigma_px
        res = (self.uv_px - pred.predicted_px) * inv_s[:, None]
        ok = pred.valid & np.isfinite(res).all(axis=1)
        k = self.size
        fams = []
        # One pass per array (a slice when one bias model covers every observation, and no
        # masking when every row is valid): at 1M observations each extra gather or ``where``
        # over the (K, 2, 3) / (K, 2, p) Jacobians costs ~0.1 s per linearisation.
        for model, sel in self._by_model.items():
            ix = _rows(sel, k)
            oks = ok[ix]
            all_ok = bool(oks.all())
            r = res[ix] if all_ok else np.where(oks[:, None], res[ix], 0.0)
            jp = jt = None
            if jacobians and pred.jac_point_px is not None and pred.jac_theta is not None:
                neg_s = -inv_s[ix, None, None]
                jp = pred.jac_point_px[ix] * neg_s
                jt = pred.jac_theta[model][1] * neg_s
                if not all_ok:
                    jp = np.where(oks[:, None, None], jp, 0.0)
                    jt = np.where(oks[:, None, None], jt, 0.0)
            fams.append(
                LinearizedFamily(
                    name=f"rpc:{model.value}",
                    residual=r,
                    point_index=self.point_index[ix] if jp is not None else None,
                    jac_point=jp,
                    block_index=self._group_index[ix] if jt is not None else None,
                    jac_block=jt,
                    robust=True,
                    valid=oks,
                )
            )
        return fams

    def family_rows(self) -> dict[BiasModel, I64]:
        """Observation indices (into this set) of each family returned by :meth:`linearize`, in order."""
        return dict(self._by_model)


def _rows(sel: I64, k: int) -> I64 | slice:
    """``sel`` (sorted, distinct observation indices) as a slice when it is every observation."""
    return slice(None) if sel.size == k else sel


def _gather_theta(thetas: Sequence[ArrayLike], g: I64, p: int, groups: Sequence[int]) -> F64:
    """Per-observation theta ``(K, p)`` for observations of groups ``g``, all of one model whose
    groups are ``groups`` (each of those must carry ``p`` parameters)."""
    table = np.zeros((len(thetas), p))
    for q in groups:
        a = np.asarray(thetas[q], dtype=float)
        if a.shape != (p,):
            raise InvalidInputError(f"bias group {q}: theta must have shape ({p},), got {a.shape}")
        table[q] = a
    return table[g]


def predict_one(
    image: RpcImage, group: BiasGroup, frame: LocalFrame, point_enu: ArrayLike, theta: ArrayLike
) -> tuple[F64, F64, F64]:
    """One observation's predicted (col, row), d/dX_enu (2, 3) and d/dtheta (2, p)."""
    obs = RpcReprojection(
        frame=frame,
        images=(RpcImage(image.model, 0, image.offset_px),),
        groups=(group,),
        image_index=np.zeros(1, np.int64),
        point_index=np.zeros(1, np.int64),
        uv_px=np.zeros((1, 2)),
        sigma_px=np.ones(1),
    )
    pred = obs.predict(np.asarray(point_enu, dtype=float).reshape(1, 3), [theta])
    assert pred.jac_point_px is not None and pred.jac_theta is not None
    return pred.predicted_px[0], pred.jac_point_px[0], pred.jac_theta[group.model][1][0]


def rpc_custom_factor(
    image: RpcImage,
    group: BiasGroup,
    frame: LocalFrame,
    uv_px: ArrayLike,
    sigma_px: float,
    bias_key: int,
    point_key: int,
):  # -> gtsam.CustomFactor (gtsam imported lazily: factors must import without it for numpy users)
    """One observation as a ``gtsam.CustomFactor`` on ``(bias_key: Vector p, point_key: Point3)``.

    Error ``predicted - measured`` (px) with an isotropic ``sigma_px`` noise model. Slow inside
    GTSAM's C++ optimizers (they copy the whole Values per callback); reference use only.
    """
    import gtsam

    z = np.asarray(uv_px, dtype=float).reshape(2)

    def error(this: gtsam.CustomFactor, values: gtsam.Values, jacobians: list | None) -> F64:
        theta = values.atVector(bias_key)
        x = np.asarray(values.atPoint3(point_key), dtype=float)
        pred, jx, jt = predict_one(image, group, frame, x, theta)
        if jacobians is not None:
            jacobians[0] = jt
            jacobians[1] = jx
        return pred - z

    noise = gtsam.noiseModel.Isotropic.Sigma(2, float(sigma_px))
    return gtsam.CustomFactor(noise, [bias_key, point_key], error)
