"""Leader reference trajectories and the leader's tracking law (model independent).

A reference gives the desired inertial position, velocity and acceleration at time t; the tracking law turns the
error into a trajectory-frame specific-force command (feedforward + PD), which point-mass and 6-DOF leaders fly alike.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class ReferencePoint:
    """Desired leader state at one instant, paper inertial frame.

    p_m (3,) position [m]; v_mps (3,) velocity [m/s]; a_mps2 (3,) kinematic acceleration [m/s^2] (gravity excluded).
    """

    p_m: FloatArray
    v_mps: FloatArray
    a_mps2: FloatArray


class LeaderReference(Protocol):
    """A leader trajectory parametrised by time."""

    @property
    def duration_s(self) -> float:
        """Time at which the reference ends (the goal); math.inf for an unbounded one."""
        ...

    def sample(self, t_s: float) -> ReferencePoint:
        """Desired state at t_s (held at the end state beyond ``duration_s``)."""
        ...


def sample_reference(ref: LeaderReference, t_s: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Positions, velocities and accelerations (N, 3) of a reference at times t (N,), vectorised when possible."""
    many = getattr(ref, "sample_many", None)
    if many is not None:
        p, v, a = many(t_s)
        return np.asarray(p, dtype=float), np.asarray(v, dtype=float), np.asarray(a, dtype=float)
    pts = [ref.sample(float(t)) for t in t_s]
    return (np.array([q.p_m for q in pts]), np.array([q.v_mps for q in pts]), np.array([q.a_mps2 for q in pts]))


@dataclass(frozen=True, slots=True)
class StraightReference:
    """Constant-velocity straight line from p0_m at speed_mps along (theta_rad, psi_rad) (paper scenario 1)."""

    p0_m: tuple[float, float, float]
    speed_mps: float
    theta_rad: float
    psi_rad: float

    @property
    def duration_s(self) -> float:
        """Unbounded."""
        return math.inf

    def sample(self, t_s: float) -> ReferencePoint:
        """Position p0 + v t, constant velocity, zero acceleration."""
        ct = math.cos(self.theta_rad)
        v = self.speed_mps * np.array(
            [ct * math.cos(self.psi_rad), math.sin(self.theta_rad), -ct * math.sin(self.psi_rad)]
        )
        return ReferencePoint(np.asarray(self.p0_m, dtype=float) + v * t_s, v, np.zeros(3))

    def sample_many(self, t_s: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Vectorised :meth:`sample`: p, v, a of shape (N, 3)."""
        t = np.asarray(t_s, dtype=float)[:, None]
        v = self.sample(0.0).v_mps
        return np.asarray(self.p0_m, dtype=float) + v * t, np.broadcast_to(v, (t.shape[0], 3)).copy(), np.zeros(
            (t.shape[0], 3)
        )


@dataclass(frozen=True, slots=True)
class LeaderTrackingParams:
    """PD gains of the leader's reference tracking (slow compared with the followers' loops)."""

    kp_per_s2: float = 0.04
    kd_per_s: float = 0.4

    def __post_init__(self) -> None:
        if self.kp_per_s2 < 0 or self.kd_per_s < 0:
            raise ValueError("leader tracking gains kp_per_s2 and kd_per_s must be >= 0")


def leader_command(
    ref: ReferencePoint,
    p_m: FloatArray,
    v_mps: FloatArray,
    c_traj: FloatArray,
    params: LeaderTrackingParams,
    g_mps2: float,
) -> FloatArray:
    """Specific-force command (3,) in the leader's trajectory frame that tracks ``ref``.

    a_I = a_ref - kp (p - p_ref) - kd (v - v_ref); u = C (a_I + g y_hat) since the specific force is the
    kinematic acceleration minus gravity (reconstruction 1.1). ``c_traj`` is the leader's C(theta, psi) (R1).
    """
    a_i = ref.a_mps2 - params.kp_per_s2 * (p_m - ref.p_m) - params.kd_per_s * (v_mps - ref.v_mps)
    a_i = a_i + np.array([0.0, g_mps2, 0.0])
    return c_traj @ a_i


def reference_feedforward(
    ref_p: FloatArray, ref_v: FloatArray, ref_a: FloatArray, params: LeaderTrackingParams, g_mps2: float
) -> FloatArray:
    """The state-independent part of :func:`leader_command` for many samples: a_ref + kp p_ref + kd v_ref + g y.

    (N, 3) inputs -> (N, 3); the hot loop then only subtracts kp p + kd v and rotates (:func:`leader_command_floats`).
    """
    out = ref_a + params.kp_per_s2 * ref_p + params.kd_per_s * ref_v
    out[:, 1] += g_mps2
    return out


def leader_command_floats(
    a_ff: list[float], p_m: list[float], theta_rad: float, psi_rad: float, v_mps: float, params: LeaderTrackingParams
) -> tuple[float, float, float]:
    """:func:`leader_command` on plain floats, given the sample's :func:`reference_feedforward` (hot loop).

    The leader's velocity is V times the first row of C(theta, psi) (R1); the result is C a_I.
    """
    ct, st, cp, sp = math.cos(theta_rad), math.sin(theta_rad), math.cos(psi_rad), math.sin(psi_rad)
    kp, kd = params.kp_per_s2, params.kd_per_s
    vx, vy, vz = v_mps * ct * cp, v_mps * st, -v_mps * ct * sp
    a0 = a_ff[0] - kp * p_m[0] - kd * vx
    a1 = a_ff[1] - kp * p_m[1] - kd * vy
    a2 = a_ff[2] - kp * p_m[2] - kd * vz
    return (
        ct * cp * a0 + st * a1 - ct * sp * a2,
        -st * cp * a0 + ct * a1 + st * sp * a2,
        sp * a0 + cp * a2,
    )
