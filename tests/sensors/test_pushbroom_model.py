"""PushbroomModel on synthetic orbits: contract, geometric truth, corrections, strips, bad input."""

from __future__ import annotations

import numpy as np
import pytest

from blockgraph.errors import InvalidInputError
from blockgraph.frames.dem import GridDem
from blockgraph.frames.geodesy import Ellipsoid, ecef_from_geodetic, geodetic_from_ecef
from blockgraph.sensors.pushbroom import (
    Ephemeris,
    EphemerisInterpolation,
    LinearLineTime,
    LookAnglePolynomialDetector,
    LookAngleTableDetector,
    PushbroomCorrection,
    PushbroomModel,
    QuaternionAttitude,
    TabulatedLineTime,
    orbital_frame_ecef,
    quaternion_from_rotation,
    rotation_from_quaternion,
    rotation_from_rpy,
)
from blockgraph.sensors.pushbroom.synthetic import (
    AttitudeJitter,
    CircularOrbit,
    kompsat3a_like_scene,
    split_strip,
    synthetic_pushbroom,
    zy3_like_triplet,
)
from tests.sensors.contract import check_sensor_contract

LON, LAT = 110.0, 35.0


@pytest.fixture(scope="module")
def orbit() -> CircularOrbit:
    return CircularOrbit.over(LON, LAT, altitude_m=505e3, inclination_deg=97.4)


@pytest.fixture(scope="module")
def forward(orbit: CircularOrbit) -> PushbroomModel:
    return synthetic_pushbroom(
        orbit,
        lon_deg=LON,
        lat_deg=LAT,
        n_cols=6000,
        n_rows=9000,
        gsd_m=2.1,
        view_pitch_deg=22.0,
        name="fwd",
    )


def test_contract_synthetic_views(orbit: CircularOrbit, forward: PushbroomModel) -> None:
    rng = np.random.default_rng(1)
    check_sensor_contract(forward, rng, tol_px=1e-6)
    jit = AttitudeJitter.random(rng, amplitude_rad=2e-6)
    wobbly = synthetic_pushbroom(
        orbit,
        lon_deg=LON,
        lat_deg=LAT,
        n_cols=3000,
        n_rows=5000,
        view_pitch_deg=-22.0,
        view_roll_deg=5.0,
        attitude_drift_rad_s=(1e-6, -2e-6, 5e-7),
        jitter=jit,
    )
    check_sensor_contract(wobbly, rng, tol_px=1e-6)


def test_orbit_is_circular_and_sun_synchronous_inclined(orbit: CircularOrbit) -> None:
    t = np.linspace(-300, 300, 61)
    p, v = orbit.state_ecef(t)
    r = np.linalg.norm(p, axis=1)
    assert np.ptp(r) < 1e-6
    lon, lat, h = geodetic_from_ecef(p[30])
    assert abs(lon - LON) < 1e-9 and abs(lat - LAT) < 0.25  # geocentric vs geodetic latitude
    # ECEF velocity equals the numerical derivative of the ECEF position.
    dt = 1e-3
    pp, _ = orbit.state_ecef(t + dt)
    pm, _ = orbit.state_ecef(t - dt)
    assert np.abs((pp - pm) / (2 * dt) - v).max() < 1e-3
    # Descending pass: latitude decreases.
    assert geodetic_from_ecef(p[31])[1] < geodetic_from_ecef(p[29])[1]


def test_ephemeris_interpolation_matches_the_orbit(orbit: CircularOrbit) -> None:
    t = np.linspace(-20.0, 20.0, 577)
    p_true, v_true = orbit.state_ecef(t)
    herm = orbit.ephemeris(-30, 30, 5.0)
    p, v = herm.state_at(t)
    assert np.abs(p - p_true).max() < 2e-3 and np.abs(v - v_true).max() < 1e-3
    samples_t = np.arange(-30.0, 30.1, 5.0)
    lag = Ephemeris(
        samples_t, orbit.state_ecef(samples_t)[0], None, EphemerisInterpolation.LAGRANGE, 8
    )
    p2, v2 = lag.state_at(t)
    assert np.abs(p2 - p_true).max() < 1e-4 and np.abs(v2 - v_true).max() < 1e-4
    assert np.isnan(herm.state_at([40.0])[0]).all()


