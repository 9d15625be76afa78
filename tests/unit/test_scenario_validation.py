"""Nonsense is refused: every number strict, finite and in a stated range; names clean; one-line messages."""

from __future__ import annotations

import copy
import math
import tomllib
import typing
from typing import Any

import pytest
from pydantic import BaseModel

from scenarios import SCENARIO_DIR
from sim.scenario import (
    ScenarioError,
    load_scenario,
    parse_override_value,
    parse_override_values,
    parse_scenario,
    with_overrides,
)
from sim.scenario.budget import MAX_MEMORY_BYTES, run_cost
from sim.scenario.schema import Scenario
from sim.scenario.types import In, Text


@pytest.fixture
def raw() -> dict:
    return tomllib.loads((SCENARIO_DIR / "paper_scenario1.toml").read_text())


@pytest.fixture
def mission_raw() -> dict:
    return tomllib.loads((SCENARIO_DIR / "paper_mission.toml").read_text())


def refused(data: dict, *path_value: Any) -> str:
    d = copy.deepcopy(data)
    *path, value = path_value
    node = d
    for p in path[:-1]:
        node = node.setdefault(p, {}) if isinstance(p, str) else node[p]
    if value is KeyError:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    with pytest.raises(ScenarioError) as exc:
        parse_scenario(d, source="t.toml")
    msg = str(exc.value)
    assert "\n" not in msg and msg.startswith("t.toml: ")
    return msg


# ---- every number of the schema is ranged ------------------------------------------------------------------
def _scalar_leaves(ann: Any) -> list[Any]:
    """The scalar annotations inside ``ann`` (tuple elements, Optional arms), with their Annotated metadata."""
    origin = typing.get_origin(ann)
    if origin is typing.Annotated:
        return [ann]
    args = typing.get_args(ann)
    if args:
        return [leaf for a in args if a is not Ellipsis for leaf in _scalar_leaves(a)]
    return [ann]


def _walk(model: type[BaseModel], prefix: str = "") -> list[tuple[str, Any, tuple[Any, ...]]]:
    out = []
    for name, info in model.model_fields.items():
        key = f"{prefix}{name}"
        sub = [a for a in _scalar_leaves(info.annotation) if isinstance(a, type) and issubclass(a, BaseModel)]
        if sub:
            for m in sub:
                out.extend(_walk(m, key + "."))
            continue
        for leaf in _scalar_leaves(info.annotation):
            if leaf is type(None):
                continue
            base = typing.get_args(leaf)[0] if typing.get_origin(leaf) is typing.Annotated else leaf
            meta = tuple(info.metadata) + tuple(getattr(leaf, "__metadata__", ()))
            out.append((key, base, meta))
    return out


def test_every_number_and_name_of_the_schema_is_constrained():
    from sim.scenario.schema import FormationTable

    leaves = _walk(Scenario) + _walk(FormationTable, "formations.NAME.")
    numbers = [(k, m) for k, base, m in leaves if base in (int, float)]
    strings = [(k, m) for k, base, m in leaves if base is str]
    assert len(numbers) > 60 and len(strings) >= 6  # the walk really reaches the sections
    unranged = [k for k, m in numbers if not any(isinstance(x, In) for x in m)]
    assert unranged == [], f"numbers without an In(lo, hi, unit) range: {unranged}"
    unchecked = [k for k, m in strings if not any(isinstance(x, Text) for x in m)]
    assert unchecked == [], f"strings without a Text check: {unchecked}"


# ---- NaN, infinities, overflow -------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("path", "value", "needle"),
    [
        (("formations", "F1", "offsets_m", 0, 0), math.nan, "formations.F1.offsets_m[0][0] = nan: not a finite"),
        (("formations", "F1", "offsets_m", 0, 0), 1e308, "formations.F1.offsets_m[0][0] = 1e+308: outside"),
        (("controller", "ppfc", "k2"), math.inf, "controller.ppfc.k2 = inf: not a finite number"),
        (("leader", "position_m", 1), -math.inf, "leader.position_m[1] = -inf"),
        (("jsbsim", "wind_ned_mps"), [math.nan, 0.0, 0.0], "jsbsim.wind_ned_mps[0] = nan"),
        (("output", "sample_dt_s"), 2**63, "output.sample_dt_s = 9223372036854775808: outside"),
        (("formations", "formed_tolerance_m"), 2**63, "formations.formed_tolerance_m = 9223372036854775808"),
        (("origin", "alt_m"), 2**63, "origin.alt_m = 9223372036854775808: outside"),
    ],
)
def test_non_finite_and_huge_numbers_are_refused_with_their_range(raw, path, value, needle):
    if path[0] == "formations" and path[1] == "F1":
        raw["formations"]["F1"]["offsets_m"] = [list(map(float, o)) for o in raw["formations"]["F1"]["offsets_m"]]
    msg = refused(raw, *path, value)
    assert needle in msg
    assert "set a value in [" in msg or "set a value in (" in msg


