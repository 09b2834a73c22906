"""Check-point intersection and statistics (review of the COPR kite block: one blundered mark of
gcp04 among 3 made the intersection drop the good ray, and rejected marks inflated rmse_px)."""

from __future__ import annotations

import csv
import json
from dataclasses import replace

import numpy as np
import pytest

from blockgraph.analysis.frame_report import frame_accuracy, write_frame_outputs
from blockgraph.solvers.frame_adjust import adjust_frame_block
from tests.uav.blocks import make_block


@pytest.fixture(scope="module")
def adjusted():
    t = make_block(seed=11, n_strips=3, n_per_strip=6, n_points=300, n_gcp=6, n_check=20)
    return adjust_frame_block(t.block)


def _with_blunder(res, k: int, offset_px):
    """Check-point marks never enter the solve: moving one changes only the analysis."""
    uv = res.block.obs_uv_px.copy()
    uv[k] += offset_px
    return replace(res, block=replace(res.block, obs_uv_px=uv))


def test_one_blunder_among_three_rays_is_the_ray_dropped(adjusted):
    b = adjusted.block
    counts = np.bincount(b.obs_point, minlength=b.n_points)
    three = np.flatnonzero(b.check_mask & (counts == 3))
    assert three.size >= 2
    clean = frame_accuracy(adjusted)
    row = {int(j): q for q, j in enumerate(clean.points)}
    n_cases = 0
    for j in three.tolist():
        for k in np.flatnonzero(b.obs_point == j).tolist():
            for mag in (300.0, 1000.0):
                for ang in np.deg2rad([0.0, 135.0]):
                    acc = frame_accuracy(
                        _with_blunder(adjusted, k, mag * np.array([np.cos(ang), np.sin(ang)]))
                    )
                    assert np.flatnonzero(acc.rejected_obs).tolist() == [k]
                    # the check reads as without the blunder (the two good rays)
                    assert np.linalg.norm(acc.d_enu[row[j]] - clean.d_enu[row[j]]) < 0.3
                    n_cases += 1
    assert n_cases == 24  # dropping the worst ray of the 3-ray intersection failed 9 of these


def test_pixel_statistics_over_the_marks_used_and_csv_flags(adjusted, tmp_path):
    b = adjusted.block
    counts = np.bincount(b.obs_point, minlength=b.n_points)
    j = int(np.flatnonzero(b.check_mask & (counts == 3))[0])
    k = int(np.flatnonzero(b.obs_point == j)[0])
    res = _with_blunder(adjusted, k, np.array([2000.0, -500.0]))
    acc = frame_accuracy(res)
    assert acc.checkpoints.max_px < 5.0  # the 2062 px mark is not in the statistics
    assert acc.checkpoints.n_observations == frame_accuracy(adjusted).checkpoints.n_observations - 1
    rep = write_frame_outputs(res, tmp_path, "EPSG:4979", {}, {"total_s": 0.0}, plots=False)
    chk = rep["checkpoints"]
    assert chk["n_excluded_observations"] == 1 and chk["excluded_max_px"] > 2000.0
    assert chk["n_excluded_far_outside_image"] == 0  # 2062 px: a blunder inside the image's reach
    assert chk["excluded"] == [{"image": b.image_names[b.obs_image[k]], "point": b.point_names[j]}]
    listed = {(o["image"], o["point"]) for o in rep["outliers"]}
    with (tmp_path / "residuals.csv").open() as fh:
        flagged = {(r["image"], r["point"]) for r in csv.DictReader(fh) if r["outlier"] == "true"}
    assert flagged == listed and (b.image_names[b.obs_image[k]], b.point_names[j]) in flagged
    assert json.loads((tmp_path / "report.json").read_text())["checkpoints"] == chk


def test_arrow_scale_and_plot_legend(adjusted, tmp_path):
    """COPR: GCPs over ~40 m, kite cameras over a few metres, errors 1.4-5 m: arrows were scaled
    by the camera span to nothing (legend 'x0')."""
    from blockgraph.analysis.frame_report import _plot, arrow_scale

    scale, ref = arrow_scale(40.0, 4.8)
    assert 4.8 * scale == pytest.approx(4.0) and ref == 2.0
    assert arrow_scale(0.0, 0.0)[0] > 0 and arrow_scale(100.0, 0.013)[1] == pytest.approx(0.01)
    import matplotlib.pyplot as plt

    seen = {}
    real_savefig = plt.Figure.savefig

    def spy(fig, path, **kw):
        ax = fig.axes[0]
        seen["legend"] = [t.get_text() for t in ax.get_legend().get_texts()]
        return real_savefig(fig, path, **kw)

    plt.Figure.savefig = spy
    try:
        _plot(adjusted, frame_accuracy(adjusted), tmp_path / "r.png")
    finally:
        plt.Figure.savefig = real_savefig
    gcp = "gcp error, intersected − surveyed (x"
    gps = "GPS residual, GPS − estimated centre (x"  # each arrow's sign stated (review 10)
    assert any(t.startswith(gcp) and not t.startswith(gcp + "0)") for t in seen["legend"])
    assert any(t.startswith(gps) for t in seen["legend"])
    # each scale with its reference length (the arrows' keys, once drawn over the data)
    assert any(t.startswith(gcp) and " m drawn as " in t for t in seen["legend"])
    assert any(t.startswith(gps) and " m drawn as " in t for t in seen["legend"])


def test_an_excluded_mark_whose_surveyed_point_is_behind_the_camera_is_counted_apart(adjusted):
    """Its pixel distance is meaningless (NaN behind the camera, 1e14 px just in front of its
    plane): counted in n_excluded_far_outside_image, not in excluded_max_px (review 9)."""
    from blockgraph.analysis.frame_report import _excluded
    from blockgraph.graphs.observations import PointRole

    b = adjusted.block
    counts = np.bincount(b.obs_point, minlength=b.n_points)
    j = int(np.flatnonzero(b.check_mask & (counts == 3))[0])
    k = int(np.flatnonzero(b.obs_point == j)[0])
    res = _with_blunder(adjusted, k, np.array([2000.0, -500.0]))  # that mark is excluded
    near = _excluded(frame_accuracy(res), res.block, PointRole.CHECK)
    assert near["n_excluded_observations"] == 1 and near["n_excluded_far_outside_image"] == 0
    assert near["excluded_max_px"] > 2000.0
    ctrl = res.block.control_enu.copy()
    ctrl[j, 2] = res.centre_enu[:, 2].max() + 5000.0  # surveyed 5 km above every camera: behind
    far = _excluded(frame_accuracy(replace(res, block=replace(res.block, control_enu=ctrl))), res.block, PointRole.CHECK)  # fmt: skip
    assert far["n_excluded_observations"] >= 1 and far["n_excluded_far_outside_image"] >= 1
    assert far["excluded_max_px"] is None or far["excluded_max_px"] <= 10 * np.hypot(
        b.cameras[0].width_px, b.cameras[0].height_px
    )
