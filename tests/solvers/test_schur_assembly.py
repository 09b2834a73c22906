"""The fast paths of the Schur assembly agree with the general bincount assembly (seeded blocks)."""

from __future__ import annotations

import numpy as np
import pytest

from blockgraph.factors.bias import BiasGroup, BiasModel
from blockgraph.factors.robust import RobustSchedule
from blockgraph.factors.rpc_reprojection import RpcImage, RpcReprojection
from blockgraph.solvers import schur
from blockgraph.solvers.adjust import BlockState, RpcObjective, SolverOptions, adjust
from blockgraph.solvers.schur import BlockLayout, SchurStructure, reuse_heap_pages
from tests.solvers.synthetic_block import make_block


def _families(problem, shuffle: np.random.Generator | None = None):
    if shuffle is not None:  # observations in random order (not image by image)
        o = problem.observations
        p = shuffle.permutation(o.size)
        obs = RpcReprojection(o.frame, o.images, o.groups, o.image_index[p], o.point_index[p],
                              o.uv_px[p], o.sigma_px[p])  # fmt: skip
        problem = problem.replace(observations=obs)
    obj = RpcObjective(problem, RobustSchedule.none().stages[0])
    state = BlockState(np.concatenate(problem.thetas0), problem.points_enu0)
    fams = obj.families(state)
    weights = [np.random.default_rng(3).uniform(0.2, 1.0, f.size) for f in fams]
    return obj.layout, fams, weights


def _general(layout: BlockLayout, fams) -> SchurStructure:
    st = SchurStructure(layout, fams)
    st._u_perm = [None] * len(st._u_perm)  # force the 18-weight bincount of the coupling blocks
    st._u_identity = [False] * len(st._u_identity)
    return st


@pytest.mark.parametrize("shuffled", [False, True])
def test_permutation_assembly_equals_bincount_assembly(shuffled: bool) -> None:
    blk = make_block(np.random.default_rng(7), n_scenes=3, views=2, n_points=400, n_gcp=6)
    layout, fams, ws = _families(blk.problem, np.random.default_rng(1) if shuffled else None)
    fast = SchurStructure(layout, fams)
    assert fast._u_perm[0] is not None  # one group per image: every observation its own pair
    a = fast.assemble(fams, ws, 1.0)
    b = _general(layout, fams).assemble(fams, ws, 1.0)
    for name in ("h_bb", "g_b", "h_pp", "g_p", "e_blocks"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


def test_shared_group_falls_back_to_accumulation() -> None:
    # Two images in one bias group observing the same points: (group, point) pairs repeat, so
    # the coupling blocks must be summed, not permuted.
    blk = make_block(np.random.default_rng(8), n_scenes=2, views=2, n_points=300, n_gcp=8)
    o = blk.problem.observations
    g = BiasGroup("strip", BiasModel.AFFINE, o.groups[0].frame)
    images = tuple(RpcImage(im.model, 0) for im in o.images)
    obs = RpcReprojection(o.frame, images, (g,), o.image_index, o.point_index, o.uv_px, o.sigma_px)
    prob = blk.problem.replace(observations=obs, thetas0=(np.zeros(g.n_params),))
    layout, fams, ws = _families(prob)
    fast = SchurStructure(layout, fams)
    assert fast._u_perm[0] is None and fast.n_u < fams[0].size
    a = fast.assemble(fams, ws, 1.0)
    b = _general(layout, fams).assemble(fams, ws, 1.0)
    np.testing.assert_array_equal(a.e_blocks, b.e_blocks)
    np.testing.assert_array_equal(a.h_pp, b.h_pp)


def test_reuse_heap_pages_nests_and_restores(monkeypatch: pytest.MonkeyPatch) -> None:
    calls: list[tuple] = []

    class FakeLibc:
        def mallopt(self, param: int, value: int) -> int:
            calls.append(("mallopt", param, value))
            return 1

        def malloc_trim(self, pad: int) -> int:
            calls.append(("trim", pad))
            return 1

    monkeypatch.setattr(schur, "_libc", lambda: FakeLibc())
    with reuse_heap_pages():
        with reuse_heap_pages():
            pass
        assert calls == [("mallopt", -4, 0), ("mallopt", -1, 2**31 - 1)]
    assert calls[2:] == [("mallopt", -4, 65536), ("mallopt", -1, 128 * 1024), ("trim", 0)]
    assert schur._heap_depth == 0


def test_adjust_same_optimum_with_and_without_heap_reuse(monkeypatch: pytest.MonkeyPatch) -> None:
    blk = make_block(np.random.default_rng(9), n_scenes=2, views=2, n_points=300, n_gcp=8)
    opts = SolverOptions(robust=RobustSchedule.none())
    a = adjust(blk.problem, opts)
    monkeypatch.setattr(schur, "_libc", lambda: None)
    b = adjust(blk.problem, opts)
    np.testing.assert_array_equal(a.points_enu, b.points_enu)
    np.testing.assert_array_equal(np.concatenate(a.thetas), np.concatenate(b.thetas))