def test_gsd_view_angle_and_centre(forward: PushbroomModel, orbit: CircularOrbit) -> None:
    # Target at the image centre.
    col, row = forward.image_from_ground([LON], [LAT], [0.0])
    assert abs(col[0] - 2999.5) < 1e-5 and abs(row[0] - 4499.5) < 1e-5
    # The centre ray makes ~22 deg with the local vertical at the satellite (plus Earth curvature).
    s = forward.camera_position_ecef(row)[0]
    d = forward.look_vectors_ecef(col, row)[0]
    off_nadir = np.degrees(np.arccos(np.dot(-s / np.linalg.norm(s), d)))
    assert abs(off_nadir - 22.0) < 0.05
    # Oblique GSD: across = IFOV x slant range; along = footprint speed x line period (~ nadir GSD
    # with a fixed pitch: the footprint moves with the sub-satellite point).
    lon, lat = forward.ground_from_image(
        [2999.5, 3000.5, 2999.5], [4499.5, 4499.5, 4500.5], [0.0] * 3
    )
    p = ecef_from_geodetic(lon, lat, 0.0)
    across, along = np.linalg.norm(p[1] - p[0]), np.linalg.norm(p[2] - p[0])
    slant = np.linalg.norm(p[0] - s)
    assert abs(across - 2.1 * slant / 505e3) < 0.05
    assert abs(along - 2.1) < 0.1
    # Ground point of the nadir view is under the satellite.
    nadir = synthetic_pushbroom(orbit, lon_deg=LON, lat_deg=LAT, n_cols=2000, n_rows=2000)
    lo, la = nadir.ground_from_image([999.5], [999.5], [0.0])
    assert abs(lo[0] - LON) < 1e-9 and abs(la[0] - LAT) < 1e-9


def test_height_is_exact_and_ray_is_straight(forward: PushbroomModel) -> None:
    rng = np.random.default_rng(2)
    col, row = rng.uniform(0, 6000, 200), rng.uniform(0, 9000, 200)
    for h in (-400.0, 0.0, 8800.0):
        p = forward.ground_from_image_ecef(col, row, np.full(200, h))
        assert np.abs(geodetic_from_ecef(p)[2] - h).max() < 1e-6
        s = forward.camera_position_ecef(row)
        d = forward.look_vectors_ecef(col, row)
        u = (p - s) / np.linalg.norm(p - s, axis=1, keepdims=True)
        assert np.abs(u - d).max() < 1e-12


def test_dem_localisation(forward: PushbroomModel) -> None:
    lon = np.linspace(LON - 0.3, LON + 0.3, 61)
    lat = np.linspace(LAT + 0.5, LAT - 0.5, 101)
    lg, la = np.meshgrid(lon, lat)
    heights = 500 + 300 * np.sin(lg * 20) * np.cos(la * 15)
    dem = GridDem(heights, lon[0], lat[0], lon[1] - lon[0], lat[1] - lat[0])
    rng = np.random.default_rng(3)
    col, row = rng.uniform(0, 6000, 300), rng.uniform(0, 9000, 300)
    lo, la2, h = forward.ground_from_image_dem(col, row, dem)
    assert np.isfinite(h).all()
    assert np.abs(dem.height_at(lo, la2) - h).max() < 1e-3
    c2, r2 = forward.image_from_ground(lo, la2, h)
    assert np.hypot(c2 - col, r2 - row).max() < 1e-5


