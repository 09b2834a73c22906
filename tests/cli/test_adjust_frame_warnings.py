"""`blockgraph adjust frame` says when the robust loss rejected every GCP (the solution then rests
on the GPS alone) — before: exit 0 and no word, on the real Berlin block with a GCP 92 m off."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from blockgraph.cli.adjust_frame import rejected_gcps
from blockgraph.cli.main import main


def _report(flagged: list[str]) -> dict[str, Any]:
    cps = [{"point": "g1", "role": "gcp", "dE_m": 3.0, "dN_m": 4.0}, {"point": "g2", "role": "gcp", "dE_m": None, "dN_m": None},
           {"point": "c1", "role": "check", "dE_m": 90.0, "dN_m": 0.0}]  # fmt: skip
    return {
        "control_points": cps,
        "outliers": [{"point": p, "kind": "gcp", "image": None} for p in flagged],
    }


def test_every_gcp_rejected_is_named_with_the_worst_residual() -> None:
    msg = rejected_gcps(_report(["g1", "g2"]))
    assert (
        msg is not None
        and "rejected every GCP (2: g1, g2)" in msg
        and "g1 is 5 m from its survey" in msg
    )
    assert rejected_gcps(_report(["g1"])) is None  # one GCP kept: no warning
    assert rejected_gcps({"control_points": [], "outliers": []}) is None  # no GCPs at all


def test_real_berlin_block_with_both_gcps_rejected_is_warned_about(shared_data: Path, tmp_path: Path, capsys) -> None:  # fmt: skip
    b = shared_data / "opensfm_berlin"
    argv = ["adjust", "frame", "--opensfm", str(b / "reconstruction_example.json"), "--tracks", str(b / "tracks_example.csv"),
            "--gps", "opensfm", "--gcps", str(b / "ground_control_points.json"), "--gps-sigma-v", "30", "--no-plots",
            "--out", str(tmp_path / "o")]  # fmt: skip
    assert main(argv) == 0
    err = capsys.readouterr().err
    assert (
        "warning: the robust loss rejected every GCP (2: 0, 3)" in err
        and "rests on the GPS alone" in err
    )
    assert "stopped at its iteration limit" in err  # measured: 300 iterations, max_iterations
