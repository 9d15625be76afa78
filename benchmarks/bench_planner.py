"""Planner benchmark: sparse A* planning time and path length vs baselines measured in the same process.

Cases: the default map (c = 0 through the gap, c = 400 detour; targets (issue 14) <= 5 ms and <= 20 ms median)
and a generated 20 km x 20 km map with 100 obstacles (target <= 200 ms). Baselines, given the SAME footprint
clearance test (Formation 1 on every edge, |theta| <= theta_max; they cannot switch formations):

- OMPL RRT* (the optional ``ompl`` wheel), with the sparse A*'s own time and 10x that time as budget;
- a plain 3-D grid A* (26-connected, 50 m x 25 m x 50 m cells), always run on the default map;
- the planner's own numpy search (``sparse_astar_numpy``, the reference the compiled search is tested against:
  same path, expansions and leg tests), interleaved with the compiled one in this process.

The machine's load (os.getloadavg, as ``uptime``) is printed at the start and the end: medians on a shared
machine move with it, the ratios much less.

Run:  python benchmarks/bench_planner.py [--repeat 7] [--no-big] [--no-ompl]
"""

from __future__ import annotations

import argparse
import heapq
import math
import os
import statistics
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from planner.footprint import FootprintChecker, FormationShape
from planner.maps import benchmark_map
from planner.plan import (
    PAPER_F1_OFFSETS_M,
    PAPER_F2_OFFSETS_M,
    PAPER_KW,
    Plan,
    PlannerConfig,
    auto_raster_m,
    plan_leader_path,
    search_params,
    turn_limits_rad,
)
from planner.sparse_astar import sparse_astar, sparse_astar_numpy
from planner.terrain import TerrainMap, default_map

F1 = FormationShape.of(PAPER_F1_OFFSETS_M)
THETA_MAX = math.radians(15.0)


def sparse(tm: TerrainMap, cfg: PlannerConfig) -> Plan:
    return plan_leader_path(tm, cfg, f1_offsets_m=PAPER_F1_OFFSETS_M, f2_offsets_m=PAPER_F2_OFFSETS_M, **PAPER_KW)


def edge_ok_fn(checker: FootprintChecker, y_max: float) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
    """Batched edge test shared by the baselines: F1 footprint of the straight leg p0 -> p1 clears the terrain."""

    def ok(p0: np.ndarray, p1: np.ndarray) -> np.ndarray:
        d = p1 - p0
        n = np.linalg.norm(d, axis=1)
        th = np.arcsin(np.clip(d[:, 1] / np.maximum(n, 1e-12), -1, 1))
        ps = np.arctan2(-d[:, 2], d[:, 0])
        good = (np.abs(th) <= THETA_MAX + 1e-9) & (p1[:, 1] <= y_max)
        out = np.zeros(p0.shape[0], dtype=bool)
        idx = np.flatnonzero(good)
        if idx.size:
            out[idx] = checker.safe(F1, p0[idx], th[idx], ps[idx], n[idx])
        return out

    return ok


def grid_astar(
    tm: TerrainMap,
    start: np.ndarray,
    goal: np.ndarray,
    checker: FootprintChecker,
    cell: tuple[float, float, float] = (50.0, 25.0, 50.0),
    y_max: float = 400.0,
    max_expansions: int = 200_000,
) -> tuple[float, float, int]:
    """Plain 26-connected grid A* with the F1 edge test: (length_m, time_s, expansions); nan length on failure."""
    t0 = time.perf_counter()
    ok = edge_ok_fn(checker, y_max)
    c = np.array(cell)
    lo = np.array([tm.x_range_m[0], 0.0, tm.z_range_m[0]])
    hi = np.array([tm.x_range_m[1], y_max, tm.z_range_m[1]])
    s_idx = tuple(np.rint((start - lo) / c).astype(int))
    g_idx = tuple(np.rint((goal - lo) / c).astype(int))
    nmax = np.floor((hi - lo) / c).astype(int)
    moves = np.array([(i, j, k) for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1) if (i, j, k) != (0, 0, 0)])
    move_len = np.linalg.norm(moves * c, axis=1)

    def pos(ix: tuple[int, ...]) -> np.ndarray:
        return np.asarray(lo + np.array(ix) * c, dtype=float)

    gpos = pos(g_idx)
    g_best = {s_idx: 0.0}
    heap = [(float(np.linalg.norm(pos(s_idx) - gpos)), 0.0, s_idx)]
    closed: set[tuple[int, int, int]] = set()
    exp = 0
    while heap and exp < max_expansions:
        _, g, node = heapq.heappop(heap)
        if node in closed:
            continue
        closed.add(node)
        exp += 1
        if node == g_idx:
            return g, time.perf_counter() - t0, exp
        nb = np.array(node) + moves
        inb = np.all((nb >= 0) & (nb <= nmax), axis=1)
        nb, ml = nb[inb], move_len[inb]
        p0 = np.broadcast_to(pos(node), nb.shape).astype(float)
        p1 = lo + nb * c
        good = ok(p0, p1)
        for q, m in zip(map(tuple, nb[good].tolist()), ml[good].tolist(), strict=True):
            gq = g + m
            if q not in closed and gq < g_best.get(q, math.inf):
                g_best[q] = gq
                heapq.heappush(heap, (gq + float(np.linalg.norm(pos(q) - gpos)), gq, q))
    return math.nan, time.perf_counter() - t0, exp


