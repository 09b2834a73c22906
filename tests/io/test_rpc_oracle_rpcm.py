"""blockgraph vs rpcm (an independent implementation) on every real RPC model, and localisation.

How the rpcm model is built, per format, and the convention offset between the two:

============  ===========================================  ==================================
format        rpcm model                                   offset blockgraph − rpcm
============  ===========================================  ==================================
RPC text      ``rpc_from_rpc_file`` (IKONOS reader)        0 (both 0-based pixel centre)
DG XML        ``rpc_from_rpc_file`` (WorldView reader)     0
DIMAP v2      ``rpc_from_rpc_file`` (Pleiades reader)      0 (rpcm also subtracts 1)
GeoTIFF       ``rpc_from_geotiff``                         0
JSON          ``RPCModel(d["rpc"], dict_format="rpcm")``   0 (the JSON is an rpcm dict)
OSSIM geom    ``RPCModel(dict)`` from the raw keys         0 (geom is 0-based)
DIMAP v1      ``RPCModel(dict)`` from the raw XML, with    0 (the test applies DIMAP's −1
              the −1 that rpcm applies to DIMAP v2         as rpcm does for v2)
============  ===========================================  ==================================

rpcm has no reader for OSSIM .geom or the PHRDIMAP Global_RFM, so for those the test builds the
GDAL-style dict rpcm expects from the file's raw text with plain string handling (independent of
blockgraph's readers); rpcm still does the evaluation.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from xml.etree import ElementTree

import numpy as np
import pytest

from blockgraph.io import RpcFormat, read_rpc
from tests.io.test_rpc_real_files import REAL_IDS, REAL_RPC_FILES, STRIP_2025, domain_points

rpcm = pytest.importorskip("rpcm")

N_POINTS = 10_000
TOL_PX = 1e-6
CONVENTION_OFFSET_PX = (
    0.0  # see the module docstring: every rpcm model here is 0-based pixel centre
)


def _rpcm_from_geom(path: Path):
    kv = {}
    for line in path.read_text().splitlines():
        k, _, v = line.partition(":")
        kv[k.strip()] = v.strip()
    d = {k.upper(): kv[k] for k in ("line_off", "samp_off", "lat_off", "long_off", "height_off",
                                    "line_scale", "samp_scale", "lat_scale", "long_scale", "height_scale")}  # fmt: skip
    for name in ("line_num", "line_den", "samp_num", "samp_den"):
        d[f"{name.upper()}_COEFF"] = " ".join(kv[f"{name}_coeff_{i:02d}"] for i in range(20))
    return rpcm.RPCModel(d)


def _rpcm_from_dimap_v1(path: Path):
    rfm = ElementTree.parse(path).getroot().find(".//Global_RFM")
    val = rfm.find("RFM_Validity")
    d = {}
    for tag, key in (
        ("Lon", "LONG"),
        ("Lat", "LAT"),
        ("Alt", "HEIGHT"),
        ("Col", "SAMP"),
        ("Row", "LINE"),
    ):
        d[f"{key}_SCALE"] = float(val.find(f"{tag}/A").text)
        d[f"{key}_OFF"] = float(val.find(f"{tag}/B").text) - (
            1.0 if key in ("SAMP", "LINE") else 0.0
        )
    for tag, key in (("F_COL", "SAMP"), ("F_ROW", "LINE")):
        c = rfm.find(f"Inverse_Model/{tag}").text.split()
        d[f"{key}_NUM_COEFF"] = " ".join(c[:20])
        d[f"{key}_DEN_COEFF"] = " ".join(c[20:])
    return rpcm.RPCModel(d)


def rpcm_model(path: Path, fmt: RpcFormat):
    if fmt is RpcFormat.GEOTIFF:
        return rpcm.rpc_from_geotiff(str(path))
    if fmt is RpcFormat.JSON:
        return rpcm.RPCModel(json.loads(path.read_text())["rpc"], dict_format="rpcm")
    if fmt is RpcFormat.OSSIM_GEOM:
        return _rpcm_from_geom(path)
    if fmt is RpcFormat.DIMAP_V1:
        return _rpcm_from_dimap_v1(path)
    return rpcm.rpc_from_rpc_file(str(path))


def max_rpcm_difference_px(path: Path, fmt: RpcFormat, n: int = N_POINTS, seed: int = 0) -> float:
    """Max |blockgraph − rpcm| (px, hypot of col/row) over ``n`` random points of the domain."""
    ours = read_rpc(path)
    theirs = rpcm_model(path, fmt)
    lon, lat, h = domain_points(ours, n, seed)
    c1, r1 = ours.image_from_ground(lon, lat, h)
    c2, r2 = theirs.projection(lon, lat, h)
    c2 = np.asarray(c2) + CONVENTION_OFFSET_PX
    r2 = np.asarray(r2) + CONVENTION_OFFSET_PX
    assert np.isfinite(c1).all() and np.isfinite(r1).all()
    return float(np.max(np.hypot(c1 - c2, r1 - r2)))


@pytest.mark.parametrize(("rel", "fmt"), REAL_RPC_FILES, ids=REAL_IDS)
def test_projection_matches_rpcm(shared_data: Path, rel: str, fmt: RpcFormat) -> None:
    assert max_rpcm_difference_px(shared_data / rel, fmt) <= TOL_PX


def test_rpcm_geom_dict_is_read_as_zero_based(shared_data: Path) -> None:
    """The hand-built geom dict and rpcm's own DIMAP reader agree (Ventoux left scene), so the
    geom oracle's 0 offset is rpcm's convention, not an assumption."""
    geom = _rpcm_from_geom(shared_data / "pleiades_shareloc/ventoux/left_image.geom")
    xml = rpcm.rpc_from_rpc_file(
        str(
            shared_data
            / "pleiades_shareloc/ventoux/RPC_PHR1B_P_201308051042194_SEN_690908101-001.XML"
        )
    )
    ours = read_rpc(shared_data / "pleiades_shareloc/ventoux/left_image.geom")
    lon, lat, h = domain_points(ours, 1000, 5)
    c1, r1 = geom.projection(lon, lat, h)
    c2, r2 = xml.projection(lon, lat, h)
    assert np.max(np.hypot(np.asarray(c1) - c2, np.asarray(r1) - r2)) < 1e-6


def image_box(path: Path, fmt: RpcFormat) -> tuple[float, float, float, float]:
    """(col_min, col_max, row_min, row_max) of the image the model describes, internal pixels.

    For GeoTIFFs the image is the TIFF itself (s2p crop RPCs have full-scene-like offsets, so
    the offsets/scales do not describe the crop); otherwise the vendor box ``off ± scale``.
    """
    if fmt is RpcFormat.GEOTIFF:
        rasterio = pytest.importorskip("rasterio")
        with rasterio.open(path) as src:
            return 0.0, src.width - 1.0, 0.0, src.height - 1.0
    e = read_rpc(path).extent()
    return e.col_min, e.col_max, e.row_min, e.row_max


@pytest.mark.parametrize(("rel", "fmt"), REAL_RPC_FILES, ids=REAL_IDS)
def test_localisation_round_trip(shared_data: Path, rel: str, fmt: RpcFormat) -> None:
    """image → ground_from_image (random heights in the model's range) → image_from_ground: ≤ 1e-6 px."""
    path = shared_data / rel
    model = read_rpc(path)
    c0, c1, r0, r1 = image_box(path, fmt)
    u = np.random.default_rng(7).uniform(0.0, 1.0, size=(3, N_POINTS))
    col = c0 + u[0] * (c1 - c0)
    row = r0 + u[1] * (r1 - r0)
    h = model.h_off + (2.0 * u[2] - 1.0) * model.h_scale
    lon, lat, ok = model.localise(col, row, h)
    assert ok.all()
    col2, row2 = model.image_from_ground(lon, lat, h)
    assert np.max(np.hypot(col2 - col, row2 - row)) <= TOL_PX
    lon_b, lat_b = model.ground_from_image(col[:100], row[:100], h[:100])  # the public entry point
    np.testing.assert_allclose(lon_b, lon[:100], rtol=0, atol=1e-10)
    np.testing.assert_allclose(lat_b, lat[:100], rtol=0, atol=1e-10)


def test_2025_strip_localises_despite_inconsistent_direct_rfm(shared_data: Path) -> None:
    """The 2025 Pleiades strip's image→ground RFM is ~70 px off its ground→image RFM; localisation
    must invert ground→image (it only starts from the direct RFM)."""
    model = read_rpc(shared_data / STRIP_2025)
    assert model.inverse is not None
    lon, lat, h = domain_points(model, N_POINTS, 11)
    col, row = model.image_from_ground(lon, lat, h)
    # Evaluate the vendor direct RFM at the projected pixels and project its answer back.
    inv = model.inverse
    from blockgraph.sensors.rpc.model import rpc_monomials

    m = rpc_monomials(
        (col - model.col_off) / model.col_scale,
        (row - model.row_off) / model.row_scale,
        (h - model.h_off) / model.h_scale,
    )
    lon_d = (inv.lon_num @ m) / (inv.lon_den @ m) * model.lon_scale + model.lon_off
    lat_d = (inv.lat_num @ m) / (inv.lat_den @ m) * model.lat_scale + model.lat_off
    cd, rd = model.image_from_ground(lon_d, lat_d, h)
    disagreement = np.nanmax(np.hypot(cd - col, rd - row))
    assert 30.0 < disagreement < 200.0  # INDEX.md: ~70 px
    lon2, lat2, ok = model.localise(col, row, h)
    assert ok.all()
    col2, row2 = model.image_from_ground(lon2, lat2, h)
    assert np.max(np.hypot(col2 - col, row2 - row)) <= TOL_PX


def test_rpcm_dimap_offset_is_minus_one(shared_data: Path) -> None:
    """rpcm's DIMAP v2 reader subtracts 1 from SAMP_OFF/LINE_OFF, like blockgraph (checked, not assumed)."""
    path = shared_data / "rpc_samples_rpcm/rpc_PLEIADES.xml"
    text = path.read_text()
    samp_off = float(re.search(r"<SAMP_OFF>([^<]+)</SAMP_OFF>", text).group(1))
    assert rpcm.rpc_from_rpc_file(str(path)).col_offset == samp_off - 1
    assert read_rpc(path).col_off == samp_off - 1
