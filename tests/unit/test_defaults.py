"""One source of every default: a scenario that sets nothing flies the core records' own defaults.

Each test builds the core object the way the program does (scenario section -> core record, CLI options ->
config) from an empty input and compares it with the core record constructed with no arguments, so a literal
that drifts from the core value in the schema or a CLI option fails here.
"""

from __future__ import annotations

import inspect
import math

import click
import pytest

from guidance.attitude import bank_and_load_factor
from guidance.autopilot import FleetAutopilot
from guidance.constants import G_MPS2
from guidance.ppfc import DsfcParams, PpfcParams
from guidance.saturation import OverloadLimits
from planner.plan import PlannerConfig
from sim.cli.mavlink import _build_config, mavlink
from sim.frames import deg_from_rad
from sim.mavlink import AttitudeMapping, MavlinkConfig
from sim.models.point_mass import PointMassModel
from sim.scenario import Scenario, parse_scenario
from sim.scenario.schema import DsfcSection, JsbsimSection

#: the least a file must say (formations, a schedule, a duration, a goal for the planner); everything else default
MINIMAL = {
    "scenario": {"duration_s": 10.0},
    "formations": {"F1": {"offsets_m": [[-30.0, 0.0, -30.0]]}},
    "schedule": [{"t_s": 0.0, "formation": "F1"}],
    "planner": {"goal_m": [2000.0, 100.0, 2000.0]},
}


@pytest.fixture(scope="module")
def scn() -> Scenario:
    return parse_scenario(MINIMAL, source="minimal.toml")


def test_planner_section_defaults_are_planner_config_defaults(scn: Scenario) -> None:
    got, core = scn.planner_config(), PlannerConfig()
    # start, goal and the initial angles come from [leader] / the file; expansion_batch is not a scenario key
    from_elsewhere = {"start_m", "goal_m", "psi0_rad", "theta0_rad", "expansion_batch"}
    names = [n for n in PlannerConfig.__dataclass_fields__ if n not in from_elsewhere]
    assert len(names) == 14
    for name in names:
        assert getattr(got, name) == getattr(core, name), name


def test_limits_and_controller_defaults_are_the_core_records(scn: Scenario) -> None:
    assert scn.overload_limits() == OverloadLimits()
    assert scn.controller.ppfc.params() == PpfcParams()
    # the "paper-like" DSFC preset is DsfcParams' defaults, "paper-gains" the PPFC's own gains
    assert DsfcSection().params() == DsfcParams()
    gains = DsfcSection(preset="paper-gains").params()
    ppfc = PpfcParams()
    assert (gains.k1_per_s, gains.k3_per_s, gains.tau2_s) == (ppfc.k1, ppfc.k3_per_s, ppfc.tau2_s)


def test_jsbsim_section_defaults_are_the_fleet_constructor_defaults() -> None:
    from sim.models.jsbsim import JsbsimFleetModel

    params = inspect.signature(JsbsimFleetModel).parameters
    section = JsbsimSection()
    # the autopilot rate was 30 Hz in the schema but 40 Hz in the constructor
    for name in ("aircraft", "physics_hz", "autopilot_hz", "outer_hz", "turbulence", "turbulence_severity"):
        assert params[name].default == getattr(section, name), name
    assert tuple(params["wind_ned_mps"].default) == section.wind_ned_mps


def test_gravity_is_one_constant(scn: Scenario) -> None:
    assert scn.g_mps2 == G_MPS2 == 9.8  # the paper's value
    assert OverloadLimits().g_mps2 == AttitudeMapping().g_mps2 == G_MPS2
    from sim.models.jsbsim import JsbsimFleetModel

    for fn in (FleetAutopilot, bank_and_load_factor, PointMassModel, JsbsimFleetModel):
        assert inspect.signature(fn).parameters["g_mps2"].default == G_MPS2, fn


@pytest.mark.parametrize("command", ["export", "stream"])
def test_mavlink_cli_defaults_build_the_default_config(command: str) -> None:
    cmd = mavlink.commands[command]
    ctx = click.Context(cmd)
    kw = {p.name: p.get_default(ctx) for p in cmd.params if isinstance(p, click.Option)}
    cfg, key = _build_config(kw)
    assert key is None
    assert cfg == MavlinkConfig()


@pytest.mark.parametrize("deg", [15.0, 5.0, 45.0, -25.0, 20.0, 80.0, 0.27])
def test_deg_from_rad_reads_the_written_degrees_and_round_trips(deg: float) -> None:
    rad = math.radians(deg)
    assert deg_from_rad(rad) == deg
    assert math.radians(deg_from_rad(rad)) == rad


def test_plain_degrees_would_not_read_15() -> None:
    # why deg_from_rad rounds: the [planner] defaults are radians in PlannerConfig
    assert math.degrees(math.radians(15.0)) != 15.0


def test_the_outer_loops_default_rate() -> None:
    """About 30 Hz, a whole number of inner updates: the same rule for the fleet, the bench and export-system."""
    from sim.models.defaults import OUTER_HZ, default_outer_hz

    assert OUTER_HZ == 30.0
    assert [default_outer_hz(hz) for hz in (120.0, 100.0, 60.0, 40.0, 30.0, 20.0)] == [30.0, 25.0, 30.0, 20.0, 30.0,
                                                                                      20.0]


def test_whole_ratios_and_the_nearest_rates() -> None:
    """The one rate-nesting test (fleet, export-system, setup bench) and the fixes errors offer."""
    from sim.models.defaults import nearest_rates, whole_ratio

    assert [whole_ratio(120.0, r) for r in (120.0, 30.0, 40.0, 50.0, 0.0, float("nan"), 240.0)] == [1, 4, 3, 0, 0,
                                                                                                    0, 0]
    assert whole_ratio(100.0, 100.0 / 3) == 3  # within the relative tolerance
    assert nearest_rates(120.0, 50.0, 3) == [60.0, 40.0, 30.0]
