"""DEM readers: SRTM .hgt and geographic GeoTIFF, with an explicit vertical-datum choice."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from blockgraph.errors import FileFormatError, InvalidInputError, UnsupportedFormatError
from blockgraph.io import DemVertical, read_dem, read_rpc

VENTOUX_N_EGM96_M = 49.5  # EGM96 undulation near Mont Ventoux (about 49–50 m)


def _write_hgt(
    path: Path, n: int = 1201, fill: int = 100, voids: tuple[tuple[int, int], ...] = ()
) -> np.ndarray:
    grid = np.full((n, n), fill, dtype=">i2")
    grid[0, 0], grid[-1, -1], grid[0, -1] = 10, 20, 30
    for i, j in voids:
        grid[i, j] = -32768
    path.write_bytes(grid.tobytes())
    return grid


def test_srtm_tile_geometry_and_geoid_offset(tmp_path: Path) -> None:
    p = tmp_path / "S01W002.hgt"
    _write_hgt(p, voids=((5, 7),))
    dem = read_dem(p, geoid_offset_m=10.0)
    assert dem.heights_m.shape == (1201, 1201)
    assert (dem.lon0_deg, dem.lat0_deg) == (
        -2.0,
        0.0,
    )  # north-west node: SW corner (-1, -2) + 1° in lat
    assert dem.dlon_deg == pytest.approx(1 / 1200) and dem.dlat_deg == pytest.approx(-1 / 1200)
    assert dem.height_at(-2.0, 0.0)[()] == 20.0  # NW node: 10 + N
    assert dem.height_at(-1.0, -1.0)[()] == 30.0  # SE node
    assert dem.height_at(-1.0, 0.0)[()] == 40.0  # NE node
    assert np.isnan(dem.heights_m[5, 7]) and np.isnan(dem.height_at(-2 + 7 / 1200, -5 / 1200))
    assert dem.name == "S01W002"


def test_srtm_1_arcsecond(tmp_path: Path) -> None:
    p = tmp_path / "N10E020.SRTMGL1.hgt"
    _write_hgt(p, n=3601)
    dem = read_dem(p, vertical=DemVertical.ORTHOMETRIC_AS_ELLIPSOIDAL)
    assert dem.heights_m.shape == (3601, 3601) and dem.dlon_deg == pytest.approx(1 / 3600)
    assert (dem.lon0_deg, dem.lat0_deg) == (20.0, 11.0)


def test_srtm_requires_an_explicit_vertical_choice(tmp_path: Path) -> None:
    p = tmp_path / "N44E005.hgt"
    _write_hgt(p)
    with pytest.raises(InvalidInputError, match="geoid_offset_m"):
        read_dem(p)
    with pytest.raises(InvalidInputError, match="not ellipsoidal"):
        read_dem(p, vertical=DemVertical.ELLIPSOIDAL)
    with pytest.raises(InvalidInputError, match="not both"):
        read_dem(p, geoid_offset_m=1.0, vertical="orthometric-as-ellipsoidal")
    with pytest.raises(InvalidInputError, match="did you mean 'orthometric-as-ellipsoidal'"):
        read_dem(p, vertical="orthometric-as-elipsoidal")
    with pytest.raises(InvalidInputError, match="±150"):
        read_dem(p, geoid_offset_m=float("nan"))
    dem = read_dem(p, vertical="orthometric-as-ellipsoidal")
    assert dem.height_at(5.5, 44.5)[()] == 100.0


def test_srtm_bad_size_and_name(tmp_path: Path) -> None:
    p = tmp_path / "N44E005.hgt"
    p.write_bytes(b"\x00\x01" * 1000)
    with pytest.raises(FileFormatError, match="2884802 bytes") as info:
        read_dem(p, geoid_offset_m=0.0)
    assert info.value.field == "size"
    q = tmp_path / "tile.hgt"
    _write_hgt(q)
    with pytest.raises(FileFormatError, match="N44E005.hgt") as info:
        read_dem(q, geoid_offset_m=0.0)
    assert info.value.field == "file name"
    r = tmp_path / "dem.xyz"
    r.write_text("1 2 3\n")
    with pytest.raises(UnsupportedFormatError, match="unknown DEM format"):
        read_dem(r, geoid_offset_m=0.0)


def test_real_srtm_ventoux(shared_data: Path) -> None:
    path = shared_data / "pleiades_shareloc/ventoux/N44E005.hgt"
    raw = np.frombuffer(path.read_bytes(), dtype=">i2").reshape(1201, 1201)
    dem = read_dem(path, geoid_offset_m=VENTOUX_N_EGM96_M)
    assert (dem.lon0_deg, dem.lat0_deg) == (5.0, 45.0)
    # nodes reproduce the raw samples + N; voids are NaN
    i, j = 1000, 333
    assert dem.height_at(5 + j / 1200, 45 - i / 1200)[()] == pytest.approx(
        raw[i, j] + VENTOUX_N_EGM96_M, abs=1e-6
    )
    assert np.isnan(dem.heights_m[raw == -32768]).all() and (raw == -32768).any()
    # Mont Ventoux summit, 1909 m above the geoid, at (5.2786 E, 44.1741 N); a 3" DEM smooths it a little
    summit = dem.height_at(5.2786, 44.1741)[()] - VENTOUX_N_EGM96_M
    assert 1850 < summit < 1915


def test_real_srtm_localisation_on_dem(shared_data: Path) -> None:
    """Localise the Ventoux crop centre on the SRTM DEM: the point sits on the DEM surface."""
    dem = read_dem(
        shared_data / "pleiades_shareloc/ventoux/N44E005.hgt", geoid_offset_m=VENTOUX_N_EGM96_M
    )
    rpc = read_rpc(shared_data / "pleiades_shareloc/ventoux/left_image.geom")
    col, row = (
        np.array([5250.0, 5100.0]),
        np.array([5250.0, 5400.0]),
    )  # inside the 500x500 crop at (5000, 5000)
    lon, lat, h, ok = rpc.ground_from_image_dem(col, row, dem)
    assert ok.all()
    np.testing.assert_allclose(h, dem.height_at(lon, lat), atol=1e-3)
    c2, r2 = rpc.image_from_ground(lon, lat, h)
    assert np.max(np.hypot(c2 - col, r2 - row)) < 1e-6


def test_real_geographic_geotiff_dem(shared_data: Path) -> None:
    rasterio = pytest.importorskip("rasterio")
    path = shared_data / "pleiades_shareloc/physical_model/MNT_P1BP--2018122638935449CP.tif"
    with pytest.raises(InvalidInputError, match="vertical='ellipsoidal'"):
        read_dem(path)  # undeclared vertical datum: the caller must choose
    dem = read_dem(path, vertical="orthometric-as-ellipsoidal")
    with rasterio.open(path) as src:
        band = src.read(1).astype(float)
        t = src.transform
    assert dem.heights_m.shape == band.shape
    # pixel (i, j) centre is at the geotransform of (j + 0.5, i + 0.5)
    for i, j in ((0, 0), (10, 20), (band.shape[0] - 2, band.shape[1] - 2)):
        lon, lat = t.c + t.a * (j + 0.5), t.f + t.e * (i + 0.5)
        assert dem.height_at(lon, lat)[()] == pytest.approx(band[i, j], abs=1e-9)
    shifted = read_dem(path, geoid_offset_m=-10.0)
    np.testing.assert_allclose(shifted.heights_m, band - 10.0)


def test_projected_geotiff_dem_is_rejected(shared_data: Path) -> None:
    pytest.importorskip("rasterio")
    with pytest.raises(UnsupportedFormatError, match="geographic") as info:
        read_dem(shared_data / "orthority_testdata/ngi/dem.tif", geoid_offset_m=20.0)
    assert info.value.field == "CRS"


def _write_geotiff(path: Path, crs: str, data: np.ndarray, nodata: float | None = None) -> None:
    rasterio = pytest.importorskip("rasterio")
    from rasterio.transform import Affine

    with rasterio.open(
        path, "w", driver="GTiff", width=data.shape[1], height=data.shape[0], count=1, dtype="float32",
        crs=crs, transform=Affine(0.01, 0.0, 10.0, 0.0, -0.01, 50.0), nodata=nodata,
    ) as dst:  # fmt: skip
        dst.write(data.astype("float32")[None])


def test_ellipsoidal_geotiff_needs_no_choice(tmp_path: Path) -> None:
    p = tmp_path / "ell.tif"
    data = np.arange(12.0).reshape(3, 4)
    data[1, 2] = -9999.0
    _write_geotiff(p, "EPSG:4979", data, nodata=-9999.0)
    dem = read_dem(p)
    assert dem.lon0_deg == pytest.approx(10.005) and dem.lat0_deg == pytest.approx(49.995)
    assert dem.dlon_deg == pytest.approx(0.01) and dem.dlat_deg == pytest.approx(-0.01)
    assert np.isnan(dem.heights_m[1, 2]) and dem.heights_m[0, 1] == 1.0
    with pytest.raises(InvalidInputError, match="already ellipsoidal"):
        read_dem(p, geoid_offset_m=5.0)


def test_geoid_geotiff_rejects_ellipsoidal_claim(tmp_path: Path) -> None:
    p = tmp_path / "egm.tif"
    _write_geotiff(p, "EPSG:4326+5773", np.ones((3, 3)))  # WGS84 + EGM96 height
    with pytest.raises(InvalidInputError, match="geoid"):
        read_dem(p, vertical=DemVertical.ELLIPSOIDAL)
    assert read_dem(p, geoid_offset_m=30.0).heights_m[0, 0] == 31.0
