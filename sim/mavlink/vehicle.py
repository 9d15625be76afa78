"""A MAVLink vehicle to test against: JSBSim aircraft behind MAVLink endpoints, as ArduPlane GUIDED or PX4 OFFBOARD.

A development and test peer for ``formflight guide`` (ArduPilot and PX4 SITL cannot be built everywhere), NOT a
replacement for SITL: it models what the autopilots' documentation says they do with the profiles' messages
(shared docs, jsbsim-autopilot-mavlink.md), not their code.

* ArduPlane GUIDED, SET_ATTITUDE_TARGET: roll and pitch from the quaternion, thrust; each axis (attitude, thrust)
  falls back to level hold at its speed and altitude 3 s after its last message; GUIDED_CHANGE_SPEED /
  GUIDED_CHANGE_ALTITUDE set those hold targets.
* PX4 OFFBOARD, SET_POSITION_TARGET_GLOBAL_INT (position only): fly towards the point at the trim speed;
  SET_POSITION_TARGET_LOCAL_NED with an acceleration: fly that kinematic acceleration (companion-code style);
  after COM_OF_LOSS_T (1 s) without a setpoint fall back to level hold. OFFBOARD can only be entered while
  setpoints arrive (PX4's rule), so a switch without a stream is denied.
* Any other mode flies its own "mission": level hold at the speed and altitude it had.

The attitude demands reach formflight's own autopilot (:class:`guidance.autopilot.FleetAutopilot`, inside
:class:`sim.models.jsbsim.JsbsimFleetModel`) as the specific force that the :class:`AttitudeMapping` of the
profile inverts to: bank -> lateral force, pitch -> flight-path rate, thrust -> tangential force.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from guidance.frames import trajectory_rotation
from sim.frames import GeoOrigin, geodetic_from_ned, ned_from_geodetic, ned_from_paper, paper_from_ned
from sim.mavlink._pymav import mavlink
from sim.mavlink.config import AttitudeMapping, RxLimits
from sim.mavlink.convert import euler_from_quaternion
from sim.mavlink.encode import InboundSigning, UavEncoder, new_parser, parse_bytes
from sim.mavlink.link import Endpoint, Link, SockAddr, UdpInLink, UdpOutLink, open_link, same_address
from sim.models.defaults import AUTOPILOT_HZ, JSBSIM_AUTOPILOT
from sim.state import PSI, THETA, FloatArray, V

#: ArduPlane custom modes (HEARTBEAT.custom_mode) this peer knows.
ARDUPLANE_MODES = {"manual": 0, "fbwa": 5, "auto": 10, "rtl": 11, "loiter": 12, "guided": 15}
#: PX4 (main mode, sub mode); custom_mode = main << 16 | sub << 24.
PX4_MODES = {"manual": (1, 0), "posctl": (3, 0), "auto": (4, 4), "loiter": (4, 3), "offboard": (6, 0)}
MODES = ("guided", "offboard", "auto", "loiter", "manual")
AUTOPILOTS = ("ardupilot", "px4")
MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_AUTOPILOT_PX4 = 12
MAV_TYPE_FIXED_WING = 1
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_MODE_FLAG_SAFETY_ARMED = 128
MAV_STATE_ACTIVE = 4
MAV_RESULT_ACCEPTED, MAV_RESULT_DENIED, MAV_RESULT_UNSUPPORTED = 0, 2, 3
#: ArduPlane: an attitude axis not refreshed for this long returns to the autopilot's own navigation [s]
ARDUPLANE_GUIDED_TIMEOUT_S = 3.0
#: PX4 COM_OF_LOSS_T default [s]
PX4_OFFBOARD_LOSS_S = 1.0
#: a udpin vehicle answers the ground station that proved itself; after this silence another may take over [s]
GCS_SILENT_S = 3.0
#: telemetry messages a ground station may set intervals of, with their default rates [Hz]
STREAMS = {"GLOBAL_POSITION_INT": 33, "ATTITUDE": 30, "VFR_HUD": 74, "HEARTBEAT": 0}


def _wrap(a_rad: float) -> float:
    """Angle wrapped into [-pi, pi)."""
    return (a_rad + math.pi) % (2.0 * math.pi) - math.pi


def custom_mode(autopilot: str, mode: str) -> int:
    """HEARTBEAT.custom_mode of ``mode`` on ``autopilot`` (ArduPlane numbers, PX4 main/sub packed)."""
    if autopilot == "ardupilot":
        if mode not in ARDUPLANE_MODES:
            raise ValueError(f"mode {mode!r} is not an ArduPlane mode; use one of {', '.join(ARDUPLANE_MODES)}")
        return ARDUPLANE_MODES[mode]
    if mode not in PX4_MODES:
        raise ValueError(f"mode {mode!r} is not a PX4 mode here; use one of {', '.join(PX4_MODES)}")
    main, sub = PX4_MODES[mode]
    return main << 16 | sub << 24


def mode_name(autopilot_id: int, custom: int) -> str:
    """Mode name of a HEARTBEAT (autopilot id, custom_mode), or 'custom N' when unknown here."""
    if autopilot_id == MAV_AUTOPILOT_PX4:
        main, sub = (custom >> 16) & 0xFF, (custom >> 24) & 0xFF
        for name, (m, s) in PX4_MODES.items():
            if m == main and (s == sub or name in ("offboard", "posctl", "manual")):
                return name
        return f"custom {custom}"
    for name, v in ARDUPLANE_MODES.items():
        if v == custom:
            return name
    return f"custom {custom}"


@dataclass(frozen=True, slots=True)
class HoldGains:
    """Level hold (the fallback and the 'own mission'): altitude and speed loops on the specific force.

    k_alt_per_s : flight-path angle per metre of altitude error times V [1/s]; gamma_max_rad its limit.
    k_gamma_per_s : flight-path rate per rad of flight-path error [1/s]. k_speed_per_s : dV/dt per m/s of speed
    error [1/s]; k_course_per_s : course rate per rad of course error [1/s] (PX4 position target);
    bank_max_rad : bank limit of that pursuit.
    """

    k_alt_per_s: float = 0.25
    gamma_max_rad: float = 0.15
    k_gamma_per_s: float = 1.0
    k_speed_per_s: float = 0.3
    k_course_per_s: float = 0.5
    bank_max_rad: float = math.radians(35.0)

    def __post_init__(self) -> None:
        for name in ("k_alt_per_s", "gamma_max_rad", "k_gamma_per_s", "k_speed_per_s", "k_course_per_s",
                     "bank_max_rad"):
            if not getattr(self, name) > 0:
                raise ValueError(f"HoldGains.{name}={getattr(self, name)!r} must be > 0")


@dataclass(slots=True)
class VehicleControl:
    """What one vehicle's autopilot is doing: its mode, the last setpoints and when each axis last got one.

    Times are monotonic seconds; ``None`` = never received.
    """

    autopilot: str
    mode: str
    hold_alt_m: float
    hold_speed_mps: float
    roll_rad: float = 0.0
    pitch_rad: float = 0.0
    thrust: float = 0.0
    t_attitude: float | None = None
    t_thrust: float | None = None
    target_ned_m: FloatArray | None = None
    accel_ned_mps2: FloatArray | None = None
    t_offboard: float | None = None
    t_stream: float | None = None
    setpoints: int = 0
    ignored: int = 0
    fallbacks: int = 0
    _falling_back: bool = field(default=False)

    def guided(self) -> bool:
        """True when the mode is the one the profile needs (GUIDED on ArduPlane, OFFBOARD on PX4)."""
        return self.mode == ("guided" if self.autopilot == "ardupilot" else "offboard")


def attitude_force(roll_rad: float, pitch_rad: float, thrust: float, v_mps: float, gamma_rad: float,
                   m: AttitudeMapping) -> tuple[float, float, float]:
    """Specific force (a_x, a_y, a_z) [m/s^2] that the attitude demand stands for (inverse of AttitudeMapping).

    pitch = gamma + lead * gamma_dot + alpha_est cos(roll) gives the flight-path rate, a_y = g cos(gamma) +
    V gamma_dot, a_z = a_y tan(roll); thrust = cruise + (a_x + induced (n^2 - 1)) / ax_per_thrust gives a_x.
    """
    v = max(v_mps, 1.0)
    phi = max(-1.4, min(1.4, roll_rad))
    n_est = 1.0 / max(math.cos(phi), 0.2)
    alpha = m.alpha_0_rad + (m.alpha_1g_rad - m.alpha_0_rad) * n_est * (m.alpha_ref_speed_mps / v) ** 2
    lead = max(m.pitch_lead_s, 0.2)
    gamma_dot = (pitch_rad - alpha * math.cos(phi) - gamma_rad) / lead
    a_y = m.g_mps2 * math.cos(gamma_rad) + v * gamma_dot
    a_z = a_y * math.tan(phi)
    n_load = math.hypot(a_y, a_z) / m.g_mps2
    a_x = (thrust - m.thrust_cruise) * m.ax_per_thrust_mps2 - m.induced_drag_mps2 * (n_load**2 - 1.0)
    return a_x, a_y, a_z


def hold_force(x: FloatArray, alt_m: float, speed_mps: float, g: HoldGains, g_mps2: float,
               alt0_m: float, course_rate_rps: float = 0.0, axes: str = "all") -> tuple[float, float, float]:
    """Level hold: wings level (or a course rate), climb to ``alt_m`` AMSL, hold ``speed_mps``; (a_x, a_y, a_z)."""
    v = max(float(x[V]), 1.0)
    gamma = float(x[THETA])
    h = float(x[1]) + alt0_m
    gamma_c = max(-g.gamma_max_rad, min(g.gamma_max_rad, g.k_alt_per_s * (alt_m - h) / v))
    a_y = g_mps2 * math.cos(gamma) + v * g.k_gamma_per_s * (gamma_c - gamma)
    a_x = g_mps2 * math.sin(gamma) + g.k_speed_per_s * (speed_mps - v)
    lat = v * course_rate_rps
    lat = max(-a_y * math.tan(g.bank_max_rad), min(a_y * math.tan(g.bank_max_rad), lat))
    return a_x, a_y, lat


@dataclass(slots=True)
class VehicleCounters:
    """Inbound counters of one vehicle link (bounded parsing as in the streamer)."""

    rx_messages: int = 0
    rx_bad: int = 0
    rx_rejected: int = 0
    rx_bad_signature: int = 0
    rx_dropped: int = 0
    interval_requests: int = 0


class VehicleServer:
    """N JSBSim aircraft, each behind its own MAVLink endpoint and system id, paced to wall time.

    Parameters
    ----------
    endpoints : one parsed endpoint per vehicle (``udpin`` listens and answers the ground station that proved
        itself with a HEARTBEAT; ``udpout`` sends to it).
    sysids : system id per vehicle.
    x0 : (n, 6) start states (paper frame about ``origin``).
    origin : the geodetic origin of the paper frame (also the vehicles' home / EKF origin).
    autopilot, mode : identity and starting mode of every vehicle.
    key : 32-byte signing key: inbound messages must be signed with it (others are ignored), outbound signed.
    rates_hz : default telemetry rates {message name: Hz}; a ground station changes them with
        MAV_CMD_SET_MESSAGE_INTERVAL unless ``honour_intervals`` is False (a vehicle that ignores it).
    start : "now" (fly at once, as SITL), "contact" (frozen until a ground station's first HEARTBEAT) or
        "setpoint" (frozen until the first setpoint or mode command), so a test starts from ``x0``.
    jsbsim_autopilot, autopilot_hz, outer_hz : the 6-DOF fleet's own loops (the scenario's ``[jsbsim]`` keys:
        where they run, the inner and the outer rate).
    """

    def __init__(
        self,
        endpoints: Sequence[Endpoint],
        sysids: Sequence[int],
        x0: FloatArray,
        origin: GeoOrigin,
        *,
        aircraft: str,
        autopilot: str = "ardupilot",
        mode: str = "guided",
        key: bytes | None = None,
        allow_remote: bool = False,
        rates_hz: dict[str, float] | None = None,
        honour_intervals: bool = True,
        start: str = "now",
        step_hz: float = 60.0,
        physics_hz: float = 120.0,
        g_mps2: float = 9.80665,
        aircraft_dirs: Sequence[str] | None = None,
        jsbsim_autopilot: str = JSBSIM_AUTOPILOT,
        autopilot_hz: float = AUTOPILOT_HZ,
        outer_hz: float | None = None,
        mapping: AttitudeMapping | None = None,
        hold: HoldGains | None = None,
        rx: RxLimits | None = None,
    ) -> None:
        n = len(endpoints)
        if n < 1 or len(sysids) != n or np.shape(x0) != (n, 6):
            raise ValueError(f"VehicleServer: {n} endpoints, {len(sysids)} sysids and x0 {np.shape(x0)} must agree")
        if autopilot not in AUTOPILOTS:
            raise ValueError(f"autopilot {autopilot!r} must be one of {', '.join(AUTOPILOTS)}")
        custom_mode(autopilot, mode)  # validates the pair
        if start not in ("now", "contact", "setpoint"):
            raise ValueError(f"start {start!r} must be now, contact or setpoint")
        every = physics_hz / step_hz
        if abs(every - round(every)) > 1e-9 or round(every) < 1:
            raise ValueError(f"step_hz={step_hz} must divide physics_hz={physics_hz}")
        from sim.models.jsbsim import JsbsimFleetModel  # the 6-DOF fleet; imports jsbsim

        self.n = n
        self.sysids = list(sysids)
        self.origin = origin
        self.g_mps2 = g_mps2
        self.mapping = mapping or AttitudeMapping(g_mps2=g_mps2)
        self.hold = hold or HoldGains()
        self.rx = rx or RxLimits()
        self.autopilot = autopilot
        self.honour_intervals = honour_intervals
        self.start = start
        self.dt_s = 1.0 / step_hz
        self.rates_hz = {"GLOBAL_POSITION_INT": 10.0, "ATTITUDE": 10.0, "VFR_HUD": 4.0, "HEARTBEAT": 1.0}
        self.rates_hz.update(rates_hz or {})
        self.per_rates = [dict(self.rates_hz) for _ in range(n)]
        self.next_send = [dict.fromkeys(self.rates_hz, 0.0) for _ in range(n)]
        self.fleet = JsbsimFleetModel(n, aircraft=aircraft, physics_hz=physics_hz, origin=origin, g_mps2=g_mps2,
                                      aircraft_dirs=list(aircraft_dirs) if aircraft_dirs else None,
                                      autopilot=jsbsim_autopilot, autopilot_hz=autopilot_hz, outer_hz=outer_hz)
        x0 = np.asarray(x0, dtype=float)
        u0 = np.zeros((n, 3))
        u0[:, 0], u0[:, 1] = g_mps2 * np.sin(x0[:, THETA]), g_mps2 * np.cos(x0[:, THETA])
        self.x = self.fleet.reset(x0, u0, rng=np.random.default_rng(0))
        self.controls = [VehicleControl(autopilot, mode, float(x0[i, 1]) + origin.alt_m, float(x0[i, V]))
                         for i in range(n)]
        self.trim_speed_mps = [float(x0[i, V]) for i in range(n)]
        self.encoders = [UavEncoder(s, 1, 0, 0, key) for s in self.sysids]
        self.signing = [InboundSigning(key) if key is not None else None for _ in range(n)]
        self.counters = [VehicleCounters() for _ in range(n)]
        self.links: list[Link] = []
        try:
            for ep in endpoints:
                self.links.append(open_link(ep, allow_remote=allow_remote))
        except Exception:
            self.close()
            raise
        self.gcs: list[SockAddr | None] = [None] * n
        self.gcs_seen = [0.0] * n
        self.started = start == "now"
        self._t_boot = time.monotonic()
        self.sim_time_s = 0.0
        self.u_last = u0

    # ---- inbound ---------------------------------------------------------------------------------------
    def _accept_from(self, i: int, addr: SockAddr | None) -> bool:
        link = self.links[i]
        if isinstance(link, UdpOutLink):
            return same_address(addr, link.addr)
        if isinstance(link, UdpInLink):
            return self.gcs[i] is None or same_address(addr, self.gcs[i]) or self._gcs_silent(i)
        return True

    def _gcs_silent(self, i: int) -> bool:
        """The bound ground station has said nothing for GCS_SILENT_S: another may prove itself and take over."""
        return time.monotonic() - self.gcs_seen[i] > GCS_SILENT_S

    def poll(self, now: float) -> None:
        """Drain every link within the per-tick parse budget and act on the accepted messages."""
        budget = self.rx.parse_budget_bytes
        for i, link in enumerate(self.links):
            c = self.counters[i]
            for data, addr in link.read(self.rx.max_chunks_per_tick):
                if (link.datagram and len(data) > self.rx.max_datagram_bytes) or len(data) > budget:
                    c.rx_dropped += 1
                    continue
                if not self._accept_from(i, addr):
                    c.rx_rejected += 1
                    continue
                budget -= len(data)
                msgs, bad = parse_bytes(new_parser(), data)
                c.rx_bad += bad
                sig = self.signing[i]
                if sig is not None:
                    ok = [m for m in msgs if sig.accept(m)]
                    c.rx_bad_signature += len(msgs) - len(ok)
                    msgs = ok
                for m in msgs:
                    self._handle(i, m, addr, now)

    def _handle(self, i: int, m: Any, addr: SockAddr | None, now: float) -> None:
        c = self.counters[i]
        kind = m.get_type()
        link = self.links[i]
        if isinstance(link, UdpInLink) and not same_address(addr, self.gcs[i]):
            if kind != "HEARTBEAT" or addr is None:
                c.rx_rejected += 1  # only a HEARTBEAT can bind (or, after the silence, re-bind) a ground station
                return
            self.gcs[i] = tuple(addr)  # the ground station proved itself: answer it only
            link.accept_peer(addr)
        self.gcs_seen[i] = now
        c.rx_messages += 1
        if kind == "HEARTBEAT":
            if self.start == "contact":
                self.started = True
            return
        if getattr(m, "target_system", self.sysids[i]) not in (0, self.sysids[i]):
            return  # for another vehicle
        if kind in ("SET_ATTITUDE_TARGET", "SET_POSITION_TARGET_GLOBAL_INT", "SET_POSITION_TARGET_LOCAL_NED"):
            if self.start == "setpoint":
                self.started = True
            self._setpoint(i, kind, m, now)
        elif kind in ("COMMAND_LONG", "COMMAND_INT"):
            if self.start == "setpoint" and m.command == mavlink.MAV_CMD_DO_SET_MODE:
                self.started = True
            self._command(i, m, now)

    def _setpoint(self, i: int, kind: str, m: Any, now: float) -> None:
        ctl = self.controls[i]
        ctl.t_stream = now  # PX4 notes a setpoint stream in any mode: it is what OFFBOARD may be entered with
        if not ctl.guided():
            ctl.ignored += 1  # not in GUIDED / OFFBOARD: the autopilot flies its own mode
            return
        ctl.setpoints += 1
        if kind == "SET_ATTITUDE_TARGET":
            if m.type_mask & 0x80 == 0:  # attitude not ignored
                r, p, _ = euler_from_quaternion(np.asarray(m.q, dtype=float))
                ctl.roll_rad, ctl.pitch_rad, ctl.t_attitude = float(r), float(p), now
            if m.type_mask & 0x40 == 0:  # throttle not ignored
                ctl.thrust, ctl.t_thrust = float(m.thrust), now
            if self.autopilot == "px4":  # offboard attitude: the newest setpoint kind wins
                ctl.target_ned_m, ctl.accel_ned_mps2, ctl.t_offboard = None, None, now
        elif kind == "SET_POSITION_TARGET_GLOBAL_INT":
            alt = float(m.alt) + (self.origin.alt_m if m.coordinate_frame == 6 else 0.0)
            ctl.target_ned_m = ned_from_geodetic(m.lat_int / 1e7, m.lon_int / 1e7, alt, self.origin)
            ctl.accel_ned_mps2, ctl.t_offboard = None, now
        else:
            ctl.target_ned_m = np.array([m.x, m.y, m.z], dtype=float)
            ctl.accel_ned_mps2 = None if m.type_mask & 0x1C0 else np.array([m.afx, m.afy, m.afz], dtype=float)
            ctl.t_offboard = now

    def _ack(self, i: int, command: int, result: int) -> None:
        enc = self.encoders[i]
        self._send(i, [enc.pack(enc.mav.command_ack_encode(command, result))])

    def _command(self, i: int, m: Any, now: float) -> None:
        ctl, cmd = self.controls[i], int(m.command)
        if cmd == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            self.counters[i].interval_requests += 1
            if not self.honour_intervals:
                self._ack(i, cmd, MAV_RESULT_UNSUPPORTED)
                return
            name = next((k for k, v in STREAMS.items() if v == int(m.param1)), None)
            if name is None:
                self._ack(i, cmd, MAV_RESULT_DENIED)
                return
            us = float(m.param2)
            self.per_rates[i][name] = self.rates_hz[name] if us == 0 else (0.0 if us < 0 else 1e6 / us)
            self._ack(i, cmd, MAV_RESULT_ACCEPTED)
        elif cmd == mavlink.MAV_CMD_DO_SET_MODE:
            want = self._mode_from(m)
            if want is None:
                self._ack(i, cmd, MAV_RESULT_DENIED)
                return
            if want == "offboard" and (ctl.t_stream is None or now - ctl.t_stream > PX4_OFFBOARD_LOSS_S):
                self._ack(i, cmd, MAV_RESULT_DENIED)  # PX4: no setpoint stream yet, OFFBOARD refused
                return
            ctl.mode = want
            self._ack(i, cmd, MAV_RESULT_ACCEPTED)
        elif cmd == mavlink.MAV_CMD_GUIDED_CHANGE_SPEED and ctl.guided():
            ctl.hold_speed_mps = float(m.param2)
        elif cmd == mavlink.MAV_CMD_GUIDED_CHANGE_ALTITUDE and ctl.guided():
            alt = float(m.z if hasattr(m, "z") else m.param7)
            ctl.hold_alt_m = alt
        elif cmd in (mavlink.MAV_CMD_GUIDED_CHANGE_SPEED, mavlink.MAV_CMD_GUIDED_CHANGE_ALTITUDE):
            ctl.ignored += 1
        else:
            self._ack(i, cmd, MAV_RESULT_UNSUPPORTED)

    def _mode_from(self, m: Any) -> str | None:
        if self.autopilot == "ardupilot":
            return next((k for k, v in ARDUPLANE_MODES.items() if v == int(m.param2)), None)
        main, sub = int(m.param2), int(m.param3)
        return next((k for k, (a, b) in PX4_MODES.items() if a == main and (b == sub or b == 0)), None)

    # ---- control ---------------------------------------------------------------------------------------
    def command_force(self, i: int, now: float) -> tuple[float, float, float]:
        """Specific-force command (trajectory frame) of vehicle i from its mode, setpoints and their ages."""
        ctl, x = self.controls[i], self.x[i]
        g, alt0 = self.g_mps2, self.origin.alt_m
        if not ctl.guided():
            return hold_force(x, ctl.hold_alt_m, ctl.hold_speed_mps, self.hold, g, alt0)
        if self.autopilot == "ardupilot":
            att_ok = ctl.t_attitude is not None and now - ctl.t_attitude < ARDUPLANE_GUIDED_TIMEOUT_S
            thr_ok = ctl.t_thrust is not None and now - ctl.t_thrust < ARDUPLANE_GUIDED_TIMEOUT_S
            if not (att_ok and thr_ok) and not ctl._falling_back:
                ctl.fallbacks += 1
            ctl._falling_back = not (att_ok and thr_ok)
            hx, hy, hz = hold_force(x, ctl.hold_alt_m, ctl.hold_speed_mps, self.hold, g, alt0)
            if not (att_ok or thr_ok):
                return hx, hy, hz
            ax, ay, az = attitude_force(ctl.roll_rad, ctl.pitch_rad, ctl.thrust, float(x[V]), float(x[THETA]),
                                        self.mapping)
            return (ax if thr_ok else hx), (ay if att_ok else hy), (az if att_ok else hz)
        # PX4 offboard
        fresh = ctl.t_offboard is not None and now - ctl.t_offboard < PX4_OFFBOARD_LOSS_S
        if not fresh:
            if not ctl._falling_back:
                ctl.fallbacks += 1
            ctl._falling_back = True
            return hold_force(x, ctl.hold_alt_m, ctl.hold_speed_mps, self.hold, g, alt0)
        ctl._falling_back = False
        if ctl.accel_ned_mps2 is not None:
            return self._accel_force(i, ctl.accel_ned_mps2)
        if ctl.target_ned_m is None:  # attitude offboard
            return attitude_force(ctl.roll_rad, ctl.pitch_rad, ctl.thrust, float(x[V]), float(x[THETA]),
                                  self.mapping)
        p_ned = ned_from_paper(x[:3])
        d = ctl.target_ned_m - p_ned
        chi_d = math.atan2(d[1], d[0])
        chi = -float(x[PSI])
        rate = self.hold.k_course_per_s * _wrap(chi_d - chi)
        return hold_force(x, alt0 - float(ctl.target_ned_m[2]), self.trim_speed_mps[i], self.hold, g, alt0,
                          course_rate_rps=rate)

    def _accel_force(self, i: int, a_ned: FloatArray) -> tuple[float, float, float]:
        """Kinematic NED acceleration -> trajectory-frame specific force (gravity added back)."""
        x = self.x[i]
        a_paper = paper_from_ned(np.asarray(a_ned, dtype=float))
        a_paper[1] += self.g_mps2
        c = trajectory_rotation(float(x[THETA]), float(x[PSI]))
        u = c @ a_paper
        return float(u[0]), float(u[1]), float(u[2])

    # ---- outbound --------------------------------------------------------------------------------------
    def _send(self, i: int, bufs: list[bytes]) -> None:
        link = self.links[i]
        if isinstance(link, UdpInLink) and self.gcs[i] is None:
            return  # nobody has spoken yet: nowhere to send
        link.write(bufs, self.gcs[i])

    def time_boot_ms(self) -> int:
        """Milliseconds since the server started."""
        return int((time.monotonic() - self._t_boot) * 1000) & 0xFFFFFFFF

    def _heartbeat(self, i: int) -> object:
        ctl, enc = self.controls[i], self.encoders[i]
        ap = MAV_AUTOPILOT_ARDUPILOTMEGA if self.autopilot == "ardupilot" else MAV_AUTOPILOT_PX4
        return enc.mav.heartbeat_encode(MAV_TYPE_FIXED_WING, ap,
                                        MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | MAV_MODE_FLAG_SAFETY_ARMED,
                                        custom_mode(self.autopilot, ctl.mode), MAV_STATE_ACTIVE)

    def _telemetry(self, i: int, name: str) -> object:
        enc, x = self.encoders[i], self.x[i]
        tb = self.time_boot_ms()
        p_ned = ned_from_paper(x[:3])
        v, gam, psi = float(x[V]), float(x[THETA]), float(x[PSI])
        chi = -psi
        v_ned = v * np.array([math.cos(gam) * math.cos(chi), math.cos(gam) * math.sin(chi), -math.sin(gam)])
        tel = self.fleet.telemetry()
        phi = float(tel.phi_rad[i]) if tel is not None and tel.phi_rad is not None else 0.0
        alpha = float(tel.alpha_rad[i]) if tel is not None and tel.alpha_rad is not None else 0.0
        hdg_deg = math.degrees(chi) % 360.0
        if name == "GLOBAL_POSITION_INT":
            lat, lon, alt = geodetic_from_ned(p_ned, self.origin)
            return enc.mav.global_position_int_encode(
                tb, int(round(float(lat) * 1e7)), int(round(float(lon) * 1e7)), int(round(float(alt) * 1000)),
                int(round(float(x[1]) * 1000)), *(int(round(c * 100)) for c in v_ned), int(hdg_deg * 100) % 36000)
        if name == "ATTITUDE":
            # pitch from the flight path and alpha (the fleet reports phi and alpha, not theta); yaw = course
            return enc.mav.attitude_encode(tb, phi, gam + alpha * math.cos(phi), _wrap(chi), 0.0, 0.0, 0.0)
        if name == "VFR_HUD":
            v_air = float(np.linalg.norm(v_ned - self.fleet.wind_ned_mps))
            thr = float(tel.throttle_norm[i]) if tel is not None and tel.throttle_norm is not None else 0.0
            return enc.mav.vfr_hud_encode(v_air, v, int(hdg_deg), int(round(thr * 100)),
                                          float(x[1]) + self.origin.alt_m, float(-v_ned[2]))
        return self._heartbeat(i)

    def publish(self, now: float) -> None:
        """Send every telemetry message whose slot has come."""
        for i in range(self.n):
            enc, due = self.encoders[i], self.next_send[i]
            enc.advance_signing_clock(time.time())
            bufs = []
            for name, hz in self.per_rates[i].items():
                if hz <= 0 or now < due[name]:
                    continue
                period = 1.0 / hz
                due[name] = max(due[name] + period, now - period / 2) if due[name] else now + period
                bufs.append(enc.pack(self._telemetry(i, name)))
            if bufs:
                self._send(i, bufs)

    # ---- loop ------------------------------------------------------------------------------------------
    def tick(self, now: float) -> None:
        """One step: receive, command, fly dt (once started), publish."""
        self.poll(now)
        if self.started:
            u = np.array([self.command_force(i, now) for i in range(self.n)])
            self.x = self.fleet.step(u, self.dt_s)
            self.u_last = u
            self.sim_time_s += self.dt_s
        self.publish(now)

    def serve(self, duration_s: float | None = None) -> None:
        """Tick at ``step_hz`` of wall time until ``duration_s`` of wall time (None: until interrupted).

        A late tick (the host stalled) re-anchors the clock instead of flying a burst; raises VehicleFault.
        """
        wall0 = time.monotonic()
        k = 0
        while duration_s is None or time.monotonic() - wall0 < duration_s:
            deadline = wall0 + k * self.dt_s
            now = time.monotonic()
            if deadline > now:
                time.sleep(deadline - now)
            elif now - deadline > 0.25:
                wall0 += now - deadline  # stalled: do not fly a burst to catch up
            self.tick(time.monotonic())
            k += 1

    def status(self) -> str:
        """One line per vehicle: mode, setpoints accepted / ignored, fallbacks and inbound counters."""
        lines = []
        for i in range(self.n):
            ctl, c = self.controls[i], self.counters[i]
            lines.append(f"sysid {self.sysids[i]}: mode {ctl.mode}, {ctl.setpoints} setpoints, {ctl.ignored} "
                         f"ignored, {ctl.fallbacks} fallbacks; received {c.rx_messages}, rejected {c.rx_rejected}, "
                         f"bad signature {c.rx_bad_signature}, bad {c.rx_bad}, dropped {c.rx_dropped}")
        return "\n".join(lines)

    def close(self) -> None:
        """Close links and JSBSim."""
        for link in self.links:
            link.close()
        self.links = []
        if hasattr(self, "fleet"):
            self.fleet.close()