def ompl_rrtstar(
    tm: TerrainMap,
    start: np.ndarray,
    goal: np.ndarray,
    checker: FootprintChecker,
    budget_s: float,
    seed: int,
    y_max: float = 400.0,
    step_m: float = 400.0,
) -> tuple[float, float]:
    """OMPL RRT* in (x, y, z) with the F1 footprint edge test: (length_m or nan, wall time s)."""
    from ompl import base as ob  # type: ignore[import-untyped]
    from ompl import geometric as og
    from ompl import util as ou

    ou.setLogLevel(ou.LogLevel.LOG_NONE)
    ou.RNG.setSeed(seed)
    ok = edge_ok_fn(checker, y_max)
    space = ob.RealVectorStateSpace(3)
    b = ob.RealVectorBounds(3)
    for i, (lo_, hi_) in enumerate(
        ((tm.x_range_m[0], tm.x_range_m[1]), (0.0, y_max), (tm.z_range_m[0], tm.z_range_m[1]))
    ):
        b.setLow(i, lo_)
        b.setHigh(i, hi_)
    space.setBounds(b)
    si = ob.SpaceInformation(space)
    si.setStateValidityChecker(lambda s: True)  # all the clearance is in the edge (leg footprint) test

    class FootprintMotion(ob.MotionValidator):  # type: ignore[misc]
        def checkMotion(self, s1: Any, s2: Any, *args: Any) -> bool:  # noqa: N802 - OMPL API
            p0 = np.array([[s1[0], s1[1], s1[2]]])
            p1 = np.array([[s2[0], s2[1], s2[2]]])
            return bool(ok(p0, p1)[0])

    mv = FootprintMotion(si)
    si.setMotionValidator(mv)
    si.setup()
    s, g = si.allocState(), si.allocState()
    for i in range(3):
        s[i] = float(start[i])
        g[i] = float(goal[i])
    pdef = ob.ProblemDefinition(si)
    pdef.setStartAndGoalStates(s, g, 1.0)
    pdef.setOptimizationObjective(ob.PathLengthOptimizationObjective(si))
    planner = og.RRTstar(si)
    planner.setProblemDefinition(pdef)
    planner.setRange(step_m)
    planner.setup()
    t0 = time.perf_counter()
    solved = planner.solve(budget_s)
    dt = time.perf_counter() - t0
    if not solved or not pdef.hasExactSolution():
        return math.nan, dt
    return float(pdef.getSolutionPath().length()), dt


def _note(p: Plan) -> str:
    return f"{p.n_f2_legs} F2 legs, {p.expansions} exp, {p.footprint_tests} leg tests"


