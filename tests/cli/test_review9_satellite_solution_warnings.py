"""`adjust satellite` says when its solution cannot be judged or made the check points much worse
(review 9, defect 1): the real IKONOS pan table (4 GCPs, 2 check points, affine) went from 14.6 px
to 30.7 px at the check points with redundancy 0 and no sigma0, exit 0, and only the GCP the robust
loss rejected was warned about. Now both are warnings, logged and in report.json; a sound solve
warns of neither."""

from __future__ import annotations

import json
import logging
from pathlib import Path

import pytest

from blockgraph.cli.main import main
from tests.satellite_files import one_scene_block_files

IMAGE = "zy3_p0_fwd_s00"


@pytest.fixture(scope="module")
def scene(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return one_scene_block_files(tmp_path_factory.mktemp("one"))


def _inputs(scene: Path, folder: Path, gcps: set[str], blunder_px: float) -> list[str]:
    """One image's check points and ``gcps``, the first of them with its mark moved by
    ``blunder_px`` columns; the argument list of `adjust satellite` on them."""
    folder.mkdir()
    rows = (scene / "points.csv").read_text().splitlines()
    keep = [rows[0]] + [
        r for r in rows[1:] if r.split(",")[1] == "check" or r.split(",")[0] in gcps
    ]
    (folder / "points.csv").write_text("\n".join(keep) + "\n")
    ids = {r.split(",")[0] for r in keep[1:]}
    obs = (scene / "obs.csv").read_text().splitlines()
    out = [obs[0]]
    for r in obs[1:]:
        f = r.split(",")
        if f[0] == IMAGE and f[1] in ids:
            if f[1] == min(gcps):
                f[2] = repr(float(f[2]) + blunder_px)
            out.append(",".join(f))
    (folder / "obs.csv").write_text("\n".join(out) + "\n")
    return ["adjust", "satellite", "--rpc", str(scene / f"{IMAGE}_RPC.TXT"), "--points", str(folder / "points.csv"),
            "--observations", str(folder / "obs.csv"), "--quiet", "--no-plots", "--robust", "none"]  # fmt: skip


def _run(argv: list[str], out: Path, caplog: pytest.LogCaptureFixture) -> tuple[dict, list[str]]:
    caplog.clear()
    with caplog.at_level(logging.WARNING):
        assert main([*argv, "--out", str(out)]) == 0
    logged = [r.getMessage() for r in caplog.records if r.levelno >= logging.WARNING]
    return json.loads((out / "report.json").read_text()), logged


def test_zero_redundancy_and_worse_check_points_are_warned(scene: Path, tmp_path: Path, caplog) -> None:  # fmt: skip
    # three GCPs fix an affine exactly (redundancy 0); one of them 160 px off: checks ~20 -> ~130 px
    argv = _inputs(scene, tmp_path / "in", {"gcp_0000", "gcp_0002", "gcp_0004"}, 160.0)
    rep, logged = _run(argv, tmp_path / "o", caplog)
    assert rep["redundancy"] == 0 and rep["sigma0"] is None
    before, after = rep["checkpoints_before_adjustment"]["rmse_px"], rep["checkpoints"]["rmse_px"]
    assert after > 2 * before + 1, (before, after)
    none = [w for w in rep["warnings"] if w.startswith("the solve has no redundancy")]
    worse = [w for w in rep["warnings"] if w.startswith("the check points got much worse")]
    assert len(none) == 1 and "there is no sigma0" in none[0] and "--bias shift-drift or shift" in none[0]  # fmt: skip
    assert len(worse) == 1 and f"{before:.2f} px RMS through the unadjusted RPCs, {after:.2f} px after" in worse[0]  # fmt: skip
    assert none[0] in logged and worse[0] in logged  # the console says them too


def test_a_redundant_solve_that_makes_the_checks_worse_is_warned(scene: Path, tmp_path: Path, caplog) -> None:  # fmt: skip
    # a shift from two GCPs, one 120 px off: redundancy 2, the shift 60 px off
    argv = _inputs(scene, tmp_path / "in", {"gcp_0000", "gcp_0002"}, 120.0)
    rep, _ = _run([*argv, "--bias", "shift"], tmp_path / "o", caplog)
    assert rep["redundancy"] > 0
    assert not [w for w in rep["warnings"] if w.startswith("the solve has no redundancy")]
    assert [w for w in rep["warnings"] if w.startswith("the check points got much worse")], rep["warnings"]  # fmt: skip


def test_a_sound_solve_warns_of_neither(scene: Path, tmp_path: Path, caplog) -> None:
    argv = _inputs(scene, tmp_path / "in", {"gcp_0000", "gcp_0002", "gcp_0004", "gcp_0006"}, 0.0)
    rep, logged = _run(argv, tmp_path / "o", caplog)
    assert rep["redundancy"] > 0
    assert rep["checkpoints"]["rmse_px"] < rep["checkpoints_before_adjustment"]["rmse_px"]
    assert rep["warnings"] == [] and logged == []


def test_the_reviewers_ikonos_case(shared_data: Path, tmp_path: Path, caplog) -> None:
    """The real IKONOS pan table with GCP_IK14 and GCP_IK2 as check points (the review's split)."""
    d = shared_data / "gcp_tables_ikonos_spot6"
    rows = [r.split(",") for r in (d / "GCP_IKONOS_pan1.csv").read_text().splitlines()[1:] if r.strip()]  # fmt: skip
    checks = {"GCP_IK14", "GCP_IK2"}
    (tmp_path / "points.csv").write_text("id,role,lon_deg,lat_deg,h_m\n" + "".join(
        f"{r[5]},{'check' if r[5] in checks else 'gcp'},{r[2]},{r[3]},{r[4]}\n" for r in rows))  # fmt: skip
    (tmp_path / "obs.csv").write_text("image,point,col,row\n" + "".join(
        f"RPC_IKONOS_pan1,{r[5]},{r[1]},{r[0]}\n" for r in rows))  # fmt: skip
    argv = ["adjust", "satellite", "--rpc", str(d / "RPC_IKONOS_pan1.txt"), "--points", str(tmp_path / "points.csv"),
            "--observations", str(tmp_path / "obs.csv"), "--quiet", "--no-plots"]  # fmt: skip
    rep, logged = _run(argv, tmp_path / "o", caplog)
    assert rep["redundancy"] == 0 and rep["checkpoints"]["rmse_px"] > 30.0
    said = [w for w in rep["warnings"] if w.startswith(("the solve has no redundancy", "the check points got much worse"))]  # fmt: skip
    assert len(said) == 2 and all(w in logged for w in said), rep["warnings"]
