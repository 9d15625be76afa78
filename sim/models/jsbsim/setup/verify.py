"""Verification of an autopilot configuration on its JSBSim model: steps, a coordinated turn and a climb.

Each case starts from a fresh level trim and flies the configuration's autopilot as the bench flies it (by default
the generated JSBSim system at the 6-DOF runs' autopilot rate; see :class:`.harness.Bench`); the metrics are
compared with stated :class:`Targets`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from guidance.autopilot import AutopilotParams
from guidance.constants import G_MPS2
from sim.models.jsbsim.setup.harness import BETA, GAMMA, NZ, PHI, RECORD_HZ, VG, Bench, T, Trace
from sim.state import FloatArray

T_STEP_S = 0.5  #: every step is commanded this long after the trim (a settled start)


@dataclass(frozen=True, slots=True)
class Targets:
    """What a verified configuration must do (time constants are 63 % times of the step responses)."""

    bank_tau_s: float
    n_tau_s: float
    ax_tau_s: float
    bank_overshoot_max: float = 0.10
    n_overshoot_max: float = 0.15
    ax_overshoot_max: float = 0.30  #: the design allows 0.5 on a lagging engine (feedforward speed loop)
    sideslip_max_deg: float = 4.0
    turn_error_rms_mps2: float = 0.5  #: RMS of (achieved - commanded) specific force in the steady turn
    climb_gamma_error_rms_deg: float = 1.0
    tau_slack: float = 1.5  #: a measured 63 % time may exceed its target by this factor

    def __post_init__(self) -> None:
        for name in ("bank_tau_s", "n_tau_s", "ax_tau_s"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"verification target {name}={getattr(self, name)} must be > 0")


@dataclass(frozen=True, slots=True)
class Case:
    """One verification case: what was flown, the measured figures, and the misses (empty when it passed)."""

    name: str
    speed_mps: float
    figures: tuple[tuple[str, float], ...]  #: (label, value) in the report's units
    misses: tuple[str, ...]
    trace: Trace
    command: FloatArray  #: commanded value per trace row (phi deg, n, a_x m/s^2 or gamma deg)
    measured: FloatArray  #: the matching measured value

    @property
    def ok(self) -> bool:
        """True when every target was met."""
        return not self.misses


def _t63(t: FloatArray, x: FloatArray, x0: float, x1: float) -> float:
    frac = (x - x0) / (x1 - x0)
    hit = np.nonzero((frac >= 0.632) & (t >= T_STEP_S))[0]
    return float(t[hit[0]] - T_STEP_S) if hit.size else math.inf


def _step_figures(name: str, v: float, tr: Trace, t: FloatArray, x: FloatArray, cmd: FloatArray, x0: float,
                  x1: float, tau_target: float, over_max: float, slack: float, unit: str,
                  beta_max_deg: float | None = None) -> Case:
    tau = _t63(t, x, x0, x1)
    after = t >= T_STEP_S
    over = float(np.max((x[after] - x0) / (x1 - x0)) - 1.0) if np.any(after) else math.inf
    late = t >= T_STEP_S + 3.0 * tau_target
    err = float(np.sqrt(np.mean((x[late] - x1) ** 2))) if np.any(late) else math.inf
    beta = float(np.max(np.abs(np.degrees(tr.col(BETA)))))
    figs = [("t63 [s]", tau), ("target t63 [s]", tau_target), ("overshoot [%]", 100.0 * max(0.0, over)),
            (f"tracking error RMS after 3 tau [{unit}]", err), ("max sideslip [deg]", beta)]
    misses = []
    if tr.fault:
        misses.append(f"{name} at {v:g} m/s: {tr.fault}")
    if not tau <= slack * tau_target:
        misses.append(f"{name} at {v:g} m/s: t63 {tau:.2f} s > {slack:g} x target {tau_target:.2f} s")
    if not over <= over_max:
        misses.append(f"{name} at {v:g} m/s: overshoot {100 * over:.0f} % > {100 * over_max:.0f} %")
    if beta_max_deg is not None and not beta <= beta_max_deg:
        misses.append(f"{name} at {v:g} m/s: sideslip {beta:.1f} deg > {beta_max_deg:g} deg")
    return Case(name, v, tuple(figs), tuple(misses), tr, cmd, x)


def bank_step(bench: Bench, p: AutopilotParams, v: float, tg: Targets, phi_deg: float) -> Case:
    """Bank 0 -> phi_deg in a level coordinated turn (a_y = g, a_z = g tan phi)."""
    phi = math.radians(phi_deg)
    tr = bench.closed_loop(p, v, T_STEP_S + 4.0, lambda t, _r: (0.0, G_MPS2, G_MPS2 * math.tan(phi)
                                                               if t >= T_STEP_S else 0.0))
    t = tr.col(T) - tr.col(T)[0]
    cmd = np.where(t >= T_STEP_S, phi_deg, 0.0)
    return _step_figures(f"bank step 0->{phi_deg:g} deg", v, tr, t, np.degrees(tr.col(PHI)), cmd, 0.0, phi_deg,
                         tg.bank_tau_s, tg.bank_overshoot_max, tg.tau_slack, "deg", tg.sideslip_max_deg)


def n_step(bench: Bench, p: AutopilotParams, v: float, tg: Targets, n: float) -> Case:
    """Load factor 1 -> n wings level (a pull-up), 2.5 s."""
    tr = bench.closed_loop(p, v, T_STEP_S + 2.5, lambda t, _r: (0.0, G_MPS2 * (n if t >= T_STEP_S else 1.0), 0.0))
    t = tr.col(T) - tr.col(T)[0]
    cmd = np.where(t >= T_STEP_S, n, 1.0)
    return _step_figures(f"load-factor step 1->{n:.2f} g", v, tr, t, tr.col(NZ), cmd, 1.0, n, tg.n_tau_s,
                         tg.n_overshoot_max, tg.tau_slack, "g")


def ax_step(bench: Bench, p: AutopilotParams, v: float, tg: Targets, a_x: float) -> Case:
    """Tangential specific force 0 -> a_x [m/s^2] in level flight, 5 s."""
    tr = bench.closed_loop(p, v, T_STEP_S + 5.0, lambda t, _r: (a_x if t >= T_STEP_S else 0.0, G_MPS2, 0.0))
    t = tr.col(T) - tr.col(T)[0]
    cmd = np.where(t >= T_STEP_S, a_x, 0.0)
    # dV/dt from the recorded samples is noisy (engine pulses, phugoid): a 0.3 s centred moving average
    k = round(0.3 * RECORD_HZ) | 1
    ax = np.convolve(np.pad(tr.a_x_mps2(), k // 2, mode="edge"), np.ones(k) / k, mode="valid")
    return _step_figures(f"a_x step 0->{a_x:+.2f} m/s^2", v, tr, t, ax, cmd, 0.0, a_x, tg.ax_tau_s,
                         tg.ax_overshoot_max, tg.tau_slack, "m/s^2")


def coordinated_turn(bench: Bench, p: AutopilotParams, v: float, tg: Targets, phi_deg: float) -> Case:
    """A 12 s level turn at phi_deg: sideslip and the RMS error of the achieved specific force after 4 s."""
    phi = math.radians(phi_deg)
    a_z = G_MPS2 * math.tan(phi)
    tr = bench.closed_loop(p, v, 12.0, lambda _t, _r: (0.0, G_MPS2, a_z))
    t = tr.col(T) - tr.col(T)[0]
    late = t >= 4.0
    err = np.hypot(tr.a_up_mps2() - G_MPS2, tr.a_lat_mps2() - a_z)[late]
    rms = float(np.sqrt(np.mean(err**2))) if err.size else math.inf
    beta = float(np.max(np.abs(np.degrees(tr.col(BETA)))))
    dh = float(np.ptp(tr.data[late, 12])) if np.any(late) else math.inf
    name = f"coordinated turn {phi_deg:g} deg"
    misses = [f"{name} at {v:g} m/s: {tr.fault}"] if tr.fault else []
    if not rms <= tg.turn_error_rms_mps2:
        misses.append(f"{name} at {v:g} m/s: specific-force error RMS {rms:.2f} > {tg.turn_error_rms_mps2:g} m/s^2")
    if not beta <= tg.sideslip_max_deg:
        misses.append(f"{name} at {v:g} m/s: sideslip {beta:.1f} deg > {tg.sideslip_max_deg:g} deg")
    figs = (("force error RMS after 4 s [m/s^2]", rms), ("max sideslip [deg]", beta),
            ("altitude band after 4 s [m]", dh))
    return Case(name, v, figs, tuple(misses), tr, np.full(len(t), phi_deg), np.degrees(tr.col(PHI)))


def climb(bench: Bench, p: AutopilotParams, v: float, tg: Targets, gamma_deg: float) -> Case:
    """Climb at gamma_deg: a flight-path outer loop (as the guidance would) on the autopilot, 15 s.

    a_y = g cos(gamma) + V k (gamma_c - gamma), a_x = g sin(gamma_c) + 0.2 (V0 - V), k = 0.5 1/s.
    """
    gc = math.radians(gamma_deg)

    def cmd(t: float, r: list[float]) -> tuple[float, float, float]:
        g_c = gc if t >= T_STEP_S else 0.0
        return (G_MPS2 * math.sin(g_c) + 0.2 * (v - r[VG]),
                G_MPS2 * math.cos(r[GAMMA]) + r[VG] * 0.5 * (g_c - r[GAMMA]), 0.0)

    tr = bench.closed_loop(p, v, 15.0, cmd)
    t = tr.col(T) - tr.col(T)[0]
    late = t >= 8.0
    gam = np.degrees(tr.col(GAMMA))
    rms = float(np.sqrt(np.mean((gam[late] - gamma_deg) ** 2))) if np.any(late) else math.inf
    dv = float(np.max(np.abs(tr.col(VG) - v)))
    name = f"climb {gamma_deg:g} deg"
    misses = [f"{name} at {v:g} m/s: {tr.fault}"] if tr.fault else []
    if not rms <= tg.climb_gamma_error_rms_deg:
        misses.append(f"{name} at {v:g} m/s: flight-path error RMS {rms:.2f} > {tg.climb_gamma_error_rms_deg:g} deg")
    figs = (("flight-path error RMS after 8 s [deg]", rms), ("max speed change [m/s]", dv))
    return Case(name, v, figs, tuple(misses), tr, np.where(t >= T_STEP_S, gamma_deg, 0.0), gam)


@dataclass(frozen=True, slots=True)
class Plan:
    """The verification cases to fly: speeds and step sizes (from the configuration and its measurements)."""

    speeds_mps: tuple[float, ...]
    bank_deg: float
    n_step: float
    ax_up_mps2: tuple[float, ...]  #: per speed
    ax_down_mps2: tuple[float, ...]
    climb_deg: float


def verify(bench: Bench, p: AutopilotParams, tg: Targets, plan: Plan) -> list[Case]:
    """Fly every case of the plan; steps at every speed, the turn and the climb at the first and last speed."""
    cases: list[Case] = []
    for k, v in enumerate(plan.speeds_mps):
        cases.append(bank_step(bench, p, v, tg, plan.bank_deg))
        cases.append(n_step(bench, p, v, tg, plan.n_step))
        cases.append(ax_step(bench, p, v, tg, plan.ax_up_mps2[k]))
        cases.append(ax_step(bench, p, v, tg, plan.ax_down_mps2[k]))
    for v in (plan.speeds_mps[0], plan.speeds_mps[-1]):
        cases.append(coordinated_turn(bench, p, v, tg, plan.bank_deg))
        cases.append(climb(bench, p, v, tg, plan.climb_deg))
    return cases


def misses(cases: Sequence[Case]) -> list[str]:
    """Every missed target, one line each."""
    return [m for c in cases for m in c.misses]
