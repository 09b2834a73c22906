from __future__ import annotations

import json
from enum import Enum
from pathlib import Path

import numpy as np
import pytest

from blockgraph.io.outputs import staged_output, to_jsonable, write_json


class Colour(Enum):
    RED = "red"


def test_files_appear_only_on_success(tmp_path) -> None:
    out = tmp_path / "out"
    with staged_output(out) as stage:
        write_json(
            stage / "report.json",
            {"a": np.float64(1.5), "b": float("nan"), "c": Colour.RED, "d": np.arange(2)},
        )
        (stage / "rpc").mkdir()
        (stage / "rpc" / "x_RPC.TXT").write_text("x")
        assert not (out / "report.json").exists()
    assert json.loads((out / "report.json").read_text()) == {
        "a": 1.5,
        "b": None,
        "c": "red",
        "d": [0, 1],
    }
    assert (out / "rpc" / "x_RPC.TXT").read_text() == "x"
    assert [p.name for p in out.iterdir() if p.name.startswith(".staging")] == []


def test_failed_run_leaves_previous_outputs_untouched(tmp_path) -> None:
    out = tmp_path / "out"
    out.mkdir()
    (out / "report.json").write_text("old")
    with pytest.raises(RuntimeError):
        with staged_output(out) as stage:
            (stage / "report.json").write_text("new, half")
            raise RuntimeError("solver failed")
    assert (out / "report.json").read_text() == "old"
    assert sorted(p.name for p in out.iterdir()) == ["report.json"]


def test_to_jsonable_nested() -> None:
    assert to_jsonable({"x": (np.int64(3), [np.bool_(True), float("inf")])}) == {
        "x": [3, [True, None]]
    }


def test_owned_outputs_of_an_earlier_run_are_removed_and_the_rest_kept(tmp_path: Path) -> None:
    """A folder reused for another block: the earlier run's adjusted RPCs and plots that this run
    does not write go (before: 9 stale ZY-3 RPCs beside the new QuickBird one); the user's own files
    and outputs outside the owned patterns stay; a failed run removes nothing."""
    out = tmp_path / "out"
    (out / "rpc").mkdir(parents=True)
    for name in (
        "rpc/zy3_a_RPC.TXT",
        "rpc/zy3_b_RPC.TXT",
        "residuals.png",
        "notes.txt",
        "rpc/readme.md",
    ):
        (out / name).write_text("old")
    with staged_output(out, ("rpc/*_RPC.TXT", "residuals.png")) as stage:
        (stage / "rpc").mkdir()
        (stage / "rpc" / "qb_RPC.TXT").write_text("new")
    assert sorted(str(p.relative_to(out)) for p in out.rglob("*") if p.is_file()) == [
        "notes.txt", "rpc/qb_RPC.TXT", "rpc/readme.md"]  # fmt: skip
    with pytest.raises(RuntimeError):
        with staged_output(out, ("rpc/*_RPC.TXT", "notes.txt")) as stage:
            raise RuntimeError("solve failed")
    assert (out / "rpc" / "qb_RPC.TXT").read_text() == "new" and (out / "notes.txt").is_file()
