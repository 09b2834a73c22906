"""Real physical models: GCPs simulated from the file's own RPC (Pleiades Global_RFM, WorldView
RPB) as truth, the attitude perturbed by 30/-20/50 µrad offsets and 4/-3/6 µrad drifts; the
adjustment must recover minus the perturbation. usgscsm ISDs (Mars CTX, LRO NAC): the model
itself is the reference (self-consistency on a non-Earth ellipsoid)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from blockgraph.io import read_rpc
from blockgraph.io.physical import read_physical_model
from tests.io.physical_refs import dimap_v1_global_rfm
from tests.pushbroom.realdata import run_real

PLEIADES = ["PHRDIMAP_P1BP--2018122638935449CP.XML", "PHRDIMAP_P1BP--2017030824934340CP.XML"]
WORLDVIEW = ["rpc_WV1.xml", "rpc_WV3.xml"]


@pytest.mark.parametrize("name", PLEIADES)
def test_pleiades_attitude_perturbation_recovered(shared_data: Path, name: str) -> None:
    path = shared_data / "pleiades_shareloc" / "physical_model" / name
    rfm = dimap_v1_global_rfm(path)
    run = run_real(read_physical_model(path), rfm.projection, (0.0, 500.0))
    err = run.recovered_urad + run.perturbation_urad
    # Measured: <= 0.05 µrad (0.07 m at 694 km); the RFM reproduces the model to 0.003-0.011 px.
    assert np.all(np.abs(err) < 0.2), err
    assert run.adjustment.checkpoints.rmse_px < 0.05
    assert run.adjustment.initial_checkpoints.rmse_px > 20.0
    assert run.adjustment.rpc_fit_max_px < 0.01


@pytest.mark.parametrize("name", WORLDVIEW)
def test_worldview_attitude_perturbation_recovered(shared_data: Path, name: str) -> None:
    path = shared_data / "rpc_samples_rpcm" / name
    rpc = read_rpc(path)
    run = run_real(read_physical_model(path), rpc.image_from_ground, (0.0, 300.0))
    err = run.recovered_urad + run.perturbation_urad
    # The vendor RPB differs from the rigorous model by 0.16-0.23 px RMS (its own fit error):
    # that misfit, not noise, bounds the recovery. Measured: <= 0.7 µrad (1 µrad ~ 0.9 px).
    assert np.all(np.abs(err) < 1.5), err
    assert run.adjustment.checkpoints.rmse_px < 0.3
    assert run.adjustment.initial_checkpoints.rmse_px > 20.0


def test_mars_ctx_self_consistency(shared_data: Path) -> None:
    path = shared_data / "usgscsm_linescan_isd" / "ctxLineScan.json"
    model = read_physical_model(path)
    assert model.ellipsoid.a_m == pytest.approx(3396190.0)
    run = run_real(
        model, model.image_from_ground, (-1000.0, 1000.0), noise_px=0.1, image_sigma_px=0.1
    )
    adj = run.adjustment
    assert adj.block.frame.ellipsoid == model.ellipsoid
    z = (run.recovered_urad + run.perturbation_urad) / run.sigmas_urad
    assert np.all(np.abs(z) < 3.0), z
    assert adj.checkpoints.rmse_px < 0.2
    # its report says which body the model (and its regenerated RPC) is on: GDAL's RPC format cannot
    from blockgraph.analysis.pushbroom import report_dict

    body = report_dict(adj)["images"][model.name]["ellipsoid"]
    assert body["a_m"] == pytest.approx(3396190.0) and body["b_m"] == pytest.approx(3376200.0)


def test_lro_nac_self_consistency(shared_data: Path) -> None:
    path = shared_data / "usgscsm_linescan_isd" / "toughLroNacLineScan.json"
    model = read_physical_model(path)
    run = run_real(
        model, model.image_from_ground, (-1000.0, 1000.0), noise_px=0.1, image_sigma_px=0.1
    )
    z = (run.recovered_urad + run.perturbation_urad) / run.sigmas_urad
    assert np.all(np.abs(z) < 3.0), z


def test_mars_model_rpc_is_warned_to_read_as_earth(
    shared_data: Path, tmp_path: Path, capsys
) -> None:
    """The regenerated RPC of a Mars CTX model would read as a WGS84 one in GDAL: warned (before:
    written without a word)."""
    import argparse

    from blockgraph.cli.adjust_pushbroom import register_adjust

    path = shared_data / "usgscsm_linescan_isd" / "ctxLineScan.json"
    model = read_physical_model(path)
    c, r = (v.ravel() for v in np.meshgrid(np.linspace(0.05, 0.95, 4) * (model.n_cols - 1),
                                           np.linspace(0.05, 0.95, 4) * (model.n_rows - 1)))  # fmt: skip
    h = np.zeros(c.size)
    lon, lat = model.ground_from_image(c, r, h)
    (tmp_path / "p.csv").write_text("id,role,lon_deg,lat_deg,h_m\n" + "".join(
        f"g{k},gcp,{float(lon[k])!r},{float(lat[k])!r},0.0\n" for k in range(c.size)))  # fmt: skip
    (tmp_path / "o.csv").write_text("image,point,col,row\n" + "".join(
        f"{path.stem},g{k},{float(c[k])!r},{float(r[k])!r}\n" for k in range(c.size)))  # fmt: skip
    p = argparse.ArgumentParser()
    register_adjust(p.add_subparsers(dest="kind"))
    args = p.parse_args(["pushbroom", "--model", str(path), "--points", str(tmp_path / "p.csv"), "--observations",
                         str(tmp_path / "o.csv"), "--no-plots", "--quiet", "--out", str(tmp_path / "out")])  # fmt: skip
    assert args.func(args) == 0
    assert f"warning: the ellipsoid of {path.stem} is not WGS84" in capsys.readouterr().err
    # GeoJSON is WGS84 by definition: none for a Mars block (review: written, placed on Earth)
    assert (tmp_path / "out" / "points.csv").is_file() and not (
        tmp_path / "out" / "points.geojson"
    ).exists()
    # ... and said so (review 9: --help promises points.geojson, its absence was silent)
    import json

    said = json.loads((tmp_path / "out" / "report.json").read_text())["warnings"]
    assert any(
        w.startswith("points.geojson is not written") and "another body" in w for w in said
    ), said


def test_pleiades_gcp_heights_in_feet_are_refused(shared_data: Path) -> None:
    """Review 9: GCP heights in feet (×3.28) on the real Pléiades model, one mark per GCP: the
    corrections follow the marks, the Tukey loss rejects every GCP prior and the redundancy turns
    negative. Before: exit 0, yaw ±17,342 µrad and check points at 72 px written as the result."""
    from dataclasses import replace

    from blockgraph.analysis.pushbroom import PushbroomOptions, adjust_pushbroom
    from blockgraph.errors import UnderconstrainedError
    from blockgraph.graphs.observations import PointRole
    from blockgraph.graphs.pushbroom_block import PushbroomBlock

    path = shared_data / "pleiades_shareloc" / "physical_model" / PLEIADES[0]
    run = run_real(read_physical_model(path), dimap_v1_global_rfm(path).projection, (1500.0, 2500.0),
                   order=0, n_gcp=4, noise_px=0.2)  # fmt: skip
    b = run.adjustment.block
    gcp = np.array([r is PointRole.GCP for r in b.points.roles])
    # a survey table without sigma columns (the defaults apply), as a user's points.csv
    nan = np.full(len(b.points), np.nan)
    pts = replace(b.points, sigma_xy_m=nan, sigma_h_m=nan)
    b = PushbroomBlock(b.models, pts, b.observations)
    feet = PushbroomBlock(b.models, replace(pts, h_m=np.where(gcp, pts.h_m * 3.2808, pts.h_m)), b.observations)  # fmt: skip
    with pytest.raises(UnderconstrainedError) as exc:
        adjust_pushbroom(feet, PushbroomOptions(rpc_fit=False))  # the CLI's defaults
    msg = str(exc.value)
    assert "GCP priors" in msg and "no longer determine" in msg and "feet" in msg, msg
    import re

    m = re.search(r"and (\d+) of (\d+) GCP priors", msg)
    assert m is not None and int(m.group(1)) >= int(m.group(2)) // 2 > 0, (
        msg
    )  # most priors rejected
    # the same block with its heights adjusts (what is refused is the heights, not the set-up)
    ok = adjust_pushbroom(b, PushbroomOptions(rpc_fit=False))
    assert ok.solution.redundancy > 0 and ok.checkpoints.rmse_px < 1.0
