"""The ``formflight`` command line: one group, one module per command group, one error prefix.

Exit codes: 0 the run completed, 1 it ended badly (any other outcome) or failed, 2 bad input, 130 interrupted.
"""

from __future__ import annotations

import os
import sys

import click

from sim.cli.check import check, scenarios
from sim.cli.common import ERROR_PREFIX, EXIT_BAD_INPUT, EXIT_BAD_RUN, EXIT_INTERRUPTED, EXIT_OK
from sim.cli.compare import compare
from sim.cli.export import export
from sim.cli.mavlink import mavlink
from sim.cli.plan import plan
from sim.cli.reproduce import reproduce
from sim.cli.run import run
from sim.cli.sweep import sweep


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="formflight")
def cli() -> None:
    """formflight: fixed-wing UAV formations over terrain (PPFC/DSFC, sparse A*, point-mass and JSBSim 6-DOF)."""


for _command in (run, check, scenarios, plan, compare, mavlink, reproduce, sweep, export):
    cli.add_command(_command)


def main(argv: list[str] | None = None) -> int:
    """Console entry point: one-line errors for bad usage (exit 2), no tracebacks for user errors."""
    try:
        cli.main(args=argv, prog_name="formflight", standalone_mode=False)
    except click.exceptions.NoArgsIsHelpError as exc:  # pragma: no cover - click >= 8.2
        click.echo(exc.ctx.get_help() if exc.ctx else str(exc))
        return EXIT_OK
    except click.UsageError as exc:
        cmd = exc.ctx.command_path if exc.ctx else "formflight"
        click.echo(f"{ERROR_PREFIX}{exc.format_message()} (see '{cmd} --help')", err=True)
        return EXIT_BAD_INPUT
    except click.ClickException as exc:
        click.echo(f"{ERROR_PREFIX}{exc.format_message()}", err=True)
        return exc.exit_code
    except click.exceptions.Exit as exc:
        return int(exc.exit_code)
    except click.Abort:
        click.echo("formflight: interrupted", err=True)
        return EXIT_INTERRUPTED
    except SystemExit as exc:
        return int(exc.code or 0) if not isinstance(exc.code, str) else EXIT_BAD_RUN
    except KeyboardInterrupt:
        click.echo("formflight: interrupted", err=True)
        return EXIT_INTERRUPTED
    except Exception as exc:  # noqa: BLE001 - last resort: one line, no traceback unless asked
        if os.environ.get("FORMFLIGHT_DEBUG"):
            raise
        click.echo(f"{ERROR_PREFIX}{type(exc).__name__}: {exc} (set FORMFLIGHT_DEBUG=1 for a traceback)", err=True)
        return EXIT_BAD_RUN
    return EXIT_OK


def console() -> None:
    """setuptools console-script wrapper around :func:`main`."""
    sys.exit(main())
