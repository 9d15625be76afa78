"""Formation guidance in the loop with MAVLink vehicles: formflight as the formation computer.

:class:`GuideSession` reads every vehicle's telemetry (HEARTBEAT, GLOBAL_POSITION_INT, ATTITUDE, VFR_HUD) through
a :class:`sim.mavlink.stream.FormationStreamer`, estimates each state in the scenario frame at ``[origin]``
(V, theta, psi from the NED ground velocity, position dead-reckoned over the telemetry age), runs the same
leader reference, PPFC/DSFC and saturation as ``formflight run`` (the functions of :mod:`sim.runner` and
:mod:`guidance`) at the scenario rate paced to wall time, and sends the setpoints through the profiles.

Safety: a vehicle whose telemetry is older than ``telemetry_timeout_s`` gets no setpoints (its autopilot falls
back as documented: ArduPlane 3 s, PX4 COM_OF_LOSS_T); separation below ``collision_distance_m``, a terrain
strike or a vehicle outside the map box stops guidance for all. It never arms and changes modes only when asked.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from guidance.frames import trajectory_rotation
from guidance.leader import LeaderTrackingParams, leader_command_floats, reference_feedforward, sample_reference
from guidance.performance import Funnel
from guidance.relative import LeaderInfo, relative_state
from guidance.saturation import saturate, saturate_one
from sim.checks import collision, named_uav, terrain_strike
from sim.frames import GeoOrigin
from sim.mavlink._pymav import mavlink
from sim.mavlink.config import AttitudeMapping, MavlinkConfig
from sim.mavlink.convert import SetpointBatch, convert
from sim.mavlink.encode import is_slow_tick, tick_messages
from sim.mavlink.link import LinkError
from sim.mavlink.stream import FormationStreamer, HeartbeatTimeout
from sim.mavlink.vehicle import MAV_AUTOPILOT_ARDUPILOTMEGA, MAV_AUTOPILOT_PX4, STREAMS, mode_name
from sim.metrics import summarize
from sim.mission import Mission, build_mission, commands_not_flown
from sim.results import CommandEvent, PlanSummary, Requirements, RunSummary, SimResult
from sim.runner import RunOutput, desired_setpoints, envelope_bounds, make_controller, requirements_for
from sim.scenario import Scenario, ScenarioError
from sim.state import PSI, THETA, FloatArray, Outcome, SetpointFrame, V

LEADER_MODES = ("guided", "observed")
#: pre-flight warns when a guided leader is farther than this from its reference's start [m]
LEADER_START_WARN_M = 50.0
#: the mode each profile needs, by the vehicle's autopilot
_NEEDED = {"ardupilot": "guided", "px4": "offboard", "px4-attitude": "offboard"}
MAV_RESULT_ACCEPTED = 0


class PreflightError(RuntimeError):
    """A vehicle is not ready (no heartbeat, wrong autopilot or mode); the message says what to do."""


@dataclass(frozen=True, slots=True)
class GuideOptions:
    """How :class:`GuideSession` flies.

    leader : "guided" (formflight flies the leader along the reference too) or "observed" (it flies its own
        mission; only followers are guided on its observed state).
    telemetry_timeout_s : a vehicle whose newest GLOBAL_POSITION_INT is older gets no setpoints.
    heartbeat_timeout_s : pre-flight wait for every vehicle's HEARTBEAT.
    telemetry_hz : rate requested for GLOBAL_POSITION_INT (ATTITUDE and VFR_HUD at a quarter of it).
    rate_check_s : how long pre-flight measures the telemetry rates to see whether the requests were honoured.
    set_mode : switch vehicles to GUIDED / OFFBOARD (PX4: after the setpoint stream has run 1 s).
    box_margin_m : the map box grown by this on every side is where vehicles may fly.
    dead_reckon : advance each received position by its velocity over the telemetry age.
    """

    leader: str = "guided"
    telemetry_timeout_s: float = 1.0
    heartbeat_timeout_s: float = 10.0
    telemetry_hz: float | None = None
    rate_check_s: float = 1.0
    set_mode: bool = False
    box_margin_m: float = 100.0
    dead_reckon: bool = True

    def __post_init__(self) -> None:
        if self.leader not in LEADER_MODES:
            raise ValueError(f"--leader {self.leader!r} must be one of {', '.join(LEADER_MODES)}")
        for name in ("telemetry_timeout_s", "heartbeat_timeout_s", "rate_check_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name}={getattr(self, name)!r} must be > 0")
        if self.telemetry_hz is not None and not 0 < self.telemetry_hz <= 100:
            raise ValueError(f"telemetry_hz={self.telemetry_hz!r} must lie in (0, 100] Hz")
        if not self.box_margin_m >= 0:
            raise ValueError(f"box_margin_m={self.box_margin_m!r} must be >= 0")


@dataclass(frozen=True, slots=True)
class GuideEvent:
    """Something that happened to one vehicle (or to all: uav None) during guidance, at guidance time t_s."""

    t_s: float
    uav: int | None
    sysid: int | None
    kind: str  # telemetry_lost | telemetry_resumed | leader_lost | stopped | rates_not_honoured | mode_set
    detail: str

    def to_json(self) -> dict[str, Any]:
        """The summary.json ``guide.events`` entry."""
        return {"t_s": round(self.t_s, 4), "uav": self.uav, "sysid": self.sysid, "kind": self.kind,
                "detail": self.detail}


@dataclass(slots=True)
class VehicleTrack:
    """The newest telemetry of one vehicle (times are monotonic seconds of receipt)."""

    sysid: int
    autopilot: int | None = None
    custom_mode: int | None = None
    t_heartbeat: float | None = None
    t_position: float | None = None
    p_paper_m: FloatArray | None = None
    v_paper_mps: FloatArray | None = None
    airspeed_mps: float = math.nan
    phi_rad: float = math.nan
    pitch_rad: float = math.nan
    counts: dict[str, int] = field(default_factory=dict)
    acks: dict[int, int] = field(default_factory=dict)
    stale: bool = False
    setpoint_ticks: int = 0
    withheld_ticks: int = 0
    max_age_s: float = 0.0
    clock_offset_s: float | None = None
    last_boot_s: float = 0.0

    def sample_time(self, boot_s: float, now: float) -> float:
        """When the vehicle took a sample stamped ``boot_s`` (its time_boot_ms), on our monotonic clock.

        The clock offset is the smallest (receipt - stamp) seen (the minimum-delay estimate), so the age counts
        the time a message waited in transit and in the socket buffer, not only since the last poll; a stamp
        that goes back (a reboot) restarts the estimate.
        """
        off = now - boot_s
        if self.clock_offset_s is None or boot_s < self.last_boot_s or off < self.clock_offset_s:
            self.clock_offset_s = off
        self.last_boot_s = boot_s
        return min(now, boot_s + self.clock_offset_s)

    @property
    def mode(self) -> str:
        """Mode name from the newest HEARTBEAT."""
        if self.autopilot is None or self.custom_mode is None:
            return "unknown"
        return mode_name(self.autopilot, self.custom_mode)

    @property
    def autopilot_name(self) -> str:
        """'ardupilot', 'px4' or 'other'."""
        return {MAV_AUTOPILOT_ARDUPILOTMEGA: "ardupilot", MAV_AUTOPILOT_PX4: "px4"}.get(self.autopilot or -1, "other")

    def state(self, now: float, dead_reckon: bool) -> tuple[FloatArray, float]:
        """(6,) paper-frame state at ``now`` and the telemetry age [s] (inf when none arrived)."""
        if self.t_position is None or self.p_paper_m is None or self.v_paper_mps is None:
            return np.full(6, np.nan), math.inf
        age = now - self.t_position
        v = self.v_paper_mps
        p = self.p_paper_m + (v * age if dead_reckon else 0.0)
        speed = float(np.linalg.norm(v))
        theta = math.asin(max(-1.0, min(1.0, v[1] / speed))) if speed > 1e-6 else 0.0
        psi = -math.atan2(v[2], v[0])  # paper psi: positive left; z is east
        return np.array([p[0], p[1], p[2], speed, theta, psi]), age


def update_track(tr: VehicleTrack, m: Any, now: float, origin: GeoOrigin) -> None:
    """Fold one received message (pymavlink) into a vehicle's track; ``now`` is its monotonic receipt time."""
    kind = m.get_type()
    tr.counts[kind] = tr.counts.get(kind, 0) + 1
    if kind == "HEARTBEAT":
        if m.autopilot != 8:  # not another ground station / onboard controller
            tr.autopilot, tr.custom_mode, tr.t_heartbeat = int(m.autopilot), int(m.custom_mode), now
    elif kind == "GLOBAL_POSITION_INT":
        # sim.frames.ned_from_geodetic and paper_from_ned written out on floats (numpy costs ~50 us per message)
        r_m, r_n = origin.radii_m()
        north = math.radians(m.lat / 1e7 - origin.lat_deg) * r_m
        east = math.radians(m.lon / 1e7 - origin.lon_deg) * r_n * math.cos(math.radians(origin.lat_deg))
        tr.p_paper_m = np.array((north, m.alt / 1000.0 - origin.alt_m, east))
        tr.v_paper_mps = np.array((m.vx / 100.0, -m.vz / 100.0, m.vy / 100.0))
        tr.t_position = tr.sample_time(m.time_boot_ms / 1000.0, now)
    elif kind == "ATTITUDE":
        tr.phi_rad, tr.pitch_rad = float(m.roll), float(m.pitch)
    elif kind == "VFR_HUD":
        tr.airspeed_mps = float(m.airspeed)
    elif kind == "COMMAND_ACK":
        tr.acks[int(m.command)] = int(m.result)


