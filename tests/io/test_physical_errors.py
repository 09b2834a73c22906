"""Malformed physical-model metadata raises located, named errors (file + field + what).

Each case derives a broken copy of a real vendor file in ``tmp_path`` (the originals stay in
../shared/data) and checks the error class, the file, the field and the message.
"""

from __future__ import annotations

import copy
import json
import xml.etree.ElementTree as ET
from collections.abc import Callable
from pathlib import Path

import pytest

from blockgraph.errors import FileFormatError
from blockgraph.io.physical import (
    DimapAttitudeSource,
    read_dg_physical,
    read_dimap_physical,
    read_physical_model,
    read_usgscsm_isd,
)
from tests.io.physical_refs import edited_xml, remove_child

SMC = "Geometric_Data/Sensor_Model_Characteristics"
EPH = f"{SMC}/Sensor_Ephemeris/Point_List"
ATT_LIST = "Data_Strip/Satellite_Attitudes/Corrected_Attitudes/WGS84_Attitudes_List"


def _set(root: ET.Element, field: str, text: str) -> None:
    root.find(field).text = text


def _scale_numbers(el: ET.Element, factor: float) -> None:
    el.text = " ".join(repr(float(v) * factor) for v in el.text.split())


def _dimap_eph_not_monotonic(r: ET.Element) -> None:
    pts = r.findall(f"{EPH}/Point")
    pts[3].find("UTC_TIME").text = pts[2].find("UTC_TIME").text


def _dimap_eph_not_covering(r: ET.Element) -> None:
    lst = r.find(EPH)
    for pt in lst.findall("Point")[2:]:
        lst.remove(pt)


def _dimap_poly_unnormalised(r: ET.Element) -> None:
    for k in range(4):
        _scale_numbers(r.find(f"{SMC}/Sensor_Attitudes/Polynomial_Models/Q{k}/COEFFICIENTS"), 1.01)


def _dimap_list_unnormalised(r: ET.Element) -> None:
    _scale_numbers(r.findall(f"{ATT_LIST}/WGS84_Attitudes")[5].find("Q_VALUES"), 1.001)


def _dimap_list_not_monotonic(r: ET.Element) -> None:
    a = r.findall(f"{ATT_LIST}/WGS84_Attitudes")
    a[4].find("UTC_TIME").text, a[5].find("UTC_TIME").text = (
        a[5].find("UTC_TIME").text,
        a[4].find("UTC_TIME").text,
    )


DIMAP_CASES = {
    "ephemeris times not monotonic": (
        _dimap_eph_not_monotonic,
        DimapAttitudeSource.POLYNOMIAL,
        "Sensor_Ephemeris/Point_List/Point/UTC_TIME",
        "strictly increasing",
    ),
    "ephemeris does not cover the image": (
        _dimap_eph_not_covering,
        DimapAttitudeSource.POLYNOMIAL,
        "Sensor_Ephemeris/Point_List/Point/UTC_TIME",
        "ephemeris samples span",
    ),
    "unnormalised attitude polynomial": (
        _dimap_poly_unnormalised,
        DimapAttitudeSource.POLYNOMIAL,
        "Sensor_Attitudes/Polynomial_Models",
        "not normalised",
    ),
    "unnormalised sampled quaternion": (
        _dimap_list_unnormalised,
        DimapAttitudeSource.CORRECTED_ATTITUDES,
        "WGS84_Attitudes/Q_VALUES",
        "quaternion 6 is not normalised",
    ),
    "attitude times not monotonic": (
        _dimap_list_not_monotonic,
        DimapAttitudeSource.CORRECTED_ATTITUDES,
        "WGS84_Attitudes/UTC_TIME",
        "strictly increasing",
    ),
    "missing look angles": (
        lambda r: remove_child(r, f"{SMC}/Sensor_Viewing_Model/Viewing_Directions", "PsiX_Model"),
        DimapAttitudeSource.POLYNOMIAL,
        "PsiX_Model/DEGREE",
        "missing",
    ),
    "missing line period": (
        lambda r: remove_child(r, SMC, "SENSOR_LINE_PERIOD"),
        DimapAttitudeSource.POLYNOMIAL,
        "SENSOR_LINE_PERIOD",
        "missing",
    ),
    "missing image size": (
        lambda r: remove_child(r, "Raster_Dimensions", "NCOLS"),
        DimapAttitudeSource.POLYNOMIAL,
        "Raster_Dimensions/NCOLS",
        "missing",
    ),
    "non-numeric rows": (
        lambda r: _set(r, "Raster_Dimensions/NROWS", "many"),
        DimapAttitudeSource.POLYNOMIAL,
        "Raster_Dimensions/NROWS",
        "expected numbers",
    ),
    "degree and coefficients disagree": (
        lambda r: _set(r, f"{SMC}/Sensor_Viewing_Model/Viewing_Directions/PsiX_Model/DEGREE", "2"),
        DimapAttitudeSource.POLYNOMIAL,
        "PsiX_Model/COEFFICIENTS",
        "DEGREE 2 needs 3",
    ),
    "constant look angles": (
        lambda r: _set(
            r,
            f"{SMC}/Sensor_Viewing_Model/Viewing_Directions/PsiX_Model/COEFFICIENTS",
            "-0.01422 0",
        ),
        DimapAttitudeSource.POLYNOMIAL,
        "PsiX_Model",
        "linear term",
    ),
    "bad start time": (
        lambda r: _set(r, f"{SMC}/UTC_Sensor_Model_Range/START", "yesterday"),
        DimapAttitudeSource.POLYNOMIAL,
        "UTC_Sensor_Model_Range/START",
        "UTC time",
    ),
    "negative line period": (
        lambda r: _set(r, f"{SMC}/SENSOR_LINE_PERIOD", "-0.0735"),
        DimapAttitudeSource.POLYNOMIAL,
        "SENSOR_LINE_PERIOD",
        "positive",
    ),
}


