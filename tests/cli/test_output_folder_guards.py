"""An output folder never overwrites the run's inputs, and one that cannot be created is named
before anything runs (before: ``--out`` at the inputs' folder replaced points.csv and
colmap/images.txt with the adjusted ones; ``--out afile/sub`` was a NotADirectoryError traceback,
for a frame block after the whole solve)."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from blockgraph.cli.main import main
from blockgraph.errors import InvalidInputError
from blockgraph.io.outputs import protected_inputs, staged_output
from blockgraph.simulation.satellite import ObservationSpec, Zy3BlockSpec, simulate_zy3_block
from blockgraph.simulation.writers import write_satellite_block
from tests.cli.uav_session import adjusted_uav_session, folder_digest


@pytest.fixture(scope="module")
def sim_dir(tmp_path_factory) -> Path:
    spec = Zy3BlockSpec(
        scenes_per_pass=(1,), observations=ObservationSpec(n_gcp=6, n_check=10, n_tie=100)
    )
    return write_satellite_block(simulate_zy3_block(spec, seed=3), tmp_path_factory.mktemp("sim"))


def _sat(d: Path, out: Path, points: Path | None = None) -> list[str]:
    return ["adjust", "satellite", "--rpc", *map(str, sorted(d.glob("*_RPC.TXT"))),
            "--points", str(points or d / "points.csv"), "--observations", str(d / "obs.csv"),
            "--out", str(out), "--no-plots"]  # fmt: skip


def test_out_at_the_inputs_folder_is_refused_before_the_solve(sim_dir: Path, tmp_path: Path, capsys) -> None:  # fmt: skip
    d = tmp_path / "in"
    shutil.copytree(sim_dir, d)
    before = folder_digest(d)
    assert main(_sat(d, d)) == 2
    err = capsys.readouterr().err
    assert "would overwrite input file(s)" in err and "points.csv" in err and "Traceback" not in err, err  # fmt: skip
    assert folder_digest(d) == before
    # beside the inputs (another folder name) it runs
    assert main(_sat(d, d / "result")) == 0


def test_update_refuses_new_rows_kept_under_an_output_name_in_its_folder(sim_dir: Path, tmp_path: Path, capsys) -> None:  # fmt: skip
    out = tmp_path / "s"
    assert main(_sat(sim_dir, out)) == 0
    mine = out / "points.csv"  # the run's own output, given back as the new rows
    before = folder_digest(out)
    capsys.readouterr()
    assert main(["update", str(out), "--points", str(mine), "--no-plots"]) == 2
    assert "would overwrite input file(s)" in capsys.readouterr().err
    assert folder_digest(out) == before


def test_an_output_folder_under_a_file_is_named(sim_dir: Path, tmp_path: Path, capsys) -> None:
    f = tmp_path / "afile"
    f.write_text("x")
    assert main(_sat(sim_dir, f / "sub")) == 2
    err = capsys.readouterr().err
    assert f"cannot create the output folder: {f} is a file" in err and "Traceback" not in err, err


def test_frame_out_at_the_models_folder_is_refused(tmp_path: Path, capsys) -> None:
    _sim, d, _out = adjusted_uav_session(tmp_path)
    before = folder_digest(d)
    argv = ["adjust", "frame", "--colmap", str(d / "colmap"), "--gps", str(d / "gps.csv"),
            "--out", str(d), "--no-plots"]  # fmt: skip
    capsys.readouterr()
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "would overwrite input file(s)" in err and "images.txt" in err, err
    assert folder_digest(d) == before


def test_staged_output_never_replaces_a_protected_file(tmp_path: Path) -> None:
    """The write-time guard (what the early check's name list might miss)."""
    (tmp_path / "notes.txt").write_text("mine")
    with protected_inputs([tmp_path / "notes.txt"]), pytest.raises(InvalidInputError, match="would overwrite input"):  # fmt: skip
        with staged_output(tmp_path) as stage:
            (stage / "notes.txt").write_text("theirs")
    assert (tmp_path / "notes.txt").read_text() == "mine"
    assert not list(tmp_path.glob(".staging-*"))


def test_rerunning_into_an_output_folder_inside_an_input_folder_works(tmp_path: Path, capsys) -> None:  # fmt: skip
    """Review: an input folder protected every file under it, the earlier run's outputs in an
    --out inside it included (`--images . --out bg` failed the second time)."""
    _sim, d, _out = adjusted_uav_session(tmp_path)
    model = d / "colmap"
    argv = ["adjust", "frame", "--colmap", str(model), "--gps", str(d / "gps.csv"),
            "--out", str(model / "bg"), "--no-plots"]  # fmt: skip
    before = folder_digest(model)
    assert main(argv) == 0
    assert main(argv) == 0, capsys.readouterr().err  # again, over its own outputs
    # the model's own files untouched (bg/ holds the outputs)
    assert sorted(p.name for p in model.iterdir()) == sorted(["bg", "cameras.txt", "images.txt", "points3D.txt"])  # fmt: skip
    assert (model / "bg" / "report.json").is_file() and before != folder_digest(model)


def test_protection_enumerates_nothing(tmp_path: Path) -> None:
    """A folder input is protected without listing it (it stat-ed 20 000 entries up front)."""
    big = tmp_path / "photos"
    big.mkdir()
    (big / "a.jpg").write_bytes(b"x")
    with protected_inputs([big], out=tmp_path / "out"), pytest.raises(InvalidInputError):
        with staged_output(big) as stage:  # (outputs into the photo folder: a.jpg is protected)
            (stage / "a.jpg").write_bytes(b"y")
    assert (big / "a.jpg").read_bytes() == b"x"
    with protected_inputs([big], out=tmp_path / "out"):
        with staged_output(tmp_path / "out") as stage:  # a new file beside it: fine
            (stage / "report.json").write_text("{}")
    assert (tmp_path / "out" / "report.json").is_file()