def test_corrections_move_the_image_as_expected(forward: PushbroomModel) -> None:
    ident = forward.identity_correction(attitude_order=1, position_order=1)
    assert ident.is_identity and ident.time_scale_s > 0
    same = forward.with_correction(ident)
    rng = np.random.default_rng(4)
    col, row = rng.uniform(0, 6000, 50), rng.uniform(0, 9000, 50)
    lon, lat = forward.ground_from_image(col, row, 0.0)
    c, r = same.image_from_ground(lon, lat, 0.0)
    assert np.abs(c - col).max() < 1e-6 and np.abs(r - row).max() < 1e-6
    slant = np.linalg.norm(
        forward.ground_from_image_ecef([2999.5], [4499.5], [0.0])
        - forward.camera_position_ecef([4499.5])
    )
    ifov = forward.detector.pitch_m / forward.detector.focal_length_m
    # A pitch offset (looking further forward) images a fixed ground point earlier: by the
    # footprint shift dp * slant / cos(incidence) over the along-track GSD (2.1 m).
    dp = 10e-6
    pitched = forward.with_correction(PushbroomCorrection(attitude_coeffs_rad=[[0.0], [dp], [0.0]]))
    c, r = pitched.image_from_ground(lon, lat, 0.0)
    expect_rows = -dp * slant / np.cos(np.radians(22.0 + 1.6)) / 2.1
    assert (
        abs(np.median(r - row) / expect_rows - 1) < 0.05
        and abs(np.median(c - col)) < 0.05 * dp / ifov
    )
    # A roll offset about x_orb (boresight towards -y) moves ground points to larger columns by
    # dp cos(pitch) / ifov: the camera is pitched 22 deg from the roll axis's normal plane.
    rolled = forward.with_correction(PushbroomCorrection(attitude_coeffs_rad=[[dp], [0.0], [0.0]]))
    c, r = rolled.image_from_ground(lon, lat, 0.0)
    assert abs(np.median(c - col) - dp * np.cos(np.radians(22.0)) / ifov) < 0.01 * dp / ifov
    # An across-track position bias of +x m moves the image of a fixed point by -x / GSD columns.
    shifted = forward.with_correction(PushbroomCorrection(position_coeffs_m=[[0.0], [10.0], [0.0]]))
    c, r = shifted.image_from_ground(lon, lat, 0.0)
    gsd_across = ifov * slant
    assert abs(np.median(c - col) + 10.0 / gsd_across) < 0.05
    # A look-angle scale stretches columns about the principal point.
    scaled = forward.with_correction(PushbroomCorrection(look_angle_scale=1e-4))
    c, _ = scaled.image_from_ground(lon, lat, 0.0)
    expect = 2999.5 + (col - 2999.5) / (1 + 1e-4)
    assert np.abs(c - expect).max() < 0.05
    # Parameter vector round trip.
    corr = PushbroomCorrection(
        np.arange(6.0).reshape(3, 2) * 1e-6, np.arange(3.0)[:, None], 1e-5, 1.0, 2.0
    )
    v = corr.to_vector()
    assert len(v) == len(corr.parameter_names()) == 6 + 3 + 1
    back = PushbroomCorrection.identity(1.0, 2.0, 1, 0).with_vector(v)
    assert (
        np.array_equal(back.attitude_coeffs_rad, corr.attitude_coeffs_rad)
        and back.look_angle_scale == 1e-5
    )


def test_strip_scenes_share_the_orbit(orbit: CircularOrbit) -> None:
    strip = synthetic_pushbroom(
        orbit, lon_deg=LON, lat_deg=LAT, n_cols=4000, n_rows=30000, name="strip"
    )
    scenes = split_strip(strip, scene_rows=10000, overlap_rows=400)
    assert [s.name for s in scenes] == ["strip_s00", "strip_s01", "strip_s02"]
    # A point in the overlap of scenes 0 and 1 appears in both at rows differing by the scene step.
    lon, lat = strip.ground_from_image([1234.5], [9800.0], [300.0])
    c0, r0 = scenes[0].image_from_ground(lon, lat, [300.0])
    c1, r1 = scenes[1].image_from_ground(lon, lat, [300.0])
    assert abs(r0[0] - 9800.0) < 1e-6 and abs(r1[0] - (9800.0 - 9600.0)) < 1e-6
    assert abs(c0[0] - c1[0]) < 1e-9
    with pytest.raises(InvalidInputError):
        split_strip(strip, 10000, 10000)


def test_presets() -> None:
    tri = zy3_like_triplet(LON, LAT, n_rows=3000, n_cols=2000)
    for m in tri.values():
        c, r = m.image_from_ground([LON], [LAT], [0.0])
        assert abs(c[0] - 999.5) < 1e-3 and abs(r[0] - 0.5 * (m.n_rows - 1)) < 1e-3
    t_f, t_b = tri["fwd"].image_time_span_s, tri["bwd"].image_time_span_s
    assert t_f[1] < 0 < t_b[0]  # forward view first
    k3a = kompsat3a_like_scene(127.0, 37.5, n_cols=2400, n_rows=2400)
    lo, la = k3a.ground_from_image([1199.5, 1200.5], [1199.5, 1199.5], [0.0, 0.0])
    p = ecef_from_geodetic(lo, la, 0.0)
    assert abs(np.linalg.norm(p[1] - p[0]) - 0.55) < 0.01


