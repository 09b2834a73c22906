"""The RPC ground domain is stated as enforced (review 9, defect 6): a domain error said
"h 575±85 m" (offset ± scale) while project() accepts offset ± 1.5 × scale (447.5..702.5 m: h =
700 m was accepted). RpcModel.ground_domain / domain_text give the enforced bounds; `rpc info`
lists them (valid_domain) beside the vendor's box."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from blockgraph.cli.main import main
from blockgraph.io import read_rpc
from tests.satellite_files import one_scene_block_files


@pytest.fixture(scope="module")
def rpc_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return one_scene_block_files(tmp_path_factory.mktemp("one")) / "zy3_p0_nad_s00_RPC.TXT"


def test_the_stated_domain_is_the_enforced_one(rpc_file: Path) -> None:
    m = read_rpc(rpc_file)
    d = m.ground_domain()
    h0, h1 = d["h_m"]
    assert (h0, h1) == pytest.approx((m.h_off - 1.5 * abs(m.h_scale), m.h_off + 1.5 * abs(m.h_scale)))  # fmt: skip
    ok = m.project(np.full(4, m.lon_off), np.full(4, m.lat_off), np.array([h0 + 0.01, h1 - 0.01, h0 - 0.01, h1 + 0.01])).valid  # fmt: skip
    assert ok.tolist() == [True, True, False, False]
    for key, off in (("lon_deg", m.lon_off), ("lat_deg", m.lat_off)):
        lo, hi = d[key]
        lon = np.array([m.lon_off, m.lon_off])
        lat = np.array([m.lat_off, m.lat_off])
        probe = {"lon_deg": lon, "lat_deg": lat}[key]
        probe[:] = [lo + 1e-9, hi + 1e-6]
        assert m.project(lon, lat, np.full(2, m.h_off)).valid.tolist() == [True, False], key
        assert lo < off < hi
    text = m.domain_text()
    assert f"h {h0:.6g}..{h1:.6g} m (offset ± 1.5 × scale)" in text
    assert f"lon {d['lon_deg'][0]:.6f}..{d['lon_deg'][1]:.6f} deg" in text


def test_rpc_info_lists_the_valid_domain(rpc_file: Path, capsys) -> None:
    assert main(["rpc", "info", str(rpc_file), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    dom = read_rpc(rpc_file).ground_domain()
    assert info["valid_domain"] == {k: list(v) for k, v in dom.items()}
    assert info["h_m"][1] < info["valid_domain"]["h_m"][1]  # the vendor box is narrower
