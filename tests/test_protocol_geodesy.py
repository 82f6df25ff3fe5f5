import math

import numpy as np
import pytest

from protocol.geodesy import (
    A_MARS,
    E2_MARS,
    MARS_ORIGIN,
    GeodeticOrigin,
    ecef_to_geodetic,
    geodetic_to_ecef,
    geodetic_to_ned,
    meridian_radius,
    ned_to_geodetic,
    prime_vertical_radius,
)


def test_defaults_are_the_papers_take_off_point_and_ellipsoid():
    assert (MARS_ORIGIN.lat_deg, MARS_ORIGIN.lon_deg, MARS_ORIGIN.h_m) == (-14.035, -58.5, -4906.0)
    assert (A_MARS, E2_MARS) == (3396200.0, 0.0117)


def test_origin_maps_to_itself():
    lat, lon, h = ned_to_geodetic([0.0, 0.0, 0.0])
    assert lat == pytest.approx(-14.035, abs=1e-12)
    assert lon == pytest.approx(-58.5, abs=1e-12)
    assert h == pytest.approx(-4906.0, abs=1e-6)
    np.testing.assert_allclose(geodetic_to_ned(-14.035, -58.5, -4906.0), 0.0, atol=1e-6)


@pytest.mark.parametrize(
    "origin", [MARS_ORIGIN, GeodeticOrigin(lat_deg=45.0, lon_deg=170.0, h_m=1000.0)], ids=["paper", "other"]
)
def test_round_trip_under_a_millimetre_over_10_km(origin):
    rng = np.random.default_rng(20210415)
    points = rng.uniform([-1e4, -1e4, -1e4], [1e4, 1e4, 1e4], size=(2000, 3))
    worst = 0.0
    for p in points:
        back = geodetic_to_ned(*ned_to_geodetic(p, origin), origin)
        worst = max(worst, float(np.max(np.abs(back - p))))
    assert worst < 1e-3
    assert worst < 1e-6  # in fact double precision gives far better than the requirement


def test_north_east_down_directions_and_magnitudes():
    lat0 = math.radians(MARS_ORIGIN.lat_deg)
    m = meridian_radius(lat0) + MARS_ORIGIN.h_m
    n = prime_vertical_radius(lat0) + MARS_ORIGIN.h_m
    lat, lon, h = ned_to_geodetic([1.0, 0.0, 0.0])
    dlat = math.radians(lat - MARS_ORIGIN.lat_deg)
    assert dlat > 0.0  # north increases latitude (towards the equator from 14 S)
    assert dlat == pytest.approx(1.0 / m, rel=1e-6)  # ~1/M rad per m
    assert lon == pytest.approx(MARS_ORIGIN.lon_deg, abs=1e-12)
    lat, lon, h = ned_to_geodetic([0.0, 1.0, 0.0])
    assert math.radians(lon - MARS_ORIGIN.lon_deg) == pytest.approx(1.0 / (n * math.cos(lat0)), rel=1e-6)
    lat, lon, h = ned_to_geodetic([0.0, 0.0, -10.0])  # 10 m up
    assert h == pytest.approx(MARS_ORIGIN.h_m + 10.0, abs=1e-6)


def test_height_follows_the_curved_surface():
    # 10 km north along the tangent plane rises above the ellipsoid by ~ d^2 / (2 M)
    lat0 = math.radians(MARS_ORIGIN.lat_deg)
    m = meridian_radius(lat0)
    _, _, h = ned_to_geodetic([10_000.0, 0.0, 0.0])
    assert h - MARS_ORIGIN.h_m == pytest.approx(10_000.0**2 / (2 * m), rel=1e-2)


def test_ecef_inverse_against_the_forward_formula():
    rng = np.random.default_rng(7)
    for lat, lon, h in zip(rng.uniform(-89, 89, 500), rng.uniform(-180, 180, 500), rng.uniform(-8e3, 2e4, 500)):
        x, y, z = geodetic_to_ecef(math.radians(lat), math.radians(lon), h)
        lat2, lon2, h2 = ecef_to_geodetic(x, y, z)
        assert math.degrees(lat2) == pytest.approx(lat, abs=1e-10)
        assert math.degrees(lon2) == pytest.approx(lon, abs=1e-10)
        assert h2 == pytest.approx(h, abs=1e-6)


def test_bad_origin_is_rejected():
    with pytest.raises(ValueError):
        GeodeticOrigin(lat_deg=91.0)
    with pytest.raises(ValueError):
        GeodeticOrigin(e2=1.5)
