"""``formflight plan``: plan the leader's path for a scenario and write plan.json plus the plan figures.

Exit codes: 0 a path was found, 1 no path (the message says why: start/goal in terrain or out of bounds, blocked,
expansion limit), 2 bad input. Nothing is written when there is no path.
"""

from __future__ import annotations

import math
from pathlib import Path

import click

from sim.cli.common import set_option


@click.command("plan")
@click.argument("scenario", required=False)
@click.option(
    "--cost-c",
    "cost_c",
    type=float,
    default=None,
    help="Cost c of each formation switch [m] (default: the scenario's planner.cost_c_m).",
)
@click.option(
    "--step-m",
    "step_m",
    type=float,
    default=None,
    help="Leg length l [m] (default: the scenario's planner.step_m, else leader speed * T_s).",
)
@click.option(
    "--out",
    "out_dir",
    type=click.Path(path_type=Path),
    default=None,
    help="Output directory (default: runs/plan-<scenario>-c<C>).",
)
@click.option("--figures/--no-figures", default=True, show_default=True, help="Draw plan_top.png and plan_3d.png.")
@set_option
def plan(
    scenario: str | None, cost_c: float | None, step_m: float | None, out_dir: Path | None, figures: bool,
    sets: tuple[str, ...],
) -> None:
    """Plan the leader path of SCENARIO (a .toml file or built-in name; default: the paper mission).

    ``--set`` overrides scenario keys as for ``run`` (e.g. --set planner.goal_m=[1800,100,1900]).
    """
    from planner.sparse_astar import PlanningError
    from sim.cli.common import fail, load_with_options, slug
    from sim.cli.notice import announce_compiles
    from sim.mission import plan_for
    from sim.output.rundir import OutputError, atomic_dir, check_out_dir, manifest, write_json

    announce_compiles()

    if cost_c is not None and not (math.isfinite(cost_c) and cost_c >= 0):
        fail(f"--cost-c {cost_c}: must be a finite number >= 0 [m] (e.g. 0 or 400)")
    if step_m is not None and not (math.isfinite(step_m) and step_m > 0):
        fail(f"--step-m {step_m}: must be a finite number > 0 [m] (e.g. 400 or 200)")
    scn = load_with_options(scenario, sets)
    c_used = scn.planner.cost_c_m if cost_c is None else cost_c
    out = out_dir or Path("runs") / f"plan-{slug(scn.name)}-c{c_used:g}"
    try:
        check_out_dir(out, "plan")
    except OutputError as exc:
        fail(str(exc))
    try:
        result = plan_for(scn, cost_c_m=cost_c, step_m=step_m)
    except PlanningError as exc:
        fail(f"no leader path ({exc.reason}): {exc}")
        raise AssertionError from exc  # unreachable
    except ValueError as exc:
        fail(str(exc))
        raise AssertionError from exc  # unreachable
    terrain = scn.terrain_map()
    data = {"scenario": scn.name, **result.to_json_dict(), "manifest": manifest()}

    def fill(tmp: Path) -> None:
        write_json(tmp / "plan.json", data)
        if figures:
            from sim.output.plan_plots import write_plan_figures

            write_plan_figures(result, terrain, tmp)

    try:
        atomic_dir(out, fill)
    except OutputError as exc:
        fail(str(exc))
    cmds = ", ".join(f"F{f} at {t:.1f} s" for t, f in result.formation_commands) or "none"
    sm = result.smoothing
    click.echo(
        f"plan: {result.length_m:.0f} m ({result.smoothed_length_m:.0f} m smoothed), {len(result.legs)} legs, "
        f"{result.n_f2_legs} in F2, commands: {cmds}; {result.expansions} expansions in "
        f"{result.planning_time_s * 1e3:.0f} ms"
        + (f" (+{result.kernel_load_time_s:.2f} s loading the compiled planner, once per process)"
           if result.kernel_load_time_s > 0 else "")
        + f" -> {out / 'plan.json'}"
    )
    if not sm.clearance_ok:
        click.echo(
            f"warning: the smoothed path fails the clearance re-check at {sm.n_unsafe_samples} of {sm.n_samples} "
            f"samples (first at s = {sm.first_unsafe_s_m:.0f} m); try a smaller step or a larger safety margin",
            err=True,
        )
