"""What the leader flies and when formations are commanded: a straight reference, or the plan and its switches."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from guidance.leader import LeaderReference, StraightReference
from planner.plan import Plan, plan_leader_path
from planner.sparse_astar import PlanningError
from sim.results import UnflownCommand
from sim.scenario import Scenario
from sim.scenario.schema import in_scenario_keys


@dataclass(frozen=True, slots=True)
class FormationCommand:
    """A formation switch at t_s (from the schedule or the plan)."""

    t_s: float
    formation: str
    #: when the new formation must be formed (plan: the start of the leg that needs it; schedule: t + T_s)
    deadline_s: float | None = None


@dataclass(frozen=True, slots=True)
class Mission:
    """What the leader flies and when formations are commanded; built from the scenario (and planner)."""

    reference: LeaderReference
    commands: tuple[FormationCommand, ...]
    duration_s: float
    plan: Plan | None = None  # planner output when leader.path = "plan"


def commands_not_flown(mission: Mission, n_flown: int) -> tuple[UnflownCommand, ...]:
    """The mission's commands after the first ``n_flown`` (those a run fired, in order): never flown."""
    return tuple(UnflownCommand(c.formation, c.t_s, c.deadline_s) for c in mission.commands[n_flown:])


def build_mission(scn: Scenario) -> Mission:
    """Leader reference and formation commands for a scenario."""
    lead = scn.leader
    ts = scn.controller.ppfc.ts_s
    cmds = tuple(FormationCommand(e.t_s, e.formation, e.t_s + ts) for e in scn.schedule)
    if lead.path == "straight":
        ref = StraightReference(
            lead.position_m, lead.speed_mps, math.radians(lead.theta_deg), math.radians(lead.psi_deg)
        )
        assert scn.scenario.duration_s is not None
        return Mission(ref, cmds, scn.scenario.duration_s)
    return planned_mission(scn)


def plan_for(scn: Scenario, *, cost_c_m: float | None = None, step_m: float | None = None) -> Plan:
    """Run the sparse A* planner on the scenario's terrain, formations and limits.

    Raises planner.sparse_astar.PlanningError (with ``reason``) when no path exists; its message, and that of a
    ValueError for settings the planner refuses, names the scenario keys (planner.closed_angle_deg, not the
    planner's closed_angle_rad).
    """
    pl = scn.planner
    cfg = scn.planner_config(cost_c_m=cost_c_m, step_m=step_m)
    try:
        return plan_leader_path(
            scn.terrain_map(),
            cfg,
            f1_offsets_m=scn.formation(pl.wide_formation).array(),
            f2_offsets_m=scn.formation(pl.narrow_formation).array(),
            safety_distance_m=scn.safety_distance_m,
            speed_mps=scn.leader.speed_mps,
            ts_s=scn.controller.ppfc.ts_s,
            nz_max=scn.limits.nz_max,
            ny_max=scn.limits.ny_max,
            g_mps2=scn.g_mps2,
        )
    except PlanningError as exc:  # the planner names its own fields: say the scenario keys that set them
        raise PlanningError(exc.reason, in_scenario_keys(str(exc))) from exc
    except ValueError as exc:
        if type(exc) is not ValueError:
            raise
        raise ValueError(in_scenario_keys(str(exc))) from exc


def mission_from_plan(scn: Scenario, plan: Plan) -> Mission:
    """Leader reference = the smoothed plan; commands = the scenario's schedule merged with the plan's switches."""
    names = {1: scn.planner.wide_formation, 2: scn.planner.narrow_formation}
    ts = scn.controller.ppfc.ts_s
    leg_s = plan.step_m / plan.speed_mps  # a transition leg (A-B or C-D) lasts one step
    cmds: dict[float, tuple[str, float]] = {round(e.t_s, 9): (e.formation, e.t_s + ts) for e in scn.schedule}
    if not cmds or min(cmds) > 0.0:
        cmds.setdefault(0.0, (names[1], ts))
    for t_s, f in plan.formation_commands:
        cmds[round(float(t_s), 9)] = (names[int(f)], float(t_s) + leg_s)
    ordered = tuple(FormationCommand(t, *cmds[t]) for t in sorted(cmds))
    duration = scn.scenario.duration_s or plan.reference.duration_s
    return Mission(plan.reference, ordered, duration, plan)


def planned_mission(scn: Scenario, **kw: Any) -> Mission:
    """Plan, then build the mission (used by the runner when leader.path = "plan")."""
    return mission_from_plan(scn, plan_for(scn, **kw))
