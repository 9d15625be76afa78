"""``formflight campaign``: fly a campaign file on Dask (``campaign FILE --out DIR``) and report on it."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import click

from sim.cli.common import EXIT_BAD_INPUT, EXIT_BAD_RUN, EXIT_INTERRUPTED, EXIT_OK, fail
from sim.cli.notice import announce_compiles


class _DefaultRunGroup(click.Group):
    """``campaign FILE ...`` is ``campaign run FILE ...``; ``campaign report DIR`` is the other command."""

    def parse_args(self, ctx: click.Context, args: list[str]) -> list[str]:
        if args and args[0] not in self.commands and args[0] not in ("-h", "--help"):
            args = ["run", *args]
        return super().parse_args(ctx, args)


@click.group("campaign", cls=_DefaultRunGroup)
def campaign() -> None:
    """Monte Carlo and parameter studies on Dask: ``campaign FILE --out DIR``, ``campaign report DIR``."""


@campaign.command("run")
@click.argument("file")
@click.option("--out", "out_dir", type=click.Path(path_type=Path), required=True,
              help="Campaign directory: cases.parquet/, followers.parquet/, campaign.json, report.md.")
@click.option("--workers", type=click.IntRange(min=1), default=None,
              help="Worker processes of the embedded Dask LocalCluster [the machine's cores].")
@click.option("--scheduler", default=None, metavar="ADDRESS",
              help="Run on an existing Dask cluster instead, e.g. tcp://10.0.0.5:8786 (workers need the same "
                   "formflight version).")
@click.option("--resume", is_flag=True, help="Continue a campaign in --out: skip the cases already recorded.")
@click.option("--keep-runs", is_flag=True,
              help="Also write each case's run directory under --out/runs/ (workers must share the filesystem).")
@click.option("--no-report", is_flag=True, help="Do not write report.md and its figures at the end.")
def run_campaign_cmd(
    file: str, out_dir: Path, workers: int | None, scheduler: str | None, resume: bool, keep_runs: bool,
    no_report: bool,
) -> None:
    """Fly every case of campaign FILE (a path or a shipped campaign name) and write its datasets and report.

    Exit 0 when every case was flown (its verdict is in the data), 1 when some cases ended in error, timeout or
    worker_lost, 2 for bad input (nothing is flown), 130 when interrupted (resume with --resume).
    """
    announce_compiles()
    from sim.experiments.campaign.engine import CampaignDirError, run_campaign
    from sim.experiments.campaign.report import build_report
    from sim.experiments.campaign.spec import CampaignError, load_campaign
    from sim.output.atomic import OutputError, check_out_parent
    from sim.output.rundir import manifest

    try:
        plan = load_campaign(file)
    except CampaignError as exc:
        fail(str(exc))
    try:
        check_out_parent(out_dir)  # --out under a file or on a read-only file system: one line, nothing flown
    except OutputError as exc:
        fail(str(exc))
    if scheduler is not None and workers is not None:
        fail("--workers sets the size of the embedded cluster; with --scheduler the cluster's own workers run the "
             "cases: give one of them")
    click.echo(f"campaign {plan.spec.campaign.name}: {len(plan.cases)} case(s) validated "
               f"({_grid_text(plan)}) on {plan.model}")
    try:
        counts = run_campaign(plan, out_dir, workers=workers, scheduler=scheduler, resume=resume,
                              keep_runs=keep_runs, progress=sys.stderr.isatty(), echo=click.echo,
                              versions=manifest())
    except CampaignDirError as exc:
        fail(str(exc))
    except (OSError, TimeoutError) as exc:
        if scheduler is None:
            raise
        fail(f"--scheduler {scheduler}: cannot reach the Dask scheduler ({exc}); start one with "
             "'dask scheduler' and workers with 'dask worker ADDRESS --nthreads 1'", EXIT_BAD_INPUT)
    except KeyboardInterrupt:
        fail(f"interrupted; the finished cases are in {out_dir} (continue with --resume)", EXIT_INTERRUPTED)
    if not no_report:
        report = build_report(out_dir)
        click.echo(f"report: {report}")
    met = _met_total(out_dir)
    click.echo(f"campaign {plan.spec.campaign.name}: {counts.done} flown, {counts.skipped} already done, "
               f"{counts.failed} failed (error/timeout/worker_lost); requirements met in {met[0]} of {met[1]} "
               f"cases -> {out_dir}")
    sys.exit(EXIT_OK if counts.failed == 0 else EXIT_BAD_RUN)


@campaign.command("report")
@click.argument("directory", type=click.Path(path_type=Path))
def report_cmd(directory: Path) -> None:
    """Rebuild report.md and its figures from the Parquet datasets in DIRECTORY."""
    from sim.experiments.campaign.engine import existing_campaign
    from sim.experiments.campaign.report import build_report

    if not existing_campaign(directory):
        fail(f"{directory}: not a campaign directory (no campaign.json); give the --out of 'formflight campaign'")
    click.echo(f"report: {build_report(directory)}")


def _grid_text(plan: Any) -> str:
    g = plan.spec.grid
    grid = " x ".join(f"{k} ({len(v)})" for k, v in g.items()) or "no grid"
    rnd = ", ".join(plan.spec.random) or "no random factors"
    return f"{grid}; {plan.spec.campaign.samples} sample(s) of {rnd}"


def _met_total(out_dir: Path) -> tuple[int, int]:
    from sim.experiments.campaign.store import CASES_DIR, read_rows

    rows = read_rows(out_dir / CASES_DIR)
    return sum(1 for r in rows if r.get("requirements_met")), len(rows)