@pytest.mark.parametrize("case", sorted(DIMAP_CASES))
def test_malformed_dimap(shared_data: Path, tmp_path: Path, case: str) -> None:
    edit, source, field, message = DIMAP_CASES[case]
    src = (
        shared_data
        / "pleiades_shareloc"
        / "physical_model"
        / "PHRDIMAP_P1BP--2018122638935449CP.XML"
    )
    bad = edited_xml(src, tmp_path / "PHRDIMAP_bad.XML", edit)
    with pytest.raises(FileFormatError, match=message) as info:
        read_dimap_physical(bad, source)
    assert info.value.path == bad
    assert field in (info.value.field or ""), info.value.field


def _dg_edit_list(
    block: str, tag: str, index: int, change: Callable[[list[float]], list[float]]
) -> Callable[[ET.Element], None]:
    def edit(r: ET.Element) -> None:
        el = r.findall(f"{block}/{tag}List/{tag}")[index]
        el.text = " ".join(repr(v) for v in change([float(x) for x in el.text.split()]))

    return edit


DG_CASES = {
    "ephemeris index repeated": (
        _dg_edit_list("EPH", "EPHEMLIST", 4, lambda v: [4.0] + v[1:]),
        "EPH/EPHEMLISTList/EPHEMLIST",
        "strictly increasing",
    ),
    "ephemeris starts after the image": (
        lambda r: _set(r, "EPH/STARTTIME", "2017-05-25T13:37:50.000000Z"),
        "EPH/EPHEMLISTList/EPHEMLIST",
        "ephemeris samples span",
    ),
    "unnormalised attitude": (
        _dg_edit_list("ATT", "ATTLIST", 7, lambda v: [v[0]] + [x * 1.01 for x in v[1:5]] + v[5:]),
        "ATT/ATTLISTList/ATTLIST",
        "quaternion 8 is not normalised",
    ),
    "short ephemeris entry": (
        _dg_edit_list("EPH", "EPHEMLIST", 2, lambda v: v[:5]),
        "EPH/EPHEMLISTList/EPHEMLIST",
        "entry 3",
    ),
    "missing principal distance": (
        lambda r: remove_child(r, "GEO/PRINCIPAL_DISTANCE", "PD"),
        "GEO/PRINCIPAL_DISTANCE/PD",
        "missing",
    ),
    "missing detector origin": (
        lambda r: remove_child(r, "GEO/DETECTOR_MOUNTING/BAND_P/DETECTOR_ARRAY", "DETORIGINY"),
        "DETORIGINY",
        "missing",
    ),
    "unsupported distortion": (
        lambda r: _set(r, "GEO/OPTICAL_DISTORTION/POLYORDER", "2"),
        "GEO/OPTICAL_DISTORTION",
        "not supported",
    ),
    "zero line rate": (
        lambda r: _set(r, "IMD/IMAGE/AVGLINERATE", "0"),
        "IMD/IMAGE/AVGLINERATE",
        "positive",
    ),
}


@pytest.mark.parametrize("case", sorted(DG_CASES))
def test_malformed_digitalglobe(shared_data: Path, tmp_path: Path, case: str) -> None:
    edit, field, message = DG_CASES[case]
    bad = edited_xml(
        shared_data / "rpc_samples_rpcm" / "rpc_WV1.xml", tmp_path / "wv1_bad.xml", edit
    )
    with pytest.raises(FileFormatError, match=message) as info:
        read_dg_physical(bad)
    assert info.value.path == bad
    assert field in (info.value.field or ""), info.value.field


