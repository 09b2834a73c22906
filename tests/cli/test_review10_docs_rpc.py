"""Review 10: ``blockgraph rpc info|project|localise --help`` describe the file, the pixel
convention, the output columns and the exit codes; ``rpc info`` labels its col/row lines as the
RPC's normalisation domain (offset ± scale), not the raster size, and its round trip as a test of
blockgraph's own Newton inversion (not of a vendor's inverse RFM)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from blockgraph.cli.main import main
from tests.cli.test_review8_api_rpc_messages import rpc_file  # noqa: F401  (the fixture)


def _help(capsys, *argv: str) -> str:
    with pytest.raises(SystemExit) as exc:
        main([*argv, "--help"])
    assert exc.value.code == 0
    return " ".join(capsys.readouterr().out.split())  # (whitespace of the wrapped lines folded)


@pytest.mark.parametrize("action", ["info", "project", "localise"])
def test_each_rpc_action_has_a_description_the_file_conventions_and_examples(capsys, action: str) -> None:  # fmt: skip
    text = _help(capsys, "rpc", action)
    assert "examples: blockgraph rpc " + action in text
    assert "0-based, at the pixel centre: the centre of the top-left pixel is (0, 0)" in text
    assert "WGS84 ellipsoid" in text
    # the positional file is explained
    assert "the RPC file: GDAL _RPC.TXT" in text and "DIMAP XML" in text
    assert "exit status: 0" in text


def test_rpc_info_help_names_the_normalisation_domain_and_what_the_round_trip_tests(capsys) -> None:  # fmt: skip
    text = _help(capsys, "rpc", "info")
    assert "image extent" not in text
    assert "the RPC normalisation domain in the image: offset ± scale (pixels)" in text
    assert "not the raster size" in text
    assert "blockgraph's own Newton inversion of the forward (ground->image) RPC" in text
    assert "not the accuracy of a vendor's inverse RFM" in text
    assert "offset ± 1.5 × scale" in text  # valid_domain


def test_rpc_project_and_localise_help_give_columns_units_and_exit_codes(capsys) -> None:
    text = _help(capsys, "rpc", "project")
    assert "header lon_deg,lat_deg,h_m,col,row,valid" in text
    assert "3 when some are not" in text
    text = _help(capsys, "rpc", "localise")
    assert "header col,row,h_m,lon_deg,lat_deg,converged" in text
    assert "3 when some are not" in text
    assert "--col COL [COL ...] image column(s), pixels: 0-based, pixel centre" in text
    assert "--row ROW [ROW ...] image row(s), pixels: 0-based, pixel centre" in text
    assert "Newton iterations on the forward RPC" in text


def test_rpc_info_text_labels_the_normalisation_domain_json_keys_unchanged(rpc_file: Path, capsys) -> None:  # noqa: F811  # fmt: skip
    assert main(["rpc", "info", str(rpc_file)]) == 0
    lines = capsys.readouterr().out.splitlines()
    col = next(t for t in lines if t.startswith("col_px"))
    assert col.startswith("col_px (normalisation, not the raster size)")
    assert next(t for t in lines if t.startswith("row_px")).startswith("row_px (normalisation, not the raster size)")  # fmt: skip
    assert any(t.startswith("localisation_round_trip_max_px (Newton)") for t in lines)
    assert main(["rpc", "info", str(rpc_file), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert {"col_px", "row_px", "lon_deg", "valid_domain", "localisation_round_trip_max_px"} <= set(info)  # fmt: skip
    assert f"[{info['col_px'][0]!r}, {info['col_px'][1]!r}]" in col  # the same numbers
