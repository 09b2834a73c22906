"""Ephemeris: sampled ECEF positions (and velocities) of the perspective centre, interpolated.

Two interpolators (:class:`EphemerisInterpolation`):

* ``HERMITE`` — piecewise cubic Hermite on the two samples around ``t`` using positions *and*
  velocities (C1, exact for cubics; with 30 s Pleiades samples the error is ~1 cm);
* ``LAGRANGE`` — a Lagrange polynomial through the ``lagrange_points`` samples nearest ``t``
  (positions only; velocities are its derivative). The DigitalGlobe/ASP and usgscsm choice.

Times are float seconds relative to the model epoch. Outside ``[times_s[0], times_s[-1]]`` the
result is NaN (no extrapolation); :meth:`Ephemeris.covers` says whether a time span is inside.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

import numpy as np
from numpy.typing import ArrayLike, NDArray

from blockgraph.errors import InvalidInputError

F64 = NDArray[np.float64]

__all__ = ["Ephemeris", "EphemerisInterpolation"]


class EphemerisInterpolation(Enum):
    HERMITE = "hermite"
    LAGRANGE = "lagrange"


@dataclass(frozen=True)
class Ephemeris:
    """ECEF (or body-fixed) states of the sensor at sample times.

    ``times_s (M,)`` strictly increasing; ``positions_m (M,3)`` body-fixed metres;
    ``velocities_m_s (M,3)`` m/s or None (then only LAGRANGE is allowed).
    """

    times_s: F64
    positions_m: F64
    velocities_m_s: F64 | None = None
    interpolation: EphemerisInterpolation = EphemerisInterpolation.HERMITE
    lagrange_points: int = 8

    def __post_init__(self) -> None:
        t = np.asarray(self.times_s, dtype=float)
        p = np.asarray(self.positions_m, dtype=float)
        if t.ndim != 1 or t.size < 2:
            raise InvalidInputError(
                f"Ephemeris.times_s must be 1-D with at least 2 samples, got shape {t.shape}"
            )
        if p.shape != (t.size, 3):
            raise InvalidInputError(
                f"Ephemeris.positions_m must have shape ({t.size}, 3), got {p.shape}"
            )
        if not (np.isfinite(t).all() and np.isfinite(p).all()):
            raise InvalidInputError("Ephemeris times and positions must be finite")
        if np.any(np.diff(t) <= 0):
            k = int(np.flatnonzero(np.diff(t) <= 0)[0])
            raise InvalidInputError(
                f"Ephemeris.times_s must be strictly increasing (non-monotonic at sample {k + 1}: {t[k]} then {t[k + 1]})"
            )
        object.__setattr__(self, "times_s", t)
        object.__setattr__(self, "positions_m", p)
        if self.velocities_m_s is not None:
            v = np.asarray(self.velocities_m_s, dtype=float)
            if v.shape != p.shape or not np.isfinite(v).all():
                raise InvalidInputError(
                    f"Ephemeris.velocities_m_s must be finite with shape {p.shape}, got {v.shape}"
                )
            object.__setattr__(self, "velocities_m_s", v)
        if not isinstance(self.interpolation, EphemerisInterpolation):
            raise InvalidInputError(
                f"Ephemeris.interpolation must be an EphemerisInterpolation, got {self.interpolation!r}"
            )
        if self.interpolation is EphemerisInterpolation.HERMITE and self.velocities_m_s is None:
            raise InvalidInputError("Ephemeris: HERMITE interpolation needs velocities_m_s")
        if self.interpolation is EphemerisInterpolation.LAGRANGE and not (
            2 <= self.lagrange_points <= t.size
        ):
            raise InvalidInputError(
                f"Ephemeris.lagrange_points must be in [2, {t.size}], got {self.lagrange_points}"
            )

    @property
    def time_span_s(self) -> tuple[float, float]:
        return float(self.times_s[0]), float(self.times_s[-1])

    def covers(self, t_start_s: float, t_end_s: float) -> bool:
        return bool(self.times_s[0] <= t_start_s and t_end_s <= self.times_s[-1])

    def state_at(self, time_s: ArrayLike) -> tuple[F64, F64]:
        """Interpolated ``(positions_m (N,3), velocities_m_s (N,3))`` at ``time_s (N,)``; NaN outside."""
        t = np.atleast_1d(np.asarray(time_s, dtype=float))
        if self.interpolation is EphemerisInterpolation.HERMITE:
            pos, vel = self._hermite(t)
        else:
            pos, vel = self._lagrange(t)
        outside = ~((t >= self.times_s[0]) & (t <= self.times_s[-1]))
        pos[outside] = np.nan
        vel[outside] = np.nan
        return pos, vel

    def position_at(self, time_s: ArrayLike) -> F64:
        return self.state_at(time_s)[0]

    def velocity_at(self, time_s: ArrayLike) -> F64:
        return self.state_at(time_s)[1]

    def _hermite(self, t: F64) -> tuple[F64, F64]:
        ts, p = self.times_s, self.positions_m
        v = np.asarray(self.velocities_m_s)  # not None: checked in __post_init__
        k = np.clip(np.searchsorted(ts, t) - 1, 0, ts.size - 2)
        t0 = ts[k]
        h = ts[k + 1] - t0
        s = np.nan_to_num((t - t0) / h)[:, None]
        hh = h[:, None]
        s2, s3 = s * s, s * s * s
        h00, h10, h01, h11 = 2 * s3 - 3 * s2 + 1, s3 - 2 * s2 + s, -2 * s3 + 3 * s2, s3 - s2
        pos = h00 * p[k] + h10 * hh * v[k] + h01 * p[k + 1] + h11 * hh * v[k + 1]
        d00, d10, d01, d11 = 6 * s2 - 6 * s, 3 * s2 - 4 * s + 1, -6 * s2 + 6 * s, 3 * s2 - 2 * s
        vel = (d00 * p[k] + d01 * p[k + 1]) / hh + d10 * v[k] + d11 * v[k + 1]
        return pos, vel

    def _lagrange(self, t: F64) -> tuple[F64, F64]:
        ts, p = self.times_s, self.positions_m
        m = self.lagrange_points
        k = np.searchsorted(ts, t)
        start = np.clip(k - m // 2, 0, ts.size - m)
        idx = start[:, None] + np.arange(m)[None, :]  # (N, m)
        tn = ts[idx]  # (N, m)
        tc = np.nan_to_num(t)[:, None]
        # Centre and scale time for conditioning.
        t_mid = tn[:, m // 2 : m // 2 + 1]
        scale = tn[:, -1:] - tn[:, :1]
        x = (tc - t_mid) / scale
        xn = (tn - t_mid) / scale
        diff = x - xn  # (N, m)
        w = np.ones_like(xn)
        dw = np.zeros_like(xn)
        for j in range(m):
            # basis_j(x) = prod_{i != j} (x - x_i) / (x_j - x_i)
            num = np.ones(t.shape)
            dnum = np.zeros(t.shape)
            den = np.ones(t.shape)
            for i in range(m):
                if i == j:
                    continue
                dnum = dnum * diff[:, i] + num
                num = num * diff[:, i]
                den = den * (xn[:, j] - xn[:, i])
            w[:, j] = num / den
            dw[:, j] = dnum / den
        pts = p[idx]  # (N, m, 3)
        pos = np.einsum("nm,nmk->nk", w, pts)
        vel = np.einsum("nm,nmk->nk", dw, pts) / scale
        return pos, vel
