"""``adjust satellite --out DIR`` leaves a session that ``blockgraph update DIR`` continues."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from blockgraph.cli.main import main
from blockgraph.simulation.satellite import ObservationSpec, Zy3BlockSpec, simulate_zy3_block
from blockgraph.simulation.writers import write_satellite_block


def _adjusted(tmp_path: Path) -> tuple[Path, Path]:
    """A 6-image simulated block written to ``tmp_path/in`` and adjusted into ``tmp_path/out``."""
    spec = Zy3BlockSpec(
        scenes_per_pass=(2,), observations=ObservationSpec(n_gcp=6, n_check=30, n_tie=300)
    )
    d = write_satellite_block(simulate_zy3_block(spec, seed=5), tmp_path / "in")
    out = tmp_path / "out"
    rpcs = [str(p) for p in sorted(d.glob("*_RPC.TXT"))]
    args = ["adjust", "satellite", "--rpc", *rpcs, "--points", str(d / "points.csv"), "--observations", str(d / "obs.csv"),
            "--out", str(out), "--quiet"]  # fmt: skip
    assert main(args) == 0
    return d, out


def _checks_as_gcps(d: Path, which: slice, path: Path) -> Path:
    """The check points ``which`` of ``d/points.csv`` written to ``path`` with role gcp."""
    with open(d / "points.csv", newline="") as fh:
        rows = [r for r in csv.DictReader(fh) if r["role"] == "check"][which]
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        for r in rows:
            w.writerow(r | {"role": "gcp"})
    return path


def test_adjust_then_update_with_new_gcps(tmp_path: Path, capsys) -> None:
    d, out = _adjusted(tmp_path)
    assert (out / "session.pkl").is_file()
    first = json.loads((out / "report.json").read_text())
    assert first["session"] == "session.pkl" and first["checkpoints"]["count"] == 30
    # Five check points become GCPs.
    new = _checks_as_gcps(d, slice(0, 5), tmp_path / "new_points.csv")
    capsys.readouterr()
    assert main(["update", str(out), "--points", str(new)]) == 0
    second = json.loads((out / "report.json").read_text())
    history = sorted((out / "history").glob("*.json"))
    assert len(history) == 1 and json.loads(history[0].read_text()) == first
    assert second["gcps"]["count"] == first["gcps"]["count"] + 5
    assert second["checkpoints"]["count"] == 25
    assert (
        second["timing"]["update_s"] > 0
        and second["timing"]["solve_s"] == first["timing"]["solve_s"]
    )
    # the update is part of the update run's own total (seconds, not ms or a clock reading)
    assert second["timing"]["update_s"] < second["timing"]["total_s"]
    # A second update continues from the updated session.
    more = _checks_as_gcps(d, slice(5, 7), tmp_path / "more.csv")
    assert main(["update", str(out), "--points", str(more)]) == 0
    assert len(list((out / "history").glob("*.json"))) == 2
    assert json.loads((out / "report.json").read_text())["checkpoints"]["count"] == 23


def test_update_iteration_budget_and_the_warning_when_it_runs_out(tmp_path: Path, capsys, caplog) -> None:  # fmt: skip
    """``--max-iterations`` bounds this update only (the saved session keeps its budget); an
    update that ends at its budget says so on stderr and in report.json, once (the session's
    own log record for API users is dropped); bad values are named."""
    import logging

    from blockgraph.solvers.incremental import open_session

    d, out = _adjusted(tmp_path)
    new = _checks_as_gcps(d, slice(0, 8), tmp_path / "new_points.csv")
    capsys.readouterr()
    for bad in ("0", "-3"):
        assert main(["update", str(out), "--points", str(new), "--max-iterations", bad]) == 2
        assert "--max-iterations must be at least 1" in capsys.readouterr().err
    with caplog.at_level(logging.WARNING):
        assert (
            main(["update", str(out), "--points", str(new), "--max-iterations", "1", "--no-plots"])
            == 0
        )
    assert not [r for r in caplog.records if "not converged" in r.getMessage()]
    err = capsys.readouterr().err
    steps = json.loads((out / "report.json").read_text())["update"]["steps"]
    # Tukey (the default): the new factors' Huber phase (at most 4) + 1 final iteration + 1
    assert len(steps) == 1 and steps[0]["iterations"] <= 6
    # one final iteration is too few for 8 new GCPs on this block: the update says so
    assert not steps[0]["converged"]
    assert "add_gcps ended after" in err and "--max-iterations N" in err
    # and report.json's warnings keep it (they held the rejected-control warning alone)
    warned = json.loads((out / "report.json").read_text())["warnings"]
    assert any(w.startswith("add_gcps ended after") and "without converging" in w for w in warned)
    session, _ = open_session(out)
    assert session.max_iterations == 10  # the saved session keeps its own budget


def test_an_update_whose_outputs_fail_keeps_the_folders_report(tmp_path: Path, monkeypatch, capsys) -> None:  # fmt: skip
    """The previous report.json is copied to history/, not moved, before the new outputs are
    written (review: a failed write left the folder without report.json and the next update
    without the session's options); the update re-run after the failure archives it once."""
    import blockgraph.analysis.satellite as sat

    d, out = _adjusted(tmp_path)
    first = (out / "report.json").read_bytes()
    new = _checks_as_gcps(d, slice(0, 2), tmp_path / "new.csv")
    real = sat.write_satellite_outputs

    def disk_full(*a, **k):
        raise OSError("No space left on device")

    monkeypatch.setattr(sat, "write_satellite_outputs", disk_full)
    with pytest.raises(OSError, match="No space left"):
        main(["update", str(out), "--points", str(new), "--no-plots"])
    assert (out / "report.json").read_bytes() == first
    monkeypatch.setattr(sat, "write_satellite_outputs", real)
    assert main(["update", str(out), "--points", str(new), "--no-plots"]) == 0
    history = sorted((out / "history").glob("report_*.json"))
    assert [h.read_bytes() for h in history] == [first]  # once, not once per attempt
    assert json.loads((out / "report.json").read_text())["update"]["new_gcps"]
