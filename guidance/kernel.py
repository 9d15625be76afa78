"""The guidance step compiled with numba: leader tracking, relative state, PPFC/DSFC, filter and saturation.

The same equations as :mod:`guidance.leader`, :mod:`guidance.relative`, :mod:`guidance.performance`,
:mod:`guidance.ppfc` and :mod:`guidance.saturation` (those classes stay the reference path), written as scalar
loops over followers so one call does a whole guidance step without temporaries. Model-agnostic: it reads
estimated states and writes commands; the vehicle model (point-mass RK4, JSBSim) is not part of it.
Parameters travel packed in float/int arrays (:func:`pack_params`); the controller state (slots, funnel,
filter, counters) lives in arrays the caller owns, so a run can be chunked and resumed.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
from numba import njit

from guidance.leader import LeaderTrackingParams
from guidance.performance import LAMBDA_MARGIN
from guidance.ppfc import DsfcParams, PpfcParams
from guidance.saturation import OverloadLimits

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

# float parameters (pack_params): step, gravity, leader PD, saturation box, PPFC gains, funnel, DSFC gain
(P_DT, P_G, P_KP, P_KD, P_GLIM, P_BX, P_BY, P_BZ, P_K1, P_K2, P_K3, P_FILT, P_LIM, P_VF, P_VINF, P_P, P_LUP,
 P_LDOWN, P_VMIN, N_PRM) = range(20)
# int parameters: controller (0 PPFC, 1 DSFC), funnel reset, cross term, saturation (0 manoeuvre, 1 total)
I_CTRL, I_RESET, I_CROSS, I_SAT, N_IPRM = range(5)
# controller state (ints): filter initialised, funnel resets so far, formation index recorded
S_READY, S_RESETS, S_FIDX, N_ISTATE = range(4)
# funnel state rows (4, nf, 3): varpi0, l_up, l_down, t0
F_VARPI0, F_LUP, F_LDOWN, F_T0 = range(4)
# leader view columns (m, 8): position, speed, flight-path angle, heading, their rates
LV_V, LV_TH, LV_PS, LV_THD, LV_PSD, N_VIEW = 3, 4, 5, 6, 7, 8


def pack_params(
    controller: PpfcParams | DsfcParams,
    limits: OverloadLimits,
    track: LeaderTrackingParams,
    dt_s: float,
    g_mps2: float,
) -> tuple[FloatArray, IntArray]:
    """The kernel's (float, int) parameter arrays for one run: the single source is the guidance records."""
    prm = np.zeros(N_PRM)
    iprm = np.zeros(N_IPRM, dtype=np.int64)
    prm[P_DT], prm[P_G], prm[P_KP], prm[P_KD] = dt_s, g_mps2, track.kp_per_s2, track.kd_per_s
    g = limits.g_mps2
    prm[P_GLIM], prm[P_BX], prm[P_BY], prm[P_BZ] = g, limits.nx_max * g, limits.ny_max * g, limits.nz_max * g
    iprm[I_SAT] = 0 if limits.saturation == "manoeuvre" else 1
    if isinstance(controller, PpfcParams):
        f = controller.funnel
        prm[P_K1], prm[P_K2], prm[P_K3] = controller.k1, controller.k2, controller.k3_per_s
        prm[P_FILT] = math.exp(-dt_s / controller.tau2_s)
        prm[P_LIM] = controller.barrier_limit_mps
        prm[P_VF], prm[P_VINF], prm[P_P] = f.varpi0_factor, f.varpi_inf_m, f.p_per_s
        prm[P_LUP], prm[P_LDOWN], prm[P_VMIN] = f.l_up, f.l_down, f.varpi0_min_m
        iprm[I_CTRL], iprm[I_RESET], iprm[I_CROSS] = 0, int(controller.funnel_reset), int(controller.cross_term)
    else:
        prm[P_K1], prm[P_K3] = controller.k1_per_s, controller.k3_per_s
        prm[P_FILT] = math.exp(-dt_s / controller.tau2_s)
        iprm[I_CTRL], iprm[I_CROSS] = 1, int(controller.cross_term)
    return prm, iprm


