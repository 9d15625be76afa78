"""Reading scenarios: TOML file or built-in name -> validated :class:`Scenario`; dotted-key overrides."""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from sim.scenario.builtin import resolve_scenario_path
from sim.scenario.errors import ScenarioError, format_validation_error
from sim.scenario.schema import Scenario


def parse_scenario(data: dict[str, Any], *, source: str = "<scenario>") -> Scenario:
    """Validate a scenario given as a TOML-shaped dict; raise :class:`ScenarioError` with one line."""
    try:
        return Scenario.model_validate(data)
    except ValidationError as exc:
        raise ScenarioError(f"{source}: {format_validation_error(Scenario, exc)}") from None


def load_scenario(spec: str | Path | None = None) -> Scenario:
    """Read and validate a scenario file (or built-in name; None = the default scenario)."""
    path = resolve_scenario_path(spec)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: not valid TOML ({exc}); fix the syntax at that line") from None
    except UnicodeDecodeError:
        raise ScenarioError(f"{path}: not a UTF-8 text file; give a TOML scenario file") from None
    return parse_scenario(data, source=str(path))


def with_overrides(scn: Scenario, **changes: Any) -> Scenario:
    """Re-validate ``scn`` with dotted-path overrides, e.g. ``{"controller.type": "dsfc"}``."""
    data = scn.model_dump(mode="python", exclude_none=False)
    data = _strip_none(data)
    for dotted, value in changes.items():
        if value is None:
            continue
        node = data
        parts = dotted.split(".")
        for p in parts[:-1]:
            node = node.setdefault(p, {})
        node[parts[-1]] = value
    return parse_scenario(data, source=f"{scn.name} (command-line overrides)")


def _strip_none(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _strip_none(v) for k, v in obj.items() if v is not None}
    if isinstance(obj, list | tuple):
        return [_strip_none(v) for v in obj]
    return obj
