"""Virtual-strip shifts derived from the scenes' own RPCs recover the known scene offsets."""

from __future__ import annotations

import numpy as np
import pytest

from blockgraph.errors import InvalidInputError
from blockgraph.sensors.base import ImageExtent
from blockgraph.sensors.rpc.correction import CorrectedRpc
from blockgraph.sensors.rpc.fit import fit_rpc
from blockgraph.sensors.strip import derive_strip_shifts
from tests.sensors.rpc_factory import synthetic_rpc


def _scenes(n_scenes=4, lines=6000, step=5500, cross=(0.0, 3.0, -2.0, 5.0)):
    strip = synthetic_rpc(np.random.default_rng(11), size_px=30000.0)
    models, truth = {}, {}
    for k in range(n_scenes):
        offset = np.array([cross[k], k * step])  # strip = scene + offset
        window = CorrectedRpc(
            strip, lambda c, r, o=offset: (np.zeros_like(c) - o[0], np.zeros_like(r) - o[1])
        )
        ext = ImageExtent(
            0.0,
            30000.0 - 1 - max(cross),
            0.0,
            lines - 1.0,
            strip.h_off - strip.h_scale,
            strip.h_off + strip.h_scale,
        )
        models[f"s{k}"] = fit_rpc(window, extent=ext, n_xy=15, n_h=5, name=f"s{k}").rpc
        truth[f"s{k}"] = offset
    return models, truth


def test_shifts_recovered_from_adjacent_scene_rpcs() -> None:
    models, truth = _scenes()
    names = ["s2", "s0", "s3", "s1"]  # shuffled: derive_strip_shifts orders them along track
    res = derive_strip_shifts("strip1", models, names)
    assert res.images == ("s0", "s1", "s2", "s3")
    for name in res.images:
        expected = truth[name] - truth["s0"]
        assert np.allclose(res.shift_of(name), expected, atol=0.02), (
            name,
            res.shift_of(name),
            expected,
        )
    for p in res.pairs:
        assert p.max_dev_px < 0.05 and p.n_grid > 20
    d = res.as_dict()
    assert set(d["images"]) == set(names) and len(d["pairs"]) == 3


def test_non_adjacent_scenes_are_rejected() -> None:
    models, _ = _scenes()
    with pytest.raises(InvalidInputError, match="do not overlap"):
        derive_strip_shifts("strip1", models, ["s0", "s2"], ordered=True)


def test_scenes_whose_shift_is_not_constant_are_not_one_strip() -> None:
    """Two overlapping views whose relative shift varies over the overlap (here by ~300 px: another
    view's scale, e.g. a stereo pair put in one strip by mistake) cannot share a strip's bias."""
    models, _ = _scenes(n_scenes=2)
    strip = synthetic_rpc(np.random.default_rng(11), size_px=30000.0)
    other = CorrectedRpc(strip, lambda c, r: (-0.01 * c, -5500.0 - 0.002 * r + np.zeros_like(c)))
    ext = models["s1"].extent()
    models["s1"] = fit_rpc(other, extent=ext, n_xy=15, n_h=5, name="s1").rpc
    with pytest.raises(InvalidInputError, match=r"not adjacent scenes of one strip: the shift between them varies by up to \d+"):  # fmt: skip
        derive_strip_shifts("strip1", models, ["s0", "s1"], ordered=True)
