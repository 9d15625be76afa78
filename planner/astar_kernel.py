"""One batch of the sparse A* compiled with numba: tests, batch cut, closed set and successors in one call.

A line-by-line translation of the batch body of :func:`planner.sparse_astar.sparse_astar_numpy` (same stages,
cut, closed-set bins, arithmetic and node numbering), with the footprint test of :mod:`planner.footprint_kernel`
called per leg. The numpy body pays about a millisecond of interpreter and array overhead per batch; here a batch
costs its leg tests. The open list stays the numpy one in the caller, fed in the same order, so tied ranks pop in
the same order too; only last-bit differences of tan/asin/atan2 (libm here, numpy's SIMD loops there) could
flip a verdict that sits exactly on a bound (tested: same paths on the reference cases).
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
from numba import njit

from planner.footprint_kernel import leg_safe, leg_safe_trig, new_stack

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

_TWO_PI = 2.0 * math.pi
_EPS = 1e-9


@njit(cache=True)
def _npmod(a: float, b: float) -> float:
    """numpy's float remainder (sign of the divisor), bit for bit: fmod, then one correction."""
    m = np.fmod(a, b)
    if m != 0.0 and ((b < 0.0) != (m < 0.0)):
        m += b
    return m


@njit(cache=True)
def _key(
    px: float, py: float, pz: float, th: float, ps: float, geo: FloatArray, bits: IntArray
) -> int:  # fmt: skip
    """Packed closed-set bin of a state (sparse_astar_numpy's keys(), same rounding)."""
    qxyz, qang = geo[0], geo[1]
    ox, oz, by, ot, bz, bt, bp, n_psi = bits[0], bits[1], bits[2], bits[3], bits[4], bits[5], bits[6], bits[7]
    kx = np.int64(np.rint(px / qxyz)) + ox
    kz = np.int64(np.rint(pz / qxyz)) + oz
    ky = np.int64(np.rint(py / qxyz)) + (np.int64(1) << (by - 1))
    kt = np.int64(np.rint(th / qang)) + ot
    # np.mod(ps, 2 pi): for |ps| < 2 pi fmod returns ps itself, so only its sign correction is left
    if 0.0 <= ps < _TWO_PI:
        m = ps
    elif -_TWO_PI < ps < 0.0:
        m = ps + _TWO_PI
    else:
        m = _npmod(ps, _TWO_PI)
    kp = np.int64(np.rint(m / qang)) % n_psi
    return ((((kx << bz) | kz) << by | ky) << bt | kt) << bp | kp


_EMPTY = 0  # slots hold key + 1 (packed keys are >= 0, at most 62 bits), so a zeroed table is empty


@njit(cache=True, inline="always")
def _home(key: int, mask: int) -> np.int64:
    """Home slot of ``key`` in a table of mask + 1 slots (Fibonacci hashing)."""
    h = np.uint64(key) * np.uint64(0x9E3779B97F4A7C15)
    h ^= h >> np.uint64(31)
    return np.int64(h & np.uint64(mask))


@njit(cache=True, inline="always")
def _slot(htab: IntArray, key: int) -> int:
    """Slot of ``key`` in the open-addressing table, or of the empty slot where it belongs (linear probing)."""
    mask = htab.shape[0] - 1
    stored = key + 1
    i = _home(key, mask)
    while htab[i, 0] != stored and htab[i, 0] != _EMPTY:
        i = (i + 1) & mask
    return int(i)


def new_bin_table(capacity: int) -> IntArray:
    """Closed-set bins, packed key -> dense bin id: an open-addressing table of 2^k >= capacity slots (key + 1, id).

    A slot's key and id share a cache line. Zeroed, so pages the search never reaches are never touched.
    """
    n = 1 << max(4, int(capacity - 1).bit_length())
    return np.zeros((n, 2), dtype=np.int64)


