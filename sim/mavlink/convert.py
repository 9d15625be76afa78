"""Setpoints -> MAVLink field values: every frame and unit conversion of the adapter, once (pure numpy).

Paper frame (x north, y up, z east) -> NED via :func:`sim.frames.ned_from_paper`; local origin -> WGS-84 via
:func:`sim.frames.geodetic_from_ned` and then int32 degE7; attitude as a body-FRD -> NED quaternion in MAVLink
order (w, x, y, z) from ZYX Euler angles; every value clamped to the :class:`~sim.mavlink.config.Envelope`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from guidance.attitude import bank_and_load_factor
from guidance.frames import trajectory_rotation
from sim.frames import (
    GeoOrigin,
    course_from_psi,
    geodetic_from_ned,
    ned_from_paper,
)
from sim.mavlink.config import MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, MavlinkConfig
from sim.results import SimResult
from sim.state import PSI, THETA, FloatArray, SetpointFrame, V

DEG_E7 = 1e7


@dataclass(frozen=True, slots=True)
class SetpointBatch:
    """K consecutive setpoint samples of an n-UAV formation (what gets encoded).

    t_s (K,) [s]; x (K, n, 6) state (paper frame); u_mps2 (K, n, 3) trajectory-frame specific force;
    p_des_m (K, n, 3), v_des_mps (K, n, 3) desired position / inertial velocity (paper frame).
    """

    t_s: FloatArray
    x: FloatArray
    u_mps2: FloatArray
    p_des_m: FloatArray
    v_des_mps: FloatArray

    @property
    def n_samples(self) -> int:
        """K."""
        return int(self.t_s.shape[0])

    @property
    def n_uav(self) -> int:
        """n."""
        return int(self.x.shape[1])

    @classmethod
    def from_frame(cls, frame: SetpointFrame) -> SetpointBatch:
        """One guidance step as a batch of K = 1."""
        return cls(
            np.array([frame.t_s], dtype=float),
            np.asarray(frame.x, dtype=float)[None],
            np.asarray(frame.u_cmd_mps2, dtype=float)[None],
            np.asarray(frame.p_des_m, dtype=float)[None],
            np.asarray(frame.v_des_mps, dtype=float)[None],
        )

    @classmethod
    def from_arrays(
        cls,
        t_s: FloatArray,
        x: FloatArray,
        u_mps2: FloatArray,
        p_des_m: FloatArray,
        v_des_mps: FloatArray,
        rate_hz: float | None = None,
    ) -> SetpointBatch:
        """Full-rate run arrays, zero-order-hold resampled at ``rate_hz`` (None keeps every sample).

        Sample j is at t_0 + j / rate_hz and holds the latest run sample at or before that time.
        """
        t = np.asarray(t_s, dtype=float)
        if t.ndim != 1 or t.size == 0:
            raise ValueError(f"t_s has shape {t.shape}: expected (T,) with T >= 1; is the run empty?")
        if rate_hz is None:
            idx = np.arange(t.size)
            ts = t
        else:
            n_out = int(np.floor((t[-1] - t[0]) * rate_hz + 1e-6)) + 1
            ts = t[0] + np.arange(n_out) / rate_hz
            # tolerance: a run sample at k*dt that should coincide with ts[j] is not missed by rounding
            idx = np.searchsorted(t, ts + 1e-9, side="right") - 1
        return cls(
            ts,
            np.asarray(x, float)[idx],
            np.asarray(u_mps2, float)[idx],
            np.asarray(p_des_m, float)[idx],
            np.asarray(v_des_mps, float)[idx],
        )

    @classmethod
    def from_result(cls, result: SimResult, rate_hz: float | None = None) -> SetpointBatch:
        """A :class:`sim.results.SimResult`, ZOH-resampled (see :meth:`from_arrays`)."""
        r = result
        return cls.from_arrays(r.t_s, r.x, r.u_cmd_mps2, r.p_des_m, r.v_des_mps, rate_hz)


@dataclass(slots=True)
class Converted:
    """MAVLink field values for every sample (K) and UAV (n) of one profile; unused groups are None.

    Attitude group (ardupilot, px4-attitude): roll_rad, pitch_rad, yaw_rad, thrust (K, n); q_wxyz (K, n, 4).
    Slow group (ardupilot): speed_mps (K, n) airspeed target, alt_amsl_m (K, n) altitude target.
    Global group (px4): lat_e7, lon_e7 (K, n) int64, alt_m (K, n) in the frame of ``cfg.px4_frame``.
    Local group (raw): pos_ned_m, vel_ned_mps, acc_ned_mps2 (K, n, 3).
    clamped (K, n) bool: a value of that sample was moved onto the envelope; clamp_masks: the same per
    quantity
    (bank, pitch, thrust, speed).
    """

    profile: str
    t_s: FloatArray
    clamped: np.ndarray
    clamp_masks: dict[str, np.ndarray] = field(default_factory=dict)
    roll_rad: FloatArray | None = None
    pitch_rad: FloatArray | None = None
    yaw_rad: FloatArray | None = None
    thrust: FloatArray | None = None
    q_wxyz: FloatArray | None = None
    speed_mps: FloatArray | None = None
    alt_amsl_m: FloatArray | None = None
    lat_e7: np.ndarray | None = None
    lon_e7: np.ndarray | None = None
    alt_m: FloatArray | None = None
    pos_ned_m: FloatArray | None = None
    vel_ned_mps: FloatArray | None = None
    acc_ned_mps2: FloatArray | None = None

    @property
    def clamp_counts(self) -> dict[str, int]:
        """Number of (sample, UAV) setpoints clamped, per quantity."""
        return {k: int(v.sum()) for k, v in self.clamp_masks.items()}

    def clamp_counts_at(self, k: int) -> dict[str, int]:
        """Clamped UAV setpoints of sample k, per quantity."""
        return {name: int(v[k].sum()) for name, v in self.clamp_masks.items()}


def quaternion_wxyz(roll_rad: FloatArray, pitch_rad: FloatArray, yaw_rad: FloatArray) -> FloatArray:
    """Body-FRD -> NED attitude quaternion (..., 4) in MAVLink order (w, x, y, z) from ZYX Euler angles."""
    cr, sr = np.cos(0.5 * roll_rad), np.sin(0.5 * roll_rad)
    cp, sp = np.cos(0.5 * pitch_rad), np.sin(0.5 * pitch_rad)
    cy, sy = np.cos(0.5 * yaw_rad), np.sin(0.5 * yaw_rad)
    return np.stack(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ],
        axis=-1,
    )


def euler_from_quaternion(q_wxyz: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Inverse of :func:`quaternion_wxyz`: (roll, pitch, yaw) [rad] from (..., 4) w, x, y, z."""
    q = np.asarray(q_wxyz, dtype=float)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def wrap_pi(a_rad: FloatArray) -> FloatArray:
    """Angle wrapped into [-pi, pi)."""
    return (np.asarray(a_rad) + np.pi) % (2 * np.pi) - np.pi