@dataclass(frozen=True, slots=True)
class GuideReport:
    """What a guided flight produced: the run record (as ``formflight run``'s) plus the guide's own record."""

    run: RunOutput
    events: tuple[GuideEvent, ...]
    guide: dict[str, Any]  # the summary.json "guide" record (JSON boundary)


class GuideSession:
    """The formation computer for one scenario and its vehicles (one endpoint per UAV or one shared).

    Parameters
    ----------
    scn : the scenario (formations, schedule, controller, limits, origin, map).
    endpoints : one endpoint for all vehicles or one per UAV in row order (leader first).
    cfg : the MAVLink stream configuration (profile, sysids: vehicle k has sysid ``cfg.sysid_base + k``).
    key : signing key (inbound must be signed with it; outbound signed) or None.
    """

    def __init__(self, scn: Scenario, endpoints: Sequence[str], cfg: MavlinkConfig, opts: GuideOptions, *,
                 key: bytes | None = None, allow_remote: bool = False, mission: Mission | None = None) -> None:
        self.scn, self.cfg, self.opts = scn, cfg, opts
        self.n = scn.n_followers + 1
        self.mission = mission or build_mission(scn)
        self.streamer = FormationStreamer(endpoints, cfg, scn.geo_origin(), self.n, key=key,
                                          allow_remote=allow_remote)
        self.sysids = cfg.vehicle_sysids(self.n)
        self.index = {s: i for i, s in enumerate(self.sysids)}
        self.tracks = [VehicleTrack(s) for s in self.sysids]
        self.events: list[GuideEvent] = []
        self.not_honoured: list[int] = []
        self.measured_hz: list[float] = [0.0] * self.n
        self.latency_s: list[float] = []
        #: distance of a guided leader from its reference's start at pre-flight [m]
        self.leader_offset_m = math.nan
        #: pre-flight warnings (rates not honoured), kept even when pre-flight then fails
        self.warnings: list[str] = []
        self._origin = scn.geo_origin()
        self.telemetry_hz = opts.telemetry_hz or min(50.0, 1.0 / scn.scenario.dt_s)

    # ---- telemetry -------------------------------------------------------------------------------------
    def receive(self) -> float:
        """Poll every link and update the tracks; returns the monotonic time of the read."""
        msgs = self.streamer.poll()
        now = time.monotonic()
        for m in msgs:
            i = self.index.get(m.get_srcSystem())  # type: ignore[attr-defined]
            if i is None:
                continue
            self._update(self.tracks[i], m, now)
        return now

    def _update(self, tr: VehicleTrack, m: Any, now: float) -> None:
        update_track(tr, m, now, self._origin)

    def _send_command(self, i: int, command: int, *params: float) -> None:
        enc = self.streamer.encoders[i]
        p = [*params, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0][:7]
        msg = enc.mav.command_long_encode(enc.target_system, enc.target_component, command, 0, *p)
        self.streamer.write_packets({i: [("COMMAND_LONG", enc.pack(msg))]})

    def _request_rates(self, i: int) -> None:
        hz = self.telemetry_hz
        # the state estimate needs only GLOBAL_POSITION_INT at the guidance rate; ATTITUDE and VFR_HUD are
        # recorded, at a quarter of it (parsing a message costs ~25 us, most of the loop's latency)
        for name, rate in (("GLOBAL_POSITION_INT", hz), ("ATTITUDE", max(1.0, hz / 4)), ("VFR_HUD", max(1.0, hz / 4))):
            self._send_command(i, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, float(STREAMS[name]), 1e6 / rate)

    def guided_uavs(self) -> list[int]:
        """UAVs formflight sends setpoints to (all, or the followers with an observed leader)."""
        return list(range(self.n)) if self.opts.leader == "guided" else list(range(1, self.n))

    # ---- pre-flight ------------------------------------------------------------------------------------
    def preflight(self) -> list[str]:
        """Wait for heartbeats, request rates and check them, check (or set) the modes; returns warnings.

        Raises :class:`PreflightError` (nothing has been sent but heartbeats, rate requests and, with
        ``set_mode``, the mode switch and its hold stream).
        """
        s, o = self.streamer, self.opts
        t_end = time.monotonic() + o.heartbeat_timeout_s
        requested: set[int] = set()
        while True:
            now = time.monotonic()
            s.heartbeat_if_due(now)
            self.receive()
            for i, tr in enumerate(self.tracks):
                if tr.t_heartbeat is not None and i not in requested:
                    self._request_rates(i)
                    requested.add(i)
            missing = [i for i, tr in enumerate(self.tracks) if tr.t_heartbeat is None]
            if not missing:
                break
            if now >= t_end:
                i = missing[0]
                more = f" (and {len(missing) - 1} more)" if len(missing) > 1 else ""
                sig = (f"; {s.report.rx_bad_signature} messages failed the signature check: same key on both "
                       "sides?" if s.signing is not None else "")
                raise HeartbeatTimeout(
                    f"no autopilot HEARTBEAT from sysid {self.sysids[i]} on '{s.link_of[i].endpoint.text}' "
                    f"within {o.heartbeat_timeout_s:g} s{more}: is the vehicle running with SYSID_THISMAV / "
                    f"MAV_SYS_ID = {self.sysids[i]} and talking to this endpoint{sig}")
            time.sleep(0.005)
        # measure the telemetry rates the vehicles now send
        base = [tr.counts.get("GLOBAL_POSITION_INT", 0) for tr in self.tracks]
        t0 = time.monotonic()
        t_stop = t0 + 0.3 + o.rate_check_s
        while time.monotonic() < t_stop:
            s.heartbeat_if_due(time.monotonic())
            self.receive()
            if time.monotonic() - t0 < 0.3:  # let the new rates take effect
                base = [tr.counts.get("GLOBAL_POSITION_INT", 0) for tr in self.tracks]
            time.sleep(0.005)
        warnings = self.warnings
        for i, tr in enumerate(self.tracks):
            self.measured_hz[i] = (tr.counts.get("GLOBAL_POSITION_INT", 0) - base[i]) / o.rate_check_s
            ack = tr.acks.get(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL)
            if ack != MAV_RESULT_ACCEPTED or self.measured_hz[i] < 0.6 * self.telemetry_hz:
                self.not_honoured.append(self.sysids[i])
                ack_text = "no COMMAND_ACK" if ack is None else f"COMMAND_ACK result {ack}"
                warnings.append(
                    f"sysid {self.sysids[i]} did not honour MAV_CMD_SET_MESSAGE_INTERVAL ({ack_text}; "
                    f"GLOBAL_POSITION_INT at {self.measured_hz[i]:.1f} Hz, asked {self.telemetry_hz:g} Hz): "
                    "raise its stream rates (ArduPilot SRn_POSITION / SRn_EXTRA1, PX4 'mavlink stream')")
        if self.opts.leader == "guided":
            p_ref, _, _ = sample_reference(self.mission.reference, np.zeros(1))
            x_l, _ = self.tracks[0].state(time.monotonic(), self.opts.dead_reckon)
            self.leader_offset_m = float(np.linalg.norm(x_l[:3] - p_ref[0])) if np.isfinite(x_l).all() else math.nan
            if not self.leader_offset_m <= LEADER_START_WARN_M:
                warnings.append(
                    f"the leader (sysid {self.sysids[0]}) is {self.leader_offset_m:.0f} m from the start of the "
                    f"reference it will be flown along (the scenario's leader.position_m in the [origin] frame): "
                    "bring it there first, or use --leader observed")
        if self.not_honoured:
            self.events.append(GuideEvent(0.0, None, None, "rates_not_honoured",
                                          f"sysids {self.not_honoured} did not honour the requested rates"))
        self._check_modes()
        return warnings

    def _wrong_modes(self) -> list[tuple[int, str]]:
        """(UAV, what is wrong) of every guided UAV not in the mode its profile needs."""
        out = []
        prof = self.cfg.profile
        for i in self.guided_uavs():
            tr = self.tracks[i]
            ap = tr.autopilot_name
            if prof in _NEEDED:
                want_ap = "ardupilot" if prof == "ardupilot" else "px4"
                if ap != want_ap:
                    out.append((i, f"is a {ap} autopilot; --profile {prof} is for {want_ap}"))
                    continue
                need = _NEEDED[prof]
            else:  # raw: companion code; the vehicle must accept external setpoints
                need = "guided" if ap == "ardupilot" else "offboard"
            if tr.mode != need:
                out.append((i, f"is in {tr.mode.upper()}, not {need.upper()}"))
        return out

    def _check_modes(self) -> None:
        wrong = self._wrong_modes()
        if not wrong:
            return
        if any("autopilot;" in why for _, why in wrong):
            i, why = next((i, w) for i, w in wrong if "autopilot;" in w)
            raise PreflightError(f"sysid {self.sysids[i]} {why}: pick the matching --profile")
        if not self.opts.set_mode:
            i, why = wrong[0]
            others = [self.sysids[j] for j, _ in wrong[1:]]
            more = f" (and {len(others)} more: sysids {others})" if others else ""
            if "OFFBOARD" in why:
                todo = ("PX4 enters OFFBOARD only while setpoints stream: pass --set-mode (formflight streams "
                        "hold setpoints for 1 s, then switches), or switch it yourself while a stream runs")
            else:
                todo = "switch it to GUIDED (MAVProxy: 'mode GUIDED') or pass --set-mode"
            raise PreflightError(f"sysid {self.sysids[i]} {why}{more}: {todo}; formflight never changes modes "
                                 "on its own; nothing was sent")
        self._set_modes([i for i, _ in wrong])

    def _hold_frame(self, now: float) -> SetpointFrame:
        """Straight and level at the current states: what is streamed before a PX4 OFFBOARD switch."""
        x = np.array([tr.state(now, self.opts.dead_reckon)[0] for tr in self.tracks])
        g = self.scn.g_mps2
        u = np.zeros((self.n, 3))
        u[:, 1] = g
        c = trajectory_rotation(x[:, THETA] * 0.0, x[:, PSI])
        v_des = c[:, 0, :] * x[:, V][:, None]
        return SetpointFrame(0.0, x, u, x[:, :3].copy(), v_des)

    def _set_modes(self, uavs: list[int]) -> None:
        s = self.streamer
        px4 = self.cfg.profile != "ardupilot" and any(self.tracks[i].autopilot_name == "px4" for i in uavs)
        t_switch = time.monotonic() + (1.0 if px4 else 0.0)
        t_end = t_switch + 3.0
        sent = False
        while True:
            now = time.monotonic()
            s.heartbeat_if_due(now)
            self.receive()
            if px4:  # PX4 refuses OFFBOARD unless setpoints already stream: stream hold setpoints at 10 Hz
                conv = convert(SetpointBatch.from_frame(self._hold_frame(now)), self.cfg, self._origin)
                self._send_setpoints(conv, uavs, s.time_boot_ms(), slow=False)
            if not sent and now >= t_switch:
                for i in uavs:
                    tr = self.tracks[i]
                    if tr.autopilot_name == "px4":
                        self._send_command(i, mavlink.MAV_CMD_DO_SET_MODE, 1.0, 6.0, 0.0)
                    else:
                        self._send_command(i, mavlink.MAV_CMD_DO_SET_MODE, 1.0, 15.0)
                sent = True
            wrong = [i for i, _ in self._wrong_modes() if i in uavs]
            if sent and not wrong:
                for i in uavs:
                    self.events.append(GuideEvent(0.0, i, self.sysids[i], "mode_set",
                                                  f"switched to {self.tracks[i].mode.upper()} (--set-mode)"))
                return
            if now > t_end:
                i = wrong[0]
                raise PreflightError(f"sysid {self.sysids[i]} did not switch to the needed mode within 3 s "
                                     f"(still {self.tracks[i].mode.upper()}, DO_SET_MODE result "
                                     f"{self.tracks[i].acks.get(mavlink.MAV_CMD_DO_SET_MODE)}); switch it by hand")
            time.sleep(0.1 if px4 else 0.02)

    def _send_setpoints(self, conv: Any, uavs: Sequence[int], time_boot_ms: int, slow: bool) -> None:
        s = self.streamer
        per_uav: dict[int, list[tuple[str, bytes]]] = {}
        for i in uavs:
            enc = s.encoders[i]
            per_uav[i] = [(m.get_type(), enc.pack(m))  # type: ignore[attr-defined]
                          for m in tick_messages(conv, 0, i, enc, self.cfg, time_boot_ms, slow)]
        s.write_packets(per_uav)

    # ---- the guidance loop -----------------------------------------------------------------------------
    def fly(self, duration_s: float | None = None) -> GuideReport:
        """Guide the formation for the mission's duration (or ``duration_s``) at the scenario rate, paced.

        Returns the records; KeyboardInterrupt and LinkError propagate after the links are quiet.
        """
        scn, opts, s = self.scn, self.opts, self.streamer
        g = scn.g_mps2
        dt = scn.scenario.dt_s
        dur = self.mission.duration_s if duration_s is None else min(duration_s, self.mission.duration_s)
        n_steps = int(round(dur / dt)) + 1
        limits = scn.overload_limits()
        track = LeaderTrackingParams(scn.leader.tracking_kp_per_s2, scn.leader.tracking_kd_per_s)
        ctrl = make_controller(scn)
        funnel_params = scn.controller.ppfc.funnel_params()
        tables = {k: np.asarray(v.offsets_m, dtype=float) for k, v in scn.formations.tables().items()}
        names = tuple(tables)
        n, nf = self.n, self.n - 1
        guided = set(self.guided_uavs())
        rec_x = np.full((n_steps, n, 6), np.nan)
        rec_u = np.zeros((n_steps, n, 3))
        rec_raw = np.zeros((n_steps, n, 3))
        rec_pd = np.zeros((n_steps, n, 3))
        rec_vd = np.zeros((n_steps, n, 3))
        rec_e = np.zeros((n_steps, nf, 3))
        rec_lo = np.zeros((n_steps, nf, 3))
        rec_up = np.zeros((n_steps, nf, 3))
        rec_f = np.zeros(n_steps, dtype=np.int16)
        rec_age = np.full((n_steps, n), np.nan)
        rec_air = np.full((n_steps, n), np.nan)
        rec_phi = np.full((n_steps, n), np.nan)
        rec_sent = np.zeros((n_steps, n))
        commands = list(self.mission.commands)
        next_cmd = 0
        slots = np.asarray(scn.initial_offsets_m(), dtype=float)
        f_idx = names.index(scn.followers.initial) if scn.followers.initial in names else -1
        funnels: list[tuple[int, Funnel]] = []
        cmd_events: list[CommandEvent] = []
        outcome, detail, fault_uav = Outcome.COMPLETED, "", None
        terrain = scn.terrain_map()
        coll = scn.formations.collision_distance_m
        m = opts.box_margin_m
        box = (terrain.x_range_m[0] - m, terrain.x_range_m[1] + m, terrain.z_range_m[0] - m, terrain.z_range_m[1] + m)
        ref_p, ref_v, ref_a = sample_reference(self.mission.reference, np.arange(n_steps, dtype=np.float64) * dt)
        ff = reference_feedforward(ref_p, ref_v, ref_a, track, g).tolist()
        w_obs = [0.0, 0.0]  # observed leader theta_dot, psi_dot (filtered)
        prev_l: tuple[float, float] | None = None
        tau_obs = 0.3
        leader_lost = False
        cpu0, wall0 = time.process_time(), time.perf_counter()
        mono0 = time.monotonic()
        k_end = n_steps
        late_ticks = 0
        try:
            for k in range(n_steps):
                t = k * dt
                deadline = mono0 + t
                now = time.monotonic()
                if deadline > now:
                    time.sleep(deadline - now)
                elif now - deadline > max(dt, 0.05):
                    late_ticks += 1
                s.heartbeat_if_due(time.monotonic())
                t_read = time.monotonic()  # latency: from taking the telemetry off the sockets to the last send
                now = self.receive()
                x = np.empty((n, 6))
                for i, tr in enumerate(self.tracks):
                    x[i], age = tr.state(now, opts.dead_reckon)
                    rec_age[k, i] = age
                    rec_air[k, i], rec_phi[k, i] = tr.airspeed_mps, tr.phi_rad
                    tr.max_age_s = max(tr.max_age_s, age) if math.isfinite(age) else tr.max_age_s
                    stale = not age <= opts.telemetry_timeout_s
                    if stale != tr.stale:
                        tr.stale = stale
                        kind = "telemetry_lost" if stale else "telemetry_resumed"
                        what = (f"telemetry {age:.2f} s old (timeout {opts.telemetry_timeout_s:g} s): setpoints "
                                "stopped" if stale else "telemetry fresh again: setpoints resumed")
                        self.events.append(GuideEvent(round(t, 9), i, self.sysids[i], kind, what))
                if not np.isfinite(x).all():
                    bad = int(np.argmax(~np.isfinite(x).all(axis=1)))
                    outcome, detail, fault_uav = Outcome.DIVERGED, f"UAV {bad} (sysid {self.sysids[bad]}): no " \
                        "position telemetry", bad
                    k_end = k
                    break
                if self.tracks[0].stale != leader_lost:
                    leader_lost = self.tracks[0].stale
                    if leader_lost:
                        self.events.append(GuideEvent(round(t, 9), 0, self.sysids[0], "leader_lost",
                                                      "leader telemetry lost: setpoints to every UAV withheld"))
                x0l = x[0].tolist()
                th_l, ps_l, v_l = x0l[THETA], x0l[PSI], x0l[V]
                c_l = trajectory_rotation(th_l, ps_l)
                ct_l = math.cos(th_l)
                if opts.leader == "guided":
                    u_l_raw = leader_command_floats(ff[k], x0l, th_l, ps_l, v_l, track)
                    u_l_sat = saturate_one(u_l_raw, th_l, limits)
                    th_dot, ps_dot = (u_l_sat[1] - g * ct_l) / v_l, -u_l_sat[2] / (v_l * ct_l)
                else:  # the leader's rates from its observed angles (first-order filtered differences)
                    if prev_l is not None:
                        a = dt / (tau_obs + dt)
                        dpsi = (ps_l - prev_l[1] + math.pi) % (2 * math.pi) - math.pi
                        w_obs[0] += a * ((th_l - prev_l[0]) / dt - w_obs[0])
                        w_obs[1] += a * (dpsi / dt - w_obs[1])
                    prev_l = (th_l, ps_l)
                    th_dot, ps_dot = w_obs
                    u_l_raw = (g * math.sin(th_l), v_l * th_dot + g * ct_l, -ps_dot * v_l * ct_l)
                    u_l_sat = u_l_raw
                leader = LeaderInfo(x[0, :3].copy(), v_l, th_l, ps_l, th_dot, ps_dot, c_l)
                rel = relative_state(leader, x[1:], g)
                while next_cmd < len(commands) and commands[next_cmd].t_s <= t + 1e-9:
                    cmd = commands[next_cmd]
                    slots = tables[cmd.formation]
                    f_idx = names.index(cmd.formation)
                    ctrl.command_formation(t, slots, rel)
                    funnels.append((k, Funnel.start(rel.x1_m - slots, t, funnel_params)))
                    cmd_events.append(CommandEvent(round(t, 9), cmd.formation, cmd.deadline_s))
                    next_cmd += 1
                if next_cmd == 0:
                    raise ScenarioError("schedule: no formation command at t = 0; add [[schedule]] t_s = 0.0")
                out = ctrl.step(t, dt, rel)
                u = np.empty((n, 3))
                u[0] = u_l_sat
                rec_raw[k, 0] = u_l_raw
                rec_raw[k, 1:] = out.u_mps2
                if nf:
                    trig = rel.trig_f
                    u[1:] = saturate(out.u_mps2, x[1:, THETA], limits, None if trig is None else (trig[1], trig[0]))
                rec_x[k], rec_u[k], rec_e[k], rec_f[k] = x, u, out.e1_m, f_idx
                desired_setpoints(rec_pd[k:k + 1], rec_vd[k:k + 1], rec_x[k:k + 1],
                                  np.array([[th_dot, ps_dot]]), ref_p[k:k + 1], ref_v[k:k + 1], slots[None])
                # safety for all before anything is sent
                strike = terrain_strike(terrain, x, k * dt)
                hit = collision(x, coll, k * dt)
                out_i = next((i for i in range(n) if not (box[0] <= x[i, 0] <= box[1] and box[2] <= x[i, 2] <= box[3])),
                             None)
                if strike or hit or out_i is not None:
                    if hit:
                        outcome, detail, fault_uav = Outcome.COLLISION, hit, named_uav(hit)
                    elif strike:
                        outcome, detail, fault_uav = Outcome.TERRAIN_STRIKE, strike, named_uav(strike)
                    elif out_i is not None:
                        outcome, detail, fault_uav = (Outcome.DIVERGED, f"UAV {out_i} (sysid {self.sysids[out_i]}) "
                                                      f"left the map box (margin {m:g} m)", out_i)
                    self.events.append(GuideEvent(round(t, 9), None, None, "stopped",
                                                  f"{detail}: guidance stopped for all"))
                    k_end = k + 1
                    break
                send = [i for i in guided if not self.tracks[i].stale and not leader_lost]
                if send:
                    frame = SetpointFrame(t, rec_x[k], rec_u[k], rec_pd[k], rec_vd[k])
                    conv = convert(SetpointBatch.from_frame(frame), self.cfg, self._origin)
                    s.report.add_clamps(conv, 0)
                    slow = is_slow_tick(t, None if k == 0 else t - dt, self.cfg.slow_rate_hz)
                    self._send_setpoints(conv, send, s.time_boot_ms(), slow=slow)
                    self.latency_s.append(time.monotonic() - t_read)
                for i in guided:
                    tr = self.tracks[i]
                    if i in send:
                        tr.setpoint_ticks += 1
                        rec_sent[k, i] = 1.0
                    else:
                        tr.withheld_ticks += 1
        finally:
            wall = time.perf_counter() - wall0
            cpu = time.process_time() - cpu0
        k_end = max(k_end, 1)
        envelope_bounds(rec_lo, rec_up, funnels, k_end, dt)
        ks = slice(0, k_end)
        result = SimResult(
            t_s=np.arange(k_end, dtype=np.float64) * dt, x=rec_x[ks], u_cmd_mps2=rec_u[ks], u_raw_mps2=rec_raw[ks],
            p_des_m=rec_pd[ks], v_des_mps=rec_vd[ks], err_m=rec_e[ks], bound_lo_m=rec_lo[ks], bound_up_m=rec_up[ks],
            formation_index=rec_f[ks], formation_names=names, events=tuple(cmd_events),
            extra={"telemetry_age_s": rec_age[ks], "airspeed_mps": rec_air[ks], "phi_rad": rec_phi[ks],
                   "setpoint_sent": rec_sent[ks]},
        )
        summary: RunSummary = summarize(
            result, scn, terrain=terrain, outcome=outcome, detail=detail, fault_uav=fault_uav,
            model=f"mavlink-{self.cfg.profile}", controller=ctrl.name, wall_time_s=wall,
            sim_time_s=(k_end - 1) * dt, formation_command_times_s=tuple(c.t_s for c in self.mission.commands),
            funnel_resets=int(getattr(ctrl, "n_resets", 0)),
            plan=None if self.mission.plan is None else PlanSummary.from_plan(self.mission.plan),
            requirements=guide_requirements(scn),
            commands_not_flown=commands_not_flown(self.mission, len(cmd_events)),
        )
        lat = np.asarray(self.latency_s) * 1e6 if self.latency_s else np.zeros(1)
        guide = {
            "profile": self.cfg.profile,
            "leader": opts.leader,
            "endpoints": [link.endpoint.text for link in s.link_of],
            "sysids": list(self.sysids),
            "telemetry_timeout_s": opts.telemetry_timeout_s,
            "telemetry_hz_requested": self.telemetry_hz,
            "rates_not_honoured": list(self.not_honoured),
            "leader_start_offset_m": None if math.isnan(self.leader_offset_m) else round(self.leader_offset_m, 2),
            "late_ticks": late_ticks,
            "latency_us": {"p50": round(float(np.percentile(lat, 50)), 1),
                           "p99": round(float(np.percentile(lat, 99)), 1), "max": round(float(lat.max()), 1)},
            "cpu_share": round(cpu / wall, 4) if wall > 0 else None,
            "events": [e.to_json() for e in self.events],
            "vehicles": [
                {"uav": i, "sysid": tr.sysid, "autopilot": tr.autopilot_name, "mode": tr.mode,
                 "telemetry_hz_measured": round(self.measured_hz[i], 2), "max_telemetry_age_s": round(tr.max_age_s, 4),
                 "setpoint_ticks": tr.setpoint_ticks, "withheld_ticks": tr.withheld_ticks,
                 "messages": dict(sorted(tr.counts.items()))}
                for i, tr in enumerate(self.tracks)
            ],
            "stream": {"packets": s.report.packets, "by_type": dict(sorted(s.report.by_type.items())),
                       "clamped_setpoints": s.report.clamped_messages, "rx_messages": s.report.rx_messages,
                       "rx_rejected": s.report.rx_rejected, "rx_bad_signature": s.report.rx_bad_signature,
                       "rx_bad": s.report.rx_bad, "rx_dropped": s.report.rx_dropped},
        }
        return GuideReport(RunOutput(result, summary, scn, self.mission), tuple(self.events), guide)

    def close(self) -> None:
        """Close the links (vehicles fall back after their own timeouts)."""
        self.streamer.close()


def guide_requirements(scn: Scenario) -> Requirements:
    """The verdict's requirements: as :func:`sim.runner.requirements_for`, with the 6-DOF envelope tolerance
    (the vehicles are real aircraft, or JSBSim ones, whatever ``scenario.model`` says).
    """
    base = requirements_for(scn)
    if base.envelope_tolerance_m is None:  # DSFC: no envelope
        return base
    tol = scn.requirements.envelope_tolerance_for("jsbsim", scn.formations.formed_tolerance_m)
    return replace(base, envelope_tolerance_m=tol)


def guide_config(scn: Scenario, profile: str, sysid_base: int) -> MavlinkConfig:
    """The stream configuration of ``formflight guide``: setpoints at the scenario rate, vehicle k = base + k."""
    try:
        return MavlinkConfig(profile=profile, rate_hz=1.0 / scn.scenario.dt_s, sysid_base=sysid_base,
                             mapping=AttitudeMapping(g_mps2=float(scn.g_mps2)))
    except ValueError as exc:
        raise LinkError(str(exc)) from None