@njit(cache=True)
def rehash(htab: IntArray, capacity: int) -> IntArray:
    """The table moved into ``capacity`` (a power of two) slots."""
    nt = np.zeros((capacity, 2), dtype=np.int64)
    for q in range(htab.shape[0]):
        if htab[q, 0] != _EMPTY:
            i = _slot(nt, htab[q, 0] - 1)
            nt[i, 0] = htab[q, 0]
            nt[i, 1] = htab[q, 1]
    return nt


@njit(cache=True)
def move_back_to_front(
    bi: IntArray, br: FloatArray, nb: int, t: float, fi: IntArray, fr: FloatArray, nf: int
) -> tuple[int, int]:
    """Open-list refill: back entries with rank <= t appended to the front, the rest compacted, orders kept.

    The front buffer must hold nf + nb entries. Returns the new (front, back) sizes.
    """
    k = 0
    for q in range(nb):
        if br[q] <= t:
            fi[nf] = bi[q]
            fr[nf] = br[q]
            nf += 1
        else:
            bi[k] = bi[q]
            br[k] = br[q]
            k += 1
    return nf, k


@njit(cache=True)
def insert_root(htab: IntArray, root: FloatArray, geo: FloatArray, bits: IntArray) -> None:
    """Give the root state's bin the id 0."""
    key = _key(root[0], root[1], root[2], root[3], root[4], geo, bits)
    i = _slot(htab, key)
    htab[i, 0] = key + 1
    htab[i, 1] = 0


