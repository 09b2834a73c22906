from __future__ import annotations

import json
from enum import Enum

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
