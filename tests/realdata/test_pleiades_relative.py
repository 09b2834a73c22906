"""Relative RPC bias compensation of real Pléiades pairs and a triplet with OpenCV tie points.

Data: ``../shared/data/pleiades_shareloc`` (Ventoux, Gizeh: crops of full scenes whose RPCs map
full-scene pixels; crop → scene offsets from the GeoTIFF pixel transform) and
``../shared/data/pleiades_s2p`` (La Réunion pair, Provence triplet: crop RPCs). Skipped without it.

Datum: a block of tie points only has no absolute control. Its free directions are the common
image shift (a ground translation) and, for each pair, the *along-epipolar* relative shift (a
change of all heights): only the across-epipolar relative bias is measurable from ties. Every
adjustment here therefore uses a weak zero-mean prior (``bias_prior_sigma_px``) on all bias
parameters: it picks the minimum-norm solution in the free directions and is negligible elsewhere
(hundreds of ties at ~0.2 px against 10 px). Relative biases (image − reference image) are
reported; the tests check that they do not depend on the prior's sigma. Recovering an
along-epipolar bias (the synthetic 60 px row shift of Ventoux) needs heights: there the SRTM tile
gives each tie a height prior.

Measured figures (also in docs/realdata.md) are in the comments beside each assertion; bounds
leave an honest margin over them.
"""

from __future__ import annotations

import numpy as np
import pytest

from blockgraph.analysis.satellite import SatelliteAdjustment, SatelliteOptions, adjust_satellite
from blockgraph.errors import InvalidInputError, UnderconstrainedError, UnsupportedFormatError
from blockgraph.factors.bias import BiasModel
from blockgraph.factors.robust import RobustLoss
from blockgraph.features.satellite_matching import (
    SatelliteMatchOptions,
    affine_epipolar_ransac,
    match_image_pair,
    match_image_set,
    stretch_to_uint8,
)
from blockgraph.graphs.observations import GroundPoints, ImageObservations, PointRole
from blockgraph.graphs.satellite_block import SatelliteBlock
from blockgraph.io import read_dem, read_rpc
from blockgraph.io.image import ImageCrop, read_image_crop
from blockgraph.sensors.rpc.model import RpcModel

#: EGM96 geoid undulation around Mont Ventoux (m): SRTM heights are geoid heights.
VENTOUX_GEOID_N_M = 49.5


# ---------------------------------------------------------------------------- helpers
def _tie_block(
    models: list[RpcModel],
    crops: list[ImageCrop],
    image: np.ndarray,
    track: np.ndarray,
    uv_crop_px: np.ndarray,
) -> SatelliteBlock:
    """A tie-point block: observation k of track ``track[k]`` in image ``image[k]`` (crop px)."""
    uv = np.empty_like(uv_crop_px)
    for i, crop in enumerate(crops):
        sel = image == i
        uv[sel] = crop.full_from_crop(uv_crop_px[sel])  # crop → the RPC's pixels
    n = int(track.max()) + 1
    ids = tuple(f"t{j}" for j in range(n))
    nan = np.full(n, np.nan)
    points = GroundPoints(ids, (PointRole.TIE,) * n, nan, nan, nan, nan, nan)
    obs = ImageObservations(
        tuple(models[i].name for i in image),
        tuple(ids[j] for j in track),
        uv[:, 0],
        uv[:, 1],
        np.ones(len(uv)),
    )
    return SatelliteBlock(tuple(models), points, obs)


def _pair_block(models, crops, uv_a, uv_b) -> SatelliteBlock:
    n = len(uv_a)
    return _tie_block(
        models,
        crops,
        np.repeat([0, 1], n),
        np.tile(np.arange(n), 2),
        np.vstack([uv_a, uv_b]),
    )


def _rms_before(block: SatelliteBlock) -> float:
    """Radial RMS of tie residuals after intersection through the unadjusted RPCs (px)."""
    it = block.intersection
    ok = it.ok
    return float(np.sqrt(np.sum(it.rms_px[ok] ** 2 * it.n_rays[ok]) / np.sum(it.n_rays[ok])))