@njit(cache=True)
def expand_batch(
    popped: IntArray,
    want: int,
    state: IntArray,
    best: FloatArray,
    tab: FloatArray,
    npar: IntArray,
    nbin: IntArray,
    stage: npt.NDArray[np.int8],
    leg: FloatArray,
    closed: npt.NDArray[np.bool_],
    htab: IntArray,
    goal: FloatArray,
    dth: FloatArray,
    dps: FloatArray,
    geo: FloatArray,
    bits: IntArray,
    hull1_x: FloatArray,
    hull1_y: FloatArray,
    z1: FloatArray,
    hull2_x: FloatArray,
    hull2_y: FloatArray,
    z2: FloatArray,
    r_safe: float,
    cyl_x: FloatArray,
    cyl_z: FloatArray,
    cyl_r: FloatArray,
    cyl_h: FloatArray,
    upper: FloatArray,
    off: IntArray,
    ni: IntArray,
    nj: IntArray,
    cell_m: FloatArray,
    lower0: FloatArray,
    x0_m: float,
    z0_m: float,
) -> tuple[int, IntArray, FloatArray, IntArray, FloatArray, IntArray, FloatArray, IntArray, FloatArray]:
    """Process one popped batch (in rank order, already filtered by the best goal's cost) in place.

    geo = (closed_xyz_m, closed_angle_rad, step_m, cost_c_m, theta_max_rad, y_max_m, dpsi_step_rad,
    dtheta_step_rad, goal_radius_m, x_lo, x_hi, z_lo, z_hi); bits = (ox, oz, by, ot, bz, bt, bp, n_psi_bins,
    psi values of the fan); leg (node, 9) = the node's leg as its test reads it, written with the node: start
    (the parent's x, y, z), theta, cos, sin, tan theta, cos, sin psi (one row: one cache miss per test);
    state = (n_nodes, expansions, max_expansions, leg tests, best node, n_bins, error node) and best = (have,
    cost, dist) are updated; z1, z2 = (z_min, z_max) of each formation. The caller provides room for
    want * fan children in the node arrays, for their bins in ``closed`` and in the bin table (htab; at
    most half full).
    Returns (n expanded, then ids and ranks to push, in this order: spilled tested nodes, F1-unsafe nodes re-queued
    at their F2 cost, nodes deferred at their F2 cost, new children); -1 expanded = expansion limit (state[6] is
    the node whose f-value the error reports).
    """
    l, c = geo[2], geo[3]  # noqa: E741
    theta_max, y_max, dpsi_step, dth_step, goal_radius = geo[4], geo[5], geo[6], geo[7], geo[8]
    xlo, xhi, zlo, zhi = geo[9], geo[10], geo[11], geo[12]
    g0, g1, g2 = goal[0], goal[1], goal[2]
    stack = new_stack(cell_m.size)
    n_fan = dth.size
    m = popped.size
    fl = np.zeros(m, dtype=np.int64)
    ck = np.empty(m, dtype=np.int64)
    V_OK1, V_EXP, V_VIS, V_REQ, V_DEF = 1, 2, 4, 8, 16
    n_tests = 0
    e_ids = np.empty(0, dtype=np.int64)
    e_rank = np.empty(0)

    # What the flags need of each popped node, gathered first: the nodes lie all over the node table and these
    # loads do not depend on each other, so their cache misses overlap instead of each one stalling a leg test.
    g_st = np.empty(m, dtype=np.int64)
    g_b2 = np.empty(m, dtype=np.int64)
    g_fc1 = np.empty(m, dtype=np.int64)
    g_cl = np.empty(m, dtype=np.int64)  # bit 0: F1 bin closed, bit 1: F2 bin closed, bit 2: own formation's closed
    g_leg = np.empty((m, 9))
    for k in range(m):
        i = popped[k]
        b2 = 2 * nbin[i]
        fc1 = np.int64(tab[i, 5]) - 1
        g_st[k] = stage[i]
        g_b2[k] = b2
        g_fc1[k] = fc1
        g_cl[k] = np.int64(closed[b2]) | (np.int64(closed[b2 + 1]) << 1) | (np.int64(closed[b2 + fc1]) << 2)
        for q in range(9):
            g_leg[k, q] = leg[i, q]

    # flags of the popped batch against the closed set as it stands before the batch
    for k in range(m):
        st = g_st[k]
        b2 = g_b2[k]
        c1 = (g_cl[k] & 1) != 0
        c2 = (g_cl[k] & 2) != 0
        s0 = st == 0
        s1m = st == 1
        s3 = st == 3
        need1 = (s0 and not c1) or (s3 and not c2)
        need2 = (s1m or s3) and not c2
        ok1 = False
        ok2 = False
        if need1:
            n_tests += 1
            ok1 = leg_safe_trig(
                g_leg[k, 0], g_leg[k, 1], g_leg[k, 2], g_leg[k, 3], g_leg[k, 4], g_leg[k, 5], g_leg[k, 6],
                g_leg[k, 7], g_leg[k, 8], l, hull1_x, hull1_y, z1[0], z1[1], r_safe, cyl_x, cyl_z, cyl_r, cyl_h,
                upper, off, ni, nj, cell_m, lower0, x0_m, z0_m, stack,
            )  # fmt: skip
        if need2:
            n_tests += 1
            ok2 = leg_safe_trig(
                g_leg[k, 0], g_leg[k, 1], g_leg[k, 2], g_leg[k, 3], g_leg[k, 4], g_leg[k, 5], g_leg[k, 6],
                g_leg[k, 7], g_leg[k, 8], l, hull2_x, hull2_y, z2[0], z2[1], r_safe, cyl_x, cyl_z, cyl_r, cyl_h,
                upper, off, ni, nj, cell_m, lower0, x0_m, z0_m, stack,
            )  # fmt: skip
        e1 = s0 and ok1 and not c1
        e2 = (s1m or s3) and ok2 and not ok1 and not c2
        fc1 = g_fc1[k]
        er = st == 2 and (g_cl[k] & 4) == 0
        f = 0
        if ok1:
            f |= V_OK1
        if e1 or e2 or er:
            f |= V_EXP
            ck[k] = b2 if e1 else (b2 + 1 if e2 else b2 + fc1)
        if (s0 and ok1) or s1m or (s3 and not ok1) or st == 2:
            f |= V_VIS
        if s0 and need1 and not ok1 and not c2:
            f |= V_REQ
        if s0 and c1 and not c2:
            f |= V_DEF
        fl[k] = f
    state[3] += n_tests

    # the batch cut: the want-th node the eagerly tested search would have had open at this rank
    total = 0
    for k in range(m):
        if fl[k] & V_VIS:
            total += 1
    cut = m
    if total > want:
        cum = 0
        for k in range(m):
            if fl[k] & V_VIS:
                cum += 1
                if cum == want:
                    cut = k + 1
                    break
    # several popped nodes in one bin: the first in rank order claims it. Every expandable node's bin was open
    # before the batch, so closing bins as they are claimed finds the later claims (on the expansion-limit error
    # the search ends, so the bins it closed do not matter)
    cand = np.empty(m, dtype=np.int64)
    n_c = 0
    for k in range(cut):
        if fl[k] & V_EXP and not closed[ck[k]]:
            closed[ck[k]] = True
            cand[n_c] = k
            n_c += 1
    expansions, max_exp = state[1], state[2]
    if n_c > 0:
        if expansions + n_c > max_exp:
            state[6] = popped[cand[max(0, max_exp - expansions)]]
            return -1, e_ids, e_rank, e_ids, e_rank, e_ids, e_rank, e_ids, e_rank
        state[1] = expansions + n_c
    # tested nodes after the cut go back at the same rank (stage 2)
    n_sp = 0
    for k in range(cut, m):
        if fl[k] & V_EXP:
            n_sp += 1
    sp_ids = np.empty(n_sp, dtype=np.int64)
    sp_rank = np.empty(n_sp)
    q = 0
    for k in range(cut, m):
        if fl[k] & V_EXP:
            i = popped[k]
            stage[i] = 2
            sp_ids[q] = i
            sp_rank[q] = tab[i, 8] - 1e-9 * tab[i, 6]
            q += 1
    # not F1-safe (stage 1) and F1 bin closed (stage 3): re-queued at their exact F2 cost
    outs = []
    for flag, st_new in ((V_REQ, 1), (V_DEF, 3)):
        n_r = 0
        for k in range(m):
            if fl[k] & flag:
                n_r += 1
        r_ids = np.empty(n_r, dtype=np.int64)
        r_rank = np.empty(n_r)
        q = 0
        for k in range(m):
            if fl[k] & flag:
                i = popped[k]
                p = npar[i]
                g2n = tab[p, 6] + l + (c if tab[p, 5] != 2.0 else 0.0)
                tab[i, 5] = 2.0
                tab[i, 6] = g2n
                tab[i, 8] = g2n + tab[i, 7] + c
                stage[i] = st_new
                r_ids[q] = i
                r_rank[q] = tab[i, 8] - 1e-9 * g2n
                q += 1
        outs.append((r_ids, r_rank))
    if n_c == 0:
        return 0, sp_ids, sp_rank, outs[0][0], outs[0][1], outs[1][0], outs[1][1], e_ids, e_rank

    n_nodes = state[0]
    n_bins = state[5]
    first = n_nodes
    ch_rank = np.empty(n_c * n_fan)
    # the fan is theta outer, psi inner (planner.sparse_astar._lattice): its angles' sines and cosines are taken
    # once per theta and once per psi value (the same sums th + dth[jf], ps + dps[jf], so the same values)
    n_ps = bits[8]
    n_th = n_fan // n_ps
    tv = np.empty(n_th)
    tc = np.empty(n_th)
    tsn = np.empty(n_th)
    ttn = np.empty(n_th)
    pv = np.empty(n_ps)
    pc = np.empty(n_ps)
    psn = np.empty(n_ps)
    ch_x = np.empty(n_fan)
    ch_y = np.empty(n_fan)
    ch_z = np.empty(n_fan)
    ch_key = np.empty(n_fan, dtype=np.int64)
    ch_home = np.empty(n_fan, dtype=np.int64)
    ch_pre = np.empty(n_fan, dtype=np.int64)
    for q in range(n_c):
        i = popped[cand[q]]
        stage[i] = 2
        px, py, pz, th, ps, fc, g = tab[i, 0], tab[i, 1], tab[i, 2], tab[i, 3], tab[i, 4], tab[i, 5], tab[i, 6]
        # goal test: a direct F1 leg within the turn and climb limits
        d0 = g0 - px
        d1 = g1 - py
        d2 = g2 - pz
        dist = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        if dist <= goal_radius + _EPS:
            dn = max(dist, 1e-12)
            th_g = math.asin(min(max(d1 / dn, -1.0), 1.0))
            ps_g = math.atan2(-d2, d0)
            dpsi_g = _npmod(ps_g - ps + math.pi, _TWO_PI) - math.pi
            ang_ok = (
                abs(dpsi_g) <= dpsi_step + _EPS and abs(th_g - th) <= dth_step + _EPS and abs(th_g) <= theta_max + _EPS
            ) or dist < 1e-6
            if ang_ok:
                state[3] += 1
                if leg_safe(
                    px, py, pz, th_g, ps_g, dist, hull1_x, hull1_y, z1[0], z1[1], r_safe,
                    cyl_x, cyl_z, cyl_r, cyl_h, upper, off, ni, nj, cell_m, lower0, x0_m, z0_m, stack,
                ):  # fmt: skip
                    cost = g + dist + (c if fc != 1.0 else 0.0)
                    if best[0] == 0.0 or cost < best[1]:
                        best[0] = 1.0
                        best[1] = cost
                        best[2] = dist
                        state[4] = i
        # fan of successors (R38), queued untested with their F1 cost
        gcs = g + l + (c if fc != 1.0 else 0.0)
        for it in range(n_th):
            v = th + dth[it * n_ps]
            tv[it] = v
            tc[it] = math.cos(v)
            tsn[it] = math.sin(v)
            ttn[it] = math.tan(v)
        for ip in range(n_ps):
            v = ps + dps[ip]
            pv[ip] = v
            pc[ip] = math.cos(v)
            psn[ip] = math.sin(v)
        # children's bins: keys and home slots first, so that the table's cache misses overlap (a key found in
        # its home slot is used from there; otherwise the probe reads the table again, inserted keys included)
        mask = htab.shape[0] - 1
        for jf in range(n_fan):
            it = jf // n_ps
            ip = jf - it * n_ps
            th_c = tv[it]
            lct = l * tc[it]
            cx = px + lct * pc[ip]
            cy = py + l * tsn[it]
            cz = pz - lct * psn[ip]
            ch_x[jf] = cx
            ch_y[jf] = cy
            ch_z[jf] = cz
            inside = cx >= xlo and cx <= xhi and cz >= zlo and cz <= zhi and cy <= y_max
            if not (abs(th_c) <= theta_max + _EPS and inside):
                ch_key[jf] = -1
                continue
            key = _key(cx, cy, cz, th_c, pv[ip], geo, bits)
            ch_key[jf] = key
            home = _home(key, mask)
            ch_home[jf] = home
            ch_pre[jf] = htab[home, 0]
        for jf in range(n_fan):
            key = ch_key[jf]
            if key < 0:
                continue
            it = jf // n_ps
            ip = jf - it * n_ps
            th_c = tv[it]
            ps_c = pv[ip]
            ct = tc[it]
            cx = ch_x[jf]
            cy = ch_y[jf]
            cz = ch_z[jf]
            if ch_pre[jf] == key + 1:
                slot = ch_home[jf]
            else:
                slot = _slot(htab, key)
            if htab[slot, 0] == _EMPTY:
                b = n_bins
                htab[slot, 0] = key + 1
                htab[slot, 1] = b
                n_bins += 1
            else:
                b = htab[slot, 1]
            if closed[2 * b] and closed[2 * b + 1]:
                continue
            e0 = cx - g0
            e1_ = cy - g1
            e2_ = cz - g2
            hk = math.sqrt(e0 * e0 + e1_ * e1_ + e2_ * e2_)
            fvs = gcs + hk
            j = n_nodes
            tab[j, 0] = cx
            tab[j, 1] = cy
            tab[j, 2] = cz
            tab[j, 3] = th_c
            tab[j, 4] = ps_c
            tab[j, 5] = 1.0
            tab[j, 6] = gcs
            tab[j, 7] = hk
            tab[j, 8] = fvs
            leg[j, 0] = px
            leg[j, 1] = py
            leg[j, 2] = pz
            leg[j, 3] = th_c
            leg[j, 4] = ct
            leg[j, 5] = tsn[it]
            leg[j, 6] = ttn[it]
            leg[j, 7] = pc[ip]
            leg[j, 8] = psn[ip]
            npar[j] = i
            nbin[j] = b
            stage[j] = 0
            ch_rank[j - first] = fvs - 1e-9 * gcs
            n_nodes += 1
    state[0] = n_nodes
    state[5] = n_bins
    ch_ids = np.arange(first, n_nodes)
    return n_c, sp_ids, sp_rank, outs[0][0], outs[0][1], outs[1][0], outs[1][1], ch_ids, ch_rank[: n_nodes - first]


