"""`blockgraph update` on a UAV session keeps the report sections it does not recompute and says
when its result is clearly worse than the session's (review 8, defect 4).

Measured before, on the real ODM COPR kite block (GCP-only, nearly collinear GCPs, gcp04 a check
point) updated with the full gcp_list (gcp04 made a GCP): the update fell back to a batch re-solve
that stopped at max_iterations, outliers 27 -> 361, tie RMSE 0.573 -> 0.671 px, GCP RMSE 283 ->
659 px, no word beyond the iteration limit, and report.json lost its ``matching`` section."""

from __future__ import annotations

import json
import pickle
import shutil
from pathlib import Path

import pytest

from blockgraph.cli.main import main
from blockgraph.cli.update_common import worse_than_session
from blockgraph.graphs.observations import PointRole
from tests.cli.uav_session import adjusted_uav_session, rtk_points_csv


def test_worse_than_session_thresholds() -> None:
    prev = {"tie_points": {"rmse_px": 0.573}, "outliers": [{}] * 27}
    same = {"tie_points": {"rmse_px": 0.60}, "outliers": [{}] * 40, "termination": "converged"}
    assert worse_than_session(prev, same) is None  # +5 %, x1.5: within what new control does
    bad = {"tie_points": {"rmse_px": 0.671}, "outliers": [{}] * 361, "termination": "max_iterations",
           "iterations": 208, "update": {"fallback": {"to": "batch"}}}  # fmt: skip
    msg = worse_than_session(prev, bad)
    assert msg is not None
    assert "tie-point RMSE 0.573 -> 0.671 px (+17 %)" in msg and "outliers 27 -> 361" in msg
    assert "the batch re-solve that replaced the update stopped at its iteration limit (208" in msg
    assert worse_than_session({}, bad) is None  # nothing to compare with
    assert worse_than_session({"outliers": []}, {"outliers": [{}] * 3}) is None  # 0 -> 3: a few


def test_a_good_update_keeps_the_sections_and_does_not_warn(tmp_path: Path, capsys) -> None:
    """The simulated session, 3 check points made RTK GCPs at their true coordinates: the update
    follows (no fallback), check points get no worse against the truth, nothing is warned."""
    sim, _, out = adjusted_uav_session(tmp_path)
    first = json.loads((out / "report.json").read_text())
    checks = [str(p) for p, r in zip(sim.points.ids, sim.points.roles, strict=True) if str(r) == PointRole.CHECK.value]  # fmt: skip
    capsys.readouterr()
    assert main(["update", str(out), "--points", str(rtk_points_csv(tmp_path / "n.csv", sim, checks[:3])), "--no-plots"]) == 0  # fmt: skip
    err = capsys.readouterr().err
    second = json.loads((out / "report.json").read_text())
    assert "clearly worse" not in err and "worse_than_session" not in second["update"]
    assert second["georeferencing"] == first["georeferencing"]
    assert isinstance(second["warnings"], list)
    assert not [w for w in second["warnings"] if "clearly worse" in w or "iteration limit" in w]
    assert second["checkpoints"]["rmse_plane_m"] <= first["checkpoints"]["rmse_plane_m"] * 1.2


@pytest.fixture(scope="module")
def copr_session(shared_data: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """The COPR kite block adjusted as in the review: --images, GCPs at 3 m / 50 m, gcp04 a check."""
    d = shared_data / "odm_copr_kap"
    out = tmp_path_factory.mktemp("copr") / "copr"
    assert main(["adjust", "frame", "--images", str(d / "images"), "--gcps", str(d / "gcp_list.txt"),
                 "--check-names", "gcp04", "--gcp-sigma-h", "3", "--gcp-sigma-v", "50", "--no-plots",
                 "--out", str(out)]) == 0  # fmt: skip
    return d, out


def test_copr_update_keeps_matching_and_says_it_is_worse(copr_session, tmp_path: Path, capsys) -> None:  # fmt: skip
    d, session = copr_session
    out = tmp_path / "copr"
    shutil.copytree(session, out)
    first = json.loads((out / "report.json").read_text())
    assert "matching" in first
    capsys.readouterr()
    assert main(["update", str(out), "--gcps", str(d / "gcp_list.txt"), "--no-plots"]) == 0
    err = capsys.readouterr().err
    second = json.loads((out / "report.json").read_text())
    assert second["matching"] == first["matching"]
    assert second["georeferencing"] == first["georeferencing"]
    assert set(first) - set(second) == set()  # no section of the adjust run lost
    # measured: tie RMSE 0.573 -> 0.671 px, outliers 27 -> 361, the batch re-solve at its limit
    assert second["tie_points"]["rmse_px"] > 1.1 * first["tie_points"]["rmse_px"]
    assert len(second["outliers"]) > 2 * len(first["outliers"])
    msg = second["update"]["worse_than_session"]
    assert "clearly worse than the session's" in msg and f"warning: {msg}" in err
    assert msg in second["warnings"]
    if second["termination"] == "max_iterations":
        assert any("stopped at its iteration limit" in w for w in second["warnings"])
    assert any("re-solving the grown block in batch" in w or "batch re-solve" in w for w in second["warnings"])  # fmt: skip
    # the adjust run's georeferencing warnings (its Helmert stands) are kept
    for w in first["georeferencing"]["warnings"]:
        assert w in second["warnings"]


def test_copr_update_of_a_session_saved_without_matching_keeps_the_reports(copr_session, tmp_path: Path) -> None:  # fmt: skip
    """A session written before it carried ``matching``: the section comes from the report the
    update replaces."""
    d, session = copr_session
    out = tmp_path / "copr"
    shutil.copytree(session, out)
    pkl = out / "frame_session.pkl"
    with pkl.open("rb") as fh:
        state = pickle.load(fh)
    state.pop("matching", None)
    with pkl.open("wb") as fh:
        pickle.dump(state, fh)
    first = json.loads((out / "report.json").read_text())
    assert main(["update", str(out), "--gcps", str(d / "gcp_list.txt"), "--no-plots"]) == 0
    second = json.loads((out / "report.json").read_text())
    assert second["matching"] == first["matching"]
    with pkl.open("rb") as fh:  # and the rewritten session carries it on
        assert pickle.load(fh)["matching"] == first["matching"]
