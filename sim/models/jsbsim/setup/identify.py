"""Measuring an airframe from its JSBSim model: trim sweep, stall and top speed, signs, step responses.

Every number here comes from a JSBSim run started at a fresh level trim (see :mod:`.harness`); the design
(:mod:`.design`) turns them into gains and limits.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from sim.models.jsbsim import props as jp
from sim.models.jsbsim.setup.harness import NZ, Bench, P, Q, R, T, TrimPoint, UntrimmableError
from sim.state import FloatArray

#: step sizes (normalised commands) of the identification runs: small, so the responses stay linear
SIGN_STEP, ROLL_STEP, PITCH_STEP, YAW_STEP = 0.1, 0.1, 0.03, 0.1


@dataclass(frozen=True, slots=True)
class Sweep:
    """Trim sweep: converged points, failures with reasons, and the speed range the trims bracket."""

    points: tuple[TrimPoint, ...]
    failures: tuple[tuple[float, str], ...]  #: (speed, reason) of every speed that did not trim
    stall_mps: float  #: lowest trimmable level speed (bisected to 0.25 m/s): the 1 g stall speed
    stall_alpha_rad: float  #: alpha at that trim
    stall_bracketed: bool  #: False when the sweep's lowest speed already trims (stall is at or below it)
    vmax_mps: float  #: highest trimmable level speed (bisected): the maximum level speed
    vmax_bracketed: bool


def _t63(t: FloatArray, x: FloatArray, final: float) -> float:
    """First time x reaches 63.2 % of ``final`` (x starting at 0); inf when it never does."""
    if final == 0.0:
        return math.inf
    hit = np.nonzero(x / final >= 0.632)[0]
    return float(t[hit[0]] - t[0]) if hit.size else math.inf


def sweep(bench: Bench, speeds_mps: Sequence[float]) -> Sweep:
    """Trim at every speed; bisect the stall speed and the maximum level speed between trims and failures."""
    if bench.n_engines == 0:
        raise UntrimmableError(f"{bench.name} has no engine: it cannot hold level flight (a glider?); formflight's "
                               "autopilot needs thrust")
    results = [(float(v), bench.trim(float(v))) for v in speeds_mps]
    points = tuple(tp for _, tp in results if isinstance(tp, TrimPoint))
    if len(points) < 2:
        raise UntrimmableError(
            f"{bench.name} trims in level flight at {len(points)} of {len(results)} speeds "
            f"({min(speeds_mps):g}-{max(speeds_mps):g} m/s): JSBSim's trim did not converge (engine not running, "
            "a propeller that windmills at part throttle, or the speeds outside its envelope; try --speeds)")
    ok_speeds = [p.speed_mps for p in points]
    lo_ok, hi_ok = min(ok_speeds), max(ok_speeds)
    top = max(points, key=lambda tp: tp.speed_mps)

    def why(v: float, r: str) -> str:
        if v < lo_ok:
            return f"below the stall speed: no angle of attack holds 1 g ({r})"
        if v > hi_ok:
            return (f"above the maximum level speed: the thrust cannot hold it ({r}; throttle {top.throttle:.2f} "
                    f"at {hi_ok:g} m/s)")
        return f"{r} between trimmed speeds (the model's trim is not robust here)"

    failures = tuple((v, why(v, tp)) for v, tp in results if isinstance(tp, str))
    below = [v for v, _ in failures if v < lo_ok]
    above = [v for v, _ in failures if v > hi_ok]

    def bisect(good: float, bad: float) -> tuple[float, TrimPoint]:
        best = bench.trimmed(good)
        for _ in range(6):
            if abs(bad - good) < 0.25:
                break
            mid = 0.5 * (good + bad)
            tp = bench.trim(mid)
            if isinstance(tp, TrimPoint):
                good, best = mid, tp
            else:
                bad = mid
        return good, best

    v_s, tp_s = bisect(lo_ok, max(below)) if below else (lo_ok, bench.trimmed(lo_ok))
    v_m, _ = bisect(hi_ok, min(above)) if above else (hi_ok, None)
    return Sweep(points=points, failures=failures, stall_mps=v_s, stall_alpha_rad=tp_s.alpha_rad,
                 stall_bracketed=bool(below), vmax_mps=v_m, vmax_bracketed=bool(above))


@dataclass(frozen=True, slots=True)
class Signs:
    """Sign of the body-rate response to a positive command (+0.1 for 0.5 s from trim), and the rates seen."""

    elevator: float
    aileron: float
    rudder: float
    dq_radps: float
    dp_radps: float
    dr_radps: float


def measure_signs(bench: Bench, v_mps: float) -> Signs:
    """+SIGN_STEP on elevator, aileron, rudder in turn for 0.5 s from trim; the mean q, p, r change over the last
    0.2 s gives each sign (the axis is named by the dominant response, so a wrong sign cannot hide in coupling).
    """
    out = []
    for prop, col in ((jp.ELEVATOR_CMD, Q), (jp.AILERON_CMD, P), (jp.RUDDER_CMD, R)):
        tr = bench.open_loop(v_mps, 0.5, {prop: SIGN_STEP})
        t = tr.col(T) - tr.col(T)[0]
        rate = float(np.mean(tr.col(col)[t >= 0.3] - tr.col(col)[0]))
        if abs(rate) < 1e-4:
            raise UntrimmableError(f"{bench.name}: a {SIGN_STEP} step on {prop} changes the body rate by only "
                                   f"{rate:.1e} rad/s at {v_mps:g} m/s; the control is not connected")
        out.append(rate)
    return Signs(elevator=math.copysign(1.0, out[0]), aileron=math.copysign(1.0, out[1]),
                 rudder=math.copysign(1.0, out[2]), dq_radps=out[0], dp_radps=out[1], dr_radps=out[2])


@dataclass(frozen=True, slots=True)
class Responses:
    """Open-loop step responses at one speed (all per unit normalised command, sign-corrected)."""

    speed_mps: float
    roll_rate_per_aileron: float  #: peak roll rate per aileron [rad/s]
    roll_tau_s: float  #: time to 63 % of that peak
    nz_per_elevator: float  #: load-factor change per nose-up elevator, 1.0-1.5 s after the step [g]
    pitch_tau_s: float  #: time to 63 % of that load-factor change
    nz_overshoot: float  #: peak / steady load-factor change - 1 (short-period damping)
    yaw_rate_per_rudder: float  #: mean yaw rate 0.2-0.6 s after the step [rad/s]
    ax_per_throttle: float  #: peak tangential acceleration per throttle within 4 s of a full-throttle step [m/s^2]
    thrust_tau_s: float  #: time to 63 % of that peak: the engine/propeller lag
    ax_up_mps2: float  #: that peak: a_x available above trim
    ax_idle_mps2: float  #: lowest a_x within 3 s at idle throttle
    ax_brake_mps2: float  #: lowest a_x within 3 s at idle throttle and full speed brake (= idle if none)


def measure_responses(bench: Bench, v_mps: float, signs: Signs) -> Responses:
    """Small surface steps and full throttle / idle / brake steps from the trim at v_mps."""
    tr = bench.open_loop(v_mps, 1.5, {jp.AILERON_CMD: signs.aileron * ROLL_STEP})
    t, p = tr.col(T) - tr.col(T)[0], tr.col(P) - tr.col(P)[0]
    p_pk = float(np.max(p))
    roll_tau = _t63(t, p, p_pk)
    tr = bench.open_loop(v_mps, 1.5, {jp.ELEVATOR_CMD: signs.elevator * PITCH_STEP})
    t, nz = tr.col(T) - tr.col(T)[0], tr.col(NZ) - tr.col(NZ)[0]
    nz_ss = float(np.mean(nz[t >= 1.0]))
    pitch_tau = _t63(t, nz, nz_ss)
    nz_over = float(np.max(nz) / nz_ss - 1.0) if nz_ss > 0 else math.inf
    tr = bench.open_loop(v_mps, 0.6, {jp.RUDDER_CMD: signs.rudder * YAW_STEP})
    t, r = tr.col(T) - tr.col(T)[0], tr.col(R) - tr.col(R)[0]
    r_mean = float(np.mean(r[t >= 0.2]))
    trim = bench.trimmed(v_mps)
    tr = bench.open_loop(v_mps, 4.0, {jp.THROTTLE_CMD: 1.0})
    t, ax = tr.col(T) - tr.col(T)[0], tr.a_x_mps2()
    ax_up = float(np.max(ax))
    thrust_tau = _t63(t, ax, ax_up)
    tr = bench.open_loop(v_mps, 3.0, {jp.THROTTLE_CMD: -1.0})
    ax_idle = float(np.min(tr.a_x_mps2()))
    ax_brake = ax_idle
    if bench.has_speedbrake:
        tr = bench.open_loop(v_mps, 3.0, {jp.THROTTLE_CMD: -1.0, jp.SPEEDBRAKE_CMD: 1.0})
        ax_brake = min(ax_idle, float(np.min(tr.a_x_mps2())))
    checks = (("steady roll rate per nose-right aileron", p_pk), ("load-factor change per nose-up elevator", nz_ss),
              ("yaw rate per nose-right rudder", r_mean), ("a_x at full throttle", ax_up))
    for what, value in checks:
        if not (math.isfinite(value) and value > 0.0):
            raise UntrimmableError(
                f"{bench.name} at {v_mps:g} m/s: {what} measured {value:.3g} (not positive): its response does not fit "
                "the autopilot's model (a lightly damped or reversing mode?); not configurable automatically")
    return Responses(
        speed_mps=float(v_mps), roll_rate_per_aileron=p_pk / ROLL_STEP, roll_tau_s=roll_tau,
        nz_per_elevator=nz_ss / PITCH_STEP, pitch_tau_s=pitch_tau, nz_overshoot=nz_over,
        yaw_rate_per_rudder=r_mean / YAW_STEP, ax_per_throttle=ax_up / max(1e-3, 1.0 - trim.throttle),
        thrust_tau_s=thrust_tau, ax_up_mps2=ax_up, ax_idle_mps2=ax_idle, ax_brake_mps2=ax_brake,
    )


def cl_max(bench: Bench, sw: Sweep) -> float:
    """CLmax from the 1 g stall speed: 2 W / (rho V_s^2 S)."""
    bench.trimmed(sw.stall_mps)
    info = bench.info()
    return 2.0 * info["weight_n"] / (info["rho_kgpm3"] * sw.stall_mps**2 * info["wing_area_m2"])


__all__ = ["Responses", "Signs", "Sweep", "cl_max", "measure_responses", "measure_signs", "sweep"]


@dataclass(frozen=True, slots=True)
class Linear:
    """JSBSim's linearisation (FGLinearization) at a level trim: a cross-check of the step measurements."""

    speed_mps: float
    signs: tuple[float, float, float]  #: sign of dq/d elevator, dp/d aileron, dr/d rudder in the input matrix
    roll_tau_s: float  #: -1 / the real eigenvalue dominated by p (roll subsidence); nan if none
    short_period_wn_radps: float  #: natural frequency of the complex pair dominated by alpha and q; nan if none
    short_period_zeta: float