# -- the whole search loop, compiled ---------------------------------------------------------------------------
# The open list is planner.sparse_astar._OpenList transcribed (same buffers, same push/split/refill order), so the
# search pops the same ids in the same order, selecting as planner.sparse_astar.stable_selection does (ties: the
# earlier front entry first, on every machine; np.argpartition's tie order depended on the CPU's SIMD selection).

#: run_search return codes
RUN_DONE, RUN_GROW, RUN_LIMIT = 0, 2, 3
#: olc fields: front size, back size (two more slots unused)
OL_NF, OL_NB = 0, 1


@njit(cache=True)
def _kth_value(x: FloatArray, k: int) -> float:
    """The k-th smallest (0-based) of ``x``, which it reorders (quickselect, Hoare partition; np.partition's value,
    written out because numba's np.partition takes seconds to compile).
    """
    lo = 0
    hi = x.size - 1
    while lo < hi:
        pivot = x[(lo + hi) >> 1]
        i = lo
        j = hi
        while i <= j:
            while x[i] < pivot:
                i += 1
            while x[j] > pivot:
                j -= 1
            if i <= j:
                t = x[i]
                x[i] = x[j]
                x[j] = t
                i += 1
                j -= 1
        if k <= j:
            hi = j
        elif k >= i:
            lo = i
        else:
            return x[k]
    return x[k]


