"""``blockgraph update`` on a UAV session whose update diverges (the first RTK GCPs on a 3 m / 5 m
GPS-only block) says so once on stderr: the FrameSession's log record of the fallback is left to
the console's ``warning:`` line (before: a logger WARNING, then the same reason as ``warning:``)."""

from __future__ import annotations

import csv
import json
import logging
import os
import subprocess
import sys
from pathlib import Path

import pytest

from blockgraph.cli.main import main
from tests.cli.uav_session import gps_only_session, rtk_points_csv

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def gps_only(tmp_path_factory):
    """A GPS-only block (3 m / 5 m) adjusted into a session, and three RTK GCPs (2 cm / 5 cm)."""
    tmp = tmp_path_factory.mktemp("uav_diverge")
    sim, _d, out = gps_only_session(tmp)
    checks = [str(p) for p, r in zip(sim.points.ids, sim.points.roles, strict=True) if str(r) == "check"][:3]  # fmt: skip
    rtk = rtk_points_csv(tmp / "rtk.csv", sim, checks)
    return out, rtk


def test_the_divergence_warning_is_printed_once(gps_only, tmp_path) -> None:
    import shutil

    out, rtk = gps_only
    work = tmp_path / "w"
    shutil.copytree(out, work)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}  # fmt: skip
    run = subprocess.run(
        [sys.executable, "-m", "blockgraph.cli.main", "update", str(work), "--points", str(rtk), "--no-plots"],
        capture_output=True, text=True, env=env, timeout=600, check=False,
    )  # fmt: skip
    assert run.returncode == 0, run.stderr
    assert run.stderr.count("diverging") == 1, run.stderr
    assert "warning: the update is diverging" in run.stderr and "WARNING" not in run.stderr
    fb = json.loads((work / "report.json").read_text())["update"]["fallback"]
    assert "diverging" in fb["reason"] and fb["to"] == "batch"


def test_the_session_still_logs_its_fallback_for_api_users(gps_only, caplog) -> None:
    """Without ``blockgraph update`` around it, FrameSession.add_gcps logs the fallback."""
    import numpy as np

    from blockgraph.graphs.observations import PointRole
    from blockgraph.solvers.frame_session import open_frame_session

    out, _rtk = gps_only
    ses, _ctx = open_frame_session(out)
    c = [j for j, r in enumerate(ses.block.point_roles) if r is PointRole.CHECK][:3]
    with caplog.at_level(logging.WARNING, logger="blockgraph.solvers.frame_session"):
        rep = ses.add_gcps(c, ses.block.control_enu[c], 0.02, 0.05)
    assert rep.fallback is not None and "diverging" in rep.fallback
    assert any("diverging" in r.getMessage() for r in caplog.records)
    assert np.isfinite(ses.poses_points()[1]).all()


def test_adjust_frame_stopped_at_its_iteration_limit_is_warned_about(tmp_path: Path, capsys) -> None:  # fmt: skip
    from tests.cli.uav_session import adjusted_uav_session

    adjusted_uav_session(tmp_path, "--max-iterations", "1")
    err = capsys.readouterr().err
    assert "warning: the adjustment stopped at its iteration limit after" in err
    assert "raise --max-iterations" in err


def test_gcp_list_marks_in_photos_the_block_lacks_are_reported(tmp_path: Path, capsys) -> None:
    """A gcp_list whose image names were mistyped (a digit dropped) was applied silently, its
    marks only in report.json; now a warning pairs each mistyped name with the block's photo.
    Photos of the survey the block does not hold (an ODM list names them all) are a note."""
    from tests.cli.uav_session import adjusted_uav_session

    _sim, d, out = adjusted_uav_session(tmp_path)
    lines = (d / "gcp_list.txt").read_text().splitlines()
    name = lines[1].split()[5]
    typo = name[:-5] + name[-4:]  # one character dropped before the extension
    bad = [lines[0]] + [ln.replace(name, typo) for ln in lines[1:]]
    bad.append(" ".join(lines[1].split()[:5] + ["ZZZ_9999.jpg"] + lines[1].split()[6:]))
    (tmp_path / "bad.txt").write_text("\n".join(bad) + "\n")
    capsys.readouterr()
    main(["update", str(out), "--gcps", str(tmp_path / "bad.txt"), "--no-plots"])
    err = capsys.readouterr().err
    assert "photos the block does not hold" in err and f"{typo!r} -> " in err
    assert repr(name) in err.split(f"{typo!r} -> ")[1].split(";")[0]  # among the candidates named
    assert "ZZZ_9999.jpg" in err and "'ZZZ_9999.jpg' ->" not in err


def test_frame_outputs_include_geojson_of_cameras_and_control(tmp_path: Path) -> None:
    """cameras.geojson (a Point per camera centre, cameras.csv's row as properties) and
    points.geojson (GCPs and check points at their survey, report.json's dE/dN/dH)."""
    from tests.cli.uav_session import adjusted_uav_session

    _sim, _d, out = adjusted_uav_session(tmp_path)
    cams = json.loads((out / "cameras.geojson").read_text())
    with (out / "cameras.csv").open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [f["properties"]["image"] for f in cams["features"]] == [r["image"] for r in rows]
    f0 = cams["features"][0]
    assert f0["properties"]["omega_deg"] == pytest.approx(float(rows[0]["omega_deg"]))
    lon, lat, _h = f0["geometry"]["coordinates"]
    assert -180 <= lon <= 180 and -90 <= lat <= 90
    rep = json.loads((out / "report.json").read_text())
    pts = {f["properties"]["id"]: f["properties"] for f in json.loads((out / "points.geojson").read_text())["features"]}  # fmt: skip
    for c in rep["control_points"]:
        assert (
            pts[c["point"]]["dE_m"] == pytest.approx(c["dE_m"])
            and pts[c["point"]]["role"] == c["role"]
        )
