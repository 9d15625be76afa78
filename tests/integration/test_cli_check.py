"""`formflight check` says OK only for what `run` can fly; bad input anywhere is exit 2 with one line."""

from __future__ import annotations

from pathlib import Path

import pytest
from cli_helpers import edited, one_line_error  # type: ignore[import-not-found]

from scenarios import SCENARIO_DIR
from sim.cli import main

S1 = SCENARIO_DIR / "paper_scenario1.toml"
MISSION = SCENARIO_DIR / "paper_mission.toml"
GOAL = "goal_m = [2000.0, 100.0, 2000.0]"


def test_check_plans_the_mission_and_estimates_the_cost(capsys):
    assert main(["check", str(MISSION)]) == 0
    out = capsys.readouterr().out
    assert "plan      7 legs (1 in F2), length 2828 m" in out and "flight 70.7 s" in out
    assert "cost      1,415 steps x 7 UAVs" in out and out.strip().endswith("OK")


def test_check_quick_says_it_did_not_plan(capsys):
    assert main(["check", str(MISSION), "--quick"]) == 0
    out = capsys.readouterr().out
    assert "plan      not checked (--quick)" in out and "cost      at least" in out


@pytest.mark.parametrize(
    ("goal", "reason"),
    [
        ("goal_m = [1116.7, 100.0, 883.3]", "goal_in_terrain"),  # inside the first cylinder (r 120 m, 600 m high)
        ("goal_m = [1201.5, 100.0, 798.5]", "goal_in_terrain"),  # on top of an 800 m ridge peak
        ("goal_m = [2500.0, 100.0, 2000.0]", "goal_out_of_bounds"),
    ],
    ids=["cylinder", "peak", "outside_box"],
)
def test_check_refuses_an_impossible_goal(tmp_path, capsys, goal, reason):
    assert main(["check", edited(tmp_path, MISSION, GOAL, goal)]) == 2
    err = one_line_error(capsys)
    assert f"no leader path ({reason})" in err and "goal" in err


def test_check_refuses_a_blocked_map(tmp_path, capsys):
    wall = "".join(
        f"\n[[terrain.cylinders]]\nx_m = 1000.0\nz_m = {z:.1f}\nradius_m = 120.0\nheight_m = 600.0\n"
        for z in range(0, 2001, 200)
    )
    p = edited(tmp_path, MISSION, '[terrain]\nmap = "paper-default"', '[terrain]\nmap = "custom"' + wall)
    assert main(["check", p]) == 2
    assert "no leader path (blocked)" in one_line_error(capsys)


def test_check_and_run_refuse_a_plan_without_goal(tmp_path, capsys):
    p = edited(tmp_path, MISSION, GOAL, "")
    assert main(["check", p]) == 2
    assert "planner.goal_m is required when leader.path = 'plan'" in one_line_error(capsys)
    out = tmp_path / "out"
    assert main(["run", p, "--out", str(out), "--no-figures"]) == 2
    one_line_error(capsys)
    assert not out.exists()


@pytest.mark.parametrize(
    ("old", "new", "needle"),
    [
        ("[[schedule]]\nt_s = 0.0", "[[schedule]]\nt_s = true", "schedule[0].t_s = true: a boolean is not a number"),
        ("speed_mps = 40.0", "speed_mps = true", "leader.speed_mps = true"),
        ("speed_mps = 40.0", "speed_mps = 4.0", "[10, 150] m/s"),
        ("k2 = 5e-5", "k2 = inf", "controller.ppfc.k2 = inf: not a finite number"),
        ("dt_s = 0.05 ", "dt_s = 1e-6 ", "scenario.dt_s = 1e-06: outside the allowed range"),
        ("alt_m = 488.0", "alt_m = 9223372036854775807", "origin.alt_m"),
        ('name = "paper-scenario-1"', 'name = ""', "scenario.name = '': empty"),
        ("[[schedule]]", "[schedule]", "[[schedule]] (double brackets)"),
        ("[output]", "[jsbsim]\nwind_ned_mps = [nan, 0.0, 0.0]\n\n[output]", "jsbsim.wind_ned_mps[0] = nan"),
    ],
    ids=["t_bool", "speed_bool", "speed_slow", "k2_inf", "dt_tiny", "alt_huge", "name_empty", "schedule_table",
         "wind_nan"],
)
def test_check_and_run_refuse_nonsense(tmp_path, capsys, old, new, needle):
    p = edited(tmp_path, S1, old, new)
    assert main(["check", p]) == 2
    assert needle in one_line_error(capsys)
    out = tmp_path / "out"
    assert main(["run", p, "--model", "jsbsim", "--out", str(out), "--no-figures"]) == 2
    assert needle in one_line_error(capsys)
    assert not out.exists()


