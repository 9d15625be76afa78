"""Frames and unit conversions: the only place the paper frame meets NED, geodetic and imperial units.

Paper inertial frame A-xyz (reconstruction section 0): x horizontal "forward/north", y up, z = x cross y
(to the right of x, i.e. east when x is north).  The trajectory (velocity) frame of a vehicle has x along the
velocity, y up in the vertical plane, z to the right; theta is the flight-path angle (nose up positive), psi the
heading, positive to the LEFT (a right-hand rotation about +y), so dz/dt = -V cos(theta) sin(psi).

Mapping to local NED at the scenario origin: north = x, east = z, down = -y; course chi = -psi; gamma = theta.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]

FT_TO_M = 0.3048
M_TO_FT = 1.0 / FT_TO_M
KT_TO_MPS = 1852.0 / 3600.0

#: decimals kept by :func:`deg_from_rad`
_DEG_DECIMALS = 9


def deg_from_rad(angle_rad: float) -> float:
    """An angle in the degrees a user reads and writes (TOML, CLI options), rounded to 1e-9 deg.

    The rounding makes a core default written as ``math.radians(15.0)`` read 15 (not 14.999999999999998), and
    ``math.radians`` of the result gives the core value back.
    """
    return round(math.degrees(angle_rad), _DEG_DECIMALS)


# WGS-84
_WGS84_A_M = 6378137.0
_WGS84_E2 = 6.69437999014e-3


def ned_from_paper(p_paper: FloatArray) -> FloatArray:
    """Map vectors (..., 3) from the paper frame (x fwd/north, y up, z right/east) to NED: (x, z, -y)."""
    p = np.asarray(p_paper, dtype=float)
    return np.stack([p[..., 0], p[..., 2], -p[..., 1]], axis=-1)


def paper_from_ned(p_ned: FloatArray) -> FloatArray:
    """Inverse of :func:`ned_from_paper`: NED (..., 3) -> paper frame (n, -d, e)."""
    p = np.asarray(p_ned, dtype=float)
    return np.stack([p[..., 0], -p[..., 2], p[..., 1]], axis=-1)


def course_from_psi(psi_rad: FloatArray | float) -> FloatArray | float:
    """Course over ground chi (clockwise from north, NED) from the paper heading psi (positive left): chi = -psi."""
    return -psi_rad


def psi_from_course(chi_rad: FloatArray | float) -> FloatArray | float:
    """Paper heading psi from NED course chi (inverse of :func:`course_from_psi`)."""
    return -chi_rad


@dataclass(frozen=True, slots=True)
class GeoOrigin:
    """Geodetic position of the paper frame's origin (y = 0 is the origin's altitude above mean sea level)."""

    lat_deg: float
    lon_deg: float
    alt_m: float = 0.0

    def __post_init__(self) -> None:
        if not -89.0 <= self.lat_deg <= 89.0:
            raise ValueError(f"origin lat_deg={self.lat_deg} must lie in [-89, 89]")
        if not -180.0 <= self.lon_deg <= 180.0:
            raise ValueError(f"origin lon_deg={self.lon_deg} must lie in [-180, 180]")

    def radii_m(self) -> tuple[float, float]:
        """Meridian and prime-vertical radii of curvature [m] at the origin latitude (WGS-84)."""
        s = math.sin(math.radians(self.lat_deg))
        w = 1.0 - _WGS84_E2 * s * s
        r_n = _WGS84_A_M / math.sqrt(w)
        r_m = _WGS84_A_M * (1.0 - _WGS84_E2) / (w * math.sqrt(w))
        return r_m, r_n


def geodetic_from_ned(p_ned_m: FloatArray, origin: GeoOrigin) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Flat-earth map of local NED offsets (..., 3) [m] to (lat_deg, lon_deg, alt_m) about ``origin``.

    Tangent-plane approximation; error below 1 m over the 2 km maps used here (well below 0.1 m within 5 km).
    """
    p = np.asarray(p_ned_m, dtype=float)
    r_m, r_n = origin.radii_m()
    lat = origin.lat_deg + np.degrees(p[..., 0] / r_m)
    lon = origin.lon_deg + np.degrees(p[..., 1] / (r_n * math.cos(math.radians(origin.lat_deg))))
    alt = origin.alt_m - p[..., 2]
    return lat, lon, alt


def ned_from_geodetic(
    lat_deg: FloatArray | float, lon_deg: FloatArray | float, alt_m: FloatArray | float, origin: GeoOrigin
) -> FloatArray:
    """Inverse of :func:`geodetic_from_ned` (same flat-earth tangent plane)."""
    r_m, r_n = origin.radii_m()
    n = np.radians(np.asarray(lat_deg, dtype=float) - origin.lat_deg) * r_m
    e = np.radians(np.asarray(lon_deg, dtype=float) - origin.lon_deg) * r_n * math.cos(
        math.radians(origin.lat_deg)
    )
    d = origin.alt_m - np.asarray(alt_m, dtype=float)
    return np.stack(np.broadcast_arrays(n, e, d), axis=-1)