def _isd_del(key: str) -> Callable[[dict], None]:
    def edit(d: dict) -> None:
        *parents, last = key.split(".")
        node = d
        for k in parents:
            node = node[k]
        del node[last]

    return edit


def _isd_swap_times(d: dict) -> None:
    t = d["instrument_position"]["ephemeris_times"]
    t[3], t[4] = t[4], t[3]


def _isd_unnormalise(d: dict) -> None:
    d["instrument_pointing"]["quaternions"][10] = [
        v * 1.01 for v in d["instrument_pointing"]["quaternions"][10]
    ]


def _isd_short_positions(d: dict) -> None:
    ip = d["instrument_position"]
    for k in ("ephemeris_times", "positions", "velocities"):
        ip[k] = ip[k][:3]


ISD_CASES = {
    "missing pointing quaternions": (
        _isd_del("instrument_pointing.quaternions"),
        "instrument_pointing.quaternions",
        "missing",
    ),
    "missing focal length": (
        _isd_del("focal_length_model.focal_length"),
        "focal_length_model.focal_length",
        "missing",
    ),
    "position times not monotonic": (
        _isd_swap_times,
        "instrument_position.ephemeris_times",
        "strictly increasing",
    ),
    "unnormalised pointing": (
        _isd_unnormalise,
        "instrument_pointing.quaternions",
        "quaternion 11 is not normalised",
    ),
    "positions do not cover the image": (
        _isd_short_positions,
        "instrument_position.ephemeris_times",
        "ephemeris samples span",
    ),
    "unsupported distortion": (
        lambda d: d.__setitem__("optical_distortion", {"transverse": {"x": [0.0], "y": [0.0]}}),
        "optical_distortion",
        "not supported",
    ),
}


@pytest.mark.parametrize("case", sorted(ISD_CASES))
def test_malformed_usgscsm_isd(shared_data: Path, tmp_path: Path, case: str) -> None:
    edit, field, message = ISD_CASES[case]
    doc = json.loads((shared_data / "usgscsm_linescan_isd" / "ctxLineScan.json").read_text())
    doc = copy.deepcopy(doc)
    edit(doc)
    bad = tmp_path / "ctx_bad.json"
    bad.write_text(json.dumps(doc))
    with pytest.raises(FileFormatError, match=message) as info:
        read_usgscsm_isd(bad)
    assert info.value.path == bad
    assert field in (info.value.field or ""), info.value.field


def test_not_xml_and_not_a_model(tmp_path: Path) -> None:
    broken = tmp_path / "broken.XML"
    broken.write_text("<Dimap_Document><Raster_Dimensions><NROWS>3</NROWS>")
    with pytest.raises(FileFormatError, match="not well-formed") as info:
        read_physical_model(broken)
    assert info.value.line == 1
    other = tmp_path / "other.txt"
    other.write_text("LINE_OFF: 1\n")
    with pytest.raises(FileFormatError, match="not a recognised physical model"):
        read_physical_model(other)
    missing = tmp_path / "nope.xml"
    with pytest.raises(FileFormatError, match="cannot read"):
        read_physical_model(missing)


def test_a_model_whose_lines_of_sight_miss_the_earth_is_named(shared_data: Path, tmp_path: Path) -> None:  # fmt: skip
    """Two attitude quaternion components negated (polynomial and samples): before, the model read
    fine, ground_from_image gave NaN and the RPC fit said it 'could localise 0 grid points'."""
    from blockgraph.io.physical import read_physical_model

    src = shared_data / "pleiades_shareloc" / "physical_model" / "PHRDIMAP_P1BP--2018122638935449CP.XML"  # fmt: skip

    def negate(r: ET.Element) -> None:
        for q in ("Q2", "Q3"):
            for el in r.iter(q):
                c = el.find("COEFFICIENTS")
                if c is not None and c.text:
                    c.text = " ".join(repr(-float(x)) for x in c.text.split())
        for el in r.iter("Q_VALUES"):
            v = [float(x) for x in (el.text or "").split()]
            if len(v) == 4:
                el.text = " ".join(repr(x) for x in (v[0], v[1], -v[2], -v[3]))

    bad = edited_xml(src, tmp_path / "PHRDIMAP_q.XML", negate)
    with pytest.raises(FileFormatError, match=r"misses the WGS84 ellipsoid.*attitude or the ephemeris") as info:  # fmt: skip
        read_physical_model(bad)
    assert info.value.path == bad
