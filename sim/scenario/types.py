"""Strict scalar types for every scenario field: finite numbers inside a stated physical range, clean names.

Every number in the schema is ``Annotated[float, In(lo, hi, unit)]`` (or ``int``): strict (a boolean or a quoted
number is refused, an integer field refuses 2.0), finite (NaN and infinities are refused) and inside the range,
which the one-line error states. Names are :class:`Text`: non-empty, bounded, no control characters.
``tests/unit/test_scenario_validation.py`` checks that no numeric field of the schema goes without an ``In``.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from typing import Any

from pydantic import GetCoreSchemaHandler
from pydantic_core import PydanticCustomError, core_schema

#: error types raised here (errors.py formats them)
OUT_OF_RANGE, NOT_FINITE, BAD_TEXT = "out_of_range", "not_finite", "bad_text"


def _fmt(v: float) -> str:
    return str(v) if isinstance(v, int) else f"{v:g}"


def _plain_int(v: Any) -> Any:
    """A non-bool :class:`numbers.Integral` (e.g. ``numpy.int64``) as an int; anything else unchanged."""
    return int(v) if isinstance(v, numbers.Integral) and not isinstance(v, bool) and type(v) is not int else v


@dataclass(frozen=True, slots=True)
class In:
    """Annotation: the value is a strict, finite number in [lo, hi] (``lo_open``/``hi_open`` exclude an end)."""

    lo: float
    hi: float
    unit: str = ""
    lo_open: bool = False
    hi_open: bool = False

    def __post_init__(self) -> None:
        if not (math.isfinite(self.lo) and math.isfinite(self.hi) and self.lo < self.hi):
            raise ValueError(f"In({self.lo}, {self.hi}): need finite lo < hi")

    def text(self) -> str:
        """The range as written in messages, e.g. ``(0, 0.1] s``."""
        rng = f"{'(' if self.lo_open else '['}{_fmt(self.lo)}, {_fmt(self.hi)}{')' if self.hi_open else ']'}"
        return f"{rng} {self.unit}".rstrip()

    def contains(self, v: float) -> bool:
        """Whether ``v`` is finite and inside the range."""
        if not math.isfinite(v):
            return False
        above = v > self.lo if self.lo_open else v >= self.lo
        below = v < self.hi if self.hi_open else v <= self.hi
        return above and below

    def _check(self, v: float) -> float:
        if isinstance(v, float) and not math.isfinite(v):
            raise PydanticCustomError(NOT_FINITE, "not a finite number", {"range": self.text()})
        if not self.contains(v):
            raise PydanticCustomError(OUT_OF_RANGE, "outside the allowed range", {"range": self.text()})
        return v

    def __get_pydantic_core_schema__(self, source: Any, handler: GetCoreSchemaHandler) -> core_schema.CoreSchema:
        schema = dict(handler(source))
        if schema.get("type") not in ("float", "int"):
            raise TypeError(f"In(...) annotates float or int fields, not {source!r}")
        schema["strict"] = True  # no bool, no "1.5", no 2.0 for an int
        if schema["type"] == "float":
            schema["allow_inf_nan"] = True  # so that _check reports NaN/inf with the range
        checked = core_schema.no_info_after_validator_function(self._check, schema)  # type: ignore[arg-type]
        if schema["type"] == "int":  # numpy integers (campaign factors, seeds) are whole numbers too
            return core_schema.no_info_before_validator_function(_plain_int, checked)
        return checked


@dataclass(frozen=True, slots=True)
class Text:
    """Annotation: a strict string without control characters, ``min_len``..``max_len`` characters long."""

    min_len: int = 1
    max_len: int = 200

    def _check(self, v: str) -> str:
        if len(v) < self.min_len:
            raise PydanticCustomError(BAD_TEXT, "empty; give a name", {})
        if len(v) > self.max_len:
            raise PydanticCustomError(
                BAD_TEXT, "{n} characters, more than {max}; shorten it", {"n": len(v), "max": self.max_len}
            )
        bad = next((c for c in v if ord(c) < 32 or 127 <= ord(c) < 160), None)
        if bad is not None:
            raise PydanticCustomError(
                BAD_TEXT, "holds the control character {c}; remove it", {"c": f"U+{ord(bad):04X}"}
            )
        return v

    def __get_pydantic_core_schema__(self, source: Any, handler: GetCoreSchemaHandler) -> core_schema.CoreSchema:
        schema = dict(handler(source))
        schema["strict"] = True
        return core_schema.no_info_after_validator_function(self._check, schema)  # type: ignore[arg-type]


def check_name(v: str, what: str, max_len: int = 200) -> str | None:
    """Why ``v`` is not a valid name (None when it is); for names that are dict keys, e.g. formation tables."""
    try:
        Text(1, max_len)._check(v)
    except PydanticCustomError as exc:
        return f"{what} {v!r}: {exc.message()}"
    return None
