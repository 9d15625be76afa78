"""Campaign files: a base scenario, a grid of overrides and random factors, expanded into seeded cases.

A campaign TOML names the base scenario, a ``[grid]`` of dotted scenario keys with value lists and a
``[random]`` table of dotted keys with distributions drawn ``samples`` times per grid point. Case ``i`` draws its
random factors and its scenario seed from ``SeedSequence(seed, spawn_key=(i, ...))``, so what a case flies
depends only on the campaign file and its index, never on the worker count or the order cases finish in.
"""

from __future__ import annotations

import difflib
import hashlib
import itertools
import json
import math
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from sim.scenario import Scenario, ScenarioError, load_scenario, with_overrides
from sim.scenario.errors import format_validation_error

#: a value a dotted override can take: what TOML can hold for a scenario key
OverrideValue = bool | int | float | str | list[Any]

_FiniteFloat = Annotated[float, Field(allow_inf_nan=False, strict=False)]
_Number = _FiniteFloat | list[_FiniteFloat]
_NonNegative = Annotated[float, Field(ge=0, allow_inf_nan=False)]


class CampaignError(ScenarioError):
    """A campaign file (or one of its cases) is invalid; one line naming the key and the fix."""


class _Table(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


def _check_shape(value: _Number, shape: tuple[int, ...] | None) -> None:
    if shape is not None and isinstance(value, list) and len(value) != math.prod(shape):
        raise ValueError(f"has {len(value)} values but shape {list(shape)} needs {math.prod(shape)}")


class Uniform(_Table):
    """``dist = "uniform"``: low <= x <= high; lists (or ``shape``) give a random vector."""

    dist: Literal["uniform"]
    low: _Number
    high: _Number
    shape: tuple[int, ...] | None = None

    @model_validator(mode="after")
    def _bounds(self) -> Uniform:
        lo, hi = np.asarray(self.low, float), np.asarray(self.high, float)
        if lo.shape != hi.shape and lo.ndim and hi.ndim:
            raise ValueError(f"low has {lo.size} values and high {hi.size}; give the same number")
        if np.any(lo > hi):
            raise ValueError(f"low {self.low} > high {self.high}; swap them")
        _check_shape(self.low, self.shape)
        return self

    def draw(self, rng: np.random.Generator) -> OverrideValue:
        """One sample (a float, or a nested list for a vector)."""
        lo, hi = np.asarray(self.low, float), np.asarray(self.high, float)
        size = self.shape if self.shape is not None else np.broadcast(lo, hi).shape
        return _plain(rng.uniform(lo, hi, size=size or None))


class Normal(_Table):
    """``dist = "normal"``: mean, sd >= 0, optional ``clip = [lo, hi]``; lists (or ``shape``) give a vector."""

    dist: Literal["normal"]
    mean: _Number | list[list[_FiniteFloat]]
    sd: _Number = Field(...)
    clip: tuple[_FiniteFloat, _FiniteFloat] | None = None
    shape: tuple[int, ...] | None = None

    @model_validator(mode="after")
    def _bounds(self) -> Normal:
        if np.any(np.asarray(self.sd, float) < 0):
            raise ValueError(f"sd = {self.sd} is negative; give a standard deviation >= 0")
        if self.clip is not None and self.clip[0] > self.clip[1]:
            raise ValueError(f"clip = {list(self.clip)} has low > high; swap them")
        return self

    def draw(self, rng: np.random.Generator) -> OverrideValue:
        """One sample, clipped if asked."""
        mean, sd = np.asarray(self.mean, float), np.asarray(self.sd, float)
        size = self.shape if self.shape is not None else np.broadcast(mean, sd).shape
        x = rng.normal(mean, sd, size=size or None)
        if self.clip is not None:
            x = np.clip(x, *self.clip)
        return _plain(x)


class Choice(_Table):
    """``dist = "choice"``: one of ``values`` (optionally with ``weights``)."""

    dist: Literal["choice"]
    values: list[Any] = Field(min_length=1)
    weights: list[Annotated[float, Field(ge=0, allow_inf_nan=False)]] | None = None

    @model_validator(mode="after")
    def _weights(self) -> Choice:
        if self.weights is not None and (len(self.weights) != len(self.values) or sum(self.weights) <= 0):
            raise ValueError("weights must have one non-negative entry per value and a positive sum")
        return self

    def draw(self, rng: np.random.Generator) -> OverrideValue:
        """One of the values."""
        p = None if self.weights is None else np.asarray(self.weights) / sum(self.weights)
        return self.values[int(rng.choice(len(self.values), p=p))]  # type: ignore[no-any-return]


class Integers(_Table):
    """``dist = "integers"``: a whole number low <= k <= high (both inclusive)."""

    dist: Literal["integers"]
    low: int
    high: int

    @model_validator(mode="after")
    def _bounds(self) -> Integers:
        if self.low > self.high:
            raise ValueError(f"low {self.low} > high {self.high}; swap them")
        return self

    def draw(self, rng: np.random.Generator) -> OverrideValue:
        """One integer."""
        return int(rng.integers(self.low, self.high, endpoint=True))


class Wind(_Table):
    """``dist = "wind"``: a horizontal wind NED vector [m/s] from a uniform speed and a uniform direction it blows
    FROM (degrees clockwise from north), e.g. for ``jsbsim.wind_ned_mps``.
    """

    dist: Literal["wind"]
    speed_mps: tuple[_NonNegative, _NonNegative]
    from_deg: tuple[_FiniteFloat, _FiniteFloat] = (0.0, 360.0)
    down_mps: _FiniteFloat = 0.0

    @model_validator(mode="after")
    def _bounds(self) -> Wind:
        if self.speed_mps[0] > self.speed_mps[1] or self.from_deg[0] > self.from_deg[1]:
            raise ValueError("speed_mps and from_deg are [low, high] with low <= high")
        return self

    def draw(self, rng: np.random.Generator) -> OverrideValue:
        """[north, east, down] wind velocity (the air moves TOWARDS from_deg + 180)."""
        speed = float(rng.uniform(*self.speed_mps))
        frm = math.radians(float(rng.uniform(*self.from_deg)))
        return [-speed * math.cos(frm), -speed * math.sin(frm), float(self.down_mps)]

    @staticmethod
    def describe(value: Sequence[float]) -> tuple[float, float]:
        """(speed_mps, from_deg in [0, 360)) of a drawn wind vector, for report columns."""
        n, e = float(value[0]), float(value[1])
        return math.hypot(n, e), math.degrees(math.atan2(-e, -n)) % 360.0


Distribution = Annotated[Uniform | Normal | Choice | Integers | Wind, Field(discriminator="dist")]
DIST_NAMES = ("uniform", "normal", "choice", "integers", "wind")


class CampaignSection(_Table):
    """[campaign]: what to fly and how many times."""

    name: str = Field(min_length=1, max_length=80, pattern=r"^[^\x00-\x1f\x7f]+$")
    description: str = ""
    scenario: str | None = None  #: built-in name or a path relative to the campaign file; None = the default
    model: Literal["point-mass", "jsbsim"] | None = None
    seed: int = Field(0, ge=0, le=2**63 - 1)
    samples: int = Field(1, ge=1, le=1_000_000)
    case_timeout_s: Annotated[float, Field(gt=0, le=7 * 86400, allow_inf_nan=False)] | None = None


class CampaignFile(_Table):
    """The whole campaign file."""

    campaign: CampaignSection
    grid: dict[str, list[Any]] = Field(default_factory=dict)
    random: dict[str, Distribution] = Field(default_factory=dict)


@dataclass(frozen=True, slots=True)
class Case:
    """One case of a campaign: the base scenario with these overrides, flown with this seed."""

    index: int
    grid_index: int
    sample: int
    seed: int
    overrides: tuple[tuple[str, OverrideValue], ...]
    #: sha256 of the case's resolved scenario and model: what ``--resume`` matches on
    hash: str

    def override_dict(self) -> dict[str, OverrideValue]:
        """The dotted-key overrides including the case seed (what :func:`with_overrides` takes)."""
        return {**dict(self.overrides), "scenario.seed": self.seed}


@dataclass(frozen=True, slots=True)
class CampaignPlan:
    """A validated campaign: its file contents, base scenario and every case."""

    source: str
    spec: CampaignFile
    base: Scenario
    base_spec: str  #: how to name the base scenario on a command line (file path or built-in name)
    model: str
    cases: tuple[Case, ...]

    @property
    def grid_keys(self) -> tuple[str, ...]:
        """The grid factors, in file order."""
        return tuple(self.spec.grid)

    @property
    def random_keys(self) -> tuple[str, ...]:
        """The random factors, in file order."""
        return tuple(self.spec.random)

    @property
    def fingerprint(self) -> str:
        """What identifies the campaign's cases: a hash over every case hash, in order (``--resume`` checks it)."""
        return hashlib.sha256("".join(c.hash for c in self.cases).encode()).hexdigest()

    def rerun_command(self, case: Case) -> str:
        """The exact ``formflight run`` command that re-flies one case."""
        parts = ["formflight", "run", _shell_quote(self.base_spec), "--model", self.model]
        for key, value in case.overrides:
            parts += ["--set", _shell_quote(f"{key}={_toml_value(value)}")]
        parts += ["--seed", str(case.seed)]
        return " ".join(parts)


def _plain(x: np.ndarray | float) -> OverrideValue:
    out = np.asarray(x).tolist()
    return float(out) if isinstance(out, float | int) else out


def _toml_value(value: OverrideValue) -> str:
    if isinstance(value, str):
        return value if value.replace("-", "").replace("_", "").isalnum() else json.dumps(value)
    return json.dumps(value) if not isinstance(value, bool) else ("true" if value else "false")


def _shell_quote(text: str) -> str:
    import shlex

    return shlex.quote(text)


def _flatten(table: Mapping[str, Any], prefix: str = "", *, leaf_key: str | None = None) -> dict[str, Any]:
    """TOML read ``a.b = 1`` as nested tables; campaigns name scenario keys by their dotted path."""
    out: dict[str, Any] = {}
    for key, value in table.items():
        path = f"{prefix}{key}"
        if isinstance(value, dict) and (leaf_key is None or leaf_key not in value):
            out.update(_flatten(value, f"{path}.", leaf_key=leaf_key))
        else:
            out[path] = value
    return out


def _format(exc: ValidationError, source: str) -> str:
    err = exc.errors()[0]
    if err["type"] == "union_tag_invalid" or (err["type"] == "union_tag_not_found"):
        loc = ".".join(str(p) for p in err["loc"])
        got = err.get("ctx", {}).get("tag", "")
        hint = difflib.get_close_matches(str(got), DIST_NAMES, n=1)
        tail = f" Did you mean '{hint[0]}'?" if hint else ""
        return (f"{source}: {loc}: unknown distribution {got!r}; use dist = one of {', '.join(DIST_NAMES)}.{tail}")
    return f"{source}: {format_validation_error(CampaignFile, exc)}"


def parse_campaign(
    data: Mapping[str, Any], *, source: str = "<campaign>", base_dir: Path | None = None
) -> CampaignPlan:
    """Validate a campaign given as a TOML-shaped dict and expand (and validate) every case.

    Raises :class:`CampaignError` with one line for the first problem: an unknown key or distribution, low > high,
    an empty grid list, or a case whose overrides make an invalid scenario.
    """
    raw = dict(data)
    raw["grid"] = _flatten(raw.get("grid", {}))
    raw["random"] = _flatten(raw.get("random", {}), leaf_key="dist")
    for key, values in raw["grid"].items():
        if not isinstance(values, list):
            raise CampaignError(f"{source}: grid.{key}: give a list of values, e.g. [0.5, 0.6]")
        if not values:
            raise CampaignError(f"{source}: grid.{key}: the value list is empty; give at least one value")
    for key, dist in raw["random"].items():
        if not isinstance(dist, dict) or "dist" not in dist:
            raise CampaignError(f"{source}: random.{key}: give a table with dist = one of {', '.join(DIST_NAMES)}")
    both = set(raw["grid"]) & set(raw["random"])
    if both:
        raise CampaignError(f"{source}: {sorted(both)[0]} is both a grid and a random factor; keep one")
    try:
        spec = CampaignFile.model_validate(raw)
    except ValidationError as exc:
        raise CampaignError(_format(exc, source)) from None
    c = spec.campaign
    base_spec = _base_spec(c.scenario, base_dir)
    try:
        base = load_scenario(base_spec)
    except ScenarioError as exc:
        raise CampaignError(f"{source}: campaign.scenario: {exc}") from None
    model = c.model or base.scenario.model
    cases = tuple(_expand(spec, base, model, source))
    return CampaignPlan(source, spec, base, base_spec, model, cases)


def _base_spec(name: str | None, base_dir: Path | None) -> str:
    if name is None:
        from sim.scenario import DEFAULT_SCENARIO

        return DEFAULT_SCENARIO
    if base_dir is not None and (name.endswith(".toml") or "/" in name):
        path = Path(name)
        return str(path if path.is_absolute() else (base_dir / path))
    return name


def case_seeds(campaign_seed: int, index: int) -> tuple[np.random.Generator, int]:
    """The factor generator and the scenario seed of case ``index`` (independent of every other case)."""
    factors = np.random.default_rng(np.random.SeedSequence(campaign_seed, spawn_key=(index, 0)))
    seed = int(np.random.SeedSequence(campaign_seed, spawn_key=(index, 1)).generate_state(1, np.uint32)[0])
    return factors, seed


def _expand(spec: CampaignFile, base: Scenario, model: str, source: str) -> list[Case]:
    grid_keys = list(spec.grid)
    points = list(itertools.product(*[spec.grid[k] for k in grid_keys])) or [()]
    samples = spec.campaign.samples
    cases = []
    for g, combo in enumerate(points):
        for s in range(samples):
            i = g * samples + s
            rng, seed = case_seeds(spec.campaign.seed, i)
            ov: list[tuple[str, OverrideValue]] = list(zip(grid_keys, combo, strict=True))
            ov += [(k, d.draw(rng)) for k, d in spec.random.items()]
            over = dict(ov)
            if "scenario.seed" in over:
                given = over.pop("scenario.seed")
                if not isinstance(given, int) or isinstance(given, bool):
                    raise CampaignError(f"{source}: scenario.seed: give whole numbers, got {given!r}")
                seed = given
                ov = [(k, v) for k, v in ov if k != "scenario.seed"]
            try:
                scn = with_overrides(base, **over, **{"scenario.seed": seed, "scenario.model": model})
            except ScenarioError as exc:
                msg = str(exc).split(": ", 1)[-1]
                raise CampaignError(f"{source}: case {i} ({_describe(ov)}): {msg}") from None
            cases.append(Case(i, g, s, seed, tuple(ov), case_hash(scn)))
    return cases


def _describe(ov: Sequence[tuple[str, OverrideValue]]) -> str:
    return ", ".join(f"{k}={_toml_value(v)}" for k, v in ov) or "base scenario"


def case_hash(scn: Scenario) -> str:
    """Content hash of a fully resolved case scenario (its model and seed included)."""
    text = json.dumps(scn.model_dump(mode="json"), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def load_campaign(path: str | Path) -> CampaignPlan:
    """Read, validate and expand a campaign file (a path, or the name of a shipped campaign)."""
    p = resolve_campaign_path(path)
    try:
        text = p.read_text(encoding="utf-8-sig")
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise CampaignError(f"{p}: not valid TOML ({exc}); fix the syntax at that line") from None
    except UnicodeDecodeError:
        raise CampaignError(f"{p}: not a UTF-8 text file; give a TOML campaign file") from None
    return parse_campaign(data, source=str(p), base_dir=p.parent)


def builtin_campaigns() -> dict[str, Path]:
    """Campaign files shipped with formflight, by name."""
    from campaigns import CAMPAIGN_DIR

    return {p.stem: p for p in sorted(CAMPAIGN_DIR.glob("*.toml"))}


def resolve_campaign_path(spec: str | Path) -> Path:
    """A campaign file path or the name of a shipped campaign."""
    path = Path(spec)
    if path.is_file():
        return path
    shipped = builtin_campaigns()
    if str(spec) in shipped:
        return shipped[str(spec)]
    hint = difflib.get_close_matches(str(spec), list(shipped), n=1)
    tail = f" Did you mean '{hint[0]}'?" if hint else f" Shipped campaigns: {', '.join(shipped)}."
    raise CampaignError(f"{spec}: no such campaign file.{tail}")
