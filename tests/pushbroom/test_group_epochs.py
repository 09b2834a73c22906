"""Correction groups across scenes whose times count from different epochs (review 9).

Before: ``--groups`` put two Pléiades scenes 21 months and 5,000 km apart in one strip without a
word, and normalised the shared polynomial over each model's own times (each counted from its own
START): a real multi-file strip's drift terms were normalised wrongly.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from blockgraph.errors import InvalidInputError
from blockgraph.factors.pushbroom_reprojection import CorrectionSet
from blockgraph.graphs.observations import GroundPoints, ImageObservations, PointRole
from blockgraph.graphs.pushbroom_block import MAX_GROUP_SPAN_S, PushbroomBlock, epoch_seconds
from blockgraph.sensors.pushbroom.synthetic import CircularOrbit, split_strip, synthetic_pushbroom


def _scenes() -> list:
    orbit = CircularOrbit.over(20.0, 45.0, altitude_m=505e3, inclination_deg=97.4)
    strip = synthetic_pushbroom(orbit, lon_deg=20.0, lat_deg=45.0, n_cols=2000, n_rows=12500, gsd_m=2.1, name="s")  # fmt: skip
    return split_strip(strip, 6500, 500)


def _block(models: list, groups: dict[str, str] | None) -> PushbroomBlock:
    pts, obs_img, obs_pt, cols, rows = [], [], [], [], []
    for k, m in enumerate(models):
        for q, (c, r) in enumerate([(200.0, 300.0), (1800.0, 3000.0), (1000.0, 6000.0)]):
            lon, lat = m.ground_from_image(np.array([c]), np.array([r]), np.array([100.0]))
            pid = f"g{k}{q}"
            pts.append((pid, float(lon[0]), float(lat[0])))
            obs_img.append(m.name), obs_pt.append(pid), cols.append(c), rows.append(r)
    n = len(pts)
    points = GroundPoints(tuple(p[0] for p in pts), (PointRole.GCP,) * n, np.array([p[1] for p in pts]),
                          np.array([p[2] for p in pts]), np.full(n, 100.0), np.full(n, np.nan), np.full(n, np.nan))  # fmt: skip
    obs = ImageObservations(
        tuple(obs_img), tuple(obs_pt), np.array(cols), np.array(rows), np.full(n, 0.5)
    )
    return PushbroomBlock(tuple(models), points, obs, groups)


def test_epoch_parsing() -> None:
    assert epoch_seconds("") is None and epoch_seconds("sometime") is None
    a, b = epoch_seconds("2018-12-26T10:48:55.449Z"), epoch_seconds("2018-12-26T11:48:56.449+01:00")
    assert (
        a is not None
        and b is not None
        and a[0] == b[0] == "UTC"
        and b[1] - a[1] == pytest.approx(1.0)
    )
    et = epoch_seconds("ET 305942325.96562076 s past J2000 (TDB)")
    assert et == ("ET", pytest.approx(305942325.96562076))


def test_group_time_frame_in_the_first_scene_epoch() -> None:
    """Scene 2's times count from an epoch 7.5 s later: the group's frame is in scene 1's time
    base, and scene 2's correction frame is the group's shifted by -7.5 s (same tau at the same
    instant in both scenes)."""
    s1, s2 = _scenes()[:2]
    s1 = replace(s1, epoch_utc="2020-01-01T10:00:00.000Z")
    s2 = replace(s2, epoch_utc="2020-01-01T10:00:07.500Z")
    block = _block([s1, s2], {s1.name: "pass", s2.name: "pass"})
    gnames, image_group, frames = block.group_layout()
    assert gnames == ("pass",) and image_group == (0, 0)
    assert block.epoch_offsets_s(gnames, image_group) == (0.0, 7.5)
    (a1, b1), (a2, b2) = s1.image_time_span_s, s2.image_time_span_s
    lo, hi = min(a1, a2 + 7.5), max(b1, b2 + 7.5)
    assert frames[0] == pytest.approx((0.5 * (lo + hi), 0.5 * (hi - lo)))
    prob, info = block.problem(CorrectionSet(1))
    bases = [im.base for im in prob.observations.images]
    assert bases[0].time_ref_s == pytest.approx(frames[0][0])
    assert bases[1].time_ref_s == pytest.approx(frames[0][0] - 7.5)
    assert bases[0].time_scale_s == bases[1].time_scale_s == pytest.approx(frames[0][1])
    # equal epochs (scenes cut from one acquisition): one time base, unchanged
    same = _block([replace(s2, epoch_utc=s1.epoch_utc), s1], {s1.name: "p", s2.name: "p"})
    assert same.epoch_offsets_s(("p",), (0, 0)) == (0.0, 0.0)


def test_scenes_of_different_passes_or_unknown_epochs_are_refused() -> None:
    s1, s2 = _scenes()[:2]
    far = _block([replace(s1, epoch_utc="2017-03-08T06:55:34.34Z"), replace(s2, epoch_utc="2018-12-26T10:48:55.45Z")],
                 {s1.name: "strip", s2.name: "strip"})  # fmt: skip
    with pytest.raises(
        InvalidInputError, match=r"group 'strip'.*acquired 65\d days apart.*one orbital pass"
    ):
        far.group_layout()
    assert MAX_GROUP_SPAN_S < 6000.0  # less than one orbit
    unknown = _block([replace(s1, epoch_utc="2020-01-01T10:00:00Z"), replace(s2, epoch_utc="")],
                     {s1.name: "strip", s2.name: "strip"})  # fmt: skip
    with pytest.raises(InvalidInputError, match=r"epochs of its images' times cannot be compared"):
        unknown.problem(CorrectionSet(0))
    # separate groups (the default) need no common epoch
    _block(
        [replace(s1, epoch_utc="2017-03-08T06:55:34.34Z"), replace(s2, epoch_utc="")], None
    ).problem(CorrectionSet(0))


def test_real_pleiades_scenes_21_months_apart_are_refused_as_one_strip(shared_data: Path) -> None:
    from blockgraph.io.physical import read_physical_model

    folder = shared_data / "pleiades_shareloc" / "physical_model"
    models = [read_physical_model(folder / n) for n in ("PHRDIMAP_P1BP--2018122638935449CP.XML", "PHRDIMAP_P1BP--2017030824934340CP.XML")]  # fmt: skip
    block = _block(models, {m.name: "strip" for m in models})
    with pytest.raises(InvalidInputError, match=r"acquired 6\d\d days apart"):
        block.group_layout()
