"""``formflight aircraft setup``: measure, design, verify and write an airframe's autopilot configuration."""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path

from guidance.autopilot import AutopilotParams, load_autopilot_params
from sim.models.defaults import AUTOPILOT_HZ, JSBSIM_AUTOPILOT, default_outer_hz
from sim.models.jsbsim.setup.design import Design, Envelope, design, envelope, refine, refine_thrust
from sim.models.jsbsim.setup.harness import PHYSICS_HZ, RECORD_HZ, Bench, UntrimmableError
from sim.models.jsbsim.setup.identify import (
    Linear,
    Responses,
    Signs,
    Sweep,
    cl_max,
    linearize,
    measure_responses,
    measure_signs,
    sweep,
)
from sim.models.jsbsim.setup.verify import Case, Plan, misses, verify
from sim.models.jsbsim.setup.write import REPORT_FILE, SNIPPET_FILE, autopilot_toml, snippet_toml, write_files


@dataclass(frozen=True, slots=True)
class SetupResult:
    """What the set-up measured, designed and verified (files are written only by :func:`write_setup`)."""

    name: str
    sweep: Sweep
    design: Design
    plan: Plan
    cases: tuple[Case, ...]
    envelope: Envelope
    elapsed_s: float
    responses: dict[float, Responses]
    measure_s: float  #: time spent trimming and identifying
    alt_m: float
    linear: Linear | str  #: JSBSim's linearisation at the schedule speed, or why it failed
    autopilot: str = JSBSIM_AUTOPILOT  #: what the design was refined and verified with: "system" or "python"
    autopilot_hz: float = AUTOPILOT_HZ  #: at this autopilot rate [Hz]

    @property
    def misses(self) -> list[str]:
        """Missed verification targets (empty: verified)."""
        return misses(self.cases)


def _plan(p: AutopilotParams, speeds: list[float], resp: dict[float, Responses]) -> Plan:
    """Cases to verify: steps of 30 % of the measured a_x authority, half the bank limit (at most 30 deg), 40 %
    of the load-factor range, a 3 deg climb.
    """
    return Plan(speeds_mps=tuple(speeds), bank_deg=min(30.0, round(0.5 * math.degrees(p.bank_max_rad))),
                n_step=round(1.0 + 0.4 * (p.load_factor_max - 1.0), 2),
                ax_up_mps2=tuple(round(0.3 * resp[v].ax_up_mps2, 2) for v in speeds),
                ax_down_mps2=tuple(round(0.3 * resp[v].ax_brake_mps2, 2) for v in speeds), climb_deg=3.0)


def _nearest(values: list[float], x: float) -> float:
    return min(values, key=lambda v: abs(v - x))


def verification_speeds(sw: Sweep, speed_min: float, speed_max: float) -> list[float]:
    """Trimmed speeds near 30 % and 70 % of the operating range (whole m/s)."""
    ok = sorted(tp.speed_mps for tp in sw.points if speed_min <= tp.speed_mps <= speed_max) or sorted(
        tp.speed_mps for tp in sw.points)
    want = [speed_min + f * (speed_max - speed_min) for f in (0.3, 0.7)]
    out = [_nearest(ok, w) for w in want]
    return sorted(set(out)) if len(set(out)) > 1 else [ok[0], ok[-1]]


