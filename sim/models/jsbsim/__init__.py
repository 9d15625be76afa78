"""JSBSim 6-DOF fleet: the only package that imports ``jsbsim``.

``props`` names every JSBSim property and its imperial unit, ``loading`` finds and loads aircraft, ``trim``
trims them, ``fleet`` flies N of them in lockstep behind the :class:`~sim.models.base.VehicleModel` protocol.
"""

from sim.models.jsbsim.fleet import TURBULENCE_KINDS, JsbsimFleetModel
from sim.models.jsbsim.loading import AUTOPILOT_FILE, ModelLoadError, available_aircraft, resolve_aircraft
from sim.models.jsbsim.trim import TrimError, TrimRow, trim_sweep

__all__ = [
    "AUTOPILOT_FILE",
    "TURBULENCE_KINDS",
    "JsbsimFleetModel",
    "ModelLoadError",
    "TrimError",
    "TrimRow",
    "available_aircraft",
    "resolve_aircraft",
    "trim_sweep",
]