def _rms_after(adj: SatelliteAdjustment) -> float:
    """Radial RMS over *all* tie observations (outliers included) after the adjustment (px)."""
    r = adj.result.residuals_px
    return float(np.sqrt(np.mean(np.sum(r * r, axis=1))))


def _adjust(block: SatelliteBlock, bias: BiasModel, prior_px: float = 10.0) -> SatelliteAdjustment:
    opts = SatelliteOptions(bias=bias, robust=RobustLoss.TUKEY, bias_prior_sigma_px=prior_px)
    adj = adjust_satellite(block, opts, write_back_rpcs=False)
    assert adj.result.converged
    return adj


def _relative_shift(adj: SatelliteAdjustment, image: int, ref: int = 0) -> np.ndarray:
    """Shift parameters ``(a0, b0)`` (px) of ``image`` minus those of ``ref``."""

    def shift(i: int) -> np.ndarray:
        est = adj.result.image_bias(i)
        d = dict(zip(est.names, est.values, strict=True))
        return np.array([d["a0"], d["b0"]])

    return shift(image) - shift(ref)


def _epipolar_direction(
    left: RpcModel, right: RpcModel, uv_left: np.ndarray, h_m: float
) -> np.ndarray:
    """Unit (col, row) direction in ``right`` along which a point of ``left`` moves with height."""
    c, r = np.median(uv_left, axis=0)
    d = []
    for h in (h_m - 100.0, h_m + 100.0):
        lon, lat = left.ground_from_image([c], [r], [h])
        d.append(np.concatenate(right.image_from_ground(lon, lat, [h])))
    v = d[1] - d[0]
    return v / np.linalg.norm(v)


# ---------------------------------------------------------------------------- pieces, no data
def test_stretch_maps_12_bit_percentiles_to_8_bit() -> None:
    rng = np.random.default_rng(1)
    img = rng.integers(200, 1400, size=(64, 64)).astype(np.uint16)
    img[0, 0] = 4095  # a saturated pixel does not set the scale
    out = stretch_to_uint8(img)
    assert out.dtype == np.uint8
    assert out.min() == 0 and out.max() == 255
    assert np.median(out) == pytest.approx(127.5, abs=6)
    with pytest.raises(InvalidInputError, match="constant"):
        stretch_to_uint8(np.full((8, 8), 7.0))


def test_affine_epipolar_ransac_finds_the_affine_pair_model_under_relief() -> None:
    # Two affine cameras over relief: image b = A·a + t + parallax(h)·d. 30 % wrong matches.
    rng = np.random.default_rng(2)
    m = 600
    uv_a = rng.uniform(0, 1000, (m, 2))
    h = rng.uniform(-40, 40, m)  # parallax, px: far beyond any 2-D transform's threshold
    d = np.array([0.26, -0.965])
    a = np.array([[1.02, 0.02], [-0.11, 0.91]])
    uv_b = uv_a @ a.T + [70.0, -270.0] + h[:, None] * d + rng.normal(0, 0.2, (m, 2))
    bad = rng.random(m) < 0.3
    uv_b[bad] += rng.uniform(-30, 30, (bad.sum(), 2))
    far = np.abs((uv_b - (uv_a @ a.T + [70.0, -270.0] + h[:, None] * d)) @ [d[1], -d[0]]) > 2.0
    inl, model = affine_epipolar_ransac(uv_a, uv_b, threshold_px=1.0)
    assert np.linalg.norm(model[:4]) == pytest.approx(1.0)
    # Every clean match kept, every match far off its epipolar line rejected.
    assert inl[~bad].mean() > 0.99
    assert not (inl & far).any()
    x = np.column_stack([uv_b, uv_a])
    assert np.sqrt(np.mean((x[inl] @ model[:4] + model[4]) ** 2)) < 0.3