@njit(cache=True)
def _stable_order(r: FloatArray) -> IntArray:
    """Indices that sort ``r`` ascending, ties in index order (bottom-up merge sort: np.argsort(kind="stable")'s
    result, written out because numba's mergesort takes seconds to compile).
    """
    n = r.size
    a = np.arange(n)
    b = np.empty(n, dtype=np.int64)
    width = 1
    while width < n:
        for lo in range(0, n, 2 * width):
            mid = min(lo + width, n)
            hi = min(lo + 2 * width, n)
            i = lo
            j = mid
            k = lo
            while i < mid and j < hi:
                if r[a[j]] < r[a[i]]:
                    b[k] = a[j]
                    j += 1
                else:
                    b[k] = a[i]
                    i += 1
                k += 1
            while i < mid:
                b[k] = a[i]
                i += 1
                k += 1
            while j < hi:
                b[k] = a[j]
                j += 1
                k += 1
        a, b = b, a
        width *= 2
    return a


@njit(cache=True)
def _split(
    olc: IntArray, olf: FloatArray, fi: IntArray, fr: FloatArray, bi: IntArray, br: FloatArray, keep: int
) -> None:  # fmt: skip
    """_OpenList._split of the whole front: front = ranks <= the keep-th smallest (order kept), back += the rest."""
    nf = olc[OL_NF]
    ids = fi[:nf].copy()
    rank = fr[:nf].copy()
    t = _kth_value(rank.copy(), keep)
    k = 0
    nb = olc[OL_NB]
    for q in range(nf):
        if rank[q] <= t:
            fi[k] = ids[q]
            fr[k] = rank[q]
            k += 1
    for q in range(nf):
        if not rank[q] <= t:
            bi[nb] = ids[q]
            br[nb] = rank[q]
            nb += 1
    olc[OL_NF] = k
    olc[OL_NB] = nb
    olf[0] = t


