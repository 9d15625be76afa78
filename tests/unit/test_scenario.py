"""Scenario validation: every bad-input path gives one line naming the field and the fix."""

from __future__ import annotations

import copy
import tomllib

import pytest

from scenarios import SCENARIO_DIR
from sim.scenario import ScenarioError, load_scenario, parse_scenario, with_overrides


@pytest.fixture
def raw() -> dict:
    return tomllib.loads((SCENARIO_DIR / "paper_scenario1.toml").read_text())


def bad(raw: dict, *path_value) -> str:
    d = copy.deepcopy(raw)
    *path, value = path_value
    node = d
    for p in path[:-1]:
        node = node[p]
    if value is KeyError:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    with pytest.raises(ScenarioError) as exc:
        parse_scenario(d, source="t.toml")
    msg = str(exc.value)
    assert "\n" not in msg
    return msg


def test_default_scenario_is_the_paper_mission():
    s = load_scenario()
    assert s.name == "paper-mission" and s.leader.path == "plan" and s.planner.cost_c_m == 0.0


def test_paper_scenario_1():
    s = load_scenario("paper_scenario1")
    assert s.name == "paper-scenario-1"
    assert s.n_followers == 6
    assert s.leader.speed_mps == 40.0
    assert [e.formation for e in s.schedule] == ["F2"]
    assert s.p_min_per_s() == pytest.approx(0.570, abs=1e-3)


def test_unknown_key_suggests_closest(raw):
    d = copy.deepcopy(raw)
    d["leader"]["sped_mps"] = 40.0
    with pytest.raises(ScenarioError, match=r"leader\.sped_mps: unknown key\. Did you mean 'speed_mps'\?"):
        parse_scenario(d)
    d = copy.deepcopy(raw)
    d["controller"]["ppfc"]["k_1"] = 0.1
    with pytest.raises(ScenarioError, match="Did you mean 'k1'"):
        parse_scenario(d)


def test_unknown_section_suggests(raw):
    d = copy.deepcopy(raw)
    d["limts"] = {}
    with pytest.raises(ScenarioError, match="Did you mean 'limits'"):
        parse_scenario(d)


def test_wrong_types(raw):
    assert "leader.speed_mps" in bad(raw, "leader", "speed_mps", "fast")
    assert "scenario.seed" in bad(raw, "scenario", "seed", 1.5)
    assert "controller.ppfc.cross_term" in bad(raw, "controller", "ppfc", "cross_term", "maybe")


def test_non_positive_speed_and_dt(raw):
    m = bad(raw, "leader", "speed_mps", 0.0)
    assert "leader.speed_mps = 0.0" in m and "[10, 150] m/s" in m
    assert "scenario.dt_s" in bad(raw, "scenario", "dt_s", -0.01)


def test_offsets_closer_than_safety_distance(raw):
    d = copy.deepcopy(raw)
    d["formations"]["F2"]["offsets_m"][3] = [-60.0, 0.0, 20.0]  # 5 m from follower 3
    with pytest.raises(ScenarioError, match=r"formations\.F2\.offsets_m: follower 3 and follower 4 are 5\.0 m apart"):
        parse_scenario(d)


def test_p_too_small_says_minimum(raw):
    m = bad(raw, "controller", "ppfc", "p_per_s", 0.5)
    assert "controller.ppfc.p_per_s" in m and "minimum is 0.5700" in m


def test_unknown_controller(raw):
    m = bad(raw, "controller", "type", "mpc")
    assert "controller.type" in m and "'ppfc' or 'dsfc'" in m


def test_schedule_formation_unknown_suggests(raw):
    m = bad(raw, "schedule", [{"t_s": 0.0, "formation": "F2b"}])
    assert "schedule[0].formation" in m and "Did you mean" in m


def test_missing_duration_for_straight_leader(raw):
    assert "scenario.duration_s is required" in bad(raw, "scenario", "duration_s", KeyError)


def test_sample_dt_must_be_multiple_of_dt(raw):
    assert "output.sample_dt_s" in bad(raw, "output", "sample_dt_s", 0.03)


def test_malformed_toml(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text("[scenario\nname = 1\n")
    with pytest.raises(ScenarioError, match="not valid TOML"):
        load_scenario(p)


@pytest.mark.parametrize("table", ["schedule", "terrain.boxes"])
def test_a_repeated_single_bracket_table_suggests_double_brackets(tmp_path, table):
    p = tmp_path / "twice.toml"
    p.write_text(f'[scenario]\nname = "x"\n[{table}]\nt_s = 0.0\n[{table}]\nt_s = 1.0\n')
    with pytest.raises(ScenarioError, match=rf"written \[\[{table.replace('.', '[.]')}\]\] \(double brackets\)"):
        load_scenario(p)


def test_missing_file_suggests_builtin():
    with pytest.raises(ScenarioError, match="Did you mean 'paper_scenario1'"):
        load_scenario("paper_scenario")


def test_overrides_revalidate(scenario1):
    s = with_overrides(scenario1, **{"controller.type": "dsfc"})
    assert s.controller.type == "dsfc"
    with pytest.raises(ScenarioError, match="controller.type"):
        with_overrides(scenario1, **{"controller.type": "pid"})


def test_every_builtin_scenario_is_valid():
    from sim.scenario import builtin_scenarios

    for name in builtin_scenarios():
        load_scenario(name)