def test_run_too_large_for_memory_is_refused_before_it_starts(tmp_path, capsys):
    p = edited(tmp_path, S1, "dt_s = 0.05 ", "dt_s = 0.0001 ")
    out = tmp_path / "out"
    assert main(["run", p, "--duration", "600", "--out", str(out)]) == 2
    err = one_line_error(capsys)
    assert "GB of memory" in err and "6,000,001 steps x 7 UAVs" in err
    assert not out.exists()


def test_duration_override_validated_like_the_file(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["run", str(S1), "--duration", "inf", "--out", str(out)]) == 2
    assert "duration" in one_line_error(capsys)
    assert not out.exists()


def test_utf8_bom_file_checks(tmp_path, capsys):
    p = tmp_path / "bom.toml"
    p.write_bytes(b"\xef\xbb\xbf" + S1.read_bytes())
    assert main(["check", str(p)]) == 0
    assert capsys.readouterr().out.strip().endswith("OK")


def test_export_to_a_directory_is_bad_input(tmp_path, capsys):
    run_dir = tmp_path / "r"
    assert main(["run", str(S1), "--duration", "2", "--no-figures", "--out", str(run_dir)]) == 0
    capsys.readouterr()
    target = tmp_path / "exports"
    target.mkdir()
    assert main(["export", str(run_dir), "--format", "kml", "--out", str(target)]) == 2
    err = one_line_error(capsys)
    assert "is a directory" in err and "run.kml" in err
    assert list(target.iterdir()) == []  # no temporary file left behind, none named in the message
    assert not any(p.name.startswith(".") for p in tmp_path.iterdir())


@pytest.mark.jsbsim
def test_check_trims_a_6dof_scenario(capsys):
    assert main(["check", str(S1), "--model", "jsbsim"]) == 0
    assert "6-DOF     formflight_uav: 7 UAVs trimmed" in capsys.readouterr().out


@pytest.mark.jsbsim
@pytest.mark.parametrize(
    ("old", "new", "needle"),
    [
        ("[terrain]", '[jsbsim]\naircraft = "cessna"\n\n[terrain]',
         "available: J3Cub, c172p, c172r, c182, formflight_uav"),
        ("speed_mps = 40.0", "speed_mps = 80.0", "trim failed for UAV 0"),
    ],
    ids=["unknown_aircraft", "trim_failure"],
)
def test_check_refuses_what_the_6dof_model_cannot_fly(tmp_path, capsys, old, new, needle):
    p = Path(edited(tmp_path, S1, old, new))
    p.write_text(p.read_text().replace('model = "point-mass"', 'model = "jsbsim"', 1))
    assert main(["check", str(p)]) == 2
    assert needle in one_line_error(capsys)



def test_check_refuses_a_start_under_the_terrain(tmp_path, capsys):
    p = edited(tmp_path, S1, "position_m = [0.0, 100.0, 0.0]", "position_m = [0.0, -50.0, 0.0]")
    assert main(["check", p]) == 2
    assert "the start is under the terrain: UAV 6 starts 79.0 m below the surface at x=-90 m" in one_line_error(capsys)


def test_check_refuses_a_start_in_a_collision(tmp_path, capsys):
    offsets = "[[-30.0, 0.0, -30.0], [-30.0, 0.0, -29.0], [-60.0, 0.0, 45.0], [-60.0, 20.0, 0.0], " \
              "[-60.0, 0.0, -45.0], [-90.0, -20.0, 0.0]]"
    p = edited(tmp_path, S1, 'initial = "F1"', f"initial_offsets_m = {offsets}")
    Path(p).write_text(Path(p).read_text().replace('type = "ppfc"', 'type = "dsfc"'))  # no p bound for 30 m errors
    assert main(["check", p]) == 2
    assert "the start is a collision: UAVs 1 and 2 start within 1.00 m" in one_line_error(capsys)


def test_check_reports_planner_settings_it_cannot_plan_with(tmp_path, capsys):
    p = edited(tmp_path, MISSION, "y_max_m = 400.0", "y_max_m = 400.0\nclosed_angle_deg = 0.01")
    assert main(["check", p]) == 2
    assert "planner: planner.closed_xyz_m=20 / planner.closed_angle_deg=0.01 are too fine" in one_line_error(capsys)


