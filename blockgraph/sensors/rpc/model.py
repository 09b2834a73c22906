"""RPC00B rational polynomial camera model: vectorised projection, analytic Jacobians, localisation.

Monomial order (RPC00B / NITF STDI-0002, the GDAL and rpcm order), with ``L`` normalised
longitude, ``P`` normalised latitude, ``H`` normalised height::

    0: 1     1: L     2: P     3: H     4: L·P   5: L·H   6: P·H   7: L²    8: P²    9: H²
    10: P·L·H 11: L³  12: L·P² 13: L·H² 14: L²·P 15: P³   16: P·H² 17: L²·H 18: P²·H 19: H³

Normalisation: ``L = (lon_deg - lon_off) / lon_scale`` and so on;
``col = col_scale · num_col(L,P,H) / den_col(L,P,H) + col_off`` in the internal pixel convention
(0-based, pixel centre). Readers in ``blockgraph.io`` convert vendor orders and pixel conventions.

The model is ground→image. Localisation (image→ground) inverts it by Newton iterations; an
image→ground RFM that some files carry is kept (``inverse``) but only used as a starting guess,
because vendor direct and inverse RFMs can disagree (by ~70 px on a 2025 Pleiades strip).
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from blockgraph.errors import InvalidInputError, SensorModelError
from blockgraph.frames.geodesy import WGS84, jacobian_geodetic_from_ecef
from blockgraph.sensors.base import ImageExtent, as_float_arrays

F64 = NDArray[np.float64]

__all__ = [
    "RpcModel",
    "RpcInverse",
    "RpcProjection",
    "rpc_monomials",
    "rpc_monomial_derivatives",
    "MONOMIAL_EXPONENTS",
    "project_many",
]

#: Exponents (of L=lon, P=lat, H=height) of the 20 RPC00B monomials, in order.
MONOMIAL_EXPONENTS: tuple[tuple[int, int, int], ...] = (
    (0, 0, 0), (1, 0, 0), (0, 1, 0), (0, 0, 1), (1, 1, 0),
    (1, 0, 1), (0, 1, 1), (2, 0, 0), (0, 2, 0), (0, 0, 2),
    (1, 1, 1), (3, 0, 0), (1, 2, 0), (1, 0, 2), (2, 1, 0),
    (0, 3, 0), (0, 1, 2), (2, 0, 1), (0, 2, 1), (0, 0, 3),
)  # fmt: skip

# d(monomial_i)/d(x_a) = sum_j _DERIV[a, i, j] * q_j with q = the first 10 (degree <= 2) monomials
# [1, x, y, z, xy, xz, yz, xx, yy, zz]; lets a Jacobian cost three (4,10)@(10,N) products.
_DERIV = np.zeros((3, 20, 10))
for _i, (_ex, _ey, _ez) in enumerate(MONOMIAL_EXPONENTS):
    for _a, _e in enumerate((_ex, _ey, _ez)):
        if _e == 0:
            continue
        _red = [_ex, _ey, _ez]
        _red[_a] -= 1
        _DERIV[_a, _i, MONOMIAL_EXPONENTS.index(tuple(_red))] = _e
del _i, _ex, _ey, _ez, _a, _e, _red

_DIVERGED = 1e3  # normalised ground coordinate beyond which a localisation is declared diverged
# Points per vectorised block: 8192 measured fastest here (the work arrays stay in cache).
_CHUNK = 1 << 13


def rpc_monomials(x: F64, y: F64, z: F64) -> F64:
    """The 20 RPC00B monomials of normalised ``x=L (lon)``, ``y=P (lat)``, ``z=H``; shape ``(20, N)``."""
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y, x * z, y * z
    m = np.empty((20,) + x.shape)
    m[0] = 1.0
    m[1] = x
    m[2] = y
    m[3] = z
    m[4] = xy
    m[5] = xz
    m[6] = yz
    m[7] = xx
    m[8] = yy
    m[9] = zz
    m[10] = xy * z
    m[11] = xx * x
    m[12] = x * yy
    m[13] = x * zz
    m[14] = xx * y
    m[15] = yy * y
    m[16] = y * zz
    m[17] = xx * z
    m[18] = yy * z
    m[19] = zz * z
    return m


def rpc_monomial_derivatives(x: F64, y: F64, z: F64) -> tuple[F64, F64, F64]:
    """d(monomials)/dx, /dy, /dz, each of shape ``(20, N)``."""
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y, x * z, y * z
    one = np.ones_like(x)
    zero = np.zeros_like(x)
    dx = np.stack([zero, one, zero, zero, y, z, zero, 2 * x, zero, zero,
                   yz, 3 * xx, yy, zz, 2 * xy, zero, zero, 2 * xz, zero, zero])  # fmt: skip
    dy = np.stack([zero, zero, one, zero, x, zero, z, zero, 2 * y, zero,
                   xz, zero, 2 * xy, zero, xx, 3 * yy, zz, zero, 2 * yz, zero])  # fmt: skip
    dz = np.stack([zero, zero, zero, one, zero, x, y, zero, zero, 2 * z,
                   xy, zero, zero, 2 * xz, zero, zero, 2 * yz, xx, yy, 3 * zz])  # fmt: skip
    return dx, dy, dz


def _coeffs(name: str, values: ArrayLike) -> F64:
    arr = np.asarray(values, dtype=float)
    if arr.shape != (20,):
        raise InvalidInputError(
            f"RPC field {name!r}: expected 20 coefficients, got shape {arr.shape}"
        )
    if not np.isfinite(arr).all():
        raise InvalidInputError(
            f"RPC field {name!r}: coefficients must be finite (got NaN or inf at index {int(np.flatnonzero(~np.isfinite(arr))[0])})"
        )
    return arr


@dataclass(frozen=True)
class RpcInverse:
    """An image→ground RFM (``lon/lat = f(col_n, row_n, H)``) as some vendors ship it.

    Monomial order as :data:`MONOMIAL_EXPONENTS` with ``(x, y, z) = (col_n, row_n, H)``;
    normalisation shares the offsets/scales of the parent :class:`RpcModel`.
    """

    lon_num: F64
    lon_den: F64
    lat_num: F64
    lat_den: F64

    def __post_init__(self) -> None:
        for name in ("lon_num", "lon_den", "lat_num", "lat_den"):
            object.__setattr__(self, name, _coeffs(name, getattr(self, name)))


@dataclass(frozen=True)
class RpcProjection:
    """Result of :meth:`RpcModel.project` for N points.

    ``jac_geodetic`` is ``(N, 2, 3)``: rows (col, row), columns (lon_deg, lat_deg, h_m), or None.
    ``valid`` is False where the point is outside the model domain or the denominator vanishes;
    there ``col``/``row`` (and the Jacobian) are NaN.
    """

    col: F64
    row: F64
    valid: NDArray[np.bool_]
    jac_geodetic: F64 | None = None


#: observations within this many image-box radii of the centre count as inside an RPC's box
BOX_INSIDE = 1.1
#: an observation farther than this many box radii from the centre is far outside its image
BOX_FAR = 2.0


@dataclass(frozen=True)
class RpcModel:
    """An RPC00B ground→image model in the internal pixel convention.

    ``domain_limit`` bounds the normalised *ground* coordinates (|L|, |P|, |H|) inside which a
    point is valid; normalised image coordinates are not bounded (crop RPCs lie far outside ±1).
    """

    col_num: F64
    col_den: F64
    row_num: F64
    row_den: F64
    lon_off: float
    lon_scale: float
    lat_off: float
    lat_scale: float
    h_off: float
    h_scale: float
    col_off: float
    col_scale: float
    row_off: float
    row_scale: float
    inverse: RpcInverse | None = None
    err_bias_m: float | None = None
    err_rand_m: float | None = None
    name: str = ""
    domain_limit: float = 1.5
    _c: F64 = field(init=False, repr=False, compare=False)
    _dc: F64 = field(init=False, repr=False, compare=False)
    _jac_scale: F64 = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        for fname in ("col_num", "col_den", "row_num", "row_den"):
            object.__setattr__(self, fname, _coeffs(fname, getattr(self, fname)))
        for fname in ("lon_off", "lon_scale", "lat_off", "lat_scale", "h_off", "h_scale",
                      "col_off", "col_scale", "row_off", "row_scale"):  # fmt: skip
            v = getattr(self, fname)
            try:
                v = float(v)
            except (TypeError, ValueError):
                raise InvalidInputError(
                    f"RPC field {fname!r}: expected a number, got {v!r}"
                ) from None
            if not np.isfinite(v):
                raise InvalidInputError(f"RPC field {fname!r}: must be finite, got {v}")
            if fname.endswith("scale") and v == 0.0:
                raise InvalidInputError(f"RPC field {fname!r}: scale must be non-zero")
            object.__setattr__(self, fname, v)
        if abs(self.lat_off) > 90:
            raise InvalidInputError(
                f"RPC field 'lat_off': latitude offset {self.lat_off} outside [-90, 90]"
            )
        if not np.any(self.col_den) or not np.any(self.row_den):
            raise InvalidInputError("RPC denominators are identically zero")
        for fname, gdal in (("col_den", "SAMP_DEN_COEFF_1"), ("row_den", "LINE_DEN_COEFF_1")):
            d = getattr(self, fname)
            if not abs(d[0]) > 1e-9 * float(np.max(np.abs(d))):
                # the denominator at the model's own centre (every monomial but the first is 0
                # there): a corrupt file (before: a numpy RuntimeWarning, then an adjustment that
                # "rejected" every observation of the image)
                raise InvalidInputError(
                    f"RPC field {fname!r} ({gdal}): its constant term is {float(d[0])}, so the model is "
                    "undefined at its own centre (normally 1): a corrupt or mis-parsed RPC file"
                )
        if not (self.domain_limit > 0):
            raise InvalidInputError(f"RPC domain_limit must be positive, got {self.domain_limit}")
        c = np.stack([self.col_num, self.col_den, self.row_num, self.row_den])
        object.__setattr__(self, "_c", c)
        scale_out = np.array([self.col_scale, self.row_scale])
        scale_in = np.array([1.0 / self.lon_scale, 1.0 / self.lat_scale, 1.0 / self.h_scale])
        object.__setattr__(self, "_jac_scale", scale_out[:, None] * scale_in[None, :])
        object.__setattr__(self, "_dc", np.einsum("pi,aij->apj", c, _DERIV))

    # ------------------------------------------------------------------ normalisation
    def normalise_ground(
        self, lon_deg: ArrayLike, lat_deg: ArrayLike, h_m: ArrayLike
    ) -> tuple[F64, F64, F64]:
        lon, lat, h = as_float_arrays(lon_deg, lat_deg, h_m)
        return (
            (lon - self.lon_off) / self.lon_scale,
            (lat - self.lat_off) / self.lat_scale,
            (h - self.h_off) / self.h_scale,
        )

    def extent(self) -> ImageExtent:
        """The image and height domain implied by offsets and scales (the vendor's validity box)."""
        return ImageExtent(
            col_min=self.col_off - abs(self.col_scale),
            col_max=self.col_off + abs(self.col_scale),
            row_min=self.row_off - abs(self.row_scale),
            row_max=self.row_off + abs(self.row_scale),
            h_min_m=self.h_off - abs(self.h_scale),
            h_max_m=self.h_off + abs(self.h_scale),
        )

    def box_radii(self, col: ArrayLike, row: ArrayLike) -> tuple[F64, F64]:
        """``|col - col_off| / |col_scale|``, ``|row - row_off| / |row_scale|``: image positions
        in units of the RPC's image box (1 on its edge)."""
        c = np.abs(np.asarray(col, dtype=float) - self.col_off) / abs(self.col_scale)
        r = np.abs(np.asarray(row, dtype=float) - self.row_off) / abs(self.row_scale)
        return c, r

    def box_describes(self, col: ArrayLike, row: ArrayLike) -> bool:
        """Whether the image box describes where these observations lie (most within
        ``BOX_INSIDE`` of it); not for a crop RPC, whose offsets describe the full scene."""
        c, r = self.box_radii(col, row)
        return bool(np.mean((c <= BOX_INSIDE) & (r <= BOX_INSIDE)) >= 0.5)

    def far_outside_box(self, col: ArrayLike, row: ArrayLike) -> NDArray[np.bool_]:
        """Image positions more than ``BOX_FAR`` box radii from the centre: a mistyped
        coordinate (for an image whose box :meth:`box_describes` its observations)."""
        c, r = self.box_radii(col, row)
        return np.asarray((c > BOX_FAR) | (r > BOX_FAR))

    def box_text(self) -> str:
        """``"col_px -0.5..16383.5, row_px -0.5..7199.5"``: the image box, for messages (in
        ``rpc info``'s pixel-centre convention, docs/conventions.md: pixel centres at integers, so
        the box runs from the outer edge -0.5 of the first pixel; before: "cols 0..16384")."""
        e = self.extent()
        return (
            f"col_px {e.col_min:.10g}..{e.col_max:.10g}, row_px {e.row_min:.10g}..{e.row_max:.10g}"
        )

    def ground_domain(self) -> dict[str, tuple[float, float]]:
        """The ground domain :meth:`project` enforces, ``offset ± domain_limit × |scale|`` per
        axis: ``{"lon_deg": (lo, hi), "lat_deg": (lo, hi), "h_m": (lo, hi)}`` (wider than the
        vendor's box, :meth:`extent`, by ``domain_limit``)."""
        lim = self.domain_limit
        return {
            key: (off - lim * abs(sc), off + lim * abs(sc))
            for key, off, sc in (
                ("lon_deg", self.lon_off, self.lon_scale),
                ("lat_deg", self.lat_off, self.lat_scale),
                ("h_m", self.h_off, self.h_scale),
            )
        }

    def domain_text(self) -> str:
        """``"lon 2.062500..2.397900 deg, lat ..., h 447.5..702.5 m (offset ± 1.5 × scale)"``: the
        ground domain :meth:`project` enforces (:meth:`ground_domain`), for messages (before, a
        domain error said "h 575±85 m", the scale alone, while h = 700 m was accepted)."""
        d = self.ground_domain()
        (x0, x1), (y0, y1), (h0, h1) = d["lon_deg"], d["lat_deg"], d["h_m"]
        return (
            f"lon {x0:.6f}..{x1:.6f} deg, lat {y0:.6f}..{y1:.6f} deg, h {h0:.6g}..{h1:.6g} m "
            f"(offset ± {self.domain_limit:g} × scale)"
        )

    def valid_ground(
        self, lon_deg: ArrayLike, lat_deg: ArrayLike, h_m: ArrayLike
    ) -> NDArray[np.bool_]:
        """Mask of points inside the normalised ground domain with non-vanishing denominators."""
        return self.project(lon_deg, lat_deg, h_m).valid

    # ------------------------------------------------------------------ projection
    def _eval_normalised(
        self, x: F64, y: F64, z: F64, jacobian: bool
    ) -> tuple[F64, F64, F64 | None, NDArray[np.bool_]]:
        """Normalised (col_n, row_n), d(col_n,row_n)/d(x,y,z) as (N,2,3), and denominator validity."""
        m = rpc_monomials(x, y, z)
        v = self._c @ m  # (4, N): col_num, col_den, row_num, row_den
        cden, rden = v[1], v[3]
        ok = (np.abs(cden) > 1e-12) & (np.abs(rden) > 1e-12)
        with np.errstate(divide="ignore", invalid="ignore"):
            cn = v[0] / cden
            rn = v[2] / rden
        jac = None
        if jacobian:
            q = m[:10]
            jt = np.empty((2, 3, x.shape[0]))
            with np.errstate(divide="ignore", invalid="ignore"):
                icd, ird = 1.0 / cden, 1.0 / rden
                for a in range(3):
                    dv = self._dc[a] @ q
                    jt[0, a] = (dv[0] - cn * dv[1]) * icd
                    jt[1, a] = (dv[2] - rn * dv[3]) * ird
            jac = jt.transpose(2, 0, 1)
        return cn, rn, jac, ok

    def project(
        self, lon_deg: ArrayLike, lat_deg: ArrayLike, h_m: ArrayLike, jacobian: bool = False
    ) -> RpcProjection:
        """Project N ground points; with ``jacobian=True`` also d(col,row)/d(lon_deg, lat_deg, h_m)."""
        x, y, z = self.normalise_ground(lon_deg, lat_deg, h_m)
        n = x.shape[0]
        col = np.empty(n)
        row = np.empty(n)
        ok = np.empty(n, dtype=bool)
        jac = np.empty((n, 2, 3)) if jacobian else None
        lim = self.domain_limit
        for s in range(0, n, _CHUNK):
            sl = slice(s, min(n, s + _CHUNK))
            xs, ys, zs = x[sl], y[sl], z[sl]
            inside = (
                (np.abs(xs) <= lim) & (np.abs(ys) <= lim) & (np.abs(zs) <= lim)
            )  # False for NaN
            if not inside.all():  # evaluate far/non-finite points at the centre, then mask them
                xs, ys, zs = (
                    np.where(inside, xs, 0.0),
                    np.where(inside, ys, 0.0),
                    np.where(inside, zs, 0.0),
                )
            cn, rn, j, dok = self._eval_normalised(xs, ys, zs, jacobian)
            col[sl] = cn * self.col_scale + self.col_off
            row[sl] = rn * self.row_scale + self.row_off
            ok[sl] = dok & inside & np.isfinite(col[sl]) & np.isfinite(row[sl])
            if jac is not None and j is not None:
                jac[sl] = j * self._jac_scale
        col[~ok] = np.nan
        row[~ok] = np.nan
        if jac is not None:
            jac[~ok] = np.nan
        return RpcProjection(col=col, row=row, valid=ok, jac_geodetic=jac)

    def image_from_ground(
        self, lon_deg: ArrayLike, lat_deg: ArrayLike, h_m: ArrayLike
    ) -> tuple[F64, F64]:
        """Project N ground points to ``(col, row)`` (NaN where :meth:`valid_ground` is False)."""
        p = self.project(lon_deg, lat_deg, h_m)
        return p.col, p.row

    def jacobian_ecef(
        self, lon_deg: ArrayLike, lat_deg: ArrayLike, h_m: ArrayLike
    ) -> tuple[RpcProjection, F64]:
        """Projection and d(col,row)/d(points_ecef) at the given points, ``(N, 2, 3)``.

        Compose with a local frame's rotation for ENU: ``J_enu = J_ecef @ R_enu_from_ecef.T``.
        """
        p = self.project(lon_deg, lat_deg, h_m, jacobian=True)
        lon, lat, h = as_float_arrays(lon_deg, lat_deg, h_m)
        assert p.jac_geodetic is not None
        return p, p.jac_geodetic @ jacobian_geodetic_from_ecef(lon, lat, h, WGS84)

    # ------------------------------------------------------------------ localisation
    def _inverse_start(self, cn: F64, rn: F64, z: F64) -> tuple[F64, F64] | None:
        inv = self.inverse
        if inv is None:
            return None
        m = rpc_monomials(cn, rn, z)
        with np.errstate(divide="ignore", invalid="ignore"):
            x = (inv.lon_num @ m) / (inv.lon_den @ m)
            y = (inv.lat_num @ m) / (inv.lat_den @ m)
        good = np.isfinite(x) & np.isfinite(y) & (np.abs(x) < 10) & (np.abs(y) < 10)
        return np.where(good, x, 0.0), np.where(good, y, 0.0)

    def localise(
        self,
        col: ArrayLike,
        row: ArrayLike,
        h_m: ArrayLike,
        *,
        tol_px: float = 1e-9,
        max_iterations: int = 30,
    ) -> tuple[F64, F64, NDArray[np.bool_]]:
        """Invert the ground→image model at heights ``h_m``: returns ``(lon_deg, lat_deg, converged)``.

        Newton iterations on normalised (L, P) with the analytic 2x2 Jacobian, starting from the
        vendor's image→ground RFM if present, else from a linearisation at the domain centre.
        Points that do not converge to ``tol_px``, or whose solution (or height) lies outside the
        ground domain (``|L|, |P|, |H| > domain_limit``, as :meth:`project`), are NaN with
        ``converged`` False.
        """
        c, r, h = as_float_arrays(col, row, h_m)
        n = c.shape[0]
        lon_out = np.full(n, np.nan)
        lat_out = np.full(n, np.nan)
        conv = np.zeros(n, dtype=bool)
        fin = np.flatnonzero(np.isfinite(c) & np.isfinite(r) & np.isfinite(h))
        for s in range(0, fin.size, _CHUNK):
            sel = fin[s : s + _CHUNK]
            lo, la, ok = self._localise_chunk(c[sel], r[sel], h[sel], tol_px, max_iterations)
            lon_out[sel], lat_out[sel], conv[sel] = lo, la, ok
        return lon_out, lat_out, conv

    def _localise_chunk(
        self, c: F64, r: F64, h: F64, tol_px: float, max_iterations: int
    ) -> tuple[F64, F64, NDArray[np.bool_]]:
        ct = (c - self.col_off) / self.col_scale
        rt = (r - self.row_off) / self.row_scale
        z = (h - self.h_off) / self.h_scale
        start = self._inverse_start(ct, rt, z)
        if start is None:
            x = np.zeros_like(ct)
            y = np.zeros_like(ct)
        else:
            x, y = start
        tol_c = tol_px / abs(self.col_scale)
        tol_r = tol_px / abs(self.row_scale)
        active = np.ones(ct.shape, dtype=bool)
        done = np.zeros(ct.shape, dtype=bool)
        idx = np.arange(ct.shape[0])
        for _ in range(max_iterations):
            ai = idx[active]
            if ai.size == 0:
                break
            xa, ya, za = x[ai], y[ai], z[ai]
            cn, rn, jac, ok = self._eval_normalised(xa, ya, za, jacobian=True)
            assert jac is not None
            fc = cn - ct[ai]
            fr = rn - rt[ai]
            a, b = jac[:, 0, 0], jac[:, 0, 1]
            cc, d = jac[:, 1, 0], jac[:, 1, 1]
            det = a * d - b * cc
            good = ok & np.isfinite(fc) & np.isfinite(fr) & (np.abs(det) > 1e-300)
            with np.errstate(divide="ignore", invalid="ignore"):
                dx = (d * fc - b * fr) / det
                dy = (-cc * fc + a * fr) / det
                step_small = (np.abs(dx * a + dy * b) < tol_c) & (np.abs(dx * cc + dy * d) < tol_r)
                # Newton left any meaningful domain: the polynomial is not invertible there.
                good &= (np.abs(xa - dx) < _DIVERGED) & (np.abs(ya - dy) < _DIVERGED)
            x[ai] = np.where(good, xa - dx, np.nan)
            y[ai] = np.where(good, ya - dy, np.nan)
            conv_now = good & (((np.abs(fc) < tol_c) & (np.abs(fr) < tol_r)) | step_small)
            done[ai[conv_now]] = True
            active[ai[conv_now | ~good]] = False
        # a solution outside the ground domain is as invalid as in :meth:`project` (the
        # polynomial "converges" there too, to a point the RPC does not describe)
        lim = self.domain_limit
        with np.errstate(invalid="ignore"):
            done &= (np.abs(x) <= lim) & (np.abs(y) <= lim) & (np.abs(z) <= lim)
        lon = x * self.lon_scale + self.lon_off
        lat = y * self.lat_scale + self.lat_off
        lon = np.where(done, lon, np.nan)
        lat = np.where(done, lat, np.nan)
        return lon, lat, done

    def ground_from_image(self, col: ArrayLike, row: ArrayLike, h_m: ArrayLike) -> tuple[F64, F64]:
        """Localise N image points at ellipsoidal heights ``h_m``; returns ``(lon_deg, lat_deg)``.

        NaN marks points where the inversion did not converge; use :meth:`localise` for the mask.
        """
        lon, lat, _ = self.localise(col, row, h_m)
        return lon, lat

    def ground_from_image_dem(
        self,
        col: ArrayLike,
        row: ArrayLike,
        dem: object,
        *,
        h_start_m: float | None = None,
        tol_m: float = 1e-4,
        max_iterations: int = 50,
    ) -> tuple[F64, F64, F64, NDArray[np.bool_]]:
        """Localise on a height surface (anything with ``height_at(lon_deg, lat_deg)``).

        Fixed-point iteration of height → localisation; returns ``(lon_deg, lat_deg, h_m, converged)``.
        """
        height_at = getattr(dem, "height_at", None)
        if height_at is None:
            raise InvalidInputError(
                f"dem must have a height_at(lon_deg, lat_deg) method, got {type(dem).__name__}"
            )
        c, r = as_float_arrays(col, row)
        h = np.full(c.shape, self.h_off if h_start_m is None else float(h_start_m))
        conv = np.zeros(c.shape, dtype=bool)
        lon = lat = np.full(c.shape, np.nan)
        for _ in range(max_iterations):
            lon, lat, ok = self.localise(c, r, h)
            h_new = np.asarray(height_at(lon, lat), dtype=float)
            dh = np.abs(h_new - h)
            conv = ok & np.isfinite(h_new) & (dh < tol_m)
            h = np.where(np.isfinite(h_new), h_new, h)
            if np.all(conv | ~ok | ~np.isfinite(h_new)):
                break
        lon, lat, ok = self.localise(c, r, h)
        conv &= ok
        return (
            np.where(conv, lon, np.nan),
            np.where(conv, lat, np.nan),
            np.where(conv, h, np.nan),
            conv,
        )

    # ------------------------------------------------------------------ helpers
    def with_name(self, name: str) -> RpcModel:
        return self.replace(name=name)

    def replace(self, **changes: object) -> RpcModel:
        """A copy with some fields changed (validated again)."""
        fields = {f: getattr(self, f) for f in self.__dataclass_fields__ if not f.startswith("_")}
        fields.update(changes)
        return RpcModel(**fields)  # type: ignore[arg-type]

    def check_localisation(self, n: int = 25) -> float:
        """Max round-trip error (px) of localise→project on an n×n grid at mid height; raises if it fails."""
        e = self.extent()
        cc, rr = np.meshgrid(
            np.linspace(e.col_min, e.col_max, n), np.linspace(e.row_min, e.row_max, n)
        )
        lon, lat, ok = self.localise(cc.ravel(), rr.ravel(), self.h_off)
        if not ok.any():
            raise SensorModelError(
                f"RPC {self.name!r}: localisation failed everywhere on the image grid"
            )
        c2, r2 = self.image_from_ground(lon[ok], lat[ok], self.h_off)
        return float(np.nanmax(np.hypot(c2 - cc.ravel()[ok], r2 - rr.ravel()[ok])))


@dataclass(frozen=True)
class _Stack:
    """The models of :func:`project_many` side by side (one row per model)."""

    models: tuple[RpcModel, ...]  # kept so the ids keying the cache stay theirs
    off: F64  # (n, 3) lon, lat, h offsets
    inv_scale: F64  # (n, 3)
    out: F64  # (n, 4) col_off, col_scale, row_off, row_scale
    c: F64  # (n, 4, 20)
    dc: F64  # (n, 3, 4, 10)
    jac_scale: F64  # (n, 2, 3)
    limit: F64  # (n,)


_STACKS: dict[tuple[int, ...], _Stack] = {}  # a few recent model tuples (their ids: see _Stack)
_STACKS_LOCK = threading.Lock()  # (Dask sweeps may run threads)


def _stack(models: tuple[RpcModel, ...]) -> _Stack:
    key = tuple(id(m) for m in models)
    with _STACKS_LOCK:
        st = _STACKS.get(key)
    if st is None:
        st = _Stack(
            models,
            np.array([(m.lon_off, m.lat_off, m.h_off) for m in models]),
            1.0 / np.array([(m.lon_scale, m.lat_scale, m.h_scale) for m in models]),
            np.array([(m.col_off, m.col_scale, m.row_off, m.row_scale) for m in models]),
            np.stack([m._c for m in models]),
            np.stack([m._dc for m in models]),
            np.stack([m._jac_scale for m in models]),
            np.array([m.domain_limit for m in models]),
        )
        with _STACKS_LOCK:
            if len(_STACKS) >= 8:
                _STACKS.pop(next(iter(_STACKS)))
            _STACKS[key] = st
    return st


def project_many(
    models: tuple[RpcModel, ...],
    model_index: ArrayLike,
    lon_deg: ArrayLike,
    lat_deg: ArrayLike,
    h_m: ArrayLike,
    jacobian: bool = False,
) -> RpcProjection:
    """Project N ground points, point ``i`` through ``models[model_index[i]]``, in one vectorised
    pass: what :meth:`RpcModel.project` gives model by model (to rounding), without its per-call
    cost — for a few points in each of many images (a session's new tracks, their
    central-difference neighbours). Every point's coefficients are gathered, so prefer
    :meth:`RpcModel.project` per model for many points per image."""
    st = _stack(models)
    ii = np.asarray(model_index, dtype=np.int64)
    lon, lat, h = as_float_arrays(lon_deg, lat_deg, h_m)
    g = np.stack([lon, lat, h], axis=1)
    xyz = (g - st.off[ii]) * st.inv_scale[ii]
    lim = st.limit[ii]
    inside: NDArray[np.bool_] = np.all(np.abs(xyz) <= lim[:, None], axis=1)  # False for NaN
    xyz = np.where(inside[:, None], xyz, 0.0)
    m = rpc_monomials(xyz[:, 0], xyz[:, 1], xyz[:, 2])  # (20, N)
    c = st.c[ii]
    v = np.einsum("npi,in->pn", c, m)  # (4, N)
    cden, rden = v[1], v[3]
    ok = inside & (np.abs(cden) > 1e-12) & (np.abs(rden) > 1e-12)
    with np.errstate(divide="ignore", invalid="ignore"):
        cn, rn = v[0] / cden, v[2] / rden
        o = st.out[ii]
        col = cn * o[:, 1] + o[:, 0]
        row = rn * o[:, 3] + o[:, 2]
        jac = None
        if jacobian:
            dv = np.einsum("napj,jn->anp", st.dc[ii], m[:10])  # (3, N, 4)
            jac = np.empty((ii.size, 2, 3))
            jac[:, 0, :] = ((dv[:, :, 0] - cn * dv[:, :, 1]) / cden).T
            jac[:, 1, :] = ((dv[:, :, 2] - rn * dv[:, :, 3]) / rden).T
            jac *= st.jac_scale[ii]
    ok &= np.isfinite(col) & np.isfinite(row)
    col[~ok] = np.nan
    row[~ok] = np.nan
    if jac is not None:
        jac[~ok] = np.nan
    return RpcProjection(col=col, row=row, valid=ok, jac_geodetic=jac)
