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


#: Where the autopilot's loops run: "system" (generated JSBSim system, C++, inside each FDM) or "python"
#: (guidance.autopilot.FleetAutopilot, the reference).
JsbsimAutopilot = Literal["system", "python"]
JSBSIM_AUTOPILOT: JsbsimAutopilot = "system"
#: The values ``jsbsim.autopilot`` accepts.
JSBSIM_AUTOPILOT_KINDS: tuple[str, ...] = get_args(JsbsimAutopilot)
