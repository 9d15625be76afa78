"""A one-line notice on a terminal while numba compiles the flight kernels (the first use after an install).

The compiled guidance, point-mass and planner kernels are cached per install; the first command that needs them
compiles them, which takes about a minute on a 2-core machine and used to look like a hang. Only on a terminal (stderr a
TTY): pipes and tests see the same one-line output as before.
"""

from __future__ import annotations

import sys
from typing import Any

_state: dict[str, Any] = {"installed": False, "said": False, "listener": None}
NOTICE = "formflight: compiling the flight kernels (first use after an install: about a minute; cached afterwards) ..."


def announce_compiles() -> None:
    """Install (once) a numba listener that prints :data:`NOTICE` to stderr at the first real compilation."""
    if _state["installed"] or not sys.stderr.isatty():
        return
    try:
        from numba.core import event
    except ImportError:  # pragma: no cover - numba is a dependency
        return

    class _Listener(event.Listener):  # type: ignore[misc]
        def on_start(self, ev: Any) -> None:
            if not _state["said"]:
                _state["said"] = True
                sys.stderr.write(NOTICE + "\n")
                sys.stderr.flush()

        def on_end(self, ev: Any) -> None:
            pass

    _state["listener"] = listener = _Listener()
    event.register("numba:compile", listener)
    _state["installed"] = True
