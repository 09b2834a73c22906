"""GTSAM's C++ ``CheiralityException: Landmark p3572 behind Camera x0`` lines kept off the
console (review 9, defect 1).

Before: a self-calibrating adjustment of the COPR kite block printed 3,098 such lines on stdout
(``GeneralSFMFactor2`` writes one to ``std::cout`` for each evaluation with the point behind the
camera, LM trial steps included). Now :class:`BehindCameraLog` redirects file descriptor 1
around the GTSAM calls and the solver logs one warning with the block's names.
"""

from __future__ import annotations

import logging
import os
from dataclasses import replace

import gtsam
import numpy as np
import pytest

from blockgraph.factors.frame import BehindCameraLog
from blockgraph.solvers.frame_adjust import FrameAdjustOptions, RobustStrategy, adjust_frame_block
from tests.uav.blocks import make_block


def _block_with_point_above_the_flight():
    """A small block whose point names differ from GTSAM's key texts (``tie_7`` for ``p7``), with
    one well-observed tie point started 100 m above the cameras: behind each that sees it."""
    b = make_block(seed=5, n_strips=2, n_per_strip=4, n_points=200, n_gcp=5, n_check=0).block
    b = replace(b, point_names=tuple(f"tie_{j}" for j in range(b.n_points)))
    counts = np.bincount(b.obs_point, minlength=b.n_points)
    j = int(np.flatnonzero(b.tie_mask & (counts >= 3))[0])
    pts = b.points_enu.copy()
    pts[j, 2] = b.centre_enu[:, 2].max() + 100.0
    return b.with_poses(b.world_from_cam_rotation, b.centre_enu, pts), j


def _behind_warnings(caplog: pytest.LogCaptureFixture) -> list[str]:
    return [
        r.getMessage()
        for r in caplog.records
        if r.levelno == logging.WARNING and "behind its camera" in r.getMessage()
    ]


@pytest.mark.parametrize("strategy", [RobustStrategy.SCHEDULE, RobustStrategy.GNC])
def test_self_calibration_with_a_point_behind_the_cameras_prints_no_cpp_text(
    strategy: RobustStrategy, capfd: pytest.CaptureFixture[str], caplog: pytest.LogCaptureFixture
) -> None:
    block, j = _block_with_point_above_the_flight()
    caplog.set_level(logging.WARNING)
    res = adjust_frame_block(
        block, FrameAdjustOptions(self_calibrate=True, strategy=strategy, max_iterations=30)
    )
    out, err = capfd.readouterr()
    assert "CheiralityException" not in out and "CheiralityException" not in err
    assert "Landmark" not in out
    said = _behind_warnings(caplog)
    assert len(said) == 1, said  # one summary, whatever the number of stages
    w = said[0]
    assert "evaluations of reprojection factors met a point behind its camera" in w
    # the block's names, not GTSAM's keys
    assert f"point tie_{j} in img_" in w and f" p{j} " not in w and " x0" not in w, w
    seen_by = block.obs_point == j
    assert res.obs_used[seen_by].all()
    # the point stays behind (every factor of it has a zero Jacobian there): said so, named
    assert (~np.isfinite(res.obs_residual_px[seen_by]).all(axis=1)).all()
    assert f"at the solution {int(seen_by.sum())} observations are behind their camera" in w
    assert f"tie_{j}" in w.split("at the solution")[1]


def test_no_summary_when_no_point_is_behind(
    capfd: pytest.CaptureFixture[str], caplog: pytest.LogCaptureFixture
) -> None:
    b = make_block(seed=5, n_strips=2, n_per_strip=4, n_points=200, n_gcp=5, n_check=0).block
    caplog.set_level(logging.WARNING)
    adjust_frame_block(b, FrameAdjustOptions(self_calibrate=True, max_iterations=30))
    assert "CheiralityException" not in capfd.readouterr().out
    assert _behind_warnings(caplog) == []


def _behind_factor_values() -> tuple[gtsam.NonlinearFactor, gtsam.Values]:
    cal = gtsam.Cal3DS2(1000.0, 1000.0, 0.0, 500.0, 400.0, 0.0, 0.0, 0.0, 0.0)
    f = gtsam.GeneralSFMFactor2Cal3DS2(
        np.array([1.0, 2.0]),
        gtsam.noiseModel.Isotropic.Sigma(2, 1.0),
        gtsam.symbol("x", 1),
        gtsam.symbol("p", 2),
        gtsam.symbol("k", 0),
    )
    v = gtsam.Values()
    v.insert(gtsam.symbol("x", 1), gtsam.Pose3())
    v.insert(gtsam.symbol("p", 2), np.array([0.0, 0.0, -5.0]))  # behind the camera
    v.insert(gtsam.symbol("k", 0), cal)
    return f, v


def test_capture_counts_names_and_passes_other_text_on(capfd: pytest.CaptureFixture[str]) -> None:
    f, v = _behind_factor_values()
    log = BehindCameraLog()
    with log.capture():
        for _ in range(500):
            f.error(v)
        print("python text")
        os.write(1, b"other C-level text\n")
    out, _ = capfd.readouterr()
    assert "CheiralityException" not in out
    assert "python text" in out and "other C-level text" in out  # not ours to hide
    assert log.n_evaluations == 500 and log.points == {"p2"} and dict(log.per_image) == {"x1": 500}
    s = log.summary(["a.jpg", "b.jpg"], ["g", "h", "tie_2"])
    assert s is not None and "500 evaluations" in s and "point tie_2 in b.jpg" in s
    assert BehindCameraLog().summary(["a.jpg"], ["g"]) is None


def test_capture_restores_stdout_when_the_body_raises(capfd: pytest.CaptureFixture[str]) -> None:
    f, v = _behind_factor_values()
    log = BehindCameraLog()
    with pytest.raises(RuntimeError, match="boom"):
        with log.capture():
            f.error(v)
            raise RuntimeError("boom")
    print("after", flush=True)
    out, _ = capfd.readouterr()
    assert "after" in out and "CheiralityException" not in out
    assert log.n_evaluations == 1


def test_overlapping_captures_in_threads_keep_descriptor_1(
    capfd: pytest.CaptureFixture[str],
) -> None:
    """Descriptor 1 is the process's: two captures overlapping in threads (threaded Dask workers)
    must leave it where it was and lose no line (review 9: an unlocked redirect could leave fd 1
    on a deleted temporary file, every later write vanishing)."""
    import threading

    f, v = _behind_factor_values()
    before = os.fstat(1)
    logs = [BehindCameraLog() for _ in range(2)]
    inside = threading.Barrier(2)

    def run(log: BehindCameraLog) -> None:
        with log.capture():
            inside.wait()  # both bodies run at once
            for _ in range(200):
                f.error(v)
            inside.wait()

    threads = [threading.Thread(target=run, args=(lg,)) for lg in logs]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    after = os.fstat(1)
    assert (after.st_dev, after.st_ino) == (before.st_dev, before.st_ino)
    os.write(1, b"still visible\n")
    out, _ = capfd.readouterr()
    assert "still visible" in out and "CheiralityException" not in out
    assert sum(lg.n_evaluations for lg in logs) == 400  # counted by the capture that redirected
