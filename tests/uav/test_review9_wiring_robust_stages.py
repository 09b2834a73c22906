"""The robust schedule's thresholds matter: the Huber stage uses ``huber_k``, the Tukey stage
``tukey_c`` (solvers/frame_adjust.stage_losses). A schedule that used ``tukey_c`` for every stage
passed every test before.

Weights of a residual of whitened norm ``s``: Huber ``min(1, k / s)``, Tukey
``(1 − (s / c)²)²`` for ``s ≤ c``, else 0 (rejected). Note that the *outlier flag* is another
test, ``s > sqrt(χ²₂(outlier_probability))`` (3.72 for 0.999, whatever the loss: module docstring
of solvers/frame_adjust), so a 4σ residual is flagged with either Tukey threshold; ``tukey_c``
decides whether it is rejected (weight 0) or kept down-weighted.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from blockgraph.factors.frame import DEFAULT_HUBER_K, DEFAULT_TUKEY_C, RobustLoss
from blockgraph.solvers.frame_adjust import (
    FrameAdjustOptions,
    StageReport,
    Termination,
    adjust_frame_block,
    assemble_frame_result,
    stage_losses,
)
from tests.uav.blocks import make_block


def test_each_stage_has_its_own_threshold() -> None:
    opts = FrameAdjustOptions(huber_k=1.5, tukey_c=3.5)
    stages = stage_losses(opts)
    assert [(s.image, s.threshold) for s in stages] == [
        (RobustLoss.NONE, 3.5),  # (unused by L2)
        (RobustLoss.HUBER, 1.5),
        (RobustLoss.TUKEY, 3.5),
    ]
    huber = stage_losses(FrameAdjustOptions(robust=RobustLoss.HUBER))
    assert [s.image for s in huber] == [RobustLoss.NONE, RobustLoss.HUBER]
    assert huber[-1].threshold == DEFAULT_HUBER_K and huber[-1].gps is RobustLoss.HUBER


@pytest.fixture(scope="module")
def exact():
    """A block without image noise at its true state, and one tie observation (of a point seen
    in several images) to displace by a known number of sigmas (obs sigma 1 px)."""
    truth = make_block(seed=4, n_strips=2, n_per_strip=5, n_points=200, noise_px=0.0)
    b = truth.block.with_poses(truth.rotations, truth.centres, truth.points)
    counts = np.bincount(b.obs_point, minlength=b.n_points)
    k = int(np.flatnonzero(b.tie_mask[b.obs_point] & (counts[b.obs_point] >= 6))[0])
    return truth, b, k


def _weights_at_truth(b, k: int, shift_px: float, opts: FrameAdjustOptions):
    """The final-stage weight and flag of observation ``k`` moved ``shift_px`` along columns, the
    block at its true state (residual = the shift exactly)."""
    uv = b.obs_uv_px.copy()
    uv[k, 0] += shift_px
    bb = replace(b, obs_uv_px=uv)
    res = assemble_frame_result(
        bb, opts, np.arange(bb.obs_image.size), np.flatnonzero(bb.has_gps),
        np.flatnonzero(bb.gcp_mask), bb.world_from_cam_rotation, bb.centre_enu, bb.points_enu,
        bb.cameras, (StageReport("tukey", 1, 0.0, 0.0),), Termination.CONVERGED, 0.0,
    )  # fmt: skip
    assert abs(res.obs_residual_px[k, 0] - shift_px) < 1e-6
    others = np.delete(np.arange(bb.obs_image.size), k)
    assert np.all(res.obs_weight[others] == 1.0)  # zero residual elsewhere
    return float(res.obs_weight[k]), bool(res.obs_outlier[k])


def test_huber_stage_weights_a_3_sigma_residual_by_huber_k(exact) -> None:
    _, b, k = exact
    w, _ = _weights_at_truth(b, k, 3.0, FrameAdjustOptions(robust=RobustLoss.HUBER))
    assert w == pytest.approx(DEFAULT_HUBER_K / 3.0, rel=1e-9)  # 0.448; tukey_c would give 1
    w, _ = _weights_at_truth(b, k, 3.0, FrameAdjustOptions(robust=RobustLoss.HUBER, huber_k=2.0))
    assert w == pytest.approx(2.0 / 3.0, rel=1e-9)


def test_tukey_c_decides_whether_a_4_sigma_residual_is_rejected(exact) -> None:
    _, b, k = exact
    w3, flag3 = _weights_at_truth(b, k, 4.0, FrameAdjustOptions(tukey_c=3.0))
    w4, flag4 = _weights_at_truth(b, k, 4.0, FrameAdjustOptions())
    assert w3 == 0.0  # beyond c = 3: rejected
    assert w4 == pytest.approx((1 - (4.0 / DEFAULT_TUKEY_C) ** 2) ** 2, rel=1e-9)  # 0.073: kept
    assert flag3 and flag4  # 4 > 3.72 (χ²₂ at 0.999) in both


def test_tukey_c_rejects_a_moderate_blunder_in_the_solve(exact) -> None:
    """The same in a full solve from a perturbed start: a 4 px blunder on one ray of a point seen
    in ≥ 6 images ends with a residual near 4 px, rejected with c = 3 and kept (down-weighted)
    with 4.685; the Huber stage before either shows it at huber_k / s."""
    truth, b, k = exact
    uv = truth.block.obs_uv_px.copy()
    uv[k, 0] += 4.0
    start = replace(truth.block, obs_uv_px=uv)
    tight = adjust_frame_block(start, FrameAdjustOptions(tukey_c=3.0))
    loose = adjust_frame_block(start, FrameAdjustOptions())
    s_tight = np.linalg.norm(tight.obs_residual_px[k])
    s_loose = np.linalg.norm(loose.obs_residual_px[k])
    assert 3.0 < s_tight and 3.0 < s_loose < DEFAULT_TUKEY_C, (s_tight, s_loose)
    assert tight.obs_weight[k] == 0.0
    assert loose.obs_weight[k] > 0.01
    huber = adjust_frame_block(start, FrameAdjustOptions(robust=RobustLoss.HUBER))
    s = np.linalg.norm(huber.obs_residual_px[k])
    assert huber.obs_weight[k] == pytest.approx(DEFAULT_HUBER_K / s, rel=1e-9)
