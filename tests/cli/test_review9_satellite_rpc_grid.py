"""`adjust pushbroom --rpc-grid NXY NH` is validated before anything is read (review 9, defect 3):
`--rpc-grid 1000 100` asked for 24 GB and, under a memory limit, ended in a numpy
_ArrayMemoryError traceback after the solve; too small a grid failed after the solve too."""

from __future__ import annotations

from pathlib import Path

import pytest

from blockgraph.cli.main import build_parser, main
from blockgraph.sensors.rpc import fit


def _argv(tmp_path: Path, *grid: str) -> list[str]:
    # the files need not exist: the grid is refused first
    return ["adjust", "pushbroom", "--model", str(tmp_path / "m.XML"), "--points", str(tmp_path / "p.csv"),
            "--observations", str(tmp_path / "o.csv"), "--out", str(tmp_path / "o"), "--rpc-grid", *grid]  # fmt: skip


@pytest.mark.parametrize(
    ("grid", "said"),
    [
        (
            ("1000", "100"),
            "NXY (nodes per image axis) must lie in 3..101 and NH (height layers) in 4..41",
        ),
        (("102", "7"), "must lie in 3..101"),
        (("15", "42"), "must lie in 3..101"),
        (("2", "7"), "must lie in 3..101"),
        (("15", "3"), "must lie in 3..101"),
        (("3", "4"), "36 nodes, the RPC fit needs at least 60"),
    ],
)
def test_rpc_grid_out_of_range_is_refused_naming_the_flag(tmp_path: Path, capsys, grid, said) -> None:  # fmt: skip
    assert main(_argv(tmp_path, *grid)) == 2
    err = capsys.readouterr().err
    assert f"blockgraph adjust: error: --rpc-grid {grid[0]} {grid[1]}: " in err and said in err, err
    assert "Traceback" not in err and not (tmp_path / "o").exists()


def test_the_limits_are_the_fits_and_in_the_help(capsys) -> None:
    from blockgraph.cli.adjust_pushbroom import RPC_GRID_MIN_NODES, check_rpc_grid

    assert RPC_GRID_MIN_NODES == fit._MIN_POINTS
    for ok in ((15, 7), (4, 4), (3, 7), (101, 41)):
        check_rpc_grid(*ok)
    with pytest.raises(SystemExit):
        build_parser().parse_args(["adjust", "pushbroom", "--help"])
    assert "(3..101) and height layers (4..41)" in " ".join(capsys.readouterr().out.split())