def test_a_deadline_after_the_end_of_the_run_is_warned_and_reported(tmp_path, capsys):
    short = edited(tmp_path, S1, "duration_s = 30.0", "duration_s = 5.0")
    assert main(["check", short]) == 0
    err = capsys.readouterr().err
    assert "F2 commanded at 0 s has its deadline 10 s after the end of the run (5 s)" in err
    out = tmp_path / "run"
    assert main(["run", short, "--out", str(out), "--no-figures"]) == 0
    import json

    s = json.loads((out / "summary.json").read_text())
    assert s["requirements_met"] is True and s["requirements"]["formed_by_deadline"] is None
    assert s["requirements_not_judged"] == ["F2 commanded at 0 s not formed when the run ended at 5 s, before its "
                                            "deadline 10 s"]
    assert "not judged: F2 commanded at 0 s" in capsys.readouterr().out
    assert main(["check", str(S1)]) == 0 and "deadline" not in capsys.readouterr().err


def test_check_takes_the_overrides_run_takes(capsys):
    """`check --set/--seed/--controller/--duration` checks what `run` with the same options would fly."""
    assert main(["check", str(S1), "--quick", "--set", "controller.ppfc.p_per_s=0.8", "--seed", "7",
                 "--controller", "dsfc", "--duration", "12"]) == 0
    out = capsys.readouterr().out
    assert "seed=7" in out and "duration=12 s" in out and "controller DSFC" in out
    assert main(["check", str(S1), "--quick", "--set", "controller.ppfc.p_per_s=0.8"]) == 0
    assert "p_per_s=0.8" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("spec", "needle"),
    [
        ("controller.ppfc.p_per_s=nan", "controller.ppfc.p_per_s = nan: not a finite number"),
        ("nosuchsection.x=1", "nosuchsection: unknown key"),
        ("controller.ppfc.p_per_s", "expected KEY=VALUE"),
        ("followers.initial=offsets", "followers.initial = 'offsets' needs followers.initial_offsets_m"),
        # a section only the override names, and a short list given on the command line: blamed on the --set
        ("formation.safety_distance_m=5", "(--set formation.safety_distance_m): formation: unknown key"),
        ("leader.position_m=[0,150]", "(--set leader.position_m): leader.position_m[2]: required but missing; give "
                                      "it in the --set value"),
    ],
)
def test_check_refuses_a_bad_override_in_one_line(capsys, spec, needle):
    assert main(["check", str(S1), "--quick", "--set", spec]) == 2
    assert needle in one_line_error(capsys)


# a straight leader path (paper scenario 1: from (0, 100, 0) along +x at 40 m/s for 30 s) and the terrain on its way
DEFAULT_MAP = '[terrain]\nmap = "paper-default"'
BOX = DEFAULT_MAP + "\n\n[[terrain.boxes]]\nx_min_m = 600.0\nx_max_m = 700.0\nz_min_m = -50.0\nz_max_m = 50.0\n" \
    "height_m = 150.0\n"
# a steep peak beside the path: 169 m high at z = 25 m (U3's slot in F2), 0.1 m at the leader's z = 0
PEAK = DEFAULT_MAP + "\n\n[[terrain.peaks]]\nx_m = 600.0\nz_m = 45.0\nheight_m = 1000.0\nsigma_x_m = 15.0\n" \
    "sigma_z_m = 15.0\n"
FIX = 'change leader.psi_deg or leader.theta_deg, or use leader.path = "plan"'


def strike(tmp_path: Path, scenario: str, capsys: pytest.CaptureFixture[str]) -> str:
    """Fly the scenario: `run` exits 1 with a terrain strike; its detail line."""
    import json

    out = tmp_path / "run"
    assert main(["run", scenario, "--out", str(out), "--no-figures"]) == 1
    capsys.readouterr()
    s = json.loads((out / "summary.json").read_text())
    assert s["outcome"] == "terrain_strike"
    return str(s["outcome_detail"])


def test_check_refuses_a_straight_leader_into_a_box(tmp_path, capsys):
    """The leader's straight path meets the box at x = 600 m (t = 15 s): exit 2 where `run` strikes it."""
    p = edited(tmp_path, S1, DEFAULT_MAP, BOX)
    for quick in ([], ["--quick"]):
        assert main(["check", p, *quick]) == 2
        err = one_line_error(capsys)
        assert ("the straight leader path meets the terrain at t=15.00 s: the leader (UAV 0) is 50.0 m below the "
                "surface at x=600 m, z=0 m, so `run` would end in a terrain strike; raise leader.position_m y by more "
                "than 50.0 m (the deepest point of the run) with a margin, " + FIX) in err
    assert strike(tmp_path, p, capsys).startswith("UAV 0 hit the terrain at t=15.00 s, x=600 m, z=0 m")
    assert main(["check", p, "--duration", "14.9"]) == 0  # a run that ends before the box (x = 596 m) flies clear
    assert "path      straight for 14.9 s (299 steps)" in capsys.readouterr().out


