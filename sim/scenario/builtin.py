"""Built-in scenario files (``scenarios/*.toml``) and how a command-line SPEC resolves to a file."""

from __future__ import annotations

import difflib
from pathlib import Path

from scenarios import SCENARIO_DIR
from sim.scenario.errors import ScenarioError

#: The scenario `formflight run` flies when no file is given.
DEFAULT_SCENARIO = "paper_mission"


def builtin_scenarios() -> dict[str, Path]:
    """Scenario files shipped with formflight, by name (file stem)."""
    return {p.stem: p for p in sorted(SCENARIO_DIR.glob("*.toml"))}


def resolve_scenario_path(spec: str | Path | None) -> Path:
    """A file path, a built-in scenario name, or None for the default scenario."""
    if spec is None:
        return builtin_scenarios()[DEFAULT_SCENARIO]
    path = Path(spec)
    if path.is_file():
        return path
    builtin = builtin_scenarios()
    if str(spec) in builtin:
        return builtin[str(spec)]
    if path.exists():
        raise ScenarioError(f"{spec}: not a file; give a scenario .toml file")
    hint = difflib.get_close_matches(str(spec), list(builtin), n=1)
    tail = f" Did you mean '{hint[0]}'?" if hint else f" Built-in scenarios: {', '.join(builtin)}."
    raise ScenarioError(f"{spec}: no such file or built-in scenario.{tail}")