@njit(cache=True)
def leader_command(
    a_ff: FloatArray, x_l: FloatArray, prm: FloatArray, iprm: IntArray
) -> tuple[float, float, float, float, float, float, float, float]:  # pragma: no cover
    """The leader's raw and saturated commands and the angle rates they give (leader_command_floats, saturate_one).

    Returns (raw x, y, z, saturated x, y, z, theta_dot_rps, psi_dot_rps) [m/s^2, rad/s].
    """
    th, ps, v = x_l[4], x_l[5], x_l[3]
    ct, st, cp, sp = math.cos(th), math.sin(th), math.cos(ps), math.sin(ps)
    kp, kd = prm[P_KP], prm[P_KD]
    vx, vy, vz = v * ct * cp, v * st, -v * ct * sp
    a0 = a_ff[0] - kp * x_l[0] - kd * vx
    a1 = a_ff[1] - kp * x_l[1] - kd * vy
    a2 = a_ff[2] - kp * x_l[2] - kd * vz
    r0 = ct * cp * a0 + st * a1 - ct * sp * a2
    r1 = -st * cp * a0 + ct * a1 + st * sp * a2
    r2 = sp * a0 + cp * a2
    g = prm[P_GLIM]
    cx, cy = 0.0, 0.0
    if iprm[I_SAT] == 0:
        cx, cy = g * st, g * ct
    bx, by, bz = prm[P_BX], prm[P_BY], prm[P_BZ]
    s0 = cx + min(max(r0 - cx, -bx), bx)
    s1 = cy + min(max(r1 - cy, -by), by)
    s2 = min(max(r2, -bz), bz)
    thd = (s1 - prm[P_G] * ct) / v
    psd = -s2 / (v * ct)
    return r0, r1, r2, s0, s1, s2, thd, psd


@njit(cache=True)
def _open_funnel(e: float, t: float, funnel: FloatArray, i: int, j: int, prm: FloatArray) -> None:  # pragma: no cover
    """Funnel.start for one channel (R12)."""
    ae = abs(e)
    if ae > prm[P_VINF]:
        funnel[F_VARPI0, i, j] = prm[P_VF] * ae
        if e >= 0:
            funnel[F_LUP, i, j], funnel[F_LDOWN, i, j] = prm[P_LUP], prm[P_LDOWN]
        else:
            funnel[F_LUP, i, j], funnel[F_LDOWN, i, j] = prm[P_LDOWN], prm[P_LUP]
    else:
        funnel[F_VARPI0, i, j] = prm[P_VMIN]
        funnel[F_LUP, i, j], funnel[F_LDOWN, i, j] = 1.0, 1.0
    funnel[F_T0, i, j] = t


@njit(cache=True)
def formation_step(
    t_s: float,
    views: FloatArray,
    x_f: FloatArray,
    cmd: int,
    tables: FloatArray,
    slots: FloatArray,
    funnel: FloatArray,
    filt: FloatArray,
    istate: IntArray,
    prm: FloatArray,
    iprm: IntArray,
    u_out: FloatArray,
    e_out: FloatArray,
    x1_out: FloatArray,
    trig_out: FloatArray,
    trig_given: bool = False,
) -> None:  # pragma: no cover
    """One PPFC or DSFC step for nf followers from their leader views; raw commands into ``u_out`` (nf, 3).

    ``views`` (1, 8) is one leader view shared by all followers, (nf, 8) one per follower (columns
    :data:`LV_V` ...). ``x_f`` (nf, 6) the followers' estimated states. ``cmd`` >= 0 commands formation
    ``tables[cmd]`` (nf, 3) at this step (new slots, funnel opened at the current error, filter restarted).
    ``e_out`` receives e1 = X1 - X1c and ``x1_out`` X1 (both (nf, 3)), ``trig_out`` (nf, 4) cos/sin of the
    followers' theta and psi (for the saturation and a model's first RK4 stage); with ``trig_given`` it holds them
    already (a caller that has them without libm, e.g. an estimate's from the truth's). State arrays are updated in
    place.
    """
    nf = x_f.shape[0]
    if cmd >= 0:
        istate[S_FIDX] = cmd
        istate[S_READY] = 0
    ready = istate[S_READY] == 1
    istate[S_RESETS] += formation_rows(0, nf, t_s, views, x_f, cmd, ready, tables, slots, funnel, filt, prm, iprm,
                                       u_out, e_out, x1_out, trig_out, trig_given)
    istate[S_READY] = 1


