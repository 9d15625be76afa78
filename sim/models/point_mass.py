"""The paper's point-mass model of every UAV (reconstruction 1.1, R2-R3), vectorised over the fleet."""

from __future__ import annotations

import numpy as np

from guidance.constants import G_MPS2
from sim.models.integrate import rk4_step
from sim.state import PSI, THETA, FloatArray, Telemetry, V


def point_mass_rhs(x: FloatArray, u: FloatArray, g_mps2: float) -> FloatArray:
    """dx/dt for all UAVs (R2-R3). Pure: no state, no RNG, no I/O.

    Parameters
    ----------
    x : (n, 6) [x_m, y_m, z_m, V_mps, theta_rad, psi_rad], paper frame (psi positive left).
    u : (n, 3) specific force [a_x, a_y, a_z] in each UAV's trajectory frame [m/s^2].
    g_mps2 : gravity.
    """
    v, th, ps = x[:, V], x[:, THETA], x[:, PSI]
    ct, st = np.cos(th), np.sin(th)
    dx = np.empty_like(x)
    vct = v * ct
    dx[:, 0] = vct * np.cos(ps)
    dx[:, 1] = v * st
    dx[:, 2] = -vct * np.sin(ps)
    dx[:, 3] = u[:, 0] - g_mps2 * st
    dx[:, 4] = (u[:, 1] - g_mps2 * ct) / v
    dx[:, 5] = -u[:, 2] / vct
    return dx


def angle_rates(x: FloatArray, u: FloatArray, g_mps2: float) -> tuple[FloatArray, FloatArray]:
    """(theta_dot, psi_dot) [rad/s] produced by u (R3); used for what the leader broadcasts."""
    v, th = x[:, V], x[:, THETA]
    return (u[:, 1] - g_mps2 * np.cos(th)) / v, -u[:, 2] / (v * np.cos(th))


class PointMassModel:
    """VehicleModel of n point masses integrated with RK4 under zero-order-held commands."""

    name = "point-mass"

    def __init__(self, n_uav: int, g_mps2: float = G_MPS2) -> None:
        self._n = n_uav
        self.g_mps2 = g_mps2
        self.x: FloatArray = np.zeros((n_uav, 6))

    @property
    def n_uav(self) -> int:
        """Number of aircraft."""
        return self._n

    def reset(self, x0: FloatArray, u0_mps2: FloatArray, *, rng: np.random.Generator) -> FloatArray:
        """Start exactly at x0; a point mass needs no trim."""
        self.x = np.array(x0, dtype=float)
        return self.x.copy()

    def step(self, u_cmd_mps2: FloatArray, dt_s: float) -> FloatArray:
        """One RK4 step of :func:`point_mass_rhs`."""
        self.x = rk4_step(point_mass_rhs, self.x, u_cmd_mps2, dt_s, self.g_mps2)
        return self.x

    def telemetry(self) -> Telemetry | None:
        """A point mass has no surfaces or attitude."""
        return None

    def close(self) -> None:
        """Nothing to release."""
