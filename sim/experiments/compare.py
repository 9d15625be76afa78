"""Point-mass vs JSBSim 6-DOF: fly one scenario with both models and measure what the point-mass model promises.

Both runs use the same scenario, controller and seed. The report (``comparison.json`` / ``comparison.md``) has,
per model and per follower: formation time, RMS and max position error, envelope violation (against the run's
own envelope and against the point-mass run's envelope, i.e. how far 6-DOF followers leave the funnel the
point-mass model keeps), min separation, min terrain clearance; across models: leader path deviation; for the
6-DOF run: acceleration tracking error (achieved vs commanded specific force, trajectory frame).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from sim.output.rundir import atomic_dir, manifest, write_json, write_run_dir
from sim.results import RunSummary
from sim.state import FloatArray

if TYPE_CHECKING:
    from sim.runner import RunOutput
    from sim.scenario import Scenario

MODELS = ("point-mass", "jsbsim")
COMPARISON_JSON = "comparison.json"
COMPARISON_MD = "comparison.md"
AXES = ("x", "y", "z")


def _r(v: float | None, nd: int = 3) -> float | None:
    """The rounding of comparison.json: 3 decimals; None and non-finite values become null."""
    return None if v is None or not math.isfinite(v) else round(float(v), nd)


def _r4(v: float | None) -> float | None:
    """Values copied from summary.json keep its rounding (4 decimals)."""
    return None if v is None else round(float(v), 4)


@dataclass(frozen=True, slots=True)
class FollowerComparison:
    """One follower in one model's run: forming, error statistics and its envelope against both models'."""

    id: int
    formation_time_s: float | None
    rms_error_m: float | None
    max_error_m: float | None
    max_envelope_violation_m: float
    max_violation_of_point_mass_envelope_m: float
    min_separation_m: float
    min_terrain_clearance_m: float

    def to_json(self) -> dict[str, Any]:
        """comparison.json follower entry (own statistics to 3 decimals, summary values as in summary.json)."""
        return {
            "id": self.id,
            "formation_time_s": _r4(self.formation_time_s),
            "rms_error_m": _r(self.rms_error_m),
            "max_error_m": _r(self.max_error_m),
            "max_envelope_violation_m": _r(self.max_envelope_violation_m),
            "max_violation_of_point_mass_envelope_m": _r(self.max_violation_of_point_mass_envelope_m),
            "min_separation_m": _r4(self.min_separation_m),
            "min_terrain_clearance_m": _r4(self.min_terrain_clearance_m),
        }


@dataclass(frozen=True, slots=True)
class ModelComparison:
    """One model's run in the comparison: its summary and per-follower statistics."""

    summary: RunSummary
    followers: tuple[FollowerComparison, ...]

    def to_json(self) -> dict[str, Any]:
        """comparison.json ``models.<name>`` entry."""
        s = self.summary.to_json()
        keys = ("outcome", "outcome_detail", "requirements_met", "requirements", "requirements_failed",
                "sim_time_s", "wall_time_s", "real_time_factor", "formation_time_s", "formation_events",
                "max_bound_violation_m", "min_separation_m", "min_terrain_clearance_m")
        return {**{k: s[k] for k in keys}, "followers": [f.to_json() for f in self.followers]}


@dataclass(frozen=True, slots=True)
class UavAccelTracking:
    """Achieved - commanded specific force of one UAV, per trajectory-frame axis (x, y, z) [m/s^2]."""

    uav: int
    rms_mps2: tuple[float, float, float]
    max_mps2: tuple[float, float, float]

    def to_json(self) -> dict[str, Any]:
        """comparison.json ``per_uav`` entry."""
        return {
            "uav": self.uav,
            **{f"rms_{a}_mps2": _r(self.rms_mps2[k]) for k, a in enumerate(AXES)},
            **{f"max_{a}_mps2": _r(self.max_mps2[k]) for k, a in enumerate(AXES)},
        }


