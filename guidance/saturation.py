"""Overload saturation of specific-force commands (reconstruction 2.3).

Reading B (default, "manoeuvre"): limits on the manoeuvre overload about the gravity-compensating trim,
|a_x - g sin theta| <= n_x g, |a_y - g cos theta| <= n_y g, |a_z| <= n_z g.
Reading A ("total"): limits on the total specific force, |a_i| <= n_i g.
Box saturation, component-wise, in each UAV's own trajectory axes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt

from guidance.constants import G_MPS2

FloatArray = npt.NDArray[np.float64]

#: how the overload limits are read: "manoeuvre" (reading B) or "total" (reading A); TOML [limits] saturation
SaturationMode = Literal["manoeuvre", "total"]


@dataclass(frozen=True, slots=True)
class OverloadLimits:
    """Available overloads n_x, n_y, n_z (paper: 0.8, 1.5, 1.5) and how they are read (``saturation``)."""

    nx_max: float = 0.8
    ny_max: float = 1.5
    nz_max: float = 1.5
    saturation: SaturationMode = "manoeuvre"
    g_mps2: float = G_MPS2

    def __post_init__(self) -> None:
        for name in ("nx_max", "ny_max", "nz_max", "g_mps2"):
            if getattr(self, name) <= 0:
                raise ValueError(f"limits.{name}={getattr(self, name)} must be > 0")
        if self.saturation not in ("manoeuvre", "total"):
            raise ValueError(f"limits.saturation={self.saturation!r} must be 'manoeuvre' (reading B) or 'total' (A)")

    @property
    def box_mps2(self) -> FloatArray:
        """Half-widths (3,) of the admissible box [m/s^2]."""
        return np.array([self.nx_max * self.g_mps2, self.ny_max * self.g_mps2, self.nz_max * self.g_mps2])


def trim_force(theta_rad: FloatArray, limits: OverloadLimits) -> FloatArray:
    """Centre of the admissible box (n, 3): (g sin theta, g cos theta, 0) for reading B, zero for A."""
    c = np.zeros((np.shape(theta_rad)[0], 3))
    if limits.saturation == "manoeuvre":
        c[:, 0] = limits.g_mps2 * np.sin(theta_rad)
        c[:, 1] = limits.g_mps2 * np.cos(theta_rad)
    return c


def saturate(
    u_mps2: FloatArray,
    theta_rad: FloatArray,
    limits: OverloadLimits,
    sin_cos_theta: tuple[FloatArray, FloatArray] | None = None,
) -> FloatArray:
    """Clip commands u (n, 3) into the overload box around :func:`trim_force`.

    ``sin_cos_theta`` may pass (sin theta, cos theta) when the caller already has them (hot loop).
    """
    box = limits.box_mps2
    if limits.saturation == "total":
        return np.minimum(np.maximum(u_mps2, -box), box)
    if sin_cos_theta is None:
        c = trim_force(theta_rad, limits)
    else:
        c = np.zeros(np.shape(u_mps2))
        c[:, 0] = limits.g_mps2 * sin_cos_theta[0]
        c[:, 1] = limits.g_mps2 * sin_cos_theta[1]
    d = u_mps2 - c
    np.maximum(d, -box, out=d)
    np.minimum(d, box, out=d)
    d += c
    return d


def saturate_one(
    u_mps2: FloatArray | tuple[float, float, float], theta_rad: float, limits: OverloadLimits
) -> tuple[float, float, float]:
    """Scalar :func:`saturate` for one UAV (the leader, in the hot loop)."""
    g = limits.g_mps2
    cx, cy = (g * math.sin(theta_rad), g * math.cos(theta_rad)) if limits.saturation == "manoeuvre" else (0.0, 0.0)
    bx, by, bz = limits.nx_max * g, limits.ny_max * g, limits.nz_max * g
    ux, uy, uz = float(u_mps2[0]), float(u_mps2[1]), float(u_mps2[2])
    return (
        cx + min(max(ux - cx, -bx), bx),
        cy + min(max(uy - cy, -by), by),
        min(max(uz, -bz), bz),
    )


def accel_ratio(u_mps2: FloatArray, theta_rad: FloatArray, limits: OverloadLimits) -> FloatArray:
    """|u - centre| / limit per axis (..., 3); <= 1 means inside the overload box.

    ``u`` may be (n, 3) with theta (n,), or (T, n, 3) with theta (T, n).
    """
    th = np.asarray(theta_rad, dtype=float)
    c = np.zeros(np.shape(u_mps2))
    if limits.saturation == "manoeuvre":
        c[..., 0] = limits.g_mps2 * np.sin(th)
        c[..., 1] = limits.g_mps2 * np.cos(th)
    return np.abs(np.asarray(u_mps2) - c) / limits.box_mps2
