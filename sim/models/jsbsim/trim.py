"""Trimming JSBSim aircraft in level (or climbing) flight, with a reason when it fails."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import jsbsim

from guidance.autopilot import AutopilotParams
from sim.models.jsbsim import props as jp
from sim.models.jsbsim.loading import find_xml_dir, load_fdm, quiet_stdout, start_engines


class TrimError(ValueError):
    """An aircraft cannot be trimmed at its initial state (names speed, altitude and the likely cause)."""


def trim_level(fdm: jsbsim.FGFDMExec, p: AutopilotParams, where: str, v_air: float, gamma_rad: float) -> None:
    """Run JSBSim's full trim at the initial conditions already set; raise :class:`TrimError` saying why it failed."""
    try:
        with quiet_stdout():
            fdm[jp.DO_SIMPLE_TRIM] = jp.TRIM_FULL
    except jsbsim.TrimFailureError:
        thr = fdm[jp.THROTTLE_CMD]
        if v_air > p.speed_max_mps or thr > 0.95:
            cause = (f"likely too fast: the thrust cannot hold this speed (the autopilot's speed range is "
                     f"{p.speed_min_mps:.0f}-{p.speed_max_mps:.0f} m/s)")
        elif v_air < p.speed_min_mps:
            cause = (f"likely below the stall/minimum speed (speed range {p.speed_min_mps:.0f}-"
                     f"{p.speed_max_mps:.0f} m/s)")
        elif abs(gamma_rad) > math.radians(5.0):
            cause = "likely the climb/descent angle is more than the thrust or drag can hold"
        else:
            cause = "likely the engine did not start or the model is not trimmable (check its XML)"
        raise TrimError(f"JSBSim trim failed for {where}: {cause}") from None
    alpha = fdm[jp.ALPHA[0]]
    if not abs(alpha) < p.alpha_fault_rad:
        raise TrimError(f"JSBSim trim for {where} ended at alpha {math.degrees(alpha):.1f} deg beyond the "
                        f"stall limit {math.degrees(p.alpha_fault_rad):.1f} deg: likely below the stall speed")


@dataclass(frozen=True, slots=True)
class TrimRow:
    """One level-flight trim point: the data behind ``[trim]`` in autopilot.toml (controls normalised)."""

    speed_mps: float
    ok: bool  #: JSBSim's trim converged
    alpha_deg: float
    throttle: float
    elevator: float  #: total pitch command: pitch trim + elevator command
    aileron: float
    rudder: float


def trim_sweep(
    aircraft: str, speeds_mps: Sequence[float], *, alt_m: float = 500.0,
    aircraft_dirs: Sequence[str | Path] | None = None,
) -> list[TrimRow]:
    """Trim an aircraft in level flight at each airspeed; the data behind ``[trim]`` in autopilot.toml.

    Returns one :class:`TrimRow` per speed (failed trims included, ``ok`` false). Needs only the JSBSim XML,
    so it also serves a new aircraft before its autopilot.toml exists.
    """
    fdm = load_fdm(aircraft, find_xml_dir(aircraft, aircraft_dirs), 120.0)
    rows = []
    for v in speeds_mps:
        fdm[jp.IC_H_SL_FT] = jp.ft_from_m(alt_m)
        fdm[jp.IC_VT_FPS] = jp.fps_from_mps(float(v))
        fdm[jp.IC_GAMMA_DEG] = 0.0
        for name in (*jp.CONTROL_PROPS, jp.PITCH_TRIM_CMD):
            fdm[name] = 0.0
        fdm.run_ic()
        start_engines(fdm)
        try:
            with quiet_stdout():
                fdm[jp.DO_SIMPLE_TRIM] = jp.TRIM_FULL
            ok = True
        except jsbsim.TrimFailureError:
            ok = False
        rows.append(TrimRow(speed_mps=float(v), ok=ok, alpha_deg=math.degrees(fdm[jp.ALPHA[0]]),
                            throttle=fdm[jp.THROTTLE_CMD], elevator=fdm[jp.PITCH_TRIM_CMD] + fdm[jp.ELEVATOR_CMD],
                            aileron=fdm[jp.AILERON_CMD], rudder=fdm[jp.RUDDER_CMD]))
    return rows
