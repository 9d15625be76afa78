"""The 6-DOF fleet's end-of-step readout compiled: raw JSBSim reads -> paper-frame state and telemetry.

:meth:`sim.models.jsbsim.fleet.JsbsimFleetModel._read_end` (Python floats, the reference) written out for numba,
operation for operation and in its order, so the results are the same bits (test_jsbsim_model checks). With the
autopilot inside JSBSim, a guidance step's Python work is mostly this arithmetic on ~16 reads per aircraft; one
compiled call over the fleet replaces ~7 per-aircraft loops of float operations and tuple building.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from sim.state import FloatArray

#: raw reads per aircraft, in this order (JsbsimFleetModel builds the getters in it): true airspeed, alpha,
#: phi, beta, ground velocity north / east / down (ft/s), latitude, longitude, height above sea level, height
#: above ground (JSBSim units; jp.SLOW_READS factors in K_*), then the 5 controls (jp.CONTROL_PROPS order)
R_VT, R_ALPHA, R_PHI, R_BETA, R_VN, R_VE, R_VD, R_LAT, R_LON, R_HSL, R_HAGL = range(11)
N_READ = 16
#: constants (one array): paper-frame affine map of (lat, lon), origin altitude, the reads' unit factors,
#: gravity, the speed factor (ft/s -> m/s), the stall limits and the ground-contact height [m]
(K_N0, K_KN, K_E0, K_KE, K_ALT0, K_F_LAT, K_F_LON, K_F_HSL, K_F_HAGL, K_G, K_SPEED, K_ALPHA_MAX, K_V_FAULT,
 K_CONTACT) = range(14)
N_CONST = 14
#: columns of the output: state (6), achieved specific force (3), phi, alpha, beta, controls (5)
N_OUT = 17


@njit(cache=True)
def readout(raw: FloatArray, v0: FloatArray, att: FloatArray, k: FloatArray, inv_t: float,
            h_agl: FloatArray) -> tuple[FloatArray, bool, int]:  # pragma: no cover - compiled
    """State and telemetry rows (n, N_OUT) of the fleet at the end of a guidance step.

    raw : (n * N_READ,) reads; v0 : (n, 3) ground velocity NED [m/s] and att : (n, 2) (theta, psi) at the start of
    the step, overwritten with the end's; k : (N_CONST,); inv_t : 1 / step [1/s]; h_agl : (n,) written [m].
    Returns the rows, whether every aircraft is inside the stall limits (NaN is not) and the first aircraft less
    than k[K_CONTACT] above the ground (-1: none).
    """
    n = v0.shape[0]
    out = np.empty((n, N_OUT))
    n0, kn, e0, ke, alt0 = k[K_N0], k[K_KN], k[K_E0], k[K_KE], k[K_ALT0]
    f_lat, f_lon, f_hsl, f_hagl, g, sp = k[K_F_LAT], k[K_F_LON], k[K_F_HSL], k[K_F_HAGL], k[K_G], k[K_SPEED]
    a_max, v_fault, contact = k[K_ALPHA_MAX], k[K_V_FAULT], k[K_CONTACT]
    pi = math.pi
    two_pi = 2.0 * math.pi
    ok = True
    ground = -1
    for i in range(n):
        b = i * N_READ
        vt = raw[b + R_VT] * sp
        alpha = raw[b + R_ALPHA]
        phi = raw[b + R_PHI]
        beta = raw[b + R_BETA]
        vn = raw[b + R_VN] * sp
        ve = raw[b + R_VE] * sp
        vd = raw[b + R_VD] * sp
        vg = math.sqrt(vn * vn + ve * ve + vd * vd)
        sg = -vd / (vg if vg > 1e-6 else 1e-6)
        gamma = math.asin(-1.0 if sg < -1.0 else (1.0 if sg > 1.0 else sg))
        psi = -math.atan2(ve, vn)
        hg = raw[b + R_HAGL] * f_hagl
        h_agl[i] = hg
        if hg < contact and ground < 0:
            ground = i
        if not (-a_max < alpha < a_max and vt > v_fault):  # NaN fails too
            ok = False
        # achieved specific force (fleet._read_end's docstring); paper y is up
        a_n = (vn - v0[i, 0]) * inv_t
        a_e = (ve - v0[i, 1]) * inv_t
        f_up = g - (vd - v0[i, 2]) * inv_t
        th0 = att[i, 0]
        ps0 = att[i, 1]
        th = 0.5 * (th0 + gamma)
        ps = ps0 + 0.5 * ((psi - ps0 + pi) % two_pi - pi)
        ct, st, cp, s_p = math.cos(th), math.sin(th), math.cos(ps), math.sin(ps)
        h = a_n * cp - a_e * s_p
        out[i, 0] = n0 + kn * (raw[b + R_LAT] * f_lat)
        out[i, 1] = raw[b + R_HSL] * f_hsl - alt0
        out[i, 2] = e0 + ke * (raw[b + R_LON] * f_lon)
        out[i, 3] = vg
        out[i, 4] = gamma
        out[i, 5] = psi
        out[i, 6] = ct * h + st * f_up
        out[i, 7] = ct * f_up - st * h
        out[i, 8] = s_p * a_n + cp * a_e
        out[i, 9] = phi
        out[i, 10] = alpha
        out[i, 11] = beta
        for c in range(5):
            out[i, 12 + c] = raw[b + 11 + c]
        v0[i, 0] = vn
        v0[i, 1] = ve
        v0[i, 2] = vd
        att[i, 0] = gamma
        att[i, 1] = psi
    return out, ok, ground
