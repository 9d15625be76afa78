"""``formflight reproduce``: the paper's experiments and a table of paper vs formflight numbers."""

from __future__ import annotations

from pathlib import Path

import click

from sim.experiments.reproduce import DEFAULT_DT_S


@click.command("reproduce")
@click.option(
    "--out",
    "out_dir",
    type=click.Path(path_type=Path),
    default=Path("runs/reproduction"),
    show_default=True,
    help="Output directory.",
)
@click.option(
    "--dt",
    "dt_s",
    type=click.FloatRange(min=0.0005, max=0.05),
    default=DEFAULT_DT_S,
    show_default=True,
    help="Guidance/integration step for every run [s] (the scenarios fly 0.05 s; finer is closer to the paper).",
)
@click.option(
    "--figures/--no-figures",
    default=True,
    show_default=True,
    help="Draw the run and plan figures (PNG) of every experiment.",
)
def reproduce(out_dir: Path, dt_s: float | None, figures: bool) -> None:
    """Run the paper's experiments; write reproduction.json, reproduction.md, the runs and the figures."""
    from sim.cli.common import fail
    from sim.cli.notice import announce_compiles
    from sim.experiments.reproduce import write_reproduction
    from sim.output.rundir import OutputError, check_out_dir

    announce_compiles()

    try:
        check_out_dir(out_dir, "reproduce")
        rows = write_reproduction(out_dir, dt_s, figures)
    except OutputError as exc:
        fail(str(exc))
        return
    for r in rows:
        mark = " - " if r.within is None else ("ok " if r.within else "NO ")
        click.echo(f"{mark} {r.id:4s} {r.item}: paper {r.paper} | ours {r.ours} {r.unit}")
    judged = [r for r in rows if r.within is not None]
    n_ok = sum(1 for r in judged if r.within)
    click.echo(f"{n_ok} of {len(judged)} within tolerance -> {out_dir}/reproduction.md")