# ---------------------------------------------------------------------------- crops
def test_crop_pixel_offsets_follow_source_md(shared_data) -> None:
    v = shared_data / "pleiades_shareloc" / "ventoux"
    left, right = read_image_crop(v / "left_image.tif"), read_image_crop(v / "right_image.tif")
    assert left.pixels.dtype == np.uint16 and left.shape == (500, 500)
    assert left.full_from_crop([[0.0, 0.0]]) == pytest.approx(np.array([[5000.0, 5000.0]]))
    assert right.full_from_crop([[0.0, 0.0]]) == pytest.approx(np.array([[4915.0, 5162.0]]))
    g = read_image_crop(shared_data / "pleiades_shareloc" / "gizeh" / "img1.0.5.tif")
    # Downsampled by 2: col = 20500 + 2.0·(i + 0.5) − 0.5, row = 5000 + 2.0025·(j + 0.5) − 0.5.
    uv = g.full_from_crop([[0.0, 0.0], [10.0, 20.0]])
    assert uv == pytest.approx(np.array([[20500.5, 5000.50125], [20520.5, 5040.55125]]))
    assert g.crop_from_full(uv) == pytest.approx(np.array([[0.0, 0.0], [10.0, 20.0]]))
    s = read_image_crop(shared_data / "pleiades_s2p" / "pair_reunion" / "img_01.tif")
    assert s.is_identity  # s2p crop RPCs map crop pixels directly


def test_read_image_crop_named_errors(shared_data, tmp_path) -> None:
    with pytest.raises(InvalidInputError, match="no such image"):
        read_image_crop(tmp_path / "missing.tif")
    with pytest.raises(InvalidInputError, match="band 2"):
        read_image_crop(shared_data / "pleiades_shareloc" / "ventoux" / "left_image.tif", band=2)
    rasterio = pytest.importorskip("rasterio")
    path = tmp_path / "ortho.tif"
    profile = {"driver": "GTiff", "width": 4, "height": 4, "count": 1, "dtype": "uint16",
               "crs": "EPSG:32631", "transform": rasterio.Affine(0.5, 0, 6e5, 0, -0.5, 4.9e6)}  # fmt: skip
    with rasterio.open(path, "w", **profile) as dst:
        dst.write(np.zeros((1, 4, 4), np.uint16))
    with pytest.raises(UnsupportedFormatError, match="map-projected"):
        read_image_crop(path)


# ---------------------------------------------------------------------------- Ventoux
@pytest.fixture(scope="module")
def ventoux(shared_data):
    v = shared_data / "pleiades_shareloc" / "ventoux"
    crops = [read_image_crop(v / "left_image.tif"), read_image_crop(v / "right_image.tif")]
    uv_a, uv_b = match_image_pair(crops[0].pixels, crops[1].pixels, SatelliteMatchOptions())
    return v, crops, uv_a, uv_b


