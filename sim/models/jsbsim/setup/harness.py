"""One JSBSim aircraft on the bench: trim at a speed, open-loop control steps, closed-loop autopilot runs.

The set-up's only contact with JSBSim. Every run starts from a fresh level trim, records at :data:`RECORD_HZ`
and returns a :class:`Trace` (SI units, ground-relative velocities; no wind on the bench). Closed-loop runs fly the
autopilot as 6-DOF runs fly it: by default the generated JSBSim system at the default autopilot rate
(sim.models.defaults), or the Python reference; both are a :class:`Bench` setting.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import jsbsim
import numpy as np

from guidance.autopilot import AutopilotParams, FleetAutopilot, TrimFeedforward
from guidance.constants import G_MPS2
from sim.models.defaults import (
    AUTOPILOT_HZ,
    JSBSIM_AUTOPILOT,
    JSBSIM_AUTOPILOT_KINDS,
    JSBSIM_PHYSICS_HZ,
    default_outer_hz,
    whole_ratio,
)
from sim.models.jsbsim import autopilot_system as aps
from sim.models.jsbsim import props as jp
from sim.models.jsbsim.loading import find_xml_dir, load_fdm, quiet_stdout, start_engines, write_system_file
from sim.state import FloatArray

PHYSICS_HZ = JSBSIM_PHYSICS_HZ
#: traces are recorded (and closed-loop commands updated) at this rate: the design's lags and the verification
#: figures are read from these samples. A measurement setting of the bench, not the autopilot's rate.
RECORD_HZ = 30.0
_EVERY = round(PHYSICS_HZ / RECORD_HZ)
#: columns of Trace.data
T, VT, VG, GAMMA, PHI, THETA, P, Q, R, NZ, BETA, ALPHA, H, ELEV, AIL, RUD, THR, CHI = range(18)
_N_COLS = 18
#: speed brake property read back (0 when the model has none)
_SPEEDBRAKE_POS = "fcs/speedbrake-pos-norm"


class UntrimmableError(ValueError):
    """The aircraft cannot be configured automatically: it does not trim in level flight (at the asked speeds,
    or at all), or its measured responses do not fit the autopilot's model. The message is the one-line reason.
    """


@dataclass(frozen=True, slots=True)
class TrimPoint:
    """A converged level-flight trim (controls normalised; elevator = pitch trim + elevator command)."""

    speed_mps: float
    alpha_rad: float
    throttle: float
    elevator: float
    elevator_cmd: float  #: the elevator command alone (the autopilot's feedforward; JSBSim keeps the pitch trim)
    aileron: float
    rudder: float
    phi_rad: float = 0.0  #: bank of the trim (JSBSim balances propeller torque and rudder side force with it)


@dataclass(frozen=True, slots=True)
class Trace:
    """A recorded run: ``data`` (n, 18) at :data:`RECORD_HZ`, columns T, VT, ... CHI of this module."""

    data: FloatArray
    fault: str | None  #: why the run stopped early (stall, ground), or None

    def col(self, k: int) -> FloatArray:
        """One column."""
        return self.data[:, k]

    def a_x_mps2(self) -> FloatArray:
        """Tangential specific force dV/dt + g sin(gamma) (central differences) [m/s^2]."""
        t, v, g = self.col(T), self.col(VG), self.col(GAMMA)
        return np.gradient(v, t) + G_MPS2 * np.sin(g)

    def a_up_mps2(self) -> FloatArray:
        """Specific force normal to the path in the vertical plane, V gamma' + g cos(gamma) [m/s^2]."""
        t, v, g = self.col(T), self.col(VG), self.col(GAMMA)
        return v * np.gradient(g, t) + G_MPS2 * np.cos(g)

    def a_lat_mps2(self) -> FloatArray:
        """Horizontal specific force normal to the path (turn to the right positive), V cos(gamma) chi' [m/s^2]."""
        t, v, g = self.col(T), self.col(VG), self.col(GAMMA)
        return v * np.cos(g) * np.gradient(np.unwrap(self.col(CHI)), t)


