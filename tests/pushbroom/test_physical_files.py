"""Physical-model files that cannot give a usable model say what is wrong, and where.

Before: a DIMAP whose PsiX polynomial turns inside the image loaded and inverted to wrong
columns; a DigitalGlobe XML without <ATT> or <EPH>, or a DIMAP without Sensor_Viewing_Model,
was "neither a DIMAP_PHR physical model nor a DigitalGlobe IMD/EPH/ATT/GEO file"; a DIMAP
with NROWS 2000000 reported an unnormalised attitude quaternion.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from blockgraph.errors import FileFormatError, InvalidInputError, UnsupportedFormatError
from blockgraph.io.physical import read_dg_physical, read_dimap_physical, read_physical_model
from blockgraph.sensors.pushbroom import LookAnglePolynomialDetector
from blockgraph.sensors.pushbroom.detector import non_monotonic_col
from blockgraph.sensors.pushbroom.synthetic import CircularOrbit, synthetic_pushbroom
from tests.io.physical_refs import edited_xml, remove_child

SMC = "Geometric_Data/Sensor_Model_Characteristics"
VD = f"{SMC}/Sensor_Viewing_Model/Viewing_Directions"
PLEIADES = "PHRDIMAP_P1BP--2018122638935449CP.XML"


@pytest.fixture(scope="module")
def dimap(shared_data: Path) -> Path:
    return shared_data / "pleiades_shareloc" / "physical_model" / PLEIADES


@pytest.fixture(scope="module")
def worldview(shared_data: Path) -> Path:
    return shared_data / "rpc_samples_rpcm" / "rpc_WV1.xml"


def test_detector_turning_inside_the_image_is_found() -> None:
    # tan_across = -0.01422 + 7.11e-7 u - 1e-10 u^2 turns at u = 3555 (the review's file).
    det = LookAnglePolynomialDetector(np.zeros(1), np.array([-0.01422, 7.11e-7, -1e-10]), tangent=True)  # fmt: skip
    turn = non_monotonic_col(det, 40000)
    assert turn is not None and abs(turn - 3555) < 15
    assert non_monotonic_col(det, 3000) is None  # monotonic over a narrower image
    orbit = CircularOrbit.over(20.0, 45.0)
    model = synthetic_pushbroom(orbit, lon_deg=20.0, lat_deg=45.0, n_cols=4000, n_rows=3000, gsd_m=2.0)  # fmt: skip
    with pytest.raises(InvalidInputError, match=r"not strictly monotonic over the 40000 columns \(it turns near column 35"):  # fmt: skip
        replace(model, detector=det, n_cols=40000)


def test_dimap_psix_not_monotonic_names_the_field(dimap: Path, tmp_path: Path) -> None:
    def edit(r: ET.Element) -> None:
        r.find(f"{VD}/PsiX_Model/DEGREE").text = "2"
        r.find(f"{VD}/PsiX_Model/COEFFICIENTS").text = "-0.01422 7.11e-07 -1e-10"

    bad = edited_xml(dimap, tmp_path / "psix.XML", edit)
    with pytest.raises(FileFormatError, match="PsiX is not monotonic over the 40000 columns: it turns near column 35") as exc:  # fmt: skip
        read_physical_model(bad)
    assert exc.value.field == f"{VD}/PsiX_Model/COEFFICIENTS" and exc.value.path == bad


def test_dimap_rows_beyond_the_sensor_model_range(dimap: Path, tmp_path: Path) -> None:
    def edit(r: ET.Element) -> None:
        r.find("Raster_Dimensions/NROWS").text = "2000000"

    bad = edited_xml(dimap, tmp_path / "rows.XML", edit)
    with pytest.raises(FileFormatError, match=r"2000000 rows x 0.0735 ms span 147.000 s but the sensor model covers START..END = 2.812 s .*NROWS") as exc:  # fmt: skip
        read_dimap_physical(bad)
    assert exc.value.field == f"{SMC}/UTC_Sensor_Model_Range"
    # The sample files themselves end within a few lines of END.
    assert read_dimap_physical(dimap).n_rows == 38248


@pytest.mark.parametrize("reader", [read_physical_model, read_dimap_physical])
def test_dimap_missing_parts_are_named(dimap: Path, tmp_path: Path, reader: Callable) -> None:
    bad = edited_xml(
        dimap, tmp_path / "noview.XML", lambda r: remove_child(r, SMC, "Sensor_Viewing_Model")
    )
    with pytest.raises(FileFormatError, match="incomplete: missing viewing directions") as exc:
        reader(bad)
    assert exc.value.field == VD and not isinstance(exc.value, UnsupportedFormatError)
    bad = edited_xml(dimap, tmp_path / "nosmc.XML", lambda r: remove_child(r, "Geometric_Data", "Sensor_Model_Characteristics"))  # fmt: skip
    with pytest.raises(UnsupportedFormatError, match=f"DIMAP_PHR document without {SMC}"):
        reader(bad)


@pytest.mark.parametrize("block", ["ATT", "EPH", "GEO"])
@pytest.mark.parametrize("reader", [read_physical_model, read_dg_physical])
def test_dg_missing_block_is_named(worldview: Path, tmp_path: Path, block: str, reader: Callable) -> None:  # fmt: skip
    bad = edited_xml(worldview, tmp_path / f"no{block}.xml", lambda r: remove_child(r, ".", block))
    with pytest.raises(FileFormatError, match=f"has no <{block}> block .*truncated or incomplete") as exc:  # fmt: skip
        reader(bad)
    assert exc.value.field == block and not isinstance(exc.value, UnsupportedFormatError)


def test_dg_rpc_only_file_is_unsupported_and_says_so(shared_data: Path) -> None:
    with pytest.raises(UnsupportedFormatError, match=r"no <EPH>, <ATT>, <GEO> blocks .*RPC-only"):
        read_physical_model(shared_data / "rpc_samples_rpcm" / "rpc_WV2.xml")


def test_dimap_corrupted_ephemeris_sample_is_named(dimap: Path, tmp_path: Path) -> None:
    """One ephemeris coordinate x1000 (the review's edit): before, read without a word and the
    adjustment blamed the GCPs ("check the lon/lat order...")."""
    from blockgraph.io.physical.dimap import _EPH_SENSOR, _EPH_STRIP

    def edit(r: ET.Element) -> None:
        pts = r.findall(_EPH_SENSOR) or r.findall(_EPH_STRIP)
        loc = pts[len(pts) // 2].find("LOCATION_VALUES")
        v = loc.text.split()
        v[0] = repr(float(v[0]) * 1000.0)
        loc.text = " ".join(v)

    bad = edited_xml(dimap, tmp_path / "eph.XML", edit)
    with pytest.raises(FileFormatError, match=r"ephemeris sample \d+ .* m off the orbit of its neighbours") as exc:  # fmt: skip
        read_dimap_physical(bad)
    assert exc.value.path == bad and "LOCATION_VALUES" in str(exc.value.field)
    read_dimap_physical(dimap)  # the real file's orbit passes


def test_a_sparse_or_gappy_smooth_orbit_is_not_taken_for_a_jump() -> None:
    """The tolerance grows with the cubic's own error on a Keplerian orbit (review: samples 110 s
    apart, or a last one 250 s after the others, were refused at a fixed 1 km)."""
    from pathlib import Path as _P

    from blockgraph.io.physical._common import check_smooth_ephemeris

    r, w = 7.07e6, 2 * np.pi / 5900.0

    def orbit(t: np.ndarray) -> np.ndarray:
        return np.c_[
            r * np.cos(w * t), r * np.sin(w * t) * np.cos(1.7), r * np.sin(w * t) * np.sin(1.7)
        ]

    for t in (
        np.arange(10) * 120.0,
        np.r_[np.arange(8) * 30.0, 460.0],
        np.r_[0, 30, 60, 90, 120, 120.05, 150, 180.0],
    ):
        check_smooth_ephemeris(t, np.round(orbit(t), 3), _P("eph.xml"), "EPH")
    t = np.arange(12) * 30.0
    x = orbit(t)
    x[6, 1] += 5000.0  # a 5 km jump
    with pytest.raises(FileFormatError, match="ephemeris sample 7 .* off the orbit"):
        check_smooth_ephemeris(t, x, _P("eph.xml"), "EPH")