def test_quaternion_attitude_and_rotations() -> None:
    rng = np.random.default_rng(5)
    rot = rotation_from_rpy(
        rng.uniform(-3, 3, 50), rng.uniform(-1.5, 1.5, 50), rng.uniform(-3, 3, 50)
    )
    q = quaternion_from_rotation(rot)
    assert np.abs(rotation_from_quaternion(q) - rot).max() < 1e-12
    assert np.abs(np.einsum("nij,nkj->nik", rot, rot) - np.eye(3)).max() < 1e-12
    # Slerp between two rotations about z is a rotation about z by the interpolated angle.
    qs = quaternion_from_rotation(rotation_from_rpy([0, 0], [0, 0], [0.0, 0.4]))
    att = QuaternionAttitude(np.array([0.0, 2.0]), -qs)  # sign does not matter
    r = att.ecef_from_body([0.5])
    assert np.abs(r - rotation_from_rpy(0.0, 0.0, 0.1)).max() < 1e-12
    assert np.isnan(att.ecef_from_body([2.5])).all()
    # Orbital frame: right-handed, z to nadir, x ~ velocity.
    s = np.array([[7e6, 0, 0]])
    v = np.array([[0, 7.5e3, 10.0]])
    o = orbital_frame_ecef(s, v)[0]
    assert (
        np.allclose(o[:, 2], [-1, 0, 0]) and o[1, 0] > 0.999 and abs(np.linalg.det(o) - 1) < 1e-12
    )


def test_detector_kinds_round_trip(forward: PushbroomModel) -> None:
    from dataclasses import replace

    poly = LookAnglePolynomialDetector([1e-5, 2e-9], [-0.0135, 4.5e-6, 1e-12], col_ref=0.0)
    cols = np.arange(0.0, 6000.0, 50.0)
    ta, tc, _, _ = poly.tangents(cols)
    table = LookAngleTableDetector(cols, ta, tc)
    for det in (poly, table):
        m = replace(forward, detector=det)
        check_sensor_contract(m, np.random.default_rng(6), tol_px=1e-6)


def test_non_earth_ellipsoid() -> None:
    mars = Ellipsoid(3396190.0, 3376200.0, "Mars")
    orbit = CircularOrbit.over(30.0, 10.0, 300e3, 93.0, ellipsoid=mars, descending=False)
    orbit = CircularOrbit(
        orbit.radius_m,
        orbit.inclination_deg,
        orbit.raan_deg,
        orbit.arg_lat0_deg,
        4.282837e13,
        7.088218e-5,
    )
    m = synthetic_pushbroom(
        orbit, lon_deg=30.0, lat_deg=10.0, n_cols=5000, n_rows=5000, gsd_m=6.0, ellipsoid=mars
    )
    check_sensor_contract(m, np.random.default_rng(7))
    c, r = m.image_from_ground([30.0], [10.0], [0.0])
    assert abs(c[0] - 2499.5) < 1e-3 and abs(r[0] - 2499.5) < 1e-3


def test_tabulated_line_time() -> None:
    lt = TabulatedLineTime(np.array([0.0, 100.0, 300.0]), np.array([1.0, 1.1, 1.5]))
    assert np.allclose(lt.time_from_row([50.0, 200.0, 400.0]), [1.05, 1.3, 1.7])
    assert np.allclose(lt.row_from_time(lt.time_from_row([12.5, 250.0])), [12.5, 250.0])
    with pytest.raises(InvalidInputError, match="non-monotonic"):
        TabulatedLineTime(np.array([0.0, 1.0, 2.0]), np.array([0.0, 1.0, 0.5]))


