"""Defaults of the vehicle models, written once and importable without loading JSBSim.

The JSBSim fleet's constructor and the scenario schema's ``[jsbsim]`` table both take these defaults from here.
"""

from typing import Literal, get_args

#: JSBSim aircraft flown unless a scenario names another (``aircraft/formflight_uav``).
JSBSIM_AIRCRAFT = "formflight_uav"
#: JSBSim integration rate [Hz].
JSBSIM_PHYSICS_HZ = 120.0
#: Autopilot update rate [Hz]: the rate every built-in scenario flies, the physics rate (the inner loops every
#: JSBSim step; 30 Hz, one update per 4 steps, was the default with the Python autopilot before the system).
AUTOPILOT_HZ = 120.0
#: Where the autopilot's loops run: "system" (generated JSBSim system, C++, inside each FDM) or "python"
#: (guidance.autopilot.FleetAutopilot, the reference).
JsbsimAutopilot = Literal["system", "python"]
JSBSIM_AUTOPILOT: JsbsimAutopilot = "system"
#: The values ``jsbsim.autopilot`` accepts.
JSBSIM_AUTOPILOT_KINDS: tuple[str, ...] = get_args(JsbsimAutopilot)