def setup(name: str, speeds_mps: Sequence[float], *, alt_m: float = 500.0,
          aircraft_dirs: Sequence[str | Path] | None = None, autopilot: str = JSBSIM_AUTOPILOT,
          autopilot_hz: float = AUTOPILOT_HZ) -> SetupResult:
    """Measure, design and verify ``name``; raises :class:`UntrimmableError` when it cannot fly level.

    The design is refined and verified flying ``autopilot`` ("system" or "python") at ``autopilot_hz``: by
    default as 6-DOF runs fly it (sim.models.defaults); ValueError for a kind or rate the bench cannot fly.
    """
    t0 = time.perf_counter()

    def new_bench() -> Bench:
        return Bench(name, aircraft_dirs, alt_m, autopilot=autopilot, autopilot_hz=autopilot_hz)

    bench = new_bench()
    sw = sweep(bench, speeds_mps)
    lo, hi = min(tp.speed_mps for tp in sw.points), max(tp.speed_mps for tp in sw.points)
    speed_min = max(1.2 * sw.stall_mps, lo)
    speed_max = min(0.95 * sw.vmax_mps, hi)
    if speed_max - speed_min < 5.0:
        raise UntrimmableError(f"{name} trims only between {speed_min:.1f} and {speed_max:.1f} m/s: too narrow a "
                               "speed range to design and verify in (try --speeds or --alt-m)")
    v_ver = verification_speeds(sw, speed_min, speed_max)
    if len(set(v_ver)) < 2:
        raise UntrimmableError(f"{name}: fewer than two trimmed speeds in its operating range {speed_min:.1f}-"
                               f"{speed_max:.1f} m/s to design and verify at; use a finer --speeds step")
    ok = sorted(tp.speed_mps for tp in sw.points)
    v_sched = _nearest(ok, 0.5 * (speed_min + speed_max))
    signs = measure_signs(bench, v_sched)
    resp = {v: measure_responses(bench, v, signs) for v in sorted({*v_ver, v_sched})}
    try:
        # on its own FDM: FGLinearization leaves the instance it perturbs unusable for further runs
        linear: Linear | str = linearize(new_bench(), v_sched)
    except Exception as exc:  # noqa: BLE001 - a cross-check only: the design uses the step responses
        linear = f"FGLinearization failed ({type(exc).__name__}: {exc})"
    t_measured = time.perf_counter() - t0
    clmax = cl_max(bench, sw)
    d, plan, cases = _design_and_verify(bench, new_bench(), name, sw, signs, resp, clmax,
                                        v_sched, v_ver, nz_feedback=False)
    if any(c.name.startswith("load-factor") and "t63" in m for c in cases for m in c.misses):
        # too slow without the load-factor feedback (pa28): the design with it, if that verifies
        alt = _design_and_verify(bench, new_bench(), name, sw, signs, resp, clmax, v_sched,
                                 v_ver, nz_feedback=True)
        if len(misses(alt[2])) < len(misses(cases)):
            slow = next(m for c in cases for m in c.misses if c.name.startswith("load-factor") and "t63" in m)
            d, plan, cases = alt
            d = replace(d, notes=(*d.notes, f"without the load-factor feedback {slow}: designed with it"))
    env = envelope_of(d.params, cases, plan, resp)
    return SetupResult(name, sw, d, plan, tuple(cases), env, time.perf_counter() - t0, resp, t_measured, alt_m,
                       linear, bench.autopilot, bench.autopilot_hz)


def _design_and_verify(bench: Bench, ax_bench: Bench, name: str, sw: Sweep, signs: Signs,
                       resp: dict[float, Responses], clmax: float, v_sched: float, v_ver: list[float], *,
                       nz_feedback: bool) -> tuple[Design, Plan, list[Case]]:
    """Design, refine at the schedule speed, de-tune the thrust feedforward (on ax_bench) and verify."""
    try:
        d = design(sw, signs, resp[v_sched], resp[v_ver[0]], resp[v_ver[-1]], clmax, v_sched, v_ver[0],
                   nz_feedback=nz_feedback)
    except ValueError as exc:  # a measured value outside what autopilot.toml accepts
        raise UntrimmableError(f"{name}: the designed configuration is invalid ({exc}); not configurable "
                               "automatically") from None
    plan = _plan(d.params, v_ver, resp)
    d = refine(bench, d, v_sched, plan.bank_deg, plan.n_step)
    # after the pitch loop is settled (an oscillating pitch loop shows in a_x); on a bench of its own, so the
    # main bench's run history stays as it was and an airframe whose thrust feedforward needs no de-tuning
    # gets exactly the configuration and verification figures it got before this step existed
    ax_steps = tuple((v, a) for k, v in enumerate(plan.speeds_mps)
                     for a in (plan.ax_up_mps2[k], plan.ax_down_mps2[k]))
    d = refine_thrust(ax_bench, d, ax_steps)
    return d, plan, verify(bench, d.params, d.targets, plan)


def envelope_of(p: AutopilotParams, cases: Sequence[Case], plan: Plan, resp: dict[float, Responses]) -> Envelope:
    """The guidance envelope from the measured authority and the verified lags (slowest 63 % times)."""
    def lag(prefix: str) -> float:
        vals = [dict(c.figures)["t63 [s]"] for c in cases if c.name.startswith(prefix)]
        finite = [v for v in vals if math.isfinite(v)]
        return max(finite) if finite else 1.0

    speeds = list(plan.speeds_mps)
    return envelope(p, [resp[v].ax_up_mps2 for v in speeds], [resp[v].ax_brake_mps2 for v in speeds], speeds,
                    lag("bank"), lag("load"), lag("a_x"))