def autopilot_every(autopilot: str, autopilot_hz: float) -> int:
    """Physics ticks per autopilot update; ValueError (one line naming the option and the fix) for a kind the
    6-DOF model does not fly or a rate that does not divide both the physics rate and the recording rate.
    """
    if autopilot not in JSBSIM_AUTOPILOT_KINDS:
        raise ValueError(f"autopilot {autopilot!r} must be one of {', '.join(JSBSIM_AUTOPILOT_KINDS)} ('system': "
                         "the generated JSBSim system the 6-DOF runs fly, 'python': the reference)")
    every_f = PHYSICS_HZ / autopilot_hz if autopilot_hz > 0.0 and math.isfinite(autopilot_hz) else 0.0
    every = round(every_f)
    if every < 1 or abs(every_f - every) > 1e-6 * every_f or _EVERY % every:
        ok = ", ".join(f"{PHYSICS_HZ / k:g}" for k in range(1, _EVERY + 1) if _EVERY % k == 0)
        raise ValueError(f"autopilot_hz {autopilot_hz:g} must divide the bench's {PHYSICS_HZ:g} Hz physics and its "
                         f"{RECORD_HZ:g} Hz recording: one of {ok}")
    return every


class Bench:
    """One loaded aircraft; every method starts from a fresh level trim at the asked speed and altitude.

    ``autopilot`` / ``autopilot_hz`` (defaults: sim.models.defaults, what 6-DOF runs fly): how closed-loop runs
    fly a configuration: "system" (generated JSBSim system, one FDM per configuration) or "python"
    (guidance.autopilot.FleetAutopilot on the bench's own FDM).
    """

    def __init__(self, name: str, aircraft_dirs: Sequence[str | Path] | None = None, alt_m: float = 500.0, *,
                 autopilot: str = JSBSIM_AUTOPILOT, autopilot_hz: float = AUTOPILOT_HZ) -> None:
        self.autopilot_every = autopilot_every(autopilot, autopilot_hz)
        #: physics ticks per outer update: the outer loops at the 6-DOF runs' default rate (default_outer_hz)
        self.outer_every = self.autopilot_every * whole_ratio(autopilot_hz, default_outer_hz(autopilot_hz))
        self.autopilot = autopilot
        self.autopilot_hz = float(autopilot_hz)
        self.name = name
        self.alt_m = float(alt_m)
        self.xml_dir = find_xml_dir(name, aircraft_dirs)
        self.fdm: jsbsim.FGFDMExec = load_fdm(name, self.xml_dir, PHYSICS_HZ)
        self.has_speedbrake = self.fdm.get_property_manager().hasNode(_SPEEDBRAKE_POS)
        self.n_engines = int(self.fdm.get_propulsion().get_num_engines())
        #: FDMs with a generated autopilot system loaded, by system file (one per configuration flown)
        self._system_fdms: dict[Path, jsbsim.FGFDMExec] = {}

    # ---- trim ------------------------------------------------------------------------------------------
    def trim(self, v_mps: float) -> TrimPoint | str:
        """Level trim at airspeed v_mps; the converged point, or a one-phrase reason it failed."""
        return self._trim_on(self.fdm, v_mps)

    def _trim_on(self, fdm: jsbsim.FGFDMExec, v_mps: float) -> TrimPoint | str:
        fdm[jp.IC_H_SL_FT] = jp.ft_from_m(self.alt_m)
        fdm[jp.IC_TERRAIN_ELEVATION_FT] = 0.0
        fdm[jp.IC_VT_FPS] = jp.fps_from_mps(float(v_mps))
        fdm[jp.IC_GAMMA_DEG] = 0.0
        fdm[jp.IC_PHI_DEG] = 0.0
        fdm[jp.IC_PSI_TRUE_DEG] = 0.0
        for name in (*jp.CONTROL_PROPS, jp.PITCH_TRIM_CMD):
            fdm[name] = 0.0
        try:
            with quiet_stdout():
                fdm.run_ic()
        except jsbsim.BaseError as exc:  # e.g. a system file reading a property only FlightGear provides
            why = str(exc).strip().splitlines()[-1] if str(exc).strip() else type(exc).__name__
            raise UntrimmableError(f"{self.name}: JSBSim cannot run this model on its own ({why}); its XML needs "
                                   "what FlightGear provides; not configurable automatically") from None
        start_engines(fdm)
        try:
            with quiet_stdout():
                fdm[jp.DO_SIMPLE_TRIM] = jp.TRIM_FULL
        except jsbsim.TrimFailureError:
            return "JSBSim trim did not converge"
        alpha = fdm[jp.ALPHA[0]]
        if fdm[jp.THROTTLE_CMD] > 0.999:
            return "trimmed only at full throttle"
        return TrimPoint(speed_mps=float(v_mps), alpha_rad=alpha, throttle=fdm[jp.THROTTLE_CMD],
                         elevator=fdm[jp.PITCH_TRIM_CMD] + fdm[jp.ELEVATOR_CMD], elevator_cmd=fdm[jp.ELEVATOR_CMD],
                         aileron=fdm[jp.AILERON_CMD], rudder=fdm[jp.RUDDER_CMD], phi_rad=fdm[jp.PHI[0]])

    def trimmed(self, v_mps: float, system: Path | None = None) -> TrimPoint:
        """:meth:`trim` that raises :class:`UntrimmableError` with the reason (on the FDM of ``system``, with
        the autopilot system off, when given).
        """
        fdm = self.fdm if system is None else self._system_fdm(system)
        tp = self._trim_on(fdm, v_mps)
        if isinstance(tp, str):  # some models' trims depend on the state left by the last run: retry afresh
            fdm = load_fdm(self.name, self.xml_dir, PHYSICS_HZ, system)
            if system is None:
                self.fdm = fdm
            else:
                self._system_fdms[system] = fdm
            tp = self._trim_on(fdm, v_mps)
        if isinstance(tp, str):
            raise UntrimmableError(f"{self.name} does not trim at {v_mps:g} m/s: {tp}")
        return tp

    def info(self) -> dict[str, float]:
        """Weight [N], wing area [m^2] and air density [kg/m^3] at the bench altitude (after a trim)."""
        fdm = self.fdm
        return {"weight_n": fdm["inertia/weight-lbs"] * jp.LBF_TO_N,
                "wing_area_m2": fdm["metrics/Sw-sqft"] * 0.09290304,
                "rho_kgpm3": fdm["atmosphere/rho-slugs_ft3"] * 515.378818}

    # ---- runs ------------------------------------------------------------------------------------------
    def _row(self, fdm: jsbsim.FGFDMExec | None = None) -> list[float]:
        f = self.fdm if fdm is None else fdm
        vn, ve, vd = (f[p] * s for p, s in (jp.V_NORTH, jp.V_EAST, jp.V_DOWN))
        vg = math.sqrt(vn * vn + ve * ve + vd * vd)
        return [f.get_sim_time(), f[jp.VT[0]] * jp.VT[1], vg, math.asin(max(-1.0, min(1.0, -vd / max(vg, 1e-6)))),
                f[jp.PHI[0]], f[jp.THETA[0]], f[jp.P[0]], f[jp.Q[0]], f[jp.R[0]], f[jp.NZ[0]], f[jp.BETA[0]],
                f[jp.ALPHA[0]], f[jp.H_SL[0]], f[jp.ELEVATOR_CMD], f[jp.AILERON_CMD], f[jp.RUDDER_CMD],
                f[jp.THROTTLE_CMD], math.atan2(ve, vn)]

    def _fault(self, row: list[float], alpha_max_rad: float, v_min_mps: float) -> str | None:
        if not all(math.isfinite(x) for x in row):
            return "diverged (non-finite state)"
        if row[ALPHA] > alpha_max_rad:
            return f"stall: alpha {math.degrees(row[ALPHA]):.1f} deg"
        if row[VT] < v_min_mps:
            return f"stall: airspeed {row[VT]:.1f} m/s"
        if row[H] < 10.0:
            return "ground"
        return None

    def open_loop(self, v_mps: float, duration_s: float, deltas: dict[str, float],
                  alpha_max_rad: float = math.radians(25.0)) -> Trace:
        """Trim at v_mps, then hold the trim controls plus ``deltas`` (property -> added command) for duration_s."""
        self.trimmed(v_mps)
        fdm = self.fdm
        base = {k: fdm[k] for k in deltas}
        rows = [self._row()]
        for k, d in deltas.items():
            lo = 0.0 if k in (jp.THROTTLE_CMD, jp.SPEEDBRAKE_CMD) else -1.0
            fdm[k] = min(1.0, max(lo, base[k] + d))
        fault = None
        for i in range(round(duration_s * PHYSICS_HZ)):
            fdm.run()
            if (i + 1) % _EVERY == 0:
                rows.append(self._row())
                fault = self._fault(rows[-1], alpha_max_rad, 0.5 * v_mps)
                if fault:
                    break
        return Trace(np.array(rows), fault)

    def _system_fdm(self, system: Path) -> jsbsim.FGFDMExec:
        if system not in self._system_fdms:
            self._system_fdms[system] = load_fdm(self.name, self.xml_dir, PHYSICS_HZ, system)
        return self._system_fdms[system]

    def closed_loop(self, params: AutopilotParams, v_mps: float, duration_s: float,
                    command: Callable[[float, list[float]], tuple[float, float, float]]) -> Trace:
        """Trim at v_mps and fly ``command(t, row) -> (a_x, a_y up, a_z right)`` [m/s^2] with the autopilot.

        ``t`` is the time since the trim, ``row`` the last recorded row (Trace columns); the command is held
        between records (as the guidance holds it between its steps), the autopilot updates every
        ``autopilot_every`` physics ticks. Stops early on a stall fault (the configuration's alpha and airspeed
        limits), divergence or the ground.
        """
        system = None
        if self.autopilot == "system":
            system = write_system_file(aps.system_xml(params, G_MPS2, dt_s=self.autopilot_every / PHYSICS_HZ,
                                                      execrate=self.autopilot_every,
                                                      outer_execrate=self.outer_every))
            self._system_fdm(system)[aps.ENABLE] = 0.0  # JSBSim's trim must not see the autopilot
        tp = self.trimmed(v_mps, system)
        fdm = self.fdm if system is None else self._system_fdms[system]
        ap = FleetAutopilot(params, 1, G_MPS2)
        one = np.ones(1)
        ap.reset(TrimFeedforward(elevator=one * tp.elevator_cmd, aileron=one * tp.aileron, rudder=one * tp.rudder,
                                 throttle=one * tp.throttle, a_x_mps2=one * 0.0), one * v_mps, one * v_mps)
        every, outer_every = self.autopilot_every, self.outer_every
        if system is not None:  # the system starts where the reference would: same constants, same state
            seed = ap.loop_seed()
            for name, value in zip((*aps.BASE_PROPS, *aps.STATE_PROPS), (*seed.base[0], *seed.state[0]),
                                   strict=True):
                fdm[name] = value
            if outer_every > 1:  # the generated clock: the first updates on the first tick
                fdm[aps.PHASE] = outer_every - 1.0
                fdm[aps.OUTER_DUE] = 0.0
            fdm[aps.ENABLE] = 1.0
        row = self._row(fdm)
        rows = [row]
        fault = None
        dt = every / PHYSICS_HZ
        t0 = row[T]
        cmd = [0.0, 0.0, 0.0]
        for i in range(round(duration_s * PHYSICS_HZ)):
            if i % _EVERY == 0:
                cmd = list(command(row[T] - t0, row))
                if system is not None:
                    fdm[aps.AX_CMD], fdm[aps.AY_CMD], fdm[aps.AZ_CMD] = cmd
            if system is None and i % every == 0:
                r = row if i % _EVERY == 0 else self._row(fdm)
                meas = [r[VT], r[VG], r[GAMMA], r[PHI], r[THETA], r[P], r[Q], r[R], r[NZ], r[BETA]]
                if i % outer_every == 0:
                    ap.outer_rows([cmd], [meas], outer_every / PHYSICS_HZ)
                (c,) = ap.inner_rows([meas], dt)
                for name, value in zip(jp.CONTROL_PROPS, c, strict=True):
                    fdm[name] = value
            fdm.run()
            if (i + 1) % _EVERY == 0:
                row = self._row(fdm)
                rows.append(row)
                fault = self._fault(row, params.alpha_fault_rad, params.speed_fault_mps)
                if fault:
                    break
        if system is not None:
            fdm[aps.ENABLE] = 0.0
        return Trace(np.array(rows), fault)
