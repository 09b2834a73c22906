"""Terrain-independent least-squares fitting of an RPC00B model to any sensor model.

This is how vendors make RPCs from their rigorous models and how adjusted models are written
back (Tao & Hu 2001, "A comprehensive study of the rational function model for
photogrammetric processing"):

1. a regular image grid (``n_col × n_row``) is localised through the source model at ``n_h``
   height layers spanning the model's height range — a 3-D grid of ground ↔ image
   correspondences that needs no terrain;
2. ground and image coordinates are normalised (offset = centre, scale = half range);
3. for each image axis the linearised problem ``num(X) − t · den(X) = 0`` (``den`` constant
   term fixed to 1, 39 unknowns) is solved by Tikhonov-regularised least squares, iteratively
   reweighted by ``1 / den`` of the previous iteration so that the minimised quantity converges
   to the true image-space residual ``num/den − t``;
4. the fit is scored in pixels on the fit grid and on an independent *check grid*, offset by half
   a grid step in col and row and placed at the heights halfway between the fit layers.

The result is an :class:`~blockgraph.sensors.rpc.model.RpcModel` in the internal pixel
convention (0-based, pixel centre, ``(col, row)``).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from os import PathLike

import numpy as np
from numpy.typing import ArrayLike, NDArray

from blockgraph.errors import InvalidInputError, SensorModelError
from blockgraph.sensors.base import ImageExtent, SensorModel, as_float_arrays
from blockgraph.sensors.rpc.model import RpcModel, rpc_monomials

F64 = NDArray[np.float64]

__all__ = [
    "RpcFitResult",
    "RpcFitGrid",
    "fit_rpc",
    "fit_rpc_to_correspondences",
    "fit_grid",
]

logger = logging.getLogger(__name__)

#: Minimum number of correspondences: 39 unknowns per image axis, with some redundancy.
_MIN_POINTS = 60

#: Monomials on a 7³ grid over the normalised cube ±1.1 (where denominators are checked).
_CUBE = np.linspace(-1.1, 1.1, 7)
_CUBE_MONOMIALS = rpc_monomials(
    *(a.ravel() for a in np.meshgrid(_CUBE, _CUBE, _CUBE, indexing="ij"))
)
#: Regularisation escalation when the denominators of a fit are unhealthy: from at least
#: 1e-10, ×1e2 per step, up to 1e-2 (measured: synthetic attitude jitter of 1–3 µrad needs 1e-8).
_ESCALATION_START = 1e-10
_ESCALATION_FACTOR = 1e2
_ESCALATION_MAX = 1e-2


@dataclass(frozen=True)
class RpcFitGrid:
    """Ground ↔ image correspondences of a fit or check grid, each array ``(N,)``.

    ``lon_deg, lat_deg, h_m`` are geodetic (ellipsoidal height); ``col, row`` are internal pixels.
    """

    lon_deg: F64
    lat_deg: F64
    h_m: F64
    col: F64
    row: F64

    def __post_init__(self) -> None:
        arrays = [
            np.asarray(getattr(self, f), dtype=float)
            for f in ("lon_deg", "lat_deg", "h_m", "col", "row")
        ]
        n = arrays[0].shape
        for name, a in zip(("lon_deg", "lat_deg", "h_m", "col", "row"), arrays, strict=True):
            if a.ndim != 1 or a.shape != n:
                raise InvalidInputError(
                    f"RpcFitGrid.{name}: expected shape {n} (1-D), got {a.shape}"
                )
            if not np.isfinite(a).all():
                raise InvalidInputError(f"RpcFitGrid.{name}: values must be finite")
            object.__setattr__(self, name, a)

    @property
    def size(self) -> int:
        return int(self.col.shape[0])


@dataclass(frozen=True)
class RpcFitResult:
    """A fitted RPC and its accuracy against the source model.

    Errors are radial image distances ``hypot(dcol, drow)`` in pixels between the fitted RPC's
    projection and the source model's image coordinates: on the fit grid (``fit_*``) and on the
    half-step-offset check grid (``check_*``; NaN when no check grid was used).
    ``regularisation`` is the λ finally used (raised above the requested one when the
    denominators needed damping).
    """

    rpc: RpcModel
    fit_rms_px: float
    fit_max_px: float
    check_rms_px: float
    check_max_px: float
    n_fit_points: int
    n_check_points: int
    iterations: int
    regularisation: float

    def __post_init__(self) -> None:
        if not isinstance(self.rpc, RpcModel):
            raise InvalidInputError(
                f"RpcFitResult.rpc must be an RpcModel, got {type(self.rpc).__name__}"
            )
        if self.n_fit_points < _MIN_POINTS or self.n_check_points < 0 or self.iterations < 1:
            raise InvalidInputError(
                f"RpcFitResult: inconsistent counts {self.n_fit_points}, {self.n_check_points}, {self.iterations}"
            )

    @property
    def max_px(self) -> float:
        """The larger of the fit and check max errors (NaN-safe)."""
        return float(np.nanmax([self.fit_max_px, self.check_max_px]))


def _resolve_counts(n_xy: int | tuple[int, int]) -> tuple[int, int]:
    n_col, n_row = (n_xy, n_xy) if isinstance(n_xy, (int, np.integer)) else n_xy
    if n_col < 3 or n_row < 3:
        raise InvalidInputError(f"fit grid needs at least 3x3 image nodes, got n_xy={n_xy!r}")
    return int(n_col), int(n_row)


def fit_grid(
    model: SensorModel,
    extent: ImageExtent,
    n_col: int,
    n_row: int,
    heights_m: F64,
    *,
    offset_half_step: bool = False,
) -> RpcFitGrid:
    """Localise an image grid through ``model`` at each of ``heights_m (n_h,)``.

    With ``offset_half_step`` the image nodes sit halfway between those of the regular
    ``n_col × n_row`` grid (``(n_col − 1) × (n_row − 1)`` nodes). Points the model cannot
    localise (NaN) are dropped.
    """
    cols = np.linspace(extent.col_min, extent.col_max, n_col)
    rows = np.linspace(extent.row_min, extent.row_max, n_row)
    if offset_half_step:
        cols = 0.5 * (cols[1:] + cols[:-1])
        rows = 0.5 * (rows[1:] + rows[:-1])
    cc, rr, hh = np.meshgrid(cols, rows, np.asarray(heights_m, dtype=float), indexing="ij")
    c, r, h = cc.ravel(), rr.ravel(), hh.ravel()
    lon, lat = model.ground_from_image(c, r, h)
    lon = np.asarray(lon, dtype=float)
    lat = np.asarray(lat, dtype=float)
    ok = np.isfinite(lon) & np.isfinite(lat)
    if not ok.all():
        logger.debug(
            "fit_grid: %d of %d grid points could not be localised", int((~ok).sum()), ok.size
        )
    return RpcFitGrid(lon[ok], lat[ok], h[ok], c[ok], r[ok])


def _least_squares(a: F64, b: F64) -> F64:
    """Least-squares solution of ``a x ≈ b`` (``a (M, P)``, M ≫ P).

    Column-equilibrated normal equations solved by Cholesky, then two steps of iterative
    refinement on the residual: for the small, well-scaled systems of an RPC fit this reaches
    the accuracy of an SVD solve at a tenth of its cost. Falls back to SVD (``lstsq``) when the
    normal matrix is not numerically positive definite.
    """
    scale = np.sqrt(np.einsum("ij,ij->j", a, a))
    scale[scale == 0] = 1.0
    a_s = a / scale
    n = a_s.T @ a_s
    try:
        chol = np.linalg.cholesky(n)
    except np.linalg.LinAlgError:
        return np.asarray(np.linalg.lstsq(a, b, rcond=None)[0], dtype=float)

    def solve(rhs: F64) -> F64:
        y = np.linalg.solve(chol, rhs)
        return np.linalg.solve(chol.T, y)

    x = solve(a_s.T @ b)
    for _ in range(2):
        x = x + solve(a_s.T @ (b - a_s @ x))
    return x / scale


def _solve_axis(
    m: F64, target: F64, regularisation: float, max_iterations: int, tol: float
) -> tuple[F64, F64, int]:
    """Fit ``target ≈ (a·m) / (1 + b·m[1:])`` for one normalised image axis.

    ``m (20, N)`` monomials, ``target (N,)``. Returns numerator (20,), denominator (20,) and
    the number of reweighting iterations used.
    """
    n = m.shape[1]
    design = np.concatenate([m.T, -(target[:, None] * m[1:].T)], axis=1)  # (N, 39)
    # Tikhonov term on the 19 denominator coefficients b, relative to the mean squared residual:
    # minimise mean(w² (A x − t)²) + λ |b − b_prev|², i.e. append sqrt(λ N) rows for b.
    # The near-null directions of the fit are num/den trade-offs (exact ones when the source is
    # almost affine); damping b keeps them near a polynomial. Regularising towards the previous
    # iterate (iterated Tikhonov, starting at b = 0) leaves the well-determined directions
    # unbiased after a few iterations, so an RPC source is reproduced exactly.
    sqrt_reg = np.sqrt(regularisation * n)
    reg_rows = np.concatenate([np.zeros((19, 20)), sqrt_reg * np.eye(19)], axis=1)
    rhs = np.concatenate([target, np.zeros(19)])
    weight = np.ones(n)
    x = np.zeros(39)
    pred = np.zeros(n)
    iterations = 0
    for iterations in range(1, max_iterations + 1):  # noqa: B007 (the count is returned)
        a = np.concatenate([design * weight[:, None], reg_rows])
        rhs[:n] = target * weight
        rhs[n:] = sqrt_reg * x[20:]
        x = _least_squares(a, rhs)
        den = 1.0 + x[20:] @ m[1:]
        if not np.all(np.abs(den) > 1e-6):
            raise SensorModelError(
                "RPC fit: the fitted denominator vanishes inside the fit grid; increase regularisation"
            )
        pred_new = (x[:20] @ m) / den
        # Converged when the fitted image coordinates (normalised) stop moving.
        step = np.max(np.abs(pred_new - pred))
        pred = pred_new
        weight = 1.0 / den
        if step < tol:
            break
    num = x[:20]
    den_c = np.concatenate([[1.0], x[20:]])
    return num, den_c, iterations


def fit_rpc_to_correspondences(
    lon_deg: ArrayLike,
    lat_deg: ArrayLike,
    h_m: ArrayLike,
    col: ArrayLike,
    row: ArrayLike,
    *,
    image_extent: ImageExtent | None = None,
    regularisation: float = 1e-14,
    max_iterations: int = 20,
    tol_px: float = 1e-6,
    name: str = "",
) -> tuple[RpcModel, int, float]:
    """Fit an RPC00B to N ground ↔ image correspondences (all arrays ``(N,)``).

    Ground normalisation uses the centre and half range of the points; image normalisation uses
    ``image_extent`` when given (so offsets/scales describe the image), else the points' range.
    ``regularisation`` is the Tikhonov weight λ relative to the mean squared normalised
    residual (normalised coordinates lie in [−1, 1]). If the fitted denominators leave
    [0.5, 2] anywhere in the normalised cube ±1.1 (poles: the source is not rational-cubic,
    e.g. attitude jitter), λ is raised (to at least 1e-10, then ×100) until they do not.
    Returns the model, the number of reweighting iterations (max over the two axes) and the
    λ finally used.
    """
    lon, lat, h, c, r = as_float_arrays(lon_deg, lat_deg, h_m, col, row)
    good = np.isfinite(lon) & np.isfinite(lat) & np.isfinite(h) & np.isfinite(c) & np.isfinite(r)
    if good.sum() < _MIN_POINTS:
        raise InvalidInputError(
            f"RPC fit needs at least {_MIN_POINTS} finite correspondences, got {int(good.sum())}"
        )
    if not (np.isfinite(regularisation) and regularisation >= 0):
        raise InvalidInputError(f"regularisation must be finite and >= 0, got {regularisation}")
    lon, lat, h, c, r = lon[good], lat[good], h[good], c[good], r[good]

    def off_scale(v: F64, what: str, min_scale: float) -> tuple[float, float]:
        lo, hi = float(v.min()), float(v.max())
        scale = 0.5 * (hi - lo)
        if scale < min_scale:
            raise InvalidInputError(
                f"RPC fit: {what} range {hi - lo:.3g} is degenerate; the grid needs spread in {what}"
            )
        return 0.5 * (lo + hi), scale

    lon_off, lon_scale = off_scale(lon, "longitude", 1e-9)
    lat_off, lat_scale = off_scale(lat, "latitude", 1e-9)
    h_off, h_scale = off_scale(h, "height", 1e-3)
    if image_extent is None:
        col_off, col_scale = off_scale(c, "col", 1e-6)
        row_off, row_scale = off_scale(r, "row", 1e-6)
    else:
        col_off = 0.5 * (image_extent.col_min + image_extent.col_max)
        col_scale = 0.5 * image_extent.width_px
        row_off = 0.5 * (image_extent.row_min + image_extent.row_max)
        row_scale = 0.5 * image_extent.height_px
    m = rpc_monomials(
        (lon - lon_off) / lon_scale, (lat - lat_off) / lat_scale, (h - h_off) / h_scale
    )
    tc, tr = (c - col_off) / col_scale, (r - row_off) / row_scale
    lam = regularisation
    while True:
        try:
            cn, cd, it_c = _solve_axis(m, tc, lam, max_iterations, tol_px / col_scale)
            rn, rd, it_r = _solve_axis(m, tr, lam, max_iterations, tol_px / row_scale)
            healthy = _denominators_healthy(cd) and _denominators_healthy(rd)
        except SensorModelError:
            healthy = False
        if healthy:
            break
        # The source is not (locally) rational-cubic (e.g. attitude jitter): the free
        # denominator develops poles. Damp it harder until it stays near 1.
        lam = max(lam, _ESCALATION_START) * _ESCALATION_FACTOR
        if lam > _ESCALATION_MAX:
            raise SensorModelError(
                f"RPC fit {name!r}: the denominators vanish inside the domain even with regularisation {lam / _ESCALATION_FACTOR:.0e}"
            )
        logger.debug(
            "RPC fit %r: unhealthy denominators, raising regularisation to %.0e", name, lam
        )
    rpc = RpcModel(
        col_num=cn, col_den=cd, row_num=rn, row_den=rd,
        lon_off=lon_off, lon_scale=lon_scale, lat_off=lat_off, lat_scale=lat_scale,
        h_off=h_off, h_scale=h_scale, col_off=col_off, col_scale=col_scale,
        row_off=row_off, row_scale=row_scale, name=name,
    )  # fmt: skip
    return rpc, max(it_c, it_r), lam


def _denominators_healthy(den: F64) -> bool:
    """True when ``den`` (constant term 1) stays within [0.5, 2] over the normalised cube ±1.1."""
    probe = den @ _CUBE_MONOMIALS
    return bool(np.all(probe > 0.5) and np.all(probe < 2.0))


def _errors_px(rpc: RpcModel, grid: RpcFitGrid) -> tuple[float, float]:
    if grid.size == 0:
        return float("nan"), float("nan")
    c, r = rpc.image_from_ground(grid.lon_deg, grid.lat_deg, grid.h_m)
    err = np.hypot(c - grid.col, r - grid.row)
    if not np.isfinite(err).all():
        raise SensorModelError(
            f"RPC fit {rpc.name!r}: fitted model invalid at {int((~np.isfinite(err)).sum())} grid points"
        )
    return float(np.sqrt(np.mean(err**2))), float(err.max())


def fit_rpc(
    model: SensorModel,
    *,
    extent: ImageExtent | None = None,
    n_xy: int | tuple[int, int] = 15,
    n_h: int = 7,
    regularisation: float = 1e-14,
    max_iterations: int = 20,
    check: bool = True,
    name: str | None = None,
) -> RpcFitResult:
    """Fit an RPC00B to ``model`` over its image extent and height range (terrain independent).

    Parameters
    ----------
    model:
        Any :class:`~blockgraph.sensors.base.SensorModel` (rigorous pushbroom, frame camera, RPC).
    extent:
        Image domain and height range to fit; default ``model.extent()``.
    n_xy:
        Image grid nodes per axis, or ``(n_col, n_row)`` (≥ 3 each).
    n_h:
        Number of height layers (≥ 4: three layers cannot tell ``H³`` from ``H``).
    regularisation:
        Tikhonov weight λ on the denominator coefficients, relative to the mean squared
        residual in normalised image units, applied as iterated Tikhonov (towards the previous
        iterate). It damps the near-null num/den directions when the source is almost
        polynomial without biasing a well-posed fit; raise it (e.g. 1e-8) for sparse grids.
    max_iterations:
        Reweighting / iterated-Tikhonov iterations (usually 2–5 are used).
    check:
        Also score the fit on the check grid (half-step offset, intermediate heights).
    name:
        Name of the returned RPC (default the model's name).
    """
    if not isinstance(model, SensorModel):
        how = (
            ": read the file first (blockgraph.read_rpc or blockgraph.read_physical_model)"
            if isinstance(model, (str, PathLike))
            else ""
        )
        raise InvalidInputError(
            f"fit_rpc(model=...): expected a SensorModel (RpcModel, PushbroomModel, FrameCamera), "
            f"got {type(model).__name__} {model!r}"[:200]
            + how
        )
    if extent is not None and not isinstance(extent, ImageExtent):
        raise InvalidInputError(
            f"fit_rpc(extent=...): expected an ImageExtent or None, got {type(extent).__name__}"
        )
    n_col, n_row = _resolve_counts(n_xy)
    if n_h < 4:
        raise InvalidInputError(
            f"fit needs at least 4 height layers (a cubic in height), got n_h={n_h}"
        )
    if max_iterations < 1:
        raise InvalidInputError(f"max_iterations must be >= 1, got {max_iterations}")
    ext = model.extent() if extent is None else extent
    if ext.h_max_m - ext.h_min_m < 1e-3:
        raise InvalidInputError(
            f"fit needs a height range, got h_min_m={ext.h_min_m}, h_max_m={ext.h_max_m}"
        )
    heights = np.linspace(ext.h_min_m, ext.h_max_m, n_h)
    grid = fit_grid(model, ext, n_col, n_row, heights)
    if grid.size < _MIN_POINTS:
        raise SensorModelError(
            f"model {getattr(model, 'name', '')!r}: only {grid.size} fit grid points could be localised"
        )
    rpc, iterations, lam = fit_rpc_to_correspondences(
        grid.lon_deg, grid.lat_deg, grid.h_m, grid.col, grid.row,
        image_extent=ext, regularisation=regularisation, max_iterations=max_iterations,
        name=getattr(model, "name", "") if name is None else name,
    )  # fmt: skip
    fit_rms, fit_max = _errors_px(rpc, grid)
    n_check = 0
    check_rms = check_max = float("nan")
    if check:
        check_grid = fit_grid(
            model, ext, n_col, n_row, 0.5 * (heights[1:] + heights[:-1]), offset_half_step=True
        )
        n_check = check_grid.size
        check_rms, check_max = _errors_px(rpc, check_grid)
    return RpcFitResult(
        rpc=rpc, fit_rms_px=fit_rms, fit_max_px=fit_max, check_rms_px=check_rms,
        check_max_px=check_max, n_fit_points=grid.size, n_check_points=n_check,
        iterations=iterations, regularisation=lam,
    )  # fmt: skip
