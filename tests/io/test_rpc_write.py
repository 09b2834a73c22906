"""Writers: write → read round trips are exact, GDAL reads what we write, writes are atomic."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from blockgraph.io import RpcFormat, detect_rpc_format, read_rpc, write_rpb, write_rpc_txt
from blockgraph.sensors.rpc.model import RpcInverse, RpcModel
from tests.io.test_rpc_real_files import REAL_IDS, REAL_RPC_FILES, domain_points

REL_TOL = 1e-12

SCALARS = (
    "lon_off",
    "lon_scale",
    "lat_off",
    "lat_scale",
    "h_off",
    "h_scale",
    "col_off",
    "col_scale",
    "row_off",
    "row_scale",
)
COEFFS = ("col_num", "col_den", "row_num", "row_den")


def awkward_model(seed: int = 0, *, inverse: bool = True, errors: bool = True) -> RpcModel:
    """Full-precision random coefficients, a negative scale and tiny/huge magnitudes."""
    rng = np.random.default_rng(seed)

    def poly(lead: int) -> np.ndarray:
        c = rng.normal(size=20) * 10.0 ** rng.uniform(-12, -2, size=20)
        c[lead] = 1.0 + rng.normal() * 1e-3
        return c

    inv = (
        RpcInverse(lon_num=poly(1), lon_den=poly(0), lat_num=poly(2), lat_den=poly(0))
        if inverse
        else None
    )
    return RpcModel(
        col_num=poly(1), col_den=poly(0), row_num=poly(2), row_den=poly(0),
        lon_off=-56.169877993345361, lon_scale=0.11437899489084911, lat_off=-34.862764885553801,
        lat_scale=-0.087148757215405937, h_off=70.123456789012345, h_scale=80.000000000000014,
        col_off=19999.5 + 1e-9, col_scale=19999.499999999993, row_off=18087.5, row_scale=18087.500000000004,
        inverse=inv, err_bias_m=3.31 if errors else None, err_rand_m=0.5 if errors else None, name="x",
    )  # fmt: skip


def assert_same_model(a: RpcModel, b: RpcModel, *, inverse: bool) -> None:
    for f in SCALARS:
        va, vb = getattr(a, f), getattr(b, f)
        assert abs(va - vb) <= REL_TOL * abs(va), f
    for f in COEFFS:
        np.testing.assert_allclose(getattr(b, f), getattr(a, f), rtol=REL_TOL, atol=0, err_msg=f)
    assert (a.err_bias_m, a.err_rand_m) == (b.err_bias_m, b.err_rand_m)
    if inverse and a.inverse is not None:
        assert b.inverse is not None
        for f in ("lon_num", "lon_den", "lat_num", "lat_den"):
            np.testing.assert_allclose(
                getattr(b.inverse, f), getattr(a.inverse, f), rtol=REL_TOL, atol=0, err_msg=f
            )


def test_txt_round_trip_is_exact(tmp_path: Path) -> None:
    m = awkward_model()
    p = write_rpc_txt(m, tmp_path / "scene_RPC.TXT")
    assert detect_rpc_format(p) is RpcFormat.RPC_TXT
    back = read_rpc(p)
    assert back.name == "scene"
    assert_same_model(m, back, inverse=True)
    # bit-exact, in fact (repr round-trips)
    for f in COEFFS:
        assert np.array_equal(getattr(m, f), getattr(back, f))


def test_txt_without_inverse_and_errors(tmp_path: Path) -> None:
    m = awkward_model(1, errors=False)
    back = read_rpc(write_rpc_txt(m, tmp_path / "a_rpc.txt", include_inverse=False))
    assert back.inverse is None and back.err_bias_m is None and back.name == "a"
    assert_same_model(m.replace(inverse=None), back, inverse=False)


def test_rpb_round_trip_is_exact(tmp_path: Path) -> None:
    m = awkward_model(2)
    p = write_rpb(m, tmp_path / "scene.RPB", sat_id="WV02")
    assert detect_rpc_format(p) is RpcFormat.RPB
    back = read_rpc(p)
    assert back.inverse is None  # RPB has no image→ground RFM
    assert_same_model(m, back, inverse=False)
    text = p.read_text()
    assert (
        'satId = "WV02";' in text
        and 'SpecId = "RPC00B";' in text
        and text.rstrip().endswith("END;")
    )


@pytest.mark.parametrize(("rel", "fmt"), REAL_RPC_FILES, ids=REAL_IDS)
def test_real_models_round_trip_through_both_writers(
    shared_data: Path, tmp_path: Path, rel: str, fmt: RpcFormat
) -> None:
    m = read_rpc(shared_data / rel)
    txt = read_rpc(write_rpc_txt(m, tmp_path / "m_RPC.TXT"))
    assert_same_model(m, txt, inverse=True)
    rpb = read_rpc(write_rpb(m, tmp_path / "m.RPB"))
    assert_same_model(m, rpb, inverse=False)
    lon, lat, h = domain_points(m, 1000, 4)
    c0, r0 = m.image_from_ground(lon, lat, h)
    for other in (txt, rpb):
        c1, r1 = other.image_from_ground(lon, lat, h)
        assert np.array_equal(c0, c1) and np.array_equal(r0, r1)


@pytest.mark.parametrize("writer", ["txt", "rpb"])
def test_gdal_reads_our_sidecar_files(tmp_path: Path, writer: str) -> None:
    """GDAL (via rasterio) picks up our _RPC.TXT / .RPB next to a TIFF: an independent reader."""
    rasterio = pytest.importorskip("rasterio")
    m = awkward_model(3)
    tif = tmp_path / "img.tif"
    with rasterio.open(tif, "w", driver="GTiff", width=8, height=8, count=1, dtype="uint8") as dst:
        dst.write(np.zeros((1, 8, 8), dtype="uint8"))
    if writer == "txt":
        write_rpc_txt(m, tmp_path / "img_RPC.TXT")
    else:
        write_rpb(m, tmp_path / "img.RPB")
    with rasterio.open(tif) as src:
        rpcs = src.rpcs
    assert rpcs is not None
    assert abs(rpcs.line_off - m.row_off) <= 1e-12 * abs(m.row_off)
    assert abs(rpcs.samp_scale - m.col_scale) <= 1e-12 * abs(m.col_scale)
    assert abs(rpcs.lat_scale - m.lat_scale) <= 1e-12 * abs(m.lat_scale)
    assert abs(rpcs.height_off - m.h_off) <= 1e-12 * abs(m.h_off)
    np.testing.assert_allclose(rpcs.samp_num_coeff, m.col_num, rtol=1e-12)
    np.testing.assert_allclose(rpcs.line_den_coeff, m.row_den, rtol=1e-12)
    assert abs(rpcs.err_bias - 3.31) < 1e-12
    # and the GeoTIFF reader (RPC metadata domain) now sees the same model
    back = read_rpc(tif)
    assert_same_model(m, back, inverse=False)


def test_write_is_atomic_and_leaves_no_temp_files(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    target = tmp_path / "s_RPC.TXT"
    write_rpc_txt(awkward_model(4), target)
    before = target.read_bytes()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s_RPC.TXT"]

    def boom(src: str, dst: str) -> None:
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", boom)
    with pytest.raises(OSError, match="disk full"):
        write_rpc_txt(awkward_model(5), target)
    with pytest.raises(OSError, match="disk full"):
        write_rpb(awkward_model(5), tmp_path / "s.RPB")
    assert target.read_bytes() == before  # the old file is intact
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s_RPC.TXT"]  # temp files cleaned up


def test_write_into_missing_directory_raises(tmp_path: Path) -> None:
    from blockgraph.errors import InvalidInputError

    with pytest.raises(InvalidInputError, match="does not exist"):
        write_rpc_txt(awkward_model(), tmp_path / "nope" / "a_RPC.TXT")


def test_rpb_rejects_bad_identifiers(tmp_path: Path) -> None:
    from blockgraph.errors import InvalidInputError

    with pytest.raises(InvalidInputError, match="quotes"):
        write_rpb(awkward_model(), tmp_path / "a.RPB", sat_id='W"V')


def test_written_rpcs_get_the_usual_file_mode(tmp_path: Path) -> None:
    """The adjusted RPCs are read by GDAL services that may run as other users: 0666 & ~umask as
    every other output (before: mkstemp's 0600)."""
    from blockgraph.io.tables import FILE_MODE, atomic_write_text

    write_rpc_txt(awkward_model(4), tmp_path / "s_RPC.TXT")
    write_rpb(awkward_model(4), tmp_path / "s.RPB")
    atomic_write_text(tmp_path / "r.csv", "a\n")
    modes = {p.name: p.stat().st_mode & 0o777 for p in tmp_path.iterdir()}
    assert modes == {"s_RPC.TXT": FILE_MODE, "s.RPB": FILE_MODE, "r.csv": FILE_MODE}


def test_an_rpc_whose_denominator_vanishes_at_its_centre_is_named(tmp_path: Path) -> None:
    """A corrupt LINE_DEN_COEFF_1 of 0: before, a numpy RuntimeWarning and an adjustment that
    rejected every observation of the image; now the reader names the field."""
    from blockgraph.errors import BlockgraphError
    from blockgraph.io import read_rpc

    p = tmp_path / "s_RPC.TXT"
    write_rpc_txt(awkward_model(4), p)
    text = "\n".join(
        "LINE_DEN_COEFF_1: 0.0" if ln.startswith("LINE_DEN_COEFF_1:") else ln
        for ln in p.read_text().splitlines()
    )
    p.write_text(text + "\n")
    with pytest.raises(BlockgraphError, match=r"LINE_DEN_COEFF_1.*undefined at its own centre"):
        read_rpc(p)
