"""``blockgraph adjust pushbroom`` options that no test ran: ``--look-scale`` and ``--groups``, each
checked in report.json and by an effect of it (a CLI that parsed the flag and dropped it would
pass report-free tests).

The physical models are the synthetic strips of ``tests/pushbroom/simblock`` (no real data):
``read_physical_model`` is replaced by a look-up of the file's stem, so everything after reading
the model files (the tables, the options, the adjustment, the report) runs as for a DIMAP file.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import blockgraph.io.physical as physical
from blockgraph.cli.main import main
from blockgraph.io.tables import write_observations_csv, write_points_csv
from blockgraph.sensors.pushbroom import PushbroomModel
from blockgraph.sensors.pushbroom.synthetic import split_strip
from tests.pushbroom.simblock import grid_uv, long_strip, simulate

OFFSETS_URAD = {"roll_0_urad": 20.0, "pitch_0_urad": -10.0, "yaw_0_urad": 30.0}


def _truth(strip: PushbroomModel, look_scale_ppm: float = 0.0) -> PushbroomModel:
    base = strip.identity_correction(0, 0)
    v = base.to_vector()
    v[:3] = np.array(list(OFFSETS_URAD.values())) * 1e-6
    v[-1] = look_scale_ppm * 1e-6
    return strip.with_correction(base.with_vector(v))


def _files(d: Path, sim, models: list[PushbroomModel], monkeypatch: pytest.MonkeyPatch) -> Path:
    d.mkdir()
    write_points_csv(d / "points.csv", sim.block.points)
    write_observations_csv(d / "obs.csv", sim.block.observations)
    by_stem = {m.name: m for m in models}
    for m in models:
        (d / f"{m.name}.XML").write_text("synthetic model (see the module docstring)\n")
    monkeypatch.setattr(physical, "read_physical_model", lambda p: by_stem[Path(p).stem])
    return d


def _argv(d: Path, models: list[PushbroomModel], out: Path, *extra: str) -> list[str]:
    return ["adjust", "pushbroom", "--model", *(str(d / f"{m.name}.XML") for m in models),
            "--points", str(d / "points.csv"), "--observations", str(d / "obs.csv"),
            "--gcp-sigma-xy", "0.2", "--gcp-sigma-h", "0.3", "--no-rpc", "--no-plots", "--quiet",
            "--out", str(out), *extra]  # fmt: skip


def test_look_scale_estimates_a_focal_length_error(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """A 1000 ppm look-angle scale (2.5 px at the edges of the 5000 columns): without
    --look-scale the offsets cannot absorb it (the solve ends implausible, exit 2); with it the
    scale is recovered (measured 915 ± 35 ppm)."""
    strip = long_strip()
    sim = simulate([strip], [_truth(strip, 1000.0)], np.random.default_rng(9),
                   gcp_uv=grid_uv(strip, 4, 6), check_uv=grid_uv(strip, 5, 10, 0.1))  # fmt: skip
    d = _files(tmp_path / "in", sim, [strip], monkeypatch)
    assert main(_argv(d, [strip], tmp_path / "fixed")) == 2
    assert "implausible solution" in capsys.readouterr().err
    assert main(_argv(d, [strip], tmp_path / "out", "--look-scale")) == 0
    rep = json.loads((tmp_path / "out" / "report.json").read_text())
    assert rep["options"]["look_scale"] is True
    assert rep["options"]["parameters"][-1] == "look_scale_ppm"
    img = rep["images"]["strip"]
    v, s = img["parameters"]["look_scale_ppm"], img["sigmas"]["look_scale_ppm"]
    assert abs(v - 1000.0) < 3 * s and v > 10 * s, (v, s)
    for name in ("roll_0_urad", "pitch_0_urad"):
        assert abs(img["parameters"][name] - OFFSETS_URAD[name]) < 3 * img["sigmas"][name], img
    assert rep["checkpoints"]["rmse_px"] < 0.7


def test_groups_make_the_scenes_of_a_strip_share_one_correction(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Two scenes cut from one strip with one true attitude offset: with --groups (both in
    'pass') one correction is estimated from all the GCPs; without, one per scene."""
    strip = long_strip()
    truth = _truth(strip)
    scenes = split_strip(strip, 10500, 1000)
    assert [m.name for m in scenes] == ["strip_s00", "strip_s01"]
    sim = simulate(scenes, split_strip(truth, 10500, 1000), np.random.default_rng(4),
                   gcp_uv=grid_uv(strip, 3, 6), check_uv=grid_uv(strip, 4, 8, 0.1), n_ties=60,
                   reference_model=truth)  # fmt: skip
    d = _files(tmp_path / "in", sim, scenes, monkeypatch)
    groups = d / "groups.csv"
    groups.write_text("image,strip\nstrip_s00,pass\nstrip_s01,pass\n")

    assert main(_argv(d, scenes, tmp_path / "apart")) == 0
    apart = json.loads((tmp_path / "apart" / "report.json").read_text())
    assert [g["images"] for g in apart["groups"]] == [["strip_s00"], ["strip_s01"]]
    assert {im["group"] for im in apart["images"].values()} == {"strip_s00", "strip_s01"}

    assert main(_argv(d, scenes, tmp_path / "shared", "--groups", str(groups))) == 0
    shared = json.loads((tmp_path / "shared" / "report.json").read_text())
    (g,) = shared["groups"]
    assert g["group"] == "pass" and g["images"] == ["strip_s00", "strip_s01"]
    assert g["time_ref_s"] == pytest.approx(0.0, abs=1e-6)  # the strip's middle, between scenes
    assert {im["group"] for im in shared["images"].values()} == {"pass"}
    assert (
        shared["images"]["strip_s00"]["parameters"] == shared["images"]["strip_s01"]["parameters"]
    )
    # every GCP fixes the shared offsets: smaller sigmas than either scene's own (0.30 vs 0.44 µrad)
    for name in ("roll_0_urad", "pitch_0_urad"):
        own = min(grp["sigmas"][name] for grp in apart["groups"])
        assert g["sigmas"][name] < 0.8 * own, (name, g["sigmas"], own)
        assert abs(g["parameters"][name] - OFFSETS_URAD[name]) < 3 * g["sigmas"][name], g
