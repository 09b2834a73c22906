"""``blockgraph adjust frame`` options that no test ran: each one's report.json entry and a visible
effect of it (a CLI that parsed the flag and dropped it would pass report-free tests).

``--self-calibrate`` (a 1 % focal error in the COLMAP model is calibrated away), ``--tukey-c``
(3 rejects and flags more of 3.5–5 px blunders than 4.685), ``--strategy gnc`` (its stages),
``--focal-px`` (``--images`` photos without an EXIF focal length: the cameras get that focal; the
SIFT matching and the incremental reconstruction are replaced by the simulated block's tracks
and poses, the camera set-up from EXIF and the flag runs for real).
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

import blockgraph.features.initialise as initialise
from blockgraph.cli.main import main
from blockgraph.features.initialise import IncrementalModel
from blockgraph.features.tracks import Tracks
from blockgraph.frames.helmert import Similarity3
from blockgraph.simulation.uav import FlightPlan, UavSpec, simulate_uav_block
from blockgraph.simulation.writers import write_uav_block
from tests.cli.uav_session import uav_block_files


def _adjust(d: Path, out: Path, *extra: str) -> dict:
    argv = ["adjust", "frame", "--colmap", str(d / "colmap"), "--gps", str(d / "gps.csv"),
            "--gcps", str(d / "gcp_list.txt"), "--checks", str(d / "check_list.txt"), *extra,
            "--out", str(out), "--no-plots"]  # fmt: skip
    assert main(argv) == 0
    return json.loads((out / "report.json").read_text())


def test_self_calibrate_calibrates_a_wrong_focal_length(tmp_path: Path) -> None:
    sim, d = uav_block_files(tmp_path / "in")
    cams = d / "colmap" / "cameras.txt"
    lines = cams.read_text().splitlines()
    tok = lines[-1].split()  # 1 OPENCV 4000 3000 fx fy cx cy k1 k2 p1 p2
    f_true = float(tok[4])
    assert f_true == pytest.approx(sim.intrinsics.fx_px)
    f_wrong = 1.01 * f_true  # 33 px too long
    tok[4] = tok[5] = repr(f_wrong)
    cams.write_text("\n".join([*lines[:-1], " ".join(tok)]) + "\n")

    fixed = _adjust(d, tmp_path / "fixed")
    assert fixed["options"]["self_calibrate"] is False
    assert fixed["cameras"][0]["fx_px"] == pytest.approx(f_wrong, abs=1e-9)  # held fixed

    cal = _adjust(d, tmp_path / "cal", "--self-calibrate")
    assert cal["options"]["self_calibrate"] is True
    k = cal["cameras"][0]
    # measured: fx 3339.3 for 3333.3 true (from 3366.7); the principal point moves too
    assert abs(k["fx_px"] - f_true) < 0.3 * (f_wrong - f_true), k
    assert abs(k["fy_px"] - f_true) < 0.3 * (f_wrong - f_true), k
    assert (k["cx_px"], k["cy_px"]) != (fixed["cameras"][0]["cx_px"], fixed["cameras"][0]["cy_px"])


@pytest.fixture(scope="module")
def blundered(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The review block with one 3.5–5 px blunder in 15 % of the tie points (image sigma 1 px):
    whitened residuals between Tukey thresholds 3 and 4.685."""
    sim = simulate_uav_block(
        UavSpec(plan=FlightPlan(width_m=120.0, length_m=150.0), n_gcp=4, n_check=8, n_tie=400,
                tie_blunder_fraction=0.15, blunder_px=(3.5, 5.0)),
        seed=11,
    )  # fmt: skip
    return write_uav_block(sim, tmp_path_factory.mktemp("blundered"))


def _zero_weight_ties(out: Path) -> int:
    with (out / "residuals.csv").open() as fh:
        return sum(r["role"] == "tie" and float(r["weight"]) == 0.0 for r in csv.DictReader(fh))


