"""The ``formflight`` command line: run, check, scenarios (plus plan, compare, mavlink, reproduce, sweep).

Exit codes: 0 the run completed, 1 it ended badly (any other outcome) or failed, 2 bad input.
"""

from __future__ import annotations

import math
import os
import sys
from pathlib import Path
from typing import Any

import click

from sim.scenario import Scenario, ScenarioError, builtin_scenarios, load_scenario, with_overrides

EXIT_OK, EXIT_BAD_RUN, EXIT_BAD_INPUT = 0, 1, 2


class BadInput(click.ClickException):
    """A user error: printed as one line, exit 2."""

    exit_code = EXIT_BAD_INPUT


def fail(msg: str, code: int = EXIT_BAD_INPUT) -> None:
    """Print ``formflight: error: msg`` and exit with ``code``."""
    click.echo(f"formflight: error: {msg}", err=True)
    sys.exit(code)


def load_or_fail(spec: str | None, **overrides: Any) -> Scenario:
    """Load a scenario (file or built-in name) and apply overrides; bad input exits 2 with one line."""
    try:
        scn = load_scenario(spec)
        return with_overrides(scn, **overrides) if any(v is not None for v in overrides.values()) else scn
    except ScenarioError as exc:
        fail(str(exc))
        raise AssertionError from exc  # unreachable


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="formflight")
def cli() -> None:
    """formflight: fixed-wing UAV formations over terrain (PPFC/DSFC, sparse A*, point-mass and JSBSim 6-DOF)."""


@cli.command()
@click.argument("scenario", required=False)
@click.option("--controller", type=click.Choice(["ppfc", "dsfc"]), help="Formation controller (overrides the file).")
@click.option("--model", type=click.Choice(["point-mass", "jsbsim"]), help="Vehicle model (overrides the file).")
@click.option(
    "--out", "out_dir", type=click.Path(path_type=Path), help="Output directory [runs/<scenario>-<controller>-<model>]."
)
@click.option("--seed", type=click.IntRange(min=0), help="Random seed (overrides the file).")
@click.option(
    "--duration", "duration_s", type=click.FloatRange(min=0, min_open=True), help="Simulated time [s] (overrides)."
)
@click.option("--figures/--no-figures", default=None, help="Draw the PNG figures [from the file: output.figures].")
@click.option(
    "--compare-controller/--no-compare-controller",
    default=True,
    help="Also fly the other controller (point-mass only) for the PPFC-vs-DSFC figure.",
)
@click.option("--mavlink", "mavlink_to", multiple=True, help="Also stream the setpoints live to this MAVLink endpoint.")
@click.option(
    "--mavlink-profile",
    type=click.Choice(["ardupilot", "px4", "px4-attitude", "raw"]),
    default="raw",
    show_default=True,
    help="MAVLink profile of the live stream (see README, MAVLink).",
)
@click.option("--allow-remote", is_flag=True, help="Allow non-loopback MAVLink endpoints.")
def run(
    scenario: str | None,
    controller: str | None,
    model: str | None,
    out_dir: Path | None,
    seed: int | None,
    duration_s: float | None,
    figures: bool | None,
    compare_controller: bool,
    mavlink_to: tuple[str, ...],
    mavlink_profile: str,
    allow_remote: bool,
) -> None:
    """Fly SCENARIO (a .toml file or built-in name; default: the paper mission) and write its outputs."""
    from planner.sparse_astar import PlanningError
    from sim.outputs import OutputError, check_out_dir, write_run_dir
    from sim.runner import run_scenario

    scn = load_or_fail(
        scenario,
        **{
            "controller.type": controller,
            "scenario.model": model,
            "scenario.seed": seed,
            "scenario.duration_s": duration_s,
        },
    )
    out = out_dir or Path("runs") / f"{_slug(scn.name)}-{scn.controller.type}-{scn.scenario.model}"
    try:
        check_out_dir(out)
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
            s = companion.summary
            result.summary["other_controller"] = {
                k: s[k]
                for k in (
                    "controller",
                    "outcome",
                    "formation_time_s",
                    "settling_time_s",
                    "max_overshoot_m",
                    "max_bound_violation_m",
                    "min_separation_m",
                )
            }
        write_run_dir(out, result, figures=draw, companion=companion)
    except ScenarioError as exc:
        fail(str(exc))
    except OutputError as exc:
        fail(str(exc))
    except PlanningError as exc:
        fail(f"no leader path: {exc}", EXIT_BAD_RUN)
    except RuntimeError as exc:
        if type(exc).__name__ != "LinkError":
            raise
        fail(f"MAVLink link lost: {exc}; no output directory written", EXIT_BAD_RUN)
    except ValueError as exc:
        # the 6-DOF model's input errors: unknown aircraft (lists those available), trim failure (speed, altitude)
        if type(exc).__name__ not in ("ModelLoadError", "TrimError"):
            raise
        fail(str(exc))
    except KeyboardInterrupt:
        fail("interrupted; no output directory written", 130)
    s = result.summary
    click.echo(
        f"{scn.name}: {s['outcome']}{' (' + s['outcome_detail'] + ')' if s['outcome_detail'] else ''} | "
        f"{s['controller']} on {s['model']} | formed {_fmt(s['formation_time_s'], 's')} | "
        f"bound violation {s['max_bound_violation_m']:.3g} m | overshoot {s['max_overshoot_m']:.3g} m | "
        f"min separation {s['min_separation_m']:.1f} m | min clearance {s['min_terrain_clearance_m']:.1f} m | "
        f"RTF {s['real_time_factor']}x"
    )
    click.echo(f"outputs: {out}")
    for sink in sinks:
        report = getattr(sink, "report", None)
        if report is not None:
            click.echo(f"mavlink: {report.summary()}")
    sys.exit(EXIT_OK if s["outcome"] == "completed" else EXIT_BAD_RUN)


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


