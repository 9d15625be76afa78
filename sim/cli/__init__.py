"""The ``formflight`` command line: one group (:mod:`sim.cli.app`, where every command is registered), one
module per command group, one error prefix.

This package module stays light: the console entry point installs nothing and imports the application inside
:func:`console`, so a Ctrl-C while the simulator's libraries load still ends as "interrupted", exit 130.
"""

from __future__ import annotations

import sys
from typing import Any


def console() -> None:
    """setuptools console-script entry: run :func:`sim.cli.app.main`; a Ctrl-C during start-up exits 130."""
    try:
        from sim.cli.app import main
    except KeyboardInterrupt:
        sys.stderr.write("formflight: interrupted\n")
        sys.exit(130)
    sys.exit(main())


def __getattr__(name: str) -> Any:
    """``from sim.cli import main, cli`` (tests, scripts) without importing the application up front."""
    if name in ("main", "cli"):
        from sim.cli import app

        return getattr(app, name)
    raise AttributeError(f"module 'sim.cli' has no attribute {name!r}")