@njit(cache=True)
def _push(
    ids: IntArray, rank: FloatArray, olc: IntArray, olf: FloatArray, fi: IntArray, fr: FloatArray, bi: IntArray,
    br: FloatArray, front: int,
) -> None:  # fmt: skip
    """_OpenList.push: ranks <= thr to the front, the others to the back, each in push order; a front grown past
    8 ``front`` entries is split at its ``front``-th smallest rank.
    """
    thr = olf[0]
    n_lo = 0
    for q in range(rank.size):
        if rank[q] <= thr:
            n_lo += 1
    nf = olc[OL_NF]
    if n_lo == ids.size:
        for q in range(ids.size):
            fi[nf] = ids[q]
            fr[nf] = rank[q]
            nf += 1
        olc[OL_NF] = nf
        if nf > 8 * front:
            _split(olc, olf, fi, fr, bi, br, front)
        return
    nb = olc[OL_NB]
    for q in range(ids.size):
        if rank[q] <= thr:
            fi[nf] = ids[q]
            fr[nf] = rank[q]
            nf += 1
        else:
            bi[nb] = ids[q]
            br[nb] = rank[q]
            nb += 1
    olc[OL_NF] = nf
    olc[OL_NB] = nb


@njit(cache=True)
def _refill(
    n: int, olc: IntArray, olf: FloatArray, fi: IntArray, fr: FloatArray, bi: IntArray, br: FloatArray, front: int
) -> None:  # fmt: skip
    """_OpenList.pop's refill: the front followed by the back's entries up to the keep-th smallest of both."""
    nf, nb = olc[OL_NF], olc[OL_NB]
    keep = max(front, 2 * n)
    if nf + nb <= keep + 1:
        t = math.inf
    else:
        t = _kth_value(br[:nb].copy(), keep - nf)
    nf, nb = move_back_to_front(bi, br, nb, t, fi, fr, nf)
    olc[OL_NF] = nf
    olc[OL_NB] = nb
    olf[0] = t