def test_check_passes_the_same_scenario_turned_away_from_the_box(tmp_path, capsys):
    p = edited(tmp_path, S1, DEFAULT_MAP, BOX)
    Path(p).write_text(Path(p).read_text().replace("psi_deg = 0.0", "psi_deg = 30.0", 1))  # 30 deg left, -z
    assert main(["check", p]) == 0
    cap = capsys.readouterr()
    assert ("path      straight for 30 s (601 steps), formation slots included: lowest 87.9 m above the terrain "
            "(UAV 3's slot in F2 at t=3.75 s)\n") in cap.out  # the base terrain's bumps; the box is 300 m off the path
    assert cap.out.strip().endswith("OK") and cap.err == ""


def test_check_refuses_a_follower_slot_through_a_peak_the_leader_clears(tmp_path, capsys):
    p = edited(tmp_path, S1, DEFAULT_MAP, PEAK)
    assert main(["check", p]) == 2
    err = one_line_error(capsys)
    assert ("meets the terrain at t=16.25 s: UAV 3's slot in F2 is 8.4 m below the surface at x=590 m, z=25 m (the "
            "leader 95.6 m above it), so `run` would end in a terrain strike; raise leader.position_m y by more than "
            "69.1 m (the deepest point of the run) with a margin") in err
    assert strike(tmp_path, p, capsys).startswith("UAV 3 hit the terrain at t=16.25 s, x=590 m, z=25 m")
    # the fix it names: 69.2 m higher (more than 69.1 m) the slots clear the peak; the margin is the user's
    lifted = Path(p).read_text().replace("position_m = [0.0, 100.0, 0.0]", "position_m = [0.0, 169.2, 0.0]", 1)
    Path(p).write_text(lifted)
    assert main(["check", p]) == 0
    assert "lowest 0.2 m above the terrain (UAV 3's slot in F2 at t=16.50 s)" in capsys.readouterr().out


def test_check_of_a_planned_mission_has_no_straight_path_line(capsys):
    """The planner keeps the formation's footprint clear of the terrain: a planned path is not scanned again."""
    assert main(["check", str(MISSION)]) == 0
    assert "path      " not in capsys.readouterr().out


def test_check_names_the_lower_of_two_stacked_slots(tmp_path, capsys):
    """U6's F2 slot moved under U4's (same x, z; 20 m lower), F2 from the start: a box top at y = 90 m is met by
    U6 alone (the terrain is queried once for the two: each still gets its own clearance).
    """
    low_box = BOX.replace("height_m = 150.0", "height_m = 90.0")
    p = edited(tmp_path, S1, DEFAULT_MAP, low_box)
    text = Path(p).read_text()
    f2 = "[-60.0, 0.0, -25.0], [-90.0, 0.0, 0.0]]"
    assert f2 in text and 'initial = "F1"' in text
    text = text.replace(f2, "[-60.0, 0.0, -25.0], [-60.0, -20.0, 0.0]]", 1)
    Path(p).write_text(text.replace('initial = "F1"', 'initial = "F2"', 1))
    assert main(["check", p]) == 2
    assert ("meets the terrain at t=16.50 s: UAV 6's slot in F2 is 10.0 m below the surface at x=600 m, z=0 m (the "
            "leader 10.0 m above it)") in one_line_error(capsys)
    assert strike(tmp_path, p, capsys).startswith("UAV 6 hit the terrain at t=16.50 s, x=600 m, z=0 m")


def test_check_warns_when_the_plans_switch_deadlines_come_before_ts(capsys):
    """A plan-added switch is due one transition leg (step_m / speed) after its command: with step_m = 50 m at
    40 m/s that is 1.25 s, before T_s = 10 s; run then misses it (exit 3). check says so; the default plan does not."""
    assert main(["check", str(SCENARIO_DIR / "paper_mission.toml"), "--set", "planner.step_m=50"]) == 0
    err = capsys.readouterr().err
    assert "planner.step_m / leader.speed_mps = 1.25 s), before controller.ppfc.ts_s = 10 s" in err
    assert "raise planner.step_m to >= 400 m or lower ts_s" in err
    assert main(["check", str(SCENARIO_DIR / "paper_mission.toml")]) == 0
    assert "transition leg" not in capsys.readouterr().err


