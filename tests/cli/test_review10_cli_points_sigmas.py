"""Review 10: a too-small (or non-positive) sigma in points.csv is refused with the file, the line
and the column, as every other bad value of the table; before, GroundPoints refused it with the
point's name only ("point 'g2': sigma_xy_m must be at least 1e-05 m ..."), no file or line."""

from __future__ import annotations

from pathlib import Path

import pytest

from blockgraph.cli.main import main
from blockgraph.errors import FileFormatError
from blockgraph.graphs.observations import MIN_SIGMA_M
from blockgraph.io.tables import read_points_csv

HEADER = "id,role,lon_deg,lat_deg,h_m,sigma_xy_m,sigma_h_m\n"


def _table(tmp: Path, xy: str, h: str) -> Path:
    p = tmp / "points.csv"
    p.write_text(HEADER + "g1,gcp,13.4,52.5,40,0.1,0.2\n" + f"g2,gcp,13.41,52.51,40,{xy},{h}\n")
    return p


@pytest.mark.parametrize(
    ("xy", "h", "field", "why"),
    [
        (
            "1e-9",
            "0.2",
            "sigma_xy_m",
            f"must be at least {MIN_SIGMA_M:g} m, got 1e-09: the best surveys",
        ),
        ("0.1", "1e-300", "sigma_h_m", f"must be at least {MIN_SIGMA_M:g} m, got 1e-300"),
        ("0", "0.2", "sigma_xy_m", "must be positive and finite (m), got 0.0"),
        ("0.1", "-1", "sigma_h_m", "must be positive and finite (m), got -1.0"),
    ],
)
def test_a_bad_sigma_names_file_line_and_column(tmp_path: Path, xy: str, h: str, field: str, why: str) -> None:  # fmt: skip
    p = _table(tmp_path, xy, h)
    with pytest.raises(FileFormatError) as info:
        read_points_csv(p)
    e = info.value
    assert (e.path, e.line, e.field) == (p, 3, field)
    assert f"{p}, line 3, field '{field}': point 'g2': {field} {why}" in str(e), str(e)


def test_the_bound_and_empty_sigmas_pass(tmp_path: Path) -> None:
    pts = read_points_csv(_table(tmp_path, f"{MIN_SIGMA_M:g}", ""))
    assert pts.sigma_xy_m[1] == MIN_SIGMA_M


def test_adjust_satellite_names_the_line(tmp_path: Path, capsys) -> None:
    from blockgraph.simulation.satellite import ObservationSpec, Zy3BlockSpec, simulate_zy3_block
    from blockgraph.simulation.writers import write_satellite_block

    spec = Zy3BlockSpec(scenes_per_pass=(1,), observations=ObservationSpec(n_gcp=4, n_check=2, n_tie=10))  # fmt: skip
    d = write_satellite_block(simulate_zy3_block(spec, seed=3), tmp_path / "in")
    p = _table(tmp_path, "1e-9", "0.2")
    argv = ["adjust", "satellite", "--rpc", *map(str, sorted(d.glob("*_RPC.TXT"))), "--points", str(p),
            "--observations", str(d / "obs.csv"), "--out", str(tmp_path / "out")]  # fmt: skip
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert f"{p}, line 3, field 'sigma_xy_m': point 'g2': sigma_xy_m must be at least" in err, err
