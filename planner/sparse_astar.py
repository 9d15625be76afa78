"""Sparse A* over continuous 3-D leader states with per-leg formation judgement (reconstruction section 7).

Nodes are leader poses (p, theta, psi) with the formation f in force on the leg that reached them. Successors
are a fan of fixed-length legs (R38); each leg is flown in Formation 1 when its footprint is F1-safe, else in
Formation 2 when F2-safe, else pruned. Cost g + h with g += l + c [f changes] (R39) and
h = |p - goal| + c [f = 2] (R40): admissible, so the result is optimal on the lattice up to the closed-set
discretisation. The search ends when the goal is reachable safely from the popped node by one direct F1 leg.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from planner.footprint import FootprintChecker, FormationShape

FloatArray = npt.NDArray[np.float64]

REASONS = frozenset(
    {"start_in_terrain", "goal_in_terrain", "start_out_of_bounds", "goal_out_of_bounds", "blocked", "expansion_limit"}
)

_LEADER_ONLY = FormationShape(np.zeros((1, 3)))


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


def leg_angles(p0_m: FloatArray, p1_m: FloatArray) -> tuple[float, float, float]:
    """(theta, psi, length) of the straight leg p0 -> p1 (psi positive to the left)."""
    d = np.asarray(p1_m, dtype=float) - np.asarray(p0_m, dtype=float)
    dist = float(np.linalg.norm(d))
    if dist == 0.0:
        return 0.0, 0.0, 0.0
    return math.asin(max(-1.0, min(1.0, d[1] / dist))), math.atan2(-d[2], d[0]), dist


def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def _fmt(p: FloatArray) -> str:
    return "(" + ", ".join(f"{v:.1f}" for v in p) + ")"


def check_endpoints(
    checker: FootprintChecker, start_m: FloatArray, goal_m: FloatArray, prm: SearchParams, psi0_rad: float
) -> None:
    """Raise PlanningError when the start or goal is outside the box/ceiling or within R_safe of the terrain."""
    for name, p in (("start", start_m), ("goal", goal_m)):
        x_ok = prm.x_range_m[0] <= p[0] <= prm.x_range_m[1]
        z_ok = prm.z_range_m[0] <= p[2] <= prm.z_range_m[1]
        if not (x_ok and z_ok and p[1] <= prm.y_max_m):
            raise PlanningError(
                f"{name}_out_of_bounds",
                f"{name} {_fmt(p)} m is outside the map box x {prm.x_range_m}, z {prm.z_range_m}, "
                f"y <= y_max {prm.y_max_m:g} m; move it inside or raise y_max",
            )
        if not checker.safe(_LEADER_ONLY, p[None, :], np.zeros(1), np.array([psi0_rad]), 0.0)[0]:
            clr = float(checker.terrain.clearance_m(p))
            raise PlanningError(
                f"{name}_in_terrain",
                f"{name} {_fmt(p)} m is within the safety distance {checker.safety_distance_m:g} m of the terrain "
                f"(height above ground {clr:.1f} m, obstacles within {checker.safety_distance_m:g} m horizontally "
                f"count); raise its y or move it clear of the obstacle",
            )


def sparse_astar(
    checker: FootprintChecker,
    shapes: dict[int, FormationShape],
    start_m: npt.ArrayLike,
    goal_m: npt.ArrayLike,
    theta0_rad: float,
    psi0_rad: float,
    prm: SearchParams,
) -> SearchResult:
    """Plan leader legs from start to goal (pseudo-code of reconstruction section 7).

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
    start = np.asarray(start_m, dtype=float)
    goal = np.asarray(goal_m, dtype=float)
    check_endpoints(checker, start, goal, prm, psi0_rad)
    l, c = prm.step_m, prm.cost_c_m
    s1, s2 = shapes[1], shapes[2]
    tests0 = checker.n_tests

    di, dj = np.meshgrid(np.arange(-prm.m_theta, prm.m_theta + 1), np.arange(-prm.m_psi, prm.m_psi + 1),
                         indexing="ij")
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

    def keys(px: FloatArray, py: FloatArray, pz: FloatArray, th: FloatArray, ps: FloatArray) -> FloatArray:
        kx = np.rint(px / qxyz).astype(np.int64) + (1 << 13)
        kz = np.rint(pz / qxyz).astype(np.int64) + (1 << 13)
        ky = np.rint(py / qxyz).astype(np.int64) + (1 << 11)
        kt = np.rint(th / qang).astype(np.int64) + (1 << 6)
        kp = np.rint(np.mod(ps, 2.0 * math.pi) / qang).astype(np.int64) % n_psi_bins
        return ((((kx << 14) | kz) << 12 | ky) << 7 | kt) << 7 | kp

    # node arrays (python lists for cheap appends)
    nx, ny, nz = [float(start[0])], [float(start[1])], [float(start[2])]
    nth, nps, nf, ng, npar = [float(theta0_rad)], [float(psi0_rad)], [1], [0.0], [-1]
    h0 = float(np.linalg.norm(goal - start))
    heap: list[tuple[float, float, int]] = [(h0, 0.0, 0)]
    closed: set[int] = set()
    best_f: dict[int, float] = {}
    expansions = 0
    eps = 1e-9

    def backtrack(i: int) -> list[int]:
        out = []
        while i >= 0:
            out.append(i)
            i = npar[i]
        return out[::-1]

    while heap:
        f_n, _, i = heapq.heappop(heap)
        p = np.array([nx[i], ny[i], nz[i]])
        k_n = int(keys(p[0:1], p[1:2], p[2:3], np.array([nth[i]]), np.array([nps[i]]))[0]) * 2 + nf[i] - 1
        if k_n in closed:
            continue
        if expansions >= prm.max_expansions:
            raise PlanningError(
                "expansion_limit",
                f"no path within max_expansions={prm.max_expansions} (best f {f_n:.0f} m); raise max_expansions, "
                f"coarsen closed_xyz_m/closed_angle_rad or reduce m_psi",
            )
        closed.add(k_n)
        expansions += 1
        th_n, ps_n, f_cur, g_n = nth[i], nps[i], nf[i], ng[i]

        # goal test: a direct F1 leg within the turn and climb limits
        d = goal - p
        dist = float(np.linalg.norm(d))
        if dist <= prm.goal_radius_m + eps:
            th_g, ps_g, _ = leg_angles(p, goal)
            if dist < 1e-6 or (
                abs(_wrap(ps_g - ps_n)) <= prm.dpsi_step_rad + eps
                and abs(th_g - th_n) <= prm.dtheta_step_rad + eps
                and abs(th_g) <= prm.theta_max_rad + eps
                and checker.safe(s1, p[None, :], np.array([th_g]), np.array([ps_g]), dist)[0]
            ):
                idx = backtrack(i)
                wps = np.array([[nx[j], ny[j], nz[j]] for j in idx] + ([list(goal)] if dist >= 1e-6 else []))
                forms = [nf[j] for j in idx[1:]] + ([1] if dist >= 1e-6 else [])
                seg = np.diff(wps, axis=0)
                lens = np.linalg.norm(seg, axis=1)
                ths = np.arcsin(np.clip(seg[:, 1] / np.maximum(lens, 1e-12), -1, 1))
                pss = np.array([nps[j] for j in idx[1:]] + ([ps_g] if dist >= 1e-6 else []))
                return SearchResult(wps, ths, pss, lens, np.array(forms, dtype=int), expansions,
                                    g_n + dist + c * (f_cur != 1), checker.n_tests - tests0)

        # fan of successors (R38)
        th_c = th_n + dth
        ps_c = ps_n + dps
        ct = np.cos(th_c)
        cx = p[0] + l * ct * np.cos(ps_c)
        cy = p[1] + l * np.sin(th_c)
        cz = p[2] - l * ct * np.sin(ps_c)
        ok = (np.abs(th_c) <= prm.theta_max_rad + eps) & (cx >= xlo) & (cx <= xhi) & (cz >= zlo) & (cz <= zhi) & (
            cy <= prm.y_max_m
        )
        if not np.any(ok):
            continue
        sel = np.flatnonzero(ok)
        th_c, ps_c, cx, cy, cz = th_c[sel], ps_c[sel], cx[sel], cy[sel], cz[sel]
        hk = np.sqrt((cx - goal[0]) ** 2 + (cy - goal[1]) ** 2 + (cz - goal[2]) ** 2)
        base = keys(cx, cy, cz, th_c, ps_c) * 2
        g_base = g_n + l
        f1 = g_base + c * (f_cur != 1) + hk
        f2 = g_base + c * (f_cur != 2) + hk + c
        k1 = base.tolist()
        want1 = []
        want2 = []
        for m, kk in enumerate(k1):
            want1.append(kk not in closed and best_f.get(kk, math.inf) > f1[m])
            want2.append(kk + 1 not in closed and best_f.get(kk + 1, math.inf) > f2[m])
        w1 = np.array(want1)
        w2 = np.array(want2)
        test = w1 | w2
        if not np.any(test):
            continue
        t_idx = np.flatnonzero(test)
        p0 = np.broadcast_to(p, (t_idx.size, 3))
        safe1 = np.zeros(sel.size, dtype=bool)
        safe1[t_idx] = checker.safe(s1, p0, th_c[t_idx], ps_c[t_idx], l)
        need2 = np.flatnonzero(test & ~safe1 & w2)
        safe2 = np.zeros(sel.size, dtype=bool)
        if need2.size:
            safe2[need2] = checker.safe(s2, p0[: need2.size], th_c[need2], ps_c[need2], l)
        for m in np.flatnonzero((safe1 & w1) | safe2).tolist():
            if safe1[m]:
                fc, fv, kk = 1, float(f1[m]), k1[m]
            else:
                fc, fv, kk = 2, float(f2[m]), k1[m] + 1
            best_f[kk] = fv
            gc = g_base + c * (fc != f_cur)
            nx.append(float(cx[m]))
            ny.append(float(cy[m]))
            nz.append(float(cz[m]))
            nth.append(float(th_c[m]))
            nps.append(float(ps_c[m]))
            nf.append(fc)
            ng.append(gc)
            npar.append(i)
            heapq.heappush(heap, (fv, -gc, len(nx) - 1))

    raise PlanningError(
        "blocked",
        f"no safe path after {expansions} expansions: every leg fan is blocked by terrain, the map box or the "
        f"ceiling y_max={prm.y_max_m:g} m; raise y_max, allow larger turns (dpsi/dtheta) or move start/goal",
    )
