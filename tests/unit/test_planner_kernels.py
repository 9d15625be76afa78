"""The compiled planner (planner.footprint_kernel, planner.astar_kernel) against its numpy reference.

Verdicts of every leg and whole searches (waypoints, formations, cost, expansions, leg tests, failures) must be
identical, not close: the compiled code repeats the numpy arithmetic in the same order, so a difference means a
translation error (or a last-bit libm difference sitting exactly on a bound, which these cases would expose).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from planner.footprint import FootprintChecker, FormationShape
from planner.grid import HeightGrid
from planner.maps import random_map
from planner.plan import PAPER_F1_OFFSETS_M, PAPER_F2_OFFSETS_M, PlannerConfig, search_params
from planner.sparse_astar import PlanningError, SearchParams, sparse_astar, sparse_astar_numpy
from planner.terrain import Box, Cylinder, GaussianPeak, TerrainMap, default_map, flat_map

F1 = FormationShape.of(PAPER_F1_OFFSETS_M)
F2 = FormationShape.of(PAPER_F2_OFFSETS_M)
LEADER = FormationShape(np.zeros((1, 3)))
SKEW = FormationShape.of([(-70.0, 15.0, -60.0), (-20.0, -25.0, 35.0), (10.0, 5.0, 5.0)])
R_SAFE = 10.0


def _dem_map() -> TerrainMap:
    """A rough DEM with single-node spikes, a building and a cylinder (worst cases for the bounds)."""
    rng = np.random.default_rng(11)
    h = rng.normal(0.0, 1.0, (90, 90)).cumsum(axis=0).cumsum(axis=1)
    h = 150.0 * (h - h.min()) / (h.max() - h.min())
    h[rng.integers(5, 85, 30), rng.integers(5, 85, 30)] += 200.0
    grid = HeightGrid(-400.0, -400.0, 31.0, 29.0, h, "test")
    return TerrainMap(
        base=None,
        dem=grid,
        boxes=(Box(600.0, 700.0, 900.0, 1050.0, 260.0),),
        cylinders=(Cylinder(1400.0, 500.0, 80.0, 300.0),),
    )


MAPS = {
    "default": default_map,
    "random": lambda: random_map(
        np.random.default_rng(21), n_obstacles=14, clear_points_m=((0.0, 0.0), (2000.0, 2000.0))
    ),
    "peaks_sum": lambda: TerrainMap(
        peaks=(GaussianPeak(800.0, 900.0, 300.0, 150.0, 90.0), GaussianPeak(1000.0, 1000.0, 250.0, 120.0, 200.0)),
        peaks_combine="sum",
    ),
    "flat": flat_map,
    "dem": _dem_map,
}


@pytest.mark.parametrize("map_name", sorted(MAPS))
def test_compiled_footprint_test_matches_numpy(map_name: str) -> None:
    tm = MAPS[map_name]()
    checker = FootprintChecker(tm, R_SAFE, max(F1.extent_m, SKEW.extent_m), 5.0 if map_name == "dem" else 2.5)
    rng = np.random.default_rng(len(map_name))
    k = 3000
    # starts over the map and just outside it (the raster edge), any heading, climbs to +-15 deg, short and long legs
    p0 = np.column_stack([rng.uniform(-150, 2150, k), rng.uniform(-20, 450, k), rng.uniform(-150, 2150, k)])
    th = rng.uniform(-math.radians(15.0), math.radians(15.0), k)
    th[:300] = 0.0
    ps = rng.uniform(-2 * math.pi, 2 * math.pi, k)
    ln = rng.choice([0.0, 3.0, 150.0, 400.0, 700.0], k)
    for shape in (F1, F2, LEADER, SKEW):
        fast = checker.safe(shape, p0, th, ps, ln)
        ref = checker.safe_numpy(shape, p0, th, ps, ln)
        assert np.array_equal(fast, ref), f"{map_name}: {int((fast != ref).sum())} of {k} verdicts differ"
        assert 0.05 < fast.mean() < 0.98 or map_name == "flat", (map_name, fast.mean())


def _search_args(tm: TerrainMap, cfg: PlannerConfig) -> tuple[FootprintChecker, SearchParams, np.ndarray, np.ndarray]:
    """Checker and search parameters as plan_leader_path resolves them for the paper's constants.

    With V = 40 m/s and n = 1.5 the overload limits exceed 15 deg per step for legs of 250-400 m, so the per-step
    limits are the configured 15 deg.
    """
    step = cfg.step_m if cfg.step_m is not None else 400.0
    checker = FootprintChecker(tm, R_SAFE, max(F1.extent_m, F2.extent_m), 5.0 if tm.dem is not None else 2.5)
    prm = search_params(cfg, tm, step, cfg.dpsi_step_max_rad, cfg.dtheta_step_max_rad)
    return checker, prm, np.array(cfg.start_m), np.array(cfg.goal_m)


SEARCHES = [
    ("random", {"cost_c_m": 0.0}),
    ("random", {"cost_c_m": 300.0, "m_psi": 2}),
    ("random", {"cost_c_m": 100.0, "expansion_batch": 1}),
    ("random", {"cost_c_m": 400.0, "expansion_batch": 16, "step_m": 250.0}),
    ("default", {"cost_c_m": 200.0, "start_m": (1700.0, 120.0, 1900.0), "goal_m": (300.0, 100.0, 100.0)}),
    ("dem", {"cost_c_m": 50.0, "start_m": (0.0, 320.0, 0.0), "goal_m": (1900.0, 300.0, 1800.0)}),
]


@pytest.mark.parametrize(("map_name", "kw"), SEARCHES)
def test_compiled_search_matches_numpy(map_name: str, kw: dict[str, object]) -> None:
    tm = MAPS[map_name]()
    cfg = PlannerConfig(**kw)  # type: ignore[arg-type]
    checker, prm, start, goal = _search_args(tm, cfg)
    psi0 = math.atan2(-(goal[2] - start[2]), goal[0] - start[0])
    shapes = {1: F1, 2: F2}
    fast = sparse_astar(checker, shapes, start, goal, 0.0, psi0, prm)
    ref = sparse_astar_numpy(checker, shapes, start, goal, 0.0, psi0, prm)
    assert np.array_equal(fast.waypoints_m, ref.waypoints_m)
    assert np.array_equal(fast.raw_formation, ref.raw_formation)
    assert np.array_equal(fast.psi_rad, ref.psi_rad) and np.array_equal(fast.theta_rad, ref.theta_rad)
    assert (fast.cost, fast.expansions, fast.footprint_tests) == (ref.cost, ref.expansions, ref.footprint_tests)
    assert fast.expansions > 10


@pytest.mark.parametrize(
    ("kw", "reason"),
    [
        ({"max_expansions": 300, "cost_c_m": 400.0}, "expansion_limit"),
        ({"start_m": (100.0, 100.0, 1000.0), "goal_m": (1900.0, 100.0, 1000.0)}, "blocked"),
    ],
)
def test_compiled_search_fails_like_numpy(kw: dict[str, object], reason: str) -> None:
    tm = default_map()
    cfg = PlannerConfig(**kw)  # type: ignore[arg-type]
    checker, prm, start, goal = _search_args(tm, cfg)
    psi0 = math.atan2(-(goal[2] - start[2]), goal[0] - start[0])
    errs = []
    for fn in (sparse_astar, sparse_astar_numpy):
        with pytest.raises(PlanningError) as info:
            fn(checker, {1: F1, 2: F2}, start, goal, 0.0, psi0, prm)
        errs.append(info.value)
    assert [e.reason for e in errs] == [reason, reason]
    assert str(errs[0]) == str(errs[1])


def test_compiled_search_grows_its_tables(monkeypatch: pytest.MonkeyPatch) -> None:
    """With the up-front room cut to the minimum the node table, closed flags and bin table grow: same search."""
    import planner.sparse_astar as sa

    tm = default_map()
    cfg = PlannerConfig(cost_c_m=400.0)
    checker, prm, start, goal = _search_args(tm, cfg)
    psi0 = math.atan2(-(goal[2] - start[2]), goal[0] - start[0])
    ref = sparse_astar_numpy(checker, {1: F1, 2: F2}, start, goal, 0.0, psi0, prm)
    monkeypatch.setattr(sa, "_PREALLOC_NODES", 1)
    monkeypatch.setattr(sa, "_BIN_SLOTS", 16)
    grown = sparse_astar(checker, {1: F1, 2: F2}, start, goal, 0.0, psi0, prm)
    assert np.array_equal(grown.waypoints_m, ref.waypoints_m)
    assert (grown.expansions, grown.footprint_tests) == (ref.expansions, ref.footprint_tests)
    assert grown.expansions * 15 > 16384  # more nodes than the minimum room: the table had to grow