#: per-follower leader views: how many earlier rows :func:`_formation_block` (and sim.fast_loop.leader_views) look
#: back for one with the same inputs, whose results they copy (the same operations on the same values: the same
#: bits). With a lossy, jittery link most followers hold one of two or three packets (datalink_demo: 2.9 of 6)
VIEW_MEMO = 8


@njit(cache=True, inline="always")
def same_float(a: float, b: float) -> bool:  # pragma: no cover
    """a and b the same value, signed zeros told apart (sin(-0.0) is -0.0): the same result of any function."""
    return a == b and math.copysign(1.0, a) == math.copysign(1.0, b)


#: followers per pass block of :func:`formation_rows`: its scratch (_N_ROWS x this) stays in the L1 cache
LANES = 32
# scratch rows of formation_rows (each LANES long): the leader view's frame and speed, the follower's cos/sin,
# speed and position offset, its command u, then per channel j (row _CH0 + j * _N_CH + _SLOT ...): slot, X1, X2,
# F1, F2 (later the channel's force w), e, funnel (varpi0, l_up, l_down, exp(-p (t - t0))), envelope (rate, later
# the X2 command; a/b, later eps; r, later the cross term), filter state
(_C00, _C01, _C02, _C10, _C11, _C12, _C20, _C22, _W1, _W2, _W3, _STL, _CTL, _LV, _CT, _ST, _CP, _SP, _V, _D0, _D1,
 _D2, _U0, _U1, _U2, _CH0) = range(26)
(_SLOT, _X1, _X2, _F1, _F2, _E, _VP0, _LUP, _LDN, _EXP, _RATE, _EPS, _R, _FILT, _N_CH) = range(15)
_N_ROWS = _CH0 + 3 * _N_CH


@njit(cache=True, error_model="numpy")
def formation_rows(
    i0: int,
    i1: int,
    t_s: float,
    views: FloatArray,
    x_f: FloatArray,
    cmd: int,
    ready: bool,
    tables: FloatArray,
    slots: FloatArray,
    funnel: FloatArray,
    filt: FloatArray,
    prm: FloatArray,
    iprm: IntArray,
    u_out: FloatArray,
    e_out: FloatArray,
    x1_out: FloatArray,
    trig_out: FloatArray,
    trig_given: bool = False,
) -> int:  # pragma: no cover
    """:func:`formation_step` for followers i0 .. i1 - 1 (rows apart: blocks may run in parallel); its funnel resets.

    ``ready``: the filter holds a state (no command at this step or the last); the counters are the caller's.
    Blocks of :data:`LANES` followers in passes over a scratch laid out by quantity (the arithmetic passes
    vectorise; the libm calls and the (n, 3) arrays stay in scalar passes); per follower the operations, and so
    the results, of the one-follower-at-a-time loop (error_model numpy: IEEE division, no zero check).
    """
    w = np.empty(_N_ROWS * LANES)
    resets = 0
    for b0 in range(i0, i1, LANES):
        resets += _formation_block(b0, min(b0 + LANES, i1), i0, t_s, views, x_f, cmd, ready, tables, slots, funnel,
                                   filt, prm, iprm, u_out, e_out, x1_out, trig_out, w, trig_given)
    return resets