def test_ventoux_relative_compensation_removes_the_real_bias(ventoux) -> None:
    v, crops, uv_a, uv_b = ventoux
    models = [read_rpc(v / "left_image.geom"), read_rpc(v / "right_image.geom")]
    block = _pair_block(models, crops, uv_a, uv_b)
    assert len(uv_a) >= 300  # measured 468 verified matches of 4000 keypoints per crop (OpenCV 5.1)
    # Ties only: the datum (common shift, along-epipolar relative shift) is free.
    with pytest.raises(UnderconstrainedError, match="3 free direction"):
        adjust_satellite(block, SatelliteOptions(bias=BiasModel.SHIFT), write_back_rpcs=False)
    before = _rms_before(block)
    assert 2.1 <= before <= 2.7  # measured 2.40 px (per-point median 2.39; SOURCE.md: 2.4)
    shift = _adjust(block, BiasModel.SHIFT)
    assert _rms_after(shift) <= 0.3  # measured 0.165 px
    assert not shift.result.outliers.any()
    rel = _relative_shift(shift, 1)  # measured (-4.64, -1.26) px
    # The measurable (across-epipolar) part of the real relative bias: ~4.8 px, mostly columns.
    d = _epipolar_direction(models[0], models[1], crops[0].full_from_crop(uv_a), 535.0)
    across = float(rel @ np.array([-d[1], d[0]]))
    assert 4.3 <= abs(across) <= 5.3  # measured 4.80 px
    assert abs(rel[0]) > 3 * abs(rel[1])
    assert abs(float(rel @ d)) < 0.2  # the along-epipolar part is the prior's choice: ~0
    # The datum choice does not leak into the measurable (across-epipolar) relative bias. The
    # along-epipolar part is a datum direction: a 100 px prior leaves it to the RPCs' weak
    # height information, so it may move (measured 0.21 px), the across part may not (0.001 px).
    rel100 = _relative_shift(_adjust(block, BiasModel.SHIFT, prior_px=100.0), 1)
    assert float((rel100 - rel) @ np.array([-d[1], d[0]])) == pytest.approx(0.0, abs=0.05)
    affine = _adjust(block, BiasModel.AFFINE)
    assert _rms_after(affine) <= 0.3  # measured 0.164 px: the crop is 1 % of the scene's width


def test_ventoux_subpixel_refinement_lowers_the_residuals(ventoux) -> None:
    """refine=True (LK sub-pixel refinement of the second point): the two crops differ in size
    (500 x 500 and 495 x 498 px), which OpenCV 5's calcOpticalFlowPyrLK refused (every real
    pair failed); padded to a common size, the refinement works and lowers the compensated RMS."""
    v, crops, _uv_a, _uv_b = ventoux
    assert crops[0].pixels.shape != crops[1].pixels.shape
    models = [read_rpc(v / "left_image.geom"), read_rpc(v / "right_image.geom")]
    uv_a, uv_b = match_image_pair(
        crops[0].pixels, crops[1].pixels, SatelliteMatchOptions(refine=True)
    )
    assert len(uv_a) >= 300  # measured 450
    refined = _rms_after(_adjust(_pair_block(models, crops, uv_a, uv_b), BiasModel.SHIFT))
    assert refined <= 0.12  # measured 0.089 px (0.164 px unrefined)


def test_ventoux_synthetic_60px_row_bias_from_ties_only(ventoux) -> None:
    # right_image_bias.geom = right_image.geom with LINE_OFF + 60 px: the RPC predicts rows 60 px
    # too large, so the bias (measured − predicted) gains (0, −60) px. Ties alone see only its
    # across-epipolar part; the along-epipolar part moves every height by ~84 m instead.
    v, crops, uv_a, uv_b = ventoux
    left = read_rpc(v / "left_image.geom")
    ref = _adjust(
        _pair_block([left, read_rpc(v / "right_image.geom")], crops, uv_a, uv_b), BiasModel.SHIFT
    )
    biased_block = _pair_block([left, read_rpc(v / "right_image_bias.geom")], crops, uv_a, uv_b)
    assert _rms_before(biased_block) > 8.0  # measured 10.3 px
    biased = _adjust(biased_block, BiasModel.SHIFT)
    assert _rms_after(biased) <= 0.3  # measured 0.165 px
    d = _epipolar_direction(left, biased_block.models[1], crops[0].full_from_crop(uv_a), 600.0)
    across = np.array([-d[1], d[0]])
    delta = _relative_shift(biased, 1) - _relative_shift(ref, 1)  # measured (-15.30, -4.15) px
    assert float(delta @ across) == pytest.approx(float(np.array([0.0, -60.0]) @ across), abs=0.3)
    dh = np.median(biased.result.points_lonlath[:, 2]) - np.median(ref.result.points_lonlath[:, 2])
    assert 70.0 < dh < 100.0  # measured +83.5 m: the along-epipolar part went into the heights


