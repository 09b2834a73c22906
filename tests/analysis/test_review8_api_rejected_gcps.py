"""Review 8: a satellite GCP the robust loss took no control from (its survey a blunder, or its
only mark 4.5 km off) is named in a warning, in report.json and on the console; before, the
console said "GCPs (13): 969.358 px" and report.json ``warnings`` was empty."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from blockgraph.analysis.satellite import RejectedGcps, rejected_gcps
from blockgraph.cli.main import main
from blockgraph.simulation.satellite import ObservationSpec, Zy3BlockSpec, simulate_zy3_block
from blockgraph.simulation.writers import write_satellite_block


@pytest.fixture(scope="module")
def sim_dir(tmp_path_factory) -> Path:
    spec = Zy3BlockSpec(
        scenes_per_pass=(2,), observations=ObservationSpec(n_gcp=12, n_check=20, n_tie=300)
    )
    return write_satellite_block(simulate_zy3_block(spec, seed=3), tmp_path_factory.mktemp("sim"))


def _run(sim_dir: Path, tmp_path: Path, points: str, obs: str) -> tuple[int, dict, str]:
    (tmp_path / "points.csv").write_text(points)
    (tmp_path / "obs.csv").write_text(obs)
    out = tmp_path / "out"
    rc = main(["adjust", "satellite", "--rpc", *map(str, sorted(sim_dir.glob("*_RPC.TXT"))),
               "--points", str(tmp_path / "points.csv"), "--observations", str(tmp_path / "obs.csv"),
               "--out", str(out), "--quiet", "--no-plots"])  # fmt: skip
    return rc, json.loads((out / "report.json").read_text()), out.name


def test_a_gcp_whose_only_mark_is_far_off_is_named(sim_dir: Path, tmp_path: Path, capsys) -> None:
    points = (sim_dir / "points.csv").read_text() + "newgcp,gcp,110.1,35.2,700,,\n"
    obs = (sim_dir / "obs.csv").read_text() + "zy3_p0_fwd_s00,newgcp,2000,3000,0.3\n"
    rc, report, _ = _run(sim_dir, tmp_path, points, obs)
    assert rc == 0
    printed = capsys.readouterr().out
    line = next(ln for ln in printed.splitlines() if ln.startswith("GCPs (13)"))
    assert "1 rejected by the robust loss (newgcp" in line
    assert report["gcps"]["rejected"] == ["newgcp"]
    assert (
        report["gcps"]["rejected_marks"] == ["newgcp"] and report["gcps"]["rejected_survey"] == []
    )
    assert report["gcps"]["count"] == 13  # the existing key keeps its definition
    assert any("newgcp" in w and "every image mark" in w for w in report["warnings"])


def test_a_gcp_whose_survey_is_a_blunder_is_named(sim_dir: Path, tmp_path: Path, capsys) -> None:
    lines = (sim_dir / "points.csv").read_text().splitlines()
    k = next(i for i, ln in enumerate(lines) if ",gcp," in ln)
    f = lines[k].split(",")
    f[2] = repr(float(f[2]) + 40.0 / (111_320.0 * float(np.cos(np.radians(float(f[3]))))))
    lines[k] = ",".join(f)
    rc, report, _ = _run(
        sim_dir, tmp_path, "\n".join(lines) + "\n", (sim_dir / "obs.csv").read_text()
    )
    assert rc == 0
    assert report["gcps"]["rejected_survey"] == [f[0]] and report["gcps"]["rejected"] == [f[0]]
    assert any(f[0] in w and "survey (ground prior)" in w for w in report["warnings"])
    assert f"1 rejected by the robust loss ({f[0]}" in capsys.readouterr().out


def test_a_clean_block_says_none_were_rejected(sim_dir: Path, tmp_path: Path, capsys) -> None:
    rc, report, _ = _run(sim_dir, tmp_path, (sim_dir / "points.csv").read_text(),
                         (sim_dir / "obs.csv").read_text())  # fmt: skip
    assert rc == 0
    assert report["gcps"]["rejected"] == [] and report["warnings"] == []
    assert "; 0 rejected by the robust loss" in capsys.readouterr().out


class _Solution:
    def __init__(self, weights: list[float], gcp_weights: list[float]) -> None:
        self.weights = np.array(weights)
        self.gcp_weights = np.array(gcp_weights)


def test_rejected_gcps_needs_every_mark_rejected() -> None:
    sol = _Solution([0.0, 1.0, 0.0, 0.0, 1.0], [1.0, 1.0, 0.0])
    got = rejected_gcps(sol, ["a", "a", "b", "b", "t"], ["a", "b", "c"])  # type: ignore[arg-type]
    assert got == RejectedGcps(survey=("c",), marks=("b",))
    assert got.ids == ("b", "c")
    assert len(got.warnings("tukey")) == 2 and RejectedGcps().warnings("tukey") == []
