"""``blockgraph update`` on a UAV session validates the new image marks before anything is
written: a mark of an unknown point, outside its image, in an image the block does not hold
(``--observations``), or a changed mark of an (image, point) pair the session holds is refused
naming the file and line; the folder stays as it was. An ODM gcp_list's marks in photos the block
does not hold are left out (as ``adjust frame`` leaves them out), and named when a new GCP is left
with fewer than two."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from blockgraph.cli.main import main
from tests.cli.uav_session import adjusted_uav_session, folder_digest


@pytest.fixture(scope="module")
def adjusted(tmp_path_factory):
    """The session, and a new GCP ``brand_new`` (the last check point's survey under a new id)
    with its marks (the check point's, from check_list.txt): ``(out, d, points.csv, marks)``."""
    tmp = tmp_path_factory.mktemp("uav_obs")
    sim, d, out = adjusted_uav_session(tmp)
    chk = [str(p) for p, r in zip(sim.points.ids, sim.points.roles, strict=True) if str(r) == "check"][-1]  # fmt: skip
    j = list(sim.points.ids).index(chk)
    lon, lat, h = (float(v[j]) for v in (sim.points.surveyed_lon_deg, sim.points.surveyed_lat_deg, sim.points.surveyed_h_m))  # fmt: skip
    pts = tmp / "new.csv"
    pts.write_text(f"id,role,lon_deg,lat_deg,h_m\nbrand_new,gcp,{lon!r},{lat!r},{h!r}\n")
    marks = [(t[5], t[3], t[4]) for t in (ln.split() for ln in (d / "check_list.txt").read_text().splitlines()[1:]) if t[6] == chk]  # fmt: skip
    assert len(marks) >= 3
    return out, d, pts, marks


def _obs(path: Path, rows: list[tuple[str, str, str, str]]) -> Path:
    path.write_text("image,point,col,row\n" + "".join(f"{i},{p},{c},{r}\n" for i, p, c, r in rows))
    return path


def _refused(work: Path, argv: list[str], capsys) -> str:
    before = folder_digest(work)
    capsys.readouterr()
    assert main(["update", str(work), *argv, "--no-plots"]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert folder_digest(work) == before  # the folder as it was
    return err


@pytest.mark.parametrize("case", ["unknown_point", "outside", "image_not_in_block"])
def test_bad_new_marks_are_refused_by_file_and_line(adjusted, tmp_path, capsys, case) -> None:
    out, _d, pts, marks = adjusted
    work = tmp_path / "w"
    shutil.copytree(out, work)
    rows = [(i, "brand_new", c, r) for i, c, r in marks]
    if case == "unknown_point":
        rows.append((marks[0][0], "ghost", "10.0", "10.0"))
        said = ["'ghost'", "neither a point of the session nor a new GCP"]
    elif case == "outside":
        rows[1] = (rows[1][0], "brand_new", "99999", "-50")
        said = ["outside image", repr(rows[1][0]), "99999"]
    else:
        rows[1] = ("NOSUCH.JPG", "brand_new", rows[1][2], rows[1][3])
        said = ["'NOSUCH.JPG' is not in the block"]
    line = {"unknown_point": len(rows) + 1, "outside": 3, "image_not_in_block": 3}[case]
    obs = _obs(tmp_path / "obs.csv", rows)
    err = _refused(work, ["--points", str(pts), "--observations", str(obs)], capsys)
    assert f"{obs}, line {line}:" in err, err
    for s in said:
        assert s in err, err


def test_a_changed_mark_of_a_pair_the_session_holds_is_refused(adjusted, tmp_path, capsys) -> None:
    """The check point made a GCP with its marks repeated: equal marks (to 1e-6 px) are known,
    a moved one is refused by file and line."""
    out, d, _pts, _marks = adjusted
    lines = (d / "check_list.txt").read_text().splitlines()
    chk = lines[1].split()[6]
    own = [t for t in (ln.split() for ln in lines[1:]) if t[6] == chk]
    lon_lat_h = _geodetic_row(out, chk)
    pts = tmp_path / "p.csv"
    pts.write_text(f"id,role,lon_deg,lat_deg,h_m\n{chk},gcp,{lon_lat_h}\n")
    same = [(t[5], chk, repr(float(t[3]) + 1e-9), t[4]) for t in own]
    work = tmp_path / "ok"
    shutil.copytree(out, work)
    obs = _obs(tmp_path / "same.csv", same)
    assert main(["update", str(work), "--points", str(pts), "--observations", str(obs), "--no-plots"]) == 0  # fmt: skip
    assert json.loads((work / "report.json").read_text())["update"]["new_gcps"] == [chk]
    moved = list(same)
    moved[1] = (moved[1][0], chk, repr(float(own[1][3]) + 0.5), own[1][4])
    work = tmp_path / "bad"
    shutil.copytree(out, work)
    obs = _obs(tmp_path / "moved.csv", moved)
    err = _refused(work, ["--points", str(pts), "--observations", str(obs)], capsys)
    assert f"{obs}, line 3:" in err and "cannot move an existing mark" in err and repr(own[1][5]) in err, err  # fmt: skip
    # the same in an ODM gcp_list (--gcps): its marks are checked as well
    odm = lines[:1] + [ln.replace("role=check", "") for ln in lines[1:] if ln.split()[6] == chk]
    t = odm[2].split()
    t[3] = repr(float(t[3]) + 0.5)
    odm[2] = "\t".join(t)
    (tmp_path / "gcp_list.txt").write_text("# a comment\n" + "\n".join(odm) + "\n")
    err = _refused(work, ["--gcps", str(tmp_path / "gcp_list.txt")], capsys)
    assert f"{tmp_path / 'gcp_list.txt'}, line 4:" in err and "cannot move an existing mark" in err, err  # fmt: skip


def _geodetic_row(out: Path, name: str) -> str:
    from blockgraph.solvers.frame_session import load_frame_session_state

    b = load_frame_session_state(out)[0].block
    j = b.point_names.index(name)
    lon, lat, h = (float(v[0]) for v in b.frame.geodetic_from_enu(b.control_enu[j : j + 1]))
    return f"{lon!r},{lat!r},{h!r}"


def test_odm_marks_in_other_photos_are_left_out_and_named(adjusted, tmp_path, capsys) -> None:
    """An ODM list names every photo of the survey: marks in photos the block does not hold are
    left out (report.json ``update.marks_in_other_images``); a new GCP left with one mark in the
    block is refused, naming the mark it has and those left out (file, line, image)."""
    out, d, _pts, _marks = adjusted
    lines = (d / "check_list.txt").read_text().splitlines()
    name = lines[-1].split()[6]
    own = [ln.replace("role=check", "").replace(f"\t{name}\t", "\todm_new\t").rstrip()
           for ln in lines[1:] if ln.split()[6] == name]  # fmt: skip
    other = own[0].split()
    other[5] = "IMG_9999.JPG"
    work = tmp_path / "ok"
    shutil.copytree(out, work)
    (tmp_path / "ok.txt").write_text("\n".join([lines[0], *own, "\t".join(other)]) + "\n")
    assert main(["update", str(work), "--gcps", str(tmp_path / "ok.txt"), "--no-plots"]) == 0
    rep = json.loads((work / "report.json").read_text())["update"]
    assert rep["new_points"] == ["odm_new"] and rep["marks_in_other_images"] == ["IMG_9999.JPG"]
    work = tmp_path / "bad"
    shutil.copytree(out, work)
    few = tmp_path / "few.txt"
    few.write_text("\n".join([lines[0], own[0], "\t".join(other)]) + "\n")
    err = _refused(work, ["--gcps", str(few)], capsys)
    assert "'odm_new' has marks in 1 image(s)" in err and f"{few}, line 2:" in err, err
    assert f"{few}, line 3: observation ('IMG_9999.JPG', 'odm_new') (image not in the block" in err, err  # fmt: skip


def test_a_reweighted_mark_of_a_pair_the_session_holds_is_refused(adjusted, tmp_path, capsys) -> None:  # fmt: skip
    """A repeated mark with another sigma_px was taken as known (silently keeping the session's
    weight); it is refused by file and line. Repeated without sigma_px it is known."""
    out, d, _pts, _marks = adjusted
    lines = (d / "check_list.txt").read_text().splitlines()
    chk = lines[1].split()[6]
    own = [t for t in (ln.split() for ln in lines[1:]) if t[6] == chk]
    pts = tmp_path / "p.csv"
    pts.write_text(f"id,role,lon_deg,lat_deg,h_m\n{chk},gcp,{_geodetic_row(out, chk)}\n")
    from blockgraph.solvers.frame_session import load_frame_session_state

    held = float(load_frame_session_state(out)[0].block.obs_sigma_px[0])
    obs = tmp_path / "rew.csv"
    obs.write_text("image,point,col,row,sigma_px\n" + "".join(
        f"{t[5]},{chk},{t[3]},{t[4]},{held if q != 1 else 3 * held!r}\n" for q, t in enumerate(own)))  # fmt: skip
    work = tmp_path / "w"
    shutil.copytree(out, work)
    err = _refused(work, ["--points", str(pts), "--observations", str(obs)], capsys)
    assert f"{obs}, line 3:" in err and "cannot re-weight an existing mark" in err, err
    assert f"sigma_px {3 * held:.6g} where the session holds {held:.6g}" in err, err
    # repeated without sigma_px it is known, whatever --image-sigma fills the rows with (before:
    # refused for "sigma_px 0.5 where the session holds 1", a value the file never gave); a row
    # of the same file that gives another sigma_px is still refused
    nosig = _obs(tmp_path / "nosig.csv", [(t[5], chk, t[3], t[4]) for t in own])
    err = _refused(work, ["--points", str(pts), "--observations", str(obs), "--image-sigma", repr(held / 2)], capsys)  # fmt: skip
    assert f"{obs}, line 3:" in err and f"sigma_px {3 * held:.6g} where" in err, err
    mixed = tmp_path / "mixed.csv"
    mixed.write_text("image,point,col,row,sigma_px\n" + "".join(
        f"{t[5]},{chk},{t[3]},{t[4]},{'' if q != 1 else repr(3 * held)}\n" for q, t in enumerate(own)))  # fmt: skip
    err = _refused(work, ["--points", str(pts), "--observations", str(mixed), "--image-sigma", repr(held / 2)], capsys)  # fmt: skip
    assert f"{mixed}, line 3:" in err and f"sigma_px {3 * held:.6g} where" in err, err
    assert f"{mixed}, line 2:" not in err and f"sigma_px {held / 2:.6g}" not in err, err
    capsys.readouterr()
    assert main(["update", str(work), "--points", str(pts), "--observations", str(nosig),
                 "--image-sigma", repr(held / 2), "--no-plots"]) == 0, capsys.readouterr().err  # fmt: skip
    assert json.loads((work / "report.json").read_text())["update"]["new_gcps"] == [chk]


def test_image_names_with_a_folder_prefix_match_as_adjust_frame_matches_them(adjusted, tmp_path, capsys, caplog) -> None:  # fmt: skip
    """Review 9: `adjust frame` matches `images/IMG.jpg` to the model's `IMG.jpg` (one path ending
    with the other); `blockgraph update` refused such marks as images not in the block."""
    import logging

    out, _d, pts, marks = adjusted
    work = tmp_path / "w"
    shutil.copytree(out, work)
    plain = _obs(tmp_path / "plain.csv", [(i, "brand_new", c, r) for i, c, r in marks])
    prefixed = _obs(
        tmp_path / "prefixed.csv", [(f"images/{i}", "brand_new", c, r) for i, c, r in marks]
    )
    with caplog.at_level(logging.WARNING, logger="blockgraph"):
        assert main(["update", str(work), "--points", str(pts), "--observations", str(prefixed), "--no-plots"]) == 0  # fmt: skip
    assert any("by file name only" in r.getMessage() for r in caplog.records)
    ref = tmp_path / "ref"
    shutil.copytree(out, ref)
    assert main(["update", str(ref), "--points", str(pts), "--observations", str(plain), "--no-plots"]) == 0  # fmt: skip
    a, b = (json.loads((x / "report.json").read_text()) for x in (work, ref))
    assert (
        a["gcps"]["count"] == b["gcps"]["count"]
        and a["gcps"]["n_observations"] == b["gcps"]["n_observations"]
    )