def _dem_height_block(block: SatelliteBlock, dem, sigma_h_m: float) -> SatelliteBlock:
    """The tie block with every tie given a DEM height prior (horizontally free: sigma 1 km).

    Prior position: the left observation localised on the DEM through the left RPC.
    """
    o = block.observations
    first = np.array([img == block.models[0].name for img in o.image])
    lon, lat, h, ok = block.models[0].ground_from_image_dem(o.col[first], o.row[first], dem)
    assert ok.all()
    n = int(first.sum())
    ids = tuple(p for p, f in zip(o.point, first, strict=True) if f)
    pts = GroundPoints(
        ids, (PointRole.GCP,) * n, lon, lat, h, np.full(n, 1e3), np.full(n, sigma_h_m)
    )
    return SatelliteBlock(block.models, pts, o)


def test_ventoux_synthetic_60px_row_bias_recovered_with_srtm_heights(ventoux) -> None:
    v, crops, uv_a, uv_b = ventoux
    dem = read_dem(v / "N44E005.hgt", geoid_offset_m=VENTOUX_GEOID_N_M)
    left = read_rpc(v / "left_image.geom")
    rel = {}
    for name in ("right_image.geom", "right_image_bias.geom"):
        ties = _pair_block([left, read_rpc(v / name)], crops, uv_a, uv_b)
        adj = _adjust(_dem_height_block(ties, dem, sigma_h_m=10.0), BiasModel.SHIFT, prior_px=100.0)
        assert _rms_after(adj) <= 0.3  # measured 0.191 px (heights pulled towards SRTM)
        rel[name] = _relative_shift(adj, 1)
    # measured: real relative bias (-4.03, -3.46) px; with the synthetic bias (-4.06, -63.70) px.
    real = rel["right_image.geom"]
    assert np.linalg.norm(real) == pytest.approx(5.3, abs=1.5)
    assert rel["right_image_bias.geom"] - real == pytest.approx(
        [0.0, -60.0], abs=0.5
    )  # (-0.03, -60.23)


# ---------------------------------------------------------------------------- s2p and Gizeh
def _tracks_block(crops: list[ImageCrop], models: list[RpcModel]) -> SatelliteBlock:
    tracks = match_image_set([c.pixels for c in crops], SatelliteMatchOptions())
    return _tie_block(models, crops, tracks.image, tracks.track, tracks.uv_px)


def test_s2p_reunion_pair_relative_compensation(shared_data) -> None:
    d = shared_data / "pleiades_s2p" / "pair_reunion"
    files = [d / "img_01.tif", d / "img_02.tif"]
    block = _tracks_block([read_image_crop(f) for f in files], [read_rpc(f) for f in files])
    assert len(block.points) >= 1000  # measured 1433 tracks (OpenCV 5.1)
    before = _rms_before(block)
    assert 0.3 <= before <= 0.5  # measured 0.395 px (per-point median 0.36; SOURCE.md 0.36)
    shift = _adjust(block, BiasModel.SHIFT)
    after = _rms_after(shift)
    assert after <= 0.25 and after < 0.6 * before  # measured 0.167 px
    rel = _relative_shift(shift, 1)  # measured (-0.71, -0.12) px: mostly columns
    assert 0.4 <= np.linalg.norm(rel) <= 1.0 and abs(rel[0]) > abs(rel[1])
    assert _rms_after(_adjust(block, BiasModel.AFFINE)) <= 0.25  # measured 0.166 px


def test_s2p_provence_triplet_relative_compensation(shared_data) -> None:
    d = shared_data / "pleiades_s2p" / "triplet_provence"
    files = [d / f"img_0{i}.tif" for i in (1, 2, 3)]
    block = _tracks_block([read_image_crop(f) for f in files], [read_rpc(f) for f in files])
    n_rays = np.bincount(np.unique(block.observations.point, return_counts=True)[1])
    assert n_rays[3] >= 1000  # measured 1655 three-ray tracks and 1741 two-ray tracks
    before = _rms_before(block)
    assert 0.4 <= before <= 0.65  # measured 0.514 px
    shift = _adjust(block, BiasModel.SHIFT)
    after = _rms_after(shift)
    assert after <= 0.22 and after < 0.45 * before  # measured 0.157 px
    # measured relative shifts: img_02 − img_01 (-0.67, 0.55), img_03 − img_01 (-1.21, 0.03) px
    assert 0.5 <= np.linalg.norm(_relative_shift(shift, 1)) <= 1.2
    assert 0.8 <= np.linalg.norm(_relative_shift(shift, 2)) <= 1.6
    assert _rms_after(_adjust(block, BiasModel.AFFINE)) <= 0.22  # measured 0.157 px


