"""`blockgraph update DIR --points --observations` continues a saved satellite adjustment."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from blockgraph.analysis.satellite import (
    SatelliteOptions,
    adjust_satellite,
    write_satellite_outputs,
)
from blockgraph.cli import update as update_cli
from blockgraph.factors.robust import RobustLoss
from blockgraph.graphs.satellite_block import SatelliteBlock
from blockgraph.io import read_rpc
from blockgraph.io.tables import read_observations_csv, read_points_csv
from blockgraph.simulation.writers import write_satellite_block
from blockgraph.solvers.incremental import SESSION_FILE, save_session


def _split_files(d: Path, held_out: set[str]) -> None:
    """Move the rows of ``held_out`` points out of points.csv/obs.csv into new_*.csv."""
    for name, col in (("points.csv", 0), ("obs.csv", 1)):
        lines = (d / name).read_text().splitlines()
        keep = [lines[0]] + [ln for ln in lines[1:] if ln.split(",")[col] not in held_out]
        new = [lines[0]] + [ln for ln in lines[1:] if ln.split(",")[col] in held_out]
        (d / name).write_text("\n".join(keep) + "\n")
        (d / f"new_{name}").write_text("\n".join(new) + "\n")


def _block(d: Path) -> SatelliteBlock:
    models = tuple(read_rpc(p) for p in sorted(d.glob("*_RPC.TXT")))
    return SatelliteBlock(
        models, read_points_csv(d / "points.csv"), read_observations_csv(d / "obs.csv")
    )


def test_update_moves_report_to_history_and_matches_batch(small_sim, tmp_path: Path) -> None:
    d = write_satellite_block(small_sim, tmp_path / "sim", dem=False)
    gcps = [
        p for p, r in zip(small_sim.points.ids, small_sim.points.roles, strict=True) if r == "gcp"
    ]
    held = set(gcps[-3:])
    _split_files(d, held)
    opts = SatelliteOptions(robust=RobustLoss.HUBER)
    out = tmp_path / "out"
    adj = adjust_satellite(_block(d), opts)
    write_satellite_outputs(adj, out, plots=False)
    save_session(adj, out)  # the one call `adjust satellite --out` adds (see the lead's wiring)
    assert (out / SESSION_FILE).is_file()
    before = json.loads((out / "report.json").read_text())

    ap = argparse.ArgumentParser()
    update_cli.register(ap.add_subparsers())
    args = ap.parse_args(["update", str(out), "--points", str(d / "new_points.csv"),
                          "--observations", str(d / "new_obs.csv"), "--no-plots"])  # fmt: skip
    assert args.func(args) == 0
    hist = sorted((out / "history").glob("report_*.json"))
    assert len(hist) == 1 and json.loads(hist[0].read_text()) == before
    rep = json.loads((out / "report.json").read_text())
    assert rep["timing"]["update_s"] > 0 and rep["timing"]["solve_s"] == before["timing"]["solve_s"]
    # the update is part of the update run's own total (seconds, not ms or a clock reading)
    assert rep["timing"]["update_s"] < rep["timing"]["total_s"]
    assert rep["gcps"]["count"] == before["gcps"]["count"] + 3
    assert sorted(rep["update"]["new_gcps"]) == sorted(held)

    # the batch adjustment of the complete block gives the same biases and check RMSE
    for name in ("points.csv", "obs.csv"):
        body = (d / f"new_{name}").read_text().splitlines()[1:]
        (d / name).write_text((d / name).read_text() + "\n".join(body) + "\n")
    full = adjust_satellite(_block(d), opts, write_back_rpcs=False)
    for name, img in rep["images"].items():
        est = full.result.image_bias(name)
        got = np.array([img["parameters_px"][n] for n in est.names])
        np.testing.assert_allclose(got, est.values, atol=2e-3)
    assert abs(rep["checkpoints"]["rmse_px"] - full.checkpoints.rmse_px) < 1e-3

    # and updated again with the same rows: nothing changes (before: a second history entry
    # and rewritten outputs, the biases moved by the session's polish)
    after = (out / "report.json").read_text()
    args = ap.parse_args(["update", str(out), "--points", str(d / "new_points.csv"), "--no-plots"])
    assert args.func(args) == 0
    assert len(list((out / "history").glob("report_*.json"))) == 1
    assert (out / "report.json").read_text() == after
