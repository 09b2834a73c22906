"""A frame block whose only control is GCPs on a line is refused before solving, naming them
(review 10, defect 6). Before: ``adjust frame --colmap ... --gcps line3.txt`` (3 GCPs 0.03 m off a
44 m line, no GPS) gave two "weak datum" warnings, stopped at the iteration limit with check
points 7.3 m / 107 px off, exit 0 — satellite and pushbroom blocks stop with an
UnderconstrainedError in that case. The rule (review of a68c427) is the one collinearity test,
``control_line``: refused when the spread across the line is below the GCPs' sigma (warned about
below 2 sigmas); a long corridor's GCPs a metre either side of its centre line (less than 1 % of
their spread along it) solve."""

from __future__ import annotations

import logging
from dataclasses import replace

import numpy as np
import pytest

from blockgraph.analysis.frame_report import frame_accuracy
from blockgraph.errors import UnderconstrainedError
from blockgraph.graphs.frame_assembly import collinear_axis
from blockgraph.graphs.frame_block import (
    COLLINEAR_SIGMAS,
    FREE_ROLL_SIGMAS,
    PointRole,
    build_frame_graph,
    check_datum_after_weights,
    control_line,
)
from blockgraph.solvers.frame_adjust import adjust_frame_block
from tests.uav.blocks import make_block


def _on_a_line(across_m: float, n_gcp: int = 3, gps: bool = False):
    """A block with ``n_gcp`` GCPs, the first three surveyed on a line (the third ``across_m``
    off it), the others where they are; without GPS unless ``gps``."""
    b = make_block(seed=3, n_strips=3, n_per_strip=6, n_points=300, n_gcp=n_gcp, n_check=2).block
    g = np.flatnonzero(b.gcp_mask)
    ctrl = b.control_enu.copy()
    a, c = ctrl[g[0]], ctrl[g[1]]
    d = (c - a) / np.linalg.norm(c - a)
    off = np.cross(d, [0.0, 0.0, 1.0])
    ctrl[g[2]] = a + 0.4 * (c - a) + across_m * off / np.linalg.norm(off)
    # the review's sigmas: 2 cm horizontal, 5 cm vertical
    sh, sv = np.full(b.n_points, 0.02), np.full(b.n_points, 0.05)
    out = replace(b, control_enu=ctrl, control_sigma_h_m=sh, control_sigma_v_m=sv)
    return out if gps else replace(out, gps_enu=np.full_like(b.gps_enu, np.nan))


def test_collinear_gcps_without_gps_are_refused_naming_them() -> None:
    block = _on_a_line(0.03)
    names = [block.point_names[j] for j in np.flatnonzero(block.gcp_mask)]
    with pytest.raises(UnderconstrainedError, match=r"the datum is not fixed: the 3 GCPs \((.+)\) lie on a line — 0.0\d+ m rms across it vs \d+(\.\d+)? m along it, below their sigma \(0.05 m\) — and no image has GPS: nothing beyond the GCPs' noise fixes the block's rotation about that line") as exc:  # fmt: skip
        adjust_frame_block(block)
    assert all(n in str(exc.value) for n in names) and exc.value.free == ["datum.rotation"]
    assert "Add GCPs off the line" in str(exc.value) and "--gps" in str(exc.value)


def test_gcps_off_the_line_or_gps_keep_the_block() -> None:
    """The test is relative to the GCPs' sigmas: a spread across the line of a few sigmas is a
    datum, and GPS centres fix the roll whatever the GCPs (then the weak-datum warning)."""
    build_frame_graph(_on_a_line(3.0))
    build_frame_graph(_on_a_line(0.5))  # 0.24 m rms across, 0.5 % of that along: 5 sigmas
    build_frame_graph(_on_a_line(0.15))  # 0.07 m rms across, 1.4 sigmas: weak (warned), solved
    build_frame_graph(_on_a_line(0.03, gps=True))
    build_frame_graph(_on_a_line(0.03, n_gcp=4))  # a fourth GCP where it is (off the line)


