"""``blockgraph adjust satellite`` options that no test ran: ``--scope``, ``--bias-prior-sigma``,
``--tukey-threshold``. Each run checks the option in report.json and an effect of it (a CLI that
parsed the flag and dropped it would pass report-free tests)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from blockgraph.cli.main import main
from blockgraph.simulation.perturbation import PerturbationSpec
from blockgraph.simulation.satellite import ObservationSpec, Zy3BlockSpec, simulate_zy3_block
from blockgraph.simulation.writers import write_satellite_block


def _block(folder: Path, **spec) -> Path:
    """Two ZY-3-like scenes per strip (fwd, nad, bwd: 6 images, 3 strips), 12 GCPs, 10 check
    points, 120 ties, seed 3, no DEM."""
    obs = ObservationSpec(n_gcp=12, n_check=10, n_tie=120)
    sim = simulate_zy3_block(Zy3BlockSpec(scenes_per_pass=(2,), observations=obs, **spec), seed=3)
    return write_satellite_block(sim, folder, dem=False)


@pytest.fixture(scope="module")
def two_scenes(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _block(tmp_path_factory.mktemp("sat"))


def _adjust(d: Path, out: Path, *extra: str) -> dict:
    argv = ["adjust", "satellite", "--rpc", *map(str, sorted(d.glob("*_RPC.TXT"))),
            "--points", str(d / "points.csv"), "--observations", str(d / "obs.csv"),
            "--out", str(out), "--quiet", "--no-plots", *extra]  # fmt: skip
    assert main(argv) == 0
    return json.loads((out / "report.json").read_text())


def _groups(report: dict) -> set[str]:
    return {im["group"] for im in report["images"].values()}


def test_scope_scene_overrides_the_strips(two_scenes: Path, tmp_path: Path) -> None:
    strips = str(two_scenes / "strips.csv")
    scene = _adjust(two_scenes, tmp_path / "scene", "--strips", strips, "--scope", "scene")
    assert scene["options"]["scope"] == "scene"
    assert len(scene["images"]) == 6 and _groups(scene) == set(scene["images"])  # one bias each
    assert scene["strips"] == []
    strip = _adjust(two_scenes, tmp_path / "strip", "--strips", strips, "--scope", "virtual-strip")
    assert strip["options"]["scope"] == "virtual-strip"
    assert _groups(strip) == {"zy3_p0_fwd", "zy3_p0_nad", "zy3_p0_bwd"}  # one bias per strip
    assert len(strip["strips"]) == 3


def test_tukey_threshold_3_rejects_more_than_4685(two_scenes: Path, tmp_path: Path) -> None:
    default = _adjust(two_scenes, tmp_path / "t4685")
    tight = _adjust(two_scenes, tmp_path / "t3", "--tukey-threshold", "3")
    assert default["options"]["tukey_threshold"] == 4.685
    assert tight["options"]["tukey_threshold"] == 3.0
    # whitened residuals in (3, 4.685]: measured 23 outliers with 3, 2 with 4.685
    assert len(tight["outliers"]) > len(default["outliers"]) + 10
    assert tight["ties"]["n_outliers"] > default["ties"]["n_outliers"]


def test_bias_prior_sigma_bounds_the_bias_sigmas(tmp_path: Path) -> None:
    """Delivered RPCs without error (biases ~0): a 0.1 px zero-mean prior on every bias parameter
    is consistent with the data (sigma0 stays ~0.9) and caps every posterior sigma below it
    (measured without it: up to 0.6 px; with it: at most 0.086 px, 14–55 % of before)."""
    d = _block(tmp_path / "sim", perturbation=PerturbationSpec.none())
    free = _adjust(d, tmp_path / "free")
    prior = _adjust(d, tmp_path / "prior", "--bias-prior-sigma", "0.1")
    assert free["options"]["bias_prior_sigma_px"] is None
    assert prior["options"]["bias_prior_sigma_px"] == 0.1
    assert max(s for im in free["images"].values() for s in im["sigmas_px"].values()) > 0.3
    for name, im in prior["images"].items():
        for k, s in im["sigmas_px"].items():
            assert s < 0.1, (name, k, s)
            assert s < 0.8 * free["images"][name]["sigmas_px"][k], (name, k)
    assert 0.7 < prior["sigma0"] < 1.3
