"""Synthetic terrain: smooth hills plus fractal roughness, as a :class:`GridDem` of ellipsoidal heights.

The DEM *is* the truth: ground points of a simulated block take their heights from
:meth:`GridDem.height_at` (bilinear), so nothing downstream depends on the generator's internals.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from blockgraph.errors import InvalidInputError
from blockgraph.frames.dem import GridDem
from blockgraph.frames.geodesy import DEG, WGS84

F64 = NDArray[np.float64]

__all__ = ["TerrainSpec", "SyntheticTerrain", "make_terrain"]

#: Largest DEM the generator builds; coarser spacing is chosen above it (keeps generation fast).
MAX_DEM_CELLS = 4_000_000


@dataclass(frozen=True)
class TerrainSpec:
    """Parameters of a synthetic terrain over a lon/lat box.

    ``base_h_m``: mean ellipsoidal height; ``relief_m``: peak-to-peak amplitude of the smooth
    hills; ``roughness_m``: standard deviation of the fractal roughness (spectral slope
    ``beta``: power ∝ f^−beta); ``spacing_m``: requested node spacing (coarsened if the grid
    would exceed :data:`MAX_DEM_CELLS`); ``n_hills``: number of Gaussian hills and valleys.
    """

    lon_min_deg: float
    lon_max_deg: float
    lat_min_deg: float
    lat_max_deg: float
    base_h_m: float = 500.0
    relief_m: float = 800.0
    roughness_m: float = 15.0
    spacing_m: float = 90.0
    n_hills: int = 12
    beta: float = 3.0

    def __post_init__(self) -> None:
        vals = [
            self.lon_min_deg,
            self.lon_max_deg,
            self.lat_min_deg,
            self.lat_max_deg,
            self.base_h_m,
            self.relief_m,
            self.roughness_m,
            self.spacing_m,
            self.beta,
        ]
        if not np.isfinite(vals).all():
            raise InvalidInputError(f"TerrainSpec values must be finite, got {vals}")
        if self.lon_max_deg <= self.lon_min_deg or self.lat_max_deg <= self.lat_min_deg:
            raise InvalidInputError(
                f"TerrainSpec box is empty: lon [{self.lon_min_deg}, {self.lon_max_deg}], lat [{self.lat_min_deg}, {self.lat_max_deg}]"
            )
        if abs(self.lat_min_deg) > 89 or abs(self.lat_max_deg) > 89:
            raise InvalidInputError("TerrainSpec latitudes must lie within ±89°")
        if self.relief_m < 0 or self.roughness_m < 0 or self.spacing_m <= 0 or self.n_hills < 0:
            raise InvalidInputError(
                "TerrainSpec relief_m, roughness_m, n_hills must be >= 0 and spacing_m > 0"
            )


@dataclass(frozen=True)
class SyntheticTerrain:
    """A generated terrain: the DEM (ellipsoidal heights) and the spec and seed that made it."""

    dem: GridDem
    spec: TerrainSpec
    seed: int

    def __post_init__(self) -> None:
        if not isinstance(self.dem, GridDem) or not isinstance(self.spec, TerrainSpec):
            raise InvalidInputError("SyntheticTerrain needs a GridDem and a TerrainSpec")

    @property
    def height_range_m(self) -> tuple[float, float]:
        return float(np.nanmin(self.dem.heights_m)), float(np.nanmax(self.dem.heights_m))

    def height_at(self, lon_deg: ArrayLike, lat_deg: ArrayLike) -> F64:
        return self.dem.height_at(lon_deg, lat_deg)


def _fractal_noise(rng: np.random.Generator, ny: int, nx: int, beta: float) -> F64:
    """Zero-mean, unit-std noise with power spectrum ∝ f^−beta (spectral synthesis)."""
    fy = np.fft.fftfreq(ny)[:, None]
    fx = np.fft.rfftfreq(nx)[None, :]
    f = np.hypot(fx, fy)
    f[0, 0] = np.inf
    amp = f ** (-beta / 2.0)
    spec = amp * (
        rng.standard_normal((ny, nx // 2 + 1)) + 1j * rng.standard_normal((ny, nx // 2 + 1))
    )
    out = np.fft.irfft2(spec, s=(ny, nx))
    std = out.std()
    return out / std if std > 0 else out


def make_terrain(spec: TerrainSpec, seed: int = 0) -> SyntheticTerrain:
    """Generate a terrain for ``spec`` with ``np.random.default_rng(seed)``.

    The grid runs north-up (``dlat_deg < 0``) with nodes on the box edges; a 2-node margin is
    added on each side so that points on the box boundary interpolate without NaN.
    """
    rng = np.random.default_rng(seed)
    lat_mid = 0.5 * (spec.lat_min_deg + spec.lat_max_deg) * DEG
    m_per_deg_lat = WGS84.meridian_radius(lat_mid) * DEG
    m_per_deg_lon = WGS84.prime_vertical_radius(lat_mid) * np.cos(lat_mid) * DEG
    width_m = (spec.lon_max_deg - spec.lon_min_deg) * m_per_deg_lon
    height_m = (spec.lat_max_deg - spec.lat_min_deg) * m_per_deg_lat
    spacing = max(spec.spacing_m, np.sqrt(width_m * height_m / MAX_DEM_CELLS))
    nx = int(np.ceil(width_m / spacing)) + 5
    ny = int(np.ceil(height_m / spacing)) + 5
    dlon = spacing / m_per_deg_lon
    dlat = spacing / m_per_deg_lat
    lon0 = spec.lon_min_deg - 2 * dlon
    lat0 = spec.lat_max_deg + 2 * dlat
    # Hills in metric coordinates relative to the box (x east, y south from the grid origin).
    x = (np.arange(nx) * spacing)[None, :]
    y = (np.arange(ny) * spacing)[:, None]
    hills = np.zeros((ny, nx))
    size = max(width_m, height_m)
    for _ in range(spec.n_hills):
        cx, cy = rng.uniform(0, nx * spacing), rng.uniform(0, ny * spacing)
        sx, sy = rng.uniform(0.05, 0.3, 2) * size
        amp = rng.uniform(0.3, 1.0) * rng.choice([-1.0, 1.0])
        # Separable: an outer product of 1-D Gaussians (no exp over the whole grid).
        hills += (amp * np.exp(-0.5 * ((y - cy) / sy) ** 2)) * np.exp(-0.5 * ((x - cx) / sx) ** 2)
    tilt = rng.normal(0, 0.1, 2)
    hills += tilt[0] * (x / size - 0.5) + tilt[1] * (y / size - 0.5)
    ptp = float(np.ptp(hills))
    hills = (hills - hills.mean()) * (spec.relief_m / ptp if ptp > 0 else 0.0)
    rough = _fractal_noise(rng, ny, nx, spec.beta) * spec.roughness_m
    heights = spec.base_h_m + hills + rough
    dem = GridDem(heights, lon0, lat0, dlon, -dlat, name=f"synthetic-terrain-{seed}")
    return SyntheticTerrain(dem=dem, spec=spec, seed=seed)
