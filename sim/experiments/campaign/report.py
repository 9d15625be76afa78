"""The campaign report: success rate per factor level with confidence intervals, metric distributions, worst cases.

Built from the Parquet datasets alone (``formflight campaign report DIR`` rebuilds it), so a report can be made
for a campaign that is still running or was interrupted.
"""

from __future__ import annotations

import math
import shlex
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sim.experiments.campaign.store import CASES_DIR, read_campaign_json, read_rows
from sim.output.campaign_plots import LevelRate

REPORT_MD = "report.md"


@dataclass(frozen=True, slots=True)
class Metric:
    """A case metric the report summarises per factor level, and which of its tails is the bad one.

    A ``min_*`` quantity or a margin is bad when small: its summary is min / p5 / median (the worst tail),
    a max-type one (violation, overshoot, time) median / p95 / max. ``optional``: shown only when a case has it.
    """

    key: str
    label: str
    optional: bool = False

    @property
    def low_is_worse(self) -> bool:
        """True for a quantity whose small values are the bad ones (a minimum distance, a margin)."""
        return self.key.startswith("min_") or "margin" in self.key

    @property
    def summary_label(self) -> str:
        """The column header: the label and the three statistics the cells give, worst tail named."""
        stats = "min / p5 / median, low = worse" if self.low_is_worse else "median / p95 / max, high = worse"
        return f"{self.label} ({stats})"

    @property
    def axis_label(self) -> str:
        """The label of the metric's panels in distributions.png."""
        return f"{self.label}\n({'low' if self.low_is_worse else 'high'} = worse)"

    def cell(self, x: np.ndarray, n_cases: int) -> str:
        """The three statistics of ``x`` (the values of a level's ``n_cases`` cases), worst-tail end first.

        "(k of n)" when only k cases have a value (the others cannot be ranked: never formed, an error).
        """
        if x.size == 0:
            return "-"
        if self.low_is_worse:
            text = f"{x.min():.3g} / {np.quantile(x, 0.05):.3g} / {np.median(x):.3g}"
        else:
            text = f"{np.median(x):.3g} / {np.quantile(x, 0.95):.3g} / {x.max():.3g}"
        return text if x.size >= n_cases else f"{text} ({x.size} of {n_cases})"


#: the metrics whose distributions the report shows
METRICS = (
    Metric("max_forming_time_s", "worst forming time [s]"),
    Metric("max_bound_violation_m", "max envelope violation [m]"),
    Metric("min_separation_m", "min separation [m]"),
    Metric("min_terrain_clearance_m", "min terrain clearance [m]"),
    Metric("min_obstacle_distance_m", "min obstacle distance [m]", optional=True),
)
#: a random (continuous) factor is shown in this many quantile bins
N_BINS = 4
WORST_N = 10


def wilson_interval(successes: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    """95 % Wilson score interval of a success rate (well behaved at 0 and n, unlike the normal interval)."""
    if n == 0:
        return (math.nan, math.nan)
    p = successes / n
    den = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return (max(0.0, centre - half), min(1.0, centre + half))


@dataclass(frozen=True, slots=True)
class Level:
    """One level of a factor: its label and the indices of the rows in it."""

    label: str
    rows: tuple[int, ...]


@dataclass(frozen=True, slots=True)
class FactorLevels:
    """How the rows split over one factor."""

    factor: str
    levels: tuple[Level, ...]


def factor_levels(rows: Sequence[Mapping[str, Any]], factor: str, *, categorical: bool) -> FactorLevels:
    """Levels of a factor: each value of a grid factor, or quantile bins of a numeric random factor."""
    vals = [r.get(factor) for r in rows]
    if categorical or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in vals):
        labels = [_label(v) for v in vals]
        order = list(dict.fromkeys(labels))
        return FactorLevels(factor, tuple(Level(lab, tuple(i for i, x in enumerate(labels) if x == lab))
                                          for lab in order))
    x = np.asarray(vals, dtype=float)
    edges = np.unique(np.quantile(x, np.linspace(0, 1, N_BINS + 1)))
    if edges.size < 2:
        return FactorLevels(factor, (Level(f"{edges[0]:.3g}", tuple(range(len(rows)))),))
    idx = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, edges.size - 2)
    levels = []
    for b in range(edges.size - 1):
        members = tuple(int(i) for i in np.flatnonzero(idx == b))
        if members:
            levels.append(Level(f"{edges[b]:.3g}-{edges[b + 1]:.3g}", members))
    return FactorLevels(factor, tuple(levels))