def autopilot_label(r: SetupResult) -> str:
    """The autopilot a result was verified with: 'JSBSim system autopilot at 120 Hz (outer loops 30 Hz)'
    (jsbsim.autopilot = "system") or 'Python autopilot at 30 Hz (outer loops 30 Hz)' ("python"); the bench flies
    the outer loops at their default rate (sim.models.defaults.default_outer_hz).
    """
    kind = "JSBSim system" if r.autopilot == "system" else "Python"
    return f"{kind} autopilot at {r.autopilot_hz:g} Hz (outer loops {default_outer_hz(r.autopilot_hz):g} Hz)"


def _table(header: list[str], rows: list[list[str]]) -> list[str]:
    return ["| " + " | ".join(header) + " |", "|" + "---|" * len(header),
            *("| " + " | ".join(r) + " |" for r in rows)]


def report_md(r: SetupResult, title: str) -> str:
    """setup_report.md: what was measured, designed and verified, with every miss."""
    sw, d = r.sweep, r.design
    verdict = "VERIFIED: every target met" if not r.misses else f"NOT VERIFIED: {len(r.misses)} target(s) missed"
    out = [f"# {title}: {r.name}", "", f"**{verdict}** (set-up {r.elapsed_s:.1f} s: measuring {r.measure_s:.1f} s; "
           f"level flight at {r.alt_m:g} m MSL; JSBSim {PHYSICS_HZ:g} Hz; verified with the {autopilot_label(r)}, "
           f"traces recorded at {RECORD_HZ:g} Hz)", ""]
    out += [f"* {m}" for m in r.misses]
    out += ["", "## Trim sweep", "",
            f"1 g stall speed {sw.stall_mps:.2f} m/s (alpha {math.degrees(sw.stall_alpha_rad):.1f} deg)"
            f"{'' if sw.stall_bracketed else ' (at or below the lowest swept speed)'}; maximum level speed "
            f"{sw.vmax_mps:.2f} m/s{'' if sw.vmax_bracketed else ' (at or above the highest swept speed)'}.", ""]
    out += _table(["V [m/s]", "alpha [deg]", "throttle", "elevator (total)", "aileron", "rudder"],
                  [[f"{p.speed_mps:g}", f"{math.degrees(p.alpha_rad):.2f}", f"{p.throttle:.3f}", f"{p.elevator:+.3f}",
                    f"{p.aileron:+.3f}", f"{p.rudder:+.3f}"] for p in sw.points])
    if sw.failures:
        out += ["", "Speeds that did not trim:", ""] + [f"* {v:g} m/s: {why}" for v, why in sw.failures]
    out += ["", "## Measured responses (open-loop steps from trim)", ""]
    out += _table(["V [m/s]", "roll rate / aileron [rad/s]", "roll lag [s]", "g / elevator", "load-factor lag [s]",
                   "yaw rate / rudder [rad/s]", "a_x / throttle [m/s^2]", "engine lag [s]", "a_x up / idle / brake"],
                  [[f"{v:g}", f"{x.roll_rate_per_aileron:.3f}", f"{x.roll_tau_s:.3f}", f"{x.nz_per_elevator:.2f}",
                    f"{x.pitch_tau_s:.3f}", f"{x.yaw_rate_per_rudder:.3f}", f"{x.ax_per_throttle:.2f}",
                    f"{x.thrust_tau_s:.2f}", f"{x.ax_up_mps2:+.2f} / {x.ax_idle_mps2:+.2f} / {x.ax_brake_mps2:+.2f}"]
                   for v, x in sorted(r.responses.items())])
    lin = r.linear
    out += ["", "Cross-check, JSBSim's linearisation (FGLinearization) at the schedule speed:", ""]
    if isinstance(lin, str):
        out += [f"* {lin}"]
    else:
        step = r.responses[lin.speed_mps] if lin.speed_mps in r.responses else None
        measured = (d.params.elevator_nose_up_sign, d.params.aileron_roll_right_sign, d.params.rudder_yaw_right_sign)
        agree = "agree with" if lin.signs == measured else "DISAGREE with (the step measurement is used)"
        sp = (f"short period {lin.short_period_wn_radps:.2f} rad/s, damping {lin.short_period_zeta:.2f}"
              if math.isfinite(lin.short_period_wn_radps) else "no oscillatory short period (overdamped)")
        out += [f"* {lin.speed_mps:g} m/s: input-matrix signs {lin.signs} {agree} the measured "
                f"{measured}; roll subsidence time constant {lin.roll_tau_s:.3f} s"
                + (f" (step: 63 % at {step.roll_tau_s:.3f} s, {RECORD_HZ:g} Hz samples)" if step else "") + f"; {sp}"]
    tg = d.targets
    out += ["", "## Targets", "",
            f"bank t63 <= {tg.tau_slack:g} x {tg.bank_tau_s:.2f} s, overshoot <= {100 * tg.bank_overshoot_max:.0f} %; "
            f"load factor t63 <= {tg.tau_slack:g} x {tg.n_tau_s:.2f} s, overshoot <= {100 * tg.n_overshoot_max:.0f} %; "
            f"a_x t63 <= {tg.tau_slack:g} x {tg.ax_tau_s:.2f} s, overshoot <= {100 * tg.ax_overshoot_max:.0f} %; "
            f"sideslip <= {tg.sideslip_max_deg:g} deg; steady-turn specific-force error RMS <= "
            f"{tg.turn_error_rms_mps2:g} m/s^2; climb flight-path error RMS <= {tg.climb_gamma_error_rms_deg:g} deg.",
            ""]
    if d.notes:
        out += ["Refinement (flown at the schedule speed): " + "; ".join(d.notes) + ".", ""]
    out += ["## Verification", ""]
    rows = []
    for c in r.cases:
        figs = "; ".join(f"{k} {v:.3g}" for k, v in c.figures)
        rows.append([c.name, f"{c.speed_mps:g}", figs, "ok" if c.ok else "MISSED"])
    out += _table(["case", "V [m/s]", "figures", "result"], rows)
    out += ["", "![verification](setup_verification.png)", "", "## Guidance envelope (guidance_limits.toml)", ""]
    e = r.envelope
    out += _table(["key", "value", "how"], [[k, f"{getattr(e, k):g}", why] for k, why in e.why])
    return "\n".join(out) + "\n"


