"""Sparse A* over continuous 3-D leader states with per-leg formation judgement (reconstruction section 7).

Nodes are leader poses (p, theta, psi) with the formation f in force on the leg that reached them. Successors
are a fan of fixed-length legs (R38); each leg is flown in Formation 1 when its footprint is F1-safe, else in
Formation 2 when F2-safe, else pruned. Cost g + h with g += l + c [f changes] (R39) and
h = |p - goal| + c [f = 2] (R40): admissible, so the result is optimal on the lattice up to the closed-set
discretisation. The search ends when the goal is reachable safely from the popped node by one direct F1 leg.
Legs are tested lazily, when their node is popped (its F1 cost bounds its f-value from below in either formation),
so legs of nodes that are never popped are never tested.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from planner.footprint import FootprintChecker, FormationShape

FloatArray = npt.NDArray[np.float64]

REASONS = frozenset(
    {"start_in_terrain", "goal_in_terrain", "start_out_of_bounds", "goal_out_of_bounds", "blocked", "expansion_limit"}
)

#: nodes popped per batch relative to expansion_batch: with lazy leg evaluation most popped legs turn out unsafe
#: (or in a closed bin) and are not expanded, and a footprint call pays off from about 1000 legs
_POP_FACTOR = 8
_LEADER_ONLY = FormationShape(np.zeros((1, 3)))
#: nodes the compiled search reserves room for up front (the default map's c = 400 search makes 34 000, the 20 km
#: benchmark map's about 300 000); beyond, the arrays grow 4x at a time. Each node array stays under glibc's 32 MB
#: mmap ceiling (node table and leg rows 9.4 MB each), so a process's later searches reuse freed heap memory
#: instead of faulting in (and zeroing) fresh pages: at 2^19 nodes the default search paid 200-500 page faults
_PREALLOC_NODES = 1 << 17
#: initial slots of the closed-set bin table, grown 4x by rehashing (a compact table keeps the probes in cache)
_BIN_SLOTS = 1 << 16


class PlanningError(Exception):
    """No path: ``reason`` is one of :data:`REASONS`; ``str(err)`` is a one-line cause and fix."""

    def __init__(self, reason: str, message: str) -> None:
        if reason not in REASONS:
            raise ValueError(f"unknown planning failure reason {reason!r}")
        super().__init__(message)
        self.reason = reason


@dataclass(frozen=True, slots=True)
class SearchParams:
    """Resolved search parameters, SI units and radians (see planner.plan.PlannerConfig for meanings)."""

    step_m: float
    dpsi_step_rad: float
    dtheta_step_rad: float
    theta_max_rad: float
    y_max_m: float
    m_theta: int
    m_psi: int
    cost_c_m: float
    max_expansions: int
    goal_radius_m: float
    closed_xyz_m: float
    closed_angle_rad: float
    x_range_m: tuple[float, float]
    z_range_m: tuple[float, float]
    expansion_batch: int = 128

    def __post_init__(self) -> None:
        for name in ("step_m", "goal_radius_m", "closed_xyz_m", "closed_angle_rad"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"search {name}={v} must be finite and > 0")
        if self.m_theta < 0 or self.m_psi < 0:
            raise ValueError(f"m_theta={self.m_theta} and m_psi={self.m_psi} must be >= 0")
        if self.cost_c_m < 0:
            raise ValueError(f"cost_c_m={self.cost_c_m} must be >= 0 (a switch cannot pay)")
        if self.max_expansions < 1:
            raise ValueError(f"max_expansions={self.max_expansions} must be >= 1")


@dataclass(frozen=True, slots=True)
class SearchResult:
    """Sparse A* output.

    waypoints_m (k+1, 3); theta_rad, psi_rad, length_m, raw_formation (k,) per leg (raw = the search's choice,
    before the transition rule); expansions = closed nodes; cost = g of the goal (length + c per switch).
    """

    waypoints_m: FloatArray
    theta_rad: FloatArray
    psi_rad: FloatArray
    length_m: FloatArray
    raw_formation: npt.NDArray[np.int_]
    expansions: int
    cost: float
    footprint_tests: int


def _kth_smallest(rank: FloatArray, k: int) -> float:
    """The k-th smallest (0-based) value of ``rank`` (size > k): np.partition's value, found on a sampled prefilter.

    Exact: a sample bounds a candidate threshold c; when at least k + 1 values are <= c, the k-th smallest of those
    is the k-th smallest of all (else c is raised). Costs one pass over ``rank`` instead of a full selection.
    """
    n = rank.size
    stride = max(1, n // (8 * (k + 1)))
    if stride < 4:
        return float(np.partition(rank, k)[k])
    sample = rank[::stride]
    j = min(sample.size - 1, 2 * ((k + 1) // stride) + 16)
    while True:
        c = float(np.partition(sample, j)[j]) if j < sample.size - 1 else math.inf
        sub = rank[rank <= c]
        if sub.size > k:
            return float(np.partition(sub, k)[k])
        j = min(sample.size - 1, 2 * j)


def stable_selection(rank: FloatArray, n: int) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.int64]]:
    """Positions of the n smallest ``rank`` values (ties: the earlier position) and of the rest, each ascending.

    The selection the open list pops by: machine-independent (np.argpartition's order among equal values depends
    on the CPU's SIMD selection, so equal-cost paths differed between machines). 0 < n < rank.size.
    """
    t = float(np.partition(rank, n - 1)[n - 1])  # the n-th smallest value: the same on every machine
    sel = rank < t
    ties = np.flatnonzero(rank == t)
    sel[ties[: n - int(np.count_nonzero(sel))]] = True
    return np.flatnonzero(sel), np.flatnonzero(~sel)


class _OpenList:
    """Open list of node ids by rank, popped in batches of the smallest ranks (two-level, amortised O(batch)).

    ``front`` holds ranks <= ``thr``, ``back`` ranks > ``thr``, so the smallest n ranks of the front are the
    smallest n of the whole list while the front has >= n entries. The front is refilled from the back when it
    runs short and trimmed back when it grows large, so a pop never scans the whole list. Both are growable
    buffers (appends amortised O(k)); the back is one buffer in push order (the chunks concatenated). Pops use
    :func:`stable_selection` on the front as it stands: among tied ranks the earlier entry pops first, on every
    machine (numpy's argpartition orders ties by its SIMD selection, which differs between CPUs).
    """

    FRONT = 4096

    def __init__(self) -> None:
        self._fi = np.empty(1024, dtype=np.int64)
        self._fr = np.empty(1024)
        self._nf = 0
        self._bi = np.empty(1024, dtype=np.int64)
        self._br = np.empty(1024)
        self._nb = 0
        self.thr = math.inf

    @property
    def size(self) -> int:
        """Number of queued ids."""
        return self._nf + self._nb

    def _append_front(self, ids: npt.NDArray[np.int64], rank: FloatArray, room: int = 0) -> None:
        """Append to the front, with space for ``room`` more entries after them."""
        n = self._nf + ids.size
        if n + room > self._fi.size:
            cap = max(2 * self._fi.size, n + room)
            self._fi = np.concatenate([self._fi[: self._nf], np.empty(cap - self._nf, dtype=np.int64)])
            self._fr = np.concatenate([self._fr[: self._nf], np.empty(cap - self._nf)])
        self._fi[self._nf : n] = ids
        self._fr[self._nf : n] = rank
        self._nf = n

    def _append_back(self, ids: npt.NDArray[np.int64], rank: FloatArray) -> None:
        n = self._nb + ids.size
        if n > self._bi.size:
            cap = max(2 * self._bi.size, n)
            self._bi = np.concatenate([self._bi[: self._nb], np.empty(cap - self._nb, dtype=np.int64)])
            self._br = np.concatenate([self._br[: self._nb], np.empty(cap - self._nb)])
        self._bi[self._nb : n] = ids
        self._br[self._nb : n] = rank
        self._nb = n

    def push(self, ids: npt.NDArray[np.int64], rank: FloatArray) -> None:
        lo = rank <= self.thr
        n_lo = int(np.count_nonzero(lo))
        if n_lo == ids.size:
            self._append_front(ids, rank)
            if self._nf > 8 * self.FRONT:
                self._split(self._fi[: self._nf].copy(), self._fr[: self._nf].copy(), self.FRONT)
            return
        hi = ~lo
        self._append_back(ids[hi], rank[hi])
        if n_lo:
            self._append_front(ids[lo], rank[lo])

    def _split(self, ids: npt.NDArray[np.int64], rank: FloatArray, keep: int) -> None:
        """Front = entries with rank <= the keep-th smallest of (ids, rank) in their order, back += the rest."""
        t = _kth_smallest(rank, keep)
        lo = rank <= t
        self._nf = 0
        self._append_front(ids[lo], rank[lo])
        hi = ~lo
        if hi.any():
            self._append_back(ids[hi], rank[hi])
        self.thr = t

    def pop(self, n: int) -> npt.NDArray[np.int64]:
        """Remove and return the n smallest-rank ids (fewer if the list is shorter), in rank order."""
        if self._nf < n and self._nb:
            # every front rank is <= thr < every back rank, so the keep-th smallest of (front, back) is the
            # (keep - front size)-th of the back, and the new front is the front followed by the back's entries
            # up to it (the order a concatenation and a mask would give)
            from planner.astar_kernel import move_back_to_front

            keep = max(self.FRONT, 2 * n)
            self._append_front(self._bi[:0], self._br[:0], room=self._nb)
            if self._nf + self._nb <= keep + 1:
                t = math.inf
            else:
                t = _kth_smallest(self._br[: self._nb], keep - self._nf)
            self._nf, self._nb = move_back_to_front(self._bi, self._br, self._nb, t, self._fi, self._fr, self._nf)
            self.thr = t
        fi, fr = self._fi[: self._nf], self._fr[: self._nf]
        if n < fr.size:
            take, rest = stable_selection(fr, n)
            take = take[np.argsort(fr[take], kind="stable")]
            out = fi[take]
            ri, rr = fi[rest], fr[rest]
            self._nf = rest.size
            self._fi[: self._nf] = ri
            self._fr[: self._nf] = rr
            return out
        order = np.argsort(fr, kind="stable")
        out = fi[order]
        self._nf = 0
        return out


def _fmt(p: FloatArray) -> str:
    return "(" + ", ".join(f"{v:.1f}" for v in p) + ")"


def check_endpoints(
    checker: FootprintChecker, start_m: FloatArray, goal_m: FloatArray, prm: SearchParams, psi0_rad: float
) -> None:
    """Raise PlanningError when the start or goal is outside the box/ceiling or within R_safe of the terrain."""
    pts = np.vstack([start_m, goal_m])
    clear = checker.safe(_LEADER_ONLY, pts, np.zeros(2), np.full(2, psi0_rad), 0.0)  # one call for both
    for q, (name, p) in enumerate((("start", start_m), ("goal", goal_m))):
        x_ok = prm.x_range_m[0] <= p[0] <= prm.x_range_m[1]
        z_ok = prm.z_range_m[0] <= p[2] <= prm.z_range_m[1]
        if not (x_ok and z_ok and p[1] <= prm.y_max_m):
            raise PlanningError(
                f"{name}_out_of_bounds",
                f"{name} {_fmt(p)} m is outside the map box x {prm.x_range_m}, z {prm.z_range_m}, "
                f"y <= y_max_m={prm.y_max_m:g} m; move it inside or raise y_max_m",
            )
        if not clear[q]:
            clr = float(checker.terrain.clearance_m(p))
            raise PlanningError(
                f"{name}_in_terrain",
                f"{name} {_fmt(p)} m is within the safety distance {checker.safety_distance_m:g} m of the terrain "
                f"(height above ground {clr:.1f} m, obstacles within {checker.safety_distance_m:g} m horizontally "
                f"count); raise its y or move it clear of the obstacle",
            )


@dataclass(frozen=True, slots=True)
class _Lattice:
    """The fan of leg angle changes (R38) and the packed closed-set key layout of one search."""

    dth: FloatArray
    dps: FloatArray
    ox: int
    oz: int
    by: int
    ot: int
    bz: int
    bt: int
    bp: int
    n_psi_bins: int


def _lattice(prm: SearchParams) -> _Lattice:
    """Fan offsets (theta outer, psi inner) and key field widths from the map box and the angle limits."""
    di, dj = np.meshgrid(np.arange(-prm.m_theta, prm.m_theta + 1), np.arange(-prm.m_psi, prm.m_psi + 1), indexing="ij")
    dth = di.ravel() * (prm.dtheta_step_rad / max(prm.m_theta, 1))
    dps = dj.ravel() * (prm.dpsi_step_rad / max(prm.m_psi, 1))
    if prm.m_theta == 0:
        dth = dth * 0.0
    if prm.m_psi == 0:
        dps = dps * 0.0
    qxyz, qang = prm.closed_xyz_m, prm.closed_angle_rad
    n_psi_bins = max(1, int(round(2.0 * math.pi / qang)))
    xlo, xhi = prm.x_range_m
    zlo, zhi = prm.z_range_m

    def _bits(n: int) -> int:
        return max(1, int(n).bit_length())

    ox = 1 - math.floor(xlo / qxyz)
    oz = 1 - math.floor(zlo / qxyz)
    bx = _bits(math.ceil(xhi / qxyz) + ox + 1)
    bz = _bits(math.ceil(zhi / qxyz) + oz + 1)
    by = 24  # heights within +-2^23 bins
    ot = math.ceil(prm.theta_max_rad / qang) + 1
    bt = _bits(2 * ot + 1)
    bp = _bits(n_psi_bins)
    if bx + bz + by + bt + bp + 1 > 62:
        raise ValueError(
            f"closed_xyz_m={qxyz:g} / closed_angle_rad={qang:g} are too fine for this map box; coarsen them"
        )
    return _Lattice(np.ascontiguousarray(dth, dtype=np.float64), np.ascontiguousarray(dps, dtype=np.float64),
                    ox, oz, by, ot, bz, bt, bp, n_psi_bins)  # fmt: skip


def _result(
    tab: FloatArray,
    npar: npt.NDArray[np.int64],
    goal: FloatArray,
    best: tuple[float, int, float],
    expansions: int,
    n_tests: int,
) -> SearchResult:
    """Backtrack the best goal node (cost, node, length of its direct leg to the goal) into a SearchResult."""
    cost, i, dist_g = best
    idx = []
    while i >= 0:
        idx.append(i)
        i = int(npar[i])
    idx = idx[::-1]
    reach = dist_g >= 1e-6
    wps = np.array([tab[j, 0:3].tolist() for j in idx] + ([list(goal)] if reach else []))
    forms = [int(tab[j, 5]) for j in idx[1:]] + ([1] if reach else [])
    seg = np.diff(wps, axis=0)
    lens = np.linalg.norm(seg, axis=1)
    ths = np.arcsin(np.clip(seg[:, 1] / np.maximum(lens, 1e-12), -1, 1))
    d = goal[None, :] - tab[idx[-1], 0:3][None, :]
    ps_g = np.arctan2(-d[:, 2], d[:, 0])  # the goal leg's heading, as the goal test computed it
    pss = np.array([tab[j, 4] for j in idx[1:]] + ([float(ps_g[0])] if reach else []))
    return SearchResult(wps, ths, pss, lens, np.array(forms, dtype=int), expansions, cost, n_tests)


def _expansion_limit(prm: SearchParams, f_value: float) -> PlanningError:
    return PlanningError(
        "expansion_limit",
        f"no path within max_expansions={prm.max_expansions} (best f {f_value:.0f} m); "
        f"raise max_expansions, coarsen closed_xyz_m/closed_angle_rad or reduce m_psi",
    )


def _blocked(prm: SearchParams, expansions: int) -> PlanningError:
    return PlanningError(
        "blocked",
        f"no safe path after {expansions} expansions: every leg fan is blocked by terrain, the map box or the "
        f"ceiling y_max_m={prm.y_max_m:g} m; raise y_max_m, allow larger turns (dpsi_step_max_rad/"
        f"dtheta_step_max_rad, capped by the overload limits) or move start/goal",
    )


#: whether this process has loaded the compiled search (numba loads it from its cache, or compiles it, on first use)
_KERNELS = {"loaded": False}


def load_search_kernels(
    checker: FootprintChecker, shapes: dict[int, FormationShape], start_m: npt.ArrayLike, theta0_rad: float,
    psi0_rad: float, prm: SearchParams,
) -> float:
    """Load the compiled search once per process, before a timed search: the wall time it took [s] (0 later).

    Loading ~0.5 s of kernels from numba's cache (a minute compiling them after an install) used to be counted as
    the first plan's planning time. It flies a search to a goal 1 m from the start on the same map and settings
    (the same compiled signatures); a failure there is the real search's to report, so it is ignored.
    """
    if _KERNELS["loaded"] or checker.refine_levels != 1:
        return 0.0
    import time

    t0 = time.perf_counter()
    start = np.asarray(start_m, dtype=float)
    try:
        sparse_astar(checker, shapes, start, start + np.array([1.0, 0.0, 0.0]), theta0_rad, psi0_rad, prm)
    except PlanningError:
        pass
    _KERNELS["loaded"] = True
    return time.perf_counter() - t0


def sparse_astar(
    checker: FootprintChecker,
    shapes: dict[int, FormationShape],
    start_m: npt.ArrayLike,
    goal_m: npt.ArrayLike,
    theta0_rad: float,
    psi0_rad: float,
    prm: SearchParams,
) -> SearchResult:
    """Plan leader legs from start to goal (pseudo-code of reconstruction section 7), compiled.

    The loop of :func:`sparse_astar_numpy` with each batch processed by :func:`planner.astar_kernel.expand_batch`
    (same batches, lazy tests, bins and open list; tested for the same paths and counts).

    Parameters
    ----------
    checker : footprint test (R37) over the map.
    shapes : {1: Formation 1, 2: Formation 2} slot shapes.
    start_m, goal_m : (3,) paper-frame positions [m].
    theta0_rad, psi0_rad : initial flight-path angle and heading of the root.
    prm : search parameters.

    Raises
    ------
    PlanningError : with reason start/goal_in_terrain, start/goal_out_of_bounds, blocked or expansion_limit.
    """
    if checker.refine_levels != 1:  # the compiled footprint test refines one level at a time
        return sparse_astar_numpy(checker, shapes, start_m, goal_m, theta0_rad, psi0_rad, prm)
    from planner.astar_kernel import (  # numba: loaded on first use
        RUN_GROW,
        RUN_LIMIT,
        insert_root,
        new_bin_table,
        rehash,
        run_search,
    )  # fmt: skip

    start = np.asarray(start_m, dtype=float)
    goal = np.ascontiguousarray(np.asarray(goal_m, dtype=float))
    check_endpoints(checker, start, goal, prm, psi0_rad)
    lat = _lattice(prm)
    h0 = float(np.linalg.norm(goal - start))
    root = np.array([start[0], start[1], start[2], theta0_rad, psi0_rad, 1.0, 0.0, h0, h0])
    geo = np.array(
        [
            prm.closed_xyz_m, prm.closed_angle_rad, prm.step_m, prm.cost_c_m, prm.theta_max_rad, prm.y_max_m,
            prm.dpsi_step_rad, prm.dtheta_step_rad, prm.goal_radius_m, prm.x_range_m[0], prm.x_range_m[1],
            prm.z_range_m[0], prm.z_range_m[1],
        ]
    )  # fmt: skip
    n_fan_psi = 2 * prm.m_psi + 1
    bits = np.array(
        [lat.ox, lat.oz, lat.by, lat.ot, lat.bz, lat.bt, lat.bp, lat.n_psi_bins, n_fan_psi], dtype=np.int64
    )
    h1x, h1y, z1lo, z1hi, r_safe = checker.shape_args(shapes[1])
    h2x, h2y, z2lo, z2hi, _ = checker.shape_args(shapes[2])
    fixed: tuple[Any, ...] = (
        goal, lat.dth, lat.dps, geo, bits, h1x, h1y, np.array([z1lo, z1hi]), h2x, h2y, np.array([z2lo, z2hi]),
        r_safe, *checker.map_args(),
    )  # fmt: skip
    n_fan = lat.dth.size
    # Room for every node the expansion limit allows, up to _PREALLOC_NODES: empty and zeroed arrays are only
    # reserved address space until the search writes to them, so a small search pays little for it.
    cap = max(16384, min(_PREALLOC_NODES, prm.max_expansions * n_fan + 1))
    tab = np.empty((cap, 9))
    tab[0] = root
    npar = np.empty(cap, dtype=np.int64)
    npar[0] = -1
    nbin = np.empty(cap, dtype=np.int64)  # dense closed-set bin id of the node
    nbin[0] = 0
    stage = np.empty(cap, dtype=np.int8)
    stage[0] = 2
    leg = np.empty((cap, 9))  # the node's leg as its test reads it (astar_kernel.expand_batch; the root has none)
    closed = np.zeros(2 * cap, dtype=bool)  # closed[2 bin + f - 1]
    htab = new_bin_table(_BIN_SLOTS)
    insert_root(htab, root, geo, bits)
    # n_nodes, expansions, max_expansions, leg tests, best node, n_bins, error node
    state = np.array([1, 0, prm.max_expansions, 0, -1, 1, -1], dtype=np.int64)
    best = np.zeros(3)  # have, cost, length of the direct goal leg
    # the open list (_OpenList's buffers): front ids/ranks, back ids/ranks, sizes and pending pop, threshold
    ol_cap = 2 * cap  # entries ever queued: nodes plus their re-queues
    fi, fr = np.empty(ol_cap, dtype=np.int64), np.empty(ol_cap)
    bi, br = np.empty(ol_cap, dtype=np.int64), np.empty(ol_cap)
    fi[0], fr[0] = 0, h0
    olc = np.array([1, 0, 0, 0], dtype=np.int64)
    olf = np.array([math.inf])
    ctl = np.array([max(1, int(prm.expansion_batch)), _POP_FACTOR, _OpenList.FRONT], dtype=np.int64)
    while True:
        code = run_search(
            olc, olf, fi, fr, bi, br, ctl, state, best, tab, npar, nbin, stage, leg, closed, htab, *fixed,
        )
        if code == RUN_GROW:
            want = min(int(ctl[0]), max(1, int(state[1])))
            room = want * n_fan
            while state[0] + room > tab.shape[0]:
                grow = 3 * tab.shape[0]
                tab = np.concatenate([tab, np.empty((grow, 9))])
                npar = np.concatenate([npar, np.empty(grow, dtype=np.int64)])
                nbin = np.concatenate([nbin, np.empty(grow, dtype=np.int64)])
                stage = np.concatenate([stage, np.empty(grow, dtype=np.int8)])
                leg = np.concatenate([leg, np.empty((grow, 9))])
            while 2 * (state[5] + room) > closed.size:
                closed = np.concatenate([closed, np.zeros(3 * closed.size, dtype=bool)])
            while 2 * (state[5] + room) > htab.shape[0]:
                htab = rehash(htab, 4 * htab.shape[0])
            while olc[0] + olc[1] + _POP_FACTOR * want + room > fi.size:
                more = 3 * fi.size
                fi, fr = np.concatenate([fi, np.empty(more, dtype=np.int64)]), np.concatenate([fr, np.empty(more)])
                bi, br = np.concatenate([bi, np.empty(more, dtype=np.int64)]), np.concatenate([br, np.empty(more)])
        elif code == RUN_LIMIT:
            raise _expansion_limit(prm, float(tab[state[6], 8]))
        else:
            break
    checker.n_tests += int(state[3])
    if not best[0]:
        raise _blocked(prm, int(state[1]))
    return _result(tab, npar, goal, (float(best[1]), int(state[4]), float(best[2])), int(state[1]), int(state[3]))


def sparse_astar_numpy(
    checker: FootprintChecker,
    shapes: dict[int, FormationShape],
    start_m: npt.ArrayLike,
    goal_m: npt.ArrayLike,
    theta0_rad: float,
    psi0_rad: float,
    prm: SearchParams,
) -> SearchResult:
    """:func:`sparse_astar` in numpy, batch by batch (the reference the compiled search is tested against).

    Same parameters, result and errors as :func:`sparse_astar`; footprint tests through ``checker.safe_numpy``.
    """
    start = np.asarray(start_m, dtype=float)
    goal = np.asarray(goal_m, dtype=float)
    check_endpoints(checker, start, goal, prm, psi0_rad)
    l, c = prm.step_m, prm.cost_c_m  # noqa: E741
    s1, s2 = shapes[1], shapes[2]
    tests0 = checker.n_tests
    lat = _lattice(prm)
    dth, dps = lat.dth, lat.dps
    qxyz, qang = prm.closed_xyz_m, prm.closed_angle_rad
    n_psi_bins = lat.n_psi_bins
    xlo, xhi = prm.x_range_m
    zlo, zhi = prm.z_range_m
    ox, oz, by, ot, bz, bt, bp = lat.ox, lat.oz, lat.by, lat.ot, lat.bz, lat.bt, lat.bp

    def keys(px: FloatArray, py: FloatArray, pz: FloatArray, th: FloatArray, ps: FloatArray) -> npt.NDArray[np.int64]:
        kx = np.rint(px / qxyz).astype(np.int64) + ox
        kz = np.rint(pz / qxyz).astype(np.int64) + oz
        ky = np.rint(py / qxyz).astype(np.int64) + (1 << (by - 1))
        kt = np.rint(th / qang).astype(np.int64) + ot
        kp = np.rint(np.mod(ps, 2.0 * math.pi) / qang).astype(np.int64) % n_psi_bins
        return ((((kx << bz) | kz) << by | ky) << bt | kt) << bp | kp

    # Node table, columns: x, y, z, theta, psi, f (formation), g, h, f-value. Lazy leg evaluation: a successor is
    # queued UNTESTED with its Formation 1 cost (stage 0), a lower bound of its f-value in either formation
    # (f2 - f1 = 2 c [parent in F1] >= 0), and its leg is tested for F1 only when it is popped, for a whole batch
    # at once (one vectorised footprint call). An F1-unsafe leg is re-queued with its exact F2 cost (stage 1) and
    # tested for F2 when popped again; only tested legs (stage 2) are expanded. Legs whose node is never popped
    # (f above the optimum) are never tested. Closed-set bins get dense ids (dict from the packed key) so that the
    # closed flags of (bin, formation) are a numpy array and a popped batch is processed without Python loops.
    cap = 16384
    tab = np.empty((cap, 9))
    h0 = float(np.linalg.norm(goal - start))
    tab[0] = (start[0], start[1], start[2], theta0_rad, psi0_rad, 1.0, 0.0, h0, h0)
    n_nodes = 1
    npar = np.full(cap, -1, dtype=np.int64)
    nbin = np.empty(cap, dtype=np.int64)  # dense closed-set bin id of the node
    stage = np.zeros(cap, dtype=np.int8)
    stage[0] = 2
    bin_of: dict[int, int] = {}
    k0 = int(keys(start[0:1], start[1:2], start[2:3], np.array([float(theta0_rad)]), np.array([float(psi0_rad)]))[0])
    nbin[0] = bin_of.setdefault(k0, 0)
    n_ids = 1
    closed = np.zeros(2 * cap, dtype=bool)  # closed[2 bin + f - 1]
    # rank = f-value, ties prefer the deeper node (larger g)
    queue = _OpenList()
    queue.push(np.array([0], dtype=np.int64), np.array([h0]))
    expansions = 0
    eps = 1e-9

    best: tuple[float, int, float, float] | None = None  # (cost, node, dist, psi of the goal leg)
    batch_n = max(1, int(prm.expansion_batch))
    while True:
        # The batch grows with the search: small searches stay plain A*, large ones amortise the numpy overhead.
        # Exactness: the loop stops only when no open node's (lower-bound) f-value beats the best goal found.
        # Legs are tested for _POP_FACTOR times as many popped nodes as are expanded: tested nodes beyond the
        # expansion batch go back to the queue (stage 2, same rank), so the expansion order is that of the
        # one-vectorised-test-per-batch search while a footprint call still covers about 1000 legs.
        want = min(batch_n, max(1, expansions))
        popped = queue.pop(_POP_FACTOR * want)
        if popped.size == 0:
            break
        if best is not None:
            popped = popped[tab[popped, 8] < best[0] - eps]
            if popped.size == 0:
                break
        st = stage[popped]
        b2 = 2 * nbin[popped]
        c1 = closed[b2]
        c2 = closed[b2 + 1]
        s0, s1m, s3 = st == 0, st == 1, st == 3
        # Stage 0 whose F1 bin is closed: only its F2 outcome can matter (F1-safe -> dropped), so it is re-queued
        # untested at its F2 cost (stage 3: needs F1-unsafe and F2-safe). Tests: F1 for stage 0 with an open F1
        # bin and for stage 3, F2 for stages 1 and 3 with an open F2 bin.
        need1 = (s0 & ~c1) | (s3 & ~c2)
        need2 = (s1m | s3) & ~c2
        defer = s0 & c1 & ~c2
        ok1 = np.zeros(popped.size, dtype=bool)
        ok2 = np.zeros(popped.size, dtype=bool)
        for need, shape, ok_out in ((need1, s1, ok1), (need2, s2, ok2)):
            tl = np.flatnonzero(need)
            if tl.size:
                ui = popped[tl]
                ok_out[tl] = checker.safe_numpy(shape, tab[npar[ui], 0:3], tab[ui, 3], tab[ui, 4], l)
        e1 = s0 & ok1 & ~c1
        e2 = (s1m | s3) & ok2 & ~ok1 & ~c2
        er = (st == 2) & ~closed[b2 + tab[popped, 5].astype(np.int64) - 1]
        requeue = s0 & need1 & ~ok1 & ~c2  # not F1-safe: an F2 candidate (formation choice F1, else F2)
        # The expansion batch: the popped nodes up to the want-th one that the eagerly tested search would have
        # had in its open list at this rank (F1-safe, F2 candidates, tested nodes); later expandable ones are
        # re-queued tested (stage 2, same rank), so the expansion order follows that search.
        vis = (s0 & ok1) | s1m | (s3 & ~ok1) | (st == 2)
        cum = np.cumsum(vis)
        cut = int(np.searchsorted(cum, want, side="left")) + 1 if cum[-1] > want else popped.size
        expandable = e1 | e2 | er
        cand = np.flatnonzero(expandable[:cut])
        spill = cut + np.flatnonzero(expandable[cut:])
        if cand.size:
            ck = b2[cand] + np.where(e1[cand], 0, np.where(e2[cand], 1, tab[popped[cand], 5].astype(np.int64) - 1))
            # several popped nodes in one bin: the first in rank order claims it
            _, first = np.unique(ck, return_index=True)
            if first.size < cand.size:
                first.sort()
                cand, ck = cand[first], ck[first]
            if expansions + cand.size > prm.max_expansions:
                raise _expansion_limit(prm, float(tab[int(popped[cand[max(0, prm.max_expansions - expansions)]]), 8]))
            closed[ck] = True
            expansions += cand.size
        if spill.size:
            si = popped[spill]
            stage[si] = 2  # tested, formation in tab[:, 5]; its bin is checked again when it is popped
            queue.push(si, tab[si, 8] - 1e-9 * tab[si, 6])
        for msk, st_new in ((requeue, 1), (defer, 3)):
            ri = popped[msk]
            if ri.size:
                fpar = tab[npar[ri], 5]
                g2 = tab[npar[ri], 6] + l + c * (fpar != 2.0)
                tab[ri, 5] = 2.0
                tab[ri, 6] = g2
                tab[ri, 8] = g2 + tab[ri, 7] + c
                stage[ri] = st_new
                queue.push(ri, tab[ri, 8] - 1e-9 * g2)
        if cand.size == 0:
            continue
        bi = popped[cand]
        stage[bi] = 2
        batch = bi.tolist()
        rows = tab[bi]
        P = rows[:, 0:3]
        TH = rows[:, 3]
        PS = rows[:, 4]
        FC = rows[:, 5]
        G = rows[:, 6]

        # goal test: a direct F1 leg within the turn and climb limits, batched over the popped nodes
        d = goal[None, :] - P
        dist = np.linalg.norm(d, axis=1)
        near = np.flatnonzero(dist <= prm.goal_radius_m + eps)
        if near.size:
            dn = np.maximum(dist[near], 1e-12)
            th_g = np.arcsin(np.clip(d[near, 1] / dn, -1.0, 1.0))
            ps_g = np.arctan2(-d[near, 2], d[near, 0])
            dpsi_g = (ps_g - PS[near] + math.pi) % (2.0 * math.pi) - math.pi
            ang_ok = (
                (np.abs(dpsi_g) <= prm.dpsi_step_rad + eps)
                & (np.abs(th_g - TH[near]) <= prm.dtheta_step_rad + eps)
                & (np.abs(th_g) <= prm.theta_max_rad + eps)
            ) | (dist[near] < 1e-6)
            cand = np.flatnonzero(ang_ok)
            if cand.size:
                sel = near[cand]
                ok_g = checker.safe_numpy(s1, P[sel], th_g[cand], ps_g[cand], dist[sel])
                for m in np.flatnonzero(ok_g).tolist():
                    j = int(sel[m])
                    cost = float(G[j] + dist[j] + c * (FC[j] != 1.0))
                    if best is None or cost < best[0]:
                        best = (cost, batch[j], float(dist[j]), float(ps_g[cand[m]]))

        # fan of successors (R38) of every popped node, queued untested with their F1 cost
        th_c = (TH[:, None] + dth[None, :]).ravel()
        ps_c = (PS[:, None] + dps[None, :]).ravel()
        par = np.repeat(np.arange(bi.size), dth.size)
        ct = np.cos(th_c)
        cx = P[par, 0] + l * ct * np.cos(ps_c)
        cy = P[par, 1] + l * np.sin(th_c)
        cz = P[par, 2] - l * ct * np.sin(ps_c)
        ok = (
            (np.abs(th_c) <= prm.theta_max_rad + eps)
            & (cx >= xlo)
            & (cx <= xhi)
            & (cz >= zlo)
            & (cz <= zhi)
            & (cy <= prm.y_max_m)
        )
        sel = np.flatnonzero(ok)
        if sel.size == 0:
            continue
        th_c, ps_c, cx, cy, cz, par = th_c[sel], ps_c[sel], cx[sel], cy[sel], cz[sel], par[sel]
        # bin ids: a new bin takes the id n_ids + its position (ids are unique, not dense: < children generated)
        n_k = cx.size
        bins = np.fromiter(
            map(bin_of.setdefault, keys(cx, cy, cz, th_c, ps_c).tolist(), range(n_ids, n_ids + n_k)),
            dtype=np.int64,
            count=n_k,
        )
        n_ids += n_k
        if 2 * n_ids > closed.size:
            closed = np.concatenate([closed, np.zeros(max(closed.size, 2 * n_ids - closed.size), dtype=bool)])
        acc = np.flatnonzero(~(closed[2 * bins] & closed[2 * bins + 1]))
        if acc.size == 0:
            continue
        par_a = par[acc]
        hk = np.sqrt((cx[acc] - goal[0]) ** 2 + (cy[acc] - goal[1]) ** 2 + (cz[acc] - goal[2]) ** 2)
        gcs = G[par_a] + l + c * (FC[par_a] != 1.0)
        fvs = gcs + hk
        n_new = acc.size
        while n_nodes + n_new > tab.shape[0]:
            tab = np.concatenate([tab, np.empty_like(tab)])
            npar = np.concatenate([npar, np.full_like(npar, -1)])
            nbin = np.concatenate([nbin, np.empty_like(nbin)])
            stage = np.concatenate([stage, np.zeros_like(stage)])
        new = slice(n_nodes, n_nodes + n_new)
        rows_new = tab[new]
        for col, v in enumerate((cx[acc], cy[acc], cz[acc], th_c[acc], ps_c[acc], 1.0, gcs, hk, fvs)):
            rows_new[:, col] = v
        npar[new] = bi[par_a]
        nbin[new] = bins[acc]
        stage[new] = 0
        queue.push(np.arange(n_nodes, n_nodes + n_new), fvs - 1e-9 * gcs)
        n_nodes += n_new

    if best is not None:
        return _result(tab, npar, goal, best[:3], expansions, checker.n_tests - tests0)
    raise _blocked(prm, expansions)
