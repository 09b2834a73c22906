"""Virtual-strip shifts on a DEM with voids or partial coverage: mean-height fallback or a clear error.

The scenes here are windows of one synthetic strip, except that the later scene's rows move by
``K_PX_PER_M`` px per metre of height (a slightly different view direction), so that the shift
between them depends on the height and the truth of the fallback is measurable:
``shift_row = OFFSET_ROW - K * (mean over the overlap nodes of h - H0)``.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pytest

from blockgraph.errors import InvalidInputError
from blockgraph.frames.dem import ConstantHeight, GridDem
from blockgraph.io import read_dem, read_rpc
from blockgraph.sensors.base import ImageExtent
from blockgraph.sensors.rpc.correction import CorrectedRpc
from blockgraph.sensors.rpc.model import RpcModel
from blockgraph.sensors.strip import STRIP_MIN_DEM_COVERAGE, derive_strip_shifts
from tests.sensors.rpc_factory import synthetic_rpc

K_PX_PER_M = 0.004
H0_M = 100.0
OFFSET = (3.0, 5500.0)  # strip = later scene + OFFSET (the earlier scene is the strip's start)
LINES = 6000.0
STRIP_LOG = "blockgraph.sensors.strip"


class _Window:
    """Scene of ``strip`` at ``offset`` whose rows also move by ``k`` px per metre above ``h0``."""

    def __init__(self, strip: RpcModel, offset: tuple[float, float], k: float, name: str):
        self.strip, self.offset, self.k, self.name = strip, offset, k, name
        self._extent = ImageExtent(
            0.0, 29990.0, 0.0, LINES - 1, strip.h_off - strip.h_scale, strip.h_off + strip.h_scale
        )

    def extent(self) -> ImageExtent:
        return self._extent

    def image_from_ground(self, lon, lat, h):  # type: ignore[no-untyped-def]
        c, r = self.strip.image_from_ground(lon, lat, h)
        return c - self.offset[0], r - self.offset[1] + self.k * (np.asarray(h, float) - H0_M)

    def ground_from_image(self, col, row, h):  # type: ignore[no-untyped-def]
        h = np.asarray(h, float)
        return self.strip.ground_from_image(
            np.asarray(col, float) + self.offset[0],
            np.asarray(row, float) + self.offset[1] - self.k * (h - H0_M),
            h,
        )


def _strip() -> RpcModel:
    # heights 0–1000 m (the RPC's h_off ± h_scale)
    return synthetic_rpc(np.random.default_rng(11), size_px=30000.0, h0=500.0)


def _scenes() -> dict[str, _Window]:
    s = _strip()
    return {"a": _Window(s, (0.0, 0.0), 0.0, "a"), "b": _Window(s, OFFSET, K_PX_PER_M, "b")}


def _dem(
    heights,
    *,
    lon_shift: float = 0.0,
    void_strip_rows: tuple[float, float] | None = None,
    name="dem",
) -> GridDem:  # type: ignore[no-untyped-def]
    """A DEM over the strip's footprint (``heights(lon, lat)``); optionally void where the strip's
    rows (at the DEM height) lie in ``void_strip_rows``; ``lon_shift`` moves it elsewhere."""
    lon = np.linspace(13.25, 13.55, 601)  # cells of 0.0005° ≈ 60 × 35 m ≈ 100 × 60 px
    lat = np.linspace(52.65, 52.45, 401)
    glon, glat = np.meshgrid(lon, lat)
    h = np.asarray(heights(glon, glat), float) * np.ones_like(glon)
    if void_strip_rows is not None:
        _, r = _strip().image_from_ground(glon.ravel(), glat.ravel(), h.ravel())
        r = r.reshape(h.shape)
        h = np.where((r > void_strip_rows[0]) & (r < void_strip_rows[1]), np.nan, h)
    return GridDem(h, lon[0] + lon_shift, lat[0], lon[1] - lon[0], lat[1] - lat[0], name=name)


def _flat(h_m: float):  # type: ignore[no-untyped-def]
    return lambda lon, lat: np.full_like(lon, h_m)


def _bumpy(lon, lat):  # type: ignore[no-untyped-def]
    return 500.0 + 300.0 * np.sin(2 * np.pi * (lon - 13.2) / 0.05) * np.cos(2 * np.pi * lat / 0.04)


def _truth_row(mean_h_m: float) -> float:
    return OFFSET[1] - K_PX_PER_M * (mean_h_m - H0_M)


def test_full_dem_is_used_everywhere_and_quiet(caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.WARNING, logger=STRIP_LOG)
    models = _scenes()
    res = derive_strip_shifts("s1", models, ["a", "b"], surface=_dem(_flat(900.0)), ordered=True)
    (p,) = res.pairs
    assert p.n_no_dem == 0 and p.n_grid > 40 and res.as_dict()["pairs"][0]["n_grid_no_dem"] == 0
    np.testing.assert_allclose(res.shift_of("b"), (OFFSET[0], _truth_row(900.0)), atol=1e-4)
    assert not caplog.records
    # the DEM matters here: the mean height alone is 3.2 px off
    flat = derive_strip_shifts("s1", models, ["a", "b"], mean_height_m=H0_M, ordered=True)
    assert abs(flat.shift_of("b")[1] - res.shift_of("b")[1]) == pytest.approx(3.2, abs=1e-4)
    same = derive_strip_shifts(
        "s1", models, ["a", "b"], surface=ConstantHeight(900.0), ordered=True
    )
    np.testing.assert_allclose(same.shift_px, res.shift_px, atol=1e-6)


def test_void_nodes_take_the_strip_mean_height_exactly(caplog: pytest.LogCaptureFixture) -> None:
    """Flat DEM at 900 m with a void over part of the overlap, mean height 100 m: each overlap
    node's shift is that of its height, so the pair's shift is exactly the node-weighted mix."""
    caplog.set_level(logging.WARNING, logger=STRIP_LOG)
    models = _scenes()
    dem = _dem(_flat(900.0), void_strip_rows=(5400.0, 5750.0), name="holed")
    res = derive_strip_shifts("s1", models, ["a", "b"], surface=dem, mean_height_m=H0_M, ordered=True)  # fmt: skip
    (p,) = res.pairs
    n, n_void = p.n_grid, p.n_no_dem
    assert 0.2 * n < n_void < 0.8 * n  # part of the overlap is void
    mixed = ((n - n_void) * 900.0 + n_void * H0_M) / n
    np.testing.assert_allclose(res.shift_of("b"), (OFFSET[0], _truth_row(mixed)), atol=1e-4)
    (rec,) = caplog.records
    assert rec.levelno == logging.WARNING
    msg = rec.getMessage()
    assert "strip 's1'" in msg and "DEM 'holed'" in msg
    assert f"no height at {n_void} of the {n}" in msg and "mean height 100.0 m" in msg


def test_void_on_real_terrain_stays_within_what_the_fallback_allows(
    caplog: pytest.LogCaptureFixture,
) -> None:
    caplog.set_level(logging.WARNING, logger=STRIP_LOG)
    models = _scenes()
    full = derive_strip_shifts("s1", models, ["a", "b"], surface=_dem(_bumpy), mean_height_m=500.0, ordered=True)  # fmt: skip
    holed = _dem(_bumpy, void_strip_rows=(5400.0, 5700.0))
    res = derive_strip_shifts("s1", models, ["a", "b"], surface=holed, mean_height_m=500.0, ordered=True)  # fmt: skip
    (p,) = res.pairs
    assert p.n_no_dem > 0 and full.pairs[0].n_no_dem == 0
    # void nodes use 500 m instead of the terrain (500 ± 300 m): the pair's row shift moves by at
    # most K * (share of void nodes) * 300 m; across track nothing moves
    bound = K_PX_PER_M * p.n_no_dem / p.n_grid * 300.0
    d = np.subtract(res.shift_of("b"), full.shift_of("b"))
    assert abs(d[1]) <= bound + 1e-4 and abs(d[0]) < 1e-4
    assert p.max_dev_px < 2.0  # the fallback does not make the pair look inconsistent
    assert len(caplog.records) == 1 and "strip 's1'" in caplog.records[0].getMessage()


def test_dem_of_another_area_is_a_clear_error() -> None:
    models = _scenes()
    elsewhere = _dem(_flat(900.0), lon_shift=2.0, name="N52E015")
    with pytest.raises(InvalidInputError) as info:
        derive_strip_shifts("s1", models, ["a", "b"], surface=elsewhere, ordered=True)
    msg = str(info.value)
    assert "strip 's1'" in msg and "DEM 'N52E015'" in msg
    assert "gives a height at only 0 of the" in msg and "(0%;" in msg
    assert "the DEM lon 15.250–15.550°" in msg and "mean height" in msg


def test_dem_covering_too_little_of_the_strip_is_refused() -> None:
    models = _scenes()
    # void everywhere but a sliver at the far end of the overlap (well under 10% of its nodes)
    dem = _dem(_flat(900.0), void_strip_rows=(-1e9, 5990.0), name="sliver")
    with pytest.raises(InvalidInputError, match=rf"strip 's1': the DEM 'sliver' gives a height at only \d+ .*at least {STRIP_MIN_DEM_COVERAGE:.0%} needed"):  # fmt: skip
        derive_strip_shifts("s1", models, ["a", "b"], surface=dem, ordered=True)


def _ventoux_windows(rpc: RpcModel, step: float = 20000.0) -> dict[str, CorrectedRpc]:
    """Two along-track windows of the real Ventoux scene: rows [0, 24000) and [step, step + 22000)."""
    e = rpc.extent()
    out = {}
    for name, (r0, lines) in {"w0": (0.0, 24000.0), "w1": (step, 22000.0)}.items():
        out[name] = CorrectedRpc(
            rpc,
            lambda c, r, o=r0: (np.zeros_like(c), np.zeros_like(r) - o),
            name=name,
            image_extent=ImageExtent(e.col_min, e.col_max, 0.0, lines, e.h_min_m, e.h_max_m),
        )
    return out


def test_real_srtm_with_a_void_band_and_of_another_area(
    shared_data: Path, caplog: pytest.LogCaptureFixture
) -> None:
    """Windows of the real Pleiades Ventoux scene on the real SRTM tile: the known window offset is
    recovered on the full DEM and on one voided over part of the overlap; the same tile under the
    synthetic Berlin scenes (the reviewer's case: a DEM of another area) is refused by name."""
    caplog.set_level(logging.WARNING, logger=STRIP_LOG)
    folder = shared_data / "pleiades_shareloc/ventoux"
    dem = read_dem(folder / "N44E005.hgt", geoid_offset_m=49.5)
    models = _ventoux_windows(read_rpc(folder / "left_image.geom"))
    full = derive_strip_shifts("ventoux", models, ["w1", "w0"], surface=dem)
    assert full.images == ("w0", "w1") and full.pairs[0].n_no_dem == 0 and not caplog.records
    np.testing.assert_allclose(full.shift_of("w1"), (0.0, 20000.0), atol=1e-3)
    # void the DEM over the first third of the overlap (strip rows 20000–21300)
    h = dem.heights_m.copy()
    ny, nx = h.shape
    glon, glat = np.meshgrid(
        dem.lon0_deg + np.arange(nx) * dem.dlon_deg, dem.lat0_deg + np.arange(ny) * dem.dlat_deg
    )
    near = np.flatnonzero((glon > 5.1) & (glon < 5.5) & (glat > 44.0) & (glat < 44.3))
    rpc = read_rpc(folder / "left_image.geom")
    _, r = rpc.image_from_ground(glon.flat[near], glat.flat[near], h.flat[near])
    h.flat[near[(r > 20000) & (r < 21300)]] = np.nan
    holed = GridDem(h, dem.lon0_deg, dem.lat0_deg, dem.dlon_deg, dem.dlat_deg, name=dem.name)
    res = derive_strip_shifts("ventoux", models, ["w0", "w1"], surface=holed, ordered=True)
    assert 0 < res.pairs[0].n_no_dem < res.pairs[0].n_grid
    np.testing.assert_allclose(res.shift_of("w1"), (0.0, 20000.0), atol=1e-3)
    assert len(caplog.records) == 1 and "strip 'ventoux'" in caplog.records[0].getMessage()
    with pytest.raises(InvalidInputError, match=r"strip 's1': the DEM 'N44E005' gives a height at only 0 of"):  # fmt: skip
        derive_strip_shifts("s1", _scenes(), ["a", "b"], surface=dem, ordered=True)
