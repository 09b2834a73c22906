"""Independent references for the physical-model tests: vendor RFMs through rpcm, the CNES grid.

Kept apart from the tests so the measurement code is shared and readable.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Callable
from pathlib import Path

import numpy as np

from blockgraph.frames.geodesy import ecef_from_geodetic
from blockgraph.sensors.pushbroom import PushbroomModel


def dimap_v1_global_rfm(path: Path):
    """The file's own Global_RFM as an ``rpcm.RPCModel`` (0-based pixel centres, like ours).

    DIMAP v1: ``F_COL``/``F_ROW`` hold 20 numerator then 20 denominator coefficients in the RPC00B
    monomial order (as shareloc reads them); normalisation ``(x - B) / A`` from ``RFM_Validity``;
    pixels 1-based (B - 1 gives the 0-based offset).
    """
    import rpcm

    g = ET.parse(path).getroot().find("Geoposition/Rational_Sensor_Model/Global_RFM")
    v = g.find("RFM_Validity")

    def ab(name: str) -> tuple[float, float]:
        return float(v.find(f"{name}/A").text), float(v.find(f"{name}/B").text)

    def coeffs(tag: str) -> list[str]:
        c = g.find(tag).text.split()
        assert len(c) == 40
        return c

    col, row = coeffs("Inverse_Model/F_COL"), coeffs("Inverse_Model/F_ROW")
    lon, lat = coeffs("Direct_Model/F_LON"), coeffs("Direct_Model/F_LAT")
    (a_lon, b_lon), (a_lat, b_lat), (a_h, b_h) = ab("Lon"), ab("Lat"), ab("Alt")
    (a_c, b_c), (a_r, b_r) = ab("Col"), ab("Row")
    d = {
        "LINE_OFF": b_r - 1.0, "SAMP_OFF": b_c - 1.0, "LAT_OFF": b_lat, "LONG_OFF": b_lon, "HEIGHT_OFF": b_h,
        "LINE_SCALE": a_r, "SAMP_SCALE": a_c, "LAT_SCALE": a_lat, "LONG_SCALE": a_lon, "HEIGHT_SCALE": a_h,
        "LINE_NUM_COEFF": " ".join(row[:20]), "LINE_DEN_COEFF": " ".join(row[20:]),
        "SAMP_NUM_COEFF": " ".join(col[:20]), "SAMP_DEN_COEFF": " ".join(col[20:]),
        "LON_NUM_COEFF": " ".join(lon[:20]), "LON_DEN_COEFF": " ".join(lon[20:]),
        "LAT_NUM_COEFF": " ".join(lat[:20]), "LAT_DEN_COEFF": " ".join(lat[20:]),
    }  # fmt: skip
    return rpcm.RPCModel(d, dict_format="geotiff")


def compare_with_rpc(
    model: PushbroomModel, rpc, h_min_m: float, h_max_m: float, n: int = 4000, seed: int = 0
) -> dict[str, float]:
    """Rigorous ground points of random image points vs the RPC's projection of them (px), and
    vs the RPC's direct localisation if it has one (m). Returns median/max figures."""
    rng = np.random.default_rng(seed)
    col = rng.uniform(-0.5, model.n_cols - 0.5, n)
    row = rng.uniform(-0.5, model.n_rows - 0.5, n)
    h = rng.uniform(h_min_m, h_max_m, n)
    lon, lat = model.ground_from_image(col, row, h)
    c_rpc, r_rpc = rpc.projection(lon, lat, h)
    px = np.hypot(np.asarray(c_rpc) - col, np.asarray(r_rpc) - row)
    out = {"px_median": float(np.median(px)), "px_max": float(px.max())}
    if hasattr(rpc, "lon_num"):
        lo_r, la_r = rpc.localization(col, row, h)
        m = np.linalg.norm(
            ecef_from_geodetic(lo_r, la_r, h) - ecef_from_geodetic(lon, lat, h), axis=1
        )
        out |= {"m_median": float(np.median(m)), "m_max": float(m.max())}
    return out


def compare_with_cnes_grid(model: PushbroomModel, grid_path: Path) -> dict[str, float]:
    """Model vs the CNES direct-location grid: ground distance (m) of the grid's lon/lat from the
    model's localisation of the grid nodes, and the pixel distance of the model's projection of
    the grid's lon/lat from the nodes. Grid node coordinates are corner-based (first pixel centre
    0.5): subtract 0.5 for internal pixels; bands are (lon, lat) pairs at ``ALTITUDE_B{k}``."""
    import rasterio

    with rasterio.open(grid_path) as ds:
        bands = ds.read().astype(float)
        tags = ds.tags()
        tr = ds.transform
    if tags.get("REF") not in ("EPSG:4269", "EPSG:4326"):
        raise AssertionError(f"unexpected grid CRS tag {tags.get('REF')!r}")
    ni, nj = bands.shape[1:]
    jj, ii = np.meshgrid(np.arange(nj), np.arange(ni))
    col = (tr.c + tr.a * jj).ravel() - 0.5
    row = (tr.f + tr.e * ii).ravel() - 0.5
    dist_m, dist_px = [], []
    for b in range(0, bands.shape[0], 2):
        h_lon, h_lat = float(tags[f"ALTITUDE_B{b}"]), float(tags[f"ALTITUDE_B{b + 1}"])
        if h_lon != h_lat:
            raise AssertionError(f"grid bands {b}, {b + 1} have different altitudes")
        h = np.full(col.size, h_lon)
        g_lon, g_lat = bands[b].ravel(), bands[b + 1].ravel()
        lon, lat = model.ground_from_image(col, row, h)
        dist_m.append(
            np.linalg.norm(
                ecef_from_geodetic(lon, lat, h) - ecef_from_geodetic(g_lon, g_lat, h), axis=1
            )
        )
        c, r = model.image_from_ground(g_lon, g_lat, h)
        dist_px.append(np.hypot(c - col, r - row))
    m, px = np.concatenate(dist_m), np.concatenate(dist_px)
    return {
        "m_median": float(np.median(m)),
        "m_max": float(m.max()),
        "px_median": float(np.median(px)),
        "px_max": float(px.max()),
        "nodes": float(m.size),
    }


def edited_xml(src: Path, dst: Path, edit: Callable[[ET.Element], None]) -> Path:
    """``src`` with ``edit`` applied to its root, written to ``dst`` (a malformed-file test input)."""
    tree = ET.parse(src)
    edit(tree.getroot())
    tree.write(dst, encoding="utf-8", xml_declaration=True)
    return dst


def remove_child(root: ET.Element, parent: str, child: str) -> None:
    """Remove element ``child`` of ``parent`` (paths from the root); both must exist."""
    p = root.find(parent)
    c = p.find(child) if p is not None else None
    assert p is not None and c is not None, (parent, child)
    p.remove(c)
