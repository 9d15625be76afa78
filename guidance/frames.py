"""The paper's frames: inertial A-xyz (x forward/north, y up, z right/east) and each vehicle's trajectory frame.

The trajectory (velocity) frame has x along the velocity, y up in the vertical plane, z to the right; theta is the
flight-path angle (nose up positive), psi the heading, positive to the LEFT (reconstruction section 0, R1-R2).
NED, geodetic and imperial conversions live in :mod:`sim.frames`.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]


def trajectory_rotation(theta_rad: FloatArray | float, psi_rad: FloatArray | float) -> FloatArray:
    """Rotation inertial -> trajectory frame, C(theta, psi) = R_z(theta) R_y(psi) (reconstruction R1).

    Rows are the trajectory axes (x along velocity, y up-normal, z right) in inertial components.
    Scalars give (3, 3); arrays of shape (n,) give (n, 3, 3).
    """
    if isinstance(theta_rad, float | int) and isinstance(psi_rad, float | int):
        ct, st, cp, sp = math.cos(theta_rad), math.sin(theta_rad), math.cos(psi_rad), math.sin(psi_rad)
        return np.array([[ct * cp, st, -ct * sp], [-st * cp, ct, st * sp], [sp, 0.0, cp]])
    th = np.asarray(theta_rad, dtype=float)
    ps = np.asarray(psi_rad, dtype=float)
    ct, st, cp, sp = np.cos(th), np.sin(th), np.cos(ps), np.sin(ps)
    zero = np.zeros_like(ct)
    c = np.array(
        [
            [ct * cp, st, -ct * sp],
            [-st * cp, ct, st * sp],
            [sp, zero, cp],
        ]
    )
    return np.moveaxis(c, (0, 1), (-2, -1)) if c.ndim > 2 else c


def velocity_paper(v_mps: FloatArray, theta_rad: FloatArray, psi_rad: FloatArray) -> FloatArray:
    """Inertial velocity (..., 3) [m/s] in the paper frame from speed and trajectory angles (R2)."""
    ct = np.cos(theta_rad)
    return np.stack(
        [v_mps * ct * np.cos(psi_rad), v_mps * np.sin(theta_rad), -v_mps * ct * np.sin(psi_rad)], axis=-1
    )
