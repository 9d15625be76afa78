"""Scenario errors: one line naming the key, the value, the constraint and the fix ("did you mean")."""

from __future__ import annotations

import difflib
from typing import Any

from pydantic import BaseModel, ValidationError

from sim.scenario.types import BAD_TEXT, NOT_FINITE, OUT_OF_RANGE, In


class ScenarioError(ValueError):
    """A scenario file (or a command-line override) is invalid; the message is one line with the fix."""


def _model_for_loc(root: type[BaseModel], loc: tuple[Any, ...]) -> type[BaseModel] | None:
    model: Any = root
    for part in loc:
        if isinstance(part, int):
            continue
        fields = getattr(model, "model_fields", None)
        if fields is None or part not in fields:
            return None
        ann = fields[part].annotation
        model = _first_model(ann)
        if model is None:
            return None
    return model


def _range_for_loc(root: type[BaseModel], loc: tuple[Any, ...]) -> In | None:
    """The :class:`In` range of the field at ``loc`` (a tuple element's range for an index), if it has one."""
    names = [p for p in loc if isinstance(p, str)]
    if not names:
        return None
    parent = _model_for_loc(root, tuple(names[:-1]))
    fields = getattr(parent, "model_fields", None)
    if fields is None or names[-1] not in fields:
        return None
    info = fields[names[-1]]
    return _find_in(tuple(info.metadata)) or _find_in((info.annotation,))


def _find_in(items: tuple[Any, ...]) -> In | None:
    for item in items:
        if isinstance(item, In):
            return item
        found = _find_in(tuple(getattr(item, "__metadata__", ()))) or _find_in(tuple(getattr(item, "__args__", ())))
        if found is not None:
            return found
    return None


def _first_model(ann: Any) -> Any:
    if isinstance(ann, type) and issubclass(ann, BaseModel):
        return ann
    for arg in getattr(ann, "__args__", ()) or ():
        found = _first_model(arg)
        if found is not None:
            return found
    return None


def _format_error(root: type[BaseModel], err: Any, prefix: str = "") -> str:
    loc = tuple(err["loc"])
    where = ".".join(
        f"[{p}]" if isinstance(p, int) else str(p) for p in loc
    ).replace(".[", "[")
    where = f"{prefix}.{where}" if prefix and where else (prefix or where)
    etype = err["type"]
    msg = str(err["msg"])
    if etype == "extra_forbidden":
        parent = _model_for_loc(root, loc[:-1])
        allowed = sorted(parent.model_fields) if parent is not None else []
        hint = difflib.get_close_matches(str(loc[-1]), allowed, n=1)
        tail = f" Did you mean '{hint[0]}'?" if hint else (f" Known keys: {', '.join(allowed)}." if allowed else "")
        return f"{where}: unknown key.{tail}"
    if etype == "missing":
        return f"{where}: required but missing; add it to the file"
    if etype == "value_error":
        msg = msg.removeprefix("Value error, ")
        if not where or msg.startswith((f"{where}.", f"{where}:", f"{where}[")):
            return msg  # the message already names the key (a nested table validated on its own)
        return f"{where}: {msg}"
    if etype == "assertion_error":
        return f"{where}: {msg.removeprefix('Assertion failed, ')}"
    got = err.get("input")
    rng = _range_for_loc(root, loc)
    in_range = f" in {rng.text()}" if rng is not None else ""
    if etype in (OUT_OF_RANGE, NOT_FINITE):
        return f"{where} = {got!r}: {msg}; set a value{in_range}"
    if etype == BAD_TEXT:
        return f"{where} = {got!r}: {msg}"
    if etype in ("float_type", "int_type", "int_from_float", "float_parsing", "int_parsing"):
        whole = "a whole number" if etype.startswith("int") else "a number"
        if isinstance(got, bool):
            return f"{where} = {str(got).lower()}: a boolean is not a number; give {whole}{in_range}"
        if isinstance(got, str):
            return f"{where} = {got!r}: a quoted string is not a number; give {whole}{in_range} without quotes"
        if etype == "int_from_float" or (etype == "int_type" and isinstance(got, float)):
            return f"{where} = {got!r}: not a whole number; give a whole number{in_range}"
    if etype in ("tuple_type", "list_type") and isinstance(got, dict):
        table = where.split("[", 1)[0]
        return (
            f"{where}: a single table [{table}] where a list of entries is needed; write each entry as "
            f"[[{table}]] (double brackets)"
        )
    got_txt = f" (got {got!r})" if not isinstance(got, dict | list) else ""
    fix = {
        "greater_than": "use a larger value",
        "greater_than_equal": "use a larger value",
        "less_than": "use a smaller value",
        "less_than_equal": "use a smaller value",
        "literal_error": "use one of the listed values",
        "float_parsing": "give a number without quotes",
        "float_type": "give a number",
        "int_type": "give a whole number",
        "int_parsing": "give a whole number",
        "int_from_float": "give a whole number",
        "bool_type": "use true or false",
        "bool_parsing": "use true or false",
        "string_type": "give a quoted string",
        "tuple_type": "give a list, e.g. [0.0, 100.0, 0.0]",
        "too_short": "give more items",
        "too_long": "give fewer items",
        "model_type": "give a table",
    }.get(etype, "fix the value")
    return f"{where}: {msg}{got_txt}; {fix}"


def format_validation_error(root: type[BaseModel], exc: ValidationError, prefix: str = "") -> str:
    """The first validation problem as one line naming the key and the fix (plus how many more there are)."""
    errs = exc.errors()
    first = _format_error(root, errs[0], prefix)
    more = len(errs) - 1
    return first + (f" (and {more} more problem{'s' if more > 1 else ''})" if more else "")
