"""``formflight run``: fly a scenario and write its run directory."""

from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

import click

from sim.cli.common import (
    EXIT_BAD_RUN,
    EXIT_INTERRUPTED,
    check_start,
    controller_option,
    duration_option,
    exit_code,
    fail,
    fmt_rtf,
    fmt_value,
    load_with_options,
    model_option,
    seed_option,
    set_option,
    slug,
    verdict_text,
)
from sim.cli.notice import announce_compiles
from sim.mavlink.config import DEFAULT_PROFILE, PROFILES
from sim.scenario import Scenario, ScenarioError


@click.command()
@click.argument("scenario", required=False)
@controller_option
@model_option
@click.option(
    "--out", "out_dir", type=click.Path(path_type=Path), help="Output directory [runs/<scenario>-<controller>-<model>]."
)
@seed_option
@duration_option
@set_option
@click.option("--figures/--no-figures", default=None, help="Draw the PNG figures [from the file: output.figures].")
@click.option(
    "--compare-controller/--no-compare-controller",
    default=True,
    help="Also fly the other controller (point-mass runs that draw figures only) for the PPFC-vs-DSFC figure and "
    "summary.json's other_controller [on].",
)
@click.option("--mavlink", "mavlink_to", multiple=True, help="Also stream the setpoints live to this MAVLink endpoint.")
@click.option(
    "--mavlink-profile",
    type=click.Choice(PROFILES),
    default=DEFAULT_PROFILE,
    show_default=True,
    help="MAVLink profile of the live stream, as for 'mavlink stream --profile' (see README, MAVLink).",
)
@click.option("--allow-remote", is_flag=True, help="Allow non-loopback MAVLink endpoints.")
def run(
    scenario: str | None,
    controller: str | None,
    model: str | None,
    out_dir: Path | None,
    seed: int | None,
    duration_s: float | None,
    sets: tuple[str, ...],
    figures: bool | None,
    compare_controller: bool,
    mavlink_to: tuple[str, ...],
    mavlink_profile: str,
    allow_remote: bool,
) -> None:
    """Fly SCENARIO (a .toml file or built-in name; default: the paper mission) and write its outputs."""
    announce_compiles()
    from planner.sparse_astar import PlanningError
    from sim.output.rundir import OutputError, check_out_dir, write_run_dir
    from sim.runner import run_scenario

    scn = load_with_options(scenario, sets, controller=controller, model=model, seed=seed, duration_s=duration_s)
    check_start(scn)  # a start under the terrain or in a collision is bad input, as in `check`: nothing flown
    out = out_dir or Path("runs") / f"{slug(scn.name)}-{scn.controller.type}-{scn.scenario.model}"
    try:
        check_out_dir(out, "run")
    except OutputError as exc:
        fail(str(exc))
    draw = scn.output.figures if figures is None else figures
    sinks = _mavlink_sinks(mavlink_to, mavlink_profile, allow_remote, scn) if mavlink_to else ()
    try:
        result = run_scenario(scn, sinks=sinks, progress=sys.stderr.isatty())
        companion = None
        if draw and compare_controller and scn.scenario.model == "point-mass":
            other = "dsfc" if scn.controller.type == "ppfc" else "ppfc"
            companion = run_scenario(scn, controller=other, mission=result.mission)
            result = replace(
                result, summary=replace(result.summary, other_controller=companion.summary.other_controller_brief())
            )
        write_run_dir(out, result, figures=draw, companion=companion)
    except ScenarioError as exc:
        fail(str(exc))
    except OutputError as exc:
        fail(str(exc))
    except PlanningError as exc:
        fail(f"no leader path ({exc.reason}): {exc}")
    except RuntimeError as exc:
        if type(exc).__name__ != "LinkError":
            raise
        fail(f"MAVLink link lost: {exc}; nothing written (an earlier output in --out is unchanged)", EXIT_BAD_RUN)
    except ValueError as exc:
        # the 6-DOF model's input errors: unknown aircraft (lists those available), trim failure (speed, altitude)
        if type(exc).__name__ not in ("ModelLoadError", "TrimError"):
            raise
        fail(str(exc))
    except KeyboardInterrupt:
        fail("interrupted; nothing written (an earlier output in --out is unchanged)", EXIT_INTERRUPTED)
    s = result.summary
    wall_m = s.min_obstacle_distance_m
    beside = "" if wall_m is None else f" ({fmt_value(wall_m, 'm')} beside obstacles)"
    click.echo(
        f"{scn.name}: {verdict_text(s)} | "
        f"{s.controller} on {s.model} | formed {fmt_value(s.formation_time_s, 's')} | "
        f"bound violation {fmt_value(s.max_bound_violation_m, 'm')} | overshoot {fmt_value(s.max_overshoot_m, 'm')} | "
        f"min separation {fmt_value(s.min_separation_m, 'm')} | "
        f"min clearance {fmt_value(s.min_terrain_clearance_m, 'm')}{beside} | RTF {fmt_rtf(s.real_time_factor)}"
    )
    click.echo(f"outputs: {out}")
    for sink in sinks:
        report = getattr(sink, "report", None)
        if report is not None:
            click.echo(f"mavlink: {report.summary()}")
    sys.exit(exit_code([s]))


def _mavlink_sinks(endpoints: tuple[str, ...], profile: str, allow_remote: bool, scn: Scenario) -> tuple[Any, ...]:
    try:
        from sim.mavlink import live_sink_for_run
    except ImportError:
        fail("the MAVLink adapter is not available in this build")
        raise
    try:
        return (live_sink_for_run(list(endpoints), profile=profile, allow_remote=allow_remote, scenario=scn),)
    except (ValueError, OSError) as exc:
        fail(str(exc))
        raise
