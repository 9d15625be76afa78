"""The point-mass RK4 step compiled with numba: :func:`sim.models.point_mass.point_mass_rhs` under
:func:`sim.models.integrate.rk4_step`, one UAV at a time in scalars (the numpy model stays the reference).

Only the first stage evaluates cos/sin of the state's angles; the later stages rotate them by the small stage
increments (angle addition with the increments' Taylor series, exact to rounding for |increment| < 0.1 rad, libm
beyond), so an RK4 step costs 4 transcendental calls instead of 16. Results agree with the numpy model to
rounding (the tests compare them).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from sim.state import FloatArray

#: largest stage increment of an angle [rad] rotated by series instead of a libm call (series error < 1e-18)
_SERIES_MAX_RAD = 0.1


@njit(cache=True, inline="always")
def _series_shift(c: float, s: float, d: float) -> tuple[float, float]:  # pragma: no cover
    """cos and sin of angle + ``d`` given c = cos(angle), s = sin(angle), by the series of ``d`` (|d| < 0.1 rad)."""
    d2 = d * d  # Horner forms of the sin and cos series to d^9 and d^10 (multiplications only: divisions are slow)
    sd = d * (1.0 - d2 * (1.0 / 6.0) * (1.0 - d2 * (1.0 / 20.0) * (1.0 - d2 * (1.0 / 42.0)
                                                                  * (1.0 - d2 * (1.0 / 72.0)))))
    cd = 1.0 - d2 * 0.5 * (1.0 - d2 * (1.0 / 12.0) * (1.0 - d2 * (1.0 / 30.0) * (1.0 - d2 * (1.0 / 56.0)
                                                                                 * (1.0 - d2 * (1.0 / 90.0)))))
    return c * cd - s * sd, s * cd + c * sd


@njit(cache=True, inline="always")
def _cos_sin_shift(c: float, s: float, angle: float, d: float) -> tuple[float, float]:  # pragma: no cover
    """cos and sin of ``angle`` + ``d`` given c = cos(angle), s = sin(angle)."""
    if abs(d) >= _SERIES_MAX_RAD:
        a = angle + d
        return math.cos(a), math.sin(a)
    return _series_shift(c, s, d)


@njit(cache=True, inline="always")
def _rates(
    v: float, ct: float, st: float, cp: float, sp: float, u0: float, u1: float, u2: float, g: float
) -> tuple[float, float, float, float, float, float]:  # pragma: no cover
    """dx/dt of one UAV (R2-R3) from its speed and the angles' cos/sin, the same operations as point_mass_rhs."""
    vct = v * ct
    return vct * cp, v * st, -vct * sp, u0 - g * st, (u1 - g * ct) / v, -u2 / vct


@njit(cache=True, inline="always")
def rk4_one(
    x: FloatArray, i: int, u0: float, u1: float, u2: float, dt_s: float, g: float,
    ct: float, st: float, cp: float, sp: float,
) -> None:  # pragma: no cover
    """One RK4 step of UAV ``i`` of ``x`` in place; (ct, st, cp, sp) are cos/sin of its theta and psi now."""
    h = 0.5 * dt_s
    y0, y1, y2, y3, y4, y5 = x[i, 0], x[i, 1], x[i, 2], x[i, 3], x[i, 4], x[i, 5]
    a0, a1, a2, a3, a4, a5 = _rates(y3, ct, st, cp, sp, u0, u1, u2, g)
    ct2, st2 = _cos_sin_shift(ct, st, y4, h * a4)
    cp2, sp2 = _cos_sin_shift(cp, sp, y5, h * a5)
    b0, b1, b2, b3, b4, b5 = _rates(y3 + h * a3, ct2, st2, cp2, sp2, u0, u1, u2, g)
    ct3, st3 = _cos_sin_shift(ct, st, y4, h * b4)
    cp3, sp3 = _cos_sin_shift(cp, sp, y5, h * b5)
    c0, c1, c2, c3, c4, c5 = _rates(y3 + h * b3, ct3, st3, cp3, sp3, u0, u1, u2, g)
    ct4, st4 = _cos_sin_shift(ct, st, y4, dt_s * c4)
    cp4, sp4 = _cos_sin_shift(cp, sp, y5, dt_s * c5)
    d0, d1, d2, d3, d4, d5 = _rates(y3 + dt_s * c3, ct4, st4, cp4, sp4, u0, u1, u2, g)
    s6 = dt_s / 6.0
    x[i, 0] = y0 + s6 * (a0 + 2.0 * (b0 + c0) + d0)
    x[i, 1] = y1 + s6 * (a1 + 2.0 * (b1 + c1) + d1)
    x[i, 2] = y2 + s6 * (a2 + 2.0 * (b2 + c2) + d2)
    x[i, 3] = y3 + s6 * (a3 + 2.0 * (b3 + c3) + d3)
    x[i, 4] = y4 + s6 * (a4 + 2.0 * (b4 + c4) + d4)
    x[i, 5] = y5 + s6 * (a5 + 2.0 * (b5 + c5) + d5)


@njit(cache=True)
def rk4_point_mass(x: FloatArray, u: FloatArray, dt_s: float, g_mps2: float) -> None:  # pragma: no cover
    """Advance every UAV of ``x`` (n, 6) in place by one RK4 step of dt_s under the held commands ``u`` (n, 3)."""
    for i in range(x.shape[0]):
        th, ps = x[i, 4], x[i, 5]
        rk4_one(x, i, u[i, 0], u[i, 1], u[i, 2], dt_s, g_mps2, math.cos(th), math.sin(th), math.cos(ps), math.sin(ps))


