"""What a campaign worker keeps between the cases it flies: the parsed base scenario and the planned missions.

Every case of a campaign is the same base scenario with a few overrides, and many share their leader plan (a grid
over the datalink or the controller plans the same path every time): parsing the base once per worker, and
planning once per distinct planner input, leaves the results unchanged (both are pure functions of their inputs)
and saves a planned mission's 8-9 ms of A* per case.
"""

from __future__ import annotations

import json
import pickle
import threading
from collections import OrderedDict
from collections.abc import Hashable, Mapping
from typing import Any

from planner.plan import Plan
from sim.mission import Mission, mission_from_plan, plan_for
from sim.scenario import Scenario, parse_scenario

#: distinct leader plans kept per worker (a plan is a few hundred kB at most)
PLAN_CACHE_SIZE = 8

_lock = threading.Lock()
_base: tuple[bytes, Scenario] | None = None
_plans: OrderedDict[Hashable, Plan] = OrderedDict()


def base_scenario(base_data: Mapping[str, Any]) -> Scenario:
    """The validated base scenario of ``base_data``, parsed once per distinct content (the last one kept).

    Keyed on the pickled dict, which tells 1 from 1.0 and True (dict equality would not).
    """
    global _base
    key = pickle.dumps(dict(base_data), protocol=pickle.HIGHEST_PROTOCOL)
    with _lock:
        if _base is not None and _base[0] == key:
            return _base[1]
    scn = parse_scenario(dict(base_data), source="campaign base")
    with _lock:
        _base = (key, scn)
    return scn


def plan_key(scn: Scenario) -> Hashable | None:
    """Everything :func:`sim.mission.plan_for` reads from ``scn``, or None when the plan must not be reused.

    None for a straight leader (no plan), a DEM terrain (its files could change between cases) and a scenario the
    planner refuses (planning it again raises the same one-line error the runner gives).
    """
    if scn.leader.path != "plan" or scn.terrain.dem_path is not None:
        return None
    try:
        pl = scn.planner
        f1, f2 = scn.formation(pl.wide_formation).array(), scn.formation(pl.narrow_formation).array()
        return (
            json.dumps([scn.terrain.model_dump(mode="json"), scn.origin.model_dump(mode="json")], sort_keys=True),
            # repr, not the floats: -0.0 == 0.0 as a key, but not necessarily to the planner
            repr((scn.planner_config(), scn.safety_distance_m, scn.leader.speed_mps, scn.controller.ppfc.ts_s,
                  scn.limits.nz_max, scn.limits.ny_max, scn.g_mps2)),
            f1.shape, f1.tobytes(), f2.shape, f2.tobytes(),
        )
    except (ValueError, KeyError):
        return None


def planned_mission(scn: Scenario) -> Mission | None:
    """The mission of a planned leader, its plan reused across the cases with the same planner input.

    None when the runner should build the mission itself (:func:`plan_key` gives None). A plan reused keeps the
    ``planning_time_s`` it took when it was planned.
    """
    key = plan_key(scn)
    if key is None:
        return None
    with _lock:
        plan = _plans.get(key)
        if plan is not None:
            _plans.move_to_end(key)
    if plan is None:
        plan = plan_for(scn)
        with _lock:
            _plans[key] = plan
            while len(_plans) > PLAN_CACHE_SIZE:
                _plans.popitem(last=False)
    return mission_from_plan(scn, plan)


def clear() -> None:
    """Forget the cached base scenario and plans (tests)."""
    global _base
    with _lock:
        _base = None
        _plans.clear()