def test_bad_inputs_raise_named_errors(forward: PushbroomModel) -> None:
    from dataclasses import replace

    t = np.array([0.0, 1.0, 1.0, 2.0])
    with pytest.raises(InvalidInputError, match="strictly increasing"):
        Ephemeris(t, np.zeros((4, 3)) + 7e6, np.zeros((4, 3)))
    with pytest.raises(InvalidInputError, match="not normalised"):
        QuaternionAttitude(np.array([0.0, 1.0]), np.array([[1.0, 0, 0, 0], [0.9, 0, 0, 0]]))
    with pytest.raises(InvalidInputError, match="strictly increasing"):
        QuaternionAttitude(np.array([1.0, 0.0]), np.array([[1.0, 0, 0, 0], [1.0, 0, 0, 0]]))
    with pytest.raises(InvalidInputError, match="does not cover"):
        replace(
            forward,
            line_time=LinearLineTime(
                forward.line_time.time_ref_s + 100.0, forward.line_time.line_period_s
            ),
        )
    with pytest.raises(InvalidInputError, match="rotation"):
        replace(forward, body_from_camera=np.diag([1.0, 1.0, -1.0]))
    with pytest.raises(InvalidInputError, match="line_period_s"):
        LinearLineTime(0.0, -1e-4)
    with pytest.raises(InvalidInputError, match="HERMITE"):
        Ephemeris(np.array([0.0, 1.0]), np.ones((2, 3)), None)
    with pytest.raises(InvalidInputError, match="shape"):
        PushbroomCorrection(attitude_coeffs_rad=np.zeros((2, 1)))
    with pytest.raises(InvalidInputError, match="linear term"):
        LookAnglePolynomialDetector([0.0], [0.01])
    with pytest.raises(InvalidInputError, match="Earth"):
        replace(
            forward, ellipsoid=Ellipsoid(3396190.0, 3376200.0, "Mars"), atmospheric_refraction=True
        )
    with pytest.raises(InvalidInputError, match="AttitudeJitter"):
        AttitudeJitter(np.zeros((2, 3)), np.zeros(3), np.zeros((2, 3)))
    # Points that cannot be imaged give NaN, not an exception.
    c, r = forward.image_from_ground([LON + 90.0, np.nan], [LAT, LAT], [0.0, 0.0])
    assert np.isnan(c).all() and np.isnan(r).all()


def test_light_path_corrections_round_trip_and_size(forward: PushbroomModel) -> None:
    from dataclasses import replace

    rng = np.random.default_rng(8)
    full = replace(
        forward,
        velocity_aberration=True,
        atmospheric_refraction=True,
        lever_arm_body_m=np.array([0.5, -0.2, 1.0]),
    )
    check_sensor_contract(full, rng, tol_px=1e-6)
    # Aberration moves the ground point by ~ v/c x slant range (~2.5e-5 x 545 km ~ 14 m).
    col, row = np.array([2999.5]), np.array([4499.5])
    p0 = forward.ground_from_image_ecef(col, row, [0.0])
    pa = replace(forward, velocity_aberration=True).ground_from_image_ecef(col, row, [0.0])
    assert 10.0 < np.linalg.norm(pa - p0) < 18.0
    # Refraction at 22 deg off nadir: K tan(alpha) x slant / cos(incidence) ~ 1 m, towards nadir.
    pr = replace(forward, atmospheric_refraction=True).ground_from_image_ecef(col, row, [0.0])
    s = forward.camera_position_ecef(row)[0]
    shift = np.linalg.norm(pr - p0)
    assert 0.5 < shift < 2.0
    nadir_ground = s * (6371e3 / np.linalg.norm(s))
    assert np.linalg.norm(pr - nadir_ground) < np.linalg.norm(p0 - nadir_ground)


def test_projection_jacobian_matches_finite_differences(forward: PushbroomModel) -> None:
    from dataclasses import replace

    rng = np.random.default_rng(9)
    for m in (forward, replace(forward, velocity_aberration=True, atmospheric_refraction=True)):
        col, row = rng.uniform(0, 6000, 100), rng.uniform(0, 9000, 100)
        h = rng.uniform(0, 2000, 100)
        lon, lat = m.ground_from_image(col, row, h)
        proj = m.project(lon, lat, h, jacobian=True)
        assert proj.valid.all() and np.abs(proj.col - col).max() < 1e-6
        steps = (2e-6, 2e-6, 0.5)
        num = np.empty((100, 2, 3))
        for k, dk in enumerate(steps):
            d = [np.zeros(100), np.zeros(100), np.zeros(100)]
            d[k][:] = dk
            a = m.project(lon + d[0], lat + d[1], h + d[2])
            b = m.project(lon - d[0], lat - d[1], h - d[2])
            num[:, 0, k] = (a.col - b.col) / (2 * dk)
            num[:, 1, k] = (a.row - b.row) / (2 * dk)
        scale = np.abs(num).max(axis=(0, 2), keepdims=True)  # per image axis
        assert (np.abs(proj.jac_geodetic - num) / scale).max() < 1e-5