@dataclass(frozen=True, slots=True)
class AccelTracking:
    """How well the 6-DOF airframes achieve the commanded specific force (see :func:`acceleration_tracking`)."""

    rms_mps2: float
    rms_outside_transients_mps2: float | None
    transient_s: float
    rms_per_axis_mps2: tuple[float, float, float]
    per_uav: tuple[UavAccelTracking, ...]

    def to_json(self) -> dict[str, Any]:
        """comparison.json ``acceleration_tracking_jsbsim``."""
        return {
            "rms_mps2": _r(self.rms_mps2),
            "rms_outside_transients_mps2": _r(self.rms_outside_transients_mps2),
            "transient_s": self.transient_s,
            "rms_per_axis_mps2": {a: _r(self.rms_per_axis_mps2[k]) for k, a in enumerate(AXES)},
            "per_uav": [u.to_json() for u in self.per_uav],
        }


@dataclass(frozen=True, slots=True)
class LeaderDeviation:
    """Distance between the two models' leader positions over their common time [m]."""

    rms_m: float | None
    max_m: float | None
    final_m: float | None

    def to_json(self) -> dict[str, Any]:
        """comparison.json ``leader_path_deviation``."""
        return {"rms_m": _r(self.rms_m), "max_m": _r(self.max_m), "final_m": _r(self.final_m)}


@dataclass(frozen=True, slots=True)
class ComparisonReport:
    """Point-mass vs 6-DOF figures of one scenario; :meth:`to_json` is comparison.json (the only rounding)."""

    scenario: str
    controller: str
    seed: int
    dt_s: float
    common_time_s: float
    point_mass: ModelComparison
    jsbsim: ModelComparison
    leader_path_deviation: LeaderDeviation
    acceleration_tracking_jsbsim: AccelTracking | None

    def model(self, name: str) -> ModelComparison:
        """The run of model ``name`` (one of :data:`MODELS`)."""
        return {"point-mass": self.point_mass, "jsbsim": self.jsbsim}[name]

    def to_json(self, figures: Sequence[str] = ()) -> dict[str, Any]:
        """comparison.json content (``figures``: names of the comparison figures, when drawn)."""
        acc = self.acceleration_tracking_jsbsim
        out: dict[str, Any] = {
            "scenario": self.scenario,
            "controller": self.controller,
            "seed": self.seed,
            "dt_s": self.dt_s,
            "common_time_s": self.common_time_s,
            "models": {m: self.model(m).to_json() for m in MODELS},
            "leader_path_deviation": self.leader_path_deviation.to_json(),
            "acceleration_tracking_jsbsim": None if acc is None else acc.to_json(),
            "run_dirs": {m: m for m in MODELS},
        }
        if figures:
            out["figures"] = list(figures)
        return out


@dataclass(frozen=True, slots=True)
class Comparison:
    """Both runs and the report written to comparison.json."""

    point_mass: RunOutput
    jsbsim: RunOutput
    report: ComparisonReport


def run_comparison(scn: Scenario, *, seed: int | None = None, progress: bool = False) -> Comparison:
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


def _model_block(run: RunOutput, pm_run: RunOutput, n_common: int) -> ModelComparison:
    s, res = run.summary, run.result
    followers = []
    for j, f in enumerate(s.followers):
        rms, mx = _norm_stats(res.err_m[:, j])
        followers.append(FollowerComparison(
            id=f.id,
            formation_time_s=f.formation_time_s,
            rms_error_m=rms,
            max_error_m=mx,
            max_envelope_violation_m=_violation(res.err_m[:, j], res.bound_lo_m[:, j], res.bound_up_m[:, j]),
            max_violation_of_point_mass_envelope_m=_violation(
                res.err_m[:n_common, j], pm_run.result.bound_lo_m[:n_common, j],
                pm_run.result.bound_up_m[:n_common, j]),
            min_separation_m=f.min_separation_m,
            min_terrain_clearance_m=f.min_terrain_clearance_m,
        ))
    return ModelComparison(s, tuple(followers))


