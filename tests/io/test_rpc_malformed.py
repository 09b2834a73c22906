"""Malformed RPC files raise blockgraph errors that name the file, the field (and line) and expectations.

Each case starts from a valid file generated here (in every supported format), breaks one thing,
and checks the error class and that the message names the field. The last tests fuzz the valid
files (truncation, deleted lines, flipped bytes): the readers must then either return a model or
raise a :class:`FileFormatError` — never a bare KeyError/IndexError/ValueError.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from blockgraph.errors import FileFormatError, UnsupportedFormatError
from blockgraph.io import read_rpc, write_rpb, write_rpc_txt
from blockgraph.sensors.rpc.model import RpcModel
from tests.io.test_rpc_write import awkward_model

MODEL = awkward_model(11)


# ----------------------------------------------------------------------------- valid files
def _txt() -> str:
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        return write_rpc_txt(MODEL, Path(d) / "a_RPC.TXT").read_text()


def _rpb() -> str:
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        return write_rpb(MODEL, Path(d) / "a.RPB").read_text()


def _dg_xml(m: RpcModel = MODEL) -> str:
    s = " ".join
    sc = {"LINEOFFSET": m.row_off, "SAMPOFFSET": m.col_off, "LATOFFSET": m.lat_off, "LONGOFFSET": m.lon_off,
          "HEIGHTOFFSET": m.h_off, "LINESCALE": m.row_scale, "SAMPSCALE": m.col_scale, "LATSCALE": m.lat_scale,
          "LONGSCALE": m.lon_scale, "HEIGHTSCALE": m.h_scale}  # fmt: skip
    body = "\n".join(f"      <{k}>{v!r}</{k}>" for k, v in sc.items())
    lists = "\n".join(
        f"      <{k}List>\n        <{k}>{s(repr(float(c)) for c in arr)}</{k}>\n      </{k}List>"
        for k, arr in (
            ("LINENUMCOEF", m.row_num),
            ("LINEDENCOEF", m.row_den),
            ("SAMPNUMCOEF", m.col_num),
            ("SAMPDENCOEF", m.col_den),
        )
    )
    return (
        '<?xml version="1.0" encoding="UTF-8"?>\n<isd>\n  <RPB>\n    <SATID>WV02</SATID>\n    <SPECID>RPC00B</SPECID>\n'
        f"    <IMAGE>\n      <ERRBIAS>3.31</ERRBIAS>\n      <ERRRAND>0.5</ERRRAND>\n{body}\n{lists}\n    </IMAGE>\n  </RPB>\n</isd>\n"
    )


def _dimap_v2(m: RpcModel = MODEL) -> str:
    def block(tag: str, groups: list[tuple[str, np.ndarray]]) -> str:
        lines = [f"      <{tag}>"]
        for prefix, arr in groups:
            lines += [
                f"        <{prefix}_{i + 1}>{float(c)!r}</{prefix}_{i + 1}>"
                for i, c in enumerate(arr)
            ]
        return "\n".join(lines + [f"      </{tag}>"])

    assert m.inverse is not None
    g2i = block(
        "Inverse_Model",
        [
            ("SAMP_NUM_COEFF", m.col_num),
            ("SAMP_DEN_COEFF", m.col_den),
            ("LINE_NUM_COEFF", m.row_num),
            ("LINE_DEN_COEFF", m.row_den),
        ],
    )
    i2g = block(
        "Direct_Model",
        [
            ("SAMP_NUM_COEFF", m.inverse.lon_num),
            ("SAMP_DEN_COEFF", m.inverse.lon_den),
            ("LINE_NUM_COEFF", m.inverse.lat_num),
            ("LINE_DEN_COEFF", m.inverse.lat_den),
        ],
    )
    val = {"LONG_SCALE": m.lon_scale, "LONG_OFF": m.lon_off, "LAT_SCALE": m.lat_scale, "LAT_OFF": m.lat_off, "HEIGHT_SCALE": m.h_scale,
           "HEIGHT_OFF": m.h_off, "SAMP_SCALE": m.col_scale, "SAMP_OFF": m.col_off + 1, "LINE_SCALE": m.row_scale, "LINE_OFF": m.row_off + 1}  # fmt: skip
    validity = "\n".join(f"        <{k}>{v!r}</{k}>" for k, v in val.items())
    return (
        '<?xml version="1.0" encoding="UTF-8"?>\n<Dimap_Document>\n  <Metadata_Identification>\n'
        '    <METADATA_FORMAT version="2.0">DIMAP</METADATA_FORMAT>\n    <METADATA_PROFILE>PHR_SENSOR</METADATA_PROFILE>\n'
        f"  </Metadata_Identification>\n  <Rational_Function_Model>\n    <Global_RFM>\n{i2g}\n{g2i}\n"
        f"      <RFM_Validity>\n{validity}\n      </RFM_Validity>\n    </Global_RFM>\n  </Rational_Function_Model>\n</Dimap_Document>\n"
    )


def _dimap_v1(m: RpcModel = MODEL) -> str:
    assert m.inverse is not None
    j = " ".join

    def f(num: np.ndarray, den: np.ndarray) -> str:
        return j(repr(float(c)) for c in np.concatenate([num, den]))

    ab = {"Lon": (m.lon_scale, m.lon_off), "Lat": (m.lat_scale, m.lat_off), "Alt": (m.h_scale, m.h_off),
          "Col": (m.col_scale, m.col_off + 1), "Row": (m.row_scale, m.row_off + 1)}  # fmt: skip
    validity = "\n".join(
        f"        <{k}>\n          <A>{a!r}</A>\n          <B>{b!r}</B>\n        </{k}>"
        for k, (a, b) in ab.items()
    )
    return (
        '<?xml version="1.0" encoding="UTF-8"?>\n<PHR_Dimap_Document>\n  <Geoposition>\n    <Rational_Sensor_Model>\n      <Global_RFM>\n'
        f"        <Direct_Model>\n          <F_LON>{f(m.inverse.lon_num, m.inverse.lon_den)}</F_LON>\n"
        f"          <F_LAT>{f(m.inverse.lat_num, m.inverse.lat_den)}</F_LAT>\n        </Direct_Model>\n"
        f"        <Inverse_Model>\n          <F_COL>{f(m.col_num, m.col_den)}</F_COL>\n"
        f"          <F_ROW>{f(m.row_num, m.row_den)}</F_ROW>\n        </Inverse_Model>\n"
        f"        <RFM_Validity>\n{validity}\n        </RFM_Validity>\n"
        "      </Global_RFM>\n    </Rational_Sensor_Model>\n  </Geoposition>\n</PHR_Dimap_Document>\n"
    )


def _geom(m: RpcModel = MODEL) -> str:
    lines = ["type:  ossimRpcModel", "polynomial_format:  B", "bias_error:  0", "rand_error:  0"]
    sc = {"line_off": m.row_off, "samp_off": m.col_off, "lat_off": m.lat_off, "long_off": m.lon_off, "height_off": m.h_off,
          "line_scale": m.row_scale, "samp_scale": m.col_scale, "lat_scale": m.lat_scale, "long_scale": m.lon_scale, "height_scale": m.h_scale}  # fmt: skip
    lines += [f"{k}:  {v!r}" for k, v in sc.items()]
    for name, arr in (
        ("line_num", m.row_num),
        ("line_den", m.row_den),
        ("samp_num", m.col_num),
        ("samp_den", m.col_den),
    ):
        lines += [f"{name}_coeff_{i:02d}:  {float(c)!r}" for i, c in enumerate(arr)]
    return "\n".join(lines) + "\n"


def _json(m: RpcModel = MODEL) -> dict:
    return {"img": "a.tif", "rpc": {
        "row_offset": m.row_off, "col_offset": m.col_off, "lat_offset": m.lat_off, "lon_offset": m.lon_off, "alt_offset": m.h_off,
        "row_scale": m.row_scale, "col_scale": m.col_scale, "lat_scale": m.lat_scale, "lon_scale": m.lon_scale, "alt_scale": m.h_scale,
        "row_num": m.row_num.tolist(), "row_den": m.row_den.tolist(), "col_num": m.col_num.tolist(), "col_den": m.col_den.tolist()}}  # fmt: skip


VALID: dict[str, Callable[[], str]] = {
    "a_RPC.TXT": _txt,
    "a.RPB": _rpb,
    "a_dg.xml": _dg_xml,
    "a_dimap2.xml": _dimap_v2,
    "a_dimap1.xml": _dimap_v1,
    "a.geom": _geom,
    "a.json": lambda: json.dumps(_json(), indent=1),
}


@pytest.mark.parametrize("name", sorted(VALID))
def test_generated_valid_files_read_back_the_model(tmp_path: Path, name: str) -> None:
    p = tmp_path / name
    p.write_text(VALID[name]())
    m = read_rpc(p)
    lon, lat, h = MODEL.lon_off, MODEL.lat_off, MODEL.h_off
    np.testing.assert_allclose(
        m.image_from_ground(lon, lat, h), MODEL.image_from_ground(lon, lat, h), atol=1e-9
    )


# ----------------------------------------------------------------------------- mutations
def _replace_line(text: str, startswith: str, new: str | None) -> str:
    out, hit = [], False
    for line in text.splitlines():
        if not hit and line.strip().startswith(startswith):
            hit = True
            if new is not None:
                out.append(new)
            continue
        out.append(line)
    assert hit, startswith
    return "\n".join(out) + "\n"


def _dup_line(text: str, startswith: str) -> str:
    lines = text.splitlines()
    i = next(k for k, line in enumerate(lines) if line.strip().startswith(startswith))
    return "\n".join(lines[: i + 1] + [lines[i]] + lines[i + 1 :]) + "\n"


def _drop_first_list_item(text: str, opener: str) -> str:
    head, tail = text.split(opener, 1)
    return head + opener + tail.split(",\n", 1)[1]


def _json_mut(fn: Callable[[dict], None]) -> str:
    d = _json()
    fn(d["rpc"])
    return json.dumps(d, indent=1)


# (id, file name, content, error class, text the message must contain (the field), line or None)
CASES: list[tuple[str, str, str | bytes, type[Exception], str, int | None]] = [
    # GDAL / IKONOS text
    (
        "txt-missing-key",
        "a_RPC.TXT",
        _replace_line(_txt(), "LINE_SCALE:", None),
        FileFormatError,
        "'LINE_SCALE'",
        None,
    ),
    (
        "txt-duplicated-key",
        "a_RPC.TXT",
        _dup_line(_txt(), "LAT_OFF:"),
        FileFormatError,
        "'LAT_OFF'",
        6,
    ),
    (
        "txt-missing-coeff",
        "a_RPC.TXT",
        _replace_line(_txt(), "SAMP_NUM_COEFF_7:", None),
        FileFormatError,
        "'SAMP_NUM_COEFF_7'",
        None,
    ),
    (
        "txt-extra-coeff",
        "a_RPC.TXT",
        _txt() + "LINE_NUM_COEFF_21: 0.5\n",
        FileFormatError,
        "'LINE_NUM_COEFF_21'",
        173,
    ),
    (
        "txt-non-numeric",
        "a_RPC.TXT",
        _replace_line(_txt(), "LONG_OFF:", "LONG_OFF: abc degrees"),
        FileFormatError,
        "'LONG_OFF'",
        6,
    ),
    (
        "txt-nan",
        "a_RPC.TXT",
        _replace_line(_txt(), "HEIGHT_SCALE:", "HEIGHT_SCALE: nan"),
        FileFormatError,
        "'HEIGHT_SCALE'",
        None,
    ),
    (
        "txt-zero-scale",
        "a_RPC.TXT",
        _replace_line(_txt(), "SAMP_SCALE:", "SAMP_SCALE: 0.0"),
        FileFormatError,
        "'SAMP_SCALE'",
        None,
    ),
    (
        "txt-inf-coeff",
        "a_RPC.TXT",
        _replace_line(_txt(), "LINE_DEN_COEFF_3:", "LINE_DEN_COEFF_3: inf"),
        FileFormatError,
        "'LINE_DEN_COEFF_3'",
        None,
    ),
    (
        "txt-two-values",
        "a_RPC.TXT",
        _replace_line(_txt(), "LINE_OFF:", "LINE_OFF: 1 2"),
        FileFormatError,
        "'LINE_OFF'",
        3,
    ),
    (
        "txt-no-colon",
        "a_RPC.TXT",
        _txt() + "this line has no separator\n",
        FileFormatError,
        "line 173",
        173,
    ),
    (
        "txt-bad-latitude",
        "a_RPC.TXT",
        _replace_line(_txt(), "LAT_OFF:", "LAT_OFF: 123.0"),
        FileFormatError,
        "'LAT_OFF'",
        None,
    ),
    (
        "txt-zero-denominator",
        "a_RPC.TXT",
        "\n".join(
            ln if not ln.startswith("SAMP_DEN_COEFF") else ln.split(":")[0] + ": 0"
            for ln in _txt().splitlines()
        ),
        FileFormatError,
        "'SAMP_DEN_COEFF'",
        None,
    ),
    (
        "txt-partial-inverse",
        "a_RPC.TXT",
        "\n".join(ln for ln in _txt().splitlines() if not ln.startswith("LAT_DEN_COEFF")),
        FileFormatError,
        "'LAT_DEN_COEFF_1'",
        None,
    ),
    # DigitalGlobe RPB
    (
        "rpb-19-coeffs",
        "a.RPB",
        _drop_first_list_item(_rpb(), "lineNumCoef = (\n"),
        FileFormatError,
        "'IMAGE.lineNumCoef'",
        17,
    ),
    (
        "rpb-unterminated-list",
        "a.RPB",
        _rpb().rsplit(");", 1)[0],
        FileFormatError,
        "'IMAGE.sampDenCoef'",
        None,
    ),
    (
        "rpb-missing-field",
        "a.RPB",
        _replace_line(_rpb(), "heightScale", None),
        FileFormatError,
        "'IMAGE.heightScale'",
        None,
    ),
    (
        "rpb-bad-specid",
        "a.RPB",
        _rpb().replace('"RPC00B"', '"RPC00C"'),
        FileFormatError,
        "'SpecId'",
        3,
    ),
    (
        "rpb-duplicated",
        "a.RPB",
        _dup_line(_rpb(), "lineOffset"),
        FileFormatError,
        "'IMAGE.lineOffset'",
        8,
    ),
    (
        "rpb-non-numeric",
        "a.RPB",
        _replace_line(_rpb(), "latScale", "\tlatScale = 0.0x;"),
        FileFormatError,
        "'IMAGE.latScale'",
        None,
    ),
    # DigitalGlobe XML
    (
        "dgxml-truncated",
        "a.xml",
        _dg_xml()[: len(_dg_xml()) // 2],
        FileFormatError,
        "malformed XML",
        None,
    ),
    (
        "dgxml-21-coeffs",
        "a.xml",
        _dg_xml().replace("<LINENUMCOEF>", "<LINENUMCOEF>1.0 ", 1),
        FileFormatError,
        "'RPB/IMAGE/LINENUMCOEFList/LINENUMCOEF'",
        None,
    ),
    (
        "dgxml-missing-scale",
        "a.xml",
        _replace_line(_dg_xml(), "<SAMPSCALE>", None),
        FileFormatError,
        "'RPB/IMAGE/SAMPSCALE'",
        None,
    ),
    (
        "dgxml-zero-scale",
        "a.xml",
        _replace_line(_dg_xml(), "<HEIGHTSCALE>", "<HEIGHTSCALE>0</HEIGHTSCALE>"),
        FileFormatError,
        "'RPB/IMAGE/HEIGHTSCALE'",
        None,
    ),
    # DIMAP v2
    (
        "dimap2-missing-coeff",
        "a.XML",
        _replace_line(_dimap_v2(), "<LINE_DEN_COEFF_20>", None),
        FileFormatError,
        "LINE_DEN_COEFF_20",
        None,
    ),
    (
        "dimap2-duplicated-coeff",
        "a.XML",
        _dup_line(_dimap_v2(), "<SAMP_NUM_COEFF_3>"),
        FileFormatError,
        "Global_RFM/Direct_Model/SAMP_NUM_COEFF_3'",
        13,
    ),
    (
        "dimap2-zero-scale",
        "a.XML",
        _replace_line(_dimap_v2(), "<LONG_SCALE>", "<LONG_SCALE>0</LONG_SCALE>"),
        FileFormatError,
        "'RFM_Validity/LONG_SCALE'",
        None,
    ),
    (
        "dimap2-non-numeric",
        "a.XML",
        _replace_line(_dimap_v2(), "<LAT_OFF>", "<LAT_OFF>forty</LAT_OFF>"),
        FileFormatError,
        "'RFM_Validity/LAT_OFF'",
        None,
    ),
    (
        "dimap2-missing-offset",
        "a.XML",
        _replace_line(_dimap_v2(), "<SAMP_OFF>", None),
        FileFormatError,
        "SAMP_OFF",
        None,
    ),
    (
        "dimap2-index-out-of-range",
        "a.XML",
        _dimap_v2().replace(
            "<SAMP_NUM_COEFF_1>", "<SAMP_NUM_COEFF_21>0</SAMP_NUM_COEFF_21><SAMP_NUM_COEFF_1>", 1
        ),
        FileFormatError,
        "SAMP_NUM_COEFF_21",
        None,
    ),
    # DIMAP v1
    (
        "dimap1-39-coeffs",
        "a.XML",
        _dimap_v1().replace(
            "<F_COL>" + _dimap_v1().split("<F_COL>")[1].split()[0] + " ", "<F_COL>"
        ),
        FileFormatError,
        "'Global_RFM/Inverse_Model/F_COL'",
        11,
    ),
    (
        "dimap1-missing-offset",
        "a.XML",
        _dimap_v1().replace(f"<A>{MODEL.row_scale!r}</A>", ""),
        FileFormatError,
        "Row/A",
        None,
    ),
    # OSSIM geom
    (
        "geom-bad-format",
        "a.geom",
        _replace_line(_geom(), "polynomial_format:", "polynomial_format:  C"),
        FileFormatError,
        "'polynomial_format'",
        2,
    ),
    (
        "geom-missing-coeff",
        "a.geom",
        _replace_line(_geom(), "samp_den_coeff_05:", None),
        FileFormatError,
        "'samp_den_coeff_05'",
        None,
    ),
    (
        "geom-duplicated",
        "a.geom",
        _dup_line(_geom(), "line_off:"),
        FileFormatError,
        "'line_off'",
        6,
    ),
    # JSON
    (
        "json-19-coeffs",
        "a.json",
        _json_mut(lambda r: r["row_num"].pop()),
        FileFormatError,
        "'rpc.row_num'",
        None,
    ),
    (
        "json-string-coeff",
        "a.json",
        _json_mut(lambda r: r["col_den"].__setitem__(4, "x")),
        FileFormatError,
        "'rpc.col_den'",
        None,
    ),
    (
        "json-missing-key",
        "a.json",
        _json_mut(lambda r: r.pop("alt_scale")),
        FileFormatError,
        "'rpc.alt_scale'",
        None,
    ),
    (
        "json-duplicated-key",
        "a.json",
        json.dumps(_json()).replace('"lat_scale":', '"lat_scale": 1.0, "lat_scale":'),
        FileFormatError,
        "'lat_scale'",
        None,
    ),
    (
        "json-null",
        "a.json",
        _json_mut(lambda r: r.__setitem__("lon_scale", None)),
        FileFormatError,
        "'rpc.lon_scale'",
        None,
    ),
    (
        "json-malformed",
        "a.json",
        json.dumps(_json(), indent=1)[:-5],
        FileFormatError,
        "malformed JSON",
        None,
    ),
    # anything
    ("empty", "a_RPC.TXT", "", FileFormatError, "empty file", None),
    ("whitespace-only", "a.xml", "  \n\n", FileFormatError, "empty file", None),
    ("binary-junk", "a.RPB", bytes(range(256)) * 4, UnsupportedFormatError, "binary", None),
    (
        "unknown-text",
        "a.txt",
        "hello: world\nfoo: bar\n",
        UnsupportedFormatError,
        "unknown RPC format",
        None,
    ),
    (
        "unknown-xml",
        "a.xml",
        "<?xml version='1.0'?><foo><bar/></foo>",
        UnsupportedFormatError,
        "<foo>",
        None,
    ),
    ("json-without-rpc", "a.json", '{"a": 1}', UnsupportedFormatError, "without RPC keys", None),
]


@pytest.mark.parametrize(
    ("case", "fname", "content", "err", "needle", "line"), CASES, ids=[c[0] for c in CASES]
)
def test_malformed_file_raises_named_error(
    tmp_path: Path,
    case: str,
    fname: str,
    content: str | bytes,
    err: type[Exception],
    needle: str,
    line: int | None,
) -> None:
    p = tmp_path / fname
    if isinstance(content, bytes):
        p.write_bytes(content)
    else:
        p.write_text(content)
    with pytest.raises(err) as info:
        read_rpc(p)
    msg = str(info.value)
    assert str(p) in msg, msg  # the file
    assert needle in msg, msg  # the field (or what is wrong, when there is no field)
    assert isinstance(info.value, FileFormatError)
    if line is not None:
        assert info.value.line == line and f"line {line}" in msg, msg


def test_at_least_twenty_malformed_cases_name_a_field() -> None:
    assert sum(1 for c in CASES if c[4].startswith("'") or "/" in c[4] or "_" in c[4]) >= 20


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(FileFormatError, match="no such file"):
        read_rpc(tmp_path / "nope_RPC.TXT")


def test_geotiff_without_rpc_tags(tmp_path: Path) -> None:
    rasterio = pytest.importorskip("rasterio")
    p = tmp_path / "plain.tif"
    with rasterio.open(p, "w", driver="GTiff", width=4, height=4, count=1, dtype="uint8") as dst:
        dst.write(np.zeros((1, 4, 4), dtype="uint8"))
    with pytest.raises(UnsupportedFormatError, match="no RPC metadata") as info:
        read_rpc(p)
    assert info.value.field == "RPC"


def test_truncated_tiff(tmp_path: Path) -> None:
    pytest.importorskip("rasterio")
    p = tmp_path / "cut.tif"
    p.write_bytes(b"II*\x00" + b"\x08\x00\x00\x00" + b"\x00" * 3)
    with pytest.raises(FileFormatError, match="cannot open as a GeoTIFF"):
        read_rpc(p)


def test_geotiff_without_rasterio_names_the_extra(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    p = tmp_path / "a.tif"
    p.write_bytes(b"II*\x00" + b"\x00" * 64)
    monkeypatch.setitem(sys.modules, "rasterio", None)  # makes `import rasterio` raise ImportError
    with pytest.raises(UnsupportedFormatError, match=r"blockgraph\[raster\]"):
        read_rpc(p)


def test_rpc00a_geom_is_reordered(tmp_path: Path) -> None:
    """The same model written in RPC00A order (polynomial_format A) reads back identically."""
    from blockgraph.io.rpc.common import _A_TO_B

    b_to_a = np.argsort(_A_TO_B)
    text = _geom()
    for name, arr in (
        ("line_num", MODEL.row_num),
        ("line_den", MODEL.row_den),
        ("samp_num", MODEL.col_num),
        ("samp_den", MODEL.col_den),
    ):
        for i, c in enumerate(arr[b_to_a]):
            text = _replace_line(
                text, f"{name}_coeff_{i:02d}:", f"{name}_coeff_{i:02d}:  {float(c)!r}"
            )
    text = text.replace("polynomial_format:  B", "polynomial_format:  A")
    p = tmp_path / "a.geom"
    p.write_text(text)
    m = read_rpc(p)
    np.testing.assert_array_equal(m.col_num, MODEL.col_num)
    np.testing.assert_array_equal(m.row_den, MODEL.row_den)
    # and the A order is the NITF one: A index 7 is L*P*H, which is B index 10
    assert _A_TO_B[10] == 7 and _A_TO_B[7] == 8


# ----------------------------------------------------------------------------- fuzzing
@settings(
    max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    name=st.sampled_from(sorted(VALID)),
    kind=st.sampled_from(["truncate", "drop-line", "flip-byte"]),
    frac=st.floats(0.0, 1.0),
    byte=st.integers(0, 255),
)
def test_fuzzed_files_raise_only_blockgraph_errors(
    tmp_path: Path, name: str, kind: str, frac: float, byte: int
) -> None:
    data = bytearray(VALID[name]().encode())
    k = min(int(frac * len(data)), len(data) - 1)
    if kind == "truncate":
        data = data[:k]
    elif kind == "drop-line":
        lines = bytes(data).split(b"\n")
        del lines[min(int(frac * len(lines)), len(lines) - 1)]
        data = bytearray(b"\n".join(lines))
    else:
        data[k] = byte
    p = tmp_path / name
    p.write_bytes(bytes(data))
    try:
        read_rpc(p)
    except FileFormatError as exc:
        assert str(p) in str(exc)