def test_polynomial_quaternion_attitude(forward: PushbroomModel) -> None:
    from dataclasses import replace

    from blockgraph.sensors.pushbroom import PolynomialQuaternionAttitude

    # Fit a cubic through the orbital attitude's quaternions and use it instead.
    t0, t1 = forward.image_time_span_s
    ts = np.linspace(t0 - 1, t1 + 1, 50)
    q = quaternion_from_rotation(forward.attitude.ecef_from_body(ts, forward.ephemeris))
    q *= np.sign(q[:, :1])
    tm, sc = 0.5 * (t0 + t1), 0.5 * (t1 - t0)
    coeffs = np.stack(
        [np.polynomial.polynomial.polyfit((ts - tm) / sc, q[:, k], 3) for k in range(4)]
    )
    att = PolynomialQuaternionAttitude(coeffs, tm, sc, (t0 - 1, t1 + 1))
    m = replace(forward, attitude=att)
    check_sensor_contract(m, np.random.default_rng(10))
    lon, lat = forward.ground_from_image([100.0, 5000.0], [100.0, 8000.0], [0.0, 0.0])
    c, r = m.image_from_ground(lon, lat, [0.0, 0.0])
    assert np.hypot(c - [100.0, 5000.0], r - [100.0, 8000.0]).max() < 0.05
    with pytest.raises(InvalidInputError, match="norm"):
        PolynomialQuaternionAttitude(coeffs * 1.1, tm, sc, (t0, t1))
    assert np.isnan(att.ecef_from_body([t1 + 5.0])).all()


def test_attitude_drift_correction_grows_with_time(forward: PushbroomModel) -> None:
    corr = forward.identity_correction(attitude_order=1)
    drift = corr.with_vector(np.r_[0.0, 0.0, 0.0, 5e-6, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])  # roll drift
    m = forward.with_correction(drift)
    rows = np.array([0.0, 4499.5, 8999.0])
    lon, lat = forward.ground_from_image(np.full(3, 2999.5), rows, np.zeros(3))
    c, _ = m.image_from_ground(lon, lat, np.zeros(3))
    dc = c - 2999.5
    # tau = -1, 0, +1 at the first, middle, last rows: shifts antisymmetric, zero in the middle.
    assert abs(dc[1]) < 1e-3 and dc[0] < -0.5 and dc[2] > 0.5 and abs(dc[0] + dc[2]) < 0.05


def test_correction_jacobian_matches_finite_differences(forward: PushbroomModel) -> None:
    corr = forward.identity_correction(attitude_order=2, position_order=1)
    v0 = np.r_[1e-6, -2e-6, 3e-6, 1e-7, 0, 0, 0, 0, 0, 1.0, 2.0, -1.0, 0.5, 0, 0, 1e-5]
    corr = corr.with_vector(v0)
    m = forward.with_correction(corr)
    rng = np.random.default_rng(12)
    col, row, h = rng.uniform(0, 6000, 40), rng.uniform(0, 9000, 40), rng.uniform(0, 1000, 40)
    pts = m.ground_from_image_ecef(col, row, h)
    jac = m.jacobian_image_from_correction(pts, col, row)
    names = corr.parameter_names()
    assert jac.shape == (40, 2, len(names))
    for k, name in enumerate(names):
        step = 0.1 if name.split("_")[0] in ("along", "across", "radial") else 1e-6
        dv = np.zeros_like(v0)
        dv[k] = step
        cp, rp = m.with_correction(corr.with_vector(v0 + dv)).image_from_ecef(pts)
        cm, rm = m.with_correction(corr.with_vector(v0 - dv)).image_from_ecef(pts)
        num = np.stack([(cp - cm) / (2 * step), (rp - rm) / (2 * step)], axis=1)
        assert np.abs(jac[:, :, k] - num).max() <= 1e-6 * np.abs(num).max() + 1e-9, name
