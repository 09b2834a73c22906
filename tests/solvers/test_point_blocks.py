"""invert_point_blocks: a strong prior on one axis is not a singular point; one ray is."""

from __future__ import annotations

import numpy as np
import pytest

from blockgraph.errors import UnderconstrainedError
from blockgraph.solvers.schur import invert_point_blocks


def _ray_info(directions: list[list[float]], w: float = 1.0) -> np.ndarray:
    """Information of rays (each fixes the two coordinates across its direction)."""
    h = np.zeros((3, 3))
    for d in directions:
        u = np.asarray(d, dtype=float) / np.linalg.norm(d)
        h += w * (np.eye(3) - np.outer(u, u))
    return h


def test_a_tight_gcp_prior_is_determined_and_inverted_accurately() -> None:
    """Before: a GCP with sigma_xy 1e-12 m (information 1e24 against the rays' ~1) was "not
    determined by its observations and priors"."""
    rays = _ray_info([[0.3, 0.0, -1.0], [-0.3, 0.1, -1.0]])
    prior = np.diag([1e24, 1e24, 1.0])
    h = (rays + prior)[None]
    inv = invert_point_blocks(h, ["gcp_0003"])
    assert np.allclose(inv[0] @ h[0], np.eye(3), atol=1e-9)


def test_a_single_ray_point_is_still_named() -> None:
    h = _ray_info([[0.2, 0.1, -1.0]])[None] * 1e6
    with pytest.raises(UnderconstrainedError, match=r"not determined.*tie_7"):
        invert_point_blocks(h, ["tie_7"])
    # and a point without any information on one axis
    with pytest.raises(UnderconstrainedError, match="tie_8"):
        invert_point_blocks(np.diag([1.0, 1.0, 0.0])[None], ["tie_8"])


@pytest.mark.parametrize("angle_rad", [1e-5, 1e-6])
def test_nearly_parallel_vertical_rays_are_still_named(angle_rad: float) -> None:
    """Review: scaling the block to a unit diagonal alone passed two near-nadir rays 1e-5 rad
    apart (height sigma 1.4 km) — the weak direction lies along an axis, and the scaling removes
    it; the same rays turned off the axes were refused."""
    a = 0.5 * angle_rad
    h = _ray_info([[np.sin(a), 0.0, -np.cos(a)], [-np.sin(a), 0.0, -np.cos(a)]], w=1e4)[None]
    with pytest.raises(UnderconstrainedError, match="tie_9"):
        invert_point_blocks(h, ["tie_9"])
    rot = np.array([[0.8, 0.0, 0.6], [0.0, 1.0, 0.0], [-0.6, 0.0, 0.8]])
    with pytest.raises(UnderconstrainedError, match="tie_9"):
        invert_point_blocks(rot @ h @ rot.T, ["tie_9"])


def test_a_narrow_but_usable_base_is_determined() -> None:
    """0.05 rad between the rays (a weak but real intersection, height sigma ~ 0.3 m here)."""
    h = _ray_info([[0.025, 0.0, -1.0], [-0.025, 0.0, -1.0]], w=1e4)[None]
    inv = invert_point_blocks(h, ["tie_1"])
    assert np.sqrt(inv[0, 2, 2]) < 1.0
