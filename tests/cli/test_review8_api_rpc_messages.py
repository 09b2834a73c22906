"""Review 8: ``rpc localise`` names the image box in ``rpc info``'s pixel-centre convention
(col_px -0.5..N-0.5), not "cols 0..N" (the rounded edges)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from blockgraph.cli.main import main
from blockgraph.simulation.satellite import ObservationSpec, Zy3BlockSpec, simulate_zy3_block
from blockgraph.simulation.writers import write_satellite_block


@pytest.fixture(scope="module")
def rpc_file(tmp_path_factory) -> Path:
    spec = Zy3BlockSpec(
        scenes_per_pass=(1,), observations=ObservationSpec(n_gcp=4, n_check=0, n_tie=0)
    )
    d = write_satellite_block(
        simulate_zy3_block(spec, seed=1), tmp_path_factory.mktemp("rpc"), dem=False
    )
    return sorted(d.glob("*_RPC.TXT"))[0]


def test_localise_names_the_image_box_as_rpc_info_does(rpc_file: Path, capsys) -> None:
    assert main(["rpc", "info", str(rpc_file), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    (c0, c1), (r0, r1) = info["col_px"], info["row_px"]
    assert c0 == -0.5 and r0 == -0.5
    assert main(["rpc", "localise", str(rpc_file), "--col", "1e6", "--row", "5", "--h", "300"]) == 3
    err = capsys.readouterr().err
    assert f"image col_px {c0:.10g}..{c1:.10g}, row_px {r0:.10g}..{r1:.10g}," in err
    assert "cols 0.." not in err
    assert "(the validity domain, offset ± 1.5 × scale)" in err
