"""7-parameter Helmert (3D similarity) transforms and the check-point table.

``target = scale · R @ source + t``: ``R (3,3)`` a proper rotation, ``scale > 0``, ``t (3,)``.
Named ``target_from_source`` throughout, e.g. ``map_from_model`` takes an SfM model frame to
the local map (ENU) frame.

* :func:`similarity_closed_form`: Umeyama's (1991) closed form (equivalently Horn's), optionally
  with per-point scalar weights.
* :func:`similarity_least_squares`: Gauss–Newton weighted least squares with per-coordinate
  target sigmas ``(N, 3)`` (e.g. GCP horizontal / vertical sigmas), giving the a-posteriori
  variance factor and parameter sigmas; starts from the closed form. The scale is updated
  multiplicatively (``s · exp(ds)``) and a step that raises the cost is halved, so the scale stays
  positive (coplanar GCPs with a 50 m vertical sigma once drove ``s (1 + ds)`` to −1.6).
* :func:`similarity_robust`: least median of squares over 3-point subsets (every subset of a
  small set), then the least-squares fit of the points consistent with the best subset: one
  blunder among ≥ 4 points is rejected (a least-squares start is pulled towards it).
* :func:`check_table`: per point ``dE, dN, dH`` (estimate − reference, the sign of the report
  contract in :mod:`blockgraph.analysis.accuracy`), horizontal and vertical differences and their
  RMSEs, as in the UAV seed papers.
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import combinations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from blockgraph.errors import InvalidInputError, UnderconstrainedError
from blockgraph.frames.geodesy import LocalFrame

__all__ = [
    "Similarity3",
    "HelmertFit",
    "similarity_closed_form",
    "similarity_least_squares",
    "similarity_robust",
    "CheckTable",
    "check_table",
]

F64 = NDArray[np.float64]


def _skew(w: F64) -> F64:
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def _expm_so3(w: F64) -> F64:
    th = float(np.linalg.norm(w))
    k = _skew(w)
    if th < 1e-12:
        return np.eye(3) + k
    return np.eye(3) + np.sin(th) / th * k + (1.0 - np.cos(th)) / th**2 * (k @ k)


@dataclass(frozen=True)
class Similarity3:
    """``target = scale · rotation @ source + translation``."""

    scale: float
    rotation: F64
    translation: F64

    def __post_init__(self) -> None:
        r = np.array(self.rotation, dtype=float)
        t = np.array(self.translation, dtype=float).reshape(-1)
        if (
            r.shape != (3, 3)
            or t.shape != (3,)
            or not (np.isfinite(r).all() and np.isfinite(t).all())
        ):
            raise InvalidInputError(
                "Similarity3: rotation must be finite (3,3) and translation (3,)"
            )
        if np.abs(r.T @ r - np.eye(3)).max() > 1e-8 or np.linalg.det(r) < 0:
            raise InvalidInputError("Similarity3: rotation is not a proper rotation")
        if not (np.isfinite(self.scale) and self.scale > 0):
            raise InvalidInputError(f"Similarity3: scale must be positive, got {self.scale}")
        r.setflags(write=False)
        t.setflags(write=False)
        object.__setattr__(self, "rotation", r)
        object.__setattr__(self, "translation", t)
        object.__setattr__(self, "scale", float(self.scale))

    @classmethod
    def identity(cls) -> Similarity3:
        return cls(1.0, np.eye(3), np.zeros(3))

    def apply(self, points_source: ArrayLike) -> F64:
        """Transform ``points_source (N, 3)`` → ``(N, 3)`` in the target frame."""
        p = np.asarray(points_source, dtype=float)
        return self.scale * p @ self.rotation.T + self.translation

    def apply_rotation(self, world_from_cam_source: ArrayLike) -> F64:
        """Rotate camera orientations ``(N, 3, 3)`` (source world_from_cam → target world_from_cam)."""
        return np.einsum(
            "ab,nbc->nac", self.rotation, np.asarray(world_from_cam_source, dtype=float)
        )

    def inverse(self) -> Similarity3:
        rt = self.rotation.T
        return Similarity3(1.0 / self.scale, rt, -(rt @ self.translation) / self.scale)

    def compose(self, other: Similarity3) -> Similarity3:
        """``self ∘ other`` (apply ``other`` first)."""
        return Similarity3(
            self.scale * other.scale,
            self.rotation @ other.rotation,
            self.scale * self.rotation @ other.translation + self.translation,
        )


def _target_sigmas(sigma_target: ArrayLike | None, n: int) -> F64:
    """Per-coordinate target sigmas ``(n, 3)`` (default 1 m), positive and finite."""
    sig = (
        np.ones((n, 3))
        if sigma_target is None
        else np.broadcast_to(np.asarray(sigma_target, dtype=float), (n, 3))
    )
    if not (np.isfinite(sig).all() and (sig > 0).all()):
        raise InvalidInputError("sigma_target must be positive and finite")
    return sig


def _check_pairs(source: ArrayLike, target: ArrayLike) -> tuple[F64, F64]:
    s = np.asarray(source, dtype=float)
    t = np.asarray(target, dtype=float)
    if s.ndim != 2 or s.shape[1] != 3 or s.shape != t.shape:
        raise InvalidInputError(
            f"source and target must both be (N, 3), got {s.shape} and {t.shape}"
        )
    if not (np.isfinite(s).all() and np.isfinite(t).all()):
        raise InvalidInputError("source and target points must be finite")
    if len(s) < 3:
        raise UnderconstrainedError(
            f"a 7-parameter similarity needs >= 3 points, got {len(s)}", ["helmert"]
        )
    sc = s - s.mean(axis=0)
    if np.linalg.matrix_rank(sc, tol=1e-9 * max(np.abs(sc).max(), 1e-300)) < 2:
        raise UnderconstrainedError(
            "the source points are collinear: rotation about their line is free",
            ["helmert.rotation"],
        )
    return s, t


def similarity_closed_form(
    source: ArrayLike, target: ArrayLike, weights: ArrayLike | None = None
) -> Similarity3:
    """Umeyama's closed-form similarity minimising ``Σ w_n ‖target_n − (s R source_n + t)‖²``.

    ``source, target (N, 3)``, N ≥ 3 non-collinear; ``weights (N,)`` non-negative (default 1).
    """
    s, t = _check_pairs(source, target)
    w = np.ones(len(s)) if weights is None else np.asarray(weights, dtype=float).reshape(-1)
    if w.shape != (len(s),) or not (np.isfinite(w).all() and (w >= 0).all() and w.sum() > 0):
        raise InvalidInputError("weights must be (N,) non-negative with a positive sum")
    w = w / w.sum()
    mu_s = w @ s
    mu_t = w @ t
    sc, tc = s - mu_s, t - mu_t
    cov = (tc * w[:, None]).T @ sc  # Σ w t s^T
    u, d, vt = np.linalg.svd(cov)
    sign = np.ones(3)
    if np.linalg.det(u) * np.linalg.det(vt) < 0:
        sign[2] = -1.0
    rot = u @ np.diag(sign) @ vt
    var_s = float(w @ (sc**2).sum(axis=1))
    # Umeyama: trace(D S) >= 0 since d is sorted descending and only d[2] may change sign.
    scale = float((d * sign).sum() / var_s)
    if not scale > 0:
        raise UnderconstrainedError(
            "the target points coincide (their spread is zero): no similarity", ["helmert.scale"]
        )
    return Similarity3(scale, rot, mu_t - scale * rot @ mu_s)


@dataclass(frozen=True)
class HelmertFit:
    """A weighted LS similarity with diagnostics.

    ``residuals (N, 3)`` target − transformed source (m); ``sigma0`` a-posteriori standard
    deviation of unit weight; ``sigmas (7,)`` for (tx, ty, tz [m], rx, ry, rz [rad, small
    rotations applied on the left], scale [-]); ``iterations``.
    """

    transform: Similarity3
    residuals: F64
    sigma0: float
    sigmas: F64
    iterations: int


def similarity_least_squares(
    source: ArrayLike,
    target: ArrayLike,
    sigma_target: ArrayLike | None = None,
    *,
    max_iterations: int = 20,
    tol: float = 1e-12,
) -> HelmertFit:
    """Gauss–Newton 7-parameter fit with per-coordinate target sigmas ``(N, 3)`` (default 1 m).

    Parametrisation about the current estimate: ``s exp(ds) · exp([dw]) R · source + t + dt``
    (the scale stays positive); a step that raises the cost is halved.
    """
    s, t = _check_pairs(source, target)
    n = len(s)
    sig = _target_sigmas(sigma_target, n)
    wsq = 1.0 / sig.reshape(-1)
    w_closed = 1.0 / (sig**2).mean(axis=1)
    est = similarity_closed_form(s, t, w_closed)

    def cost(h: Similarity3) -> float:
        return float((((t - h.apply(s)).reshape(-1) * wsq) ** 2).sum())

    it = 0
    jac = np.zeros((n, 3, 7))
    c0 = cost(est)
    for it in range(1, max_iterations + 1):  # noqa: B007 (the count is reported)
        q = est.scale * s @ est.rotation.T  # (N,3) rotated and scaled source
        r = t - (q + est.translation)
        jac[:, :, 0:3] = np.eye(3)
        jac[:, :, 3:6] = -np.array([_skew(v) for v in q])  # d(exp(dw) q)/d(dw) = -[q]x
        jac[:, :, 6] = q  # d(s exp(ds) R source)/d(ds) at ds = 0
        a = jac.reshape(-1, 7) * wsq[:, None]
        b = r.reshape(-1) * wsq
        dx, *_ = np.linalg.lstsq(a, b, rcond=None)
        step = 1.0
        for _ in range(30):  # backtracking: a full Gauss-Newton step can overshoot
            trial = Similarity3(
                est.scale * float(np.exp(np.clip(step * dx[6], -20.0, 20.0))),
                _expm_so3(step * dx[3:6]) @ est.rotation,
                est.translation + step * dx[0:3],
            )
            c1 = cost(trial)
            if c1 <= c0 * (1.0 + 1e-12):
                break
            step *= 0.5
        else:
            break  # no step lowers the cost: at the minimum to rounding
        est, c0 = trial, c1
        if np.abs(step * dx).max() < tol:
            break
    q = est.scale * s @ est.rotation.T
    res = t - (q + est.translation)
    jac[:, :, 3:6] = -np.array([_skew(v) for v in q])
    jac[:, :, 6] = q
    a = jac.reshape(-1, 7) * wsq[:, None]
    dof = 3 * n - 7
    vtpv = float(((res.reshape(-1) * wsq) ** 2).sum())
    sigma0 = float(np.sqrt(vtpv / dof)) if dof > 0 else float("nan")
    cov = np.linalg.pinv(a.T @ a) * (sigma0**2 if dof > 0 else 1.0)
    return HelmertFit(est, res, sigma0, np.sqrt(np.clip(np.diag(cov), 0, None)), it)


def similarity_robust(
    source: ArrayLike,
    target: ArrayLike,
    sigma_target: ArrayLike | None = None,
    *,
    relative_factor: float = 5.0,
    whitened_threshold: float = 3.0,
    max_subsets: int = 300,
    seed: int = 0,
) -> tuple[HelmertFit, NDArray[np.bool_]]:
    """A similarity robust to blunders: returns the fit and ``inlier (N,)``.

    Least median of squares over 3-point subsets (all of them when there are at most
    ``max_subsets``, else that many drawn with ``seed``; the all-point fit is a candidate too),
    scored by the median whitened residual of every point. A point is rejected when its residual
    against the best candidate exceeds ``relative_factor`` × the median residual **and**
    ``whitened_threshold`` in sigma units (neither alone: the sigmas may be optimistic, and a
    block may be uniformly worse than the median). The returned fit is the least-squares fit of the
    inliers. Fewer than 4 points: the plain least-squares fit, all inliers.
    """
    s, t = _check_pairs(source, target)
    n = len(s)
    sig = _target_sigmas(sigma_target, n)
    if n < 4:
        return similarity_least_squares(s, t, sig), np.ones(n, np.bool_)
    w_closed = 1.0 / (sig**2).mean(axis=1)
    n_sub = n * (n - 1) * (n - 2) // 6
    if n_sub <= max_subsets:
        subsets = np.array(list(combinations(range(n), 3)), np.int64)
    else:
        rng = np.random.default_rng(seed)
        subsets = np.array([rng.choice(n, 3, replace=False) for _ in range(max_subsets)])
    candidates: list[Similarity3] = []
    try:
        candidates.append(similarity_closed_form(s, t, w_closed))
    except UnderconstrainedError:
        pass
    for sub in subsets:
        try:
            candidates.append(similarity_closed_form(s[sub], t[sub], w_closed[sub]))
        except UnderconstrainedError:  # a collinear triple
            continue
    if not candidates:  # pragma: no cover (_check_pairs rejected collinear sets)
        raise UnderconstrainedError("no non-collinear 3 points", ["helmert"])
    scores = [float(np.median(np.linalg.norm((t - h.apply(s)) / sig, axis=1))) for h in candidates]
    best = candidates[int(np.argmin(scores))]
    res = t - best.apply(s)
    metric = np.linalg.norm(res, axis=1)
    whitened = np.linalg.norm(res / sig, axis=1)
    inlier = ~((metric > relative_factor * np.median(metric)) & (whitened > whitened_threshold))
    if inlier.sum() < 3:  # pragma: no cover (the median point is an inlier, with its subset)
        inlier[:] = True
    try:
        fit = similarity_least_squares(s[inlier], t[inlier], sig[inlier])
    except UnderconstrainedError:  # the inliers are collinear: keep everything
        inlier[:] = True
        fit = similarity_least_squares(s, t, sig)
    return fit, inlier


@dataclass(frozen=True)
class CheckTable:
    """Differences estimate − reference for N points in a metric ENU/map frame.

    ``d_enu (N, 3)`` = (dE, dN, dH) metres; ``horizontal_m (N,)`` = √(dE² + dN²);
    ``vertical_m (N,)`` = |dH|; RMSEs over the finite rows.
    """

    names: tuple[str, ...]
    d_enu: F64
    horizontal_m: F64
    vertical_m: F64
    rmse_e_m: float
    rmse_n_m: float
    rmse_h_m: float
    rmse_plane_m: float
    rmse_3d_m: float
    count: int

    def rows(self) -> list[dict[str, float | str]]:
        return [
            {
                "name": nm,
                "dE_m": float(d[0]),
                "dN_m": float(d[1]),
                "dH_m": float(d[2]),
                "horizontal_m": float(h),
                "vertical_m": float(v),
            }
            for nm, d, h, v in zip(
                self.names, self.d_enu, self.horizontal_m, self.vertical_m, strict=True
            )
        ]


def check_table(
    names: tuple[str, ...] | list[str],
    estimated_enu: ArrayLike,
    reference_enu: ArrayLike,
    *,
    frame: LocalFrame | None = None,
) -> CheckTable:
    """The seed papers' check table: per point dE, dN, dH, horizontal and vertical, plus RMSEs.

    With the points' ``frame`` the offsets are taken in the ENU frame at each reference point
    (:meth:`LocalFrame.local_offsets_enu`); without it, in the points' own frame."""
    est = np.asarray(estimated_enu, dtype=float).reshape(-1, 3)
    ref = np.asarray(reference_enu, dtype=float).reshape(-1, 3)
    if est.shape != ref.shape or len(names) != len(est):
        raise InvalidInputError(
            f"check_table: {len(names)} names, estimated {est.shape}, reference {ref.shape}"
        )
    d = est - ref if frame is None else frame.local_offsets_enu(est, ref)
    hz = np.hypot(d[:, 0], d[:, 1])
    vt = np.abs(d[:, 2])
    ok = np.isfinite(d).all(axis=1)
    n = int(ok.sum())

    def rms(x: F64) -> float:
        return float(np.sqrt(np.mean(x[ok] ** 2))) if n else float("nan")

    return CheckTable(
        tuple(names),
        d,
        hz,
        vt,
        rms(d[:, 0]),
        rms(d[:, 1]),
        rms(d[:, 2]),
        rms(hz),
        rms(np.linalg.norm(d, axis=1)),
        n,
    )