def compiled_vs_numpy(tm: TerrainMap, cfg: PlannerConfig, repeat: int) -> tuple[float, float, bool]:
    """Median search times (compiled, numpy) interleaved on the same inputs, and whether the paths are equal."""
    shapes = {1: FormationShape.of(PAPER_F1_OFFSETS_M), 2: FormationShape.of(PAPER_F2_OFFSETS_M)}
    step = PAPER_KW["speed_mps"] * PAPER_KW["ts_s"]
    dpsi, dth = turn_limits_rad(step, PAPER_KW["speed_mps"], PAPER_KW["g_mps2"], PAPER_KW["nz_max"], PAPER_KW["ny_max"])
    checker = FootprintChecker(
        tm, PAPER_KW["safety_distance_m"], max(s.extent_m for s in shapes.values()), auto_raster_m(tm)
    )
    prm = search_params(cfg, tm, step, min(cfg.dpsi_step_max_rad, dpsi), min(cfg.dtheta_step_max_rad, dth))
    start, goal = np.array(cfg.start_m), np.array(cfg.goal_m)
    psi0 = math.atan2(-(goal[2] - start[2]), goal[0] - start[0])
    times: dict[str, list[float]] = {"compiled": [], "numpy": []}
    wps = {}
    for _ in range(repeat):
        for name, fn in (("compiled", sparse_astar), ("numpy", sparse_astar_numpy)):
            t0 = time.perf_counter()
            res = fn(checker, shapes, start, goal, cfg.theta0_rad, psi0, prm)
            times[name].append(time.perf_counter() - t0)
            wps[name] = res.waypoints_m
    same = wps["compiled"].shape == wps["numpy"].shape and bool(np.all(wps["compiled"] == wps["numpy"]))
    return statistics.median(times["compiled"]), statistics.median(times["numpy"]), same


def _load() -> str:
    one, five, fifteen = os.getloadavg()
    return f"load average {one:.2f}, {five:.2f}, {fifteen:.2f} ({os.cpu_count()} CPUs)"


