"""Point-mass vs JSBSim 6-DOF: fly one scenario with both models and measure what the point-mass model promises.

Both runs use the same scenario, controller and seed. The report (``comparison.json`` / ``comparison.md``) has,
per model and per follower: formation time, RMS and max position error, envelope violation (against the run's
own envelope and against the point-mass run's envelope, i.e. how far 6-DOF followers leave the funnel the
point-mass model keeps), min separation, min terrain clearance; across models: leader path deviation; for the
6-DOF run: acceleration tracking error (achieved vs commanded specific force, trajectory frame).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sim.output.rundir import atomic_dir, manifest, write_json, write_run_dir
from sim.state import FloatArray

MODELS = ("point-mass", "jsbsim")
COMPARISON_JSON = "comparison.json"
COMPARISON_MD = "comparison.md"
AXES = ("x", "y", "z")


@dataclass(slots=True)
class Comparison:
    """Both runs (sim.runner.RunOutput) and the report dict written to comparison.json."""

    point_mass: Any
    jsbsim: Any
    report: dict[str, Any]


def run_comparison(scn: Any, *, seed: int | None = None, progress: bool = False) -> Comparison:
    """Fly ``scn`` with the point-mass and the JSBSim model (same controller, seed and leader plan)."""
    from sim.runner import run_scenario

    pm = run_scenario(scn, model="point-mass", seed=seed, progress=progress)
    six = run_scenario(scn, model="jsbsim", seed=seed, progress=progress, mission=pm.mission)
    return Comparison(pm, six, comparison_report(pm, six))


def _norm_stats(e: FloatArray) -> tuple[float | None, float | None]:
    """RMS and max over time of |e| for e of shape (T, 3); NaN rows ignored; None if nothing finite."""
    d = np.linalg.norm(e, axis=-1)
    d = d[np.isfinite(d)]
    if d.size == 0:
        return None, None
    return float(np.sqrt(np.mean(d * d))), float(d.max())


def _violation(err: FloatArray, lo: FloatArray, up: FloatArray) -> float:
    """Largest distance [m] by which any channel leaves [lo, up] (0 inside); arrays (T, 3)."""
    v = np.maximum(err - up, lo - err)
    v = v[np.isfinite(v)]
    return float(max(0.0, v.max())) if v.size else 0.0


def _r(v: float | None, nd: int = 3) -> float | None:
    return None if v is None or not math.isfinite(v) else round(float(v), nd)


def _model_block(run: Any, pm_run: Any, n_common: int) -> dict[str, Any]:
    s, res = run.summary, run.result
    followers = []
    per_f = {f["id"]: f for f in s.get("followers", [])}
    nf = res.err_m.shape[1]
    for j in range(nf):
        rms, mx = _norm_stats(res.err_m[:, j])
        f = per_f.get(j + 1, {})
        followers.append({
            "id": j + 1,
            "formation_time_s": f.get("formation_time_s"),
            "rms_error_m": _r(rms),
            "max_error_m": _r(mx),
            "max_envelope_violation_m": _r(_violation(res.err_m[:, j], res.bound_lo_m[:, j], res.bound_up_m[:, j])),
            "max_violation_of_point_mass_envelope_m": _r(_violation(
                res.err_m[:n_common, j], pm_run.result.bound_lo_m[:n_common, j],
                pm_run.result.bound_up_m[:n_common, j])),
            "min_separation_m": f.get("min_separation_m"),
            "min_terrain_clearance_m": f.get("min_terrain_clearance_m"),
        })
    return {
        "outcome": s.get("outcome"),
        "outcome_detail": s.get("outcome_detail"),
        "sim_time_s": s.get("sim_time_s"),
        "wall_time_s": s.get("wall_time_s"),
        "real_time_factor": s.get("real_time_factor"),
        "formation_time_s": s.get("formation_time_s"),
        "formation_events": s.get("formation_events"),
        "max_bound_violation_m": s.get("max_bound_violation_m"),
        "min_separation_m": s.get("min_separation_m"),
        "min_terrain_clearance_m": s.get("min_terrain_clearance_m"),
        "followers": followers,
    }


def acceleration_tracking(run: Any, transient_s: float = 10.0) -> dict[str, Any] | None:
    """RMS / max of achieved - commanded specific force per UAV and axis (None without 6-DOF telemetry).

    The achieved value after step k (stored at sample k + 1) is the mean over the step in which u_cmd[k] held.
    ``rms_outside_transients_mps2`` leaves out the ``transient_s`` after each formation command (start, switches),
    where the guidance saturates and the airframe's lag dominates.
    """
    ach = run.result.extra.get("accel_achieved_mps2")
    if ach is None:
        return None
    err = ach[1:] - run.result.u_cmd_mps2[:-1]
    t = run.result.t_s[:-1]
    quiet = np.ones(t.shape, dtype=bool)
    for ev in run.summary.get("formation_events") or []:
        t0 = ev.get("t_command_s")
        if t0 is not None:
            quiet &= ~((t >= t0) & (t < t0 + transient_s))
    ok = np.isfinite(err).all(axis=(1, 2))
    quiet_err = err[ok & quiet]
    err = err[ok]
    if err.shape[0] == 0:
        return None
    rms = np.sqrt(np.mean(err * err, axis=0))  # (n, 3)
    mx = np.abs(err).max(axis=0)
    per_uav = [
        {"uav": i, **{f"rms_{a}_mps2": _r(rms[i, k]) for k, a in enumerate(AXES)},
         **{f"max_{a}_mps2": _r(mx[i, k]) for k, a in enumerate(AXES)}}
        for i in range(rms.shape[0])
    ]
    return {
        "rms_mps2": _r(float(np.sqrt(np.mean(err * err)))),
        "rms_outside_transients_mps2": _r(float(np.sqrt(np.mean(quiet_err * quiet_err)))) if quiet_err.size else None,
        "transient_s": transient_s,
        "rms_per_axis_mps2": {a: _r(float(np.sqrt(np.mean(err[..., k] ** 2)))) for k, a in enumerate(AXES)},
        "per_uav": per_uav,
    }


def comparison_report(pm: Any, six: Any) -> dict[str, Any]:
    """The comparison.json content from two RunOutputs (point-mass first)."""
    n_common = min(pm.result.x.shape[0], six.result.x.shape[0])
    lead_dev = np.linalg.norm(pm.result.x[:n_common, 0, :3] - six.result.x[:n_common, 0, :3], axis=-1)
    lead_rms, lead_max = _norm_stats(pm.result.x[:n_common, 0, :3] - six.result.x[:n_common, 0, :3])
    return {
        "scenario": pm.scenario.name,
        "controller": pm.summary.get("controller"),
        "seed": pm.summary.get("seed"),
        "dt_s": pm.summary.get("dt_s"),
        "common_time_s": float(pm.result.t_s[n_common - 1]) if n_common else 0.0,
        "models": {
            "point-mass": _model_block(pm, pm, n_common),
            "jsbsim": _model_block(six, pm, n_common),
        },
        "leader_path_deviation": {
            "rms_m": _r(lead_rms),
            "max_m": _r(lead_max),
            "final_m": _r(float(lead_dev[-1])) if n_common else None,
        },
        "acceleration_tracking_jsbsim": acceleration_tracking(six),
        "run_dirs": {m: m for m in MODELS},
    }


def comparison_markdown(report: dict[str, Any]) -> str:
    """Human-readable comparison.md from the report dict."""
    m = report["models"]

    def f(v: Any, unit: str = "") -> str:
        if v is None:
            return "-"
        return f"{v:g}{unit}" if isinstance(v, int | float) else str(v)

    lines = [
        f"# Point-mass vs JSBSim 6-DOF: {report['scenario']}",
        "",
        f"Controller {report['controller']}, seed {report['seed']}, guidance step {report['dt_s']} s; "
        f"both runs flew the same leader plan. Run directories: `point-mass/`, `jsbsim/`.",
        "",
        "## Runs",
        "",
        "| | point-mass | jsbsim |",
        "|---|---|---|",
    ]
    for key, label, unit in (
        ("outcome", "outcome", ""), ("sim_time_s", "simulated time", " s"),
        ("formation_time_s", "formation time", " s"), ("max_bound_violation_m", "max envelope violation", " m"),
        ("min_separation_m", "min separation", " m"), ("min_terrain_clearance_m", "min terrain clearance", " m"),
        ("real_time_factor", "real-time factor", "x"),
    ):
        lines.append(f"| {label} | {f(m['point-mass'][key], unit)} | {f(m['jsbsim'][key], unit)} |")
    if m["jsbsim"].get("outcome_detail"):
        lines += ["", f"JSBSim run: {m['jsbsim']['outcome_detail']}"]
    ld = report["leader_path_deviation"]
    lines += [
        "",
        f"Leader path deviation between the models: RMS {f(ld['rms_m'], ' m')}, max {f(ld['max_m'], ' m')}, "
        f"final {f(ld['final_m'], ' m')} (over the common {report['common_time_s']:g} s).",
        "",
        "## Followers",
        "",
        "| follower | model | formed [s] | RMS error [m] | max error [m] | envelope violation [m] | "
        "violation of point-mass envelope [m] | min separation [m] | min clearance [m] |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for j in range(len(m["point-mass"]["followers"])):
        for name in MODELS:
            r = m[name]["followers"][j]
            lines.append(
                f"| {r['id']} | {name} | {f(r['formation_time_s'])} | {f(r['rms_error_m'])} | {f(r['max_error_m'])} | "
                f"{f(r['max_envelope_violation_m'])} | {f(r['max_violation_of_point_mass_envelope_m'])} | "
                f"{f(r['min_separation_m'])} | {f(r['min_terrain_clearance_m'])} |"
            )
    acc = report.get("acceleration_tracking_jsbsim")
    if acc:
        ax = acc["rms_per_axis_mps2"]
        lines += [
            "",
            "## Acceleration tracking (JSBSim: achieved vs commanded specific force)",
            "",
            f"Overall RMS {f(acc['rms_mps2'], ' m/s^2')} (a_x {f(ax['x'])}, a_y {f(ax['y'])}, a_z {f(ax['z'])}); "
            f"outside the {f(acc['transient_s'])} s after each formation command: "
            f"{f(acc['rms_outside_transients_mps2'], ' m/s^2')}.",
            "",
            "| UAV | RMS a_x | RMS a_y | RMS a_z | max a_x | max a_y | max a_z |",
            "|---|---|---|---|---|---|---|",
        ]
        for r in acc["per_uav"]:
            lines.append(
                f"| {r['uav']} | {f(r['rms_x_mps2'])} | {f(r['rms_y_mps2'])} | {f(r['rms_z_mps2'])} | "
                f"{f(r['max_x_mps2'])} | {f(r['max_y_mps2'])} | {f(r['max_z_mps2'])} |"
            )
    figs = report.get("figures")
    if figs:
        lines += ["", "## Figures", ""] + [f"![{name}]({name})" for name in figs]
    return "\n".join(lines) + "\n"


def write_comparison(out_dir: Path | str, comp: Comparison, *, figures: bool = True) -> Path:
    """Write DIR/point-mass, DIR/jsbsim (full run directories), comparison.json/.md and figures, atomically."""

    def fill(tmp: Path) -> None:
        write_run_dir(tmp / "point-mass", comp.point_mass, figures=figures)
        write_run_dir(tmp / "jsbsim", comp.jsbsim, figures=figures)
        if figures:
            from sim.output.compare_plots import comparison_figures

            comp.report["figures"] = comparison_figures(tmp, comp.point_mass, comp.jsbsim)
        write_json(tmp / COMPARISON_JSON, {**comp.report, "manifest": manifest()})
        (tmp / COMPARISON_MD).write_text(comparison_markdown(comp.report))

    return atomic_dir(Path(out_dir), fill)