def write_setup(r: SetupResult, out_file: Path, *, write_on_miss: bool = True) -> None:
    """Write autopilot.toml (to out_file), the guidance snippet, the report and the figure beside it.

    The configuration is re-read with :func:`load_autopilot_params` before anything is moved in place.
    """
    header = [f"Level-flight trims at {r.alt_m:g} m MSL; verification ({autopilot_label(r)}): "
              + ("every target met" if not r.misses else "; ".join(r.misses)),
              f"Set-up time {r.elapsed_s:.1f} s. Details: {REPORT_FILE}; guidance limits: {SNIPPET_FILE}."]
    text = autopilot_toml(r.name, r.design.sections, header)
    import tomllib

    from guidance.autopilot import autopilot_params_from_dict

    autopilot_params_from_dict(tomllib.loads(text), str(out_file))  # loadable, or nothing is written
    if r.misses and not write_on_miss:
        return
    write_files(out_file.parent, {out_file.name: text, SNIPPET_FILE: snippet_toml(r.name, r.envelope),
                                  REPORT_FILE: report_md(r, "Aircraft set-up")}, list(r.cases))


def check_existing(name: str, config: Path, speeds_mps: Sequence[float], *, alt_m: float = 500.0,
                   aircraft_dirs: Sequence[str | Path] | None = None, autopilot: str = JSBSIM_AUTOPILOT,
                   autopilot_hz: float = AUTOPILOT_HZ) -> SetupResult:
    """Re-run the verification of an existing configuration (its own limits; targets and plan re-measured), flying
    ``autopilot`` at ``autopilot_hz`` (default: as 6-DOF runs fly it).
    """
    p = load_autopilot_params(config)
    fresh = setup(name, speeds_mps, alt_m=alt_m, aircraft_dirs=aircraft_dirs, autopilot=autopilot,
                  autopilot_hz=autopilot_hz)
    bench = Bench(name, aircraft_dirs, alt_m, autopilot=autopilot, autopilot_hz=autopilot_hz)
    plan = _plan(p, list(fresh.plan.speeds_mps), fresh.responses)
    cases = verify(bench, p, fresh.design.targets, plan)
    env = envelope_of(p, cases, plan, fresh.responses)
    return SetupResult(name, fresh.sweep, replace(fresh.design, notes=()), plan, tuple(cases), env, fresh.elapsed_s,
                       fresh.responses, fresh.measure_s, alt_m, fresh.linear, bench.autopilot, bench.autopilot_hz)
