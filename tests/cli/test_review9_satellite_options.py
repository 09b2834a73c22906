"""Options of `adjust satellite` / `adjust pushbroom` that did nothing, without a word (review 9,
defect 2): `--position-prior-sigma` without `--position` and `--look-scale-prior-sigma` without
`--look-scale` are refused as `--dem-geoid-offset` without `--dem` is; a `--dem` that does not
exist is refused (it was not even opened without virtual strips); the `--dem` that virtual strips
would use, given without them, is said on the console and now in report.json too."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from blockgraph.cli.main import main
from tests.satellite_files import one_scene_block_files


@pytest.fixture(scope="module")
def scene(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return one_scene_block_files(tmp_path_factory.mktemp("one"))


def _satellite(d: Path, out: Path, *extra: str) -> list[str]:
    return ["adjust", "satellite", "--rpc", *map(str, sorted(d.glob("*_RPC.TXT"))), "--points", str(d / "points.csv"),
            "--observations", str(d / "obs.csv"), "--out", str(out), "--quiet", "--no-plots", *extra]  # fmt: skip


@pytest.mark.parametrize(
    ("given", "needed"),
    [(("--position-prior-sigma", "3"), "--position"), (("--look-scale-prior-sigma", "10"), "--look-scale")],
)  # fmt: skip
def test_pushbroom_prior_sigmas_without_their_parameter_are_refused(tmp_path: Path, capsys, given, needed) -> None:  # fmt: skip
    # refused before any file is read (the model files need not exist)
    argv = ["adjust", "pushbroom", "--model", str(tmp_path / "m.XML"), "--points", str(tmp_path / "p.csv"),
            "--observations", str(tmp_path / "o.csv"), "--out", str(tmp_path / "o"), *given]  # fmt: skip
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert f"{given[0]} applies to {needed}, which is not given: add {needed}, or leave {given[0]} out" in err, err  # fmt: skip
    assert not (tmp_path / "o").exists()


def test_dem_geoid_offset_without_dem_is_refused_before_reading(tmp_path: Path, capsys) -> None:
    argv = ["adjust", "satellite", "--rpc", str(tmp_path / "a_RPC.TXT"), "--points", str(tmp_path / "p.csv"),
            "--observations", str(tmp_path / "o.csv"), "--out", str(tmp_path / "o"), "--dem-geoid-offset", "40"]  # fmt: skip
    assert main(argv) == 2
    assert "--dem-geoid-offset applies to --dem, which is not given" in capsys.readouterr().err


def test_a_missing_dem_is_refused_even_without_strips(scene: Path, tmp_path: Path, capsys) -> None:
    missing = tmp_path / "nonexistent.hgt"
    assert main(_satellite(scene, tmp_path / "o", "--dem", str(missing))) == 2
    assert f"--dem {missing}: no such file" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_an_unused_dem_is_recorded_in_the_report(scene: Path, tmp_path: Path, capsys) -> None:
    dem = tmp_path / "dem.tif"
    dem.write_bytes(b"not read: no virtual strips")
    assert main(_satellite(scene, tmp_path / "o", "--dem", str(dem))) == 0
    said = f"--dem {dem} is not used: the DEM serves the virtual-strip shifts"
    assert f"warning: {said}" in capsys.readouterr().err
    rep = json.loads((tmp_path / "o" / "report.json").read_text())
    assert [w for w in rep["warnings"] if w.startswith(said)], rep["warnings"]
