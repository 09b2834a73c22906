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


def test_the_earlier_runs_listed_outputs_are_removed_and_nothing_else(tmp_path: Path) -> None:
    """A folder reused for another block: the outputs the earlier run listed that this run does not
    write go (before: 9 stale ZY-3 RPCs beside the new QuickBird one); a raw RPC the earlier run did
    not write, the user's files and anything through a symbolic link stay (review: the first
    version removed every rpc/*_RPC.TXT, raw vendor RPCs included); a failed run removes nothing."""
    out = tmp_path / "out"
    (out / "rpc").mkdir(parents=True)
    for name in ("rpc/zy3_a_RPC.TXT", "rpc/raw_b_RPC.TXT", "residuals.png", "notes.txt"):
        (out / name).write_text("old")
    store = tmp_path / "store"
    store.mkdir()
    (store / "other_RPC.TXT").write_text("theirs")
    (out / "linked").symlink_to(store, target_is_directory=True)
    earlier = [
        "rpc/zy3_a_RPC.TXT",
        "residuals.png",
        "linked/other_RPC.TXT",
        "../x.txt",
        "/etc/hosts",
    ]
    with staged_output(out, earlier) as stage:
        (stage / "rpc").mkdir()
        (stage / "rpc" / "qb_RPC.TXT").write_text("new")
    left = sorted(
        str(p.relative_to(out)) for p in out.rglob("*") if p.is_file() and not p.is_symlink()
    )
    assert left == ["notes.txt", "rpc/qb_RPC.TXT", "rpc/raw_b_RPC.TXT"]
    assert (store / "other_RPC.TXT").read_text() == "theirs"
    with pytest.raises(RuntimeError):
        with staged_output(out, ["rpc/qb_RPC.TXT", "notes.txt"]) as stage:
            raise RuntimeError("solve failed")
    assert (out / "rpc" / "qb_RPC.TXT").read_text() == "new" and (out / "notes.txt").is_file()


def test_previous_outputs_come_from_the_earlier_report_only(tmp_path: Path) -> None:
    import json as _json

    from blockgraph.analysis.block_outputs import previous_outputs

    assert previous_outputs(tmp_path) == []  # no report: nothing is an earlier output
    images = {"a": {"rpc_writeback": {}}, "b": {"rpc_fit": {}}, "c": {"rpc_fit_error": "failed"}}
    (tmp_path / "report.json").write_text(_json.dumps({"blockgraph_report": "satellite", "images": images,
                                                       "plots": ["residuals.png", "gcps.csv"]}))  # fmt: skip
    # an image without an RPC written (its fit failed) and a name that is no plot of this writer
    # are not listed (review: they were, so a vendor RPC or a user file would have gone)
    assert previous_outputs(tmp_path) == ["rpc/a_RPC.TXT", "rpc/b_RPC.TXT", "residuals.png"]
    (tmp_path / "report.json").write_text(
        _json.dumps({"blockgraph_report": "frame", "images": {"a": {}}})
    )
    assert previous_outputs(tmp_path) == []  # another writer's folder
