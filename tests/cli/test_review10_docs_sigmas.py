"""Review 10: ``sigma_h_m`` is the height sigma in points.csv (satellite formats) and the
horizontal sigma in the UAV formats (ODM gcp_list, GPS CSV, ``adjust frame``): the README, the
table in docs/conventions.md and ``blockgraph update --help`` say so; a UAV update's gcp_list
rows really land horizontal / vertical as documented."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from blockgraph.cli.main import main

ROOT = Path(__file__).resolve().parents[2]


def _flat(text: str) -> str:
    return " ".join(text.split())


def test_conventions_has_the_sigma_names_table() -> None:
    text = (ROOT / "docs" / "conventions.md").read_text(encoding="utf-8")
    assert "## Sigma names by file format and command" in text
    text = text.split("## Sigma names by file format and command", 1)[1].split("\n## ", 1)[0]
    assert "| format, command or report key | horizontal sigma | height (vertical) sigma |" in text
    rows = {line.split("|")[1].strip(): line for line in text.splitlines() if line.startswith("| ")}
    points = next(v for k, v in rows.items() if k.startswith("`points.csv`"))
    assert points.rstrip().endswith("| `sigma_xy_m` | `sigma_h_m` |")
    odm = next(v for k, v in rows.items() if k.startswith("ODM `gcp_list.txt`"))
    assert odm.rstrip().endswith("| `sigma_h_m=` | `sigma_v_m=` |")
    gps = next(v for k, v in rows.items() if k.startswith("GPS CSV"))
    assert gps.rstrip().endswith("| `sigma_h_m` | `sigma_v_m` |")
    assert "a UAV update reads `sigma_h_m` as the height sigma from `--points`" in _flat(text)


def test_readme_says_which_sigma_h_m_is_which() -> None:
    text = _flat((ROOT / "README.md").read_text(encoding="utf-8"))
    assert "`sigma_xy_m` horizontal, `sigma_h_m` **height**" in text
    assert "it is the *horizontal* sigma, beside the vertical `sigma_v_m`" in text
    assert "docs/conventions.md#sigma-names-by-file-format-and-command" in text


def test_update_help_says_points_height_but_gcp_list_horizontal(capsys) -> None:
    with pytest.raises(SystemExit):
        main(["update", "--help"])
    text = _flat(capsys.readouterr().out)
    assert "(sigma_xy_m horizontal, sigma_h_m HEIGHT, in satellite and UAV sessions alike)" in text
    assert "Its per-point sigmas are `sigma_h_m=` HORIZONTAL and `sigma_v_m=` vertical" in text


def test_a_gcp_list_s_sigma_h_m_is_the_horizontal_sigma_of_the_update(tmp_path: Path) -> None:
    """What the help says, from the code: the gcp_list's ``sigma_h_m=`` goes to the update's
    horizontal sigma (GroundPoints.sigma_xy_m), ``sigma_v_m=`` to its height sigma."""
    from blockgraph.cli.update_frame import _odm_update_tables
    from blockgraph.io.odm_gcp import read_odm_gcp_list

    f = tmp_path / "gcp_list.txt"
    f.write_text(
        "EPSG:4979\n"
        "8.5 47.3 400.0 10 20 a.jpg g1 sigma_h_m=0.011 sigma_v_m=0.077\n"
        "8.5 47.3 400.0 30 40 b.jpg g1 sigma_h_m=0.011 sigma_v_m=0.077\n",
        encoding="utf-8",
    )
    pts, _ = _odm_update_tables(read_odm_gcp_list(f), None, 1.0)
    np.testing.assert_allclose([pts.sigma_xy_m[0], pts.sigma_h_m[0]], [0.011, 0.077])
