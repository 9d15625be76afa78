"""Reading scenarios: TOML file or built-in name -> validated :class:`Scenario`; dotted-key overrides."""

from __future__ import annotations

import re
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from sim.scenario.builtin import resolve_scenario_path
from sim.scenario.errors import ScenarioError, format_validation_error
from sim.scenario.schema import JsbsimSection, Scenario


def parse_scenario(
    data: dict[str, Any], *, source: str = "<scenario>", origins: Mapping[str, str] | None = None
) -> Scenario:
    """Validate a scenario given as a TOML-shaped dict; raise :class:`ScenarioError` with one line.

    ``origins`` names the dotted keys that came from the command line (key -> the option, ``--set`` or
    ``--seed``): an error about one of them says so, an error about a file value says which keys were overridden.
    """
    try:
        return Scenario.model_validate(data)
    except ValidationError as exc:
        msg = format_validation_error(Scenario, exc)
        where, option = _where(source, msg, origins or {})
        if option is not None:  # the value came from the command line: that is where to mend it
            msg = msg.replace("add it to the file", f"give it in the {option} value")
        raise ScenarioError(f"{where}: {msg}") from None


_LEAD_KEY = re.compile(r"[A-Za-z0-9_.\[\]]+")


def _where(source: str, msg: str, origins: Mapping[str, str]) -> tuple[str, str | None]:
    """``file (--set key)`` when msg is about an overridden key (or a section only an override names), ``file (with
    --set a, --seed)`` when it is not; and the option the key came from (None: the file).
    """
    if not origins:
        return source, None
    lead = _LEAD_KEY.match(msg)
    about = lead.group(0) if lead else ""
    for key, option in origins.items():
        if about == key or about.startswith((key + ".", key + "[")) or key.startswith(about + "."):
            return (f"{source} ({option} {key})" if option == "--set" else f"{source} ({option})"), option
    given = dict.fromkeys(f"--set {k}" if o == "--set" else o for k, o in origins.items())
    return f"{source} (with {', '.join(given)})", None


def load_scenario(
    spec: str | Path | None = None,
    overrides: Mapping[str, Any] | None = None,
    *,
    origins: Mapping[str, str] | None = None,
) -> Scenario:
    """Read a scenario file (or built-in name; None = the default scenario), apply dotted-key ``overrides`` to what
    the file says, and validate the result once: an override can repair a file value that alone would be refused.

    ``origins`` (key -> option, default ``--set`` for every override) labels the overridden keys in errors.
    """
    data = _read(spec)
    changes = {k: v for k, v in (overrides or {}).items() if v is not None}
    if not changes:
        return parse_scenario(data, source=str(resolve_scenario_path(spec)))
    labels = {k: (origins or {}).get(k, "--set") for k in changes}
    apply_overrides(data, changes)
    return parse_scenario(data, source=str(resolve_scenario_path(spec)), origins=labels)


def _read(spec: str | Path | None) -> dict[str, Any]:
    """The TOML data of a scenario file or built-in name, its DEM paths anchored at the file's folder."""
    path = resolve_scenario_path(spec)
    try:
        # utf-8-sig: a UTF-8 byte-order mark (written by some Windows editors) is dropped, not a TOML error
        data = tomllib.loads(path.read_text(encoding="utf-8-sig"))
    except tomllib.TOMLDecodeError as exc:
        hint = toml_hint(str(exc))
        raise ScenarioError(f"{path}: not valid TOML ({exc}); {hint or 'fix the syntax at that line'}") from None
    except UnicodeDecodeError:
        raise ScenarioError(f"{path}: not a UTF-8 text file; give a TOML scenario file") from None
    _anchor_dem_paths(data, path.parent)
    return data


#: the scenario's arrays of tables: written [name] twice, TOML says only "Cannot declare ('name',) twice"
ARRAY_TABLES = ("schedule", "terrain.peaks", "terrain.cylinders", "terrain.boxes")


def toml_hint(message: str) -> str | None:
    """The fix for a TOML error that has an obvious one: a repeated [schedule] meant [[schedule]]."""
    for name in ARRAY_TABLES:
        if f"Cannot declare {tuple(name.split('.'))!r} twice" in message:
            return f"a list of [{name}] entries is written [[{name}]] (double brackets) for every entry"
    return None