@pytest.mark.parametrize(
    ("path", "value", "rng"),
    [
        (("leader", "speed_mps"), 4.0, "[10, 150] m/s"),
        (("leader", "speed_mps"), 400.0, "[10, 150] m/s"),
        (("scenario", "dt_s"), 1e-6, "[0.0001, 0.1] s"),
        (("origin", "alt_m"), -600.0, "[-500, 9000] m"),
        (("origin", "lat_deg"), 91.0, "[-89, 89] deg"),
        (("origin", "lon_deg"), 200.0, "[-180, 180] deg"),
        (("formations", "formed_tolerance_m"), 0.0, "(0, 100] m"),
        (("jsbsim", "turbulence_severity"), 8, "[0, 7]"),
        (("controller", "ppfc", "delta"), 1.0, "(0, 1)"),
    ],
)
def test_out_of_range_states_the_range(raw, path, value, rng):
    msg = refused(raw, *path, value)
    assert ".".join(path) in msg and rng in msg


# ---- strict types ---------------------------------------------------------------------------------------------
def test_boolean_is_not_a_number(raw):
    msg = refused(raw, "leader", "speed_mps", True)
    assert "leader.speed_mps = true: a boolean is not a number" in msg and "[10, 150] m/s" in msg
    assert "schedule[0].t_s = true" in refused(raw, "schedule", 0, "t_s", True)
    assert "scenario.seed = false" in refused(raw, "scenario", "seed", False)


def test_quoted_number_is_not_a_number(raw):
    msg = refused(raw, "leader", "speed_mps", "40")
    assert "leader.speed_mps = '40': a quoted string is not a number" in msg and "without quotes" in msg


def test_integers_are_strict_and_flags_are_booleans(raw):
    assert "scenario.seed = 1.0: not a whole number" in refused(raw, "scenario", "seed", 1.0)
    assert "jsbsim.turbulence_severity" in refused(raw, "jsbsim", "turbulence_severity", 3.0)
    assert "controller.ppfc.cross_term" in refused(raw, "controller", "ppfc", "cross_term", 1)
    assert "output.figures" in refused(raw, "output", "figures", "yes")


def test_integer_where_a_float_is_wanted_is_fine(raw):
    raw["leader"]["speed_mps"] = 40
    s = parse_scenario(raw)
    assert s.leader.speed_mps == 40.0 and isinstance(s.leader.speed_mps, float)


# ---- names -----------------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("path", "value", "needle"),
    [
        (("scenario", "name"), "", "scenario.name = '': empty"),
        (("scenario", "name"), "run\x1b[2J", "control character U+001B"),
        (("scenario", "name"), "x" * 65, "65 characters, more than 64"),
        (("scenario", "description"), "line\nbreak", "scenario.description"),
        (("jsbsim", "aircraft"), "", "jsbsim.aircraft = '': empty"),
        (("schedule", 0, "formation"), "F\x00", "schedule[0].formation"),
    ],
)
def test_bad_names_are_refused(raw, path, value, needle):
    assert needle in refused(raw, *path, value)


def test_formation_table_name_with_control_character(raw):
    raw["formations"]["F\x07"] = copy.deepcopy(raw["formations"]["F2"])
    assert "formation table name 'F\\x07': holds the control character U+0007" in refused(raw, "scenario", "seed", 0)


# ---- file shape ------------------------------------------------------------------------------------------------
def test_schedule_as_a_single_table_gets_the_double_bracket_hint(raw):
    msg = refused(raw, "schedule", {"t_s": 0.0, "formation": "F2"})
    assert "schedule: a single table [schedule]" in msg and "[[schedule]] (double brackets)" in msg


def test_utf8_bom_is_accepted(tmp_path):
    p = tmp_path / "bom.toml"
    p.write_bytes(b"\xef\xbb\xbf" + (SCENARIO_DIR / "paper_scenario1.toml").read_bytes())
    assert load_scenario(p).name == "paper-scenario-1"