def kinematic_accel_ned(x: FloatArray, u_mps2: FloatArray, g_mps2: float) -> FloatArray:
    """NED kinematic acceleration dv/dt (..., 3) [m/s^2], gravity removed (level flight -> 0).

    The trajectory-frame specific force u is rotated to the paper frame with C(theta, psi)^T (R1), gravity
    (0, -g, 0) is added and the result mapped to NED.
    """
    c = trajectory_rotation(x[..., THETA].reshape(-1), x[..., PSI].reshape(-1))  # (m, 3, 3) inertial->traj
    u = np.asarray(u_mps2, dtype=float).reshape(-1, 3)
    a_paper = np.einsum("mji,mj->mi", c, u)
    a_paper[:, 1] -= g_mps2
    return ned_from_paper(a_paper).reshape(np.shape(u_mps2))


def global_from_paper(p_paper_m: FloatArray, origin: GeoOrigin) -> tuple[np.ndarray, np.ndarray, FloatArray]:
    """Paper-frame positions (..., 3) -> (lat_e7, lon_e7) int64 [degE7] and altitude AMSL [m]."""
    lat, lon, alt = geodetic_from_ned(ned_from_paper(p_paper_m), origin)
    return np.rint(lat * DEG_E7).astype(np.int64), np.rint(lon * DEG_E7).astype(np.int64), alt


def _mark(name: str, hit: np.ndarray, mask: np.ndarray, masks: dict[str, np.ndarray]) -> None:
    masks[name] = masks[name] | hit if name in masks else hit.copy()
    mask |= hit


def _clip(
    name: str, v: FloatArray, lo: float, hi: float, mask: np.ndarray, masks: dict[str, np.ndarray]
) -> FloatArray:
    out = np.clip(v, lo, hi)
    _mark(name, out != v, mask, masks)
    return out


