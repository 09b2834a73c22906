"""Check-point accuracy: known model errors give the expected pixel and metre RMSEs."""

from __future__ import annotations

import numpy as np

from blockgraph.analysis.accuracy import PointErrors, point_errors, summarise
from blockgraph.frames.geodesy import LocalFrame
from blockgraph.graphs.observations import GroundPoints, ImageObservations, PointRole
from blockgraph.sensors.rpc.correction import CorrectedRpc
from tests.sensors.test_intersection import _stereo


def _block(n=50, seed=0):
    rng = np.random.default_rng(seed)
    models = _stereo(rng)
    a = models["a"]
    lon = a.lon_off + 0.6 * a.lon_scale * rng.uniform(-1, 1, n)
    lat = a.lat_off + 0.6 * a.lat_scale * rng.uniform(-1, 1, n)
    h = a.h_off + 0.5 * a.h_scale * rng.uniform(-1, 1, n)
    ids = tuple(f"c{j}" for j in range(n))
    roles = tuple(PointRole.CHECK if j % 2 else PointRole.GCP for j in range(n))
    pts = GroundPoints(ids, roles, lon, lat, h, np.full(n, np.nan), np.full(n, np.nan))
    image, point, col, row = [], [], [], []
    for name, m in models.items():
        c, r = m.image_from_ground(lon, lat, h)
        image += [name] * n
        point += list(ids)
        col.append(c)
        row.append(r)
    # One extra single-ray check point, seen only in image a.
    s_lon, s_lat, s_h = lon[0] + 0.01, lat[0], h[0]
    pts = GroundPoints(
        ids + ("single",), roles + (PointRole.CHECK,), np.append(lon, s_lon), np.append(lat, s_lat),
        np.append(h, s_h), np.full(n + 1, np.nan), np.full(n + 1, np.nan),
    )  # fmt: skip
    c1, r1 = a.image_from_ground(s_lon, s_lat, s_h)
    image.append("a")
    point.append("single")
    col.append(c1)
    row.append(r1)
    obs = ImageObservations(
        tuple(image), tuple(point), np.concatenate(col), np.concatenate(row), np.ones(2 * n + 1)
    )
    return models, pts, obs, LocalFrame(a.lon_off, a.lat_off, a.h_off)


def test_exact_models_give_zero_errors() -> None:
    models, pts, obs, frame = _block()
    err = point_errors(models, pts, obs, frame)
    s = summarise(err, PointRole.CHECK)
    assert s.count == 26 and s.n_observations == 51
    assert s.rmse_px < 1e-6 and s.rmse_3d_m < 1e-4


def test_known_shift_in_one_image_shows_in_pixels_and_metres() -> None:
    models, pts, obs, frame = _block()
    shifted = dict(models)
    shifted["a"] = CorrectedRpc.from_affine(models["a"], np.array([[2.0, 0, 0], [0.0, 0, 0]]))
    err = point_errors(shifted, pts, obs, frame)
    s = summarise(err, PointRole.CHECK)
    # Image a's residuals are -2 px in col (26 observations), image b's are 0 (25).
    assert np.isclose(s.rmse_col_px, np.sqrt(4.0 * 26 / 51), atol=1e-6)
    gsd_x_m = 0.2 * 111_320.0 * np.cos(np.radians(52.5)) / 20000.0
    # The single-ray point is mono-plotted at its surveyed height: 2 px west, no height error.
    k = err.point_ids.index("single")
    assert err.n_rays[k] == 1 and np.isnan(err.dh_m[k])
    assert abs(err.dx_m[k] + 2 * gsd_x_m) < 0.1 * gsd_x_m
    assert s.rmse_row_px < 1e-6
    # Ground error: the two rays disagree by 2 px across track; least squares splits it, so the
    # point moves east by about one ground pixel (0.2 deg of longitude over 20000 columns).
    two_ray_checks = (err.n_rays == 2) & np.array([r is PointRole.CHECK for r in err.roles])
    rmse_x_two = np.sqrt(np.mean(err.dx_m[two_ray_checks] ** 2))
    assert abs(rmse_x_two - gsd_x_m) < 0.1 * gsd_x_m
    assert s.rmse_y_m < 0.1 * s.rmse_x_m
    g = summarise(err, PointRole.GCP)
    assert g.count == 25
    d = s.as_dict()
    assert set(d) >= {
        "count",
        "rmse_col_px",
        "rmse_row_px",
        "rmse_px",
        "rmse_x_m",
        "rmse_y_m",
        "rmse_plane_m",
        "rmse_h_m",
        "rmse_3d_m",
    }