def test_planned_mission_requires_a_goal(mission_raw):
    msg = refused(mission_raw, "planner", "goal_m", KeyError)
    assert "planner.goal_m is required when leader.path = 'plan'" in msg and "goal_m = [" in msg
    mission_raw["planner"]["goal_m"] = [1500.0, 120.0, 1800.0]
    assert parse_scenario(mission_raw).planner_config().goal_m == (1500.0, 120.0, 1800.0)


def test_builtin_planned_scenarios_state_their_goal():
    for name in ("paper_mission", "c172p_mission"):
        assert load_scenario(name).planner.goal_m == (2000.0, 100.0, 2000.0)


# ---- run cost --------------------------------------------------------------------------------------------------
def test_run_too_large_for_memory_is_refused(raw):
    raw["scenario"]["dt_s"] = 1e-4
    raw["output"]["sample_dt_s"] = 0.05
    raw["scenario"]["duration_s"] = 600.0  # 6e6 steps x 7 UAVs
    msg = refused(raw, "scenario", "seed", 0)
    assert "memory" in msg and "6,000,001 steps x 7 UAVs" in msg and "larger scenario.dt_s" in msg


def test_run_cost_scales_with_steps_and_uavs(raw):
    s = parse_scenario(raw)
    c = s.run_cost()
    assert c.steps == 601 and c.n_uav == 7 and not c.duration_is_lower_bound and c.problem() is None
    big = run_cost(30.0, 1e-6, 7)
    assert big.steps == 30_000_001 and big.memory_bytes > MAX_MEMORY_BYTES and "memory" in (big.problem() or "")
    assert run_cost(30.0, 0.05, 1001).memory_bytes > 100 * c.memory_bytes
    jsb = run_cost(30.0, 0.05, 7, model="jsbsim")
    assert jsb.wall_s > c.wall_s  # six physics steps per guidance step per aircraft


def test_run_cost_follows_the_guidance_path(raw):
    """The wall-time estimate is the compiled path's unless scenario.kernel = "numpy" asks for the reference."""
    compiled, reference = run_cost(60.0, 0.05, 7, compiled=True), run_cost(60.0, 0.05, 7)
    assert 10 * compiled.wall_s < reference.wall_s
    d = copy.deepcopy(raw)
    d["scenario"]["kernel"] = "numpy"
    assert parse_scenario(d).run_cost().wall_s == pytest.approx(run_cost(30.0, 0.05, 7).wall_s)
    assert parse_scenario(raw).run_cost().wall_s == pytest.approx(run_cost(30.0, 0.05, 7, compiled=True).wall_s)
    assert "wall time < 0.1 s" in parse_scenario(raw).run_cost().line()  # not "0.0 s"


def test_planned_run_cost_is_a_lower_bound_without_the_plan():
    s = load_scenario("paper_mission")
    c = s.run_cost()
    assert c.duration_is_lower_bound and c.duration_s == pytest.approx(math.dist((0, 100, 0), (2000, 100, 2000)) / 40)
    assert not s.run_cost(75.0).duration_is_lower_bound


# ---- overrides (--set, --duration) validated the same way -------------------------------------------------------
def test_override_values_parse_toml_literals():
    assert parse_override_value("0.5") == 0.5
    assert parse_override_value("true") is True
    assert parse_override_value("ppfc") == "ppfc"
    assert parse_override_value('"a b"') == "a b"
    assert parse_override_value("[0, 5, 0]") == [0, 5, 0]
    assert parse_override_values("[0,5,0],[0,10.5,0]") == [[0, 5, 0], [0, 10.5, 0]]
    assert parse_override_values("0.5, 0.6") == [0.5, 0.6]
    assert parse_override_values('"x,y",z') == ["x,y", "z"]
    for bad in ("[0, 5", "1 2", ""):
        with pytest.raises(ScenarioError):
            parse_override_value(bad)


def test_vector_override_and_bad_overrides(scenario1):
    s = with_overrides(scenario1, **{"jsbsim.wind_ned_mps": parse_override_value("[0, 5, 0]")})
    assert s.jsbsim.wind_ned_mps == (0.0, 5.0, 0.0)
    with pytest.raises(ScenarioError, match=r"jsbsim\.wind_ned_mps\[1\] = nan: not a finite number"):
        with_overrides(scenario1, **{"jsbsim.wind_ned_mps": parse_override_value("[0, nan, 0]")})
    with pytest.raises(ScenarioError, match=r"scenario\.duration_s = inf"):
        with_overrides(scenario1, **{"scenario.duration_s": math.inf})
    with pytest.raises(ScenarioError, match=r"controller\.ppfc\.k2 = '1e-4': a quoted string"):
        with_overrides(scenario1, **{"controller.ppfc.k2": "1e-4"})