@njit(cache=True)
def _stable_selection(fr: FloatArray, nf: int, n: int) -> IntArray:
    """planner.sparse_astar.stable_selection of fr[:nf]: the n smallest positions (ties: the earlier), then the
    rest, each ascending, in one array (the layout _take reads).
    """
    t = _kth_value(fr[:nf].copy(), n - 1)
    need = n
    for q in range(nf):
        if fr[q] < t:
            need -= 1
    part = np.empty(nf, dtype=np.int64)
    a, b = 0, n
    for q in range(nf):
        v = fr[q]
        if v < t or (v == t and need > 0):
            if v == t:
                need -= 1
            part[a] = q
            a += 1
        else:
            part[b] = q
            b += 1
    return part


@njit(cache=True)
def _take(part: IntArray, n: int, olc: IntArray, fi: IntArray, fr: FloatArray) -> IntArray:
    """_OpenList.pop after the selection ``part`` (:func:`_stable_selection`): the n smallest in rank order (stable
    among ties, in ``part``'s order); the rest stays in the front in ``part``'s order.
    """
    nf = olc[OL_NF]
    tr = np.empty(n)
    for q in range(n):
        tr[q] = fr[part[q]]
    order = _stable_order(tr)
    out = np.empty(n, dtype=np.int64)
    for q in range(n):
        out[q] = fi[part[order[q]]]
    m = nf - n
    ri = np.empty(m, dtype=np.int64)
    rr = np.empty(m)
    for q in range(m):
        ri[q] = fi[part[n + q]]
        rr[q] = fr[part[n + q]]
    for q in range(m):
        fi[q] = ri[q]
        fr[q] = rr[q]
    olc[OL_NF] = m
    return out


@njit(cache=True)
def _take_all(olc: IntArray, fi: IntArray, fr: FloatArray) -> IntArray:
    """_OpenList.pop of the whole front (no more than asked for): every entry in rank order, stable among ties."""
    nf = olc[OL_NF]
    order = _stable_order(fr[:nf])
    out = np.empty(nf, dtype=np.int64)
    for q in range(nf):
        out[q] = fi[order[q]]
    olc[OL_NF] = 0
    return out