def test_gizeh_pair_downsampled_crops(shared_data) -> None:
    d = shared_data / "pleiades_shareloc" / "gizeh"
    crops = [read_image_crop(d / "img1.0.5.tif"), read_image_crop(d / "img2.0.5.tif")]
    block = _tracks_block(crops, [read_rpc(d / "img1.geom"), read_rpc(d / "img2.geom")])
    assert len(block.points) >= 500  # measured 857
    before = _rms_before(block)  # full-scene px (crop px are 2 scene px)
    assert 0.25 <= before <= 0.4  # measured 0.318 px (per-point median 0.26; SOURCE.md 0.27)
    shift = _adjust(block, BiasModel.SHIFT)
    after = _rms_after(shift)
    assert after <= 0.25 and after < 0.75 * before  # measured 0.193 px
    assert np.linalg.norm(_relative_shift(shift, 1)) == pytest.approx(
        0.5, abs=0.25
    )  # (0.51, -0.01)


@pytest.mark.parametrize("loss", [RobustLoss.L2, RobustLoss.HUBER, RobustLoss.TUKEY])
def test_ventoux_session_adds_half_the_ties_like_the_batch(ventoux, loss) -> None:
    """Incremental tie points on the real pair: the session solved on half the verified matches
    takes the other half with ``add_observations`` (new points started at their raw-RPC
    intersection) and lands on the batch solution of all of them. Measured: ≤ 1.8e-5 px in the
    biases, ≤ 0.016 mm in the points (affine, 10 px prior); 234 new tracks in 7–23 ms."""
    from blockgraph.solvers.incremental import AdjustmentSession

    v, crops, uv_a, uv_b = ventoux
    models = [read_rpc(v / "left_image.geom"), read_rpc(v / "right_image.geom")]
    full = _pair_block(models, crops, uv_a, uv_b)
    n = len(uv_a)
    half = n // 2
    part = _pair_block(models, crops, uv_a[:half], uv_b[:half])
    opts = SatelliteOptions(bias=BiasModel.AFFINE, robust=loss, bias_prior_sigma_px=10.0)
    prob, _ = part.problem(opts.bias, opts.scope)
    session = AdjustmentSession.from_result(
        prob, opts.solver_options(), adjust_satellite(part, opts, write_back_rpcs=False).result
    )
    o = full.observations
    new = {f"t{j}" for j in range(half, n)}
    ks = [k for k in range(len(o)) if o.point[k] in new]
    it = full.intersection
    start = {p: it.points_enu[q] for q, p in enumerate(it.point_ids) if p in new}
    rep = session.add_observations(
        [0 if o.image[k] == models[0].name else 1 for k in ks], [o.point[k] for k in ks],
        np.column_stack([o.col[ks], o.row[ks]]), o.sigma_px[ks], new_points_enu0=start,
    )  # fmt: skip
    assert rep.converged and rep.touched_points == n - half
    batch = adjust_satellite(full, opts, write_back_rpcs=False).result
    got = session.result(covariance=False)
    np.testing.assert_allclose(np.concatenate(got.thetas), np.concatenate(batch.thetas), atol=1e-4)
    index = {p: j for j, p in enumerate(session.problem.point_names)}
    order = [index[p] for p in batch.point_names]
    assert np.abs(session.points[order] - batch.points_enu).max() < 1e-4  # m
