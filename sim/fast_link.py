"""The leader -> followers datalink with range and terrain line of sight, one guidance step in compiled code.

:func:`link_step` is :class:`sim.info.datalink.Datalink`'s ``step`` (one sender, the leader; the followers
receive) for the compiled point-mass loop (:func:`sim.fast_loop.point_mass_link_chunk`): send when due (range
on the true positions, line of sight through the terrain with :mod:`planner.terrain_kernel`, loss), the packets
in flight, the deliveries (newest by send time), then each follower's row of the step (held step, age,
fallback). Its random draws are taken up front in the same order (:mod:`sim.info.live`), so it gives the very
same packets and counters. Parameters, draws and state live in two flat buffers (:func:`link_layout`), so that a
compiled call takes two arrays for the link, not twenty (numba's per-argument dispatch cost, paid every chunk).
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

# float parameters (the float buffer's first N_LPRM values): squared range (inf: unlimited), line-of-sight
# spacing, fallback threshold (timeout + 1e-9), Gilbert-Elliott p_gb, p_bg, loss in the good and bad states,
# Bernoulli p, fixed latency, the clock's tolerance; then the line-of-sight bound's cache (fan_clear): a box
# x0, x1, z0, z1 and the terrain's upper bound over it (an empty box at the start: LOS_CACHE_EMPTY)
L_RANGE2, L_SPACING, L_FB_S, L_PGB, L_PBG, L_LGOOD, L_LBAD, L_PBERN, L_LATENCY, L_EPS = range(10)
L_CX0, L_CX1, L_CZ0, L_CZ1, L_CUB = range(10, 15)
N_LPRM = 15
#: the cache's initial values: a box that contains nothing
LOS_CACHE_EMPTY = (math.inf, -math.inf, math.inf, -math.inf, math.inf)
#: the cached box is the packet's box grown by this much [m] on each side: the formation flies ~4 m per packet at
#: 10 Hz, so one bound serves the next ~10 packets (each then costs a box test instead of a bound over every peak)
_LOS_CACHE_PAD_M = 40.0
# the int buffer's header: receivers, packets, steps, latencies drawn, scratch size; then the integer parameters
H_NR, H_NP, H_NT, H_NLAT, H_NWORK = range(5)
N_HEAD = 5
# integer parameters (after the header): range check, line of sight, loss kind (LOSS_*), random latency, reorder,
# the fallback flies a straight-line leader (hold_offset)
I_RANGE, I_LOS, I_LOSS, I_LATRAND, I_REORDER, I_STRAIGHT = range(6)
N_LIPRM = 6
LOSS_NONE, LOSS_BERNOULLI, LOSS_GE = 0, 1, 2
# counters: packets sent, latencies consumed, first packet that may still be in flight
C_SENT, C_LAT, C_LO = range(3)
N_CNT = 3
# per-link counter rows: delivered, lost to the loss model, to range, to terrain
K_DELIVERED, K_MODEL, K_RANGE, K_TERRAIN = range(4)
#: a segment whose lower end is this far [m] above the terrain's upper bound over its box needs no samples
_CLEAR_MARGIN_M = 1e-6
# segments of the buffers (link_layout): float: parameters, per receiver sent time and last arrival, per packet
# first arrival and send time, per packet and receiver arrival, latencies, per packet 2 x nr uniforms, scratch;
# int: header, parameters, counters, per receiver held id and step, 4 x nr counters, per packet send step, per step
# packet sent, per receiver Gilbert-Elliott state and reachability
F_PRM, F_SENT, F_LAST, F_FIRST, F_FSENT, F_ARR, F_LAT, F_LOSS, F_WORK, F_END = range(10)
J_PRM, J_CNT, J_HID, J_HSTEP, J_COUNTS, J_FSTEP, J_SEND, J_BAD, J_OK, J_END = range(10)


@njit(cache=True)
def segments(
    nr: int, n_p: int, n_t: int, n_lat: int, n_work: int
) -> tuple[tuple[int, ...], tuple[int, ...]]:  # pragma: no cover
    """Offsets of the float buffer's segments (F_* order, then its size) and of the int buffer's (J_*, size).

    Scalars in tuples (no allocation: the loop takes them every step).
    """
    f1 = N_LPRM
    f2 = f1 + nr
    f3 = f2 + nr
    f4 = f3 + n_p
    f5 = f4 + n_p
    f6 = f5 + n_p * nr
    f7 = f6 + n_lat
    f8 = f7 + 2 * n_p * nr
    f9 = f8 + n_work
    j0 = N_HEAD
    j1 = j0 + N_LIPRM
    j2 = j1 + N_CNT
    j3 = j2 + nr
    j4 = j3 + nr
    j5 = j4 + 4 * nr
    j6 = j5 + n_p
    j7 = j6 + n_t
    j8 = j7 + nr
    j9 = j8 + nr
    return (0, f1, f2, f3, f4, f5, f6, f7, f8, f9), (j0, j1, j2, j3, j4, j5, j6, j7, j8, j9)


def link_layout(nr: int, n_p: int, n_t: int, n_lat: int, n_work: int) -> tuple[IntArray, IntArray]:
    """:func:`segments` as two int arrays (F_END / J_END entries: the buffers' sizes), for the buffers' builder."""
    fo, jo = segments(nr, n_p, n_t, n_lat, n_work)
    return np.asarray(fo, dtype=np.int64), np.asarray(jo, dtype=np.int64)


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
def fan_clear(
    x: FloatArray, li: IntArray, o_ok: int, lf: FloatArray, tprm: FloatArray, peaks: FloatArray, cyl: FloatArray,
    boxes: FloatArray, dem: FloatArray,
) -> bool:  # pragma: no cover
    """True when every line from the sender x[0] to a receiver x[r + 1] still reachable (li[o_ok + r]) is surely
    clear: the lowest of their end points above an upper bound of the terrain over the box around all of them (one
    bound per packet; each line lies in that box). False: test the lines one by one (:func:`segment_clear`).

    The bound is first taken from the cache in ``lf`` (L_CX0 ...): a bound over a larger box that contains this
    one bounds it too. A box outside the cache renews it (this box grown by _LOS_CACHE_PAD_M); only when the
    cached bound cannot clear the lines is the bound over this box itself taken, as without the cache (so the
    verdicts are those of the tight bound whenever it decides, and the samples' otherwise).
    """
    x_lo = x_hi = x[0, 0]
    z_lo = z_hi = x[0, 2]
    y_lo = x[0, 1]
    for r in range(x.shape[0] - 1):
        if li[o_ok + r]:
            x_lo, x_hi = min(x_lo, x[r + 1, 0]), max(x_hi, x[r + 1, 0])
            z_lo, z_hi = min(z_lo, x[r + 1, 2]), max(z_hi, x[r + 1, 2])
            y_lo = min(y_lo, x[r + 1, 1])
    pad = 1e-6
    x_lo, x_hi, z_lo, z_hi = x_lo - pad, x_hi + pad, z_lo - pad, z_hi + pad
    if not (lf[L_CX0] <= x_lo and x_hi <= lf[L_CX1] and lf[L_CZ0] <= z_lo and z_hi <= lf[L_CZ1]):
        c = _LOS_CACHE_PAD_M
        lf[L_CX0], lf[L_CX1], lf[L_CZ0], lf[L_CZ1] = x_lo - c, x_hi + c, z_lo - c, z_hi + c
        lf[L_CUB] = upper_bound_m(x_lo - c, x_hi + c, z_lo - c, z_hi + c, tprm, peaks, cyl, boxes, dem)
    if y_lo > lf[L_CUB] + _CLEAR_MARGIN_M:
        return True
    ub = upper_bound_m(x_lo, x_hi, z_lo, z_hi, tprm, peaks, cyl, boxes, dem)
    return y_lo > ub + _CLEAR_MARGIN_M


# the planned link's check (link_cut; sim.info.live.LinkCheck): its int buffer's header, then nr link flags
V_ON, V_RANGE, V_LOS, V_CUT = range(4)
N_VHEAD = 4


@njit(cache=True)
def link_cut(
    x: FloatArray, vlf: FloatArray, vint: IntArray, tprm: FloatArray, peaks: FloatArray, cyl: FloatArray,
    boxes: FloatArray, dem: FloatArray,
) -> bool:  # pragma: no cover
    """True when the range limit or the terrain would cut a link of a packet the leader sends at the true states x.

    For a range / line-of-sight link flown on its delivery plan (planned as if nothing were cut: the same draws as
    the stepped link then, sim.info.delivery): the tests of :func:`link_step`, in its order, on every link.
    ``vlf``: link_step's float parameters (L_RANGE2, L_SPACING, the line-of-sight cache L_CX0 ...) then scratch for
    a peak sum; ``vint``: the header (V_*) then one flag per receiver.
    """
    nr = x.shape[0] - 1
    if vint[V_RANGE]:
        for r in range(nr):
            d0, d1, d2 = x[r + 1, 0] - x[0, 0], x[r + 1, 1] - x[0, 1], x[r + 1, 2] - x[0, 2]
            if d0 * d0 + d1 * d1 + d2 * d2 > vlf[L_RANGE2]:
                return True
    if vint[V_LOS]:
        for r in range(nr):
            vint[N_VHEAD + r] = 1
        if fan_clear(x, vint, N_VHEAD, vlf, tprm, peaks, cyl, boxes, dem):
            return False
        longest = 0.0
        for r in range(nr):
            d0, d1, d2 = x[r + 1, 0] - x[0, 0], x[r + 1, 1] - x[0, 1], x[r + 1, 2] - x[0, 2]
            longest = max(longest, math.sqrt(d0 * d0 + d1 * d1 + d2 * d2))
        m = max(2, int(math.ceil(longest / vlf[L_SPACING])) + 1)
        work = vlf[N_LPRM:]
        for r in range(nr):
            if not segment_clear(x[0, 0], x[0, 1], x[0, 2], x[r + 1, 0], x[r + 1, 1], x[r + 1, 2], m, tprm, peaks,
                                 cyl, boxes, dem, work):
                return True
    return False


@njit(cache=True, inline="always")  # inlined: a call would pass its 16 arrays by value every step
def link_step(
    k: int, t_s: float, x: FloatArray, lf: FloatArray, li: IntArray, tprm: FloatArray, peaks: FloatArray,
    cyl: FloatArray, boxes: FloatArray, dem: FloatArray, rx: BoolArray, held_out: IntArray, age_out: FloatArray,
    straight_out: BoolArray, fb_out: BoolArray, same_out: BoolArray,
) -> None:  # pragma: no cover
    """Guidance step ``k`` at ``t_s`` of the leader -> followers link (Datalink.step), ``x`` (n, 6) the true states.

    Sends the packet due at step k (if any), delivers what arrived by ``t_s`` and writes the step's rows: ``rx``
    (nf,) arrivals, ``held_out`` the held message's step, ``age_out`` its age, ``fb_out`` older than the timeout,
    ``straight_out`` the same for a hold_offset fallback, ``same_out[k]`` every follower holds the same packet.
    ``lf``/``li``: the link's float and int buffers (:func:`link_layout`; draws taken before the run in the link's
    order, state updated in place); the packed terrain (planner.terrain_kernel.PackedTerrain.arrays).
    """
    nr = li[H_NR]
    fo, jo = segments(nr, li[H_NP], li[H_NT], li[H_NLAT], li[H_NWORK])
    ip = jo[J_PRM]
    o_ok, o_bad, o_cnt, o_counts = jo[J_OK], jo[J_BAD], jo[J_CNT], jo[J_COUNTS]
    o_hid, o_hstep, o_fstep = jo[J_HID], jo[J_HSTEP], jo[J_FSTEP]
    o_sent, o_last, o_first, o_fsent, o_arr = fo[F_SENT], fo[F_LAST], fo[F_FIRST], fo[F_FSENT], fo[F_ARR]
    now = t_s + lf[L_EPS]
    p = li[jo[J_SEND] + k]
    if p >= 0:
        li[o_cnt + C_SENT] += 1
        for r in range(nr):
            li[o_ok + r] = 1
        if li[ip + I_RANGE]:
            for r in range(nr):
                d0, d1, d2 = x[r + 1, 0] - x[0, 0], x[r + 1, 1] - x[0, 1], x[r + 1, 2] - x[0, 2]
                if d0 * d0 + d1 * d1 + d2 * d2 > lf[L_RANGE2]:
                    li[o_ok + r] = 0
                    li[o_counts + K_RANGE * nr + r] += 1
        any_ok = False
        for r in range(nr):
            any_ok = any_ok or li[o_ok + r] == 1
        if li[ip + I_LOS] and any_ok and not fan_clear(x, li, o_ok, lf, tprm, peaks, cyl, boxes, dem):
            # samples as line_of_sight takes them: the count from the longest line to every receiver
            longest = 0.0
            for r in range(nr):
                d0, d1, d2 = x[r + 1, 0] - x[0, 0], x[r + 1, 1] - x[0, 1], x[r + 1, 2] - x[0, 2]
                longest = max(longest, math.sqrt(d0 * d0 + d1 * d1 + d2 * d2))
            m = max(2, int(math.ceil(longest / lf[L_SPACING])) + 1)
            work = lf[fo[F_WORK] : fo[F_END]]
            for r in range(nr):
                if li[o_ok + r] and not segment_clear(x[0, 0], x[0, 1], x[0, 2], x[r + 1, 0], x[r + 1, 1], x[r + 1, 2],
                                                      m, tprm, peaks, cyl, boxes, dem, work):
                    li[o_ok + r] = 0
                    li[o_counts + K_TERRAIN * nr + r] += 1
        kind = li[ip + I_LOSS]
        if kind != LOSS_NONE:  # every link draws, reachable or not (the Gilbert-Elliott chains move on)
            o_u = fo[F_LOSS] + 2 * p * nr
            for r in range(nr):
                if kind == LOSS_GE:
                    u0 = lf[o_u + r]
                    bad = u0 >= lf[L_PBG] if li[o_bad + r] else u0 < lf[L_PGB]
                    li[o_bad + r] = bad
                    lost = lf[o_u + nr + r] < (lf[L_LBAD] if bad else lf[L_LGOOD])
                else:
                    lost = lf[o_u + r] < lf[L_PBERN]
                if lost and li[o_ok + r]:
                    li[o_ok + r] = 0
                    li[o_counts + K_MODEL * nr + r] += 1
        any_ok = False
        for r in range(nr):
            any_ok = any_ok or li[o_ok + r] == 1
        if any_ok:
            first = math.inf
            j = li[o_cnt + C_LAT]
            rand = li[ip + I_LATRAND] != 0
            for r in range(nr):
                if rand:
                    a = t_s + lf[fo[F_LAT] + j + r]
                    if not li[ip + I_REORDER]:  # never before the packet sent before it on the same link
                        a = max(a, lf[o_last + r])
                    if li[o_ok + r]:
                        lf[o_last + r] = a
                else:
                    a = t_s + lf[L_LATENCY]
                if not li[o_ok + r]:
                    a = math.inf
                lf[o_arr + p * nr + r] = a
                first = min(first, a)
            if rand:
                li[o_cnt + C_LAT] = j + nr
            lf[o_first + p] = first
            lf[o_fsent + p] = t_s
            li[o_fstep + p] = k
        else:
            lf[o_first + p] = math.inf
    n_sent = li[o_cnt + C_SENT]
    lo = li[o_cnt + C_LO]
    for q in range(lo, n_sent):  # in sending order, as the link's list of packets in flight
        if lf[o_first + q] > now:
            continue
        first = math.inf
        for r in range(nr):
            a = lf[o_arr + q * nr + r]
            if a <= now:
                if lf[o_fsent + q] >= lf[o_sent + r]:  # >=: a packet sent at t = 0 replaces the briefing
                    li[o_hid + r] = q + 1
                    li[o_hstep + r] = li[o_fstep + q]
                    lf[o_sent + r] = lf[o_fsent + q]
                rx[r] = True
                li[o_counts + K_DELIVERED * nr + r] += 1
                lf[o_arr + q * nr + r] = math.inf
            else:
                first = min(first, a)
        lf[o_first + q] = first
    while lo < n_sent and lf[o_first + lo] == math.inf:
        lo += 1
    li[o_cnt + C_LO] = lo
    same = True
    straight = li[ip + I_STRAIGHT] != 0
    h0 = li[o_hid]
    for r in range(nr):
        held_out[r] = li[o_hstep + r]
        age = t_s - lf[o_sent + r]
        age_out[r] = age
        fb = age > lf[L_FB_S]
        fb_out[r] = fb
        if straight:
            straight_out[r] = fb
        same = same and li[o_hid + r] == h0
    same_out[k] = same
