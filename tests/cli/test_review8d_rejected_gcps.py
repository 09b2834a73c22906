"""`blockgraph adjust frame` names every GCP the robust loss rejected (review 8d, D), as the
satellite and pushbroom paths do (``RejectedGcps.warnings``); before, only a majority of rejected
GCPs was warned about: one GCP of four with a 10 m blunder went unsaid (exit 0, ``outliers``
only). The console line says how many GCPs were rejected. And (F) the alias
``adjust_frame.unconverged_warning`` of ``block_run.unconverged_message`` is gone."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from blockgraph.analysis.frame_report import rejected_gcp_names, rejected_gcps, rejected_gcps_named
from blockgraph.cli.main import main
from tests.cli.uav_session import uav_block_files


def _report(flagged: list[str], no_marks: tuple[str, ...] = ()) -> dict[str, Any]:
    cps = [{"point": f"g{q}", "role": "gcp", "dE_m": 3.0 * q, "dN_m": 4.0 * q, "n_rays": 0 if f"g{q}" in no_marks else 3}
           for q in range(1, 5)] + [{"point": "c1", "role": "check", "dE_m": 90.0, "dN_m": 0.0, "n_rays": 0}]  # fmt: skip
    return {"control_points": cps, "outliers": [{"point": p, "kind": "gcp", "image": None} for p in flagged]}  # fmt: skip


def test_every_rejected_gcp_is_named_not_only_a_majority() -> None:
    one = _report(["g2"])
    assert rejected_gcps(one) is None  # the majority warning (unchanged)
    msg = rejected_gcps_named(one)
    assert msg is not None and "rejected 1 of 4 GCP(s): g2 (survey, 10 m in plane" in msg, msg
    two = _report(["g1"], no_marks=("g3",))
    assert rejected_gcp_names(two) == ["g1", "g3"]  # a check point without marks is not a GCP
    msg = rejected_gcps_named(two)
    assert msg is not None and "2 of 4 GCP(s): g1 (survey, 5 m" in msg and "g3 (every mark)" in msg, msg  # fmt: skip
    assert rejected_gcps_named(_report([])) is None
    assert rejected_gcps_named({"control_points": [], "outliers": []}) is None
    most = _report(["g1", "g2", "g3"])
    assert rejected_gcps(most) is not None and "3 of 4 GCP(s): g1" in (rejected_gcps_named(most) or "")  # fmt: skip


@pytest.fixture(scope="module")
def uav_inputs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The simulated block of tests/cli/test_frame_review8_control_crs.py, as files."""
    return uav_block_files(tmp_path_factory.mktemp("uav") / "in")[1]


def test_one_gcp_blunder_of_four_is_named_on_the_console_and_in_the_report(uav_inputs: Path, tmp_path: Path, capsys) -> None:  # fmt: skip
    lines = (uav_inputs / "gcp_list.txt").read_text().splitlines()
    name = lines[1].split()[6]
    rows = [lines[0]]
    for ln in lines[1:]:
        t = ln.split()
        if t[6] == name:
            t[0] = repr(float(t[0]) + 10.0)  # 10 m east: a blunder of one survey
        rows.append("\t".join(t))
    gcps = tmp_path / "gcp_list.txt"
    gcps.write_text("\n".join(rows) + "\n")
    out = tmp_path / "o"
    argv = ["adjust", "frame", "--colmap", str(uav_inputs / "colmap"), "--gps", str(uav_inputs / "gps.csv"),
            "--gcps", str(gcps), "--checks", str(uav_inputs / "check_list.txt"), "--out", str(out), "--no-plots"]  # fmt: skip
    assert main(argv) == 0
    cap = capsys.readouterr()
    assert "GCPs: 4 pts rmse plane" in cap.out and ", 1 rejected; outliers:" in cap.out, cap.out
    said = f"the robust loss rejected 1 of 4 GCP(s): {name} (survey, "
    assert f"warning: {said}" in cap.err, cap.err
    rep = json.loads((out / "report.json").read_text())
    assert [w for w in rep["warnings"] if w.startswith(said)], rep["warnings"]
    assert rep["gcps"]["rejected"] == [name]
    assert not [w for w in rep["warnings"] if "the solution rests on" in w]  # not a majority


def test_the_unconverged_warning_alias_is_gone() -> None:
    import blockgraph.cli.adjust_frame as af

    assert not hasattr(af, "unconverged_warning") and "unconverged_warning" not in af.__all__