@njit(cache=True, error_model="numpy")
def _formation_block(
    b0: int, b1: int, i0: int, t_s: float, views: FloatArray, x_f: FloatArray, cmd: int, ready: bool,
    tables: FloatArray, slots: FloatArray, funnel: FloatArray, filt: FloatArray, prm: FloatArray, iprm: IntArray,
    u_out: FloatArray, e_out: FloatArray, x1_out: FloatArray, trig_out: FloatArray, w: FloatArray,
    trig_given: bool = False,
) -> int:  # pragma: no cover
    """The passes of :func:`formation_rows` over followers b0 .. b1 - 1 (at most LANES); its funnel resets."""
    B = LANES
    m = b1 - b0
    g, dt = prm[P_G], prm[P_DT]
    ppfc = iprm[I_CTRL] == 0
    cross = iprm[I_CROSS] == 1
    k1, k2, k3, lim = prm[P_K1], prm[P_K2], prm[P_K3], prm[P_LIM]
    vinf, p, filt_a = prm[P_VINF], prm[P_P], prm[P_FILT]
    shared = views.shape[0] == 1
    resets = 0
    c00 = c01 = c02 = c10 = c11 = c12 = c20 = c22 = 0.0
    w1 = w2 = w3 = st_l = ct_l = 0.0
    # pass 1 (scalar): the leader view's frame, the followers' cos/sin (libm), positions and slots into the scratch
    for ii in range(m):
        i = b0 + ii
        r = 0 if shared else i
        if ii == 0 or not shared:
            th_l, ps_l = views[r, LV_TH], views[r, LV_PS]
            src = -1  # an earlier follower of the block on a view with the very same angles: its frame, no libm
            if not shared:
                for jj in range(ii - 1, max(ii - VIEW_MEMO, 0) - 1, -1):
                    if same_float(views[b0 + jj, LV_TH], th_l) and same_float(views[b0 + jj, LV_PS], ps_l):
                        src = jj
                        break
            if src >= 0:
                c00, c01, c02 = w[_C00 * B + src], w[_C01 * B + src], w[_C02 * B + src]
                c10, c11, c12 = w[_C10 * B + src], w[_C11 * B + src], w[_C12 * B + src]
                c20, c22 = w[_C20 * B + src], w[_C22 * B + src]
                st_l, ct_l = w[_STL * B + src], w[_CTL * B + src]
            else:
                ct_l, st_l, cp_l, sp_l = math.cos(th_l), math.sin(th_l), math.cos(ps_l), math.sin(ps_l)
                c00, c01, c02 = ct_l * cp_l, st_l, -ct_l * sp_l
                c10, c11, c12 = -st_l * cp_l, ct_l, st_l * sp_l
                c20, c22 = sp_l, cp_l
            psd = views[r, LV_PSD]
            w1, w2, w3 = psd * st_l, psd * ct_l, views[r, LV_THD]
        w[_C00 * B + ii], w[_C01 * B + ii], w[_C02 * B + ii] = c00, c01, c02
        w[_C10 * B + ii], w[_C11 * B + ii], w[_C12 * B + ii] = c10, c11, c12
        w[_C20 * B + ii], w[_C22 * B + ii] = c20, c22
        w[_W1 * B + ii], w[_W2 * B + ii], w[_W3 * B + ii] = w1, w2, w3
        w[_STL * B + ii], w[_CTL * B + ii], w[_LV * B + ii] = st_l, ct_l, views[r, LV_V]
        v = x_f[i, 3]
        if trig_given:
            ct, st, cp, sp = trig_out[i, 0], trig_out[i, 1], trig_out[i, 2], trig_out[i, 3]
        else:
            th, ps = x_f[i, 4], x_f[i, 5]
            ct, st, cp, sp = math.cos(th), math.sin(th), math.cos(ps), math.sin(ps)
            trig_out[i, 0], trig_out[i, 1], trig_out[i, 2], trig_out[i, 3] = ct, st, cp, sp
        w[_CT * B + ii], w[_ST * B + ii], w[_CP * B + ii], w[_SP * B + ii], w[_V * B + ii] = ct, st, cp, sp, v
        w[_D0 * B + ii] = x_f[i, 0] - views[r, 0]
        w[_D1 * B + ii] = x_f[i, 1] - views[r, 1]
        w[_D2 * B + ii] = x_f[i, 2] - views[r, 2]
        for j in range(3):
            if cmd >= 0:
                slots[i, j] = tables[cmd, i, j]
            w[(_CH0 + j * _N_CH + _SLOT) * B + ii] = slots[i, j]
    # pass 2 (vector): X1 = C_L (p_f - p_l), X2 = C_L v_f (R6-R7), F = -omega_L x X (R8-R9), e1 = X1 - slot
    for ii in range(m):
        c00, c01, c02 = w[_C00 * B + ii], w[_C01 * B + ii], w[_C02 * B + ii]
        c10, c11, c12 = w[_C10 * B + ii], w[_C11 * B + ii], w[_C12 * B + ii]
        c20, c22 = w[_C20 * B + ii], w[_C22 * B + ii]
        w1, w2, w3 = w[_W1 * B + ii], w[_W2 * B + ii], w[_W3 * B + ii]
        v, ct, st, cp, sp = w[_V * B + ii], w[_CT * B + ii], w[_ST * B + ii], w[_CP * B + ii], w[_SP * B + ii]
        d0, d1, d2 = w[_D0 * B + ii], w[_D1 * B + ii], w[_D2 * B + ii]
        vct = v * ct
        ve0, ve1, ve2 = vct * cp, v * st, -vct * sp
        x10 = c00 * d0 + c01 * d1 + c02 * d2
        x11 = c10 * d0 + c11 * d1 + c12 * d2
        x12 = c20 * d0 + c22 * d2
        x20 = c00 * ve0 + c01 * ve1 + c02 * ve2
        x21 = c10 * ve0 + c11 * ve1 + c12 * ve2
        x22 = c20 * ve0 + c22 * ve2
        o0, o1, o2 = _CH0 * B + ii, (_CH0 + _N_CH) * B + ii, (_CH0 + 2 * _N_CH) * B + ii
        w[o0 + _X1 * B], w[o1 + _X1 * B], w[o2 + _X1 * B] = x10, x11, x12
        w[o0 + _X2 * B], w[o1 + _X2 * B], w[o2 + _X2 * B] = x20, x21, x22
        w[o0 + _F1 * B] = w3 * x11 - w2 * x12 - w[_LV * B + ii]
        w[o1 + _F1 * B] = w1 * x12 - w3 * x10
        w[o2 + _F1 * B] = w2 * x10 - w1 * x11
        w[o0 + _F2 * B] = w3 * x21 - w2 * x22 - g * w[_STL * B + ii]
        w[o1 + _F2 * B] = w1 * x22 - w3 * x20 - g * w[_CTL * B + ii]
        w[o2 + _F2 * B] = w2 * x20 - w1 * x21
        w[o0 + _E * B] = x10 - w[o0 + _SLOT * B]
        w[o1 + _E * B] = x11 - w[o1 + _SLOT * B]
        w[o2 + _E * B] = x12 - w[o2 + _SLOT * B]
    # pass 3 (scalar): funnels opened by a command, each channel's funnel and exp(-p (t - t0)), the filter state
    exp_t0, exp_v = math.nan, 1.0
    for ii in range(m):
        i = b0 + ii
        for j in range(3):
            o = (_CH0 + j * _N_CH) * B + ii
            w[o + _FILT * B] = filt[i, j]
            if ppfc:
                if cmd >= 0:
                    _open_funnel(w[o + _E * B], t_s, funnel, i, j, prm)
                t0 = funnel[F_T0, i, j]
                if t0 != exp_t0:  # channels opened at the same time share exp(-p (t - t0))
                    exp_t0, exp_v = t0, math.exp(-p * (t_s - t0))
                w[o + _EXP * B] = exp_v
                w[o + _VP0 * B], w[o + _LUP * B], w[o + _LDN * B] = (funnel[F_VARPI0, i, j], funnel[F_LUP, i, j],
                                                                     funnel[F_LDOWN, i, j])
    if ppfc:
        # pass 4 (vector): the envelope (R11, R14, R16); a/b into the eps row (its log in pass 5)
        for j in range(3):
            for ii in range(m):
                o = (_CH0 + j * _N_CH) * B + ii
                rate, ratio, rr = _envelope(w[o + _E * B], w[o + _EXP * B], w[o + _VP0 * B], w[o + _LUP * B],
                                            w[o + _LDN * B], vinf, p)
                w[o + _RATE * B], w[o + _EPS * B], w[o + _R * B] = rate, ratio, rr
        # pass 4b (scalar): a channel whose error left the envelope is re-opened (funnel reset), its envelope anew
        if iprm[I_RESET] == 1:
            for ii in range(m):
                i = b0 + ii
                for j in range(3):
                    o = (_CH0 + j * _N_CH) * B + ii
                    if w[o + _R * B] < 0.0:
                        e = w[o + _E * B]
                        _open_funnel(e, t_s, funnel, i, j, prm)
                        resets += 1
                        rate, ratio, rr = _envelope(e, 1.0, funnel[F_VARPI0, i, j], funnel[F_LUP, i, j],
                                                    funnel[F_LDOWN, i, j], vinf, p)  # t0 = t now
                        w[o + _RATE * B], w[o + _EPS * B], w[o + _R * B] = rate, ratio, rr
        # pass 5 (scalar, libm): eps = log(a / b) / 2
        for j in range(3):
            for ii in range(m):
                o = (_CH0 + j * _N_CH + _EPS) * B + ii
                w[o] = 0.5 * math.log(w[o])
    # pass 6 (vector): the law's X2 command and cross term (PPFC R17 / DSFC), into the rate and r rows
    for j in range(3):
        for ii in range(m):
            o = (_CH0 + j * _N_CH) * B + ii
            e = w[o + _E * B]
            if ppfc:
                rate, eps, rr = w[o + _RATE * B], w[o + _EPS * B], abs(w[o + _R * B])
                follow = -w[o + _F1 * B] + rate * e
                b1 = k1 * eps / rr
                b2 = k2 * rr * eps
                x2c = follow - b1 - b2
                if abs(b1 + b2) > lim:
                    x2c = follow - math.copysign(lim, eps)
                cr = min(max(rr * eps, -lim * k3), lim * k3) if cross else 0.0
            else:
                x2c = -w[o + _F1 * B] - k1 * e
                cr = e if cross else 0.0
            w[o + _RATE * B], w[o + _R * B] = x2c, cr
    # pass 7 (vector): the first-order filter (R18) and the channel's force w (R19-R20), into the F2 row
    for j in range(3):
        for ii in range(m):
            o = (_CH0 + j * _N_CH) * B + ii
            x2c = w[o + _RATE * B]
            xd = w[o + _FILT * B] if ready else x2c
            nxt = x2c + (xd - x2c) * filt_a
            w[o + _FILT * B] = nxt
            wj = (nxt - xd) / dt - w[o + _F2 * B] - k3 * (w[o + _X2 * B] - xd)
            if cross:
                wj = wj - w[o + _R * B]
            w[o + _F2 * B] = wj
    # pass 8 (vector): u = C_F C_L^T w (R21): the leader-axes force in the follower's own trajectory frame
    for ii in range(m):
        o0, o1, o2 = (_CH0 + _F2) * B + ii, (_CH0 + _N_CH + _F2) * B + ii, (_CH0 + 2 * _N_CH + _F2) * B + ii
        q0 = q1 = q2 = 0.0
        q0 += w[o0] * w[_C00 * B + ii]
        q1 += w[o0] * w[_C01 * B + ii]
        q2 += w[o0] * w[_C02 * B + ii]
        q0 += w[o1] * w[_C10 * B + ii]
        q1 += w[o1] * w[_C11 * B + ii]
        q2 += w[o1] * w[_C12 * B + ii]
        q0 += w[o2] * w[_C20 * B + ii]
        q2 += w[o2] * w[_C22 * B + ii]
        ct, st, cp, sp = w[_CT * B + ii], w[_ST * B + ii], w[_CP * B + ii], w[_SP * B + ii]
        a = cp * q0 - sp * q2
        w[_U0 * B + ii] = ct * a + st * q1
        w[_U1 * B + ii] = ct * q1 - st * a
        w[_U2 * B + ii] = sp * q0 + cp * q2
    # pass 9 (scalar): commands, errors, X1 and the filter state back into the (n, 3) arrays
    for ii in range(m):
        i = b0 + ii
        u_out[i, 0], u_out[i, 1], u_out[i, 2] = w[_U0 * B + ii], w[_U1 * B + ii], w[_U2 * B + ii]
        for j in range(3):
            o = (_CH0 + j * _N_CH) * B + ii
            e_out[i, j] = w[o + _E * B]
            x1_out[i, j] = w[o + _X1 * B]
            filt[i, j] = w[o + _FILT * B]
    return resets


