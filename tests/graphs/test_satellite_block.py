"""SatelliteBlock: validation with named errors, image extents of crop RPCs, problem building."""

from __future__ import annotations

import numpy as np
import pytest

from blockgraph.errors import InvalidInputError
from blockgraph.factors.bias import BiasModel
from blockgraph.graphs.observations import GroundPoints, ImageObservations, PointRole
from blockgraph.graphs.satellite_block import SatelliteBlock
from tests.sensors.rpc_factory import synthetic_rpc


def _one_point_block(model, col, row, lon=None, lat=None, h=None):  # one GCP seen once
    ids = ("p",)
    pts = GroundPoints(ids, (PointRole.GCP,), [model.lon_off if lon is None else lon], [model.lat_off if lat is None else lat],
                       [model.h_off if h is None else h], [np.nan], [np.nan])  # fmt: skip
    return SatelliteBlock((model,), pts, ImageObservations((model.name,), ids, [col], [row], [1.0]))


def _crop_of(m, c0: float, r0: float, scale: float):
    """The RPC of a crop starting at full-scene pixel (c0, r0): offsets stay full-scene, the
    numerators absorb the crop offset (as in s2p crop RPCs): col_crop = col_full - c0."""
    col_num = (m.col_scale * m.col_num + (m.col_off - c0 - m.col_off) * m.col_den) / scale
    row_num = (m.row_scale * m.row_num + (m.row_off - r0 - m.row_off) * m.row_den) / scale
    return m.replace(
        col_num=col_num, row_num=row_num, col_scale=scale, row_scale=scale, name="crop"
    )


def test_crop_rpc_bias_frame_is_centred_on_the_observations() -> None:
    full = synthetic_rpc(np.random.default_rng(0), size_px=20000.0)
    crop = _crop_of(full, 9488.0, 9488.0, 512.0)
    lon = full.lon_off + 0.002 * np.arange(-3, 4)
    lat = np.full(7, full.lat_off)
    c_full, r_full = full.image_from_ground(lon, lat, full.h_off)
    c, r = crop.image_from_ground(lon, lat, full.h_off)
    np.testing.assert_allclose(c, c_full - 9488.0, atol=1e-6)
    np.testing.assert_allclose(r, r_full - 9488.0, atol=1e-6)
    ids = tuple(f"p{k}" for k in range(7))
    pts = GroundPoints(
        ids,
        (PointRole.GCP,) * 7,
        lon,
        lat,
        np.full(7, full.h_off),
        np.full(7, np.nan),
        np.full(7, np.nan),
    )
    block = SatelliteBlock((crop,), pts, ImageObservations(("crop",) * 7, ids, c, r, np.ones(7)))
    e = crop.extent()
    assert not (
        e.col_min <= c.mean() <= e.col_max
    )  # the RPC's box is the full scene's, not the crop's
    ex = block.extent_of("crop")
    assert (
        ex.col_min < c.min()
        and c.max() < ex.col_max
        and ex.row_min < r.min()
        and r.max() < ex.row_max
    )
    fr = block.problem(BiasModel.AFFINE)[0].groups[0].frame
    assert (
        abs(fr.col0_px - 0.5 * (c.min() + c.max())) < 1.0
        and abs(fr.row0_px - 0.5 * (r.min() + r.max())) < 1.0
    )


def test_unknown_image_and_point_are_named() -> None:
    m = synthetic_rpc(np.random.default_rng(1), name="scene_a")
    pts = GroundPoints(
        ("p1",), (PointRole.GCP,), [m.lon_off], [m.lat_off], [m.h_off], [np.nan], [np.nan]
    )
    with pytest.raises(InvalidInputError, match="unknown image 'scene_b'.*did you mean 'scene_a'"):
        SatelliteBlock((m,), pts, ImageObservations(("scene_b",), ("p1",), [1.0], [2.0], [1.0]))
    with pytest.raises(InvalidInputError, match="unknown point id 'p2'.*did you mean 'p1'"):
        SatelliteBlock((m,), pts, ImageObservations(("scene_a",), ("p2",), [1.0], [2.0], [1.0]))
    with pytest.raises(InvalidInputError, match="duplicate image names"):
        SatelliteBlock((m, m), pts, ImageObservations(("scene_a",), ("p1",), [1.0], [2.0], [1.0]))


def test_point_outside_the_rpc_domain_hints_at_axis_order_and_datum() -> None:
    m = synthetic_rpc(np.random.default_rng(2), name="s")
    with pytest.raises(
        InvalidInputError, match="outside the ground domain.*lon/lat order.*ellipsoidal"
    ):
        _one_point_block(m, 100.0, 100.0, lon=m.lat_off, lat=m.lon_off)
    # the message states the bound enforced: offset ± domain_limit × scale (was "h 575±85 m", the
    # scale alone, while h = 700 m of a 575 ± 85 m RPC was accepted; review 9)
    with pytest.raises(InvalidInputError) as exc:
        _one_point_block(m, 100.0, 100.0, lon=m.lat_off, lat=m.lon_off)
    lim = m.domain_limit * abs(m.h_scale)
    assert f"h {m.h_off - lim:.6g}..{m.h_off + lim:.6g} m" in str(exc.value), str(exc.value)


def test_a_mistyped_image_coordinate_is_named_with_its_file_line(tmp_path) -> None:
    """An observation far outside its image (a typo: 72824 for 7282.4) is refused before it can
    become a bias, naming the obs.csv line; an unknown point names its line too."""
    from blockgraph.io.tables import read_observations_csv

    m = synthetic_rpc(np.random.default_rng(3), name="s")
    lon = m.lon_off + 0.3 * m.lon_scale * np.array([-1.0, 0.0, 1.0, 0.5])
    lat = m.lat_off + 0.3 * m.lat_scale * np.array([0.5, 0.0, -1.0, 1.0])
    c, r = m.image_from_ground(lon, lat, np.full(4, m.h_off))
    ids = ("a", "b", "c", "d")
    pts = GroundPoints(ids, (PointRole.GCP,) * 4, lon, lat, [m.h_off] * 4, [np.nan] * 4, [np.nan] * 4)  # fmt: skip
    c_typo = c.copy()
    c_typo[2] = c[2] * 10.0 + m.col_off * 10.0  # far beyond the image, whatever its sign
    text = "image,point,col,row\n" + "".join(
        f"s,{p},{cc:.4f},{rr:.4f}\n" for p, cc, rr in zip(ids, c_typo, r, strict=True)
    )
    (tmp_path / "obs.csv").write_text(text)
    obs = read_observations_csv(tmp_path / "obs.csv")
    with pytest.raises(InvalidInputError, match=r"obs\.csv, line 4: observation \('s', 'c'\).*outside image 's'"):  # fmt: skip
        SatelliteBlock((m,), pts, obs)
    SatelliteBlock(
        (m,), pts, ImageObservations(("s",) * 4, ids, c, r, [1.0] * 4)
    )  # the good ones pass
    (tmp_path / "obs2.csv").write_text(text.replace("s,d,", "s,dd,"))
    with pytest.raises(InvalidInputError, match=r"obs2\.csv, line 5: .*unknown point id 'dd'.*did you mean 'd'"):  # fmt: skip
        SatelliteBlock((m,), pts, read_observations_csv(tmp_path / "obs2.csv"))
