"""``blockgraph rpc project`` / ``rpc localise``: plain CSV a user can read or parse, round trip."""

from __future__ import annotations

import csv
import io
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
    d = write_satellite_block(simulate_zy3_block(spec, seed=1), tmp_path_factory.mktemp("rpc"))
    return sorted(d.glob("*_RPC.TXT"))[0]


def _rows(text: str) -> list[dict[str, str]]:
    return list(csv.DictReader(io.StringIO(text)))


def test_project_then_localise_prints_plain_numbers_and_round_trips(rpc_file: Path, capsys) -> None:
    assert main(["rpc", "info", str(rpc_file)]) == 0
    info = capsys.readouterr().out
    assert "lon" in info.lower()
    # the model's centre: the offsets of the RPC file
    fields = dict(line.split(":", 1) for line in rpc_file.read_text().splitlines() if ":" in line)
    lon, lat, h = (float(fields[k].split()[0]) for k in ("LONG_OFF", "LAT_OFF", "HEIGHT_OFF"))
    assert main(["rpc", "project", str(rpc_file), "--lon", str(lon), "--lat", str(lat), "--h", str(h)]) == 0  # fmt: skip
    out = capsys.readouterr().out
    assert "np." not in out  # numpy scalar reprs are not CSV
    (row,) = _rows(out)
    assert row["valid"] == "True"
    col_px, row_px = float(row["col"]), float(row["row"])
    assert float(row["lon_deg"]) == lon
    assert main(["rpc", "localise", str(rpc_file), "--col", str(col_px), "--row", str(row_px), "--h", str(h)]) == 0  # fmt: skip
    out = capsys.readouterr().out
    assert "np." not in out
    (back,) = _rows(out)
    assert back["converged"] == "True"
    assert abs(float(back["lon_deg"]) - lon) < 1e-8 and abs(float(back["lat_deg"]) - lat) < 1e-8


def test_a_point_that_cannot_be_projected_says_why(rpc_file: Path, capsys) -> None:
    """Before: "nan,nan,False" and exit 3, no reason."""
    fields = dict(line.split(":", 1) for line in rpc_file.read_text().splitlines() if ":" in line)
    lon, lat, h0, hs = (float(fields[k].split()[0]) for k in ("LONG_OFF", "LAT_OFF", "HEIGHT_OFF", "HEIGHT_SCALE"))  # fmt: skip
    far_h = h0 + 3.0 * abs(hs)
    assert main(["rpc", "project", str(rpc_file), "--lon", str(lon), "--lat", str(lat), "--h", str(h0), str(far_h)]) == 3  # fmt: skip
    cap = capsys.readouterr()
    assert [r["valid"] for r in _rows(cap.out)] == ["True", "False"]
    assert "point 2: not projected: outside the RPC's validity domain" in cap.err
    assert f"h {far_h:.6g} (valid" in cap.err and "point 1" not in cap.err