@njit(cache=True)
def run_search(
    olc: IntArray,
    olf: FloatArray,
    fi: IntArray,
    fr: FloatArray,
    bi: IntArray,
    br: FloatArray,
    ctl: IntArray,
    state: IntArray,
    best: FloatArray,
    tab: FloatArray,
    npar: IntArray,
    nbin: IntArray,
    stage: npt.NDArray[np.int8],
    leg: FloatArray,
    closed: npt.NDArray[np.bool_],
    htab: IntArray,
    goal: FloatArray,
    dth: FloatArray,
    dps: FloatArray,
    geo: FloatArray,
    bits: IntArray,
    hull1_x: FloatArray,
    hull1_y: FloatArray,
    z1: FloatArray,
    hull2_x: FloatArray,
    hull2_y: FloatArray,
    z2: FloatArray,
    r_safe: float,
    cyl_x: FloatArray,
    cyl_z: FloatArray,
    cyl_r: FloatArray,
    cyl_h: FloatArray,
    upper: FloatArray,
    off: IntArray,
    ni: IntArray,
    nj: IntArray,
    cell_m: FloatArray,
    lower0: FloatArray,
    x0_m: float,
    z0_m: float,
) -> int:
    """The loop of planner.sparse_astar.sparse_astar: pop, filter by the best goal, expand_batch, push; repeated.

    ctl = (batch size, pop factor, front size of the open list). Returns RUN_DONE (open list exhausted or no open
    node beats the best goal), RUN_LIMIT (expansion limit, state[6] set) or RUN_GROW (the caller must enlarge the
    arrays named by the room checks below, then call again).
    """
    batch_n, pop_factor, front = ctl[0], ctl[1], ctl[2]
    n_fan = dth.size
    eps = 1e-9
    while True:
        want = min(batch_n, max(1, state[1]))
        n = pop_factor * want
        room = want * n_fan
        size = olc[OL_NF] + olc[OL_NB]
        if (
            state[0] + room > tab.shape[0]
            or 2 * (state[5] + room) > closed.size
            or 2 * (state[5] + room) > htab.shape[0]
            or size + n + room > fi.size
        ):
            return RUN_GROW
        if olc[OL_NF] < n and olc[OL_NB] > 0:
            _refill(n, olc, olf, fi, fr, bi, br, front)
        nf = olc[OL_NF]
        if n < nf:
            popped = _take(_stable_selection(fr, nf, n), n, olc, fi, fr)
        else:
            popped = _take_all(olc, fi, fr)
        if popped.size == 0:
            return RUN_DONE
        if best[0] != 0.0:
            keep = 0
            for q in range(popped.size):
                if tab[popped[q], 8] < best[1] - eps:
                    popped[keep] = popped[q]
                    keep += 1
            if keep == 0:
                return RUN_DONE
            popped = popped[:keep].copy()
        out = expand_batch(
            popped, want, state, best, tab, npar, nbin, stage, leg, closed, htab, goal, dth, dps, geo, bits,
            hull1_x, hull1_y, z1, hull2_x, hull2_y, z2, r_safe, cyl_x, cyl_z, cyl_r, cyl_h, upper, off, ni, nj,
            cell_m, lower0, x0_m, z0_m,
        )  # fmt: skip
        if out[0] < 0:
            return RUN_LIMIT
        # spilled, re-queued, deferred, children: the numpy loop's push order
        if out[1].size:
            _push(out[1], out[2], olc, olf, fi, fr, bi, br, front)
        if out[3].size:
            _push(out[3], out[4], olc, olf, fi, fr, bi, br, front)
        if out[5].size:
            _push(out[5], out[6], olc, olf, fi, fr, bi, br, front)
        if out[7].size:
            _push(out[7], out[8], olc, olf, fi, fr, bi, br, front)