def test_ground_errors_are_taken_at_the_surveyed_point_not_the_block_origin() -> None:
    """A survey 1 m too high reads dh = -1 m, dx = dy = 0 even when the block's ENU origin is
    ~40 km away (its up axis leans 6 mrad there: 6 mm of horizontal error per metre before)."""
    models, pts, obs, _ = _block()
    a = models["a"]
    far = LocalFrame(a.lon_off + 0.5, a.lat_off + 0.15, 0.0)
    raised = GroundPoints(pts.ids, pts.roles, pts.lon_deg, pts.lat_deg, pts.h_m + 1.0,
                          pts.sigma_xy_m, pts.sigma_h_m)  # fmt: skip
    err = point_errors(models, raised, obs, far)
    two = err.n_rays == 2
    assert np.allclose(err.dh_m[two], -1.0, atol=1e-4)
    assert np.abs(err.dx_m[two]).max() < 1e-4 and np.abs(err.dy_m[two]).max() < 1e-4
    exact = point_errors(models, pts, obs, far)
    assert np.nanmax(np.abs(np.column_stack([exact.dx_m, exact.dy_m, exact.dh_m]))) < 1e-4


def test_metre_rmses_of_known_survey_offsets() -> None:
    """Surveyed check points displaced by known ENU offsets (±3 m east, ∓4 m north, ±1.2 m up;
    the single-ray point horizontally only) read back as −offset: rmse_x 3, rmse_y 4, rmse_plane
    hypot(3, 4) = 5, rmse_h 1.2 and rmse_3d sqrt(25 + 1.44) over the two-ray points."""
    models, pts, obs, frame = _block()
    lon, lat, h = pts.lon_deg.copy(), pts.lat_deg.copy(), pts.h_m.copy()
    offsets = {}
    for j, (pid, role) in enumerate(zip(pts.ids, pts.roles, strict=True)):
        if role is not PointRole.CHECK:
            continue
        s = 1.0 if j % 4 < 2 else -1.0
        d = np.array([3.0 * s, -4.0 * s, 0.0 if pid == "single" else 1.2 * s])
        at = LocalFrame(pts.lon_deg[j], pts.lat_deg[j], pts.h_m[j])
        lo, la, hh = at.geodetic_from_enu(d[None])
        lon[j], lat[j], h[j] = lo[0], la[0], hh[0]
        offsets[pid] = d
    assert len(offsets) == 26
    displaced = GroundPoints(pts.ids, pts.roles, lon, lat, h, pts.sigma_xy_m, pts.sigma_h_m)
    err = point_errors(models, displaced, obs, frame)
    for k, pid in enumerate(err.point_ids):
        if pid in offsets:  # estimated − surveyed = −offset
            got = [err.dx_m[k], err.dy_m[k], 0.0 if pid == "single" else err.dh_m[k]]
            np.testing.assert_allclose(got, -offsets[pid], atol=1e-3)
    s = summarise(err, PointRole.CHECK)
    assert s.count == 26
    np.testing.assert_allclose(s.rmse_x_m, 3.0, atol=1e-3)
    np.testing.assert_allclose(s.rmse_y_m, 4.0, atol=1e-3)
    np.testing.assert_allclose(s.rmse_plane_m, 5.0, atol=1e-3)
    np.testing.assert_allclose(s.rmse_plane_m, np.hypot(s.rmse_x_m, s.rmse_y_m), atol=1e-9)
    np.testing.assert_allclose(s.max_plane_m, 5.0, atol=1e-3)
    np.testing.assert_allclose(s.rmse_h_m, 1.2, atol=1e-3)
    np.testing.assert_allclose(s.rmse_3d_m, np.sqrt(25.0 + 1.44), atol=1e-3)
    g = summarise(err, PointRole.GCP)  # GCPs were not moved
    assert g.count == 25 and g.rmse_3d_m < 1e-4


def test_summarise_metre_rmses_by_hand() -> None:
    """Hand-built errors: two checks (one single-ray, no height) and a GCP left out."""
    e = PointErrors(
        obs_image=("a", "b", "a", "a"),
        obs_point=("p", "p", "q", "g"),
        dcol_px=np.array([3.0, -1.0, 0.0, 50.0]),
        drow_px=np.array([4.0, 1.0, 2.0, 50.0]),
        point_ids=("p", "q", "g"),
        roles=(PointRole.CHECK, PointRole.CHECK, PointRole.GCP),
        dx_m=np.array([1.0, -2.0, 100.0]),
        dy_m=np.array([2.0, 0.0, 100.0]),
        dh_m=np.array([-2.0, np.nan, 100.0]),
        n_rays=np.array([2, 1, 1]),
    )
    s = summarise(e, PointRole.CHECK)
    assert (s.count, s.n_observations) == (2, 3)
    assert np.isclose(s.rmse_col_px, np.sqrt((9 + 1 + 0) / 3))
    assert np.isclose(s.rmse_row_px, np.sqrt((16 + 1 + 4) / 3))
    assert np.isclose(s.rmse_px, np.sqrt((25 + 2 + 4) / 3))
    assert np.isclose(s.max_px, 5.0)
    assert np.isclose(s.rmse_x_m, np.sqrt((1 + 4) / 2))
    assert np.isclose(s.rmse_y_m, np.sqrt((4 + 0) / 2))
    assert np.isclose(s.rmse_plane_m, np.sqrt((5 + 4) / 2))  # sqrt(mean(x² + y²))
    assert np.isclose(s.max_plane_m, np.sqrt(5.0))
    assert np.isclose(s.rmse_h_m, 2.0)  # the single-ray point has no height error
    assert np.isclose(s.rmse_3d_m, 3.0)  # sqrt(1 + 4 + 4), two-ray point only
