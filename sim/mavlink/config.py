"""MAVLink adapter settings: profile, rates, system ids, airframe envelope and the attitude mapping.

Everything here is plain data (no pymavlink); :class:`MavlinkConfig` is the one object the encoders, the
``.tlog`` exporter, the paced streamer and :class:`sim.mavlink.MavlinkSink` share.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from guidance.constants import G_MPS2

#: Profiles: what the stream is shaped for (see :data:`PROFILE_DOC` and the README section "MAVLink").
PROFILES = ("ardupilot", "px4", "px4-attitude", "raw")

#: The one default profile of every command (``mavlink export``, ``mavlink stream``, ``run --mavlink``).
DEFAULT_PROFILE = "ardupilot"

#: One line per profile: the messages and what the receiving autopilot does with them.
PROFILE_DOC = {
    "ardupilot": "ArduPlane GUIDED: SET_ATTITUDE_TARGET (type_mask 7: roll/pitch quaternion + thrust) at "
    "the stream rate, COMMAND_INT GUIDED_CHANGE_SPEED 43000 / GUIDED_CHANGE_ALTITUDE 43001 at the slow "
    "rate; each attitude axis falls back to L1/TECS 3 s after its last message",
    "px4": "PX4 fixed-wing offboard: SET_POSITION_TARGET_GLOBAL_INT position only (type_mask 3576) at "
    ">= 2 Hz, a carrot lookahead_s ahead of the desired position; losing the stream triggers the "
    "COM_OF_LOSS_T failsafe",
    "px4-attitude": "PX4 offboard attitude: SET_ATTITUDE_TARGET (type_mask 7: quaternion + thrust) at "
    "the stream rate",
    "raw": "SET_POSITION_TARGET_LOCAL_NED (frame LOCAL_NED 1, type_mask 3072): desired position, velocity "
    "and kinematic acceleration (gravity removed) for companion code; autopilots do not fly this",
}

#: Stream rate per profile when none is given [Hz].
DEFAULT_RATE_HZ = {"ardupilot": 25.0, "px4": 10.0, "px4-attitude": 25.0, "raw": 25.0}

MAV_COMP_ID_AUTOPILOT1 = 1
MAV_COMP_ID_ONBOARD_COMPUTER = 191
MAV_FRAME_GLOBAL_INT = 5
MAV_FRAME_GLOBAL_RELATIVE_ALT_INT = 6


def _bad(name: str, value: object, rule: str, fix: str) -> ValueError:
    return ValueError(f"{name}={value!r} {rule}; {fix}")


@dataclass(frozen=True, slots=True)
class Envelope:
    """Airframe limits every setpoint is clamped to before it leaves (ArduPlane defaults, formflight_uav).

    bank_max_rad : |roll| limit (ArduPlane ROLL_LIMIT_DEG 45).
    pitch_min_rad, pitch_max_rad : pitch limits (PTCH_LIM_MIN_DEG -25, PTCH_LIM_MAX_DEG 20).
    thrust_min, thrust_max : normalised thrust 0..1.
    speed_min_mps, speed_max_mps : airspeed limits (ArduPlane rejects GUIDED_CHANGE_SPEED outside
        AIRSPEED_MIN..AIRSPEED_MAX, so keep these inside the vehicle's).
    """

    bank_max_rad: float = math.radians(45.0)
    pitch_min_rad: float = math.radians(-25.0)
    pitch_max_rad: float = math.radians(20.0)
    thrust_min: float = 0.0
    thrust_max: float = 1.0
    speed_min_mps: float = 20.0
    speed_max_mps: float = 60.0

    def __post_init__(self) -> None:
        if not 0.0 < self.bank_max_rad < math.radians(85.0):
            raise _bad(
                "Envelope.bank_max_rad", self.bank_max_rad, "must lie in (0, 85 deg)", "give e.g. 45 deg"
            )
        if not -math.pi / 2 < self.pitch_min_rad < self.pitch_max_rad < math.pi / 2:
            raise _bad(
                "Envelope.pitch_min_rad/pitch_max_rad",
                (self.pitch_min_rad, self.pitch_max_rad),
                "must satisfy -90 deg < min < max < 90 deg",
                "e.g. -25 and 20 deg",
            )
        if not 0.0 <= self.thrust_min < self.thrust_max <= 1.0:
            raise _bad(
                "Envelope.thrust_min/thrust_max",
                (self.thrust_min, self.thrust_max),
                "must satisfy 0 <= min < max <= 1",
                "e.g. 0 and 1",
            )
        if not 0.0 < self.speed_min_mps < self.speed_max_mps:
            raise _bad(
                "Envelope.speed_min_mps/speed_max_mps",
                (self.speed_min_mps, self.speed_max_mps),
                "must satisfy 0 < min < max",
                "e.g. 20 and 60 m/s",
            )


@dataclass(frozen=True, slots=True)
class AttitudeMapping:
    """How a trajectory-frame specific force becomes (roll, pitch, thrust) for the attitude profiles.

    roll  = phi from :func:`guidance.attitude.bank_and_load_factor` (lift-vector inversion), n its load factor.
    pitch = gamma + pitch_lead_s * gamma_dot_cmd + alpha_est * cos(phi), with
            gamma_dot_cmd = (a_y - g cos gamma) / V (the flight-path rate the command asks for) and
            alpha_est = alpha_0_rad + (alpha_1g_rad - alpha_0_rad) * n * (alpha_ref_speed_mps / V)^2
            (lift coefficient ~ n / V^2, linear lift curve through the zero-lift body angle alpha_0).
    thrust = thrust_cruise + (a_x + induced_drag_mps2 * (n^2 - 1)) / ax_per_thrust_mps2
            (thrust_cruise holds level flight at a_x = 0; induced drag grows with n^2).

    Defaults are formflight_uav's JSBSim trims at 40 m/s, 500 m (alpha 0.27 deg at 1 g, -2.5 deg zero-lift
    from the 30/40 m/s trims, throttle 0.239, dT/dthrottle 96 N over 13.5 kg = 7.1 m/s^2). For a real vehicle
    use its TRIM_THROTTLE / 100 and max thrust / mass.
    """

    thrust_cruise: float = 0.239
    ax_per_thrust_mps2: float = 7.1
    induced_drag_mps2: float = 0.3
    alpha_0_rad: float = math.radians(-2.5)
    alpha_1g_rad: float = math.radians(0.27)
    alpha_ref_speed_mps: float = 40.0
    pitch_lead_s: float = 1.0
    g_mps2: float = G_MPS2

    def __post_init__(self) -> None:
        if not 0.0 < self.thrust_cruise < 1.0:
            raise _bad("AttitudeMapping.thrust_cruise", self.thrust_cruise, "must lie in (0, 1)", "e.g. 0.24")
        for name in ("ax_per_thrust_mps2", "alpha_ref_speed_mps", "g_mps2"):
            v = getattr(self, name)
            if not v > 0.0:
                raise _bad(f"AttitudeMapping.{name}", v, "must be > 0", "give a positive value")
        for name in ("induced_drag_mps2", "pitch_lead_s"):
            v = getattr(self, name)
            if not v >= 0.0:
                raise _bad(f"AttitudeMapping.{name}", v, "must be >= 0", "give 0 or a positive value")
        if not -0.5 < self.alpha_0_rad <= self.alpha_1g_rad < 0.5:
            raise _bad(
                "AttitudeMapping.alpha_0_rad/alpha_1g_rad",
                (self.alpha_0_rad, self.alpha_1g_rad),
                "must satisfy -0.5 < alpha_0 <= alpha_1g < 0.5 rad",
                "alpha_0 is the zero-lift body angle, alpha_1g the 1 g angle at alpha_ref_speed_mps",
            )


@dataclass(frozen=True, slots=True)
class RxLimits:
    """Bounds on the work incoming bytes may cost per stream tick, so hostile traffic cannot starve the stream.

    max_datagram_bytes : larger UDP datagrams are dropped unparsed (a MAVLink 2 frame is at most 280 B; a
        vehicle may pack a few frames into one datagram).
    parse_budget_bytes : bytes parsed per tick over all links (pymavlink costs up to ~1 us per crafted byte,
        so 4096 B bound the parse to a few ms); datagrams or stream bytes beyond it are dropped and counted.
    max_chunks_per_tick : datagrams (or TCP/serial reads) taken from each link per tick; the kernel buffer
        holds the rest.
    """

    max_datagram_bytes: int = 2048
    parse_budget_bytes: int = 4096
    max_chunks_per_tick: int = 256

    def __post_init__(self) -> None:
        for name, lo, hi in (
            ("max_datagram_bytes", 280, 65535),
            ("parse_budget_bytes", 280, 1 << 20),
            ("max_chunks_per_tick", 1, 1 << 16),
        ):
            v = getattr(self, name)
            if not (isinstance(v, int) and not isinstance(v, bool) and lo <= v <= hi):
                raise _bad(f"RxLimits.{name}", v, f"must be an integer in [{lo}, {hi}]", "keep the default")


def _check_id(name: str, v: int, lo: int) -> None:
    if not (isinstance(v, int) and lo <= v <= 255):
        raise _bad(name, v, f"must be an integer in [{lo}, 255]", "pick a MAVLink id")


@dataclass(frozen=True, slots=True)
class MavlinkConfig:
    """Everything that shapes the MAVLink stream of a formation.

    Attributes
    ----------
    profile : one of :data:`PROFILES`.
    rate_hz : setpoint rate [Hz] (simulated time); None = :data:`DEFAULT_RATE_HZ` of the profile.
    heartbeat_hz : HEARTBEAT rate per UAV [Hz] (MAV_TYPE_ONBOARD_CONTROLLER).
    slow_rate_hz : rate of the ArduPilot GUIDED_CHANGE_SPEED/ALTITUDE commands [Hz].
    sysid_base : source system id of UAV i is sysid_base + i (unless ``sysids`` is given).
    sysids : explicit source system ids, one per UAV.
    compid : source component id (191 = MAV_COMP_ID_ONBOARD_COMPUTER).
    target_sysid_base, target_sysids : system id of the vehicle each UAV's setpoints are for; default = the
        source id (a companion computer shares its vehicle's system id).
    target_compid : target component (1 = autopilot).
    px4_frame : 5 GLOBAL_INT (altitude AMSL) or 6 GLOBAL_RELATIVE_ALT_INT (above home = above origin).
    px4_lookahead_s : the px4 position setpoint is p_des + lookahead * v_des (a carrot the L1/NPFG chases).
    alt_rate_mps, speed_accel_mps2 : param3 of GUIDED_CHANGE_ALTITUDE / _SPEED (0 = the autopilot's maximum).
    link_id : MAVLink 2 signing link id.
    envelope, mapping : see :class:`Envelope`, :class:`AttitudeMapping`.
    rx : bounds on the parsing of incoming bytes (:class:`RxLimits`).
    """

    profile: str = DEFAULT_PROFILE
    rate_hz: float | None = None
    heartbeat_hz: float = 1.0
    slow_rate_hz: float = 1.0
    sysid_base: int = 1
    sysids: tuple[int, ...] | None = None
    compid: int = MAV_COMP_ID_ONBOARD_COMPUTER
    target_sysid_base: int | None = None
    target_sysids: tuple[int, ...] | None = None
    target_compid: int = MAV_COMP_ID_AUTOPILOT1
    px4_frame: int = MAV_FRAME_GLOBAL_INT
    px4_lookahead_s: float = 2.0
    alt_rate_mps: float = 5.0
    speed_accel_mps2: float = 0.0
    link_id: int = 0
    envelope: Envelope = field(default_factory=Envelope)
    mapping: AttitudeMapping = field(default_factory=AttitudeMapping)
    rx: RxLimits = field(default_factory=RxLimits)

    def __post_init__(self) -> None:
        if self.profile not in PROFILES:
            raise _bad("MavlinkConfig.profile", self.profile, f"is not one of {PROFILES}", "pick one of them")
        if self.rate_hz is not None and not 0.0 < self.rate_hz <= 1000.0:
            raise _bad("MavlinkConfig.rate_hz", self.rate_hz, "must lie in (0, 1000] Hz", "e.g. 25")
        if self.profile == "px4" and self.setpoint_rate_hz <= 2.0:
            raise _bad(
                "MavlinkConfig.rate_hz", self.rate_hz, "must exceed 2 Hz for PX4 offboard", "use e.g. 10 Hz"
            )
        for name in ("heartbeat_hz", "slow_rate_hz"):
            v = getattr(self, name)
            if not 0.0 < v <= 100.0:
                raise _bad(f"MavlinkConfig.{name}", v, "must lie in (0, 100] Hz", "e.g. 1")
        _check_id("MavlinkConfig.sysid_base", self.sysid_base, 1)
        _check_id("MavlinkConfig.compid", self.compid, 1)
        _check_id("MavlinkConfig.target_compid", self.target_compid, 0)
        if self.target_sysid_base is not None:
            _check_id("MavlinkConfig.target_sysid_base", self.target_sysid_base, 1)
        for name in ("sysids", "target_sysids"):
            ids = getattr(self, name)
            if ids is not None:
                for v in ids:
                    _check_id(f"MavlinkConfig.{name}", v, 1)
        if self.sysids is not None and len(set(self.sysids)) != len(self.sysids):
            raise _bad("MavlinkConfig.sysids", self.sysids, "has repeated ids", "give each UAV its own id")
        if self.px4_frame not in (MAV_FRAME_GLOBAL_INT, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT):
            raise _bad(
                "MavlinkConfig.px4_frame", self.px4_frame, "must be 5 or 6", "use 5 (AMSL) or 6 (relative)"
            )
        if not 0.0 <= self.px4_lookahead_s <= 30.0:
            raise _bad(
                "MavlinkConfig.px4_lookahead_s", self.px4_lookahead_s, "must lie in [0, 30] s", "e.g. 2"
            )
        if self.alt_rate_mps < 0 or self.speed_accel_mps2 < 0:
            raise _bad(
                "MavlinkConfig.alt_rate_mps/speed_accel_mps2",
                (self.alt_rate_mps, self.speed_accel_mps2),
                "must be >= 0",
                "0 means the autopilot's maximum",
            )
        if not 0 <= self.link_id <= 255:
            raise _bad("MavlinkConfig.link_id", self.link_id, "must lie in [0, 255]", "e.g. 0")

    @property
    def setpoint_rate_hz(self) -> float:
        """Setpoint rate actually used [Hz]."""
        return self.rate_hz if self.rate_hz is not None else DEFAULT_RATE_HZ[self.profile]

    def source_sysids(self, n_uav: int) -> tuple[int, ...]:
        """Source system id of every UAV (row order)."""
        if self.sysids is not None:
            if len(self.sysids) != n_uav:
                raise _bad(
                    "MavlinkConfig.sysids",
                    self.sysids,
                    f"has {len(self.sysids)} ids for {n_uav} UAVs",
                    "give one id per UAV",
                )
            return self.sysids
        ids = tuple(self.sysid_base + i for i in range(n_uav))
        if ids[-1] > 255:
            raise _bad(
                "MavlinkConfig.sysid_base",
                self.sysid_base,
                f"+ {n_uav - 1} UAVs exceeds 255",
                "lower sysid_base",
            )
        return ids

    def vehicle_sysids(self, n_uav: int) -> tuple[int, ...]:
        """System id of the vehicle each UAV's setpoints target (row order)."""
        if self.target_sysids is not None:
            if len(self.target_sysids) != n_uav:
                raise _bad(
                    "MavlinkConfig.target_sysids",
                    self.target_sysids,
                    f"has {len(self.target_sysids)} ids for {n_uav} UAVs",
                    "give one id per UAV",
                )
            return self.target_sysids
        if self.target_sysid_base is not None:
            ids = tuple(self.target_sysid_base + i for i in range(n_uav))
            if ids[-1] > 255:
                raise _bad(
                    "MavlinkConfig.target_sysid_base",
                    self.target_sysid_base,
                    f"+ {n_uav - 1} UAVs exceeds 255",
                    "lower it",
                )
            return ids
        return self.source_sysids(n_uav)