def test_control_line_is_the_one_rule() -> None:
    pts = [[0, 0, 0], [100, 0, 0], [200, 0.0, 0]]
    # 3 positions, one d across: rms across d * sqrt(2) / 3
    for d, sig, collinear in ((0.1, 0.05, True), (0.3, 0.05, False), (3.0, 1.1, True)):
        p = np.array(pts, float)
        p[1, 1] = d
        line = control_line(p, np.full(3, sig))
        assert (line is not None) is collinear
        assert (collinear_axis(p, np.full(3, sig)) is not None) is collinear
        if line is not None:
            assert line.across_m == pytest.approx(d * np.sqrt(2) / 3, rel=1e-3)
            assert line.across_m < COLLINEAR_SIGMAS * line.sigma_m
            assert abs(line.direction[0]) > 0.999 and line.sigma_m == pytest.approx(sig)
    # the sigma is that of the direction a rotation about the line moves them: vertical for a
    # spread across it on the ground, horizontal for one in height
    p = np.array(pts, float)
    p[1, 1] = 0.3
    assert control_line(p, 0.02, 0.02) is None
    line = control_line(p, 0.02, 0.1)
    assert line is not None and line.sigma_m == pytest.approx(0.1) and not line.roll_free  # weak
    line = control_line(p, 0.02, 0.2)
    assert line is not None and line.roll_free and line.across_m < FREE_ROLL_SIGMAS * 0.2
    p = np.array(pts, float)
    p[1, 2] = 0.3
    assert control_line(p, 0.02, 0.1) is None
    assert control_line(p, 0.1, 0.02) is not None
    assert control_line(p[:2], np.full(2, 1.0)) is None
    # sigmas that fix no tilt at all (50 m vertical): collinearity is not what frees the datum
    p = np.array(pts, float) / 20.0
    p[1, 1] = 2.5
    line = control_line(p, 3.0, 50.0)
    assert line is not None and not line.roll_free


def test_horizontal_only_gcps_on_a_line_are_warned_not_refused(caplog) -> None:
    """GCPs with a 50 m vertical sigma (hand-held GPS, Z = 0: the real COPR kite block) fix no
    tilt wherever they lie; on a line the block is warned about (weak datum), as before a68c427."""
    b = _on_a_line(0.03)
    b = replace(b, control_sigma_h_m=np.full(b.n_points, 3.0), control_sigma_v_m=np.full(b.n_points, 50.0))  # fmt: skip
    with caplog.at_level(logging.WARNING, logger="blockgraph.graphs.frame_block"):
        build_frame_graph(b, warn_weak_datum=True)
    assert sum("weak datum" in r.getMessage() for r in caplog.records) == 1


def test_corridor_gcps_a_metre_either_side_of_its_line_solve() -> None:
    """The reviewer's corridor: one 30-image strip (522 m), no GPS, 8 GCPs (2 cm) alternating 1 m
    either side of its centre line (spread across it under 1 % of that along it), 12 check points
    50 m off the line. Refused by a68c427's ratio rule; solvable (before: 3.5 cm plane, 25 cm
    height)."""
    t = make_block(seed=5, n_strips=1, n_per_strip=30, n_points=4000, n_gcp=0, n_check=0)
    b, pts = t.block, t.points
    cnt = np.bincount(b.obs_point, minlength=b.n_points)
    xc = float(np.median(t.centres[:, 0]))
    y0, y1 = float(t.centres[:, 1].min()), float(t.centres[:, 1].max())
    roles, ctrl = list(b.point_roles), np.full_like(b.control_enu, np.nan)

    def pick(x: float, y: float, role: PointRole) -> int:
        j = int(np.argmin(np.hypot(pts[:, 0] - x, pts[:, 1] - y) + 1e3 * (cnt < 4)))
        roles[j], ctrl[j] = role, pts[j]
        return j

    gcps = [pick(xc + (1.0 if k % 2 else -1.0), y, PointRole.GCP) for k, y in enumerate(np.linspace(y0, y1, 8))]  # fmt: skip
    for y in np.linspace(y0 + 20, y1 - 20, 6):
        for side in (-50.0, 50.0):
            pick(xc + side, y, PointRole.CHECK)
    b = replace(b, point_roles=tuple(roles), control_enu=ctrl, gps_enu=np.full_like(b.gps_enu, np.nan))  # fmt: skip
    s = np.linalg.svd(ctrl[gcps] - ctrl[gcps].mean(axis=0), compute_uv=False)
    assert s[1] / s[0] < 0.01  # what a68c427 refused
    r = adjust_frame_block(b)
    acc = frame_accuracy(r).checkpoints
    assert r.termination.name == "CONVERGED" and acc.count == 12
    assert acc.rmse_plane_m < 0.06 and acc.rmse_h_m < 0.4


def test_the_robust_solve_keeping_collinear_gcps_only_is_refused() -> None:
    block = _on_a_line(0.03, n_gcp=4)
    g = np.flatnonzero(block.gcp_mask)
    w_gcp = np.zeros(block.n_points)
    w_gcp[g[:3]] = 1.0  # the fourth (off the line) rejected
    with pytest.raises(UnderconstrainedError, match=r"rejected the control that fixes the datum: GCP .*\(the kept GCPs lie on a line, 0.0\d+ m rms across it"):  # fmt: skip
        check_datum_after_weights(block, np.ones(block.obs_image.size), np.zeros(block.n_images), w_gcp)  # fmt: skip
    w_gcp[g[3]] = 1.0
    check_datum_after_weights(block, np.ones(block.obs_image.size), np.zeros(block.n_images), w_gcp)  # fmt: skip
