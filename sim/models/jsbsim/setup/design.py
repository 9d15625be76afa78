"""From measurements to an autopilot configuration: limits from the airframe, gains from the responses.

The gains follow the autopilot's structure (guidance.autopilot): per channel a feedforward from the measured
steady response, a PI on the rate error whose zero sits below the measured first-order lag and whose crossover is
a fixed multiple of it, and an outer bank / load-factor loop set to the target time constant. The design is then
flown (:mod:`.verify`) at the schedule speed and de-tuned where it overshoots (``refine``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from guidance.autopilot import AutopilotParams, autopilot_params_from_dict
from guidance.constants import G_MPS2
from guidance.performance import min_decay_rate_per_s
from sim.models.jsbsim.setup.harness import Bench
from sim.models.jsbsim.setup.identify import Responses, Signs, Sweep
from sim.models.jsbsim.setup.verify import Targets, ax_step, bank_step, n_step

#: FAR 23.337 normal-category limit load factor; the autopilot's ceiling keeps a 1.5 safety factor below it
N_STRUCTURAL = 3.8
STRUCTURE_FACTOR = 1.5
CL_MARGIN = 0.8  #: fraction of CLmax the load-factor ceiling may use at the slowest verified speed
#: the paper mission's worst initial formation error, PPFC envelope settings and "formed" tolerance
#: (scenarios/paper_mission.toml)
E0_REF_M, VARPI0_FACTOR, VARPI_INF_M, FORMED_TOL_M = 30.0, 1.5, 0.1, 0.4
#: the followers trail the envelope by the closed-loop lags: the settling time gets this margin over the time the
#: envelope itself needs (airframe-matched paper missions: without it, c172p / c172r / c182 formed F1 1-15 s late)
TS_MARGIN = 1.25
#: the [trim] bank table is written when a trim inside the speed range banks more than this: a straight path then
#: costs a lateral specific-force bias of g tan(bank) (c182: 0.24 deg at 40 m/s, 0.04 m/s^2, held its followers
#: 0.3-0.55 m off their slots on the airframe-matched mission, never "formed"); below it (c172p 0.11, c172r 0.06,
#: J3Cub 0.002 deg) the bias is < 0.026 m/s^2 and the configuration stays as it was without the table
BANK_TRIM_MIN_DEG = 0.15

Entry = tuple[str, float | list[float], str]  #: (toml key, value, how it was found)


@dataclass(frozen=True, slots=True)
class Design:
    """A designed configuration: the TOML sections (key, value, comment), its parameters and targets."""

    sections: tuple[tuple[str, tuple[Entry, ...]], ...]
    params: AutopilotParams
    targets: Targets
    notes: tuple[str, ...]  #: refinement steps taken


def _r(x: float, nd: int = 3) -> float:
    return float(round(x, nd))


def design(sw: Sweep, signs: Signs, resp: Responses, resp_lo: Responses, resp_hi: Responses, clmax: float,
           v_sched: float, v_lo: float, nz_feedback: bool = False) -> Design:
    """Limits and gains from the measurements (``resp`` at v_sched, ``resp_lo``/``resp_hi`` at the ends).

    nz_feedback: feed the body-axis load factor back into the pitch loop (pitch_k_n, pitch_k_nz). Off by default:
    level flight reads Nz = cos(alpha), so the feedback holds the path's normal specific force g (1 - cos alpha)
    x K / (g/V + K) below the command (c172r 0.027 m/s^2, c182 0.02 at 40 m/s, alpha 4-5 deg), which kept their
    followers 0.3-0.7 m off their slots on the airframe-matched mission ("never formed"); the PI on the pitch-rate
    error already holds the commanded path curvature. On only where the load-factor step is too slow without it.

    The thrust feedforward uses the largest a_x per throttle of the three speeds: the speed loop is mostly
    feedforward on a lagging engine, and over-delivering overshoots while under-delivering only slows it.
    """
    v_s = sw.stall_mps
    speed_min = max(1.2 * v_s, min(tp.speed_mps for tp in sw.points))
    speed_max = min(0.95 * sw.vmax_mps, max(tp.speed_mps for tp in sw.points))
    n_aero = CL_MARGIN * (v_lo / v_s) ** 2
    n_max = min(N_STRUCTURAL / STRUCTURE_FACTOR, n_aero)
    n_min = min(0.5, max(-0.5, 2.0 - n_max))
    bank_max = min(60.0, math.degrees(math.acos(min(1.0, 1.0 / (0.9 * n_max)))))
    k_p_lo = resp_lo.roll_rate_per_aileron
    roll_rate_max = min(200.0, math.degrees(0.8 * k_p_lo))
    q_max = min(60.0, math.degrees(1.5 * G_MPS2 * (n_max - 1.0) / v_lo))
    tau_e = max(resp.thrust_tau_s, 1.0 / 30.0)
    thr_rate = min(2.5, max(0.5, 1.0 / tau_e))
    alpha_fault = math.degrees(sw.stall_alpha_rad) + 3.0
    speed_fault = 0.88 * v_s
    # gain schedule: elevator per g against speed, ff ~ V^-k
    ff_lo = 1.0 / resp_lo.nz_per_elevator
    ff_hi = 1.0 / resp_hi.nz_per_elevator
    k_exp = min(2.5, max(1.0, math.log(ff_lo / ff_hi) / math.log(resp_hi.speed_mps / resp_lo.speed_mps)))
    scale_max = max(1.2, 1.1 * (v_sched / speed_min) ** k_exp)
    scale_min = min(0.8, 0.9 * (v_sched / speed_max) ** k_exp)
    # roll: p/ail = K/(tau s + 1); PI zero at 0.3 w_i, crossover w_i = min(8, 2/tau)
    k_p, tau_p = resp.roll_rate_per_aileron, max(resp.roll_tau_s, 1.0 / 30.0)
    w_i = min(8.0, 2.0 / tau_p)
    tau_bank = max(0.2, 4.0 * tau_p)
    # pitch: steady q per elevator in a pull-up, K_q = g n_per_e / V; same PI rule on the load-factor lag
    ff_e = 1.0 / resp.nz_per_elevator
    k_q = G_MPS2 * resp.nz_per_elevator / v_sched
    tau_q = max(resp.pitch_tau_s, 1.0 / 30.0)
    w_q = min(4.0, 1.0 / tau_q)
    tau_n = max(0.25, 2.0 * tau_q)
    # yaw
    k_r = max(1e-3, resp.yaw_rate_per_rudder)
    yaw_k_r = min(1.5, 0.4 / k_r)
    yaw_k_beta = min(5.0, 6.0 * yaw_k_r)
    # speed: thrust per throttle, engine lag
    thr_src = max((resp, resp_lo, resp_hi), key=lambda r: r.ax_per_throttle)
    a_thr = thr_src.ax_per_throttle
    k_ff = G_MPS2 / a_thr
    if tau_e <= 0.3:
        w_v = 0.5
        speed_kp, speed_ki = w_v / a_thr, 0.25 * w_v * w_v / a_thr
        speed_why = f"V loop crossover {w_v} rad/s on {a_thr:.2f} m/s^2 per throttle (engine lag {tau_e:.2f} s)"
    else:
        w_v = 0.02 / tau_e
        speed_kp, speed_ki = w_v / a_thr, 0.0
        speed_why = (f"engine lag {tau_e:.2f} s: speed loop kept almost pure feedforward (crossover {w_v:.3f} "
                     "rad/s); a faster V PI adds phase lag the formation guidance's x loop limit-cycles on")
    brake_gain = resp.ax_idle_mps2 - resp.ax_brake_mps2
    brake = a_thr / brake_gain if brake_gain > 0.2 else 0.0
    tau_ax = tau_e + 0.1
    in_range = [abs(math.degrees(tp.phi_rad)) for tp in sw.points if speed_min <= tp.speed_mps <= speed_max]
    bank_trim = max(in_range, default=0.0)
    bank_table: tuple[Entry, ...] = (
        (("trim_bank_deg", [_r(math.degrees(tp.phi_rad), 4) for tp in sw.points],
          f"trimmed bank (up to {bank_trim:.2f} deg in the speed range > {BANK_TRIM_MIN_DEG} deg: the bank demand is "
          "offset by it)"),) if bank_trim > BANK_TRIM_MIN_DEG else ())
    sections: tuple[tuple[str, tuple[Entry, ...]], ...] = (
        ("airframe", (
            ("sched_speed_mps", _r(v_sched, 1), "middle of the verified speed range; gains below are designed here"),
            ("sched_exponent", _r(k_exp, 2), f"fit of elevator per g at {resp_lo.speed_mps:g} and "
             f"{resp_hi.speed_mps:g} m/s ({ff_lo:.3f}, {ff_hi:.3f}): ~ V^-k"),
            ("sched_scale_min", _r(scale_min, 2), "0.9 x (sched_speed / speed_max)^k"),
            ("sched_scale_max", _r(scale_max, 2), "1.1 x (sched_speed / speed_min)^k"),
        )),
        ("signs", (
            ("elevator_nose_up_sign", signs.elevator, f"measured: +0.1 elevator for 0.5 s gave q {signs.dq_radps:+.3f}"
             " rad/s"),
            ("aileron_roll_right_sign", signs.aileron, f"measured: +0.1 aileron gave p {signs.dp_radps:+.3f} rad/s"),
            ("rudder_yaw_right_sign", signs.rudder, f"measured: +0.1 rudder gave r {signs.dr_radps:+.3f} rad/s"),
        )),
        ("limits", (
            ("bank_max_deg", _r(bank_max, 1), "level-turn load factor 1/cos(bank) <= 0.9 x load_factor_max, "
             "at most 60 deg"),
            ("load_factor_min", _r(n_min, 2), "2 - load_factor_max, within [-0.5, 0.5] g"),
            ("load_factor_max", _r(n_max, 2), f"min({N_STRUCTURAL} g FAR-23 normal / {STRUCTURE_FACTOR}, "
             f"{CL_MARGIN} CLmax at {v_lo:g} m/s = {n_aero:.2f} g); CLmax {clmax:.2f} from the 1 g stall "
             f"{v_s:.1f} m/s"),
            ("roll_rate_max_dps", _r(roll_rate_max, 1), f"0.8 x steady roll rate at full aileron at {v_lo:g} m/s "
             f"({math.degrees(k_p_lo):.0f} deg/s), at most 200"),
            ("pitch_rate_max_dps", _r(q_max, 1), f"1.5 x g (n_max - 1) / V at {v_lo:g} m/s"),
            ("elevator_min", -1.0, "JSBSim normalised range"), ("elevator_max", 1.0, "JSBSim normalised range"),
            ("aileron_min", -1.0, "JSBSim normalised range"), ("aileron_max", 1.0, "JSBSim normalised range"),
            ("rudder_min", -1.0, "JSBSim normalised range"), ("rudder_max", 1.0, "JSBSim normalised range"),
            ("throttle_min", 0.0, "idle"), ("throttle_max", 1.0, "full throttle"),
            ("throttle_rate_per_s", _r(thr_rate, 2), f"1 / engine lag ({tau_e:.2f} s), within [0.5, 2.5] /s"),
            ("speed_min_mps", _r(speed_min, 1), f"1.2 x 1 g stall speed {v_s:.1f} m/s (trim sweep, bisected)"),
            ("speed_max_mps", _r(speed_max, 1), f"0.95 x maximum level speed {sw.vmax_mps:.1f} m/s (trim sweep)"),
            ("speed_ref_lead_max_mps", 3.0, "design: V_ref within V +- 3 m/s (reference anti-windup)"),
            ("alpha_fault_deg", _r(alpha_fault, 1),
             f"trim alpha at the 1 g stall ({math.degrees(sw.stall_alpha_rad):.1f} deg) + 3 deg"),
            ("speed_fault_mps", _r(speed_fault, 1), "0.88 x 1 g stall speed"),
        )),
        ("roll", (
            ("roll_k_phi_per_s", _r(1.0 / tau_bank, 2), f"bank time constant target {tau_bank:.2f} s = max(0.2, "
             f"4 x roll lag {tau_p:.3f} s)"),
            ("roll_kp", _r(w_i * tau_p / k_p, 4), f"rate-loop crossover {w_i:.1f} rad/s x lag / "
             f"(roll rate per aileron {k_p:.2f} rad/s)"),
            ("roll_ki", _r(0.3 * w_i / k_p, 4), "PI zero at 0.3 x crossover"),
            ("roll_ff", _r(1.0 / k_p, 4), f"1 / steady roll rate per aileron at {v_sched:g} m/s"),
            ("roll_imax", 0.3, "design: 30 % of the aileron range"),
        )),
        ("pitch", (
            ("pitch_k_n", 1.0 if nz_feedback else 0.0, "design: load-factor error adds (g/V) k_n to the "
             "pitch-rate demand" + ("" if nz_feedback else "; 0: body Nz reads cos(alpha) in level flight, a bias")),
            ("pitch_kp", _r(w_q * tau_q / k_q, 4), f"rate-loop crossover {w_q:.1f} rad/s x load-factor lag "
             f"{tau_q:.3f} s / (q per elevator {k_q:.2f} rad/s)"),
            ("pitch_ki", _r(0.3 * w_q / k_q, 4), "PI zero at 0.3 x crossover"),
            ("pitch_k_nz", 0.2 if nz_feedback else 0.0, "design: load-factor error in the elevator error"
             + ("" if nz_feedback else "; 0 (see pitch_k_n)")),
            ("pitch_ff_per_g", _r(ff_e, 4), f"measured: {resp.nz_per_elevator:.2f} g per elevator at {v_sched:g} m/s"),
            ("pitch_imax", 0.6, "design: 60 % of the elevator range"),
        )),
        ("yaw", (
            ("yaw_k_r", _r(yaw_k_r, 4), f"0.4 / yaw rate per rudder ({k_r:.3f} rad/s), at most 1.5"),
            ("yaw_k_beta", _r(yaw_k_beta, 4), "6 x yaw_k_r, at most 5"),
        )),
        ("speed", (
            ("speed_k_ff_per_g", _r(k_ff, 3), f"g / measured {a_thr:.2f} m/s^2 per throttle at "
             f"{thr_src.speed_mps:g} m/s (largest of the measured speeds)"),
            ("speed_kp", _r(speed_kp, 4), speed_why),
            ("speed_ki", _r(speed_ki, 4), "0.25 x crossover^2 / (a_x per throttle); 0 with a slow engine"),
            ("speed_imax", 0.5, "design: 50 % of the throttle range"),
            ("speed_brake_per_throttle", _r(brake, 3),
             (f"a_x per throttle / a_x of the full speed brake ({brake_gain:.2f} m/s^2)" if brake else
              "no speed brake measured (full brake changes a_x by < 0.2 m/s^2)")),
        )),
        ("shaping", (
            ("pitch_n_tau_s", _r(0.5 * tau_n, 3), f"half the load-factor time constant target {tau_n:.2f} s "
             f"(2 x measured lag), open-loop overshoot {100 * resp.nz_overshoot:.0f} %"),
        )),
        ("trim", (
            ("trim_speeds_mps", [_r(tp.speed_mps, 2) for tp in sw.points], "JSBSim full trims, level flight"),
            ("trim_throttle", [_r(tp.throttle, 4) for tp in sw.points], "trimmed throttle"),
            ("trim_elevator", [_r(tp.elevator, 4) for tp in sw.points], "pitch trim + elevator command"),
            *bank_table,
        )),
    )
    targets = Targets(bank_tau_s=tau_bank + 0.3 * math.radians(30.0) / math.radians(roll_rate_max), n_tau_s=tau_n,
                      ax_tau_s=tau_ax, ax_overshoot_max=0.3 if tau_e <= 0.3 else 0.5)
    return Design(sections, params_of(sections), targets, ())


def params_of(sections: tuple[tuple[str, tuple[Entry, ...]], ...]) -> AutopilotParams:
    """The :class:`AutopilotParams` the sections describe (through the TOML loader's own conversion)."""
    data: dict[str, object] = {s: {k: v for k, v, _ in entries} for s, entries in sections}
    return autopilot_params_from_dict(data, "generated autopilot.toml")


def _scaled(d: Design, factors: dict[str, float], why: str) -> Design:
    sections = tuple((s, tuple((k, _r(v * factors[k], 4) if k in factors and isinstance(v, float) else v,
                                (f"{c}; x{factors[k]:.2f} in refinement" if k in factors else c))
                               for k, v, c in entries)) for s, entries in d.sections)
    return replace(d, sections=sections, params=params_of(sections), notes=(*d.notes, why))


def refine(bench: Bench, d: Design, v: float, bank_deg: float, n_step_g: float,
           ax_steps: tuple[tuple[float, float], ...] = (), rounds: int = 4) -> Design:
    """Fly the bank and load-factor steps at the schedule speed (and the a_x steps ``(speed, a_x)``) and de-tune
    what overshoots or sideslips.
    """
    for _ in range(rounds):
        changed = False
        for v_ax, a_x in ax_steps:
            c = ax_step(bench, d.params, v_ax, d.targets, a_x)
            over = dict(c.figures)["overshoot [%]"]
            if over > 100 * d.targets.ax_overshoot_max:
                d = _scaled(d, {"speed_k_ff_per_g": 0.8}, f"a_x overshoot {over:.0f} % at {v_ax:g} m/s: thrust "
                            "feedforward x0.8")
                changed = True
                break
        c = bank_step(bench, d.params, v, d.targets, bank_deg)
        figs = dict(c.figures)
        if figs["overshoot [%]"] > 100 * d.targets.bank_overshoot_max or c.trace.fault:
            d = _scaled(d, {"roll_k_phi_per_s": 0.8, "roll_kp": 0.8, "roll_ki": 0.6},
                        f"bank overshoot {figs['overshoot [%]']:.0f} %: roll gains x0.8")
            changed = True
        elif figs["max sideslip [deg]"] > d.targets.sideslip_max_deg:
            d = _scaled(d, {"yaw_k_beta": 1.5, "yaw_k_r": 1.2},
                        f"sideslip {figs['max sideslip [deg]']:.1f} deg: yaw gains up")
            changed = True
        c = n_step(bench, d.params, v, d.targets, n_step_g)
        figs = dict(c.figures)
        if figs["overshoot [%]"] > 100 * d.targets.n_overshoot_max or c.trace.fault:
            d = _scaled(d, {"pitch_kp": 0.7, "pitch_ki": 0.7, "pitch_n_tau_s": 1.3},
                        f"load-factor overshoot {figs['overshoot [%]']:.0f} %: pitch gains x0.7, shaping x1.3")
            changed = True
        if not changed:
            break
    return d


def refine_thrust(bench: Bench, d: Design, ax_steps: tuple[tuple[float, float], ...], rounds: int = 4) -> Design:
    """Fly the a_x steps ``(speed, a_x)`` and scale the thrust feedforward by 0.8 while one overshoots its target.

    The feedforward uses the average a_x per throttle between trim and full throttle; where a piston engine's
    thrust rises faster than that near the trim throttle (pa28: 66 % overshoot on a 0.28 m/s^2 step), the
    feedforward over-delivers on the small steps the guidance asks for, and no feedback is fast enough to take
    it back behind the engine lag.
    """
    for _ in range(rounds):
        worst = max(((dict(ax_step(bench, d.params, v, d.targets, a).figures)["overshoot [%]"], v)
                     for v, a in ax_steps), default=(0.0, 0.0))
        if worst[0] <= 100 * d.targets.ax_overshoot_max:
            break
        d = _scaled(d, {"speed_k_ff_per_g": 0.8}, f"a_x overshoot {worst[0]:.0f} % at {worst[1]:g} m/s: thrust "
                    "feedforward x0.8")
    return d


@dataclass(frozen=True, slots=True)
class Envelope:
    """The guidance limits the airframe honours (scenario snippet) and the measurements behind them."""

    nx_max: float
    ny_max: float
    nz_max: float
    p_per_s: float
    ts_s: float
    k3_per_s: float
    why: tuple[tuple[str, str], ...]  #: (key, how it was found)


def envelope(p: AutopilotParams, ax_up: list[float], ax_down: list[float], speeds: list[float],
             lag_bank_s: float, lag_n_s: float, lag_ax_s: float) -> Envelope:
    """Acceleration authority (0.8 x the measured minimum over the verified speeds) and the envelope rate it allows.

    p_per_s: an envelope decaying at p asks about p^2 e0 of acceleration and needs the airframe's slowest lag
    well inside 1/p: p = min(sqrt(a_min / e0), 0.3 / lag). ts_s: TS_MARGIN x the time that envelope needs to
    shrink from varpi0 = 1.5 e0 (e0 = 30 m) to the "formed" tolerance 0.4 m, rounded up to 5 s; it also meets
    the natural p bound (delta 0.02 |e0| = 0.6 m > 0.4 m).
    """
    a_x = min(min(ax_up), -max(ax_down))
    nx = 0.8 * a_x / G_MPS2
    ny = 0.8 * min(p.load_factor_max - 1.0, 1.0 - p.load_factor_min)
    nz = 0.8 * min(math.tan(p.bank_max_rad), math.sqrt(max(0.0, (0.9 * p.load_factor_max) ** 2 - 1.0)))
    a_min = G_MPS2 * min(nx, ny, nz)
    lag = max(lag_bank_s, lag_n_s, lag_ax_s)
    p_rate = min(math.sqrt(a_min / E0_REF_M), 0.3 / lag)
    # p * t for varpi(t) = (varpi0 - varpi_inf) exp(-p t) + varpi_inf to reach the formed tolerance
    c = min_decay_rate_per_s(VARPI0_FACTOR * E0_REF_M, VARPI_INF_M, 1.0, FORMED_TOL_M / E0_REF_M, E0_REF_M,
                             "natural")
    ts = 5.0 * math.ceil(TS_MARGIN * c / p_rate / 5.0)
    k3 = min(3.0, 1.0 / lag)
    spd = ", ".join(f"{v:g}" for v in speeds)
    why = (
        ("nx_max", f"0.8 x min(a_x up {min(ax_up):.2f}, down {-max(ax_down):.2f} m/s^2) / g, measured at "
         f"{spd} m/s (full throttle; idle + brake)"),
        ("ny_max", "0.8 x min(load_factor_max - 1, 1 - load_factor_min)"),
        ("nz_max", "0.8 x lateral g of the bank limit (tan bank_max, within 0.9 x load_factor_max)"),
        ("p_per_s", f"min(sqrt(a_min / 30 m) = {math.sqrt(a_min / E0_REF_M):.3f}, 0.3 / slowest lag "
         f"{lag:.2f} s = {0.3 / lag:.3f}) 1/s"),
        ("ts_s", f"{TS_MARGIN} x the {c / p_rate:.1f} s that envelope needs from 1.5 x 30 m to the 0.4 m formed "
         "tolerance (followers trail it by the lags)"),
        ("k3_per_s", "min(3, 1 / slowest lag): the speed-tracking gain the autopilot can follow"),
    )
    return Envelope(round(nx, 3), round(ny, 3), round(nz, 3), round(p_rate, 3), ts, round(k3, 2), why)
