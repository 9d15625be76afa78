"""Parameter sweeps: the Cartesian product of scenario overrides x seeds, flown on the campaign engine (Dask).

Each case is the base scenario with dotted-key overrides (``controller.ppfc.p_per_s=0.6``), re-validated before
anything runs, so a bad key or value fails the whole sweep up front with the usual one-line error.
"""

from __future__ import annotations

import itertools
import os
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from sim.results import RunSummary
from sim.scenario import Scenario, ScenarioError, parse_override_values, with_overrides

#: summary.json fields copied into sweep.csv, in this order.
METRICS = (
    "outcome",
    "requirements_met",
    "requirements_failed",
    "formation_time_s",
    "settling_time_s",
    "max_bound_violation_m",
    "max_overshoot_m",
    "min_separation_m",
    "min_terrain_clearance_m",
    "min_obstacle_distance_m",
    "max_accel_ratio",
    "saturated_fraction",
    "funnel_resets",
    "sim_time_s",
    "wall_time_s",
)


@dataclass(frozen=True, slots=True)
class Case:
    """One sweep case: its index, overrides (dotted key -> value) and seed."""

    index: int
    overrides: tuple[tuple[str, Any], ...]
    seed: int


def parse_set(spec: str) -> tuple[str, list[Any]]:
    """``KEY=V1,V2,...`` -> (key, values); values are TOML literals (numbers, true/false, strings, ``[0,5,0]``)."""
    if "=" not in spec:
        raise ScenarioError(f"--set {spec!r}: expected KEY=V1,V2,... e.g. controller.ppfc.p_per_s=0.5,0.6")
    key, _, vals = spec.partition("=")
    key = key.strip()
    if not key or not vals.strip():
        raise ScenarioError(f"--set {spec!r}: expected KEY=V1,V2,... e.g. planner.cost_c_m=0,400")
    try:  # commas inside [..] do not split, so a vector key can vary: jsbsim.wind_ned_mps=[0,5,0],[0,10,0]
        return key, parse_override_values(vals)
    except ScenarioError as exc:
        raise ScenarioError(f"--set {key}: {exc}") from None


def parse_seeds(spec: str | None, default: int) -> list[int]:
    """``3``, ``0-4`` or ``1,5,9`` -> list of seeds; None -> [default]."""
    if spec is None:
        return [default]
    try:
        if "-" in spec and "," not in spec:
            a, b = (int(v) for v in spec.split("-", 1))
            if b < a:
                raise ValueError
            return list(range(a, b + 1))
        return [int(v) for v in spec.split(",")]
    except ValueError:
        raise ScenarioError(f"--seeds {spec!r}: give N, A-B (A <= B) or a comma list of whole numbers") from None


def build_cases(base: Scenario, sets: Sequence[tuple[str, list[Any]]], seeds: Sequence[int]) -> list[Case]:
    """Every combination, validated now (raises ScenarioError naming the key for the first bad case)."""
    keys = [k for k, _ in sets]
    cases = []
    for i, (combo, seed) in enumerate(itertools.product(itertools.product(*[v for _, v in sets]), seeds)):
        ov = tuple(zip(keys, combo, strict=True))
        with_overrides(base, **dict(ov), **{"scenario.seed": seed})
        cases.append(Case(i, ov, seed))
    return cases


@dataclass(frozen=True, slots=True)
class SweepRecord:
    """One flown case: its summary, or the error that stopped it (exactly one of the two)."""

    case: Case
    summary: RunSummary | None
    error: str | None = None

    def __post_init__(self) -> None:
        if (self.summary is None) == (self.error is None):
            raise ValueError(f"SweepRecord {self.case.index}: give a summary or an error, not both or neither")

    @property
    def completed(self) -> bool:
        """True when the case flew to its end."""
        return self.summary is not None and self.summary.completed

    def summary_json(self) -> dict[str, Any]:
        """The case's summary.json content (an ``error`` outcome with its message when the case raised)."""
        if self.summary is None:
            return {"outcome": "error", "outcome_detail": self.error}
        return self.summary.to_json()

    def to_json(self) -> dict[str, Any]:
        """sweep.json record: case, seed, the swept values, the summary."""
        return {"case": self.case.index, "seed": self.case.seed, **dict(self.case.overrides),
                "summary": self.summary_json()}


def run_sweep(
    base: Scenario, cases: Sequence[Case], *, jobs: int = 1, model: str | None = None, progress: bool = False
) -> list[SweepRecord]:
    """Fly every case on the campaign engine (a Dask LocalCluster of ``jobs`` workers); records in case order.

    A sweep is a grid-only campaign: the same task function, failure isolation (a case that raises is recorded
    with its error; a worker that dies is retried once) and worker processes that die with this one.
    """
    from sim.experiments.campaign.engine import CaseResult, CaseTask, fly_cases
    from sim.experiments.campaign.spec import Case as CampaignCase
    from sim.experiments.campaign.spec import case_hash

    model_name = model or base.scenario.model
    tasks = []
    for c in cases:
        scn = with_overrides(base, **dict(c.overrides), **{"scenario.seed": c.seed, "scenario.model": model_name})
        tasks.append(CaseTask(CampaignCase(c.index, c.index, 0, c.seed, c.overrides, case_hash(scn)),
                              model_name, None, None))
    results: dict[int, CaseResult] = {}
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(tasks), desc="sweep", unit="case", disable=None)

    def on_result(res: CaseResult) -> None:
        results[res.index] = res
        if bar is not None:
            bar.update()

    try:
        fly_cases(base.model_dump(mode="python"), tasks, on_result,
                  workers=max(1, min(jobs, len(tasks), os.cpu_count() or 1)))
    finally:
        if bar is not None:
            bar.close()
    out = []
    for c in cases:
        res = results[c.index]
        out.append(SweepRecord(c, res.summary, None if res.summary is not None else f"{res.outcome}: {res.detail}"))
    return out


def rows_for_csv(records: Sequence[SweepRecord], keys: Sequence[str]) -> tuple[list[str], list[list[Any]]]:
    """Header and rows of sweep.csv: case, seed, the swept keys, then :data:`METRICS`."""
    head = ["case", "seed", *keys, *METRICS]
    rows = []
    for r in records:
        s = r.summary_json()
        ov = dict(r.case.overrides)
        vals = [s.get(m, "") for m in METRICS]
        rows.append([r.case.index, r.case.seed, *[ov[k] for k in keys],
                     *["; ".join(v) if isinstance(v, list) else v for v in vals]])
    return head, rows


def seeds_matter(base: Scenario, cases: Sequence[Case], model: str | None = None) -> bool:
    """False when no case has anything random in it (no initial perturbation, no turbulence): seeds change nothing."""
    from sim.runner import random_sources

    over = {} if model is None else {"scenario.model": model}
    return any(random_sources(with_overrides(base, **dict(c.overrides), **over)) for c in cases)


def exit_status(records: Sequence[SweepRecord]) -> tuple[int, int]:
    """(cases that completed, cases that completed and met their requirements)."""
    done = [r for r in records if r.completed]
    return len(done), sum(1 for r in done if r.summary is not None and r.summary.requirements_met)
