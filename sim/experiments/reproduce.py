"""``formflight reproduce``: the paper's reported numbers (reconstruction section 11) against ours.

Each row: what the paper reports, what formflight gets, the unit, the tolerance that counts as a match, and
a note where the paper cannot be matched (and why, per the reconstruction).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from guidance.constants import G_MPS2
from planner.plan import turn_limits_rad
from sim.mission import mission_from_plan, plan_for
from sim.runner import RunOutput, run_scenario
from sim.scenario import Scenario, load_scenario, with_overrides
from sim.state import V


@dataclass(frozen=True, slots=True)
class Row:
    """One reported quantity."""

    id: str
    item: str
    paper: Any
    ours: Any
    unit: str
    tolerance: str
    within: bool | None
    note: str = ""


def _close(ours: float | None, paper: float, tol: float) -> bool:
    return ours is not None and abs(ours - paper) <= tol


def _settle(t: np.ndarray, e: np.ndarray, tol: float) -> float | None:
    ok = np.abs(e) <= tol
    bad = np.flatnonzero(~ok)
    if not ok[-1]:
        return None
    return float(t[bad[-1] + 1]) if bad.size else float(t[0])


def _channel(run: RunOutput, follower: int, axis: int) -> np.ndarray:
    return run.result.err_m[:, follower - 1, axis]


def reproduce(dt_s: float | None = 0.01) -> tuple[list[Row], dict[str, Any]]:
    """Run every experiment; return the rows and the runs/plans (for figures)."""
    s1 = load_scenario("paper_scenario1")
    s2 = load_scenario("paper_mission")
    if dt_s is not None:
        s1 = with_overrides(s1, **{"scenario.dt_s": dt_s, "output.sample_dt_s": dt_s})
        s2 = with_overrides(s2, **{"scenario.dt_s": dt_s, "output.sample_dt_s": dt_s})
    tol_f = s1.formations.formed_tolerance_m
    rows: list[Row] = []
    add = rows.append

    # 1-2: settling-time bound on p
    pp = s1.controller.ppfc
    p_paper = s1.p_min_per_s()
    p_nat = with_overrides(s1, **{"controller.ppfc.p_bound": "natural"}).p_min_per_s()
    add(
        Row(
            "1a",
            "lower bound on p from T_s (paper-compatible bound R25)",
            0.57,
            round(p_paper, 4),
            "1/s",
            "+-0.005",
            _close(p_paper, 0.57, 0.005),
            "ln(299)/10; the natural bound R24 gives a different value",
        )
    )
    add(
        Row(
            "1b",
            "lower bound on p, natural reading R24 (varpi(T_s) <= delta |e0|)",
            0.57,
            round(p_nat, 4),
            "1/s",
            "+-0.005",
            _close(p_nat, 0.57, 0.005),
            "R24 does not reproduce 0.57 (reconstruction section 4); formflight checks either, 'paper' by default",
        )
    )
    add(Row("1c", "chosen p", 0.6, pp.p_per_s, "1/s", "exact", pp.p_per_s == 0.6))
    add(
        Row(
            "2",
            "'formed' threshold per axis (delta * 20 m)",
            0.4,
            round(pp.delta * 20.0, 4),
            "m",
            "exact",
            math.isclose(pp.delta * 20.0, 0.4),
        )
    )

    # 3-5, 6-7: scenario 1 under PPFC and DSFC
    r_p = run_scenario(s1, controller="ppfc")
    r_d = run_scenario(s1, controller="dsfc")
    t = r_p.result.t_s
    e3 = _channel(r_p, 3, 2)
    lo3, up3 = r_p.result.bound_lo_m[:, 2, 2], r_p.result.bound_up_m[:, 2, 2]
    add(Row("3a", "F3 e_z: initial value", 20.0, round(float(e3[0]), 3), "m", "+-0.01", _close(float(e3[0]), 20, 0.01)))
    add(
        Row(
            "3b",
            "F3 e_z: upper bound at t = 0",
            30.0,
            round(float(up3[0]), 3),
            "m",
            "+-0.01",
            _close(float(up3[0]), 30, 0.01),
        )
    )
    add(
        Row(
            "3c",
            "F3 e_z: lower bound at t = 0",
            -0.4,
            round(float(lo3[0]), 3),
            "m",
            "+-0.01",
            _close(float(lo3[0]), -0.4, 0.01),
            "-l_down varpi0 = -0.01 x 30 = -0.3 m by the paper's own formula; -0.4 m equals -delta |e0|",
        )
    )
    add(
        Row(
            "3d",
            "F3 e_z stays positive (no overshoot)",
            "yes",
            "yes" if e3.min() > 0 else "no",
            "",
            "exact",
            bool(e3.min() > 0),
        )
    )
    t3 = _settle(t, e3, tol_f)
    add(
        Row(
            "3e",
            "F3 e_z: time to 0.4 m",
            6.65,
            t3,
            "s",
            "+-0.5",
            _close(t3, 6.65, 0.5),
            f"reconstruction 6.61 s at dt = 2 ms; this run dt = {s1.scenario.dt_s:g} s",
        )
    )
    e6 = _channel(r_p, 6, 1)
    t6 = _settle(t, e6, tol_f)
    add(
        Row(
            "4a", "F6 e_y: initial value", -20.0, round(float(e6[0]), 3), "m", "+-0.01", _close(float(e6[0]), -20, 0.01)
        )
    )
    add(
        Row(
            "4b",
            "F6 e_y: time to -0.4 m",
            6.65,
            t6,
            "s",
            "+-0.5",
            _close(t6, 6.65, 0.5),
            "needs saturation reading B (about the gravity trim); under reading A F6 leaves its funnel",
        )
    )
    sp = r_p.summary
    v = r_p.result.x[-1, :, V]
    add(
        Row(
            "5a",
            "F2 formed (all followers, scenario 1)",
            "within 10 s",
            sp["formation_time_s"],
            "s",
            "<= 10",
            sp["formation_time_s"] is not None and sp["formation_time_s"] <= 10.0,
        )
    )
    add(
        Row(
            "5b",
            "collisions (closest pair >= safety distance)",
            "none",
            sp["min_separation_m"],
            "m",
            f">= {s1.safety_distance_m:g}",
            sp["min_separation_m"] >= s1.safety_distance_m,
            f"closest pair F{sp['min_separation_pair'][0]}-F{sp['min_separation_pair'][1]}",
        )
    )
    add(
        Row(
            "5c",
            "controls inside the overload limits",
            "yes",
            sp["max_accel_ratio"],
            "|a|/limit",
            "<= 1",
            sp["max_accel_ratio"] <= 1.0,
            f"applied commands; the raw demand peaks at {sp['max_raw_accel_ratio']:.2f}x and is saturated "
            f"{100 * sp['saturated_fraction']:.1f} % of the time",
        )
    )
    dv = float(np.abs(v[1:] - v[0]).max())
    add(Row("5d", "follower speeds match the leader's at the end", 0.0, round(dv, 4), "m/s", "<= 0.05", dv <= 0.05))

    sd = r_d.summary
    e6d = _channel(r_d, 6, 1)
    over6 = float(max(0.0, e6d.max()))
    t6d = _settle(r_d.result.t_s, e6d, tol_f)
    add(
        Row(
            "6a",
            "DSFC F6 e_y overshoot",
            14.0,
            round(over6, 2),
            "m",
            "+-3",
            _close(over6, 14.0, 3.0),
            "DSFC gains are not in the paper; the 'paper-like' preset (k1 = 1.5 1/s, tau2 = 1.5 s) is a fit",
        )
    )
    add(Row("6b", "DSFC F6 response (settling to 0.4 m)", 14.0, t6d, "s", "+-3", _close(t6d, 14.0, 3.0)))
    add(
        Row(
            "7a",
            "DSFC closest pair",
            8.4,
            sd["min_separation_m"],
            "m",
            "+-1.5",
            _close(sd["min_separation_m"], 8.4, 1.5),
            f"F{sd['min_separation_pair'][0]}-F{sd['min_separation_pair'][1]} overshoot toward each other",
        )
    )
    x1z = r_d.result.err_m[:, :, 2] + np.array([o[2] for o in s1.formation("F2").offsets_m])
    width = np.maximum(x1z.max(axis=1), 0.0) - np.minimum(x1z.min(axis=1), 0.0)
    k0 = int(np.argmax(width <= 50.0 + 1e-6))
    w_after = float(width[k0:].max())
    add(
        Row(
            "7b",
            "DSFC formation width after first reaching F2's 50 m",
            64.0,
            round(w_after, 2),
            "m",
            "+-5",
            _close(w_after, 64.0, 5.0),
            "with our Table 2 the DSFC overshoots of F3/F5 point inward, so the width does not grow to 50 + 14 "
            "(reconstruction 13.7); the analogue is the overshoot past the slot (row 6a)",
        )
    )

    # 8: turning limits
    dpsi, dth = turn_limits_rad(400.0, 40.0, G_MPS2, s1.limits.nz_max, s1.limits.ny_max)
    add(
        Row(
            "8a",
            "turning limit for l = 400 m (R27-R28)",
            150.0,
            round(math.degrees(dpsi), 2),
            "deg",
            "+-2",
            _close(math.degrees(dpsi), 150.0, 2.0),
            "2 atan(l / (V^2 / (g n_z))); R_safe does not enter",
        )
    )
    add(
        Row(
            "8b",
            "per-step turn / climb limits used",
            15.0,
            s2.planner.dpsi_step_max_deg,
            "deg",
            "exact",
            s2.planner.dpsi_step_max_deg == 15.0 and s2.planner.dtheta_step_max_deg == 15.0,
        )
    )

    # 9-10: planner
    p0 = plan_for(s2, cost_c_m=0.0)
    p400 = plan_for(s2, cost_c_m=400.0)
    add(
        Row(
            "9a",
            "c = 400: detour length",
            3346.0,
            round(p400.length_m, 1),
            "m",
            "+-10 %",
            abs(p400.length_m - 3346.0) <= 334.6,
            "our invented map (Table 1 is lost) gives a shorter detour",
        )
    )
    add(
        Row(
            "9b",
            "c = 400: formation all F1",
            "all F1",
            "all F1" if p400.n_f2_legs == 0 else f"{p400.n_f2_legs} F2 legs",
            "",
            "exact",
            p400.n_f2_legs == 0,
        )
    )
    add(
        Row(
            "10a",
            "c = 0: through-gap length",
            2873.0,
            round(p0.length_m, 1),
            "m",
            "+-10 %",
            abs(p0.length_m - 2873.0) <= 287.3,
            f"{p0.n_f2_legs} F2 leg(s) through the 90 m gap",
        )
    )
    ratio = p0.length_m / p400.length_m
    add(
        Row(
            "10b",
            "length ratio c=0 / c=400",
            round(2873 / 3346, 3),
            round(ratio, 3),
            "",
            "0.80-0.92",
            0.80 <= ratio <= 0.92,
            "0.891 is the best reachable on this layout with 15 deg per 400 m turns",
        )
    )
    saved = p400.length_m - p0.length_m
    add(Row("10c", "distance saved by shrinking", 473.0, round(saved, 1), "m", "+-25 %", abs(saved - 473) <= 118))
    add(Row("10d", "time saved at 40 m/s", 11.8, round(saved / 40.0, 2), "s", "+-25 %", abs(saved / 40 - 11.8) <= 2.95))
    add(
        Row(
            "10e",
            "planning time c = 0 / c = 400",
            "n/a",
            f"{1e3 * p0.planning_time_s:.1f} / {1e3 * p400.planning_time_s:.1f}",
            "ms",
            "",
            None,
            "not reported by the paper",
        )
    )

    # 11-13: scenario 2 (the full mission)
    mission = mission_from_plan(s2, p0)
    r2 = run_scenario(s2, mission=mission)
    ev = r2.summary["formation_events"]
    add(
        Row(
            "11a",
            "scenario 2: F1 formed from the initial states",
            8.58,
            ev[0]["forming_time_s"],
            "s",
            "+-1",
            _close(ev[0]["forming_time_s"], 8.58, 1.0),
            "8.58 s needs ~69 m initial error in the ideal law, infeasible under the overload limits "
            "(reconstruction 12); with the section-9 initial states we get the feasible analogue",
        )
    )
    f2 = ev[1] if len(ev) > 1 else None
    add(
        Row(
            "11b",
            "scenario 2: F2 formed before the gap",
            "within 10 s",
            None if f2 is None else f2["forming_time_s"],
            "s",
            "<= 10",
            bool(f2 and f2["forming_time_s"] is not None and f2["forming_time_s"] <= 10),
        )
    )
    f1b = ev[2] if len(ev) > 2 else None
    add(
        Row(
            "11c",
            "scenario 2: back to F1 at",
            40.0,
            None if f1b is None else f1b["t_command_s"],
            "s",
            "+-2",
            bool(f1b and _close(f1b["t_command_s"], 40.0, 2.0)),
            "" if f1b is None else f"F1 re-formed at {f1b['formed_at_s']} s",
        )
    )
    add(
        Row(
            "11d",
            "scenario 2: every pair >= safety distance, no terrain strike",
            "yes",
            f"{r2.summary['min_separation_m']:.1f} m / {r2.summary['min_terrain_clearance_m']:.1f} m",
            "",
            "",
            r2.summary["outcome"] == "completed" and r2.summary["safety_distance_kept"],
        )
    )
    r2d = run_scenario(s2, controller="dsfc", mission=mission)
    ev_d = r2d.summary["formation_events"]
    st = ev_d[0]["settled_at_s"]
    add(
        Row(
            "12",
            "DSFC scenario 2: response time",
            "> 10 s, oscillating",
            st,
            "s",
            "> 10",
            st is None or st > 10.0,
            f"overshoot {r2d.summary['max_overshoot_m']:.1f} m, closest pair {r2d.summary['min_separation_m']:.1f} m",
        )
    )
    s200 = with_overrides(s2, **{"planner.step_m": 200.0})
    r200 = run_scenario(s200)
    late = [e for e in r200.summary["formation_events"][1:] if e["formed_by_deadline"] is False]
    note = "; ".join(
        f"{e['formation']} commanded {e['t_command_s']} s, needed {e['deadline_s']} s, formed {e['formed_at_s']} s"
        for e in late
    )
    add(
        Row(
            "13",
            "l = 200 m (5 s legs): formation not ready when needed",
            "never steady",
            "late" if late else "in time",
            "",
            "late",
            bool(late),
            (note or "every command formed in time")
            + "; the paper's path turns often so it never settles, ours is straight so the failure shows as lateness",
        )
    )
    rows = [replace(r, ours=round(r.ours, 4)) if isinstance(r.ours, float) else r for r in rows]
    return rows, {
        "s1_ppfc": r_p,
        "s1_dsfc": r_d,
        "s2_ppfc": r2,
        "s2_dsfc": r2d,
        "plan_c0": p0,
        "plan_c400": p400,
        "s2": s2,
    }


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
        lines.append(f"| {r.id} | {r.item} | {r.paper} | {r.ours} | {r.unit} | {r.tolerance} | {w} | {r.note} |")
    return "\n".join(lines) + "\n"


def write_reproduction(out: Path, dt_s: float | None = 0.01, figures: bool = True) -> list[Row]:
    """Run everything and write reproduction.json, reproduction.md, the runs and figures into ``out``."""
    from sim.output.rundir import atomic_dir, manifest, write_json, write_run_dir

    rows, runs = reproduce(dt_s)

    def fill(tmp: Path) -> None:
        write_json(tmp / "reproduction.json", {"rows": [asdict(r) for r in rows], "manifest": manifest()})
        (tmp / "reproduction.md").write_text(to_markdown(rows))
        write_run_dir(tmp / "scenario1-ppfc", runs["s1_ppfc"], figures=figures, companion=runs["s1_dsfc"])
        write_run_dir(tmp / "scenario1-dsfc", runs["s1_dsfc"], figures=figures)
        write_run_dir(tmp / "mission-ppfc", runs["s2_ppfc"], figures=figures, companion=runs["s2_dsfc"])
        if figures:
            from sim.output.plan_plots import write_plan_figures

            terrain = runs["s2"].terrain.build()
            for key in ("plan_c0", "plan_c400"):
                d = tmp / key
                d.mkdir()
                write_json(d / "plan.json", runs[key].to_json_dict())
                write_plan_figures(runs[key], terrain, d)

    atomic_dir(out, fill)
    return rows


def scenario_names() -> tuple[Scenario, Scenario]:
    """The two built-in scenarios the reproduction uses."""
    return load_scenario("paper_scenario1"), load_scenario("paper_mission")
