"""The point-mass RK4 step compiled with numba: :func:`sim.models.point_mass.point_mass_rhs` under
:func:`sim.models.integrate.rk4_step`, one UAV at a time in scalars (the numpy model stays the reference).
"""

from __future__ import annotations

import math

from numba import njit

from sim.state import FloatArray


@njit(cache=True)
def _rhs(
    v: float, th: float, ps: float, u0: float, u1: float, u2: float, g: float
) -> tuple[float, float, float, float, float, float]:  # pragma: no cover
    """dx/dt of one UAV (R2-R3), the same operations as point_mass_rhs."""
    ct, st = math.cos(th), math.sin(th)
    vct = v * ct
    return vct * math.cos(ps), v * st, -vct * math.sin(ps), u0 - g * st, (u1 - g * ct) / v, -u2 / vct


@njit(cache=True)
def rk4_point_mass(x: FloatArray, u: FloatArray, dt_s: float, g_mps2: float) -> None:  # pragma: no cover
    """Advance every UAV of ``x`` (n, 6) in place by one RK4 step of dt_s under the held commands ``u`` (n, 3)."""
    h = 0.5 * dt_s
    s6 = dt_s / 6.0
    for i in range(x.shape[0]):
        u0, u1, u2 = u[i, 0], u[i, 1], u[i, 2]
        y0, y1, y2, y3, y4, y5 = x[i, 0], x[i, 1], x[i, 2], x[i, 3], x[i, 4], x[i, 5]
        a0, a1, a2, a3, a4, a5 = _rhs(y3, y4, y5, u0, u1, u2, g_mps2)
        b0, b1, b2, b3, b4, b5 = _rhs(y3 + h * a3, y4 + h * a4, y5 + h * a5, u0, u1, u2, g_mps2)
        c0, c1, c2, c3, c4, c5 = _rhs(y3 + h * b3, y4 + h * b4, y5 + h * b5, u0, u1, u2, g_mps2)
        d0, d1, d2, d3, d4, d5 = _rhs(y3 + dt_s * c3, y4 + dt_s * c4, y5 + dt_s * c5, u0, u1, u2, g_mps2)
        x[i, 0] = y0 + s6 * (a0 + 2.0 * (b0 + c0) + d0)
        x[i, 1] = y1 + s6 * (a1 + 2.0 * (b1 + c1) + d1)
        x[i, 2] = y2 + s6 * (a2 + 2.0 * (b2 + c2) + d2)
        x[i, 3] = y3 + s6 * (a3 + 2.0 * (b3 + c3) + d3)
        x[i, 4] = y4 + s6 * (a4 + 2.0 * (b4 + c4) + d4)
        x[i, 5] = y5 + s6 * (a5 + 2.0 * (b5 + c5) + d5)