def linearize(bench: Bench, v_mps: float) -> Linear:
    """Trim at v_mps and take JSBSim's state-space model; signs from the input matrix, modes from the eigenvectors.

    Use a bench of its own: the linearised FDM does not step normally afterwards (time stands still).
    """
    import jsbsim

    bench.trimmed(v_mps)
    lin = jsbsim.FGLinearization(bench.fdm)
    a, b = np.array(lin.system_matrix), np.array(lin.input_matrix)
    xs, us = list(lin.x_names), list(lin.u_names)
    iq, ip, ir, ia = xs.index("Q"), xs.index("P"), xs.index("R"), xs.index("Alpha")
    signs = tuple(float(np.sign(b[i, us.index(u)])) for i, u in ((iq, "DeCmd"), (ip, "DaCmd"), (ir, "DrCmd")))
    lam, vec = np.linalg.eig(a)
    mag = np.abs(vec)
    rates = mag[[iq, ip, ir, ia]].sum(axis=0) + 1e-12
    roll = [(mag[ip, k] / rates[k], lam[k].real) for k in range(len(lam))
            if abs(lam[k].imag) < 1e-9 and lam[k].real < -1e-6]
    # short period: the fastest oscillatory pair (faster than the phugoid's ~0.3 rad/s) in which alpha and q
    # carry at least 30 % of the rate/angle participation
    sp = [lam[k] for k in range(len(lam)) if lam[k].imag > 1e-9 and abs(lam[k]) > 0.8
          and (mag[ia, k] + mag[iq, k]) / rates[k] >= 0.3]
    roll_tau = -1.0 / max(roll)[1] if roll else math.nan
    if sp:
        z = max(sp, key=abs)
        wn, zeta = float(abs(z)), float(-z.real / abs(z))
    else:
        wn, zeta = math.nan, math.nan
    return Linear(float(v_mps), (signs[0], signs[1], signs[2]), float(roll_tau), wn, zeta)
