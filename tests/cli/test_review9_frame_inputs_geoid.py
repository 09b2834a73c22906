"""`adjust frame --geoid-undulation N` converts the geoid heights of compound CRSs (its help and
DESCRIPTION); with no compound CRS in the run it is refused, where before it was silently ignored
while report.json recorded it (review 9)."""

from __future__ import annotations

import json

from blockgraph.cli.main import main
from tests.cli.uav_session import uav_block_files


def test_geoid_undulation_without_a_compound_crs_is_refused(tmp_path, capsys):
    _, d = uav_block_files(tmp_path / "in")
    base = ["adjust", "frame", "--colmap", str(d / "colmap"), "--gps", str(d / "gps.csv"),
            "--gcps", str(d / "gcp_list.txt"), "--no-plots"]  # fmt: skip
    assert main([*base, "--geoid-undulation", "47", "--out", str(tmp_path / "a")]) == 2
    err = capsys.readouterr().err
    assert (
        "adjust frame: --geoid-undulation 47 converts geoid heights, those of a compound CRS" in err
    )
    assert f"--gps-crs 'EPSG:4979'; the CRS line of --gcps {d / 'gcp_list.txt'} 'EPSG:32632'" in err
    assert "their heights are ellipsoidal, and it would change nothing" in err
    assert not (tmp_path / "a").exists()
    # a compound output CRS: it converts the output's geoid heights, and is recorded
    assert main([*base, "--geoid-undulation", "47", "--crs", "EPSG:32632+5773", "--out", str(tmp_path / "b")]) == 0  # fmt: skip
    rep = json.loads((tmp_path / "b" / "report.json").read_text())
    assert rep["options"]["geoid_undulation_m"] == 47.0
