"""Mars geodesy: local NED <-> geodetic latitude, longitude, height, through ECEF.

The ellipsoid is the paper's Martian reference ellipsoid (Sect. 2.1): semi-major axis
a = 3396.2 km, first eccentricity squared e^2 = 0.0117. The take-off point (origin of the
I-frame) is 14.035 deg S, 58.5 deg W at the bottom of Valles Marineris, geodetic height -4906 m
(Sect. 5). The I-frame is the plane tangent to the ellipsoid normal at the origin; the mapping
below is exact (no flat-planet approximation), so a position that crosses MAVLink as lat/lon/alt
comes back as the same NED vector up to the message's quantisation.

Scalar math (the ``math`` module, double precision) on purpose: the codec calls this once per
lockstep exchange and numpy's per-call overhead would dominate three-element work.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

A_MARS = 3396200.0  # semi-major axis a, m (paper Sect. 2.1)
E2_MARS = 0.0117  # first eccentricity squared e^2, - (paper Sect. 2.1)

ORIGIN_LAT_DEG = -14.035  # 14.035 deg S (paper Sect. 1, 2.1)
ORIGIN_LON_DEG = -58.5  # 58.5 deg W
ORIGIN_H_M = -4906.0  # geodetic height of the take-off point, m (paper Sect. 5)


def meridian_radius(lat_rad: float, a: float = A_MARS, e2: float = E2_MARS) -> float:
    """Radius of curvature in the meridian M(lat), m: d(north)/d(lat) at height 0."""
    s = math.sin(lat_rad)
    return a * (1.0 - e2) / (1.0 - e2 * s * s) ** 1.5


def prime_vertical_radius(lat_rad: float, a: float = A_MARS, e2: float = E2_MARS) -> float:
    """Radius of curvature in the prime vertical N(lat), m."""
    s = math.sin(lat_rad)
    return a / math.sqrt(1.0 - e2 * s * s)


def geodetic_to_ecef(
    lat_rad: float, lon_rad: float, h_m: float, a: float = A_MARS, e2: float = E2_MARS
) -> tuple[float, float, float]:
    """Geodetic (lat, lon in rad, height above the ellipsoid in m) -> planet-fixed x, y, z in m."""
    sl, cl = math.sin(lat_rad), math.cos(lat_rad)
    n = a / math.sqrt(1.0 - e2 * sl * sl)
    return ((n + h_m) * cl * math.cos(lon_rad), (n + h_m) * cl * math.sin(lon_rad), (n * (1.0 - e2) + h_m) * sl)


def ecef_to_geodetic(
    x: float, y: float, z: float, a: float = A_MARS, e2: float = E2_MARS
) -> tuple[float, float, float]:
    """Planet-fixed x, y, z in m -> geodetic (lat, lon in rad, height in m).

    Heikkinen's closed form (as given by Zhu 1993): no iteration, so its cost and accuracy do
    not depend on where the point is; double precision gives nanometres near the surface.
    Not valid within a few km of the planet's centre, which no vehicle reaches.
    """
    b2 = a * a * (1.0 - e2)
    ep2 = (a * a - b2) / b2  # second eccentricity squared
    p = math.hypot(x, y)
    f = 54.0 * b2 * z * z
    g = p * p + (1.0 - e2) * z * z - e2 * (a * a - b2)
    c = e2 * e2 * f * p * p / (g * g * g)
    s = (1.0 + c + math.sqrt(c * c + 2.0 * c)) ** (1.0 / 3.0)
    k = s + 1.0 + 1.0 / s
    pp = f / (3.0 * k * k * g * g)
    q = math.sqrt(1.0 + 2.0 * e2 * e2 * pp)
    r0 = -(pp * e2 * p) / (1.0 + q) + math.sqrt(
        0.5 * a * a * (1.0 + 1.0 / q) - pp * (1.0 - e2) * z * z / (q * (1.0 + q)) - 0.5 * pp * p * p
    )
    u = math.hypot(p - e2 * r0, z)
    v = math.sqrt((p - e2 * r0) ** 2 + (1.0 - e2) * z * z)
    z0 = b2 * z / (a * v)
    h = u * (1.0 - b2 / (a * v))
    lat = math.atan2(z + ep2 * z0, p)
    lon = math.atan2(y, x)
    return lat, lon, h


@dataclass(frozen=True)
class GeodeticOrigin:
    """Origin of a local NED frame on an ellipsoid (default: the paper's Mars take-off point).

    Derived quantities (origin in ECEF, the NED axes in ECEF) are computed once here because
    the codec converts every lockstep step.
    """

    lat_deg: float = ORIGIN_LAT_DEG
    lon_deg: float = ORIGIN_LON_DEG
    h_m: float = ORIGIN_H_M
    a: float = A_MARS
    e2: float = E2_MARS
    _ecef: tuple[float, float, float] = field(init=False, repr=False, compare=False)
    # rows: unit vectors north, east, down expressed in ECEF
    _ned_axes: tuple[tuple[float, float, float], ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not (-90.0 <= self.lat_deg <= 90.0) or not math.isfinite(self.lon_deg) or not math.isfinite(self.h_m):
            raise ValueError(f"invalid geodetic origin {self.lat_deg}, {self.lon_deg}, {self.h_m}")
        if not (self.a > 0.0 and 0.0 <= self.e2 < 1.0):
            raise ValueError(f"invalid ellipsoid a={self.a}, e2={self.e2}")
        lat, lon = math.radians(self.lat_deg), math.radians(self.lon_deg)
        sl, cl, so, co = math.sin(lat), math.cos(lat), math.sin(lon), math.cos(lon)
        object.__setattr__(self, "_ecef", geodetic_to_ecef(lat, lon, self.h_m, self.a, self.e2))
        axes = ((-sl * co, -sl * so, cl), (-so, co, 0.0), (-cl * co, -cl * so, -sl))
        object.__setattr__(self, "_ned_axes", axes)


MARS_ORIGIN = GeodeticOrigin()


def ned_to_ecef(pos_ned: Sequence[float], origin: GeodeticOrigin = MARS_ORIGIN) -> tuple[float, float, float]:
    """Local NED position (m) -> planet-fixed x, y, z (m)."""
    n, e, d = float(pos_ned[0]), float(pos_ned[1]), float(pos_ned[2])
    (nx, ny, nz), (ex, ey, ez), (dx, dy, dz) = origin._ned_axes
    x0, y0, z0 = origin._ecef
    return (x0 + n * nx + e * ex + d * dx, y0 + n * ny + e * ey + d * dy, z0 + n * nz + e * ez + d * dz)


def ecef_to_ned(x: float, y: float, z: float, origin: GeodeticOrigin = MARS_ORIGIN) -> np.ndarray:
    """Planet-fixed x, y, z (m) -> local NED position (m) as a float64 array of 3."""
    x0, y0, z0 = origin._ecef
    dx, dy, dz = x - x0, y - y0, z - z0
    (nx, ny, nz), (ex, ey, ez), (ddx, ddy, ddz) = origin._ned_axes
    return np.array(
        (nx * dx + ny * dy + nz * dz, ex * dx + ey * dy + ez * dz, ddx * dx + ddy * dy + ddz * dz)
    )


def ned_to_geodetic(pos_ned: Sequence[float], origin: GeodeticOrigin = MARS_ORIGIN) -> tuple[float, float, float]:
    """Local NED position (m) -> (latitude deg, longitude deg in [-180, 180], height above ellipsoid m)."""
    lat, lon, h = ecef_to_geodetic(*ned_to_ecef(pos_ned, origin), origin.a, origin.e2)
    return math.degrees(lat), math.degrees(lon), h


def geodetic_to_ned(
    lat_deg: float, lon_deg: float, h_m: float, origin: GeodeticOrigin = MARS_ORIGIN
) -> np.ndarray:
    """(latitude deg, longitude deg, height above ellipsoid m) -> local NED position (m), float64[3]."""
    x, y, z = geodetic_to_ecef(math.radians(lat_deg), math.radians(lon_deg), h_m, origin.a, origin.e2)
    return ecef_to_ned(x, y, z, origin)
