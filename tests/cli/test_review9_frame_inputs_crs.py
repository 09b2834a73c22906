"""`adjust frame --crs` / `--gps-crs` / a gcp_list's CRS line are checked before anything is
matched or solved: one line naming the option and the reason, without PROJ's internals (review
9: `--crs EPSG:99999` failed after the whole run with "Internal Proj Error: proj_create: ...",
`EPSG:32611+5703` without its geoid grid with a list of 21 PROJ grid files)."""

from __future__ import annotations

import pytest

from blockgraph.errors import InvalidInputError
from blockgraph.frames.map_crs import _missing_grids
from tests.uav.blocks import make_block
from tests.uav.test_cli_images_inputs import _folder, _run

NO_EGM96 = bool(_missing_grids("EPSG:4979", "EPSG:4326+5773"))
NO_NAVD88 = bool(_missing_grids("EPSG:4979", "EPSG:32611+5703"))


@pytest.fixture(scope="module")
def truth():  # (the block of test_cli_images_inputs)
    return make_block(seed=9, n_strips=2, n_per_strip=6, n_points=300, n_gcp=4, n_check=3)


@pytest.mark.parametrize(
    ("extra", "match"),
    [
        (
            ["--crs", "EPSG:99999"],
            r"^adjust frame: --crs 'EPSG:99999' is not a CRS: EPSG:99999 is not in PROJ's database \(give e\.g\.",
        ),  # fmt: skip
        (
            ["--crs", "foo"],
            r"^adjust frame: --crs 'foo' is not a CRS: neither an EPSG code, a PROJ string nor WKT",
        ),  # fmt: skip
        (
            ["--crs", "+proj=nonsense"],
            r"^adjust frame: --crs '\+proj=nonsense' is not a CRS: Unknown projection",
        ),  # fmt: skip
        (
            ["--crs", "EPSG:5773"],
            r"^adjust frame: --crs 'EPSG:5773' is a vertical CRS only \(EGM96 height\)",
        ),  # fmt: skip
        (
            ["--gps", "exif", "--gps-crs", "EPSG:4326+9999"],
            r"^adjust frame: --gps-crs 'EPSG:4326\+9999' is not a CRS: EPSG:9999 is not",
        ),  # fmt: skip
    ],
)
def test_unknown_crs_is_refused_before_matching_in_one_line(tmp_path, truth, monkeypatch, extra, match):  # fmt: skip
    _folder(tmp_path, truth, monkeypatch, matched=False)  # matching would fail the test
    with pytest.raises(InvalidInputError, match=match) as exc:
        _run(tmp_path, "--gcps", str(tmp_path / "gcp_list.txt"), *extra)
    text = str(exc.value)
    assert "\n" not in text and "Internal Proj Error" not in text and "proj_create" not in text


@pytest.mark.skipif(not NO_NAVD88, reason="PROJ has the NAVD88 grids here")
def test_missing_geoid_grid_names_the_grid_and_how_to_get_it(tmp_path, truth, monkeypatch):
    _folder(tmp_path, truth, monkeypatch, matched=False)
    with pytest.raises(InvalidInputError) as exc:
        _run(tmp_path, "--gcps", str(tmp_path / "gcp_list.txt"), "--crs", "EPSG:32611+5703")
    text = str(exc.value)
    assert text.startswith("adjust frame: --crs EPSG:32611+5703 has geoid heights (NAVD88 height), and PROJ has not the grid")  # fmt: skip
    assert "us_noaa_geoid03_conus.tif" in text and "ca_nrc_" not in text  # the best one, not all 21
    assert "`projsync --file us_noaa_geoid03_conus.tif`" in text and "--geoid-undulation N" in text


@pytest.mark.skipif(not NO_EGM96, reason="PROJ has the EGM96 grid here")
def test_gcp_list_with_geoid_heights_needs_its_grid_before_matching(tmp_path, truth, monkeypatch):
    _folder(tmp_path, truth, monkeypatch, matched=False)
    g = tmp_path / "gcp_list.txt"
    lines = g.read_text().splitlines()
    g.write_text("\n".join(["EPSG:32633+5773", *lines[1:]]) + "\n")
    with pytest.raises(InvalidInputError, match=rf"^adjust frame: the CRS line of --gcps {g}: EPSG:32633\+5773 has geoid heights \(EGM96 height\), and PROJ has not the grid us_nga_egm96_15\.tif "):  # fmt: skip
        _run(tmp_path, "--gcps", str(g))


def test_a_geoid_undulation_needs_no_grid(tmp_path, truth, monkeypatch):
    _folder(tmp_path, truth, monkeypatch)
    assert _run(tmp_path, "--gcps", str(tmp_path / "gcp_list.txt"), "--crs", "EPSG:32633+5773", "--geoid-undulation", "47") == 0  # fmt: skip
