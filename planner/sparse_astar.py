"""Sparse A* over continuous 3-D leader states with per-leg formation judgement (reconstruction section 7).

Nodes are leader poses (p, theta, psi) with the formation f in force on the leg that reached them. Successors
are a fan of fixed-length legs (R38); each leg is flown in Formation 1 when its footprint is F1-safe, else in
Formation 2 when F2-safe, else pruned. Cost g + h with g += l + c [f changes] (R39) and
h = |p - goal| + c [f = 2] (R40): admissible, so the result is optimal on the lattice up to the closed-set
discretisation. The search ends when the goal is reachable safely from the popped node by one direct F1 leg.
"""

from __future__ import annotations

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
    l, c = prm.step_m, prm.cost_c_m  # noqa: E741
    s1, s2 = shapes[1], shapes[2]
    tests0 = checker.n_tests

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

    # closed-set key: the bins packed into one int64; field widths from the map box and the angle limits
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

    def keys(px: FloatArray, py: FloatArray, pz: FloatArray, th: FloatArray, ps: FloatArray) -> npt.NDArray[np.int64]:
        kx = np.rint(px / qxyz).astype(np.int64) + ox
        kz = np.rint(pz / qxyz).astype(np.int64) + oz
        ky = np.rint(py / qxyz).astype(np.int64) + (1 << (by - 1))
        kt = np.rint(th / qang).astype(np.int64) + ot
        kp = np.rint(np.mod(ps, 2.0 * math.pi) / qang).astype(np.int64) % n_psi_bins
        return ((((kx << bz) | kz) << by | ky) << bt | kt) << bp | kp

    # Node table, columns: x, y, z, theta, psi, f (formation), g, h, f-value. Successor legs are tested for F1 when
    # generated, for a whole batch of popped nodes at once (one vectorised footprint call); a leg that is not
    # F1-safe is queued as an F2 candidate with its exact F2 cost and tested for F2 only if it is popped.
    # The open list is an index array; a batch = its smallest f-values (np.argpartition), popped together.
    tab = np.empty((4096, 9))
    h0 = float(np.linalg.norm(goal - start))
    tab[0] = (start[0], start[1], start[2], theta0_rad, psi0_rad, 1.0, 0.0, h0, h0)
    n_nodes = 1
    npar = np.full(4096, -1, dtype=np.int64)
    key1 = np.empty(4096, dtype=np.int64)
    verified = np.ones(4096, dtype=bool)
    key1[0] = (
        keys(start[0:1], start[1:2], start[2:3], np.array([float(theta0_rad)]), np.array([float(psi0_rad)]))[0] * 2
    )
    open_ids = np.array([0], dtype=np.int64)
    closed: set[int] = set()
    expansions = 0
    eps = 1e-9

    def backtrack(i: int) -> list[int]:
        out = []
        while i >= 0:
            out.append(i)
            i = int(npar[i])
        return out[::-1]

    best: tuple[float, int, float, float] | None = None  # (cost, node, dist, psi of the goal leg)
    batch_n = max(1, int(prm.expansion_batch))
    while open_ids.size:
        fv_open = tab[open_ids, 8]
        if best is not None:
            live = fv_open < best[0] - eps
            if not live.any():
                break
            open_ids, fv_open = open_ids[live], fv_open[live]
        # The batch grows with the search: small searches stay plain A*, large ones amortise the numpy overhead.
        # Ties prefer the deeper node (larger g). Exactness: the loop stops only when no open node beats best.
        want_n = min(batch_n, max(1, expansions // 2), open_ids.size)
        rank = fv_open - 1e-9 * tab[open_ids, 6]
        if want_n < open_ids.size:
            part = np.argpartition(rank, want_n - 1)
            take, rest = part[:want_n], part[want_n:]
        else:
            take, rest = np.arange(open_ids.size), np.empty(0, dtype=np.intp)
        take = take[np.argsort(rank[take], kind="stable")]
        popped = open_ids[take]
        open_ids = open_ids[rest]
        kp_all = (key1[popped] + tab[popped, 5].astype(np.int64) - 1).tolist()
        batch: list[int] = []
        pend: list[int] = []
        pend_k: list[int] = []
        for i, k in zip(popped.tolist(), kp_all, strict=True):
            if k in closed:
                continue
            if not verified[i]:
                pend.append(i)
                pend_k.append(k)
                continue
            if expansions >= prm.max_expansions:
                raise PlanningError(
                    "expansion_limit",
                    f"no path within max_expansions={prm.max_expansions} (best f {tab[i, 8]:.0f} m); "
                    f"raise max_expansions, coarsen closed_xyz_m/closed_angle_rad or reduce m_psi",
                )
            closed.add(k)
            expansions += 1
            batch.append(i)
        if pend:
            # F2 legs are tested only when their node is popped: with a large c they never are
            ui = np.array(pend)
            pi = npar[ui]
            ok2 = checker.safe(s2, tab[pi, 0:3], tab[ui, 3], tab[ui, 4], l)
            for m in np.flatnonzero(ok2).tolist():
                i, k = pend[m], pend_k[m]
                if k in closed:
                    continue
                if expansions >= prm.max_expansions:
                    raise PlanningError(
                        "expansion_limit",
                        f"no path within max_expansions={prm.max_expansions} (best f {tab[i, 8]:.0f} m); "
                        f"raise max_expansions, coarsen closed_xyz_m/closed_angle_rad or reduce m_psi",
                    )
                verified[i] = True
                closed.add(k)
                expansions += 1
                batch.append(i)
        if not batch:
            continue
        bi = np.array(batch)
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
                ok_g = checker.safe(s1, P[sel], th_g[cand], ps_g[cand], dist[sel])
                for m in np.flatnonzero(ok_g).tolist():
                    j = int(sel[m])
                    cost = float(G[j] + dist[j] + c * (FC[j] != 1.0))
                    if best is None or cost < best[0]:
                        best = (cost, batch[j], float(dist[j]), float(ps_g[cand[m]]))

        # fan of successors (R38) of every popped node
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
        base = keys(cx, cy, cz, th_c, ps_c) * 2
        k1 = base.tolist()
        w1 = np.array([k not in closed for k in k1])
        w2 = np.array([k + 1 not in closed for k in k1])
        test = w1 | w2
        if not test.any():
            continue
        hk = np.sqrt((cx - goal[0]) ** 2 + (cy - goal[1]) ** 2 + (cz - goal[2]) ** 2)
        fpar = FC[par]
        t_idx = np.flatnonzero(test)
        safe1 = np.zeros(sel.size, dtype=bool)
        safe1[t_idx] = checker.safe(s1, P[par[t_idx]], th_c[t_idx], ps_c[t_idx], l)
        acc = np.flatnonzero((safe1 & w1) | (test & ~safe1 & w2))
        if acc.size == 0:
            continue
        is1 = safe1[acc]
        fcs = np.where(is1, 1.0, 2.0)
        gcs = G[par[acc]] + l + c * (fpar[acc] != fcs)
        fvs = gcs + hk[acc] + c * (fcs == 2.0)
        n_new = acc.size
        while n_nodes + n_new > tab.shape[0]:
            tab = np.concatenate([tab, np.empty_like(tab)])
            npar = np.concatenate([npar, np.full_like(npar, -1)])
            key1 = np.concatenate([key1, np.empty_like(key1)])
            verified = np.concatenate([verified, np.ones_like(verified)])
        new = slice(n_nodes, n_nodes + n_new)
        tab[new] = np.column_stack([cx[acc], cy[acc], cz[acc], th_c[acc], ps_c[acc], fcs, gcs, hk[acc], fvs])
        npar[new] = bi[par[acc]]
        key1[new] = base[acc]
        verified[new] = is1
        open_ids = np.concatenate([open_ids, np.arange(n_nodes, n_nodes + n_new)])
        n_nodes += n_new

    if best is not None:
        cost, i, dist_g, ps_g = best
        idx = backtrack(i)
        reach = dist_g >= 1e-6
        wps = np.array([tab[j, 0:3].tolist() for j in idx] + ([list(goal)] if reach else []))
        forms = [int(tab[j, 5]) for j in idx[1:]] + ([1] if reach else [])
        seg = np.diff(wps, axis=0)
        lens = np.linalg.norm(seg, axis=1)
        ths = np.arcsin(np.clip(seg[:, 1] / np.maximum(lens, 1e-12), -1, 1))
        pss = np.array([tab[j, 4] for j in idx[1:]] + ([ps_g] if reach else []))
        return SearchResult(wps, ths, pss, lens, np.array(forms, dtype=int), expansions, cost, checker.n_tests - tests0)

    raise PlanningError(
        "blocked",
        f"no safe path after {expansions} expansions: every leg fan is blocked by terrain, the map box or the "
        f"ceiling y_max={prm.y_max_m:g} m; raise y_max, allow larger turns (dpsi/dtheta) or move start/goal",
    )
