"""``formflight reproduce``: the paper's reported numbers (reconstruction section 11) against ours.

The paper's values and tolerances are data (:data:`PAPER`, each written once); :func:`measure` flies the
experiments and measures every row; :func:`evaluate` judges each measurement by its row's tolerance. A row has
what the paper reports, what formflight gets, the unit, the tolerance, and a note where the paper cannot be
matched (and why, per the reconstruction).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from guidance.constants import G_MPS2
from planner.plan import Plan, turn_limits_rad
from sim.mission import mission_from_plan, plan_for
from sim.runner import RunOutput, run_scenario
from sim.scenario import Scenario, load_scenario, with_overrides
from sim.state import V

ToleranceKind = Literal["abs", "rel", "exact", "is", "at_most", "at_least", "above", "between", "none"]


@dataclass(frozen=True, slots=True)
class Tolerance:
    """What counts as a match, written once per row: it both judges a value and prints itself.

    ``abs``/``rel``: |ours - paper| <= a (``rel``: a is a fraction of the paper value); ``exact``: ours equals the
    paper value; ``is``: ours equals ``target`` (a word); ``at_most``/``at_least``/``above``: compared with a;
    ``between``: a <= ours <= b; ``none``: not judged. ``none_passes``: a missing value (never settled) passes
    ``above``.
    """

    kind: ToleranceKind
    a: float = 0.0
    b: float = 0.0
    target: str = ""
    none_passes: bool = False

    @property
    def text(self) -> str:
        """The tolerance column of reproduction.md."""
        return {
            "abs": f"+-{self.a:g}",
            "rel": f"+-{100 * self.a:g} %",
            "exact": "exact",
            "is": self.target,
            "at_most": f"<= {self.a:g}",
            "at_least": f">= {self.a:g}",
            "above": f"> {self.a:g}",
            "between": f"{self.a:.2f}-{self.b:.2f}",
            "none": "",
        }[self.kind]

    def within(self, ours: float | str | None, paper: float | str) -> bool | None:
        """True/False as ``ours`` matches; None when the row is not judged."""
        k = self.kind
        if k == "none":
            return None
        if ours is None:
            return self.none_passes
        if k == "is":
            return ours == self.target
        if k == "exact":
            if isinstance(ours, str) or isinstance(paper, str):
                return ours == paper
            return math.isclose(ours, paper, rel_tol=1e-9, abs_tol=1e-12)
        if isinstance(ours, str):
            raise TypeError(f"tolerance {self.text!r} needs a number, got {ours!r}")
        if k in ("abs", "rel"):
            if isinstance(paper, str):
                raise TypeError(f"tolerance {self.text!r} needs a numeric paper value, got {paper!r}")
            return abs(ours - paper) <= (self.a if k == "abs" else self.a * abs(paper)) + 1e-12
        if k == "at_most":  # _EPS: a saturated ratio of 1 + 2e-16 is at its limit
            return ours <= self.a + _EPS
        if k == "at_least":
            return ours >= self.a - _EPS
        if k == "above":
            return ours > self.a
        return self.a <= ours <= self.b


#: floating-point slack of the one-sided bounds
_EPS = 1e-9
#: guidance/integration step of every reproduction run [s] (the scenarios fly 0.05 s; finer is closer to the paper)
DEFAULT_DT_S = 0.01


def pm(a: float) -> Tolerance:
    """Absolute tolerance +-a."""
    return Tolerance("abs", a)


def pct(fraction: float) -> Tolerance:
    """Relative tolerance +-fraction of the paper value."""
    return Tolerance("rel", fraction)


EXACT, NOT_JUDGED = Tolerance("exact"), Tolerance("none")


@dataclass(frozen=True, slots=True)
class Expected:
    """One reported quantity of the paper: what it says and what counts as matching it (the data table)."""

    id: str
    item: str
    paper: float | str
    unit: str
    tolerance: Tolerance
    note: str = ""
    #: decimals of ``ours`` in the table (judged unrounded)
    digits: int = 4


#: The paper's reported numbers (reconstruction section 11) with their tolerances, in table order.
PAPER: tuple[Expected, ...] = (
    Expected("1a", "lower bound on p from T_s (paper-compatible bound R25)", 0.57, "1/s", pm(0.005),
             "ln(299)/10; the natural bound R24 gives a different value"),
    Expected("1b", "lower bound on p, natural reading R24 (varpi(T_s) <= delta |e0|)", 0.57, "1/s", pm(0.005),
             "R24 does not reproduce 0.57 (reconstruction section 4); formflight checks either, 'paper' by default"),
    Expected("1c", "chosen p", 0.6, "1/s", EXACT),
    Expected("2", "'formed' threshold per axis (delta * 20 m)", 0.4, "m", EXACT),
    Expected("3a", "F3 e_z: initial value", 20.0, "m", pm(0.01), digits=3),
    Expected("3b", "F3 e_z: upper bound at t = 0", 30.0, "m", pm(0.01), digits=3),
    Expected("3c", "F3 e_z: lower bound at t = 0", -0.4, "m", pm(0.01),
             "-l_down varpi0 = -0.01 x 30 = -0.3 m by the paper's own formula; -0.4 m equals -delta |e0|", digits=3),
    Expected("3d", "F3 e_z stays positive (no overshoot)", "yes", "", EXACT),
    Expected("3e", "F3 e_z: time to 0.4 m", 6.65, "s", pm(0.5), "reconstruction 6.61 s at dt = 2 ms"),
    Expected("4a", "F6 e_y: initial value", -20.0, "m", pm(0.01), digits=3),
    Expected("4b", "F6 e_y: time to -0.4 m", 6.65, "s", pm(0.5),
             "needs saturation reading B (about the gravity trim); under reading A F6 leaves its funnel"),
    Expected("5a", "F2 formed (all followers, scenario 1)", "within 10 s", "s", Tolerance("at_most", 10.0)),
    Expected("5b", "collisions (closest pair >= safety distance)", "none", "m", Tolerance("at_least", 10.0),
             "R_safe = 10 m"),
    Expected("5c", "controls inside the overload limits", "yes", "|a|/limit", Tolerance("at_most", 1.0)),
    Expected("5d", "follower speeds match the leader's at the end", 0.0, "m/s", Tolerance("at_most", 0.05)),
    Expected("6a", "DSFC F6 e_y overshoot", 14.0, "m", pm(3.0),
             "DSFC gains are not in the paper; the 'paper-like' preset (k1 = 1.5 1/s, tau2 = 1.5 s) is a fit",
             digits=2),
    Expected("6b", "DSFC F6 response (settling to 0.4 m)", 14.0, "s", pm(3.0)),
    Expected("7a", "DSFC closest pair", 8.4, "m", pm(1.5)),
    Expected("7b", "DSFC formation width after first reaching F2's 50 m", 64.0, "m", pm(5.0),
             "with our Table 2 the DSFC overshoots of F3/F5 point inward, so the width does not grow to 50 + 14 "
             "(reconstruction 13.7); the analogue is the overshoot past the slot (row 6a)", digits=2),
    Expected("8a", "turning limit for l = 400 m (R27-R28)", 150.0, "deg", pm(2.0),
             "2 atan(l / (V^2 / (g n_z))); R_safe does not enter", digits=2),
    Expected("8b", "per-step turn / climb limits used", "15 / 15", "deg", EXACT),
    Expected("9a", "c = 400: detour length", 3346.0, "m", pct(0.10),
             "our invented map (Table 1 is lost) gives a shorter detour", digits=1),
    Expected("9b", "c = 400: formation all F1", "all F1", "", EXACT),
    Expected("10a", "c = 0: through-gap length", 2873.0, "m", pct(0.10), digits=1),
    Expected("10b", "length ratio c=0 / c=400", round(2873 / 3346, 3), "", Tolerance("between", 0.80, 0.92),
             "0.891 is the best reachable on this layout with 15 deg per 400 m turns", digits=3),
    Expected("10c", "distance saved by shrinking", 473.0, "m", pct(0.25), digits=1),
    Expected("10d", "time saved at 40 m/s", 11.8, "s", pct(0.25), digits=2),
    Expected("10e", "planning time c = 0 / c = 400", "n/a", "ms", NOT_JUDGED, "not reported by the paper"),
    Expected("11a", "scenario 2: F1 formed from the initial states", 8.58, "s", pm(1.0),
             "8.58 s needs ~69 m initial error in the ideal law, infeasible under the overload limits "
             "(reconstruction 12); with the section-9 initial states we get the feasible analogue"),
    Expected("11b", "scenario 2: F2 formed before the gap", "within 10 s", "s", Tolerance("at_most", 10.0)),
    Expected("11c", "scenario 2: back to F1 at", 40.0, "s", pm(2.0)),
    Expected("11d", "scenario 2: every pair >= safety distance, no terrain strike", "yes", "", EXACT),
    Expected("12", "DSFC scenario 2: response time", "> 10 s, oscillating", "s",
             Tolerance("above", 10.0, none_passes=True), "never settling counts as > 10 s"),
    Expected("13", "l = 200 m (5 s legs): formation not ready when needed", "never steady", "",
             Tolerance("is", target="late"),
             "the paper's path turns often so it never settles, ours is straight so the failure shows as lateness"),
)


@dataclass(frozen=True, slots=True)
class Measured:
    """What formflight gets for one row, with a note about this run (joined after the row's own note)."""

    ours: float | str | None
    note: str = ""


@dataclass(frozen=True, slots=True)
class Row:
    """One reported quantity: the paper's value, ours, and whether it is within the tolerance."""

    id: str
    item: str
    paper: float | str
    ours: float | str | None
    unit: str
    tolerance: str
    within: bool | None
    note: str = ""


def evaluate(table: Sequence[Expected], measured: Mapping[str, Measured]) -> list[Row]:
    """Judge every row of ``table`` by its own tolerance (raises KeyError for a row that was not measured)."""
    rows = []
    for exp in table:
        m = measured[exp.id]
        ours = round(m.ours, exp.digits) if isinstance(m.ours, float) else m.ours
        note = "; ".join(n for n in (exp.note, m.note) if n)
        rows.append(Row(exp.id, exp.item, exp.paper, ours, exp.unit, exp.tolerance.text,
                        exp.tolerance.within(m.ours, exp.paper), note))
    return rows


def _settle(t: np.ndarray, e: np.ndarray, tol: float) -> float | None:
    ok = np.abs(e) <= tol
    bad = np.flatnonzero(~ok)
    if not ok[-1]:
        return None
    return float(t[bad[-1] + 1]) if bad.size else float(t[0])


def _channel(run: RunOutput, follower: int, axis: int) -> np.ndarray:
    return run.result.err_m[:, follower - 1, axis]


@dataclass(frozen=True, slots=True)
class ReproductionRuns:
    """The runs and plans behind the table (for the run directories and figures)."""

    s1_ppfc: RunOutput
    s1_dsfc: RunOutput
    s2_ppfc: RunOutput
    s2_dsfc: RunOutput
    plan_c0: Plan
    plan_c400: Plan
    s2: Scenario


def measure(dt_s: float | None = DEFAULT_DT_S) -> tuple[dict[str, Measured], ReproductionRuns]:
    """Fly every experiment and measure each row of :data:`PAPER`."""
    s1 = load_scenario("paper_scenario1")
    s2 = load_scenario("paper_mission")
    if dt_s is not None:
        s1 = with_overrides(s1, **{"scenario.dt_s": dt_s, "output.sample_dt_s": dt_s})
        s2 = with_overrides(s2, **{"scenario.dt_s": dt_s, "output.sample_dt_s": dt_s})
    tol_f = s1.formations.formed_tolerance_m
    m: dict[str, Measured] = {}

    # 1-2: settling-time bound on p
    pp = s1.controller.ppfc
    m["1a"] = Measured(s1.p_min_per_s())
    m["1b"] = Measured(with_overrides(s1, **{"controller.ppfc.p_bound": "natural"}).p_min_per_s())
    m["1c"] = Measured(pp.p_per_s)
    m["2"] = Measured(pp.delta * 20.0)

    # 3-5, 6-7: scenario 1 under PPFC and DSFC
    r_p = run_scenario(s1, controller="ppfc")
    r_d = run_scenario(s1, controller="dsfc")
    t = r_p.result.t_s
    e3 = _channel(r_p, 3, 2)
    m["3a"] = Measured(float(e3[0]))
    m["3b"] = Measured(float(r_p.result.bound_up_m[0, 2, 2]))
    m["3c"] = Measured(float(r_p.result.bound_lo_m[0, 2, 2]))
    m["3d"] = Measured("yes" if e3.min() > 0 else "no")
    m["3e"] = Measured(_settle(t, e3, tol_f), f"this run dt = {s1.scenario.dt_s:g} s")
    e6 = _channel(r_p, 6, 1)
    m["4a"] = Measured(float(e6[0]))
    m["4b"] = Measured(_settle(t, e6, tol_f))
    sp = r_p.summary
    m["5a"] = Measured(sp.formation_time_s)
    i, j = sp.min_separation_pair
    m["5b"] = Measured(sp.min_separation_m, f"closest pair F{i}-F{j}")
    m["5c"] = Measured(
        sp.max_accel_ratio,
        f"applied commands; the raw demand peaks at {sp.max_raw_accel_ratio:.2f}x and is saturated "
        f"{100 * sp.saturated_fraction:.1f} % of the time",
    )
    v = r_p.result.x[-1, :, V]
    m["5d"] = Measured(float(np.abs(v[1:] - v[0]).max()))

    sd = r_d.summary
    e6d = _channel(r_d, 6, 1)
    m["6a"] = Measured(float(max(0.0, e6d.max())))
    m["6b"] = Measured(_settle(r_d.result.t_s, e6d, tol_f))
    i, j = sd.min_separation_pair
    m["7a"] = Measured(sd.min_separation_m, f"F{i}-F{j} overshoot toward each other")
    x1z = r_d.result.err_m[:, :, 2] + np.array([o[2] for o in s1.formation("F2").offsets_m])
    width = np.maximum(x1z.max(axis=1), 0.0) - np.minimum(x1z.min(axis=1), 0.0)
    k0 = int(np.argmax(width <= 50.0 + 1e-6))
    m["7b"] = Measured(float(width[k0:].max()))

    # 8: turning limits
    dpsi, _ = turn_limits_rad(400.0, 40.0, G_MPS2, s1.limits.nz_max, s1.limits.ny_max)
    m["8a"] = Measured(math.degrees(dpsi))
    m["8b"] = Measured(f"{s2.planner.dpsi_step_max_deg:g} / {s2.planner.dtheta_step_max_deg:g}")

    # 9-10: planner
    p0 = plan_for(s2, cost_c_m=0.0)
    p400 = plan_for(s2, cost_c_m=400.0)
    m["9a"] = Measured(p400.length_m)
    m["9b"] = Measured("all F1" if p400.n_f2_legs == 0 else f"{p400.n_f2_legs} F2 legs")
    m["10a"] = Measured(p0.length_m, f"{p0.n_f2_legs} F2 leg(s) through the 90 m gap")
    m["10b"] = Measured(p0.length_m / p400.length_m)
    saved = p400.length_m - p0.length_m
    m["10c"] = Measured(saved)
    m["10d"] = Measured(saved / 40.0)
    m["10e"] = Measured(f"{1e3 * p0.planning_time_s:.1f} / {1e3 * p400.planning_time_s:.1f}")

    # 11-13: scenario 2 (the full mission)
    mission = mission_from_plan(s2, p0)
    r2 = run_scenario(s2, mission=mission)
    ev = r2.summary.formation_events
    m["11a"] = Measured(ev[0].forming_time_s)
    m["11b"] = Measured(ev[1].forming_time_s if len(ev) > 1 else None)
    f1b = ev[2] if len(ev) > 2 else None
    m["11c"] = Measured(
        None if f1b is None else f1b.t_command_s,
        "" if f1b is None else f"F1 re-formed at {fmt_s(f1b.formed_at_s)}",
    )
    s = r2.summary
    m["11d"] = Measured(
        "yes" if s.completed and s.safety_distance_kept else "no",
        f"closest pair {s.min_separation_m:.1f} m, min terrain clearance {s.min_terrain_clearance_m:.1f} m, "
        f"outcome {s.outcome.value}",
    )
    r2d = run_scenario(s2, controller="dsfc", mission=mission)
    sdd = r2d.summary
    m["12"] = Measured(
        sdd.formation_events[0].settled_at_s,
        f"overshoot {sdd.max_overshoot_m:.1f} m, closest pair {sdd.min_separation_m:.1f} m",
    )
    r200 = run_scenario(with_overrides(s2, **{"planner.step_m": 200.0}))
    late = [e for e in r200.summary.formation_events[1:] if e.formed_by_deadline is False]
    m["13"] = Measured(
        "late" if late else "in time",
        "; ".join(
            f"{e.formation} commanded {fmt_s(e.t_command_s)}, needed {fmt_s(e.deadline_s)}, "
            f"formed {fmt_s(e.formed_at_s)}"
            for e in late
        ) or "every command formed in time",
    )
    return m, ReproductionRuns(r_p, r_d, r2, r2d, p0, p400, s2)


def fmt_s(t_s: float | None) -> str:
    """A time in the notes: 2 decimals, or ``never``."""
    return "never" if t_s is None else f"{t_s:.2f} s"


def reproduce(dt_s: float | None = DEFAULT_DT_S) -> tuple[list[Row], ReproductionRuns]:
    """Run every experiment; return the judged rows and the runs/plans (for figures)."""
    measured, runs = measure(dt_s)
    return evaluate(PAPER, measured), runs


def md_cell(v: object) -> str:
    """A markdown table cell: ``|`` escaped, newlines flattened."""
    return str(v).replace("\\", "\\\\").replace("|", "\\|").replace("\n", " ")


def to_markdown(rows: list[Row]) -> str:
    """reproduction.md: one table row per reported quantity."""
    ok = sum(1 for r in rows if r.within is True)
    judged = sum(1 for r in rows if r.within is not None)
    lines = [
        "# formflight reproduction of Yao et al. 2023",
        "",
        f"{ok} of {judged} judged quantities within tolerance. Paper values from reconstruction section 11.",
        "",
        "| # | quantity | paper | ours | unit | tolerance | within | note |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        w = "n/a" if r.within is None else ("yes" if r.within else "**no**")
        cells = (r.id, r.item, r.paper, r.ours, r.unit, r.tolerance, w, r.note)
        lines.append("| " + " | ".join(md_cell(c) for c in cells) + " |")
    return "\n".join(lines) + "\n"


def write_reproduction(out: Path, dt_s: float | None = DEFAULT_DT_S, figures: bool = True) -> list[Row]:
    """Run everything and write reproduction.json, reproduction.md, the runs and figures into ``out``."""
    from sim.output.rundir import atomic_dir, manifest, write_json, write_run_dir

    rows, runs = reproduce(dt_s)

    def fill(tmp: Path) -> None:
        write_json(tmp / "reproduction.json", {"rows": [asdict(r) for r in rows], "manifest": manifest()})
        (tmp / "reproduction.md").write_text(to_markdown(rows))
        write_run_dir(tmp / "scenario1-ppfc", runs.s1_ppfc, figures=figures, companion=runs.s1_dsfc)
        write_run_dir(tmp / "scenario1-dsfc", runs.s1_dsfc, figures=figures)
        write_run_dir(tmp / "mission-ppfc", runs.s2_ppfc, figures=figures, companion=runs.s2_dsfc)
        if figures:
            from sim.output.plan_plots import write_plan_figures

            terrain = runs.s2.terrain_map()
            for key, plan in (("plan_c0", runs.plan_c0), ("plan_c400", runs.plan_c400)):
                d = tmp / key
                d.mkdir()
                write_json(d / "plan.json", plan.to_json_dict())
                write_plan_figures(plan, terrain, d)

    atomic_dir(out, fill)
    return rows
