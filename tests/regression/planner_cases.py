"""The planner reference cases: default map (several costs, start/goal pairs), random 2 km maps, the 20 km map."""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from planner.maps import benchmark_map, random_map
from planner.plan import PAPER_F1_OFFSETS_M, PAPER_F2_OFFSETS_M, PAPER_KW, Plan, PlannerConfig, plan_leader_path
from planner.sparse_astar import PlanningError
from planner.terrain import TerrainMap, default_map

REFERENCE_PATH = Path(__file__).resolve().parents[1] / "data" / "planner" / "reference_plans.npz"


@dataclass(frozen=True)
class PlannerCase:
    """One reference plan: a map name ('default', 'random<seed>', 'big') and PlannerConfig overrides."""

    name: str
    map_name: str
    cfg: dict[str, Any] = field(default_factory=dict)


CROSS = ((300.0, 100.0, 100.0), (1700.0, 120.0, 1900.0))

CASES: tuple[PlannerCase, ...] = (
    *(PlannerCase(f"default_c{c:g}", "default", {"cost_c_m": float(c)}) for c in (0, 50, 150, 250, 400, 1000)),
    PlannerCase("default_reverse_c0", "default", {"start_m": (2000.0, 100.0, 2000.0), "goal_m": (0.0, 100.0, 0.0)}),
    PlannerCase(
        "default_reverse_c400",
        "default",
        {"start_m": (2000.0, 100.0, 2000.0), "goal_m": (0.0, 100.0, 0.0), "cost_c_m": 400.0},
    ),
    *(
        PlannerCase(f"default_cross_c{c:g}", "default", {"start_m": CROSS[0], "goal_m": CROSS[1], "cost_c_m": float(c)})
        for c in (0, 400)
    ),
    PlannerCase("default_walled_c0", "default", {"start_m": (100.0, 100.0, 1000.0), "goal_m": (1900.0, 100.0, 1000.0)}),
    PlannerCase(
        "default_low_c200",
        "default",
        {"start_m": (0.0, 60.0, 300.0), "goal_m": (1900.0, 80.0, 1700.0), "cost_c_m": 200.0},
    ),
    PlannerCase("default_step300_c400", "default", {"step_m": 300.0, "cost_c_m": 400.0}),
    PlannerCase("default_batch1_c0", "default", {"expansion_batch": 1}),
    *(
        PlannerCase(f"random{seed}_c{c:g}", f"random{seed}", {"goal_m": (2000.0, 100.0, 2000.0), "cost_c_m": float(c)})
        for seed in (1, 2, 3)
        for c in (0, 300)
    ),
    PlannerCase("big_c0", "big", {"goal_m": (20000.0, 100.0, 20000.0)}),
    PlannerCase("big_c400", "big", {"goal_m": (20000.0, 100.0, 20000.0), "cost_c_m": 400.0}),
)


@functools.lru_cache(maxsize=8)
def case_map(map_name: str) -> TerrainMap:
    """The case's terrain (cached: the planner caches the raster per map object)."""
    if map_name == "default":
        return default_map()
    if map_name == "big":
        return benchmark_map()
    seed = int(map_name.removeprefix("random"))
    return random_map(np.random.default_rng(seed), n_obstacles=12, clear_points_m=((0.0, 0.0), (2000.0, 2000.0)))


def plan_case(case: PlannerCase) -> Plan | PlanningError:
    """Plan the case with the paper's formations and constants; a failure is returned (its reason is compared)."""
    try:
        return plan_leader_path(
            case_map(case.map_name),
            PlannerConfig(**case.cfg),
            f1_offsets_m=PAPER_F1_OFFSETS_M,
            f2_offsets_m=PAPER_F2_OFFSETS_M,
            **PAPER_KW,
        )
    except PlanningError as err:
        return err