def acceleration_tracking(run: RunOutput, transient_s: float = 10.0) -> AccelTracking | None:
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
    for ev in run.summary.formation_events:
        # commands are compared at summary.json's precision, as before the summary was typed
        t0 = round(ev.t_command_s, 4)
        quiet &= ~((t >= t0) & (t < t0 + transient_s))
    ok = np.isfinite(err).all(axis=(1, 2))
    quiet_err = err[ok & quiet]
    err = err[ok]
    if err.shape[0] == 0:
        return None
    rms = np.sqrt(np.mean(err * err, axis=0))  # (n, 3)
    mx = np.abs(err).max(axis=0)
    per_uav = tuple(
        UavAccelTracking(i, (float(rms[i, 0]), float(rms[i, 1]), float(rms[i, 2])),
                         (float(mx[i, 0]), float(mx[i, 1]), float(mx[i, 2])))
        for i in range(rms.shape[0])
    )
    axis_rms = [float(np.sqrt(np.mean(err[..., k] ** 2))) for k in range(3)]
    return AccelTracking(
        rms_mps2=float(np.sqrt(np.mean(err * err))),
        rms_outside_transients_mps2=float(np.sqrt(np.mean(quiet_err * quiet_err))) if quiet_err.size else None,
        transient_s=transient_s,
        rms_per_axis_mps2=(axis_rms[0], axis_rms[1], axis_rms[2]),
        per_uav=per_uav,
    )


def comparison_report(pm: RunOutput, six: RunOutput) -> ComparisonReport:
    """The comparison of two runs of one scenario (point-mass first)."""
    n_common = min(pm.result.x.shape[0], six.result.x.shape[0])
    d_lead = pm.result.x[:n_common, 0, :3] - six.result.x[:n_common, 0, :3]
    lead_rms, lead_max = _norm_stats(d_lead)
    return ComparisonReport(
        scenario=pm.scenario.name,
        controller=pm.summary.controller,
        seed=pm.summary.seed,
        dt_s=pm.summary.dt_s,
        common_time_s=float(pm.result.t_s[n_common - 1]) if n_common else 0.0,
        point_mass=_model_block(pm, pm, n_common),
        jsbsim=_model_block(six, pm, n_common),
        leader_path_deviation=LeaderDeviation(
            lead_rms, lead_max, float(np.linalg.norm(d_lead[-1])) if n_common else None
        ),
        acceleration_tracking_jsbsim=acceleration_tracking(six),
    )


def comparison_markdown(comparison: ComparisonReport, figures: Sequence[str] = ()) -> str:
    """Human-readable comparison.md, printed from the comparison.json form so both show the same numbers."""
    report = comparison.to_json(figures)
    m = report["models"]

    def f(v: Any, unit: str = "") -> str:
        if v is None:
            return "-"
        if isinstance(v, bool):
            return "yes" if v else "**no**"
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
        ("outcome", "outcome", ""), ("requirements_met", "requirements met", ""),
        ("sim_time_s", "simulated time", " s"),
        ("formation_time_s", "formation time", " s"), ("max_bound_violation_m", "max envelope violation", " m"),
        ("min_separation_m", "min separation", " m"), ("min_terrain_clearance_m", "min terrain clearance", " m"),
        ("real_time_factor", "real-time factor", "x"),
    ):
        lines.append(f"| {label} | {f(m['point-mass'][key], unit)} | {f(m['jsbsim'][key], unit)} |")
    if m["jsbsim"].get("outcome_detail"):
        lines += ["", f"JSBSim run: {m['jsbsim']['outcome_detail']}"]
    for name in MODELS:
        if m[name]["requirements_failed"]:
            lines += ["", f"{name} run, requirements not met: {'; '.join(m[name]['requirements_failed'])}"]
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
        names: list[str] = []
        if figures:
            from sim.output.compare_plots import comparison_figures

            names = comparison_figures(tmp, comp.point_mass, comp.jsbsim)
        write_json(tmp / COMPARISON_JSON, {**comp.report.to_json(names), "manifest": manifest()})
        (tmp / COMPARISON_MD).write_text(comparison_markdown(comp.report, names))

    return atomic_dir(Path(out_dir), fill)
