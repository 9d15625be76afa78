"""``formflight export``: a run's trajectories as Tacview ACMI or Google Earth KML."""

from __future__ import annotations

from pathlib import Path

import click


@click.command("export")
@click.argument("run_dir", type=click.Path(path_type=Path))
@click.option(
    "--format",
    "fmt",
    type=click.Choice(["acmi", "kml"]),
    required=True,
    help="acmi: Tacview replay; kml: Google Earth tracks.",
)
@click.option("--out", "out", type=click.Path(path_type=Path), required=True, help="Output file (.acmi / .kml).")
@click.option("--rate-hz", type=float, default=None, help="Sample rate (default: 10 Hz ACMI, 2 Hz KML).")
@click.option("--force", is_flag=True, help="Replace --out even if formflight did not write it.")
def export(run_dir: Path, fmt: str, out: Path, rate_hz: float | None, force: bool) -> None:
    """Write RUN_DIR (from formflight run --out) as a replay file for Tacview or Google Earth.

    An existing --out is replaced only if formflight wrote it (an earlier export), or with --force.
    """
    from sim.cli.check import WARNING_PREFIX
    from sim.cli.common import fail
    from sim.output.export import export_run

    try:
        path, written_hz, run_hz = export_run(run_dir, fmt, out, rate_hz=rate_hz, force=force)
    except (FileNotFoundError, ValueError) as exc:
        fail(str(exc))
        return
    if out.suffix.lower() != f".{fmt}":  # after the export: a refused one says its one error line only
        click.echo(f"{WARNING_PREFIX}--out {out} for --format {fmt}: {'Tacview' if fmt == 'acmi' else 'Google Earth'} "
                   f"looks for a .{fmt} file", err=True)
    asked = "" if rate_hz is None or abs(written_hz - rate_hz) <= 1e-9 * rate_hz else (
        f"; --rate-hz {rate_hz:g} is above the run's own {run_hz:g} Hz" if rate_hz > run_hz else
        f"; --rate-hz {rate_hz:g} is not a whole number of the run's samples")
    click.echo(f"wrote {path} ({written_hz:g} Hz{asked})")
