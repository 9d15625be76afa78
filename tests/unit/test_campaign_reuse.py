"""What a campaign worker reuses between cases: the parsed base scenario and the leader plan per planner input."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from sim.experiments.campaign import reuse
from sim.experiments.campaign.engine import CaseTask, run_case
from sim.experiments.campaign.spec import Case, case_hash
from sim.mission import plan_for
from sim.runner import run_scenario
from sim.scenario import load_scenario, with_overrides

_TIMING = ("wall_time_s", "real_time_factor")


@pytest.fixture(autouse=True)
def _fresh() -> None:
    reuse.clear()


def _summary(out_summary: Any) -> dict[str, Any]:
    s = out_summary.to_json()
    for k in _TIMING:
        s.pop(k, None)
    s["plan"].pop("planning_time_s", None)
    return dict(s)


def test_the_base_is_parsed_once_per_content() -> None:
    base = load_scenario("paper_scenario1").model_dump(mode="python")
    a = reuse.base_scenario(base)
    assert reuse.base_scenario(dict(base)) is a
    other = {**base, "scenario": {**base["scenario"], "duration_s": 7.0}}
    b = reuse.base_scenario(other)
    assert b is not a and b.scenario.duration_s == 7.0 and a.scenario.duration_s != 7.0


def test_no_plan_to_reuse_for_a_straight_leader_or_a_dem() -> None:
    assert reuse.plan_key(load_scenario("paper_scenario1")) is None
    assert reuse.planned_mission(load_scenario("paper_scenario1")) is None
    assert reuse.plan_key(load_scenario("dem_valley")) is None
    assert reuse.plan_key(load_scenario("paper_mission")) is not None


def test_one_plan_per_planner_input() -> None:
    base = load_scenario("paper_mission")
    c0 = with_overrides(base, **{"planner.cost_c_m": 0.0})
    c400 = with_overrides(base, **{"planner.cost_c_m": 400.0})
    c400_dsfc = with_overrides(c400, **{"controller.type": "dsfc", "datalink.latency_ms": 100.0})
    m0, m400, m400b = (reuse.planned_mission(s) for s in (c0, c400, c400_dsfc))
    assert m0 is not None and m400 is not None and m400b is not None
    p0, p400 = m0.plan, m400.plan
    assert p0 is not None and p400 is not None
    assert m400b.plan is p400, "the controller and the datalink do not change the plan: planned once"
    assert p0 is not p400
    assert p0.formation_commands != p400.formation_commands or p0.cost_m != p400.cost_m
    for scn, p in ((c0, p0), (c400, p400)):
        fresh = plan_for(scn)
        assert np.array_equal(p.waypoints_m, fresh.waypoints_m)
        assert p.formation_commands == fresh.formation_commands and p.cost_m == fresh.cost_m
    # a planner setting outside [planner] that the search reads: the leader's speed sets the leg length
    faster = with_overrides(c400, **{"leader.speed_mps": base.leader.speed_mps + 5.0})
    m_fast = reuse.planned_mission(faster)
    assert m_fast is not None and m_fast.plan is not None
    assert m_fast.plan is not p400 and m_fast.plan.step_m != p400.step_m


def test_a_case_on_a_reused_plan_flies_as_a_fresh_run() -> None:
    base = load_scenario("paper_mission")
    data = base.model_dump(mode="python")
    outs = []
    for i, ctrl in enumerate(("ppfc", "dsfc", "ppfc")):
        ov: tuple[tuple[str, Any], ...] = (("controller.type", ctrl), ("planner.cost_c_m", 400.0))
        scn = with_overrides(base, **dict(ov), **{"scenario.seed": 7 + i, "scenario.model": "point-mass"})
        res = run_case(data, CaseTask(Case(i, 0, i, 7 + i, ov, case_hash(scn)), "point-mass", None, None))
        assert res.summary is not None, res.detail
        outs.append((res.summary, run_scenario(scn).summary))
    assert len(reuse._plans) == 1  # the three cases shared one plan
    for cached, fresh in outs:
        assert _summary(cached) == _summary(fresh)
