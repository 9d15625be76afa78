"""``formflight sweep``: fly a scenario over a grid of parameter overrides and seeds, in parallel."""

from __future__ import annotations

import csv
import sys
from pathlib import Path

import click

from sim.cli.common import model_option
from sim.cli.notice import announce_compiles


@click.command("sweep")
@click.argument("scenario", required=False)
@click.option(
    "--set",
    "sets",
    multiple=True,
    metavar="KEY=V1,V2,...",
    help="Dotted scenario key and the values to sweep (repeat for a grid), e.g. controller.ppfc.p_per_s=0.5,0.6",
)
@click.option("--seeds", default=None, help="Seeds: N, A-B or a comma list (default: the scenario's seed).")
@model_option
@click.option("--jobs", type=click.IntRange(min=1), default=2, show_default=True, help="Worker processes.")
@click.option("--out", "out_dir", type=click.Path(path_type=Path), required=True, help="Output directory.")
def sweep(
    scenario: str | None, sets: tuple[str, ...], seeds: str | None, model: str | None, jobs: int, out_dir: Path
) -> None:
    """Fly SCENARIO for every combination of --set values and seeds; write sweep.csv and sweep.json."""
    announce_compiles()
    from sim.cli.common import (
        EXIT_BAD_RUN,
        EXIT_OK,
        EXIT_REQUIREMENTS_NOT_MET,
        fail,
        fmt_value,
        load_or_fail,
        verdict_text,
    )
    from sim.experiments.sweep import (
        build_cases,
        exit_status,
        parse_seeds,
        parse_set,
        rows_for_csv,
        run_sweep,
        seeds_matter,
    )
    from sim.output.rundir import OutputError, atomic_dir, check_out_dir, manifest, write_json
    from sim.scenario import ScenarioError

    base = load_or_fail(scenario)
    try:
        parsed = [parse_set(s) for s in sets]
        cases = build_cases(base, parsed, parse_seeds(seeds, base.scenario.seed))
        check_out_dir(out_dir, "sweep")
    except (ScenarioError, OutputError) as exc:
        fail(str(exc))
        return
    keys = [k for k, _ in parsed]
    n_seeds = len({c.seed for c in cases})
    if n_seeds > 1 and not seeds_matter(base, cases, model):
        click.echo(
            f"formflight: warning: {n_seeds} seeds, but nothing in {base.name} is random (followers.initial_sigma_m "
            "is 0 and no 6-DOF turbulence), so every seed flies the same run; add e.g. "
            "--set followers.initial_sigma_m=2 for an initial-error spread, or drop --seeds",
            err=True,
        )
    click.echo(f"sweep: {len(cases)} case(s) of {base.name} on {jobs} process(es)")
    records = run_sweep(base, cases, jobs=jobs, model=model, progress=sys.stderr.isatty())

    def fill(tmp: Path) -> None:
        head, rows = rows_for_csv(records, keys)
        with (tmp / "sweep.csv").open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(head)
            w.writerows(rows)
        write_json(
            tmp / "sweep.json",
            {"scenario": base.name, "keys": keys, "records": [r.to_json() for r in records], "manifest": manifest()},
        )

    atomic_dir(out_dir, fill)
    for r in records:
        ov = dict(r.case.overrides)
        params = " ".join(f"{k}={ov[k]}" for k in keys)
        s = r.summary
        line = (
            f"error ({r.error})" if s is None else
            f"{verdict_text(s)} | formed {fmt_value(s.formation_time_s, 's')}, "
            f"violation {fmt_value(s.max_bound_violation_m, 'm')}, min separation {fmt_value(s.min_separation_m, 'm')}"
        )
        click.echo(f"  #{r.case.index:<3} seed {r.case.seed:<3} {params}: {line}")
    n_done, n_met = exit_status(records)
    click.echo(f"{n_done} of {len(records)} completed, {n_met} met their requirements -> {out_dir}/sweep.csv")
    if n_done < len(records):
        sys.exit(EXIT_BAD_RUN)
    sys.exit(EXIT_OK if n_met == len(records) else EXIT_REQUIREMENTS_NOT_MET)
