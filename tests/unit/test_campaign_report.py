"""The campaign report summarises each metric by its bad tail: a minimum's worst (lowest) cases, a maximum's highest."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sim.experiments.campaign.report import METRICS, Metric, build_report
from sim.experiments.campaign.store import CASES_DIR, PartWriter, write_campaign_json

# one level of 20 cases: separations 29.6 (the worst) then 31..49 m; violations 0..1.9 m
SEP = [29.6, *np.arange(31.0, 50.0)]
VIOL = [0.1 * k for k in range(20)]


def _campaign(tmp_path: Path, *, obstacle: bool = False) -> Path:
    out = tmp_path / "c"
    out.mkdir(parents=True)
    write_campaign_json(out, {"campaign": {"name": "t", "seed": 1}, "base_scenario": "paper_scenario1",
                              "model": "point-mass", "n_cases": 20, "status": "complete",
                              "grid": {"controller.type": ["ppfc"]}, "factors": ["controller.type"]})
    w = PartWriter(out / CASES_DIR, ["controller.type"])
    w.add({"index": i, "hash": f"h{i}", "seed": i, "controller.type": "ppfc", "outcome": "completed",
           "requirements_met": True, "max_forming_time_s": 10.0 + i, "max_bound_violation_m": VIOL[i],
           "min_separation_m": SEP[i], "min_terrain_clearance_m": 136.0 - 4.6 * (i == 7),
           "min_obstacle_distance_m": 50.0 - i if obstacle else None} for i in range(20))
    w.flush()
    return out


def _table(report: str) -> tuple[list[str], list[str]]:
    head, row = (ln for ln in report.splitlines() if ln.startswith("|") and not ln.startswith("|---"))
    return [c.strip() for c in head.strip("|").split("|")], [c.strip() for c in row.strip("|").split("|")]


def test_minimum_metrics_are_summarised_by_their_worst_tail(tmp_path: Path) -> None:
    out = _campaign(tmp_path)
    report = build_report(out, figures=False).read_text()
    head, row = _table(report)
    cell = dict(zip(head, row, strict=True))
    sep = cell["min separation [m] (min / p5 / median, low = worse)"]
    assert sep == f"29.6 / {np.quantile(SEP, 0.05):.3g} / {np.median(SEP):.3g}"  # the worst case shown first
    assert cell["min terrain clearance [m] (min / p5 / median, low = worse)"].startswith("131 / ")
    viol = cell["max envelope violation [m] (median / p95 / max, high = worse)"]
    assert viol == f"{np.median(VIOL):.3g} / {np.quantile(VIOL, 0.95):.3g} / 1.9"
    assert "worst forming time [s] (median / p95 / max, high = worse)" in cell
    assert not any("obstacle" in h for h in head)  # no case has an obstacle distance: no column
    assert build_report(out, figures=False).read_text() == report  # deterministic


def test_obstacle_distance_shown_when_cases_have_it(tmp_path: Path) -> None:
    head, row = _table(build_report(_campaign(tmp_path, obstacle=True), figures=False).read_text())
    assert dict(zip(head, row, strict=True))["min obstacle distance [m] (min / p5 / median, low = worse)"] \
        .startswith("31 / ")


@pytest.mark.parametrize("m", METRICS, ids=lambda m: m.key)
def test_every_minimum_or_margin_metric_is_low_is_worse(m: Metric) -> None:
    assert m.low_is_worse == (m.key.startswith("min_") or "margin" in m.key)
    assert Metric("delay_margin_ms", "margin").low_is_worse and not Metric("max_overshoot_m", "o").low_is_worse


def test_report_figure_shows_every_metric_with_its_bad_tail_named(tmp_path: Path) -> None:
    out = _campaign(tmp_path)
    build_report(out, figures=True)
    assert (out / "distributions.png").stat().st_size > 1000


def test_cases_without_a_value_are_counted_not_hidden(tmp_path: Path) -> None:
    out = _campaign(tmp_path)
    w = PartWriter(out / CASES_DIR, ["controller.type"])  # two cases that never formed: no forming time
    w.add({"index": i, "hash": f"h{i}", "seed": i, "controller.type": "ppfc", "outcome": "completed",
           "requirements_met": False, "max_forming_time_s": None, "max_bound_violation_m": 5.0,
           "min_separation_m": 20.0, "min_terrain_clearance_m": 130.0} for i in (20, 21))
    w.flush()
    report = build_report(out, figures=False).read_text()
    head, row = _table(report)
    cell = dict(zip(head, row, strict=True))
    assert cell["worst forming time [s] (median / p95 / max, high = worse)"].endswith(" (20 of 22)")
    assert cell["min separation [m] (min / p5 / median, low = worse)"].startswith("20 / ")
    assert not cell["min separation [m] (min / p5 / median, low = worse)"].endswith(")")
    assert "(k of n): only k of the level's n cases have that value" in report
    assert "(k of n)" not in build_report(_campaign(tmp_path / "full"), figures=False).read_text()


def test_summary_row_counts_the_commands_not_flown() -> None:
    """commands_not_flown (a list of records) becomes a count column, not an empty string or nothing."""
    from sim.experiments.campaign.engine import summary_row

    none = summary_row({"formation_events": [], "commands_not_flown": []})
    two = summary_row({"formation_events": [], "commands_not_flown": [
        {"formation": "F2", "t_command_s": 20.0, "deadline_s": 30.0},
        {"formation": "F1", "t_command_s": 40.0, "deadline_s": None}]})
    assert none["n_commands_not_flown"] == 0 and two["n_commands_not_flown"] == 2
    assert "commands_not_flown" not in none and "commands_not_flown" not in two
