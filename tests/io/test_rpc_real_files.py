"""Every real RPC model under ../shared/data loads, with the right format, name and conventions.

Independent references used here (not blockgraph's own output): the CNES localisation grids
(physical model and Ventoux), and the same scene in two formats (OSSIM .geom vs DIMAP XML).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from blockgraph.io import RpcFormat, detect_rpc_format, read_rpc
from blockgraph.sensors.rpc.model import RpcModel

#: Every RPC model in ../shared/data: (path relative to the data folder, format).
REAL_RPC_FILES: tuple[tuple[str, RpcFormat], ...] = (
    ("rpc_samples_rpcm/rpc_IKONOS.txt", RpcFormat.RPC_TXT),
    ("rpc_samples_rpcm/rpc_PLANET_L1A.txt", RpcFormat.RPC_TXT),
    ("rpc_samples_rpcm/rpc_PLANET_L1B.txt", RpcFormat.RPC_TXT),
    (
        "rpc_samples_rpcm/20191015_073816_ssc1d3_0011_basic_l1a_panchromatic_dn_RPC.TXT",
        RpcFormat.RPC_TXT,
    ),
    ("rpc_samples_rpcm/rpc_PLEIADES.xml", RpcFormat.DIMAP_V2),
    ("rpc_samples_rpcm/rpc_SPOT6.xml", RpcFormat.DIMAP_V2),
    ("rpc_samples_rpcm/rpc_WV1.xml", RpcFormat.DG_XML),
    ("rpc_samples_rpcm/rpc_WV2.xml", RpcFormat.DG_XML),
    ("rpc_samples_rpcm/rpc_WV3.xml", RpcFormat.DG_XML),
    ("rpc_samples_rpcm/JAX_068_001_RGB.json", RpcFormat.JSON),
    ("gcp_tables_ikonos_spot6/RPC_IKONOS_pan1.txt", RpcFormat.RPC_TXT),
    ("gcp_tables_ikonos_spot6/RPC_IKONOS_pan2.txt", RpcFormat.RPC_TXT),
    ("gcp_tables_ikonos_spot6/RPC_IKONOS_bgrn.txt", RpcFormat.RPC_TXT),
    ("gcp_tables_ikonos_spot6/RPC2.XML", RpcFormat.DIMAP_V2),
    ("pleiades_s2p/pair_reunion/img_01.tif", RpcFormat.GEOTIFF),
    ("pleiades_s2p/pair_reunion/img_02.tif", RpcFormat.GEOTIFF),
    ("pleiades_s2p/triplet_provence/img_01.tif", RpcFormat.GEOTIFF),
    ("pleiades_s2p/triplet_provence/img_02.tif", RpcFormat.GEOTIFF),
    ("pleiades_s2p/triplet_provence/img_03.tif", RpcFormat.GEOTIFF),
    ("orthority_testdata/rpc/qb2_basic1b.tif", RpcFormat.GEOTIFF),
    ("pleiades_shareloc/ventoux/left_image.geom", RpcFormat.OSSIM_GEOM),
    ("pleiades_shareloc/ventoux/right_image.geom", RpcFormat.OSSIM_GEOM),
    ("pleiades_shareloc/ventoux/right_image_bias.geom", RpcFormat.OSSIM_GEOM),
    ("pleiades_shareloc/gizeh/img1.geom", RpcFormat.OSSIM_GEOM),
    ("pleiades_shareloc/gizeh/img2.geom", RpcFormat.OSSIM_GEOM),
    (
        "pleiades_shareloc/ventoux/RPC_PHR1B_P_201308051042194_SEN_690908101-001.XML",
        RpcFormat.DIMAP_V2,
    ),
    ("pleiades_shareloc/rpc_xml/RPC_P1BP--2017092838284574CP.XML", RpcFormat.DIMAP_V2),
    ("pleiades_shareloc/rpc_xml/RPC_P1BP--2017092838319324CP.XML", RpcFormat.DIMAP_V2),
    (
        "pleiades_shareloc/rpc_xml/RPC_PHR1A_P_202503191043438_SEN_7342362101-1.XML",
        RpcFormat.DIMAP_V2,
    ),
    ("pleiades_shareloc/physical_model/PHRDIMAP_P1BP--2018122638935449CP.XML", RpcFormat.DIMAP_V1),
    ("pleiades_shareloc/physical_model/PHRDIMAP_P1BP--2017030824934340CP.XML", RpcFormat.DIMAP_V1),
)
REAL_IDS = [Path(p).name for p, _ in REAL_RPC_FILES]
STRIP_2025 = "pleiades_shareloc/rpc_xml/RPC_PHR1A_P_202503191043438_SEN_7342362101-1.XML"


def domain_points(model: RpcModel, n: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``n`` ground points uniform in the model's normalised lon/lat/height box [-1, 1]^3."""
    u = np.random.default_rng(seed).uniform(-1.0, 1.0, size=(3, n))
    return (
        model.lon_off + u[0] * model.lon_scale,
        model.lat_off + u[1] * model.lat_scale,
        model.h_off + u[2] * model.h_scale,
    )


