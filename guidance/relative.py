"""Leader-follower relative motion in the leader trajectory frame (reconstruction 1.2-1.3, R4-R10).

X1 = r = C_L (p_f - p_l) and X2 = C_L v_f form the strict-feedback cascade
    dX1/dt = F1 + X2,        F1 = -[V_l, 0, 0] - omega_L x X1        (R8)
    dX2/dt = F2 + G2 u,      F2 = -g [sin theta_l, cos theta_l, 0] - omega_L x X2,  G2 = C_L C_F^T   (R9-R10)
Every function is vectorised over followers (first axis).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class LeaderInfo:
    """What the leader broadcasts to its followers (paper: V, theta, psi and the angle rates).

    p_m (3,) position; v_mps speed; theta_rad, psi_rad angles; theta_dot_rps, psi_dot_rps rates [rad/s].
    """

    p_m: FloatArray
    v_mps: float
    theta_rad: float
    psi_rad: float
    theta_dot_rps: float
    psi_dot_rps: float
    c_l: FloatArray | None = None  # C(theta, psi) when the caller already has it (hot loop)

    def rotation(self) -> FloatArray:
        """C_L: inertial -> leader trajectory frame (R1), shape (3, 3)."""
        if self.c_l is not None:
            return self.c_l
        ct, st = math.cos(self.theta_rad), math.sin(self.theta_rad)
        cp, sp = math.cos(self.psi_rad), math.sin(self.psi_rad)
        return np.array([[ct * cp, st, -ct * sp], [-st * cp, ct, st * sp], [sp, 0.0, cp]])


@dataclass(frozen=True, slots=True)
class RelativeState:
    """Cascade state of nf followers with respect to the leader, leader trajectory axes.

    x1_m, x2_mps, f1_mps, f2_mps2 : (nf, 3); c_l (3, 3), or (nf, 3, 3) with a leader view per follower
    (:func:`relative_state_each`); theta_f_rad, psi_f_rad : (nf,) follower angles.
    """

    x1_m: FloatArray
    x2_mps: FloatArray
    f1_mps: FloatArray
    f2_mps2: FloatArray
    c_l: FloatArray
    theta_f_rad: FloatArray
    psi_f_rad: FloatArray
    trig_f: tuple[FloatArray, FloatArray, FloatArray, FloatArray] | None = None  # cos/sin theta_f, cos/sin psi_f


def relative_state(leader: LeaderInfo, x_f: FloatArray, g_mps2: float) -> RelativeState:
    """Compute X1, X2, F1, F2 (R6-R9) for followers with states x_f (nf, 6) [x, y, z, V, theta, psi]."""
    c_l = leader.rotation()
    st_l, ct_l = math.sin(leader.theta_rad), math.cos(leader.theta_rad)
    w1, w2, w3 = leader.psi_dot_rps * st_l, leader.psi_dot_rps * ct_l, leader.theta_dot_rps
    w_t = np.array([[0.0, w3, -w2], [-w3, 0.0, w1], [w2, -w1, 0.0]])  # skew(omega_L).T, R4
    v, th, ps = x_f[:, 3], x_f[:, 4], x_f[:, 5]
    ct, st, cp, sp = np.cos(th), np.sin(th), np.cos(ps), np.sin(ps)
    vel = np.empty((x_f.shape[0], 3))
    vct = v * ct
    vel[:, 0] = vct * cp
    vel[:, 1] = v * st
    vel[:, 2] = -vct * sp
    x1 = (x_f[:, :3] - leader.p_m) @ c_l.T
    x2 = vel @ c_l.T
    f1 = -(x1 @ w_t)
    f1[:, 0] -= leader.v_mps
    f2 = -(x2 @ w_t)
    f2[:, 0] -= g_mps2 * st_l
    f2[:, 1] -= g_mps2 * ct_l
    return RelativeState(x1, x2, f1, f2, c_l, th, ps, (ct, st, cp, sp))


def relative_state_each(
    p_l_m: FloatArray,
    v_l_mps: FloatArray,
    theta_l_rad: FloatArray,
    psi_l_rad: FloatArray,
    theta_dot_l_rps: FloatArray,
    psi_dot_l_rps: FloatArray,
    x_f: FloatArray,
    g_mps2: float,
) -> RelativeState:
    """:func:`relative_state` with a leader per follower: what each follower believes of the leader.

    Leader arrays are (nf, 3) for the position and (nf,) otherwise; ``x_f`` (nf, 6). The result's ``c_l`` is
    (nf, 3, 3), one leader rotation per follower; with identical rows it equals :func:`relative_state`.
    """
    ct_l, st_l = np.cos(theta_l_rad), np.sin(theta_l_rad)
    cp_l, sp_l = np.cos(psi_l_rad), np.sin(psi_l_rad)
    nf = x_f.shape[0]
    zero = np.zeros(nf)
    ctcp, ctsp = ct_l * cp_l, ct_l * sp_l
    # np.array(list).T is several times faster than np.stack for these few short rows
    c_l = np.array([ctcp, st_l, -ctsp, -st_l * cp_l, ct_l, st_l * sp_l, sp_l, zero, cp_l]).T.reshape(nf, 3, 3)
    w1, w2, w3 = psi_dot_l_rps * st_l, psi_dot_l_rps * ct_l, theta_dot_l_rps  # omega_L, R4
    # -skew(omega_L): -omega_L x r = neg_w @ r
    neg_w = np.array([zero, w3, -w2, -w3, zero, w1, w2, -w1, zero]).T.reshape(nf, 3, 3)
    v, th, ps = x_f[:, 3], x_f[:, 4], x_f[:, 5]
    ct, st, cp, sp = np.cos(th), np.sin(th), np.cos(ps), np.sin(ps)
    vct = v * ct
    # columns: p_f - p_l and the follower's inertial velocity; one batched product gives X1 and X2 (R6-R7)
    dp = x_f[:, :3] - p_l_m
    rv = np.array([dp[:, 0], vct * cp, dp[:, 1], v * st, dp[:, 2], -vct * sp]).T.reshape(nf, 3, 2)
    x12 = c_l @ rv
    f12 = neg_w @ x12  # -omega_L x X1, -omega_L x X2 (R8-R9)
    x1, x2 = x12[:, :, 0], x12[:, :, 1]
    f1, f2 = f12[:, :, 0], f12[:, :, 1]
    f1[:, 0] -= v_l_mps
    f2[:, 0] -= g_mps2 * st_l
    f2[:, 1] -= g_mps2 * ct_l
    return RelativeState(x1, x2, f1, f2, c_l, th, ps, (ct, st, cp, sp))


def follower_force_from_leader_axes(w_l: FloatArray, rel: RelativeState) -> FloatArray:
    """u = G2^T w = C_F (C_L^T w): a specific force given in leader axes, expressed in each follower's frame.

    w_l (nf, 3) -> (nf, 3). Written element-wise (no batched 3x3 products) because it is in the hot loop.
    """
    # rows: C_L^T w, inertial components (one C_L for all, or one per follower)
    q = w_l @ rel.c_l if rel.c_l.ndim == 2 else np.einsum("fi,fij->fj", w_l, rel.c_l)
    if rel.trig_f is not None:
        ct, st, cp, sp = rel.trig_f
    else:
        th, ps = rel.theta_f_rad, rel.psi_f_rad
        ct, st, cp, sp = np.cos(th), np.sin(th), np.cos(ps), np.sin(ps)
    # C_F = R_z(theta) R_y(psi) (R1): rotate about y by psi, then about z by theta
    q0, q1, q2 = q[:, 0], q[:, 1], q[:, 2]
    a = cp * q0 - sp * q2
    u = np.empty_like(q)
    u[:, 0] = ct * a + st * q1
    u[:, 1] = ct * q1 - st * a
    u[:, 2] = sp * q0 + cp * q2
    return u


def g2_matrix(c_l: FloatArray, theta_f_rad: FloatArray, psi_f_rad: FloatArray) -> FloatArray:
    """G2 = C_L C_F^T (R10), shape (nf, 3, 3); a rotation, so G2^-1 = G2^T (used in tests and analysis)."""
    ct, st, cp, sp = np.cos(theta_f_rad), np.sin(theta_f_rad), np.cos(psi_f_rad), np.sin(psi_f_rad)
    z = np.zeros_like(ct)
    c_f = np.moveaxis(
        np.array([[ct * cp, st, -ct * sp], [-st * cp, ct, st * sp], [sp, z, cp]]), (0, 1), (-2, -1)
    )
    return c_l @ np.swapaxes(c_f, -1, -2)
