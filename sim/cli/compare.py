"""``formflight compare``: fly a scenario with the point-mass and the JSBSim 6-DOF model and report the difference.

Exit codes: 0 both runs completed and met their requirements, 1 either ended badly (the report is still written),
2 bad input, 3 both completed but either missed its requirements.
"""

from __future__ import annotations

import sys
from pathlib import Path

import click

from sim.cli.common import controller_option
from sim.cli.notice import announce_compiles


@click.command("compare")
@click.argument("scenario", required=False)
@click.option(
    "--out", "out_dir", type=click.Path(path_type=Path), default=None,
    help="Output directory [runs/compare-<scenario>-<controller>]; holds point-mass/, jsbsim/ and the report.",
)
@controller_option
@click.option("--seed", type=click.IntRange(min=0), help="Random seed for both runs (overrides the file).")
@click.option(
    "--duration", "duration_s", type=click.FloatRange(min=0, min_open=True), help="Simulated time [s] (overrides)."
)
@click.option("--figures/--no-figures", default=True, show_default=True, help="Draw run and comparison figures.")
def compare(
    scenario: str | None, out_dir: Path | None, controller: str | None, seed: int | None,
    duration_s: float | None, figures: bool,
) -> None:
    """Fly SCENARIO (file or built-in name; default: the paper mission) with both models; write comparison.md."""
    announce_compiles()
    from planner.sparse_astar import PlanningError
    from sim.cli.common import check_start, exit_code, fail, fmt_rtf, fmt_value, load_with_options, slug, verdict_text
    from sim.experiments.compare import MODELS, run_comparison, write_comparison
    from sim.models.jsbsim import ModelLoadError, TrimError
    from sim.output.rundir import OutputError, check_out_dir
    from sim.results import fmt_quantity
    from sim.scenario import ScenarioError

    scn = load_with_options(scenario, (), controller=controller, seed=seed, duration_s=duration_s)
    check_start(scn)  # a start under the terrain or in a collision: bad input, as in `check` and `run`
    out = out_dir or Path("runs") / f"compare-{slug(scn.name)}-{scn.controller.type}"
    try:
        check_out_dir(out, "compare")
    except OutputError as exc:
        fail(str(exc))
    try:
        comp = run_comparison(scn, progress=sys.stderr.isatty())
        write_comparison(out, comp, figures=figures)
    except (ScenarioError, OutputError, ModelLoadError, TrimError) as exc:
        fail(str(exc))
        raise AssertionError from exc  # unreachable
    except PlanningError as exc:
        fail(f"no leader path ({exc.reason}): {exc}")
        raise AssertionError from exc  # unreachable
    except KeyboardInterrupt:
        fail("interrupted; nothing written (an earlier output in --out is unchanged)", 130)
        raise
    rep = comp.report
    acc = rep.acceleration_tracking_jsbsim
    ld = rep.leader_path_deviation
    for name in MODELS:
        r = rep.model(name).summary
        click.echo(
            f"{name:>10}: {verdict_text(r)} | formed {fmt_value(r.formation_time_s, 's')} | "
            f"envelope violation {fmt_value(r.max_bound_violation_m, 'm')} | "
            f"min separation {fmt_value(r.min_separation_m, 'm')} | "
            f"min clearance {fmt_value(r.min_terrain_clearance_m, 'm')} | RTF {fmt_rtf(r.real_time_factor)}"
        )
    acc_txt = "n/a" if acc is None else (
        f"{fmt_quantity(acc.rms_mps2)} m/s^2 ("
        + ("n/a" if acc.rms_outside_transients_mps2 is None else fmt_quantity(acc.rms_outside_transients_mps2))
        + " outside formation transients)"
    )
    click.echo(f"leader path deviation: max {fmt_value(ld.max_m, 'm')} | 6-DOF acceleration tracking RMS {acc_txt}")
    click.echo(f"outputs: {out}")
    sys.exit(exit_code(rep.model(n).summary for n in MODELS))
