"""Format detection by content, names, DIMAP v3 (Pleiades Neo), JSON and extended-IKONOS variants."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from blockgraph.io import RpcFormat, detect_rpc_format, read_rpc
from blockgraph.io.rpc.common import model_name
from tests.io.test_rpc_malformed import MODEL, VALID, _dimap_v2, _json

EXPECTED = {
    "a_RPC.TXT": RpcFormat.RPC_TXT,
    "a.RPB": RpcFormat.RPB,
    "a_dg.xml": RpcFormat.DG_XML,
    "a_dimap2.xml": RpcFormat.DIMAP_V2,
    "a_dimap1.xml": RpcFormat.DIMAP_V1,
    "a.geom": RpcFormat.OSSIM_GEOM,
    "a.json": RpcFormat.JSON,
}


@pytest.mark.parametrize("name", sorted(VALID))
def test_content_not_extension_decides(tmp_path: Path, name: str) -> None:
    """Every format is recognised under a misleading extension (and with no extension)."""
    for fname in ("misnamed.dat", "misnamed.xml", "misnamed"):
        p = tmp_path / fname
        p.write_text(VALID[name]())
        assert detect_rpc_format(p) is EXPECTED[name], fname
        m = read_rpc(p)
        np.testing.assert_allclose(m.col_num, MODEL.col_num, rtol=1e-15)


@pytest.mark.parametrize(
    ("fname", "name"),
    [("foo_RPC.TXT", "foo"), ("foo_rpc.txt", "foo"), ("foo.RPB", "foo"), ("rpc_IKONOS.txt", "rpc_IKONOS"),
     ("img_01.tif", "img_01"), ("RPC_PHR1B_P_2013.XML", "RPC_PHR1B_P_2013"), ("_RPC.TXT", "_RPC")],
)  # fmt: skip
def test_model_name(fname: str, name: str) -> None:
    assert model_name(Path(fname)) == name


def _dimap_v3() -> str:
    """A Pleiades Neo style file: GroundtoImage_Values / ImagetoGround_Values, METADATA_FORMAT 3.0."""
    text = _dimap_v2().replace('version="2.0"', 'version="3.0"')
    head, rest = text.split("<Direct_Model>", 1)
    direct, rest = rest.split("</Direct_Model>", 1)
    for a, b in (
        ("SAMP_NUM", "LON_NUM"),
        ("SAMP_DEN", "LON_DEN"),
        ("LINE_NUM", "LAT_NUM"),
        ("LINE_DEN", "LAT_DEN"),
    ):
        direct = direct.replace(f"{a}_COEFF_", f"{b}_COEFF_")
    text = head + "<ImagetoGround_Values>" + direct + "</ImagetoGround_Values>" + rest
    return text.replace("Inverse_Model>", "GroundtoImage_Values>")


def test_dimap_v3_pleiades_neo_is_zero_based(tmp_path: Path) -> None:
    v2 = tmp_path / "v2.XML"
    v2.write_text(_dimap_v2())
    v3 = tmp_path / "v3.XML"
    v3.write_text(_dimap_v3())
    assert detect_rpc_format(v3) is RpcFormat.DIMAP_V3
    m2, m3 = read_rpc(v2), read_rpc(v3)
    # same numbers in the file; v2 is 1-based (shifted by -1 on reading), v3 is 0-based (not shifted)
    assert m3.col_off == m2.col_off + 1 and m3.row_off == m2.row_off + 1
    assert m3.inverse is not None and np.array_equal(m3.inverse.lat_den, MODEL.inverse.lat_den)  # type: ignore[union-attr]


def test_gdal_key_json(tmp_path: Path) -> None:
    d = {
        "LINE_OFF": MODEL.row_off, "SAMP_OFF": MODEL.col_off, "LAT_OFF": MODEL.lat_off, "LONG_OFF": MODEL.lon_off,
        "HEIGHT_OFF": MODEL.h_off, "LINE_SCALE": MODEL.row_scale, "SAMP_SCALE": MODEL.col_scale,
        "LAT_SCALE": MODEL.lat_scale, "LONG_SCALE": MODEL.lon_scale, "HEIGHT_SCALE": MODEL.h_scale,
        "LINE_NUM_COEFF": " ".join(repr(float(c)) for c in MODEL.row_num), "LINE_DEN_COEFF": MODEL.row_den.tolist(),
        "SAMP_NUM_COEFF": MODEL.col_num.tolist(), "SAMP_DEN_COEFF": MODEL.col_den.tolist(), "ERR_BIAS": 1.5,
    }  # fmt: skip
    p = tmp_path / "x.json"
    p.write_text(json.dumps(d))
    m = read_rpc(p)
    assert np.array_equal(m.row_num, MODEL.row_num) and m.err_bias_m == 1.5 and m.err_rand_m is None


def test_rpcm_json_with_localisation_coefficients(tmp_path: Path) -> None:
    d = _json()
    inv = MODEL.inverse
    assert inv is not None
    d["rpc"].update(
        lon_num=inv.lon_num.tolist(),
        lon_den=inv.lon_den.tolist(),
        lat_num=inv.lat_num.tolist(),
        lat_den=inv.lat_den.tolist(),
    )
    p = tmp_path / "x.json"
    p.write_text(json.dumps(d))
    m = read_rpc(p)
    assert m.inverse is not None and np.array_equal(m.inverse.lon_num, inv.lon_num)


def test_ikonos_units_and_signs(tmp_path: Path) -> None:
    """GeoEye style: zero-padded signed numbers with units."""
    text = VALID["a_RPC.TXT"]()
    text = text.replace(f"LINE_OFF: {MODEL.row_off!r}", f"LINE_OFF: +{MODEL.row_off:012.2f} pixels")
    p = tmp_path / "po_rpc.txt"
    p.write_text(text)
    assert read_rpc(p).row_off == float(f"{MODEL.row_off:.2f}")
