"""The follower's side of the link: the last leader message, extrapolated to now, its age, timeout and fallback.

A leader message is one row of :data:`LEADER_FIELDS`: position, speed, flight-path and heading angles (its own
estimate), their rates and the speed rate (from its saturated acceleration command). Extrapolation to the
receiver's time: ``hold`` uses the message as it is; ``dead_reckoning`` moves it on with its velocity and
acceleration (angles and speed with their rates). When the newest message is older than ``timeout_s`` the
follower is on its fallback: ``hold_offset`` keeps its last commanded slot on the leader extrapolated in a
straight line from the last message (rates taken as zero); ``hold_heading_altitude`` leaves the formation and
flies its own heading and altitude at its speed (:func:`hold_heading_altitude_command`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from sim.state import THETA, FloatArray, V, Y

Extrapolation = Literal["hold", "dead_reckoning"]
Fallback = Literal["hold_offset", "hold_heading_altitude"]
#: columns of a leader message
LEADER_FIELDS = ("x_m", "y_m", "z_m", "V_mps", "theta_rad", "psi_rad", "theta_dot_rps", "psi_dot_rps", "V_dot_mps2")
PX, PY, PZ, MV, MTH, MPS, MTHD, MPSD, MVD = range(9)
N_FIELDS = len(LEADER_FIELDS)


@dataclass(frozen=True, slots=True)
class BufferConfig:
    """How followers use the leader messages: extrapolation, timeout [s] and fallback."""

    extrapolation: Extrapolation = "dead_reckoning"
    timeout_s: float = 1.0
    fallback: Fallback = "hold_offset"

    def __post_init__(self) -> None:
        if not (math.isfinite(self.timeout_s) and self.timeout_s > 0):
            raise ValueError(f"BufferConfig.timeout_s = {self.timeout_s} must be finite and > 0")


@dataclass(frozen=True, slots=True)
class LeaderView:
    """What each of nf followers believes of the leader now: arrays (nf,) or (nf, 3), angles in rad."""

    p_m: FloatArray
    v_mps: FloatArray
    theta_rad: FloatArray
    psi_rad: FloatArray
    theta_dot_rps: FloatArray
    psi_dot_rps: FloatArray
    age_s: FloatArray
    on_fallback: np.ndarray


def extrapolate(msg: FloatArray, age_s: FloatArray, mode: Extrapolation, straight: np.ndarray) -> LeaderView:
    """Leader messages (nf, N_FIELDS) moved on by ``age_s`` (nf,); ``straight`` (nf,) rows fly straight and level-rate.

    Dead reckoning: p + v tau + a tau^2 / 2 with the inertial velocity and acceleration of the message's
    V, theta, psi and their rates; V, theta, psi advanced with their rates. ``straight`` rows (on fallback) use
    p + v tau with the angles held and zero rates, whatever ``mode`` is.
    """
    v, th, ps = msg[:, MV], msg[:, MTH], msg[:, MPS]
    thd, psd, vd = msg[:, MTHD], msg[:, MPSD], msg[:, MVD]
    p = msg[:, :3]
    if mode == "hold" and not straight.any():
        return LeaderView(p, v, th, ps, thd, psd, age_s, straight)
    ct, st, cp, sp = np.cos(th), np.sin(th), np.cos(ps), np.sin(ps)
    vel = np.empty((msg.shape[0], 3))
    vel[:, 0] = v * ct * cp
    vel[:, 1] = v * st
    vel[:, 2] = -v * ct * sp
    tau = age_s[:, None]
    if mode == "dead_reckoning":
        # d/dt of the velocity vector: V_dot along it, V theta_dot along the normal, -V cos(theta) psi_dot lateral
        acc = np.empty_like(vel)
        a_n, a_l = v * thd, -v * ct * psd
        acc[:, 0] = vd * ct * cp - a_n * st * cp + a_l * sp
        acc[:, 1] = vd * st + a_n * ct
        acc[:, 2] = -vd * ct * sp + a_n * st * sp + a_l * cp
        p_dr = p + vel * tau + 0.5 * acc * (tau * tau)
        t1 = age_s
        v_dr, th_dr, ps_dr = v + vd * t1, th + thd * t1, ps + psd * t1
    else:
        p_dr, v_dr, th_dr, ps_dr = p, v, th, ps
    if straight.any():
        s3 = straight[:, None]
        p_dr = np.where(s3, p + vel * tau, p_dr)
        v_dr, th_dr, ps_dr = np.where(straight, v, v_dr), np.where(straight, th, th_dr), np.where(straight, ps, ps_dr)
        thd, psd = np.where(straight, 0.0, thd), np.where(straight, 0.0, psd)
    return LeaderView(p_dr, v_dr, th_dr, ps_dr, thd, psd, age_s, straight)


def extrapolate_one(
    msg: list[float], age_s: float, mode: Extrapolation, straight: bool
) -> tuple[list[float], float, float, float, float, float]:
    """:func:`extrapolate` of one message in floats (the guidance loop's fast path when every follower holds it).

    Returns (p_m [x, y, z], V, theta, psi, theta_dot, psi_dot).
    """
    px, py, pz, v, th, ps, thd, psd, vd = msg
    if mode == "hold" and not straight:
        return [px, py, pz], v, th, ps, thd, psd
    ct, st, cp, sp = math.cos(th), math.sin(th), math.cos(ps), math.sin(ps)
    vx, vy, vz = v * ct * cp, v * st, -v * ct * sp
    tau = age_s
    if straight:
        return [px + vx * tau, py + vy * tau, pz + vz * tau], v, th, ps, 0.0, 0.0
    a_n, a_l = v * thd, -v * ct * psd
    ax = vd * ct * cp - a_n * st * cp + a_l * sp
    ay = vd * st + a_n * ct
    az = -vd * ct * sp + a_n * st * sp + a_l * cp
    h = 0.5 * tau * tau
    p = [px + vx * tau + ax * h, py + vy * tau + ay * h, pz + vz * tau + az * h]
    return p, v + vd * tau, th + thd * tau, ps + psd * tau, thd, psd


def hold_heading_altitude_command(
    x_est: FloatArray, hold_alt_m: FloatArray, hold_v_mps: FloatArray, g_mps2: float
) -> FloatArray:
    """Specific-force commands (nf, 3), trajectory frame, that fly each UAV level at its held altitude and speed.

    Heading is held by a zero lateral command (psi_dot = 0); altitude by a flight-path demand of
    0.05 rad per 10 m of altitude error (at most 0.1 rad), tracked at 1 1/s; speed at 0.2 1/s.
    """
    v, th = x_est[:, V], x_est[:, THETA]
    th_cmd = np.clip(0.005 * (hold_alt_m - x_est[:, Y]), -0.1, 0.1)
    u = np.empty((x_est.shape[0], 3))
    u[:, 0] = g_mps2 * np.sin(th) + 0.2 * (hold_v_mps - v)
    u[:, 1] = g_mps2 * np.cos(th) + v * 1.0 * (th_cmd - th)
    u[:, 2] = 0.0
    return u


__all__ = [
    "LEADER_FIELDS",
    "N_FIELDS",
    "BufferConfig",
    "LeaderView",
    "extrapolate",
    "extrapolate_one",
    "hold_heading_altitude_command",
]