def _anchor_dem_paths(data: dict[str, Any], base: Path) -> None:
    """Make terrain.dem_path entries relative to the scenario file's folder absolute (in place)."""
    terrain = data.get("terrain")
    if not isinstance(terrain, dict) or "dem_path" not in terrain:
        return
    raw = terrain["dem_path"]

    def anchor(p: Any) -> Any:
        return str(base / p) if isinstance(p, str) and p and not Path(p).is_absolute() else p

    terrain["dem_path"] = [anchor(p) for p in raw] if isinstance(raw, list) else anchor(raw)


def with_overrides(scn: Scenario, **changes: Any) -> Scenario:
    """Re-validate ``scn`` with dotted-path overrides, e.g. ``{"controller.type": "dsfc"}``.

    A new ``jsbsim.physics_hz`` carries the autopilot along when its loops ran at the physics rate (as a [jsbsim]
    table that sets only ``physics_hz`` does), unless ``jsbsim.autopilot_hz`` is overridden too.
    """
    data = _strip_none(scn.model_dump(mode="python", exclude_none=False))
    apply_overrides(data, {k: v for k, v in changes.items() if v is not None})
    return parse_scenario(data, source=f"{scn.name} (command-line overrides)")


def apply_overrides(data: dict[str, Any], changes: Mapping[str, Any]) -> None:
    """Set each dotted key of ``changes`` in the TOML-shaped ``data`` (in place), making missing tables.

    A new ``jsbsim.physics_hz`` carries ``jsbsim.autopilot_hz`` along when the loops ran at the physics rate
    (``data`` sets both equal, or sets neither), unless ``jsbsim.autopilot_hz`` is overridden too.
    """
    jsb = data.get("jsbsim")
    jsb = jsb if isinstance(jsb, dict) else {}
    default_hz = JsbsimSection.model_fields["physics_hz"].default
    if ("jsbsim.physics_hz" in changes and "jsbsim.autopilot_hz" not in changes and "autopilot_hz" in jsb
            and jsb["autopilot_hz"] == jsb.get("physics_hz", default_hz)):
        changes = {**changes, "jsbsim.autopilot_hz": changes["jsbsim.physics_hz"]}
    for dotted, value in changes.items():
        node = data
        parts = dotted.split(".")
        for i, p in enumerate(parts[:-1]):
            node = node.setdefault(p, {})
            if not isinstance(node, dict):
                raise ScenarioError(
                    f"{dotted}: {'.'.join(parts[:i + 1])} is not a table in the scenario; override it whole, "
                    f"e.g. --set {'.'.join(parts[:i + 1])}=..."
                )
        node[parts[-1]] = value


def parse_override_value(text: str) -> Any:
    """One command-line override value read as a TOML literal: ``0.5``, ``true``, ``"ppfc"``, ``[0, 5, 0]``.

    A bare word that is not a TOML literal (``ppfc``, ``manoeuvre``) is taken as a string; the scenario schema
    then validates it like any file value (so ``nan``, ``inf`` and ``"0.5"`` for a number are refused there).
    """
    raw = text.strip()
    if not raw:
        raise ScenarioError("empty override value; give e.g. 0.5, true, ppfc or [0.0, 5.0, 0.0]")
    try:
        return tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        if raw[0] in "[{\"'" or not all(c.isalnum() or c in "-_./:+" for c in raw):
            raise ScenarioError(
                f"override value {raw!r} is not a TOML literal; write numbers as 0.5, lists as [0.0, 5.0, 0.0], "
                "strings as ppfc or \"ppfc\""
            ) from None
        return raw  # bare word: a string such as ppfc or manoeuvre


def parse_override_values(text: str) -> list[Any]:
    """A comma-separated list of override values (``0.5,0.6`` or ``[0,5,0],[0,10,0]``).

    Commas inside brackets, braces or quotes do not split; each item is read by :func:`parse_override_value`.
    """
    items, depth, quote, start = [], 0, "", 0
    for i, c in enumerate(text):
        if quote:
            quote = "" if c == quote else quote
        elif c in "\"'":
            quote = c
        elif c in "[{":
            depth += 1
        elif c in "]}":
            depth -= 1
        elif c == "," and depth == 0:
            items.append(text[start:i])
            start = i + 1
    items.append(text[start:])
    return [parse_override_value(item) for item in items]


def _strip_none(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _strip_none(v) for k, v in obj.items() if v is not None}
    if isinstance(obj, list | tuple):
        return [_strip_none(v) for v in obj]
    return obj
