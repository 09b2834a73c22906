"""`adjust pushbroom --attitude-order N` out of range names the flag (review 9, defect 8): it said
"CorrectionSet.attitude_order must be an integer in [0, 8]", an API name, on the command line."""

from __future__ import annotations

from pathlib import Path

import pytest

from blockgraph.cli.adjust_pushbroom import MAX_ATTITUDE_ORDER
from blockgraph.cli.main import main
from blockgraph.errors import InvalidInputError
from blockgraph.factors.pushbroom_reprojection import CorrectionSet


@pytest.mark.parametrize("order", ["10", "-1"])
def test_attitude_order_out_of_range_names_the_flag(tmp_path: Path, capsys, order: str) -> None:
    # refused before any file is read (the model files need not exist)
    argv = ["adjust", "pushbroom", "--model", str(tmp_path / "m.XML"), "--points", str(tmp_path / "p.csv"),
            "--observations", str(tmp_path / "o.csv"), "--out", str(tmp_path / "o"), "--attitude-order", order]  # fmt: skip
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert f"--attitude-order must be in 0..8 (the degree of the attitude time polynomials; 0: constant offsets), got {order}" in err, err  # fmt: skip
    assert "CorrectionSet" not in err


def test_the_limit_is_the_libraries() -> None:
    CorrectionSet(attitude_order=MAX_ATTITUDE_ORDER)
    with pytest.raises(InvalidInputError, match="attitude_order"):
        CorrectionSet(attitude_order=MAX_ATTITUDE_ORDER + 1)
