"""The coarse-RPC-fit warning of `adjust pushbroom` advises a finer --rpc-grid only where the fit
and check grids show it would help (review 9, defect 9): WV1 misses by 0.195 px at the fit nodes
and 0.367 px between them, 0.349 px with a 31 x 11 grid, yet a finer grid was advised; the LRO NAC
fit (7.2 px at the nodes, 28.6 px between) does improve with one (11 px)."""

from __future__ import annotations

from types import SimpleNamespace

from blockgraph.cli.adjust_pushbroom import _output_warnings


def _warning(fit_max: float, check_max: float) -> str:
    adj = SimpleNamespace(block=SimpleNamespace(models=()), rpc_fits={"img": SimpleNamespace(fit_max_px=fit_max, check_max_px=check_max)})  # fmt: skip
    (w,) = _output_warnings(adj)
    assert w.startswith("the RPC fitted to img's adjusted model reproduces it to ")
    return w


def test_the_rpcs_own_limit_is_said_as_such() -> None:
    for fit_max, check_max in (
        (0.195, 0.367),
        (0.637, 0.730),
        (10.97, 9.85),
    ):  # WV1, CTX, LRO 31 x 11
        w = _warning(fit_max, check_max)
        assert f"that is the RPC's own limit for this model (it misses by {fit_max:.3g} px at the fit grid's nodes already)" in w, w  # fmt: skip
        assert "a finer --rpc-grid will not help much; use the rigorous model where it matters" in w
        assert "should help" not in w


def test_a_grid_limited_fit_is_told_a_finer_grid() -> None:
    w = _warning(7.18, 28.6)  # LRO NAC, 15 x 7
    assert "reproduces it to 28.6 px only" in w
    assert "a finer --rpc-grid should help (it misses most between the grid's nodes), or use the rigorous model" in w  # fmt: skip
    assert "own limit" not in w