@pytest.mark.parametrize(("rel", "fmt"), REAL_RPC_FILES, ids=REAL_IDS)
def test_real_file_loads(shared_data: Path, rel: str, fmt: RpcFormat) -> None:
    path = shared_data / rel
    assert detect_rpc_format(path) is fmt
    model = read_rpc(path)
    stem = path.stem[:-4] if path.stem.lower().endswith("_rpc") else path.stem
    assert model.name == stem
    # DIMAP carries the vendor image→ground RFM; it must be kept (as a localisation start).
    assert (model.inverse is not None) == (fmt in (RpcFormat.DIMAP_V1, RpcFormat.DIMAP_V2))
    lon, lat, h = domain_points(model, 500, 1)
    proj = model.project(lon, lat, h)
    assert proj.valid.all()


def test_inventory_counts_every_rpc_file(shared_data: Path) -> None:
    """Nothing under ../shared/data that read_rpc recognises is missing from REAL_RPC_FILES."""
    from blockgraph.errors import UnsupportedFormatError

    listed = {shared_data / p for p, _ in REAL_RPC_FILES}
    found = set()
    for p in shared_data.rglob("*"):
        if not p.is_file() or p.suffix.lower() in (".md", ".jpg", ".csv", ".xlsx", ".hgt", ".yaml"):
            continue
        try:
            read_rpc(p)
        except UnsupportedFormatError:
            continue
        found.add(p)
    assert found == listed
    assert (
        len(listed) == 31
    )  # INDEX.md says 28: it leaves out the 2 PHRDIMAP Global_RFMs and the synthetic bias geom


def test_err_bias_rand_kept(shared_data: Path) -> None:
    ik = read_rpc(shared_data / "rpc_samples_rpcm/rpc_IKONOS.txt")
    assert (ik.err_bias_m, ik.err_rand_m) == (3.31, 0.5)
    wv2 = read_rpc(shared_data / "rpc_samples_rpcm/rpc_WV2.xml")
    assert (wv2.err_bias_m, wv2.err_rand_m) == (26.68, 0.14)
    qb = read_rpc(shared_data / "orthority_testdata/rpc/qb2_basic1b.tif")
    assert (qb.err_bias_m, qb.err_rand_m) == (12.15, 0.3)
    s2p = read_rpc(shared_data / "pleiades_s2p/pair_reunion/img_01.tif")  # GDAL's -1 = unknown
    assert s2p.err_bias_m is None and s2p.err_rand_m is None


def test_dimap_offsets_shifted_to_zero_based(shared_data: Path) -> None:
    m = read_rpc(shared_data / "rpc_samples_rpcm/rpc_PLEIADES.xml")
    assert (
        m.col_off == 20000.5 - 1 and m.row_off == 18088.5 - 1
    )  # file: SAMP_OFF 20000.5, LINE_OFF 18088.5
    v1 = read_rpc(
        shared_data / "pleiades_shareloc/physical_model/PHRDIMAP_P1BP--2018122638935449CP.XML"
    )
    assert v1.col_off == 20000.5 - 1 and v1.row_off == 19124.5 - 1 and v1.col_scale == 19999.5


def test_geom_and_dimap_xml_of_the_same_scene_agree(shared_data: Path) -> None:
    """Ventoux left scene: OSSIM .geom (0-based) and DIMAP v2 XML (1-based) describe one RPC."""
    geom = read_rpc(shared_data / "pleiades_shareloc/ventoux/left_image.geom")
    xml = read_rpc(
        shared_data / "pleiades_shareloc/ventoux/RPC_PHR1B_P_201308051042194_SEN_690908101-001.XML"
    )
    lon, lat, h = domain_points(xml, 10_000, 2)
    c1, r1 = geom.image_from_ground(lon, lat, h)
    c2, r2 = xml.image_from_ground(lon, lat, h)
    assert (
        np.max(np.hypot(c1 - c2, r1 - r2)) < 1e-6
    )  # coefficients are printed to 15 digits in the geom


def test_synthetic_bias_geom_is_60_px_in_rows(shared_data: Path) -> None:
    a = read_rpc(shared_data / "pleiades_shareloc/ventoux/right_image.geom")
    b = read_rpc(shared_data / "pleiades_shareloc/ventoux/right_image_bias.geom")
    lon, lat, h = domain_points(a, 100, 3)
    ca, ra = a.image_from_ground(lon, lat, h)
    cb, rb = b.image_from_ground(lon, lat, h)
    np.testing.assert_allclose(rb - ra, 60.0, atol=1e-9)
    np.testing.assert_allclose(cb, ca, atol=1e-9)


