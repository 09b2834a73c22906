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


def test_lro_nac_self_consistency(shared_data: Path) -> None:
    path = shared_data / "usgscsm_linescan_isd" / "toughLroNacLineScan.json"
    model = read_physical_model(path)
    run = run_real(
        model, model.image_from_ground, (-1000.0, 1000.0), noise_px=0.1, image_sigma_px=0.1
    )
    z = (run.recovered_urad + run.perturbation_urad) / run.sigmas_urad
    assert np.all(np.abs(z) < 3.0), z