@njit(cache=True, inline="always", error_model="numpy")
def _envelope(
    e: float, exp_v: float, varpi0: float, l_up: float, l_down: float, vinf: float, p: float
) -> tuple[float, float, float]:  # pragma: no cover
    """varpi_dot / varpi, a / b (eps = log(a / b) / 2) and r (R11, R14, R16) of one channel given exp(-p (t - t0));
    r < 0: lambda clamped.
    """
    decay = (varpi0 - vinf) * exp_v
    varpi = decay + vinf
    # the numpy path's operations in its order: a high-gain loop (cross term near the envelope's floor)
    # amplifies any other rounding by ~1e6 over a mission
    rate = (-p * decay) / varpi
    raw = e / varpi
    lam = min(max(raw, LAMBDA_MARGIN - l_down), l_up - LAMBDA_MARGIN)
    a = lam + l_down
    b = l_up - lam
    r = (0.5 / varpi) * (1.0 / a + 1.0 / b)
    return rate, a / b, (-r if lam != raw else r)


@njit(cache=True)
def saturate_followers(u_f: FloatArray, trig_f: FloatArray, prm: FloatArray, iprm: IntArray, out: FloatArray) -> None:
    """Clip commands (nf, 3) into the overload box about each follower's trim (saturate) into ``out``.

    ``trig_f`` (nf, >= 2): cos and sin of each follower's theta (columns 0, 1).
    """
    saturate_rows(0, u_f.shape[0], u_f, trig_f, prm, iprm, out)