def attitude_demand(
    batch: SetpointBatch, cfg: MavlinkConfig, mask: np.ndarray, masks: dict[str, np.ndarray]
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """(roll, pitch, yaw [rad], thrust 0..1) per sample and UAV, clamped (see AttitudeMapping)."""
    m, env = cfg.mapping, cfg.envelope
    u = batch.u_mps2
    phi, n_load = bank_and_load_factor(u, m.g_mps2)
    phi = _clip("bank", phi, -env.bank_max_rad, env.bank_max_rad, mask, masks)
    v = np.maximum(batch.x[..., V], 1.0)
    gamma = batch.x[..., THETA]
    gamma_dot = (u[..., 1] - m.g_mps2 * np.cos(gamma)) / v
    alpha = m.alpha_0_rad + (m.alpha_1g_rad - m.alpha_0_rad) * n_load * (m.alpha_ref_speed_mps / v) ** 2
    pitch = gamma + m.pitch_lead_s * gamma_dot + alpha * np.cos(phi)
    pitch = _clip("pitch", pitch, env.pitch_min_rad, env.pitch_max_rad, mask, masks)
    a_req = u[..., 0] + m.induced_drag_mps2 * (n_load**2 - 1.0)
    thrust = m.thrust_cruise + a_req / m.ax_per_thrust_mps2
    thrust = _clip("thrust", thrust, env.thrust_min, env.thrust_max, mask, masks)
    yaw = wrap_pi(np.asarray(course_from_psi(batch.x[..., PSI])))
    return phi, pitch, yaw, thrust


def _clamp_speed(
    vel: FloatArray, cfg: MavlinkConfig, mask: np.ndarray, masks: dict[str, np.ndarray]
) -> FloatArray:
    """Scale velocity vectors (..., 3) so |v| lies in the envelope's speed range."""
    env = cfg.envelope
    s = np.linalg.norm(vel, axis=-1)
    s_c = np.clip(s, env.speed_min_mps, env.speed_max_mps)
    _mark("speed", s_c != s, mask, masks)
    scale = np.where(s > 1e-9, s_c / np.maximum(s, 1e-9), 1.0)
    out = vel * scale[..., None]
    # a zero desired velocity has no direction: fall back to the current heading at the minimum speed
    zero = s <= 1e-9
    if np.any(zero):
        out[zero] = np.array([env.speed_min_mps, 0.0, 0.0])
    return out


def _clamp_bank_accel(
    u: FloatArray, cfg: MavlinkConfig, mask: np.ndarray, masks: dict[str, np.ndarray]
) -> FloatArray:
    """Limit the lateral specific force so the implied bank atan2(a_z, a_y) stays inside bank_max."""
    env = cfg.envelope
    lim = np.maximum(u[..., 1], 0.5) * np.tan(env.bank_max_rad)
    az = np.clip(u[..., 2], -lim, lim)
    _mark("bank", az != u[..., 2], mask, masks)
    out = u.copy()
    out[..., 2] = az
    return out


def convert(batch: SetpointBatch, cfg: MavlinkConfig, origin: GeoOrigin) -> Converted:
    """All field values of ``cfg.profile`` for every sample of ``batch``, clamped to the envelope."""
    shape = batch.x.shape[:2]
    mask = np.zeros(shape, dtype=bool)
    masks: dict[str, np.ndarray] = {}
    out = Converted(cfg.profile, batch.t_s, mask, masks)
    if cfg.profile in ("ardupilot", "px4-attitude"):
        roll, pitch, yaw, thrust = attitude_demand(batch, cfg, mask, masks)
        out.roll_rad, out.pitch_rad, out.yaw_rad, out.thrust = roll, pitch, yaw, thrust
        out.q_wxyz = quaternion_wxyz(roll, pitch, yaw)
        if cfg.profile == "ardupilot":
            env = cfg.envelope
            s = np.linalg.norm(batch.v_des_mps, axis=-1)
            out.speed_mps = _clip("speed", s, env.speed_min_mps, env.speed_max_mps, mask, masks)
            out.alt_amsl_m = origin.alt_m + batch.p_des_m[..., 1]
    elif cfg.profile == "px4":
        vel = _clamp_speed(batch.v_des_mps, cfg, mask, masks)
        carrot = batch.p_des_m + cfg.px4_lookahead_s * vel
        lat, lon, alt = global_from_paper(carrot, origin)
        if cfg.px4_frame == MAV_FRAME_GLOBAL_RELATIVE_ALT_INT:
            alt = alt - origin.alt_m
        out.lat_e7, out.lon_e7, out.alt_m = lat, lon, alt
    else:  # raw
        vel = _clamp_speed(batch.v_des_mps, cfg, mask, masks)
        u = _clamp_bank_accel(batch.u_mps2, cfg, mask, masks)
        out.pos_ned_m = ned_from_paper(batch.p_des_m)
        out.vel_ned_mps = ned_from_paper(vel)
        out.acc_ned_mps2 = kinematic_accel_ned(batch.x, u, cfg.mapping.g_mps2)
    return out
