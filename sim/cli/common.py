"""What every ``formflight`` command shares: exit codes, the one error prefix, scenario loading, name slugs."""

from __future__ import annotations

import sys
from typing import Any, NoReturn

import click

from sim.scenario import Scenario, ScenarioError, load_scenario, with_overrides

EXIT_OK, EXIT_BAD_RUN, EXIT_BAD_INPUT, EXIT_INTERRUPTED = 0, 1, 2, 130
#: every error line starts with this
ERROR_PREFIX = "formflight: error: "


class BadInput(click.ClickException):
    """A user error: printed as one line, exit 2."""

    exit_code = EXIT_BAD_INPUT


def fail(msg: str, code: int = EXIT_BAD_INPUT) -> NoReturn:
    """Print ``formflight: error: msg`` and exit with ``code``."""
    click.echo(f"{ERROR_PREFIX}{msg}", err=True)
    sys.exit(code)


def load_or_fail(spec: str | None, **overrides: Any) -> Scenario:
    """Load a scenario (file or built-in name) and apply overrides; bad input exits 2 with one line."""
    try:
        scn = load_scenario(spec)
        return with_overrides(scn, **overrides) if any(v is not None for v in overrides.values()) else scn
    except ScenarioError as exc:
        fail(str(exc))


def fmt_value(v: float | None, unit: str) -> str:
    """A time or distance for a one-line summary: ``never`` for None, else 4 significant digits and the unit."""
    return "never" if v is None else f"{v:.4g} {unit}"


def fmt_rtf(v: float | None) -> str:
    """A real-time factor as printed by every command (``n/a`` when the wall time was zero)."""
    return "n/a" if v is None else f"{v:.1f}x"


def slug(name: str) -> str:
    """A file-name-safe form of name: characters other than letters, digits, ``-`` and ``_`` become ``-``."""
    return "".join(c if c.isalnum() or c in "-_" else "-" for c in name).strip("-") or "run"
