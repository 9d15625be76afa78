"""The leader -> followers datalink with range and terrain line of sight, one guidance step in compiled code.

:func:`link_step` is :class:`sim.info.datalink.Datalink`'s ``step`` (one sender, the leader; the followers
receive) for the compiled point-mass loop (:func:`sim.fast_loop.point_mass_link_chunk`): send when due (range
on the true positions, line of sight through the terrain with :mod:`planner.terrain_kernel`, loss), the packets
in flight, the deliveries (newest by send time), then each follower's row of the step (held step, age,
fallback). Its random draws are taken up front in the same order (:mod:`sim.info.live`), so it gives the very
same packets and counters. The arrays it works on are the tuple :meth:`sim.info.live.LiveLink.kernel_args`.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
from numba import njit

from planner.terrain_kernel import height_at, upper_bound_m
from sim.state import FloatArray

IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]

# float parameters (lprm): squared range (inf: unlimited), line-of-sight spacing, fallback threshold (timeout
# + 1e-9), Gilbert-Elliott p_gb, p_bg, loss in the good and bad states, Bernoulli p, fixed latency, the clock's
# tolerance
L_RANGE2, L_SPACING, L_FB_S, L_PGB, L_PBG, L_LGOOD, L_LBAD, L_PBERN, L_LATENCY, L_EPS = range(10)
N_LPRM = 10
# integer parameters (liprm): range check, line of sight, loss kind (LOSS_*), random latency, reorder, the
# fallback flies a straight-line leader (hold_offset)
I_RANGE, I_LOS, I_LOSS, I_LATRAND, I_REORDER, I_STRAIGHT = range(6)
N_LIPRM = 6
LOSS_NONE, LOSS_BERNOULLI, LOSS_GE = 0, 1, 2
# counters (cnt): packets sent, latencies consumed, first packet that may still be in flight
C_SENT, C_LAT, C_LO = range(3)
N_CNT = 3
# per-link counters (counts rows): delivered, lost to the loss model, to range, to terrain
K_DELIVERED, K_MODEL, K_RANGE, K_TERRAIN = range(4)
#: a segment whose lower end is this far [m] above the terrain's upper bound over its box needs no samples
_CLEAR_MARGIN_M = 1e-6


@njit(cache=True)
def segment_clear(
    ax: float, ay: float, az: float, bx: float, by: float, bz: float, m: int, tprm: FloatArray, peaks: FloatArray,
    cyl: FloatArray, boxes: FloatArray, dem: FloatArray, work: FloatArray,
) -> bool:  # pragma: no cover
    """sim.info.datalink.line_of_sight for one line a -> b sampled at linspace(0, 1, m)[1:-1]: above the terrain.

    First the conservative test: the line's lower end above an upper bound of the terrain over the line's box
    (padded) means every sample is clear, whatever the samples' heights; else the samples, as numpy takes them.
    """
    if m <= 2:
        return True
    pad = 1e-6
    ub = upper_bound_m(min(ax, bx) - pad, max(ax, bx) + pad, min(az, bz) - pad, max(az, bz) + pad, tprm, peaks, cyl,
                       boxes, dem)
    if min(ay, by) > ub + _CLEAR_MARGIN_M:
        return True
    dx, dy, dz = bx - ax, by - ay, bz - az
    step = 1.0 / (m - 1)
    for i in range(1, m - 1):
        s = i * step
        py = ay + s * dy
        if not py > height_at(ax + s * dx, az + s * dz, tprm, peaks, cyl, boxes, dem, work):
            return False
    return True


@njit(cache=True)
def link_step(
    k: int, t_s: float, x: FloatArray, lprm: FloatArray, liprm: IntArray, send_at: IntArray, loss_u: FloatArray,
    lat_s: FloatArray, bad: BoolArray, cnt: IntArray, held_id: IntArray, held_step: IntArray, sent_s: FloatArray,
    last_arrival_s: FloatArray, counts: IntArray, fl_arrival: FloatArray, fl_first: FloatArray, fl_sent: FloatArray,
    fl_step: IntArray, ok: BoolArray, tprm: FloatArray, peaks: FloatArray, cyl: FloatArray, boxes: FloatArray,
    dem: FloatArray, work: FloatArray, rx: BoolArray, held_out: IntArray, age_out: FloatArray,
    straight_out: BoolArray, fb_out: BoolArray, same_out: BoolArray,
) -> None:  # pragma: no cover
    """Guidance step ``k`` at ``t_s`` of the leader -> followers link (Datalink.step), ``x`` (n, 6) the true states.

    Sends packet ``send_at[k]`` (-1: none due), delivers what arrived by ``t_s`` and writes the step's rows:
    ``rx`` (nf,) arrivals, ``held_out`` the held message's step, ``age_out`` its age, ``fb_out`` older than the
    timeout, ``straight_out`` the same for a hold_offset fallback, ``same_out[k]`` every follower holds the same
    packet. Losses ``loss_u`` (P, 2, nr) and latencies ``lat_s`` (P nr,) were drawn before the run in the link's
    order; the other arrays are its state (updated in place).
    """
    nr = held_id.shape[0]
    now = t_s + lprm[L_EPS]
    p = send_at[k]
    if p >= 0:
        cnt[C_SENT] += 1
        any_ok = False
        for r in range(nr):
            ok[r] = True
        if liprm[I_RANGE]:
            for r in range(nr):
                d0, d1, d2 = x[r + 1, 0] - x[0, 0], x[r + 1, 1] - x[0, 1], x[r + 1, 2] - x[0, 2]
                if d0 * d0 + d1 * d1 + d2 * d2 > lprm[L_RANGE2]:
                    ok[r] = False
                    counts[K_RANGE, r] += 1
        for r in range(nr):
            any_ok = any_ok or ok[r]
        if liprm[I_LOS] and any_ok:
            # samples as line_of_sight takes them: the count from the longest line to every receiver
            longest = 0.0
            for r in range(nr):
                d0, d1, d2 = x[r + 1, 0] - x[0, 0], x[r + 1, 1] - x[0, 1], x[r + 1, 2] - x[0, 2]
                longest = max(longest, math.sqrt(d0 * d0 + d1 * d1 + d2 * d2))
            m = max(2, int(math.ceil(longest / lprm[L_SPACING])) + 1)
            for r in range(nr):
                if ok[r] and not segment_clear(x[0, 0], x[0, 1], x[0, 2], x[r + 1, 0], x[r + 1, 1], x[r + 1, 2], m,
                                               tprm, peaks, cyl, boxes, dem, work):
                    ok[r] = False
                    counts[K_TERRAIN, r] += 1
        kind = liprm[I_LOSS]
        if kind != LOSS_NONE:  # every link draws, reachable or not (the Gilbert-Elliott chains move on)
            for r in range(nr):
                if kind == LOSS_GE:
                    u0 = loss_u[p, 0, r]
                    bad[r] = u0 >= lprm[L_PBG] if bad[r] else u0 < lprm[L_PGB]
                    lost = loss_u[p, 1, r] < (lprm[L_LBAD] if bad[r] else lprm[L_LGOOD])
                else:
                    lost = loss_u[p, 0, r] < lprm[L_PBERN]
                if lost and ok[r]:
                    ok[r] = False
                    counts[K_MODEL, r] += 1
        any_ok = False
        for r in range(nr):
            any_ok = any_ok or ok[r]
        if any_ok:
            first = math.inf
            j = cnt[C_LAT]
            for r in range(nr):
                if liprm[I_LATRAND]:
                    a = t_s + lat_s[j + r]
                    if not liprm[I_REORDER]:  # never before the packet sent before it on the same link
                        a = max(a, last_arrival_s[r])
                    if ok[r]:
                        last_arrival_s[r] = a
                else:
                    a = t_s + lprm[L_LATENCY]
                if not ok[r]:
                    a = math.inf
                fl_arrival[p, r] = a
                first = min(first, a)
            if liprm[I_LATRAND]:
                cnt[C_LAT] = j + nr
            fl_first[p] = first
            fl_sent[p] = t_s
            fl_step[p] = k
        else:
            fl_first[p] = math.inf
    n_sent = cnt[C_SENT]
    lo = cnt[C_LO]
    for q in range(lo, n_sent):  # in sending order, as the link's list of packets in flight
        if fl_first[q] > now:
            continue
        first = math.inf
        for r in range(nr):
            a = fl_arrival[q, r]
            if a <= now:
                if fl_sent[q] >= sent_s[r]:  # >=: a packet sent at t = 0 replaces the briefing
                    held_id[r] = q + 1
                    held_step[r] = fl_step[q]
                    sent_s[r] = fl_sent[q]
                rx[r] = True
                counts[K_DELIVERED, r] += 1
                fl_arrival[q, r] = math.inf
            else:
                first = min(first, a)
        fl_first[q] = first
    while lo < n_sent and fl_first[lo] == math.inf:
        lo += 1
    cnt[C_LO] = lo
    same = True
    for r in range(nr):
        held_out[r] = held_step[r]
        age = t_s - sent_s[r]
        age_out[r] = age
        fb = age > lprm[L_FB_S]
        fb_out[r] = fb
        if liprm[I_STRAIGHT]:
            straight_out[r] = fb
        same = same and held_id[r] == held_id[0]
    same_out[k] = same
