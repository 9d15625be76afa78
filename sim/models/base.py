"""The two narrow interfaces of the run loop: a vehicle model and a setpoint sink.

The scenario runner only talks to these, so the point-mass model and the JSBSim 6-DOF fleet (plus autopilot),
and the simulated autopilot and the MAVLink adapter, swap without touching it.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from sim.state import FloatArray, SetpointFrame, Telemetry


class VehicleModel(Protocol):
    """Advances n_uav aircraft under trajectory-frame specific-force commands (zero-order hold)."""

    #: "point-mass" or "jsbsim"; written to summary.json as ``model``.
    name: str

    @property
    def n_uav(self) -> int:
        """Number of aircraft (row 0 is the leader)."""
        ...

    def reset(self, x0: FloatArray, u0_mps2: FloatArray, *, rng: np.random.Generator) -> FloatArray:
        """Place every UAV at x0 (n_uav, 6) flying steadily under u0 (n_uav, 3); return the actual state.

        A 6-DOF model trims each aircraft here; the returned state is what the aircraft really has.
        """
        ...

    def step(self, u_cmd_mps2: FloatArray, dt_s: float) -> FloatArray:
        """Hold u_cmd (n_uav, 3) for dt_s seconds and return the new state (n_uav, 6).

        Raises :class:`sim.state.VehicleFault` when an aircraft leaves its valid envelope.
        """
        ...

    def telemetry(self) -> Telemetry | None:
        """Extra channels over the last step (surfaces, alpha, beta, achieved accelerations), after reset the start's
        (a model that knows them), or None.
        """
        ...

    def close(self) -> None:
        """Release resources (JSBSim instances, files)."""
        ...


class SetpointSink(Protocol):
    """Receives every guidance step's setpoints: the simulator and the MAVLink adapter are two sinks."""

    def send(self, frame: SetpointFrame) -> None:
        """Consume the setpoints of one guidance step."""
        ...

    def close(self) -> None:
        """Flush and release; called once when the run ends, normally or not."""
        ...
