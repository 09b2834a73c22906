"""A frame block whose only control is GCPs on a line is refused before solving, naming them
(review 10, defect 6). Before: ``adjust frame --colmap ... --gcps line3.txt`` (3 GCPs 0.03 m off a
44 m line, no GPS) gave two "weak datum" warnings, stopped at the iteration limit with check
points 7.3 m / 107 px off, exit 0 — satellite and pushbroom blocks stop with an
UnderconstrainedError in that case."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from blockgraph.errors import UnderconstrainedError
from blockgraph.graphs.frame_block import (
    COLLINEAR_RATIO,
    build_frame_graph,
    check_datum_after_weights,
    collinear_spread,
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
    out = replace(b, control_enu=ctrl)
    return out if gps else replace(out, gps_enu=np.full_like(b.gps_enu, np.nan))


def test_collinear_gcps_without_gps_are_refused_naming_them() -> None:
    block = _on_a_line(0.03)
    names = [block.point_names[j] for j in np.flatnonzero(block.gcp_mask)]
    with pytest.raises(UnderconstrainedError, match=r"the datum is not fixed: the 3 GCPs \((.+)\) lie on a line — 0.0\d+ m rms across it vs \d+(\.\d+)? m along it \(below 1%\) — and no image has GPS: nothing fixes the block's rotation about that line") as exc:  # fmt: skip
        adjust_frame_block(block)
    assert all(n in str(exc.value) for n in names) and exc.value.free == ["datum.rotation"]
    assert "Add GCPs off the line" in str(exc.value) and "--gps" in str(exc.value)


def test_gcps_off_the_line_or_gps_keep_the_block() -> None:
    """The test is relative to the GCPs' spread: a few per cent across the line is a datum (weak,
    warned about), and GPS centres fix the roll whatever the GCPs."""
    build_frame_graph(_on_a_line(3.0))  # 3 % of the spread along the line
    build_frame_graph(_on_a_line(0.03, gps=True))
    build_frame_graph(_on_a_line(0.03, n_gcp=4))  # a fourth GCP where it is (off the line)
    assert collinear_spread([[0, 0, 0], [10, 0, 0], [20, 0.5 * COLLINEAR_RATIO, 0]]) is not None
    assert collinear_spread([[0, 0, 0], [10, 0, 0], [20, 5 * COLLINEAR_RATIO * 20, 0]]) is None


def test_the_robust_solve_keeping_collinear_gcps_only_is_refused() -> None:
    block = _on_a_line(0.03, n_gcp=4)
    g = np.flatnonzero(block.gcp_mask)
    w_gcp = np.zeros(block.n_points)
    w_gcp[g[:3]] = 1.0  # the fourth (off the line) rejected
    with pytest.raises(UnderconstrainedError, match=r"rejected the control that fixes the datum: GCP .*\(the kept GCPs lie on a line, 0.0\d+ m rms across it"):  # fmt: skip
        check_datum_after_weights(block, np.ones(block.obs_image.size), np.zeros(block.n_images), w_gcp)  # fmt: skip
    w_gcp[g[3]] = 1.0
    check_datum_after_weights(block, np.ones(block.obs_image.size), np.zeros(block.n_images), w_gcp)  # fmt: skip
