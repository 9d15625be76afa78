"""The ``formflight`` application: the click group, every command registered here, and :func:`main`.

Exit codes: 0 the run completed, 1 it ended badly (any other outcome) or failed, 2 bad input, 130 interrupted
(Ctrl-C / SIGINT), 143 terminated (SIGTERM). An interrupted command leaves no output directory and no hidden
partial; one interrupted after its outputs are complete reports its result and exit code normally.
"""

from __future__ import annotations

import os

import click

from sim.cli.aircraft import aircraft
from sim.cli.campaign import campaign
from sim.cli.check import check, scenarios
from sim.cli.common import ERROR_PREFIX, EXIT_BAD_INPUT, EXIT_BAD_RUN, EXIT_INTERRUPTED, EXIT_OK
from sim.cli.compare import compare
from sim.cli.export import export
from sim.cli.guide import guide
from sim.cli.mavlink import mavlink
from sim.cli.plan import plan
from sim.cli.reproduce import reproduce
from sim.cli.run import run
from sim.cli.sweep import sweep
from sim.cli.vehicle import vehicle
from sim.output.atomic import EXIT_SIGTERM as EXIT_TERMINATED
from sim.output.atomic import interrupt_exit_code


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="formflight")
def cli() -> None:
    """formflight: fixed-wing UAV formations over terrain (PPFC/DSFC, sparse A*, point-mass and JSBSim 6-DOF)."""


for _command in (run, check, scenarios, plan, compare, mavlink, reproduce, sweep, campaign, export, guide, vehicle,
                 aircraft):
    cli.add_command(_command)


def main(argv: list[str] | None = None) -> int:
    """Console entry point: one-line errors for bad usage (exit 2), no tracebacks for user errors.

    SIGINT and SIGTERM unwind the command like Ctrl-C (cleanup runs, nothing half-written): exit 130 / 143.
    """
    from sim.output.atomic import interrupt_handlers

    with interrupt_handlers():
        code = _main(argv)
        return _interrupted_code(code)


def _interrupted_code(code: int) -> int:
    """An interrupt that was swallowed somewhere (and stopped no output) still ends the command: 130 / 143."""
    import signal

    from sim.output.atomic import pending_interrupt

    signum = pending_interrupt()
    if signum is None or code in (EXIT_INTERRUPTED, EXIT_TERMINATED):
        return code
    click.echo("formflight: interrupted", err=True)
    return EXIT_TERMINATED if signum == signal.SIGTERM else EXIT_INTERRUPTED


def _main(argv: list[str] | None) -> int:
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
    except click.Abort as exc:  # click turns KeyboardInterrupt (and so Terminated) into Abort
        code = interrupt_exit_code(exc)
        click.echo("formflight: terminated (SIGTERM)" if code == EXIT_TERMINATED else "formflight: interrupted",
                   err=True)
        return code
    except SystemExit as exc:
        if exc.code == EXIT_INTERRUPTED and isinstance(exc.__context__, KeyboardInterrupt):
            return interrupt_exit_code(exc.__context__)  # a command's own "interrupted" exit, for SIGTERM too
        return int(exc.code or 0) if not isinstance(exc.code, str) else EXIT_BAD_RUN
    except KeyboardInterrupt as exc:  # Ctrl-C, or SIGTERM as Terminated
        code = interrupt_exit_code(exc)
        click.echo("formflight: terminated (SIGTERM)" if code == EXIT_TERMINATED else "formflight: interrupted",
                   err=True)
        return code
    except Exception as exc:  # noqa: BLE001 - last resort: one line, no traceback unless asked
        if os.environ.get("FORMFLIGHT_DEBUG"):
            raise
        click.echo(f"{ERROR_PREFIX}{type(exc).__name__}: {exc} (set FORMFLIGHT_DEBUG=1 for a traceback)", err=True)
        return EXIT_BAD_RUN
    return EXIT_OK