def test_sweep_set_varies_a_vector_key(scenario1):
    from sim.experiments.sweep import build_cases, parse_set

    key, values = parse_set("jsbsim.wind_ned_mps=[0,5,0],[0, 10.5, 0]")
    assert key == "jsbsim.wind_ned_mps" and values == [[0, 5, 0], [0, 10.5, 0]]
    cases = build_cases(scenario1, [(key, values)], [0])
    assert [dict(c.overrides)[key] for c in cases] == [[0, 5, 0], [0, 10.5, 0]]
    assert parse_set("controller.type=ppfc,dsfc") == ("controller.type", ["ppfc", "dsfc"])
    with pytest.raises(ScenarioError, match=r"jsbsim\.wind_ned_mps\[0\] = nan"):
        build_cases(scenario1, [parse_set("jsbsim.wind_ned_mps=[nan,0,0]")], [0])
    with pytest.raises(ScenarioError, match=r"--set jsbsim\.wind_ned_mps: override value '\[0,5' is not a TOML"):
        parse_set("jsbsim.wind_ned_mps=[0,5")


def test_planner_settings_that_would_exhaust_memory_or_time(mission_raw):
    msg = refused(mission_raw, "planner", "footprint_raster_m", 0.2)
    assert "planner.footprint_raster_m = 0.2 m: 1e+08 raster cells" in msg and "coarser raster" in msg
    assert "[1, 10000] m" in refused(mission_raw, "planner", "step_m", 1e-3)
    assert "[0.1, 1000] m" in refused(mission_raw, "planner", "check_spacing_m", 1e-6)
    assert "[1, 2000000]" in refused(mission_raw, "planner", "max_expansions", 10**9)


def test_cross_field_nonsense(raw, mission_raw):
    assert "collision_distance_m = 10 m must be below safety_distance_m = 10 m" in refused(
        raw, "formations", "collision_distance_m", 10.0
    )
    assert "leader.theta_deg = 30 is beyond planner.theta_max_deg = 15 deg" in refused(
        mission_raw, "leader", "theta_deg", 30.0
    )
    assert "within 1 m of start_m" in refused(mission_raw, "planner", "goal_m", [0.0, 100.0, 0.5])


def test_origin_whose_area_reaches_the_antimeridian_or_a_pole(raw):
    assert "reaches the antimeridian" in refused(raw, "origin", "lon_deg", 180.0)
    assert "reaches the antimeridian" in refused(raw, "origin", "lon_deg", -179.99)
    raw["leader"]["position_m"] = [0.0, 100.0, 90_000.0]  # 90 km east: reaches 180 deg from 179 deg at 47 N
    assert "reaches the antimeridian" in refused(raw, "origin", "lon_deg", 179.0)
    raw["leader"]["position_m"] = [0.0, 100.0, 0.0]
    assert parse_scenario({**raw, "origin": {"lat_deg": 47.0, "lon_deg": 179.9}}).origin.lon_deg == 179.9


def test_autopilot_rate_must_divide_the_physics_rate(raw):
    raw["scenario"]["model"] = "jsbsim"
    msg = refused(raw, "jsbsim", "autopilot_hz", 50.0)
    assert "jsbsim.autopilot_hz = 50 Hz must divide jsbsim.physics_hz = 120 Hz" in msg


def test_outer_rate_must_divide_the_inner_rate(raw):
    raw["scenario"]["model"] = "jsbsim"
    msg = refused(raw, "jsbsim", "outer_hz", 50.0)
    assert "jsbsim.outer_hz = 50 Hz must divide jsbsim.autopilot_hz = 120 Hz" in msg
    assert "e.g. 60, 40, 30 with 120, or leave it out (30 Hz)" in msg  # the nearest rates that pass, the default
    assert parse_scenario({**raw, "jsbsim": {"outer_hz": 40.0}}).jsbsim.outer_hz == 40.0


def test_numpy_scalars_from_campaign_factors_are_numbers(scenario1):
    import numpy as np

    s = with_overrides(scenario1, **{"scenario.seed": np.int64(7), "controller.ppfc.p_per_s": np.float64(0.7)})
    assert s.scenario.seed == 7 and type(s.scenario.seed) is int and s.controller.ppfc.p_per_s == 0.7
    with pytest.raises(ScenarioError, match=r"scenario\.seed = np\.float64\(3\.0\): not a whole number"):
        with_overrides(scenario1, **{"scenario.seed": np.float64(3.0)})
