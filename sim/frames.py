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

# WGS-84
_WGS84_A_M = 6378137.0
_WGS84_E2 = 6.69437999014e-3


def trajectory_rotation(theta_rad: FloatArray | float, psi_rad: FloatArray | float) -> FloatArray:
    """Rotation inertial -> trajectory frame, C(theta, psi) = R_z(theta) R_y(psi) (reconstruction R1).

    Rows are the trajectory axes (x along velocity, y up-normal, z right) in inertial components.
    Scalars give (3, 3); arrays of shape (n,) give (n, 3, 3).
    """
    if isinstance(theta_rad, float | int) and isinstance(psi_rad, float | int):
        ct, st, cp, sp = math.cos(theta_rad), math.sin(theta_rad), math.cos(psi_rad), math.sin(psi_rad)
        return np.array([[ct * cp, st, -ct * sp], [-st * cp, ct, st * sp], [sp, 0.0, cp]])
    th = np.asarray(theta_rad, dtype=float)
    ps = np.asarray(psi_rad, dtype=float)
    ct, st, cp, sp = np.cos(th), np.sin(th), np.cos(ps), np.sin(ps)
    zero = np.zeros_like(ct)
    c = np.array(
        [
            [ct * cp, st, -ct * sp],
            [-st * cp, ct, st * sp],
            [sp, zero, cp],
        ]
    )
    return np.moveaxis(c, (0, 1), (-2, -1)) if c.ndim > 2 else c


def velocity_paper(v_mps: FloatArray, theta_rad: FloatArray, psi_rad: FloatArray) -> FloatArray:
    """Inertial velocity (..., 3) [m/s] in the paper frame from speed and trajectory angles (R2)."""
    ct = np.cos(theta_rad)
    return np.stack(
        [v_mps * ct * np.cos(psi_rad), v_mps * np.sin(theta_rad), -v_mps * ct * np.sin(psi_rad)], axis=-1
    )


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