def _fmt(v: float | None, unit: str) -> str:
    return "never" if v is None else f"{v:g} {unit}"


def _slug(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_" else "-" for c in name).strip("-") or "run"


@cli.command()
@click.argument("scenario", required=False)
def check(scenario: str | None) -> None:
    """Validate SCENARIO (file or built-in name) and print what it will run."""
    scn = load_or_fail(scenario)
    for line in describe(scn):
        click.echo(line)
    click.echo("OK")


def describe(scn: Scenario) -> list[str]:
    """Human-readable account of what a scenario will run."""
    from guidance.formation import transition_clearance_m

    s, c, lead = scn.scenario, scn.controller, scn.leader
    lines = [f"scenario  {scn.name}: {s.description}".rstrip(": ")]
    dur = s.duration_s
    steps = "from the plan" if dur is None else f"{int(round(dur / s.dt_s))} steps"
    lines.append(
        f"run       model={s.model}  duration={'plan length / V' if dur is None else f'{dur:g} s'}  "
        f"dt={s.dt_s:g} s ({steps})  seed={s.seed}"
    )
    lines.append(
        f"leader    start {list(lead.position_m)} m, V={lead.speed_mps:g} m/s, theta={lead.theta_deg:g} deg, "
        f"psi={lead.psi_deg:g} deg, path={lead.path}"
    )
    start = scn.followers.initial if scn.followers.initial_offsets_m is None else "explicit offsets"
    lines.append(f"followers {scn.n_followers}, starting at {start} (sigma {scn.followers.initial_sigma_m:g} m)")
    for name in scn.formation_names():
        f = scn.formation(name)
        d, i, j = f.closest_pair()
        lines.append(f"formation {name}: closest pair {d:.1f} m ({'L' if i == 0 else 'F' + str(i)}-F{j})")
    names = scn.formation_names()
    for a in names:
        for b in names:
            if a != b and scn.formation(a).contains(scn.formation(b)):
                dd, i, j = transition_clearance_m(scn.formation(a), scn.formation(b))
                lines.append(f"          {b} lies inside {a} (R31); {a}<->{b} transition clearance >= {dd:.1f} m")
    lines.append(
        f"          safety distance {scn.safety_distance_m:g} m, formed within {scn.formations.formed_tolerance_m:g} m"
    )
    for e in scn.schedule:
        lines.append(f"schedule  t={e.t_s:g} s -> {e.formation}")
    if c.type == "ppfc":
        pp = c.ppfc
        lines.append(
            f"controller PPFC k1={pp.k1:g} k2={pp.k2:g} k3={pp.k3_per_s:g} 1/s tau2={pp.tau2_s:g} s "
            f"varpi0={pp.varpi0_factor:g}|e0| varpi_inf={pp.varpi_inf_m:g} m p={pp.p_per_s:g} 1/s "
            f"l_up/l_down={pp.l_up:g}/{pp.l_down:g} cross_term={pp.cross_term} funnel_reset={pp.funnel_reset}"
        )
        if scn.schedule:
            p_min = scn.p_min_per_s()
            t_env = _envelope_time(scn)
            lines.append(
                f"          p >= {p_min:.4f} 1/s for Ts={pp.ts_s:g} s ({pp.p_bound} bound, worst |e0| "
                f"{scn.worst_initial_error_m():g} m); envelope below {scn.formations.formed_tolerance_m:g} m "
                f"after {_fmt(t_env, 's')}"
            )
    else:
        dp = c.dsfc.params()
        lines.append(
            f"controller DSFC ({c.dsfc.preset}) k1={dp.k1_per_s:g} 1/s k3={dp.k3_per_s:g} 1/s tau2={dp.tau2_s:g} s"
        )
    lim = scn.limits
    lines.append(f"limits    n_x={lim.nx_max:g} n_y={lim.ny_max:g} n_z={lim.nz_max:g} ({lim.saturation})")
    lines.append(f"terrain   {scn.terrain.map}")
    return lines


def _envelope_time(scn: Scenario) -> float | None:
    """When l_up * varpi(t) of the worst channel drops below the formed tolerance."""
    pp = scn.controller.ppfc
    e0 = scn.worst_initial_error_m()
    w0 = max(pp.varpi0_factor * e0, pp.varpi0_min_m)
    tol = scn.formations.formed_tolerance_m / pp.l_up
    if tol <= pp.varpi_inf_m:
        return None
    return math.log((w0 - pp.varpi_inf_m) / (tol - pp.varpi_inf_m)) / pp.p_per_s if w0 > tol else 0.0


@cli.command()
def scenarios() -> None:
    """List the built-in scenarios."""
    for name, path in builtin_scenarios().items():
        try:
            desc = load_scenario(path).scenario.description
        except ScenarioError as exc:
            desc = f"(invalid: {exc})"
        click.echo(f"{name:28s} {desc}")


def _register_optional() -> None:
    """Subcommands that live in their own modules (planner, comparison, MAVLink, reproduction)."""
    import importlib

    for module, attr in (
        ("sim.cli_plan", "plan"),
        ("sim.cli_compare", "compare"),
        ("sim.cli_mavlink", "mavlink"),
        ("sim.cli_reproduce", "reproduce"),
        ("sim.cli_sweep", "sweep"),
        ("sim.cli_export", "export"),
    ):
        try:
            mod = importlib.import_module(module)
        except ModuleNotFoundError as exc:
            if exc.name == module:
                continue
            raise
        cli.add_command(getattr(mod, attr))


_register_optional()


def main(argv: list[str] | None = None) -> int:
    """Console entry point: one-line errors for bad usage (exit 2), no tracebacks for user errors."""
    try:
        cli.main(args=argv, prog_name="formflight", standalone_mode=False)
    except click.exceptions.NoArgsIsHelpError as exc:  # pragma: no cover - click >= 8.2
        click.echo(exc.ctx.get_help() if exc.ctx else str(exc))
        return EXIT_OK
    except click.UsageError as exc:
        cmd = exc.ctx.command_path if exc.ctx else "formflight"
        click.echo(f"formflight: error: {exc.format_message()} (see '{cmd} --help')", err=True)
        return EXIT_BAD_INPUT
    except click.ClickException as exc:
        click.echo(f"formflight: error: {exc.format_message()}", err=True)
        return exc.exit_code
    except click.exceptions.Exit as exc:
        return int(exc.exit_code)
    except click.Abort:
        click.echo("formflight: interrupted", err=True)
        return 130
    except SystemExit as exc:
        return int(exc.code or 0) if not isinstance(exc.code, str) else EXIT_BAD_RUN
    except KeyboardInterrupt:
        click.echo("formflight: interrupted", err=True)
        return 130
    except Exception as exc:  # noqa: BLE001 - last resort: one line, no traceback unless asked
        if os.environ.get("FORMFLIGHT_DEBUG"):
            raise
        click.echo(f"formflight: error: {type(exc).__name__}: {exc} (set FORMFLIGHT_DEBUG=1 for a traceback)", err=True)
        return EXIT_BAD_RUN
    return EXIT_OK


if __name__ == "__main__":
    sys.exit(main())


def console() -> None:
    """setuptools console-script wrapper around :func:`main`."""
    sys.exit(main())