def _grid_residuals(
    shared_data: Path, grid_rel: str, rpc_rel: str, alt_key: str, ns: str | None
) -> list[float]:
    rasterio = pytest.importorskip("rasterio")
    model = read_rpc(shared_data / rpc_rel)
    with rasterio.open(shared_data / grid_rel) as src:
        t, arr = src.transform, src.read()
        tags = src.tags(ns=ns) if ns else src.tags()
    _, ny, nx = arr.shape
    jj, ii = np.meshgrid(np.arange(nx), np.arange(ny))
    # CNES grid coordinates are corner based: internal pixel centre = grid coordinate - 0.5.
    col_ref = t.c + t.a * jj.ravel() - 0.5
    row_ref = t.f + t.e * ii.ravel() - 0.5
    out = []
    for k in range(0, arr.shape[0], 2):
        alt = float(tags[f"{alt_key}{k}"])
        if abs(alt - model.h_off) > model.domain_limit * abs(
            model.h_scale
        ):  # outside the RPC domain (masked)
            continue
        c, r = model.image_from_ground(arr[k].ravel(), arr[k + 1].ravel(), alt)
        out.append(float(np.max(np.hypot(c - col_ref, r - row_ref))))
    return out


def test_dimap_v1_global_rfm_matches_cnes_grid(shared_data: Path) -> None:
    """Physical-model grid (CNES localisation) vs the PHRDIMAP Global_RFM: confirms order and -1 shift."""
    res = _grid_residuals(
        shared_data,
        "pleiades_shareloc/physical_model/GRID_P1BP--2018122638935449CP.tif",
        "pleiades_shareloc/physical_model/PHRDIMAP_P1BP--2018122638935449CP.XML",
        "ALTITUDE_B",
        None,
    )
    assert res and max(res) < 0.02  # SOURCE.md: inverse RFM within 0.014 px of the grid


def test_dimap_v2_matches_ventoux_grid(shared_data: Path) -> None:
    res = _grid_residuals(
        shared_data,
        "pleiades_shareloc/ventoux/GRID_PHR1B_P_201308051042194_SEN_690908101-001.tif",
        "pleiades_shareloc/ventoux/RPC_PHR1B_P_201308051042194_SEN_690908101-001.XML",
        "LG_ALTITUDE_B",
        "GTiff",
    )
    assert len(res) >= 3 and max(res) < 0.005  # SOURCE.md: 0.001 px after the 0.5 px shift


def test_dg_style_rpb_matches_dg_xml(shared_data: Path, tmp_path: Path) -> None:
    """The WV2 XML's RPB block, re-typed as a DigitalGlobe .RPB (DG's layout), reads identically."""
    from xml.etree import ElementTree

    img = (
        ElementTree.parse(shared_data / "rpc_samples_rpcm/rpc_WV2.xml").getroot().find("RPB/IMAGE")
    )
    assert img is not None
    tags = {"errBias": "ERRBIAS", "errRand": "ERRRAND", "lineOffset": "LINEOFFSET", "sampOffset": "SAMPOFFSET",
            "latOffset": "LATOFFSET", "longOffset": "LONGOFFSET", "heightOffset": "HEIGHTOFFSET",
            "lineScale": "LINESCALE", "sampScale": "SAMPSCALE", "latScale": "LATSCALE",
            "longScale": "LONGSCALE", "heightScale": "HEIGHTSCALE"}  # fmt: skip
    lines = ['satId = "WV02";', 'bandId = "RGB";', 'SpecId = "RPC00B";', "BEGIN_GROUP = IMAGE"]
    lines += [f"\t{k} = {img.findtext(v)};" for k, v in tags.items()]
    for k, v in (
        ("lineNumCoef", "LINENUMCOEF"),
        ("lineDenCoef", "LINEDENCOEF"),
        ("sampNumCoef", "SAMPNUMCOEF"),
        ("sampDenCoef", "SAMPDENCOEF"),
    ):
        vals = img.findtext(f"{v}List/{v}").split()
        lines.append(f"\t{k} = (\n" + ",\n".join(f"\t\t\t{float(x):+.6e}" for x in vals) + ");")
    lines += ["END_GROUP = IMAGE", "END;"]
    rpb = tmp_path / "wv2.RPB"
    rpb.write_text("\n".join(lines) + "\n")
    a, b = read_rpc(rpb), read_rpc(shared_data / "rpc_samples_rpcm/rpc_WV2.xml")
    assert detect_rpc_format(rpb) is RpcFormat.RPB
    for f in ("col_num", "col_den", "row_num", "row_den"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f))  # 7 significant digits in both
    assert (a.row_off, a.col_scale, a.err_bias_m, a.err_rand_m) == (
        b.row_off,
        b.col_scale,
        b.err_bias_m,
        b.err_rand_m,
    )