#: UAVs per block of :func:`rk4_point_mass_trig` (its scratch, 19 rows of this, stays in the L1 cache)
LANES = 32
# scratch rows: the state, the commands, cos/sin of theta and psi now
_Y0, _Y3, _U0, _CT, _N_ROWS = 0, 3, 6, 9, 19


@njit(cache=True, error_model="numpy")
def rk4_point_mass_trig(
    x: FloatArray, u: FloatArray, dt_s: float, g_mps2: float, trig: FloatArray
) -> None:  # pragma: no cover
    """:func:`rk4_point_mass` given ``trig`` (n, 4): cos theta, sin theta, cos psi, sin psi of ``x`` now.

    Blocks of :data:`LANES` UAVs in a scratch laid out by quantity, so the arithmetic vectorises: the stage angles
    by series only, and a UAV with an increment beyond the series' range is stepped again by :func:`rk4_one`
    (libm); per UAV the operations, and so the results, of :func:`rk4_one`.
    """
    w = np.empty(_N_ROWS * LANES)
    n = x.shape[0]
    for b0 in range(0, n, LANES):
        _rk4_block(x, u, dt_s, g_mps2, trig, b0, min(b0 + LANES, n), w)


@njit(cache=True, error_model="numpy")
def _rk4_block(
    x: FloatArray, u: FloatArray, dt_s: float, g: float, trig: FloatArray, b0: int, b1: int, w: FloatArray
) -> None:  # pragma: no cover
    """:func:`rk4_point_mass_trig` for UAVs b0 .. b1 - 1 (at most LANES)."""
    B = LANES
    m = b1 - b0
    for ii in range(m):  # gather (scalar)
        i = b0 + ii
        for c in range(6):
            w[(_Y0 + c) * B + ii] = x[i, c]
        for c in range(3):
            w[(_U0 + c) * B + ii] = u[i, c]
        for c in range(4):
            w[(_CT + c) * B + ii] = trig[i, c]
    h = 0.5 * dt_s
    s6 = dt_s / 6.0
    for ii in range(m):  # the step (vector): rk4_one with the series shift only; the largest increment kept
        y0, y1, y2 = w[_Y0 * B + ii], w[(_Y0 + 1) * B + ii], w[(_Y0 + 2) * B + ii]
        y3, y4, y5 = w[_Y3 * B + ii], w[(_Y3 + 1) * B + ii], w[(_Y3 + 2) * B + ii]
        u0, u1, u2 = w[_U0 * B + ii], w[(_U0 + 1) * B + ii], w[(_U0 + 2) * B + ii]
        ct, st, cp, sp = w[_CT * B + ii], w[(_CT + 1) * B + ii], w[(_CT + 2) * B + ii], w[(_CT + 3) * B + ii]
        a0, a1, a2, a3, a4, a5 = _rates(y3, ct, st, cp, sp, u0, u1, u2, g)
        ct2, st2 = _series_shift(ct, st, h * a4)
        cp2, sp2 = _series_shift(cp, sp, h * a5)
        b0_, b1_, b2_, b3, b4, b5 = _rates(y3 + h * a3, ct2, st2, cp2, sp2, u0, u1, u2, g)
        ct3, st3 = _series_shift(ct, st, h * b4)
        cp3, sp3 = _series_shift(cp, sp, h * b5)
        c0, c1, c2, c3, c4, c5 = _rates(y3 + h * b3, ct3, st3, cp3, sp3, u0, u1, u2, g)
        ct4, st4 = _series_shift(ct, st, dt_s * c4)
        cp4, sp4 = _series_shift(cp, sp, dt_s * c5)
        d0, d1, d2, d3, d4, d5 = _rates(y3 + dt_s * c3, ct4, st4, cp4, sp4, u0, u1, u2, g)
        big = max(max(abs(h * a4), abs(h * a5)), max(abs(h * b4), abs(h * b5)), max(abs(dt_s * c4), abs(dt_s * c5)))
        w[_Y0 * B + ii] = y0 + s6 * (a0 + 2.0 * (b0_ + c0) + d0)
        w[(_Y0 + 1) * B + ii] = y1 + s6 * (a1 + 2.0 * (b1_ + c1) + d1)
        w[(_Y0 + 2) * B + ii] = y2 + s6 * (a2 + 2.0 * (b2_ + c2) + d2)
        w[_Y3 * B + ii] = y3 + s6 * (a3 + 2.0 * (b3 + c3) + d3)
        w[(_Y3 + 1) * B + ii] = y4 + s6 * (a4 + 2.0 * (b4 + c4) + d4)
        w[(_Y3 + 2) * B + ii] = y5 + s6 * (a5 + 2.0 * (b5 + c5) + d5)
        w[_CT * B + ii] = big  # the cos row is free now: the largest angle increment
    for ii in range(m):  # scatter (scalar); an increment beyond the series: the libm step
        i = b0 + ii
        if w[_CT * B + ii] < _SERIES_MAX_RAD:
            for c in range(6):
                x[i, c] = w[(_Y0 + c) * B + ii]
        else:
            rk4_one(x, i, u[i, 0], u[i, 1], u[i, 2], dt_s, g, trig[i, 0], trig[i, 1], trig[i, 2], trig[i, 3])
