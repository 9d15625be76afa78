"""The compiled guidance path of the run loop (``scenario.kernel``): controller state for :mod:`guidance.kernel`.

:class:`KernelGuidance` holds one run's packed parameters and controller state and offers three granularities:
:meth:`~KernelGuidance.chunk` flies a stretch of point-mass steps (guidance, saturation, recording and RK4)
in one compiled call, :meth:`~KernelGuidance.step` does one guidance step for any vehicle model, and
:meth:`~KernelGuidance.leader` + :meth:`~KernelGuidance.formation` split a step around the information layer
(each follower on its own leader view). The numpy classes of :mod:`guidance` remain the reference path.
numba caches the compiled code per install (``cache=True``); its cache does not follow edits across modules,
so after editing :mod:`guidance.kernel` or :mod:`sim.models.point_mass_kernel` alone, delete the ``*.nbi`` and
``*.nbc`` files in this package's ``__pycache__`` (an install always starts afresh).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import numpy.typing as npt
from numba import njit, prange

from guidance.kernel import (
    LV_PS,
    LV_PSD,
    LV_TH,
    LV_THD,
    LV_V,
    N_ISTATE,
    N_VIEW,
    P_DT,
    P_G,
    S_FIDX,
    S_READY,
    S_RESETS,
    VIEW_MEMO,
    formation_rows,
    formation_step,
    guidance_step,
    leader_command,
    pack_params,
    same_float,
    saturate_followers,
    saturate_rows,
)
from guidance.leader import LeaderTrackingParams
from guidance.ppfc import DsfcParams, PpfcParams
from guidance.saturation import OverloadLimits
from sim.fast_link import V_CUT, V_ON, link_cut, link_step
from sim.models.point_mass_kernel import rk4_one, rk4_point_mass, rk4_point_mass_trig
from sim.state import FloatArray

IntArray = npt.NDArray[np.int64]


@njit(cache=True)
def point_mass_chunk(
    k0: int,
    k1: int,
    pre_step: bool,
    x: FloatArray,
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
    rec_x: FloatArray,
    rec_u: FloatArray,
    rec_raw: FloatArray,
    rec_e: FloatArray,
    rec_f: npt.NDArray[np.int16],
    rec_w: FloatArray,
) -> None:  # pragma: no cover
    """Steps k0 .. k1 - 1 of a point-mass fleet on the true states: guidance, recording, RK4 between them.

    ``pre_step`` first advances ``x`` (n, 6) from step k0 - 1 under rec_u[k0 - 1]; the last step of the chunk
    is recorded but not integrated, so the caller can run its checks on it.
    """
    dt, g = prm[P_DT], prm[P_G]
    if pre_step:  # trig still holds the cos/sin of step k0 - 1's state
        rk4_point_mass_trig(x, rec_u[k0 - 1], dt, g, trig)
    for k in range(k0, k1):
        guidance_step(k, x, ff, cmd_at, tables, slots, funnel, filt, istate, prm, iprm, view, x1_buf, trig,
                      rec_u, rec_raw, rec_e, rec_f, rec_w)
        rec_x[k] = x
        if k < k1 - 1:
            rk4_point_mass_trig(x, rec_u[k], dt, g, trig)


#: fly fleets of PARALLEL_MIN_FOLLOWERS or more on numba's threads (:func:`point_mass_chunk_parallel`). Off: on
#: the shared 2-core test machine the second thread won as often as it lost (benchmarks/bench_point_mass.py
#: measures both); results are bit for bit the same either way
PARALLEL_ENABLED = False
#: the smallest fleet (followers) flown in parallel when enabled (below it threads cost more than they save)
PARALLEL_MIN_FOLLOWERS = 256
#: followers per parallel block: fixed, so the blocks and every result are the same whatever the thread count
BLOCK_FOLLOWERS = 64


@njit(cache=True, parallel=True)
def point_mass_chunk_parallel(
    k0: int,
    k1: int,
    pre_step: bool,
    x: FloatArray,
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
    rec_x: FloatArray,
    rec_u: FloatArray,
    rec_raw: FloatArray,
    rec_e: FloatArray,
    rec_f: npt.NDArray[np.int16],
    rec_w: FloatArray,
) -> None:  # pragma: no cover
    """:func:`point_mass_chunk` for a big fleet: the leader's steps first, then blocks of followers on threads.

    Without a datalink a follower needs only the leader's view of each step and its own state, so the leader
    flies the whole chunk first (its views kept), and each block of :data:`BLOCK_FOLLOWERS` flies all the
    chunk's steps (PPFC/DSFC rows, saturation, recording, RK4): one parallel region per chunk. Per UAV the
    operations of the serial chunk, so the results are bit for bit its own whatever the thread count; the
    funnel resets are an integer sum over the blocks (exact in any order).
    """
    dt, g = prm[P_DT], prm[P_G]
    nf = x.shape[0] - 1
    m = k1 - k0
    if pre_step:
        rk4_point_mass_trig(x, rec_u[k0 - 1], dt, g, trig)
    views = np.empty((m, N_VIEW))
    ready_at = np.empty(m, dtype=np.bool_)
    fidx, ready = istate[S_FIDX], istate[S_READY] == 1
    for k in range(k0, k1):  # the leader, as guidance_step does it
        r0, r1, r2, s0, s1, s2, thd, psd = leader_command(ff[k], x[0], prm, iprm)
        row = views[k - k0]
        for c in range(3):
            row[c] = x[0, c]
        row[LV_V], row[LV_TH], row[LV_PS], row[LV_THD], row[LV_PSD] = x[0, 3], x[0, 4], x[0, 5], thd, psd
        if cmd_at[k] >= 0:
            fidx, ready = cmd_at[k], False
        ready_at[k - k0] = ready
        ready = True
        rec_f[k] = fidx
        th, ps = x[0, 4], x[0, 5]
        ct, st, cp, sp = math.cos(th), math.sin(th), math.cos(ps), math.sin(ps)
        trig[0, 0], trig[0, 1], trig[0, 2], trig[0, 3] = ct, st, cp, sp
        rec_raw[k, 0, 0], rec_raw[k, 0, 1], rec_raw[k, 0, 2] = r0, r1, r2
        rec_u[k, 0, 0], rec_u[k, 0, 1], rec_u[k, 0, 2] = s0, s1, s2
        rec_w[k, 0], rec_w[k, 1] = thd, psd
        for c in range(6):
            rec_x[k, 0, c] = x[0, c]
        if k < k1 - 1:
            rk4_one(x, 0, s0, s1, s2, dt, g, ct, st, cp, sp)
    x_f, trig_f = x[1:], trig[1:]
    resets = 0
    for b in prange((nf + BLOCK_FOLLOWERS - 1) // BLOCK_FOLLOWERS):
        i0 = b * BLOCK_FOLLOWERS
        i1 = min(i0 + BLOCK_FOLLOWERS, nf)
        for k in range(k0, k1):
            u_f = rec_u[k, 1:]
            resets += formation_rows(i0, i1, k * dt, views[k - k0 : k - k0 + 1], x_f, cmd_at[k], ready_at[k - k0],
                                     tables, slots, funnel, filt, prm, iprm, rec_raw[k, 1:], rec_e[k], x1_buf,
                                     trig_f)
            saturate_rows(i0, i1, rec_raw[k, 1:], trig_f, prm, iprm, u_f)
            x_k = rec_x[k, 1:]
            for i in range(i0, i1):
                for c in range(6):
                    x_k[i, c] = x_f[i, c]
            if k < k1 - 1:  # the block's RK4 (in vector blocks, as the serial chunk's rk4_point_mass_trig)
                rk4_point_mass_trig(x_f[i0:i1], u_f[i0:i1], dt, g, trig_f[i0:i1])
    istate[S_RESETS] += resets
    istate[S_FIDX] = fidx
    if m > 0:
        istate[S_READY] = 1


@njit(cache=True)
def point_mass_link_chunk(
    k0: int,
    k1: int,
    pre_step: bool,
    x: FloatArray,
    ff: FloatArray,
    cmd_at: IntArray,
    tables: FloatArray,
    slots: FloatArray,
    funnel: FloatArray,
    filt: FloatArray,
    istate: IntArray,
    prm: FloatArray,
    iprm: IntArray,
    link_state: FloatArray,
    was_fb: npt.NDArray[np.bool_],
    views: FloatArray,
    x1_buf: FloatArray,
    trig: FloatArray,
    messages: FloatArray,
    msg_trig: FloatArray,
    held_step: IntArray,
    age_s: FloatArray,
    straight: npt.NDArray[np.bool_],
    on_fallback: npt.NDArray[np.bool_],
    same: npt.NDArray[np.bool_],
    dead_reckoning: bool,
    hold_heading_altitude: bool,
    rec_err: FloatArray,
    nav: bool,
    nav_sig: FloatArray,
    nav_bias: FloatArray,
    nav_err: FloatArray,
    nav_t: FloatArray,
    fix_k: IntArray,
    fix_t: FloatArray,
    fix_step_bias: npt.NDArray[np.bool_],
    fix_z: FloatArray,
    x_est: FloatArray,
    rec_x: FloatArray,
    rec_u: FloatArray,
    rec_raw: FloatArray,
    rec_e: FloatArray,
    rec_f: npt.NDArray[np.int16],
    rec_w: FloatArray,
    live: bool,
    lf: FloatArray,
    li: IntArray,
    tprm: FloatArray,
    peaks: FloatArray,
    cyl: FloatArray,
    boxes: FloatArray,
    dem: FloatArray,
    rec_rx: npt.NDArray[np.bool_],
    vlf: FloatArray,
    vint: IntArray,
    sends: npt.NDArray[np.bool_],
) -> None:  # pragma: no cover
    """:func:`point_mass_chunk` with a planned datalink: each follower flies on the leader message it holds.

    ``messages`` (T, 9) receives the leader's message of every step, ``msg_trig`` (T, 4) its cos/sin (leader_views);
    ``held_step``, ``age_s``, ``straight``,
    ``on_fallback`` (T, nf) and ``same`` (T,) are the delivery plan's rows (sim.info.layer.InfoLayer). The
    envelope error and the estimation error are taken on the true states, as the numpy loop does; a follower on
    a ``hold_heading_altitude`` fallback flies level at the altitude and speed it had when the fallback began
    (``link_state`` (2, nf): those, ``was_fb`` (nf,): on fallback at the previous step).
    With ``nav`` every UAV flies on its estimate x + err (sim.info.navigation.Navigation.estimate), the fixes
    of steps k0 .. k1 - 1 taken in the loop (:func:`nav_fix`; ``fix_*`` the fields of sim.info.navigation.FixDraws
    for a stretch of steps that covers the chunk);
    ``nav_sig`` (4,) the position, velocity and bias sigmas and the bias time constant, ``nav_bias`` (n, 3) the bias,
    ``nav_err`` (3, n, 3) the position error, the velocity error and the speed/angle errors of the last fix at
    ``nav_t[0]`` (all updated in place), ``x_est`` (n, 6) a buffer.
    With ``live`` the link is not planned but stepped here (range and line of sight on the true states,
    :func:`sim.fast_link.link_step` on ``lf`` ... ``dem``, sim.info.live.LiveLink.kernel_args): it writes the rows of
    ``held_step``, ``age_s``, ``straight``, ``on_fallback``, ``same`` and the arrivals ``rec_rx`` (T, nf) step by step.
    With ``vint[V_ON]`` a range / line-of-sight link is flown on its plan (made as if nothing were cut) and checked
    at every sending step (``sends`` (T,)) by :func:`sim.fast_link.link_cut` on the terrain ``tprm`` ... ``dem``:
    the first step that would cut a link is written to ``vint[V_CUT]`` and the chunk returns there (the caller
    flies the run again on the stepped link, sim.info.live.LinkCheck).
    """
    dt, g = prm[P_DT], prm[P_G]
    nf = x.shape[0] - 1
    if pre_step:
        rk4_point_mass(x, rec_u[k0 - 1], dt, g)
    xe = x_est if nav else x
    trig_x = np.empty((nf + 1, 4))  # with nav: cos/sin of the true angles (the fixes, X1 and the RK4 share them)
    # with nav: cos/sin of the last fix's theta and psi errors (constant until the next fix), so that the estimates'
    # cos/sin follow from the truth's by the angle sums, without libm (a few ulp from cos(theta + error))
    trig_e = np.empty((nf + 1, 4))
    if nav:
        _error_trig(nav_err, trig_e)
    j = 0  # the first fix of the chunk (the fixes may cover later chunks too)
    while j < fix_k.shape[0] and fix_k[j] < k0:
        j += 1
    for k in range(k0, k1):
        if nav:
            for i in range(nf + 1):
                th, ps = x[i, 4], x[i, 5]
                trig_x[i, 0], trig_x[i, 1], trig_x[i, 2], trig_x[i, 3] = math.cos(th), math.sin(th), math.cos(ps), \
                    math.sin(ps)
            if j < fix_k.shape[0] and fix_k[j] == k:
                nav_fix(x, fix_step_bias[j], fix_t[j], fix_z[j], nav_sig, nav_bias, nav_err, nav_t, trig_x)
                _error_trig(nav_err, trig_e)
                j += 1
            tau = k * dt - nav_t[0]
            for i in range(nf + 1):
                for c in range(3):
                    x_est[i, c] = x[i, c] + (nav_err[0, i, c] + nav_err[1, i, c] * tau)
                    x_est[i, 3 + c] = x[i, 3 + c] + nav_err[2, i, c]
        _leader_step(k, xe, ff, prm, iprm, rec_u, rec_raw, rec_w, messages[k])
        if live:
            link_step(k, k * dt, x, lf, li, tprm, peaks, cyl, boxes, dem, rec_rx[k], held_step[k], age_s[k],
                      straight[k], on_fallback[k], same)
        elif vint[V_ON] and sends[k] and link_cut(x, vlf, vint, tprm, peaks, cyl, boxes, dem):
            vint[V_CUT] = k
            return
        mt = msg_trig[k]  # the message's cos/sin (its angles are xe[0]'s), for the followers' views of it
        if nav:  # trig: the followers' estimates (formation_step takes them as given), the true leader (X1)
            _estimate_trig(trig_x, trig_e, trig)
            mt[0], mt[1], mt[2], mt[3] = trig[0, 0], trig[0, 1], trig[0, 2], trig[0, 3]  # the leader's estimate
            trig[0, 0], trig[0, 1], trig[0, 2], trig[0, 3] = trig_x[0, 0], trig_x[0, 1], trig_x[0, 2], trig_x[0, 3]
        else:
            th, ps = x[0, 4], x[0, 5]
            trig[0, 0], trig[0, 1], trig[0, 2], trig[0, 3] = math.cos(th), math.sin(th), math.cos(ps), math.sin(ps)
            mt[0], mt[1], mt[2], mt[3] = trig[0, 0], trig[0, 1], trig[0, 2], trig[0, 3]
        v = leader_views(messages, held_step[k], age_s[k], straight[k], same[k], dead_reckoning, views, msg_trig)
        x_f = xe[1:]
        raw_f = rec_raw[k, 1:]
        formation_step(k * dt, v, x_f, cmd_at[k], tables, slots, funnel, filt, istate, prm, iprm, raw_f,
                       rec_e[k], x1_buf, trig[1:], nav)
        # X1 on the true leader (the envelope and formation metrics stay on the true states)
        ct, st, cp, sp = trig[0, 0], trig[0, 1], trig[0, 2], trig[0, 3]
        for i in range(nf):
            d0, d1, d2 = x[i + 1, 0] - x[0, 0], x[i + 1, 1] - x[0, 1], x[i + 1, 2] - x[0, 2]
            t0 = ct * cp * d0 + st * d1 - ct * sp * d2
            t1 = -st * cp * d0 + ct * d1 + st * sp * d2
            t2 = sp * d0 + cp * d2
            rec_err[k, i, 0] = x1_buf[i, 0] - t0
            rec_err[k, i, 1] = x1_buf[i, 1] - t1
            rec_err[k, i, 2] = x1_buf[i, 2] - t2
            rec_e[k, i, 0], rec_e[k, i, 1], rec_e[k, i, 2] = t0 - slots[i, 0], t1 - slots[i, 1], t2 - slots[i, 2]
            if hold_heading_altitude:
                fb = on_fallback[k, i]
                if fb and not was_fb[i]:
                    link_state[0, i], link_state[1, i] = x_f[i, 1], x_f[i, 3]
                was_fb[i] = fb
                if fb:  # sim.info.buffer.hold_heading_altitude_command
                    vi, thi = x_f[i, 3], x_f[i, 4]
                    th_cmd = min(max(0.005 * (link_state[0, i] - x_f[i, 1]), -0.1), 0.1)
                    raw_f[i, 0] = g * math.sin(thi) + 0.2 * (link_state[1, i] - vi)
                    raw_f[i, 1] = g * math.cos(thi) + vi * 1.0 * (th_cmd - thi)
                    raw_f[i, 2] = 0.0
        saturate_followers(raw_f, trig[1:], prm, iprm, rec_u[k, 1:])
        rec_f[k] = istate[S_FIDX]
        rec_x[k] = x
        if k < k1 - 1:
            if nav:  # trig holds the estimates' angles, trig_x the true ones
                rk4_point_mass_trig(x, rec_u[k], dt, g, trig_x)
            else:
                rk4_point_mass_trig(x, rec_u[k], dt, g, trig)


@njit(cache=True)
def nav_fix(
    x: FloatArray, step_bias: bool, t_s: float, z: FloatArray, nav_sig: FloatArray, nav_bias: FloatArray,
    nav_err: FloatArray, nav_t: FloatArray, trig_x: FloatArray,
) -> None:  # pragma: no cover
    """The fix at ``t_s`` on the true states ``x`` (n, 6), as sim.info.navigation.Navigation.fix takes it.

    ``trig_x`` (n, 4): cos/sin of the true theta and psi (math.cos/sin of ``x``'s angles, computed once per step).

    ``z`` (3, n, 3) its unit normals (bias, position, velocity); bias stepped (Gauss-Markov from the last fix
    at ``nav_t[0]``, then set to ``t_s``), position error = bias + noise, velocity noise along the velocity,
    up-normal and right-lateral axes -> speed/angle errors and the inertial velocity error (rows of C).
    """
    sp_m, sv, sb, tau_s = nav_sig[0], nav_sig[1], nav_sig[2], nav_sig[3]
    a = c_m = 0.0
    if step_bias:
        a = math.exp(-(t_s - nav_t[0]) / tau_s)
        c_m = sb * math.sqrt(1.0 - a * a)
    nav_t[0] = t_s
    for i in range(x.shape[0]):
        for d in range(3):
            if step_bias:
                nav_bias[i, d] = a * nav_bias[i, d] + c_m * z[0, i, d]
            nav_err[0, i, d] = nav_bias[i, d] + sp_m * z[1, i, d] if sp_m > 0.0 else nav_bias[i, d]
        if sv > 0.0:
            w0, w1, w2 = sv * z[2, i, 0], sv * z[2, i, 1], sv * z[2, i, 2]
            v = x[i, 3]
            ct, st, cp, sp = trig_x[i, 0], trig_x[i, 1], trig_x[i, 2], trig_x[i, 3]
            nav_err[2, i, 0] = w0
            nav_err[2, i, 1] = w1 / v
            nav_err[2, i, 2] = -w2 / (v * ct)
            nav_err[1, i, 0] = w0 * (ct * cp) + w1 * (-st * cp) + w2 * sp
            nav_err[1, i, 1] = w0 * st + w1 * ct + w2 * 0.0
            nav_err[1, i, 2] = w0 * (-ct * sp) + w1 * (st * sp) + w2 * cp


@njit(cache=True, inline="always")
def _error_trig(nav_err: FloatArray, out: FloatArray) -> None:  # pragma: no cover
    """cos/sin of each UAV's theta and psi estimation errors (nav_err[2, :, 1:], as nav_fix left them) into out."""
    for i in range(out.shape[0]):
        d_th, d_ps = nav_err[2, i, 1], nav_err[2, i, 2]
        out[i, 0], out[i, 1], out[i, 2], out[i, 3] = math.cos(d_th), math.sin(d_th), math.cos(d_ps), math.sin(d_ps)


@njit(cache=True, inline="always")
def _estimate_trig(trig_x: FloatArray, trig_e: FloatArray, out: FloatArray) -> None:  # pragma: no cover
    """cos/sin of the estimates' theta + error and psi + error from the truth's (trig_x) and the errors' (trig_e)."""
    for i in range(out.shape[0]):
        ct, st, cp, sp = trig_x[i, 0], trig_x[i, 1], trig_x[i, 2], trig_x[i, 3]
        ce, se, cq, sq = trig_e[i, 0], trig_e[i, 1], trig_e[i, 2], trig_e[i, 3]
        out[i, 0], out[i, 1] = ct * ce - st * se, st * ce + ct * se
        out[i, 2], out[i, 3] = cp * cq - sp * sq, sp * cq + cp * sq


@njit(cache=True)
def _leader_step(
    k: int, x_est: FloatArray, ff: FloatArray, prm: FloatArray, iprm: IntArray,
    rec_u: FloatArray, rec_raw: FloatArray, rec_w: FloatArray, msg: FloatArray,
) -> None:  # pragma: no cover
    """The leader's commands at step k (recorded) and its broadcast message (sim.info.buffer.LEADER_FIELDS)."""
    r0, r1, r2, s0, s1, s2, thd, psd = leader_command(ff[k], x_est[0], prm, iprm)
    rec_raw[k, 0, 0], rec_raw[k, 0, 1], rec_raw[k, 0, 2] = r0, r1, r2
    rec_u[k, 0, 0], rec_u[k, 0, 1], rec_u[k, 0, 2] = s0, s1, s2
    rec_w[k, 0], rec_w[k, 1] = thd, psd
    for c in range(6):
        msg[c] = x_est[0, c]
    msg[6], msg[7] = thd, psd
    msg[8] = s0 - prm[P_G] * math.sin(x_est[0, 4])


@njit(cache=True)
def leader_views(
    messages: FloatArray, held: IntArray, age_s: FloatArray, straight: npt.NDArray[np.bool_], same: bool,
    dead_reckoning: bool, out: FloatArray, msg_trig: FloatArray,
) -> FloatArray:  # pragma: no cover
    """Each follower's held leader message moved on to now (sim.info.buffer.extrapolate_one), rows of ``out``.

    ``messages`` (T, 9) the leader's message of every step; ``held`` (nf,) the step each follower holds, its
    ``age_s`` and ``straight`` flag (nf,). Returns ``out[:1]`` when ``same`` (one shared view), else ``out`` (nf, 8).
    ``msg_trig`` (T, 4): cos/sin of each message's theta and psi, taken when it was sent (the loop has them: no
    libm per view); empty (0, 4): computed here.
    """
    m = 1 if same else held.shape[0]
    for f in range(m):
        tau = age_s[f]
        row = out[f]
        src = -1  # an earlier follower on the same message, age and mode: its view (the same operations, bits)
        for f2 in range(f - 1, max(f - VIEW_MEMO, 0) - 1, -1):
            if held[f2] == held[f] and same_float(age_s[f2], tau) and straight[f2] == straight[f]:
                src = f2
                break
        if src >= 0:
            for c in range(N_VIEW):
                row[c] = out[src, c]
            continue
        msg = messages[held[f]]
        px, py, pz, v, th, ps, thd, psd, vd = msg[0], msg[1], msg[2], msg[3], msg[4], msg[5], msg[6], msg[7], msg[8]
        if not dead_reckoning and not straight[f]:
            row[0], row[1], row[2], row[3], row[4], row[5], row[6], row[7] = px, py, pz, v, th, ps, thd, psd
            continue
        if msg_trig.shape[0] > 0:
            mt = msg_trig[held[f]]
            ct, st, cp, sp = mt[0], mt[1], mt[2], mt[3]
        else:
            ct, st, cp, sp = math.cos(th), math.sin(th), math.cos(ps), math.sin(ps)
        vx, vy, vz = v * ct * cp, v * st, -v * ct * sp
        if straight[f]:
            row[0], row[1], row[2] = px + vx * tau, py + vy * tau, pz + vz * tau
            row[3], row[4], row[5], row[6], row[7] = v, th, ps, 0.0, 0.0
            continue
        a_n, a_l = v * thd, -v * ct * psd
        ax = vd * ct * cp - a_n * st * cp + a_l * sp
        ay = vd * st + a_n * ct
        az = -vd * ct * sp + a_n * st * sp + a_l * cp
        h = 0.5 * tau * tau
        row[0], row[1], row[2] = px + vx * tau + ax * h, py + vy * tau + ay * h, pz + vz * tau + az * h
        row[3], row[4], row[5], row[6], row[7] = v + vd * tau, th + thd * tau, ps + psd * tau, thd, psd
    return out[:m]


class KernelGuidance:
    """One run's guidance on the compiled path: packed parameters, slots, funnel, filter and counters.

    ``tables`` (n_formations, nf, 3) are the formations' slots in :attr:`Scenario.formations` order;
    ``cmd_at`` (T,) the formation commanded at each guidance step (-1: none); ``ff`` (T, 3) the leader's
    reference feedforward; ``slots0`` (nf, 3) the slots before the first command, ``f_idx0`` their index.
    """

    def __init__(
        self,
        controller: PpfcParams | DsfcParams,
        limits: OverloadLimits,
        track: LeaderTrackingParams,
        dt_s: float,
        g_mps2: float,
        *,
        tables: FloatArray,
        cmd_at: IntArray,
        ff: FloatArray,
        slots0: FloatArray,
        f_idx0: int,
    ) -> None:
        self.prm, self.iprm = pack_params(controller, limits, track, dt_s, g_mps2)
        nf = slots0.shape[0]
        self.tables = np.ascontiguousarray(tables, dtype=np.float64)
        self.cmd_at = np.ascontiguousarray(cmd_at, dtype=np.int64)
        self.ff = np.ascontiguousarray(ff, dtype=np.float64)
        self.slots = np.array(slots0, dtype=np.float64)
        self.funnel = np.zeros((4, nf, 3))
        self.filt = np.zeros((nf, 3))
        self.istate = np.zeros(N_ISTATE, dtype=np.int64)
        self.istate[S_FIDX] = f_idx0
        self._view = np.zeros((1, N_VIEW))
        self._x1 = np.zeros((nf, 3))
        self._trig = np.zeros((nf + 1, 4))  # cos/sin of every UAV's theta and psi at the current step
        self._views = np.zeros((max(nf, 1), N_VIEW))
        self._link_state = np.zeros((2, nf))  # held altitude and speed of a hold_heading_altitude fallback
        self._was_fb = np.zeros(nf, dtype=np.bool_)
        self._x_est = np.zeros((nf + 1, 6))  # the UAVs' own-state estimates (navigation errors added)
        # navigation (see point_mass_link_chunk): sigmas and bias time constant, bias, errors of the last fix, its time
        self._nav_sig = np.zeros(4)
        self._nav_bias = np.zeros((nf + 1, 3))
        self._nav_err = np.zeros((3, nf + 1, 3))
        self._nav_t = np.zeros(1)
        self._no_fix = (np.zeros(0, dtype=np.int64), np.zeros(0), np.zeros(0, dtype=np.bool_),
                        np.zeros((0, 3, nf + 1, 3)))
        self.msg = np.zeros(9)
        self._no_trig = np.zeros((0, 4))  # leader_views computes the messages' cos/sin (the per-step path)
        self._msg_trig = self._no_trig  # the fused loop's (T, 4) messages' cos/sin, sized on its first call
        #: :meth:`chunk` flies the follower blocks on threads (PARALLEL_ENABLED, PARALLEL_MIN_FOLLOWERS)
        self.parallel = PARALLEL_ENABLED and nf >= PARALLEL_MIN_FOLLOWERS

    @property
    def n_resets(self) -> int:
        """Funnel re-openings so far (PpfcController.n_resets)."""
        return int(self.istate[S_RESETS])

    @property
    def formation_index(self) -> int:
        """Index of the formation last commanded (-1 before the first command)."""
        return int(self.istate[S_FIDX])

    @property
    def x1_m(self) -> FloatArray:
        """X1 (nf, 3) of the last :meth:`formation` call, each follower's position in its leader view's axes."""
        return self._x1

    def chunk(self, k0: int, k1: int, pre_step: bool, x: FloatArray, rec: Sequence[np.ndarray]) -> None:
        """Point-mass steps k0 .. k1 - 1 in one call (:func:`point_mass_chunk`, :func:`point_mass_chunk_parallel`
        when :attr:`parallel`); ``x`` (n, 6) is updated in place.

        ``rec`` = (rec_x, rec_u, rec_raw, rec_e, rec_f, rec_w), the runner's recording arrays.
        """
        fly = point_mass_chunk_parallel if self.parallel else point_mass_chunk
        fly(k0, k1, pre_step, x, self.ff, self.cmd_at, self.tables, self.slots, self.funnel, self.filt, self.istate,
            self.prm, self.iprm, self._view, self._x1, self._trig, *rec)

    def start_navigation(
        self, position_sigma_m: float, velocity_sigma_mps: float, bias_sigma_m: float, bias_tau_s: float,
        bias_m: FloatArray,
    ) -> None:
        """Navigation errors in :meth:`link_chunk` from now on: the sensor (NavigationConfig) and its bias (n, 3)."""
        self._nav_sig[:] = position_sigma_m, velocity_sigma_mps, bias_sigma_m, bias_tau_s
        self._nav_bias[:] = bias_m

    def link_chunk(
        self, k0: int, k1: int, pre_step: bool, x: FloatArray, plan_rows: Sequence[np.ndarray],
        dead_reckoning: bool, hold_heading_altitude: bool, fixes: Sequence[np.ndarray] | None,
        rec: Sequence[np.ndarray], live: bool, link: tuple[np.ndarray, ...], rec_rx: np.ndarray,
        check: tuple[np.ndarray, ...],
    ) -> None:
        """:meth:`chunk` with a planned datalink and/or navigation errors (:func:`point_mass_link_chunk`).

        ``plan_rows`` = (messages, held_step, age_s, straight, on_fallback, same, rec_err) of the information
        layer; ``fixes`` None (perfect navigation) or fixes covering the chunk, after :meth:`start_navigation`: (steps,
        t_s, step_bias, z) of sim.info.navigation.FixDraws; ``rec`` as for :meth:`chunk`; ``live``: the link is
        stepped in the loop on ``link`` (sim.info.live.LiveLink.kernel_args; a planned link: the idle one,
        sim.info.live.idle_link_args) recording arrivals in ``rec_rx`` (T, nf); ``check`` the planned range /
        line-of-sight link's check (sim.info.live.LinkCheck.kernel_args; none: idle_link_check). :meth:`bind_link` +
        :meth:`fly_link` in one.
        """
        self.bind_link(x, plan_rows, dead_reckoning, hold_heading_altitude, fixes is not None, rec, live, link, rec_rx,
                       check)
        self.fly_link(k0, k1, pre_step, fixes)

    def bind_link(
        self, x: FloatArray, plan_rows: Sequence[np.ndarray], dead_reckoning: bool, hold_heading_altitude: bool,
        nav: bool, rec: Sequence[np.ndarray], live: bool, link: tuple[np.ndarray, ...], rec_rx: np.ndarray,
        check: tuple[np.ndarray, ...],
    ) -> None:
        """The run's fixed arguments of :func:`point_mass_link_chunk` (see :meth:`link_chunk`; ``nav``: fixes will
        be given), kept so that each :meth:`fly_link` passes them on without building them again.
        """
        rec_x, rec_u, rec_raw, rec_e, rec_f, rec_w = rec
        head = (x, self.ff, self.cmd_at, self.tables, self.slots, self.funnel, self.filt, self.istate, self.prm,
                self.iprm, self._link_state, self._was_fb, self._views, self._x1, self._trig, plan_rows[0],
                self._msg_trig_of(plan_rows[0]), plan_rows[1], plan_rows[2], plan_rows[3], plan_rows[4], plan_rows[5],
                dead_reckoning, hold_heading_altitude, plan_rows[6], nav, self._nav_sig, self._nav_bias,
                self._nav_err, self._nav_t)
        self._link_head: tuple[Any, ...] = head
        self._link_tail: tuple[Any, ...] = (self._x_est, rec_x, rec_u, rec_raw, rec_e, rec_f, rec_w, live, *link,
                                            rec_rx, *check)

    def fly_link(self, k0: int, k1: int, pre_step: bool, fixes: Sequence[np.ndarray] | None) -> None:
        """Steps k0 .. k1 - 1 on the arguments of the last :meth:`bind_link` (``fixes`` as for :meth:`link_chunk`)."""
        fx = self._no_fix if fixes is None else fixes
        fly: Any = point_mass_link_chunk  # the arguments in two bound tuples (mypy cannot count them)
        fly(k0, k1, pre_step, *self._link_head, fx[0], fx[1], fx[2], fx[3], *self._link_tail)

    def _msg_trig_of(self, messages: FloatArray) -> FloatArray:
        """The run's (T, 4) cos/sin of the leader's messages (written by the loop as it sends them)."""
        if self._msg_trig.shape[0] != messages.shape[0]:
            self._msg_trig = np.zeros((messages.shape[0], 4))
        return self._msg_trig

    def step(self, k: int, x_est: FloatArray, rec: Sequence[np.ndarray]) -> None:
        """Guidance step k for any vehicle model, every follower on the leader's estimate; recorded in place.

        ``rec`` = (rec_u, rec_raw, rec_e, rec_f, rec_w).
        """
        guidance_step(k, x_est, self.ff, self.cmd_at, self.tables, self.slots, self.funnel, self.filt,
                      self.istate, self.prm, self.iprm, self._view, self._x1, self._trig, *rec)

    def leader(
        self, k: int, x_est: FloatArray, rec_u: FloatArray, rec_raw: FloatArray, rec_w: FloatArray
    ) -> FloatArray:
        """The leader's commands at step k (recorded) and the message (9,) it broadcasts (LEADER_FIELDS)."""
        _leader_step(k, x_est, self.ff, self.prm, self.iprm, rec_u, rec_raw, rec_w, self.msg)
        return self.msg

    def views(
        self, messages: FloatArray, held: IntArray, age_s: FloatArray, straight: np.ndarray, same: bool,
        dead_reckoning: bool,
    ) -> FloatArray:
        """The followers' leader views (1 or nf, 8) from their held messages (:func:`leader_views`)."""
        return leader_views(messages, held, age_s, straight, same, dead_reckoning, self._views, self._no_trig)

    def formation(self, k: int, views: FloatArray, x_est_f: FloatArray, u_raw: FloatArray, e_out: FloatArray) -> None:
        """The followers' raw commands at step k from their leader views (1 or nf, 8) into ``u_raw`` (nf, 3)."""
        formation_step(k * float(self.prm[P_DT]), views, x_est_f, int(self.cmd_at[k]), self.tables, self.slots,
                       self.funnel, self.filt, self.istate, self.prm, self.iprm, u_raw, e_out, self._x1,
                       self._trig[1:])

    def rk4(self, x: FloatArray, u: FloatArray) -> None:
        """One point-mass RK4 step of ``x`` (n, 6) in place under the commands ``u`` (n, 3)."""
        rk4_point_mass(x, u, float(self.prm[P_DT]), float(self.prm[P_G]))

    def saturate(self, u_f: FloatArray, out: FloatArray) -> None:
        """Followers' commands (nf, 3) clipped into the overload box (guidance.saturation.saturate) into ``out``.

        About the trims of the followers' estimated states of the last :meth:`formation` call.
        """
        saturate_followers(u_f, self._trig[1:], self.prm, self.iprm, out)


def command_steps(commands: Sequence[tuple[float, int]], n_steps: int, dt_s: float) -> tuple[IntArray, list[int]]:
    """The guidance step of each formation command (t_s, formation index), as the numpy loop fires them.

    A command fires at the first step k with t_s <= k dt + 1e-9 (later steps than the run has: never).
    Returns ``cmd_at`` (n_steps,), the formation commanded at each step (-1: none; the last of a step wins),
    and the firing step of every command that fires, in order.
    """
    cmd_at = np.full(n_steps, -1, dtype=np.int64)
    steps: list[int] = []
    k = 0
    for t_s, idx in commands:
        k = max(k, int(math.floor((t_s - 1e-9) / dt_s)) - 1)
        while k < n_steps and t_s > k * dt_s + 1e-9:
            k += 1
        if k >= n_steps:
            break
        cmd_at[k] = idx
        steps.append(k)
    return cmd_at, steps