def level_rates(rows: Sequence[Mapping[str, Any]], fl: FactorLevels) -> tuple[str, list[LevelRate]]:
    """The success rate and its Wilson interval for every level of a factor."""
    out = []
    for lev in fl.levels:
        k = sum(1 for i in lev.rows if rows[i].get("requirements_met"))
        lo, hi = wilson_interval(k, len(lev.rows))
        out.append(LevelRate(lev.label, len(lev.rows), k / len(lev.rows), lo, hi))
    return fl.factor, out


def _label(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:g}"
    if isinstance(v, list):
        return "[" + ", ".join(_label(x) for x in v) + "]"
    return str(v)


def report_factors(meta: Mapping[str, Any], rows: Sequence[Mapping[str, Any]]) -> list[FactorLevels]:
    """The factors the report splits by: grid factors as they are, random ones binned (a wind by its speed)."""
    out = [factor_levels(rows, k, categorical=True) for k in meta.get("grid", {})]
    for key, dist in meta.get("random", {}).items():
        shown = f"{key}.speed_mps" if dist.get("dist") == "wind" else key
        if all(isinstance(r.get(shown), int | float) and not isinstance(r.get(shown), bool) for r in rows):
            out.append(factor_levels(rows, shown, categorical=False))
        elif dist.get("dist") in ("choice", "integers"):
            out.append(factor_levels(rows, shown, categorical=True))
    return out


def rerun_command(meta: Mapping[str, Any], row: Mapping[str, Any]) -> str:
    """The exact ``formflight run`` command that re-flies one case (scenario, overrides, seed)."""
    parts = ["formflight", "run", shlex.quote(str(meta["base_scenario"])), "--model", str(meta["model"])]
    for key in meta.get("factors", []):
        if key in row and key != "scenario.seed":
            parts += ["--set", shlex.quote(f"{key}={_toml(row[key])}")]
    parts += ["--seed", str(row["seed"])]
    return " ".join(parts)


def _toml(v: Any) -> str:
    import json

    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return v if v.replace("-", "").replace("_", "").isalnum() else json.dumps(v)
    return json.dumps(v)


def worst_cases(rows: Sequence[dict[str, Any]], n: int = WORST_N) -> list[dict[str, Any]]:
    """Failed cases first, then the largest envelope violation, then the smallest separation."""

    def key(r: dict[str, Any]) -> tuple[Any, ...]:
        viol = r.get("max_bound_violation_m")
        sep = r.get("min_separation_m")
        return (bool(r.get("requirements_met")), -(viol if isinstance(viol, int | float) else math.inf),
                sep if isinstance(sep, int | float) else -math.inf, r["index"])

    return sorted(rows, key=key)[:n]


def _num(rows: Sequence[Mapping[str, Any]], idx: Sequence[int], key: str) -> np.ndarray:
    """The finite numeric values of ``key`` in the rows ``idx`` (as distributions.png plots them)."""
    vals = [rows[i].get(key) for i in idx]
    return np.asarray([v for v in vals if isinstance(v, int | float) and not isinstance(v, bool)
                       and math.isfinite(v)], dtype=float)


def _md(text: str) -> str:
    return text.replace("|", "\\|")


