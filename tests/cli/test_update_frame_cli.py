"""``adjust frame --out DIR`` leaves a UAV session that ``blockgraph update DIR`` continues:
check points become GCPs through a FrameSession (iSAM2), the outputs are rewritten, the old
report goes to history/, and the answer is the batch re-solve's."""

from __future__ import annotations

import json

import numpy as np
import pytest

from blockgraph.cli.main import main
from blockgraph.errors import InvalidInputError
from blockgraph.graphs.observations import PointRole
from tests.cli.uav_session import adjusted_uav_session, gps_only_session, rtk_points_csv


@pytest.fixture(scope="module")
def adjusted(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("uav_update")
    sim, d, out = adjusted_uav_session(tmp)
    return sim, d, out, tmp


def test_adjust_frame_then_update_with_new_gcps(adjusted, capsys) -> None:
    sim, d, out, tmp = adjusted
    assert (out / "frame_session.pkl").is_file()
    first = json.loads((out / "report.json").read_text())
    assert first["session"] == "frame_session.pkl"
    checks = [
        str(p)
        for p, r in zip(sim.points.ids, sim.points.roles, strict=True)
        if str(r) == PointRole.CHECK.value
    ]
    new = rtk_points_csv(tmp / "new.csv", sim, checks[:3])
    capsys.readouterr()
    assert main(["update", str(out), "--points", str(new), "--no-plots"]) == 0
    assert "update:" in capsys.readouterr().out
    second = json.loads((out / "report.json").read_text())
    history = sorted((out / "history").glob("*.json"))
    assert len(history) == 1 and json.loads(history[0].read_text()) == first
    assert second["update"]["new_gcps"] == checks[:3]
    assert second["timing"]["update_s"] > 0 and second["timing"]["solve_s"] > 0
    # the update is part of the update run's own total (seconds, not ms or a clock reading)
    assert second["timing"]["update_s"] < second["timing"]["total_s"]
    assert second["gcps"]["count"] == first["gcps"]["count"] + 3
    assert second["checkpoints"]["count"] == first["checkpoints"]["count"] - 3
    # the batch re-solve of the block with the same control: the same cameras and points (to the
    # batch LM's own tolerance)
    import pickle

    from blockgraph.solvers.frame_adjust import adjust_frame_block

    with (out / "frame_session.pkl").open("rb") as fh:
        saved = pickle.load(fh)["result"]
    assert sum(r is PointRole.GCP for r in saved.block.point_roles) == second["gcps"]["count"]
    ref = adjust_frame_block(saved.block, saved.options)
    assert np.max(np.abs(saved.centre_enu - ref.centre_enu)) < 2e-3
    used = np.isfinite(ref.points_enu).all(axis=1)
    assert np.max(np.linalg.norm(saved.points_enu[used] - ref.points_enu[used], axis=1)) < 2e-3
    # and again: the saved session continues
    assert main(["update", str(out), "--points", str(rtk_points_csv(tmp / "new2.csv", sim, checks[3:5])), "--no-plots"]) == 0  # fmt: skip
    third = json.loads((out / "report.json").read_text())
    assert third["gcps"]["count"] == second["gcps"]["count"] + 2
    assert len(sorted((out / "history").glob("*.json"))) == 2


def test_frame_update_names_what_it_cannot_do(adjusted, tmp_path, capsys) -> None:
    sim, _d, out, _tmp = adjusted
    bad = tmp_path / "bad.csv"
    bad.write_text("id,role,lon_deg,lat_deg,h_m\nnot_a_point,gcp,10.0,50.0,100.0\n")
    before = (out / "report.json").read_text()
    capsys.readouterr()
    assert main(["update", str(out), "--points", str(bad), "--no-plots"]) == 2
    err = capsys.readouterr().err
    assert (
        "not_a_point" in err and "need their image observations" in err and "Traceback" not in err
    )
    assert (out / "report.json").read_text() == before  # nothing touched
    pts = tmp_path / "ok.csv"
    chk = [
        str(p) for p, r in zip(sim.points.ids, sim.points.roles, strict=True) if str(r) == "check"
    ]
    obs = tmp_path / "obs.csv"
    obs.write_text(f"image,point,col,row\nIMG_0000.JPG,{chk[-1]},10.0,20.0\n")
    j = list(sim.points.ids).index(chk[-1])
    pts.write_text(f"id,role,lon_deg,lat_deg,h_m\n{chk[-1]},gcp,{float(sim.points.surveyed_lon_deg[j])!r},"
                   f"{float(sim.points.surveyed_lat_deg[j])!r},{float(sim.points.surveyed_h_m[j])!r}\n")  # fmt: skip
    assert (
        main(["update", str(out), "--points", str(pts), "--observations", str(obs), "--no-plots"])
        == 2
    )
    assert "new observations of points already in the" in capsys.readouterr().err
    assert main(["update", str(out), "--points", str(pts), "--max-iterations", "5", "--no-plots"]) == 2  # fmt: skip
    assert "--max-iterations is for satellite sessions" in capsys.readouterr().err
    assert (out / "report.json").read_text() == before  # nothing touched
    with pytest.raises(InvalidInputError, match="frame_session.pkl"):
        from blockgraph.solvers.frame_session import open_frame_session

        open_frame_session(tmp_path)


def test_new_gcp_with_its_observations_equals_turning_the_check_into_a_gcp(
    adjusted, tmp_path
) -> None:
    """A GCP that is not in the block, given with its image observations, is the same update as
    making the check point with those observations a GCP."""
    import shutil

    sim, d, out, _tmp = adjusted
    a, b = tmp_path / "a", tmp_path / "b"
    for dst in (a, b):
        shutil.copytree(out, dst)
    chk = [str(p) for p, r in zip(sim.points.ids, sim.points.roles, strict=True) if str(r) == "check"][-1]  # fmt: skip
    j = list(sim.points.ids).index(chk)
    lon, lat, h = (float(v[j]) for v in (sim.points.surveyed_lon_deg, sim.points.surveyed_lat_deg, sim.points.surveyed_h_m))  # fmt: skip
    (tmp_path / "as_check.csv").write_text(
        f"id,role,lon_deg,lat_deg,h_m\n{chk},gcp,{lon!r},{lat!r},{h!r}\n"
    )
    (tmp_path / "as_new.csv").write_text(
        f"id,role,lon_deg,lat_deg,h_m\nbrand_new,gcp,{lon!r},{lat!r},{h!r}\n"
    )
    lines = ["image,point,col,row"]
    for ln in (d / "check_list.txt").read_text().splitlines()[1:]:
        t = ln.split()
        if t[6] == chk:
            lines.append(f"{t[5]},brand_new,{t[3]},{t[4]}")
    assert len(lines) >= 3
    (tmp_path / "obs_new.csv").write_text("\n".join(lines) + "\n")
    assert main(["update", str(a), "--points", str(tmp_path / "as_check.csv"), "--no-plots"]) == 0
    assert main(["update", str(b), "--points", str(tmp_path / "as_new.csv"),
                 "--observations", str(tmp_path / "obs_new.csv"), "--no-plots"]) == 0  # fmt: skip
    ra, rb = (json.loads((x / "report.json").read_text()) for x in (a, b))
    assert (
        rb["update"]["new_points"] == ["brand_new"] and rb["gcps"]["count"] == ra["gcps"]["count"]
    )
    ca = np.loadtxt(a / "cameras.csv", delimiter=",", skiprows=1, usecols=(1, 2, 3))
    cb = np.loadtxt(b / "cameras.csv", delimiter=",", skiprows=1, usecols=(1, 2, 3))
    np.testing.assert_allclose(cb, ca, atol=1e-6)


def test_update_with_an_odm_gcp_list(adjusted, tmp_path, capsys) -> None:
    """``--gcps gcp_list.txt`` (ODM, map CRS): a check point listed as a GCP becomes one (its marks
    are already in the block), a new name with marks is added; GCPs already in the block and
    rows with role=check are left alone."""
    import shutil

    sim, d, out, _tmp = adjusted
    work = tmp_path / "w"
    shutil.copytree(out, work)
    first = json.loads((work / "report.json").read_text())
    chk_lines = (d / "check_list.txt").read_text().splitlines()
    gcp_lines = (d / "gcp_list.txt").read_text().splitlines()
    from blockgraph.solvers.frame_session import load_frame_session_state

    blk = load_frame_session_state(work)[0].block
    still = {
        n for n, r in zip(blk.point_names, blk.point_roles, strict=True) if r is PointRole.CHECK
    }
    names = sorted({ln.split()[6] for ln in chk_lines[1:]} & still)
    a, b = names[0], names[1]
    rows = [chk_lines[0]] + gcp_lines[1:]  # the block's own GCPs again: nothing to do
    rows += [ln.replace("role=check", "").rstrip() for ln in chk_lines[1:] if ln.split()[6] == a]
    rows += [
        ln.replace("role=check", "").replace(f"\t{b}\t", "\todm_new\t").rstrip()
        for ln in chk_lines[1:]
        if ln.split()[6] == b
    ]
    (tmp_path / "gcp_list.txt").write_text("\n".join(rows) + "\n")
    assert main(["update", str(work), "--gcps", str(tmp_path / "gcp_list.txt"), "--no-plots"]) == 0
    printed = capsys.readouterr().out  # the GCPs and the outliers, as `adjust` prints them
    assert "GCPs (" in printed and "against their survey" in printed and "outliers:" in printed
    rep = json.loads((work / "report.json").read_text())
    assert sorted(rep["update"]["new_gcps"]) == sorted([a, "odm_new"])
    assert rep["update"]["new_points"] == ["odm_new"]
    assert rep["gcps"]["count"] == first["gcps"]["count"] + 2
    assert main(["update", str(work), "--gcps", str(tmp_path / "gcp_list.txt"),
                 "--points", str(tmp_path / "x.csv")]) == 2  # fmt: skip
    # the same list again: every listed point is a GCP already, nothing is rewritten or
    # archived (before: the report moved to history/ and was written again, unchanged)
    before = (work / "report.json").read_text()
    n_hist = len(list((work / "history").glob("*.json")))
    assert main(["update", str(work), "--gcps", str(tmp_path / "gcp_list.txt"), "--no-plots"]) == 0
    assert "nothing to update" in capsys.readouterr().out
    assert (work / "report.json").read_text() == before
    assert len(list((work / "history").glob("*.json"))) == n_hist


def test_first_rtk_gcps_on_a_3m_gps_block_are_re_solved_in_batch(tmp_path, capsys) -> None:
    """A GPS-only block (3 m / 5 m) adjusted, then three RTK GCPs: they move it by metres, the
    incremental update diverges, and ``blockgraph update`` reports the session's batch re-solve
    (``update.fallback``) — the saved solution is the batch's, and the session continues."""
    sim, d, out = gps_only_session(tmp_path)
    checks = [str(p) for p, r in zip(sim.points.ids, sim.points.roles, strict=True) if str(r) == PointRole.CHECK.value]  # fmt: skip
    capsys.readouterr()
    assert main(["update", str(out), "--points", str(rtk_points_csv(tmp_path / "rtk.csv", sim, checks[:3])), "--no-plots"]) == 0  # fmt: skip
    err = capsys.readouterr().err
    assert "diverging" in err
    rep = json.loads((out / "report.json").read_text())
    fb = rep["update"]["fallback"]
    assert fb["to"] == "batch" and "diverging" in fb["reason"] and fb["batch_s"] > 0
    assert rep["update"]["steps"][0]["fallback"] == fb["reason"]
    assert rep["gcps"]["count"] == 3
    import pickle

    from blockgraph.solvers.frame_adjust import adjust_frame_block

    with (out / "frame_session.pkl").open("rb") as fh:
        saved = pickle.load(fh)["result"]
    ref = adjust_frame_block(saved.block, saved.options)
    assert np.max(np.abs(saved.centre_enu - ref.centre_enu)) < 1e-3
    # the next GCP goes incrementally from the batch's solution
    assert main(["update", str(out), "--points", str(rtk_points_csv(tmp_path / "one.csv", sim, checks[3:4])), "--no-plots"]) == 0  # fmt: skip
    rep2 = json.loads((out / "report.json").read_text())
    assert "fallback" not in rep2["update"] and rep2["gcps"]["count"] == 4
