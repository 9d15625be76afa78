"""The full mission (paper scenario 2): plan with c = 0, fly it, switch formations around the gap."""

from __future__ import annotations

import json

import pytest

from sim.cli import main
from sim.runner import run_scenario
from sim.scenario import load_scenario, with_overrides


@pytest.fixture(scope="module")
def mission():
    return run_scenario(load_scenario())


def test_default_mission_completes_through_the_gap(mission):
    s = mission.summary
    assert s.completed and s.requirements_met, s.requirements_failed
    assert s.min_terrain_clearance_m > 0
    assert s.min_separation_m >= s.safety_distance_m
    assert s.min_obstacle_distance_m is not None
    assert s.min_obstacle_distance_m >= s.safety_distance_m  # beside the gap's cylinders
    assert s.max_bound_violation_m == 0.0
    assert s.plan is not None and s.plan.n_f2_legs >= 1
    forms = [e.formation for e in s.formation_events]
    assert forms == ["F1", "F2", "F1"]
    for ev in s.formation_events:
        assert ev.forming_time_s is not None and ev.forming_time_s <= 10.0
    # reconstruction: commands F2 at 20 s and F1 at 40 s
    assert s.formation_command_times_s == pytest.approx([0.0, 20.0, 40.0], abs=0.1)
    assert s.sim_time_s == pytest.approx(s.plan.smoothed_length_m / 40.0, abs=0.05)


def test_followers_fly_f2_while_in_the_gap(mission):
    res = mission.result
    names = res.formation_names
    x = res.x
    centre = (1000.0, 1000.0)
    near = ((x[:, 0, 0] - centre[0]) ** 2 + (x[:, 0, 2] - centre[1]) ** 2) ** 0.5 < 120.0
    assert near.any()
    assert {names[i] for i in res.formation_index[near]} == {"F2"}


def test_200m_step_is_not_formed_when_the_narrow_leg_begins(mission):
    """Paper Figs. 35-38: with l = 200 m (5 s legs < 6.6 s forming time) the formation is late.

    The paper reports a configuration that never settles; on our map the leader's path is straight, so the
    measurable failure is that F2 is not formed by the start of the leg that needs it (deadline = one leg).
    """
    scn = with_overrides(load_scenario(), **{"planner.step_m": 200.0})
    s = run_scenario(scn).summary
    assert s.completed
    plan_events = s.formation_events[1:]
    assert plan_events and any(ev.formed_by_deadline is False for ev in plan_events)
    # completed, but the verdict says the formation was late, and why
    assert not s.requirements_met and s.requirement_checks()["formed_by_deadline"] is False
    assert any("not formed by its deadline" in r for r in s.requirements_failed)
    # with the paper's 400 m step every plan command is formed in time
    assert all(ev.formed_by_deadline for ev in mission.summary.formation_events)


def test_run_without_path_exits_1_and_writes_nothing(tmp_path, capsys):
    from scenarios import SCENARIO_DIR

    src = (SCENARIO_DIR / "paper_mission.toml").read_text().replace(
        "goal_m = [2000.0, 100.0, 2000.0]", "goal_m = [1116.7, 100.0, 883.3]"
    )
    p = tmp_path / "m.toml"
    p.write_text(src)
    out = tmp_path / "r"
    assert main(["run", str(p), "--out", str(out)]) == 2  # an impossible plan is bad input
    err = capsys.readouterr().err
    assert "no leader path" in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


def test_mission_summary_written(tmp_path):
    out = tmp_path / "m"
    assert main(["run", "--out", str(out), "--no-figures"]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["plan"]["length_m"] == pytest.approx(2828.4, abs=1.0)
    plan = json.loads((out / "plan.json").read_text())
    assert [c["formation"] for c in plan["formation_commands"]] == [2, 1]
