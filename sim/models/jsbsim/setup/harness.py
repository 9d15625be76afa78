"""One JSBSim aircraft on the bench: trim at a speed, open-loop control steps, closed-loop autopilot runs.

The set-up's only contact with JSBSim. Every run starts from a fresh level trim, records at the autopilot rate
and returns a :class:`Trace` (SI units, ground-relative velocities; no wind on the bench).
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
from sim.models.jsbsim import props as jp
from sim.models.jsbsim.loading import find_xml_dir, load_fdm, quiet_stdout, start_engines
from sim.state import FloatArray

PHYSICS_HZ = 120.0
AUTOPILOT_HZ = 30.0
_EVERY = round(PHYSICS_HZ / AUTOPILOT_HZ)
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
    """A recorded run: ``data`` (n, 18) at the autopilot rate, columns T, VT, ... CHI of this module."""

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


class Bench:
    """One loaded aircraft; every method starts from a fresh level trim at the asked speed and altitude."""

    def __init__(self, name: str, aircraft_dirs: Sequence[str | Path] | None = None, alt_m: float = 500.0) -> None:
        self.name = name
        self.alt_m = float(alt_m)
        self.xml_dir = find_xml_dir(name, aircraft_dirs)
        self.fdm: jsbsim.FGFDMExec = load_fdm(name, self.xml_dir, PHYSICS_HZ)
        self.has_speedbrake = self.fdm.get_property_manager().hasNode(_SPEEDBRAKE_POS)
        self.n_engines = int(self.fdm.get_propulsion().get_num_engines())

    # ---- trim ------------------------------------------------------------------------------------------
    def trim(self, v_mps: float) -> TrimPoint | str:
        """Level trim at airspeed v_mps; the converged point, or a one-phrase reason it failed."""
        fdm = self.fdm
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

    def trimmed(self, v_mps: float) -> TrimPoint:
        """:meth:`trim` that raises :class:`UntrimmableError` with the reason."""
        tp = self.trim(v_mps)
        if isinstance(tp, str):  # some models' trims depend on the state left by the last run: retry afresh
            self.fdm = load_fdm(self.name, self.xml_dir, PHYSICS_HZ)
            tp = self.trim(v_mps)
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
    def _row(self) -> list[float]:
        f = self.fdm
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

    def closed_loop(self, params: AutopilotParams, v_mps: float, duration_s: float,
                    command: Callable[[float, list[float]], tuple[float, float, float]]) -> Trace:
        """Trim at v_mps and fly ``command(t, row) -> (a_x, a_y up, a_z right)`` [m/s^2] with the autopilot.

        ``t`` is the time since the trim, ``row`` the last recorded row (Trace columns). Stops early on a stall
        fault (the configuration's alpha and airspeed limits), divergence or the ground.
        """
        tp = self.trimmed(v_mps)
        fdm = self.fdm
        ap = FleetAutopilot(params, 1, G_MPS2)
        one = np.ones(1)
        ap.reset(TrimFeedforward(elevator=one * tp.elevator_cmd, aileron=one * tp.aileron, rudder=one * tp.rudder,
                                 throttle=one * tp.throttle, a_x_mps2=one * 0.0), one * v_mps, one * v_mps)
        row = self._row()
        rows = [row]
        fault = None
        dt = 1.0 / AUTOPILOT_HZ
        t0 = row[T]
        for _ in range(round(duration_s * AUTOPILOT_HZ)):
            t = row[T]
            meas = [row[VT], row[VG], row[GAMMA], row[PHI], row[THETA], row[P], row[Q], row[R], row[NZ], row[BETA]]
            (c,) = ap.step_rows([command(t - t0, row)], [meas], dt)
            for name, value in zip(jp.CONTROL_PROPS, c, strict=True):
                fdm[name] = value
            for _k in range(_EVERY):
                fdm.run()
            row = self._row()
            rows.append(row)
            fault = self._fault(row, params.alpha_fault_rad, params.speed_fault_mps)
            if fault:
                break
        return Trace(np.array(rows), fault)