@njit(cache=True)
def saturate_rows(
    i0: int, i1: int, u_f: FloatArray, trig_f: FloatArray, prm: FloatArray, iprm: IntArray, out: FloatArray
) -> None:  # pragma: no cover
    """:func:`saturate_followers` for rows i0 .. i1 - 1 only (blocks of a big fleet)."""
    g, bx, by, bz = prm[P_GLIM], prm[P_BX], prm[P_BY], prm[P_BZ]
    total = iprm[I_SAT] == 1
    for i in range(i0, i1):
        cx = cy = 0.0
        if not total:
            cx, cy = g * trig_f[i, 1], g * trig_f[i, 0]
        out[i, 0] = cx + min(max(u_f[i, 0] - cx, -bx), bx)
        out[i, 1] = cy + min(max(u_f[i, 1] - cy, -by), by)
        out[i, 2] = min(max(u_f[i, 2], -bz), bz)


@njit(cache=True)
def guidance_step(
    k: int,
    x_est: FloatArray,
    ff: FloatArray,
    cmd_at: IntArray,
    tables: FloatArray,
    slots: FloatArray,
    funnel: FloatArray,
    filt: FloatArray,
    istate: IntArray,
    prm: FloatArray,
    iprm: IntArray,
    view: FloatArray,
    x1_buf: FloatArray,
    trig: FloatArray,
    rec_u: FloatArray,
    rec_raw: FloatArray,
    rec_e: FloatArray,
    rec_f: npt.NDArray[np.int16],
    rec_w: FloatArray,
) -> None:  # pragma: no cover
    """Guidance step ``k`` with every follower on the leader's own estimate (no datalink), recorded in place.

    ``x_est`` (n, 6) the UAVs' estimated states (leader first); ``ff`` (T, 3) the leader's reference
    feedforward; ``cmd_at`` (T,) the formation commanded at each step (-1: none); ``view`` (1, 8) and ``x1_buf``
    (nf, 3) are scratch buffers; ``trig`` (n, 4) receives cos/sin of every UAV's theta and psi.
    Writes rec_u[k] (saturated), rec_raw[k] (raw), rec_e[k], rec_f[k] and rec_w[k] (leader angle rates).
    """
    r0, r1, r2, s0, s1, s2, thd, psd = leader_command(ff[k], x_est[0], prm, iprm)
    for c in range(3):
        view[0, c] = x_est[0, c]
    view[0, LV_V], view[0, LV_TH], view[0, LV_PS] = x_est[0, 3], x_est[0, 4], x_est[0, 5]
    view[0, LV_THD], view[0, LV_PSD] = thd, psd
    x_f = x_est[1:]
    raw_f = rec_raw[k, 1:]
    formation_step(k * prm[P_DT], view, x_f, cmd_at[k], tables, slots, funnel, filt, istate, prm, iprm,
                   raw_f, rec_e[k], x1_buf, trig[1:])
    saturate_followers(raw_f, trig[1:], prm, iprm, rec_u[k, 1:])
    th, ps = x_est[0, 4], x_est[0, 5]
    trig[0, 0], trig[0, 1], trig[0, 2], trig[0, 3] = math.cos(th), math.sin(th), math.cos(ps), math.sin(ps)
    rec_raw[k, 0, 0], rec_raw[k, 0, 1], rec_raw[k, 0, 2] = r0, r1, r2
    rec_u[k, 0, 0], rec_u[k, 0, 1], rec_u[k, 0, 2] = s0, s1, s2
    rec_f[k] = istate[S_FIDX]
    rec_w[k, 0], rec_w[k, 1] = thd, psd