def build_report(out_dir: Path, *, figures: bool = True) -> Path:
    """Write report.md (and its figures) for the campaign in ``out_dir``; returns the report's path."""
    meta = read_campaign_json(out_dir)
    rows = read_rows(out_dir / CASES_DIR)
    met = sum(1 for r in rows if r.get("requirements_met"))
    lo, hi = wilson_interval(met, len(rows))
    outcomes: dict[str, int] = {}
    for r in rows:
        outcomes[str(r["outcome"])] = outcomes.get(str(r["outcome"]), 0) + 1
    c = meta.get("campaign", {})
    lines = [
        f"# Campaign {_md(str(c.get('name', '')))}",
        "",
        _md(str(c.get("description", ""))),
        "",
        f"Base scenario `{meta.get('base_scenario')}` on `{meta.get('model')}`, campaign seed {c.get('seed')}, "
        f"{len(rows)} of {meta.get('n_cases')} cases in the dataset ({meta.get('status')}).",
        "",
        f"**Requirements met: {met} of {len(rows)}** ({_pct(met, len(rows))}, 95 % CI {_pct_f(lo)}-{_pct_f(hi)}). "
        "Outcomes: " + ", ".join(f"{k} {v}" for k, v in sorted(outcomes.items())) + ".",
        "",
    ]
    factors = report_factors(meta, rows) if rows else []
    every = range(len(rows))
    metrics = [m for m in METRICS if not m.optional or _num(rows, every, m.key).size]
    fig_names: list[str] = []
    if figures and rows and factors:
        from sim.output.campaign_plots import distribution_figure, success_rate_figure

        fig_names.append(success_rate_figure(out_dir / "success_rate.png", [level_rates(rows, fl) for fl in factors]))
        fig_names.append(distribution_figure(out_dir / "distributions.png", rows, factors,
                                             [(m.key, m.axis_label) for m in metrics]))
    partial = False
    for fl in factors:
        lines += [f"## {_md(fl.factor)}", "",
                  "| level | cases | requirements met | 95 % CI | "
                  + " | ".join(m.summary_label for m in metrics) + " |",
                  "|---|---|---|---|" + "---|" * len(metrics)]
        for lev in fl.levels:
            k = sum(1 for i in lev.rows if rows[i].get("requirements_met"))
            a, b = wilson_interval(k, len(lev.rows))
            cells = [m.cell(_num(rows, lev.rows, m.key), len(lev.rows)) for m in metrics]
            partial = partial or any(c.endswith(")") for c in cells)
            lines.append(f"| {_md(lev.label)} | {len(lev.rows)} | {_pct(k, len(lev.rows))} | "
                         f"{_pct_f(a)}-{_pct_f(b)} | " + " | ".join(cells) + " |")
        lines.append("")
    if partial:
        lines += ["(k of n): only k of the level's n cases have that value; the others (a case that never formed, "
                  "one that ended in an error) are not in its statistics.", ""]
    for name in fig_names:
        lines += [f"![{name}]({name})", ""]
    lines += ["## Worst cases", "", "Re-fly one with its command (scenario, overrides and seed).", ""]
    for r in worst_cases(rows):
        why = r.get("requirements_failed") or r.get("outcome_detail") or ""
        lines += [f"- case {r['index']}: {r['outcome']}, requirements "
                  f"{'met' if r.get('requirements_met') else 'NOT met'}"
                  f"{': ' + _md(str(why)) if why else ''}; violation {_fmt(r.get('max_bound_violation_m'), 'm')}, "
                  f"min separation {_fmt(r.get('min_separation_m'), 'm')}",
                  f"  `{rerun_command(meta, r)}`"]
    path = out_dir / REPORT_MD
    tmp = out_dir / f".{REPORT_MD}.tmp"
    tmp.write_text("\n".join(lines).rstrip() + "\n", encoding="utf-8")
    tmp.replace(path)
    return path


def _pct(k: int, n: int) -> str:
    return "-" if n == 0 else f"{100.0 * k / n:.1f} %"


def _pct_f(x: float) -> str:
    return "-" if math.isnan(x) else f"{100.0 * x:.1f} %"


def _fmt(v: Any, unit: str) -> str:
    return f"{v:.3g} {unit}" if isinstance(v, int | float) and not isinstance(v, bool) else "-"