def test_tukey_c_sets_the_rejection_threshold(blundered: Path, tmp_path: Path) -> None:
    default = _adjust(blundered, tmp_path / "c4685")
    tight = _adjust(blundered, tmp_path / "c3", "--tukey-c", "3")
    assert default["options"]["tukey_c"] == 4.685 and tight["options"]["tukey_c"] == 3.0
    # measured: 55 tie rays at weight 0 with c = 3, 17 with 4.685; flagged 46 and 35
    n3, n4 = _zero_weight_ties(tmp_path / "c3"), _zero_weight_ties(tmp_path / "c4685")
    assert n3 > n4 + 20, (n3, n4)
    assert len(tight["outliers"]) > len(default["outliers"])


def test_strategy_gnc_runs_gtsam_gnc(blundered: Path, tmp_path: Path) -> None:
    schedule = _adjust(blundered, tmp_path / "schedule")
    gnc = _adjust(blundered, tmp_path / "gnc", "--strategy", "gnc")
    assert schedule["options"]["strategy"] == "schedule"
    assert [s["loss"] for s in schedule["stages"]] == ["none", "huber", "tukey"]
    assert gnc["options"]["strategy"] == "gnc"
    assert [s["loss"] for s in gnc["stages"]] == ["none", "gnc-tls"]


# --focal-px: the photos have no EXIF, so only the flag gives a focal length.
SIM = Similarity3(2.0, np.diag([1.0, -1.0, -1.0]), np.array([5.0, -3.0, 20.0]))


def _photo_folder(tmp: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    from PIL import Image

    from tests.uav.blocks import make_block
    from tests.uav.test_cli_adjust_frame import _write_inputs

    truth = make_block(seed=9, n_strips=2, n_per_strip=6, n_points=300, n_gcp=4, n_check=3)
    b = truth.block
    _write_inputs(tmp, truth, b, SIM)  # gps.csv, gcp_list.txt (and a COLMAP model, unused)
    (tmp / "images").mkdir()
    cam = b.cameras[0]
    for nm in b.image_names:  # blank photos of the camera's size, without EXIF
        Image.new("L", (cam.width_px, cam.height_px)).save(tmp / "images" / nm)
    tie = b.tie_mask[b.obs_point]
    track_of = np.cumsum(b.tie_mask) - 1
    tracks = Tracks(
        track_of[b.obs_point[tie]],
        b.obs_image[tie].astype(np.int64),
        np.arange(int(tie.sum()), dtype=np.int64),
        b.obs_uv_px[tie],
    )
    order = np.argsort(b.image_names)  # parts_from_images lists the photos sorted by name
    assert (order == np.arange(b.n_images)).all()

    def match_images(grays, names, cameras, positions_enu, options=None):
        assert list(names) == list(b.image_names)
        return tracks, [(0, 1, 100)]

    def reconstruct(tracks_, cameras, pair_stats, **kw):
        return IncrementalModel(
            np.arange(b.n_images, dtype=np.int64),
            SIM.inverse().apply_rotation(truth.rotations),
            SIM.inverse().apply(truth.centres),
            SIM.inverse().apply(truth.points[b.tie_mask]),
        )

    monkeypatch.setattr(initialise, "match_images", match_images)
    monkeypatch.setattr(initialise, "reconstruct", reconstruct)
    return tmp


def _images_argv(tmp: Path, out: str, *extra: str) -> list[str]:
    return ["adjust", "frame", "--images", str(tmp / "images"), "--gps", str(tmp / "gps.csv"),
            "--gcps", str(tmp / "gcp_list.txt"), *extra, "--no-plots", "--out", str(tmp / out)]  # fmt: skip


def test_focal_px_gives_photos_without_exif_their_focal_length(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    d = _photo_folder(tmp_path, monkeypatch)
    assert main(_images_argv(d, "none")) == 2
    assert "no focal length in EXIF; pass --focal-px" in capsys.readouterr().err
    assert main(_images_argv(d, "out", "--focal-px", "1002.5")) == 0
    rep = json.loads((d / "out" / "report.json").read_text())
    assert rep["options"]["input"] == "images" and rep["options"]["self_calibrate"] is False
    k = rep["cameras"][0]
    assert k["fx_px"] == 1002.5 and k["fy_px"] == 1002.5  # the flag's focal, held fixed
    assert (k["cx_px"], k["cy_px"]) == (599.5, 449.5)  # an ideal camera of the 1200 x 900 photos
    assert rep["matching"]["n_registered"] == 12
