"""Defaults of the vehicle models, written once and importable without loading JSBSim.

The JSBSim fleet's constructor and the scenario schema's ``[jsbsim]`` table both take these defaults from here.
"""

import math
from typing import Literal, get_args

#: JSBSim aircraft flown unless a scenario names another (``aircraft/formflight_uav``).
JSBSIM_AIRCRAFT = "formflight_uav"
#: JSBSim integration rate [Hz].
JSBSIM_PHYSICS_HZ = 120.0
#: Autopilot inner-loop rate [Hz] (attitude and rate loops): the rate every built-in scenario flies, the physics
#: rate (every JSBSim step; 30 Hz, one update per 4 steps, was the default with the Python autopilot before the
#: system); the outer loops run at :data:`OUTER_HZ`.
AUTOPILOT_HZ = 120.0
#: Nominal rate of the autopilot's outer loops [Hz] (gain schedule, lift-vector inversion and load-factor
#: shaping, speed channel), unless ``jsbsim.outer_hz`` sets it: see :func:`default_outer_hz` (30 Hz at 120 Hz).
OUTER_HZ = 30.0


def default_outer_hz(autopilot_hz: float) -> float:
    """The outer loops' rate when none is set: the fastest at or below :data:`OUTER_HZ` that is a whole number of
    inner updates (autopilot_hz itself when that is slower): 120 -> 30, 100 -> 25, 40 -> 20, 30 -> 30 Hz.
    """
    n = max(1, math.ceil(autopilot_hz / OUTER_HZ - 1e-9))
    return autopilot_hz / n


def whole_ratio(hz: float, rate_hz: float) -> int:
    """hz / rate_hz when it is a whole number >= 1 (relative tolerance 1e-6), else 0: the steps of ``hz`` per step
    of ``rate_hz`` (physics ticks per inner update, inner updates per outer update).
    """
    r = hz / rate_hz if rate_hz > 0 and math.isfinite(rate_hz) and math.isfinite(hz) else 0.0
    return round(r) if r >= 1.0 - 1e-9 and abs(r - round(r)) <= 1e-6 * r else 0


def nearest_rates(hz: float, want_hz: float, k: int) -> list[float]:
    """The k rates that divide ``hz`` (hz / m, m = 1..24) closest to ``want_hz``, fastest first (for error fixes)."""
    near = sorted((hz / m for m in range(1, 25)), key=lambda a: abs(a - want_hz))[:k]
    return sorted(near, reverse=True)


#: Where the autopilot's loops run: "system" (generated JSBSim system, C++, inside each FDM) or "python"
#: (guidance.autopilot.FleetAutopilot, the reference).
JsbsimAutopilot = Literal["system", "python"]
JSBSIM_AUTOPILOT: JsbsimAutopilot = "system"
#: The values ``jsbsim.autopilot`` accepts.
JSBSIM_AUTOPILOT_KINDS: tuple[str, ...] = get_args(JsbsimAutopilot)
