"""What every ``formflight`` command shares: exit codes, the one error prefix, scenario loading, name slugs."""

from __future__ import annotations

import sys
import typing
from collections.abc import Iterable, Mapping
from typing import Any, NoReturn

import click

from sim.results import RunSummary, fmt_quantity
from sim.scenario import Scenario, ScenarioError, load_scenario
from sim.scenario.schema import ControllerName, ModelName

#: 0 completed and met its requirements; 1 ended badly (terrain strike, collision, diverged, stall, link lost);
#: 2 bad input (one line, nothing written; an impossible plan too); 3 completed but requirements NOT met;
#: 130 interrupted
EXIT_OK, EXIT_BAD_RUN, EXIT_BAD_INPUT, EXIT_INTERRUPTED = 0, 1, 2, 130
EXIT_REQUIREMENTS_NOT_MET = 3
#: every error line starts with this
ERROR_PREFIX = "formflight: error: "

#: options several commands share, defined once (the choices come from the scenario schema)
model_option = click.option("--model", type=click.Choice(typing.get_args(ModelName)), default=None,
                            help="Vehicle model (overrides the file).")
controller_option = click.option("--controller", type=click.Choice(typing.get_args(ControllerName)), default=None,
                                 help="Formation controller (overrides the file).")
set_option = click.option(
    "--set",
    "sets",
    multiple=True,
    metavar="KEY=VALUE",
    help="Override one dotted scenario key, e.g. --set jsbsim.wind_ned_mps=[0,5,0] (repeatable; TOML values).",
)
seed_option = click.option("--seed", type=click.IntRange(min=0), help="Random seed (overrides the file).")
duration_option = click.option(
    "--duration", "duration_s", type=click.FloatRange(min=0, min_open=True), help="Simulated time [s] (overrides)."
)


def fail(msg: str, code: int = EXIT_BAD_INPUT) -> NoReturn:
    """Print ``formflight: error: msg`` and exit with ``code``."""
    click.echo(f"{ERROR_PREFIX}{msg}", err=True)
    sys.exit(code)


def load_or_fail(spec: str | None, origins: Mapping[str, str] | None = None, **overrides: Any) -> Scenario:
    """Load a scenario (file or built-in name) with dotted-key overrides applied to the file's values before they
    are validated (so an override repairs a bad file value); bad input exits 2 with one line.

    ``origins`` (key -> option) names where an override came from in an error (default ``--set``).
    """
    try:
        return load_scenario(spec, overrides, origins=origins)
    except ScenarioError as exc:
        fail(str(exc))


def parse_sets(sets: tuple[str, ...]) -> dict[str, Any]:
    """``--set KEY=VALUE`` options as dotted overrides; a malformed one exits 2 with one line naming it."""
    from sim.scenario.load import parse_override_value

    out: dict[str, Any] = {}
    for spec in sets:
        key, sep, raw = spec.partition("=")
        if not sep or not key.strip():
            fail(f"--set {spec!r}: expected KEY=VALUE, e.g. --set controller.ppfc.p_per_s=0.8")
        try:
            out[key.strip()] = parse_override_value(raw)
        except ScenarioError as exc:
            fail(f"--set {key.strip()}: {exc}")
    return out


def load_with_options(
    spec: str | None,
    sets: tuple[str, ...],
    *,
    controller: str | None = None,
    model: str | None = None,
    seed: int | None = None,
    duration_s: float | None = None,
) -> Scenario:
    """A scenario with ``--set`` overrides, then the named options (which win over --set for the same key)."""
    options = {"controller.type": (controller, "--controller"), "scenario.model": (model, "--model"),
               "scenario.seed": (seed, "--seed"), "scenario.duration_s": (duration_s, "--duration")}
    given = {k: vo for k, vo in options.items() if vo[0] is not None}
    origins = {k: o for k, (_, o) in given.items()}
    return load_or_fail(spec, origins, **{**parse_sets(sets), **{k: v for k, (v, _) in given.items()}})


def check_start(scn: Scenario) -> str:
    """The initial state `run` flies from (same seed): exit 2 with one line if a UAV starts under the terrain or in
    a collision (bad input, as `check` says: nothing is flown or written); else ``check``'s one ``start`` line.

    `check`, `run`, `compare` and `mavlink stream` of a scenario call it before flying; campaigns and sweeps do not
    (a start spread per case is data there: the case records its terrain strike or collision).
    """
    import numpy as np

    from sim.checks import collision
    from sim.runner import initial_state

    x0 = initial_state(scn, np.random.default_rng(scn.scenario.seed))
    clr = scn.terrain_map().clearance_m(x0[:, :3])
    i = int(np.argmin(clr))
    if clr[i] < 0:
        fail(f"the start is under the terrain: UAV {i} starts {-clr[i]:.1f} m below the surface at x={x0[i, 0]:.0f} m, "
             f"z={x0[i, 2]:.0f} m; raise leader.position_m y or move the start")
    crash = collision(x0, scn.formations.collision_distance_m)
    if crash:
        fail(f"the start is a collision: {crash.replace('came within', 'start within')}; spread "
             "followers.initial_offsets_m or lower followers.initial_sigma_m")
    return f"start     {len(x0)} UAVs, lowest {clr[i]:.1f} m above the terrain"


def fmt_value(v: float | None, unit: str) -> str:
    """A time or distance for a one-line summary: ``never`` for None, else :func:`fmt_quantity` and the unit."""
    return "never" if v is None else f"{fmt_quantity(v)} {unit}"


def exit_code(summaries: Iterable[RunSummary]) -> int:
    """The exit code of one or more runs: 1 if any ended badly, else 3 if any missed its requirements, else 0."""
    runs = list(summaries)
    if not all(s.completed for s in runs):
        return EXIT_BAD_RUN
    return EXIT_OK if all(s.requirements_met for s in runs) else EXIT_REQUIREMENTS_NOT_MET


def verdict_text(s: RunSummary) -> str:
    """``completed, requirements met`` or ``completed, requirements NOT met (reason; reason)`` for one-liners."""
    head = s.outcome.value + (f" ({s.outcome_detail})" if s.outcome_detail else "")
    if s.requirements_met:
        unjudged = s.requirements_unjudged
        return f"{head}, requirements met" + (f" (not judged: {'; '.join(unjudged)})" if unjudged else "")
    reasons = [r for r in s.requirements_failed if not r.startswith("outcome ")]
    return f"{head}, requirements NOT met" + (f" ({'; '.join(reasons)})" if reasons else "")


def fmt_rtf(v: float | None) -> str:
    """A real-time factor as printed by every command (``n/a`` when the wall time was zero)."""
    return "n/a" if v is None else f"{v:.1f}x"


def slug(name: str) -> str:
    """A file-name-safe form of name: characters other than letters, digits, ``-`` and ``_`` become ``-``."""
    return "".join(c if c.isalnum() or c in "-_" else "-" for c in name).strip("-") or "run"
