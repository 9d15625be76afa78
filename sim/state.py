"""Typed records passed between blocks: fleet state layout, telemetry, setpoint frames, outcomes."""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]

#: Column indices of the fleet state ``x`` of shape (n_uav, 6), paper inertial frame (reconstruction R2-R3):
#: position x_m, y_m (up), z_m (right), speed V_mps, flight-path angle theta_rad, heading psi_rad (positive left).
X, Y, Z, V, THETA, PSI = range(6)
STATE_COLUMNS = ("x_m", "y_m", "z_m", "V_mps", "theta_rad", "psi_rad")
N_STATE = 6


class Outcome(Enum):
    """How a run ended. Physical failures are outcomes, not exceptions."""

    COMPLETED = "completed"
    TERRAIN_STRIKE = "terrain_strike"
    COLLISION = "collision"
    DIVERGED = "diverged"
    STALL = "stall"
    GROUND_CONTACT = "ground_contact"


@dataclass(frozen=True, slots=True)
class Telemetry:
    """Extra per-UAV channels a higher-fidelity model reports after a step (all optional).

    Each field is an array of shape (n_uav,) or, for accelerations, (n_uav, 3) in each UAV's
    trajectory frame [m/s^2] (a_x along velocity, a_y up-normal, a_z right), same convention as commands.
    """

    accel_achieved_mps2: FloatArray | None = None
    phi_rad: FloatArray | None = None
    alpha_rad: FloatArray | None = None
    beta_rad: FloatArray | None = None
    elevator_norm: FloatArray | None = None
    aileron_norm: FloatArray | None = None
    rudder_norm: FloatArray | None = None
    throttle_norm: FloatArray | None = None
    speedbrake_norm: FloatArray | None = None


@dataclass(frozen=True, slots=True)
class SetpointFrame:
    """What guidance asks of every UAV at one guidance step; the payload of a :class:`sim.models.base.SetpointSink`.

    Attributes
    ----------
    t_s : simulation time [s].
    x : (n_uav, 6) current state, columns as :data:`STATE_COLUMNS` (paper frame).
    u_cmd_mps2 : (n_uav, 3) saturated specific-force command in each UAV's trajectory frame
        [a_x tangential, a_y normal-up, a_z lateral-right], gravity not removed (level flight: (0, g, 0)).
    p_des_m : (n_uav, 3) desired position in the paper frame (leader: its reference; follower: leader + slot).
    v_des_mps : (n_uav, 3) desired inertial velocity in the paper frame.
    """

    t_s: float
    x: FloatArray
    u_cmd_mps2: FloatArray
    p_des_m: FloatArray
    v_des_mps: FloatArray


class VehicleFault(RuntimeError):
    """Raised by a vehicle model when an aircraft leaves its valid envelope (stall, ground contact, NaN).

    The runner turns it into an :class:`Outcome`; it never escapes to the user as a traceback.
    """

    def __init__(self, outcome: Outcome, uav: int, message: str) -> None:
        super().__init__(message)
        self.outcome = outcome
        self.uav = uav
