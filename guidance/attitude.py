"""Lift-vector inversion: trajectory-frame specific force -> bank angle and load factor.

Shared by the JSBSim autopilot layer and the MAVLink attitude profiles so both turn the same
(a_x, a_y, a_z) into the same attitude demand.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from guidance.constants import G_MPS2

FloatArray = npt.NDArray[np.float64]


def bank_and_load_factor(
    u_mps2: FloatArray, g_mps2: float = G_MPS2, min_lift_up_mps2: float = 0.5
) -> tuple[FloatArray, FloatArray]:
    """Bank angle and load factor that point the lift along the commanded normal force.

    Parameters
    ----------
    u_mps2 : (n, 3) specific force in each UAV's trajectory frame [m/s^2]: a_x along the velocity,
        a_y normal in the vertical plane (up; g in level flight), a_z lateral (right). Gravity is not removed.
    g_mps2 : gravity [m/s^2].
    min_lift_up_mps2 : the vertical lift component is kept at least this, so the demand never rolls inverted.

    Returns
    -------
    phi_rad : (n,) bank angle, positive right wing down (a positive a_z turns right).
    n_load : (n,) load factor |(a_y, a_z)| / g along the lift vector.
    """
    u = np.asarray(u_mps2, dtype=float)
    l_v = np.maximum(u[..., 1], min_lift_up_mps2)
    l_h = u[..., 2]
    return np.arctan2(l_h, l_v), np.hypot(l_v, l_h) / g_mps2
