"""``blockgraph update`` on a UAV session: a gcp row of an existing GCP with other coordinates or
sigmas corrects it (its prior is replaced, report.json ``update.corrected_gcps``), a row equal to
the session's changes nothing, and a role change the session cannot apply is refused by name with
the folder left as it was."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from blockgraph.cli.main import main
from blockgraph.graphs.observations import PointRole
from blockgraph.solvers.frame_session import load_frame_session_state
from tests.cli.uav_session import adjusted_uav_session, folder_digest


@pytest.fixture(scope="module")
def adjusted(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("uav_corr")
    sim, d, out = adjusted_uav_session(tmp)
    return sim, d, out


def _copy(out: Path, dst: Path) -> Path:
    shutil.copytree(out, dst)
    return dst


def _row(block, name: str, role: str, d_enu=(0.0, 0.0, 0.0), sigmas: tuple[float, float] | None = None) -> str:  # fmt: skip
    j = block.point_names.index(name)
    lon, lat, h = (float(np.asarray(v).reshape(-1)[0]) for v in block.frame.geodetic_from_enu(block.control_enu[j : j + 1] + np.asarray(d_enu)))  # fmt: skip
    row = f"{name},{role},{lon!r},{lat!r},{h!r}"
    return row + (f",{sigmas[0]!r},{sigmas[1]!r}" if sigmas else ",,")


def _points(path: Path, *rows: str) -> Path:
    path.write_text("id,role,lon_deg,lat_deg,h_m,sigma_xy_m,sigma_h_m\n" + "\n".join(rows) + "\n")
    return path


def _names(block, role: PointRole) -> list[str]:
    return [n for n, r in zip(block.point_names, block.point_roles, strict=True) if r is role]


def test_moved_gcp_replaces_its_prior(adjusted, tmp_path, capsys) -> None:
    _sim, _d, out = adjusted
    work = _copy(out, tmp_path / "w")
    block = load_frame_session_state(work)[0].block
    g = _names(block, PointRole.GCP)[0]
    j = block.point_names.index(g)
    move = np.array([0.06, -0.04, 0.08])
    pts = _points(tmp_path / "moved.csv", _row(block, g, "gcp", move))
    assert main(["update", str(work), "--points", str(pts), "--no-plots"]) == 0
    assert "nothing to update" not in capsys.readouterr().out
    rep = json.loads((work / "report.json").read_text())["update"]
    assert rep["corrected_gcps"] == [g] and rep["new_gcps"] == [] and rep["already_gcps"] == []
    assert len(rep["steps"]) == 1 and rep["steps"][0]["converged"]
    saved = load_frame_session_state(work)[0]
    np.testing.assert_allclose(saved.block.control_enu[j], block.control_enu[j] + move, atol=1e-6)
    assert sum(r is PointRole.GCP for r in saved.block.point_roles) == len(_names(block, PointRole.GCP))  # fmt: skip
    # what the batch solves with the corrected survey (to the batch LM's own tolerance)
    from blockgraph.solvers.frame_adjust import adjust_frame_block

    ref = adjust_frame_block(saved.block, saved.options)
    assert np.max(np.abs(saved.centre_enu - ref.centre_enu)) < 2e-3
    assert np.linalg.norm(saved.points_enu[j] - ref.points_enu[j]) < 2e-3
    old = load_frame_session_state(out)[0]
    assert np.linalg.norm(saved.points_enu[j] - old.points_enu[j]) > 5e-3  # the prior moved it


def test_other_sigmas_correct_a_gcp_and_equal_rows_change_nothing(adjusted, tmp_path) -> None:
    _sim, _d, out = adjusted
    work = _copy(out, tmp_path / "w")
    block = load_frame_session_state(work)[0].block
    g0, g1 = _names(block, PointRole.GCP)[:2]
    c0 = _names(block, PointRole.CHECK)[0]
    j0 = block.point_names.index(g0)
    s0 = (float(block.control_sigma_h_m[j0]), float(block.control_sigma_v_m[j0]))
    # equal rows: a GCP without sigmas (the session's defaults), a check point as it is
    same = _points(tmp_path / "same.csv", _row(block, g0, "gcp", sigmas=s0), _row(block, g1, "gcp"),
                   _row(block, c0, "check"))  # fmt: skip
    before = (work / "report.json").read_text()
    assert main(["update", str(work), "--points", str(same), "--no-plots"]) == 0
    assert (work / "report.json").read_text() == before  # nothing to update: nothing rewritten
    assert not (work / "history").exists()
    tight = _points(tmp_path / "tight.csv", _row(block, g0, "gcp", sigmas=(0.005, 0.01)))
    assert main(["update", str(work), "--points", str(tight), "--no-plots"]) == 0
    rep = json.loads((work / "report.json").read_text())["update"]
    assert rep["corrected_gcps"] == [g0] and rep["already_gcps"] == [] and len(rep["steps"]) == 1
    assert rep["n_updates"] == 1
    b = load_frame_session_state(work)[0].block
    assert (b.control_sigma_h_m[j0], b.control_sigma_v_m[j0]) == (0.005, 0.01)
    np.testing.assert_allclose(b.control_enu[j0], block.control_enu[j0], atol=1e-6)
    tighter = _points(tmp_path / "tighter.csv", _row(block, g0, "gcp", sigmas=(0.004, 0.008)))
    assert main(["update", str(work), "--points", str(tighter), "--no-plots"]) == 0
    # cumulative over the folder's updates (before: always 1, a fresh session's history)
    assert json.loads((work / "report.json").read_text())["update"]["n_updates"] == 2


def test_odm_list_with_a_moved_gcp_corrects_it(adjusted, tmp_path) -> None:
    """``--gcps``: the session's own gcp_list with one GCP's map coordinates moved 10 cm east:
    that GCP is corrected (its marks are the session's: nothing to add), the others are as they
    were."""
    _sim, d, out = adjusted
    work = _copy(out, tmp_path / "w")
    lines = (d / "gcp_list.txt").read_text().splitlines()
    g = lines[1].split()[6]
    rows = [lines[0]]
    for ln in lines[1:]:
        t = ln.split()
        if t[6] == g:
            t[0] = repr(float(t[0]) + 0.1)
        rows.append("\t".join(t))
    (tmp_path / "gcp_list.txt").write_text("\n".join(rows) + "\n")
    assert main(["update", str(work), "--gcps", str(tmp_path / "gcp_list.txt"), "--no-plots"]) == 0
    rep = json.loads((work / "report.json").read_text())["update"]
    assert rep["corrected_gcps"] == [g] and rep["new_gcps"] == [] and g not in rep["already_gcps"]
    assert len(rep["already_gcps"]) == len({ln.split()[6] for ln in lines[1:]}) - 1


@pytest.mark.parametrize(
    ("kind", "role", "said"),
    [
        ("gcp", "check", "gcp -> check"),
        ("gcp", "tie", "gcp -> tie"),
        ("check", "tie", "check -> tie"),
        ("tie", "check", "tie -> check"),
        ("new", "check", "a new check point"),
        ("moved_check", "check", "from the session's coordinates"),
    ],
)
def test_role_changes_the_session_cannot_apply_are_refused(adjusted, tmp_path, capsys, kind, role, said) -> None:  # fmt: skip
    _sim, _d, out = adjusted
    work = _copy(out, tmp_path / "w")
    block = load_frame_session_state(work)[0].block
    if kind == "new":
        name, row = "brand_new_check", "brand_new_check,check,8.5495,47.3701,395.0,,"
    elif kind == "tie":
        name = _names(block, PointRole.TIE)[0]
        row = f"{name},{role},8.5495,47.3701,395.0,,"
    else:
        name = _names(block, PointRole.CHECK if kind != "gcp" else PointRole.GCP)[0]
        row = _row(block, name, role, (0.3, 0.0, 0.0) if kind == "moved_check" else (0.0, 0.0, 0.0))
    before = folder_digest(work)
    pts = _points(tmp_path / "bad.csv", row)
    capsys.readouterr()
    assert main(["update", str(work), "--points", str(pts), "--no-plots"]) == 2
    err = capsys.readouterr().err
    assert repr(name) in err and said in err and "role gcp" in err and "Traceback" not in err
    assert "bad.csv" in err  # the file the rows came from (before: "--points")
    assert folder_digest(work) == before


def test_a_failing_fallback_batch_is_not_solved_twice(adjusted, tmp_path, capsys, monkeypatch) -> None:  # fmt: skip
    """Found in review: when the session's own batch re-solve of the grown block was undetermined
    too, `update` solved the same block again (2 × the batch) and lost the incremental reason."""
    import blockgraph.solvers.frame_adjust as fa
    from blockgraph.errors import UnderconstrainedError
    from blockgraph.solvers.frame_session import FrameSession

    _sim, _d, out = adjusted
    work = _copy(out, tmp_path / "w")
    block = load_frame_session_state(work)[0].block
    c0 = _names(block, PointRole.CHECK)[0]
    calls = []

    def batch(*a, **k):
        calls.append(1)
        raise UnderconstrainedError("the batch rejected the datum (test)", ["datum.translation"])

    def lost(self):
        raise UnderconstrainedError("FrameSession: the update rejected the datum (test)", [])

    monkeypatch.setattr(fa, "adjust_frame_block", batch)
    monkeypatch.setattr(FrameSession, "check_datum", lost)
    before = folder_digest(work)
    pts = _points(tmp_path / "p.csv", _row(block, c0, "gcp", sigmas=(0.02, 0.05)))
    assert main(["update", str(work), "--points", str(pts), "--no-plots"]) == 2
    err = capsys.readouterr().err
    assert calls == [1]
    assert "the update is not applied" in err and "the update rejected the datum (test)" in err
    assert "the batch rejected the datum (test)" in err and folder_digest(work) == before