def _median_plan(tm: TerrainMap, cfg: PlannerConfig, repeat: int) -> tuple[Plan, float]:
    times = []
    plan = None
    for _ in range(repeat):
        plan = sparse(tm, cfg)
        times.append(plan.planning_time_s)
    assert plan is not None
    return plan, statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--no-big", action="store_true", help="skip the 20 km map")
    ap.add_argument("--no-ompl", action="store_true", help="skip the OMPL RRT* baseline")
    ap.add_argument("--seeds", type=int, default=3, help="RRT* seeds per budget")
    args = ap.parse_args()
    try:
        import ompl  # noqa: F401

        have_ompl = not args.no_ompl
    except ImportError:
        have_ompl = False
        print("ompl not installed (pip install ompl): RRT* baseline skipped")

    print(f"start: {_load()}")
    rows: list[tuple[str, str, float, float, str]] = []
    ratios: list[tuple[str, float, float, bool]] = []
    tm = default_map()
    t0 = time.perf_counter()
    p_first, _ = _median_plan(tm, PlannerConfig(cost_c_m=0.0), 1)  # builds and caches the raster
    pre = time.perf_counter() - t0
    p_gap, t_gap = _median_plan(tm, PlannerConfig(cost_c_m=0.0), args.repeat)
    p_det, t_det = _median_plan(tm, PlannerConfig(cost_c_m=400.0), args.repeat)
    print(
        f"default map: raster build {p_first.preprocess_time_s * 1e3:.0f} ms (preprocess: one-time per map, cached; "
        f"not in the planning times below), first plan in all {pre * 1e3:.0f} ms"
    )
    rows.append(("default c=0", "sparse A*", t_gap, p_gap.length_m, _note(p_gap)))
    rows.append(("default c=400", "sparse A*", t_det, p_det.length_m, _note(p_det)))
    for c in (0.0, 400.0):
        ratios.append((f"default c={c:g}", *compiled_vs_numpy(tm, PlannerConfig(cost_c_m=c), args.repeat)))
    start, goal = np.array([0.0, 100.0, 0.0]), np.array([2000.0, 100.0, 2000.0])
    checker = FootprintChecker(tm, PAPER_KW["safety_distance_m"], F1.extent_m, 2.5)
    gl, gt, ge = grid_astar(tm, start, goal, checker)
    rows.append(("default F1-only", "grid A* 50/25 m", gt, gl, f"{ge} exp"))
    if have_ompl:
        for mult in (1.0, 10.0):
            budget = max(t_det * mult, 0.01)
            res = [ompl_rrtstar(tm, start, goal, checker, budget, seed) for seed in range(args.seeds)]
            lens = [r[0] for r in res if math.isfinite(r[0])]
            med = statistics.median(lens) if lens else math.nan
            rows.append(
                (
                    "default F1-only",
                    f"RRT* {mult:g}x budget",
                    statistics.median(r[1] for r in res),
                    med,
                    f"{len(lens)}/{len(res)} solved",
                )
            )
    if not args.no_big:
        big = benchmark_map()
        cfg_big = PlannerConfig(goal_m=(20000.0, 100.0, 20000.0))
        t0 = time.perf_counter()
        p_first_big = sparse(big, cfg_big)
        pre_big = time.perf_counter() - t0
        reps = max(1, min(args.repeat, 3))
        pb0, tb0 = _median_plan(big, cfg_big, reps)
        pb4, tb4 = _median_plan(big, PlannerConfig(goal_m=(20000.0, 100.0, 20000.0), cost_c_m=400.0), reps)
        print(
            f"20 km map ({len(big.peaks)} peaks, {len(big.cylinders)} cylinders): raster build "
            f"{p_first_big.preprocess_time_s:.2f} s (preprocess, cached), first plan in all {pre_big:.2f} s, "
            f"raster {pb0.raster_m:g} m"
        )
        rows.append(("20 km c=0", "sparse A*", tb0, pb0.length_m, _note(pb0)))
        rows.append(("20 km c=400", "sparse A*", tb4, pb4.length_m, _note(pb4)))
        for c in (0.0, 400.0):
            cfg_c = PlannerConfig(goal_m=(20000.0, 100.0, 20000.0), cost_c_m=c)
            ratios.append((f"20 km c={c:g}", *compiled_vs_numpy(big, cfg_c, reps)))
        if have_ompl:
            checker_b = FootprintChecker(big, PAPER_KW["safety_distance_m"], F1.extent_m, pb0.raster_m)
            gb = np.array([20000.0, 100.0, 20000.0])
            for mult in (1.0, 10.0):
                budget = tb4 * mult
                res = [ompl_rrtstar(big, start, gb, checker_b, budget, seed) for seed in range(args.seeds)]
                lens = [r[0] for r in res if math.isfinite(r[0])]
                med = statistics.median(lens) if lens else math.nan
                rows.append(
                    (
                        "20 km F1-only",
                        f"RRT* {mult:g}x budget",
                        statistics.median(r[1] for r in res),
                        med,
                        f"{len(lens)}/{len(res)} solved",
                    )
                )

    print(f"\n{'case':18s} {'planner':20s} {'time [ms]':>10s} {'length [m]':>11s}  note")
    for case, name, t, length, note in rows:
        print(f"{case:18s} {name:20s} {t * 1e3:10.1f} {length:11.1f}  {note}")
    print("\nratios (baseline / sparse A* c=400 on the same map; F1-only paths are comparable to c=400):")
    ref = {r[0].split()[0]: r for r in rows if r[1] == "sparse A*" and "c=400" in r[0]}
    for case, name, t, length, _ in rows:
        if name == "sparse A*":
            continue
        base = ref[case.split()[0]]
        print(f"  {case:16s} {name:20s} time x{t / base[2]:6.2f}   length x{length / base[3]:6.3f}")
    print(
        f"\nlength(c=0) / length(c=400) on the default map: {p_gap.length_m / p_det.length_m:.3f} "
        f"(paper 0.859, reconstruction 0.891)"
    )
    print("\ncompiled search vs the numpy search (same inputs, interleaved, medians; search only):")
    for case, tc, tn, same in ratios:
        print(f"  {case:14s} compiled {tc * 1e3:8.1f} ms  numpy {tn * 1e3:8.1f} ms  x{tn / tc:5.2f}  same path: {same}")

    def verdict(t: float, limit: float) -> str:
        return f"{t * 1e3:.1f} ms ({'met' if t <= limit else 'MISSED'}, target {limit * 1e3:g} ms)"

    print(f"\ntargets (issue 14): default map c=0 {verdict(t_gap, 0.005)}, c=400 {verdict(t_det, 0.020)}")
    if not args.no_big:
        print(f"                    20 km map c=0 {verdict(tb0, 0.200)}, c=400 {verdict(tb4, 0.200)}")
    print(f"end: {_load()}")

if __name__ == "__main__":
    main()
