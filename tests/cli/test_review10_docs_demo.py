"""Review 10: ``blockgraph --help`` and ``blockgraph demo --help`` say what the demo does (a
satellite and a UAV block, each adjusted and then updated), without reST markup; the README's
bias range of the demo's delivered RPCs is what the simulation gives (1.1–21.7 px, not 5–25)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from blockgraph.cli.main import main

README = Path(__file__).resolve().parents[2] / "README.md"


def _help(capsys, *argv: str) -> str:
    with pytest.raises(SystemExit) as exc:
        main([*argv, "--help"])
    assert exc.value.code == 0
    return " ".join(capsys.readouterr().out.split())


def test_demo_help_is_plain_text_and_names_both_blocks_and_the_updates(capsys) -> None:
    text = _help(capsys, "demo")
    assert "``" not in text and ":func:" not in text
    assert "ZiYuan-3-like strip" in text and "208 frames" in text
    assert "`blockgraph update` turns 5 check points into GCPs" in text
    assert "`blockgraph update` turns 3 check points into GCPs" in text
    assert "--no-uav" in text


def test_main_help_says_the_demo_does_a_uav_block_and_updates(capsys) -> None:
    text = _help(capsys)
    assert "simulate a small satellite block and adjust it" not in text
    assert "simulate a satellite and a UAV block with known truth" in text
    assert "update" in text.split("simulate a satellite and a UAV block", 1)[1][:200]


def test_readme_bias_range_is_the_demo_simulation_s() -> None:
    from blockgraph.simulation.satellite import ObservationSpec, Zy3BlockSpec, simulate_zy3_block

    # the demo's block with its defaults (blockgraph/cli/demo.py: 3 scenes, 1500 ties, seed 1)
    spec = Zy3BlockSpec(
        scenes_per_pass=(3,), observations=ObservationSpec(n_gcp=12, n_check=40, n_tie=1500)
    )
    sim = simulate_zy3_block(spec, seed=1)
    b = np.hypot(sim.rpc_bias_col_px, sim.rpc_bias_row_px)
    text = " ".join(README.read_text(encoding="utf-8").split())
    assert "5–25 px" not in text
    assert f"{b.min():.1f}–{b.max():.1f} px at the observations" in text