def test_check_warns_when_the_link_range_is_shorter_than_the_slots(capsys):
    """datalink.range_m below a slot's distance from the leader: check said OK while every packet to that follower
    was lost to range (the review). It warns, naming the farthest slot and the range that reaches it; exit 0."""
    demo = str(SCENARIO_DIR / "datalink_demo.toml")
    assert main(["check", demo, "--set", "datalink.range_m=60"]) == 0
    err = capsys.readouterr().err
    assert "datalink.range_m = 60 m is shorter than the slots of 4 follower(s) in F1 (UAV 6 92.2 m" in err
    assert "raise datalink.range_m above 92 m" in err
    assert main(["check", demo]) == 0
    assert "datalink.range_m" not in capsys.readouterr().err


PLAN_18M = """
[scenario]
name = "plan-18m"
[leader]
position_m = [0, 100, 0]
speed_mps = 40
path = "plan"
[followers]
initial = "F1"
[formations.F1]
offsets_m = [[-30, 0, -30], [-30, 0, 30], [-60, 0, 0]]
[formations.F2]
offsets_m = [[-30, 0, -12], [-30, 0, 12], [-60, 0, 0]]
[[schedule]]
t_s = 0
formation = "F1"
[terrain]
map = "flat"
[[terrain.cylinders]]
x_m = 1000
z_m = 0
radius_m = 80
height_m = 300
[planner]
goal_m = [2000, 100, 0]
"""


def test_check_bounds_p_over_the_plans_formation_switches(tmp_path, capsys):
    """Starting in F1, the schedule alone asks nothing of p; the plan's F1 -> F2 switch moves two slots by 18 m,
    which needs p >= 0.5595 1/s at ts_s = 10 s: check states that bound and warns for p = 0.3 (run then misses
    the switch's deadline, exit 3), but not for the default 0.6."""
    p = tmp_path / "plan.toml"
    p.write_text(PLAN_18M)
    assert main(["check", str(p), "--set", "controller.ppfc.p_per_s=0.3"]) == 0
    cap = capsys.readouterr()
    assert "plan: p >= 0.5595 1/s for ts_s=10 over its 3 formation commands (worst |e0| 18 m)" in cap.out
    assert "is below the plan's bound 0.5595 1/s" in cap.err and "raise p_per_s to at least 0.56" in cap.err
    assert main(["check", str(p)]) == 0
    assert "below the plan's bound" not in capsys.readouterr().err
    # a ts_s no allowed p reaches: the fix is a longer ts_s, not a p the schema refuses
    assert main(["check", str(p), "--set", "controller.ppfc.ts_s=0.05", "--set", "controller.ppfc.p_per_s=60",
                 "--set", "planner.step_m=200"]) == 0
    err = capsys.readouterr().err
    assert "no p_per_s up to 100 reaches it: allow ts_s >= " in err and "raise p_per_s" not in err, err


def test_a_settling_time_no_allowed_p_reaches_asks_for_a_longer_one(capsys):
    """ts_s = 0.05 s would need p = 114 1/s, beyond the allowed 100: the fix offered is a longer ts_s, not a p the
    schema refuses next."""
    assert main(["check", str(S1), "--set", "controller.ppfc.ts_s=0.05"]) == 2
    err = one_line_error(capsys)
    assert "above the largest p_per_s (100); allow ts_s >= 0.058 s" in err and "raise p_per_s" not in err


def test_check_warns_when_a_schedule_change_swaps_two_followers_sides(tmp_path, capsys):
    """readme_v's V -> tight V keeps every follower on its side: no warning. Swapping two slots' sides in the
    second formation sends their paths through each other: check warns (such a run collided)."""
    assert main(["check", "readme_v", "--quick"]) == 0
    assert "come within" not in capsys.readouterr().err
    from sim.scenario import load_scenario

    scn = load_scenario("readme_v")
    last = scn.schedule[-1].formation
    swapped = [list(o) for o in scn.formations.tables()[last].offsets_m]
    swapped[0][2], swapped[1][2] = swapped[1][2], swapped[0][2]
    spec = f"formations.{last}.offsets_m=" + str(swapped).replace(" ", "")
    assert main(["check", "readme_v", "--quick", "--set", spec, "--set", "controller.ppfc.p_per_s=0.9"]) == 0
    err = capsys.readouterr().err
    assert f"-> {last} at {scn.schedule[-1].t_s:g} s: U1 and U2, moving straight to their new slots" in err, err
    assert "come within 0.0 m of each other" in err
