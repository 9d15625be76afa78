"""Real-time paced streaming of the formation's setpoints to one endpoint, or one endpoint per UAV.

:class:`FormationStreamer` owns the links and encoders; :meth:`FormationStreamer.stream` paces a resampled run
at ``speed`` times real time; :class:`MavlinkSink` is the :class:`sim.models.base.SetpointSink` that streams live
while a simulation runs. Incoming bytes are drained every tick within a byte budget and only parsed (for
vehicle heartbeats); a ``udpin`` link sends only to the address a vehicle proved itself from (a valid HEARTBEAT
of its system id, correctly signed when signing is on). Garbage, foreign senders and what exceeds the budget are
counted, never acted on.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sim.frames import GeoOrigin
from sim.mavlink.config import DEFAULT_PROFILE, AttitudeMapping, MavlinkConfig
from sim.mavlink.convert import Converted, SetpointBatch, convert
from sim.mavlink.encode import (
    InboundSigning,
    is_slow_tick,
    is_vehicle_heartbeat,
    iter_tick_packets,
    make_encoders,
    new_parser,
    parse_bytes,
)
from sim.mavlink.link import (
    Endpoint,
    Link,
    LinkError,
    SockAddr,
    UdpInLink,
    UdpOutLink,
    check_allowed,
    open_link,
    parse_endpoint,
    same_address,
)
from sim.state import SetpointFrame

#: A tick later than this (or than one period, if longer) [s of wall time] is a stall: the paced stream skips
#: the missed samples and a live sink re-anchors its clock, so a vehicle never gets a burst of stale setpoints.
STALL_S = 0.05


class HeartbeatTimeout(LinkError):
    """The vehicles did not announce themselves in time; the message names endpoint and sysid."""


@dataclass(slots=True)
class StreamReport:
    """Counters of one stream; ``lateness_s`` holds (actual - scheduled) send time of every paced tick.

    Outgoing: ``packets`` handed to a link, ``dropped`` by it, ``withheld`` because a ``udpin`` vehicle had
    not proved itself yet; ``skipped_ticks`` samples not sent because their slot had passed (no catch-up burst);
    ``resyncs`` times a live sink re-anchored its pacing after a stall.
    Incoming: ``rx_messages`` accepted from a vehicle; ``rx_bad`` packets that are garbage (bad CRC, bad
    prefix, unknown id); ``rx_rejected`` datagrams from an address that is not a proven vehicle (or that
    proved nothing); ``rx_bad_signature`` messages refused by signing (unsigned, wrong key, replayed);
    ``rx_dropped`` datagrams or reads not parsed (oversized or beyond the per-tick parse budget).
    """

    packets: int = 0
    by_type: dict[str, int] = field(default_factory=dict)
    bytes_sent: int = 0
    dropped: int = 0
    withheld: int = 0
    clamped_messages: int = 0
    clamp_counts: dict[str, int] = field(default_factory=dict)
    ticks: int = 0
    late_ticks: int = 0
    skipped_ticks: int = 0
    resyncs: int = 0
    rx_messages: int = 0
    rx_bad: int = 0
    rx_rejected: int = 0
    rx_bad_signature: int = 0
    rx_dropped: int = 0
    rx_parsed_bytes: int = 0
    vehicles_seen: dict[int, float] = field(default_factory=dict)
    wall_s: float = 0.0
    sim_s: float = 0.0
    lateness_s: list[float] = field(default_factory=list)
    stopped_by: str = "end"  # end | interrupt | error

    def count(self, name: str, nbytes: int) -> None:
        """Account one sent packet."""
        self.packets += 1
        self.bytes_sent += nbytes
        self.by_type[name] = self.by_type.get(name, 0) + 1

    def add_clamps(self, conv: Converted, k: int) -> None:
        """Add the clamp counters of sample k of a conversion (counted when it is sent)."""
        self.clamped_messages += int(conv.clamped[k].sum())
        for name, v in conv.clamp_counts_at(k).items():
            self.clamp_counts[name] = self.clamp_counts.get(name, 0) + v

    def jitter_us(self) -> tuple[float, float, float]:
        """(p50, p99, max) of the tick lateness [us]."""
        if not self.lateness_s:
            return 0.0, 0.0, 0.0
        a = np.asarray(self.lateness_s) * 1e6
        return float(np.percentile(a, 50)), float(np.percentile(a, 99)), float(a.max())

    def summary(self) -> str:
        """One line for the user (the clamp counts appear here once)."""
        p50, p99, _ = self.jitter_us()
        types = ", ".join(f"{k} {v}" for k, v in sorted(self.by_type.items()))
        clamps = ", ".join(f"{k} {v}" for k, v in sorted(self.clamp_counts.items()) if v) or "none"
        return (
            f"{self.packets} packets ({types}), {self.bytes_sent} B in {self.wall_s:.1f} s wall for "
            f"{self.sim_s:.1f} s simulated; clamped setpoints {self.clamped_messages} ({clamps}); "
            f"dropped {self.dropped}; withheld {self.withheld}; late ticks {self.late_ticks}; "
            f"skipped ticks {self.skipped_ticks}; jitter p50 {p50:.0f} us p99 {p99:.0f} us; "
            f"received {self.rx_messages} messages; rejected {self.rx_rejected} datagrams, "
            f"{self.rx_bad_signature} unsigned/bad-signature/replayed messages, {self.rx_bad} bad packets; "
            f"dropped {self.rx_dropped} unparsed (oversized or over budget)"
        )


def assign_endpoints(endpoints: Sequence[str], n_uav: int) -> list[Endpoint]:
    """Parse endpoints: one for the whole formation, or exactly one per UAV."""
    if not endpoints:
        raise LinkError("no endpoint given: give one, e.g. udpout:127.0.0.1:14550, or one per UAV")
    eps = [parse_endpoint(e) for e in endpoints]
    if len(eps) not in (1, n_uav):
        raise LinkError(
            f"{len(eps)} endpoints for {n_uav} UAVs: give one endpoint for all UAVs or exactly {n_uav} "
            "(one per UAV, leader first)"
        )
    return eps


class FormationStreamer:
    """Links + per-UAV encoders for one formation; send ticks, heartbeats, and drain incoming bytes.

    Parameters
    ----------
    endpoints : endpoint strings, one for all UAVs or one per UAV (:func:`sim.mavlink.link.parse_endpoint`).
    cfg : the stream's :class:`MavlinkConfig`.
    origin : geodetic origin of the paper frame.
    n_uav : formation size.
    key : 32-byte MAVLink 2 signing key or None (unsigned).
    allow_remote : accept non-loopback hosts and serial ports.
    """

    def __init__(
        self,
        endpoints: Sequence[str],
        cfg: MavlinkConfig,
        origin: GeoOrigin,
        n_uav: int,
        *,
        key: bytes | None = None,
        allow_remote: bool = False,
        connect_timeout_s: float = 5.0,
    ) -> None:
        self.cfg, self.origin, self.n_uav = cfg, origin, n_uav
        eps = assign_endpoints(endpoints, n_uav)
        for ep in eps:
            check_allowed(ep, allow_remote)  # refuse before opening anything
        self.encoders = make_encoders(cfg, n_uav, key)
        self.links: list[Link] = []
        try:
            for ep in eps:
                self.links.append(open_link(ep, allow_remote=allow_remote, timeout_s=connect_timeout_s))
        except LinkError:
            self.close()
            raise
        self._link_index = [0 if len(self.links) == 1 else i for i in range(n_uav)]
        self.link_of = [self.links[li] for li in self._link_index]
        self.parsers = [new_parser() for _ in self.links]
        self.report = StreamReport()
        self._vehicle_ids = cfg.vehicle_sysids(n_uav)
        #: vehicle sysids expected on each link
        self._link_sysids = [
            {self._vehicle_ids[i] for i in range(n_uav) if self._link_index[i] == li} for li in range(len(self.links))
        ]
        #: (link index, vehicle sysid) -> the address that vehicle proved itself from (udpin links)
        self._peer_of: dict[tuple[int, int], SockAddr] = {}
        self.signing = InboundSigning(key) if key is not None else None
        self._t_boot = time.monotonic()
        self._next_hb = 0.0
        self._closed = False

    # ---- low level -------------------------------------------------------------------------------------
    def _write(self, per_uav: dict[int, list[tuple[str, bytes]]]) -> None:
        """Send each UAV's packets on its link; on ``udpin`` only to its proven vehicle, else withhold them."""
        batches: dict[tuple[int, object], tuple[SockAddr | None, list[bytes]]] = {}
        for i, items in per_uav.items():
            li = self._link_index[i]
            dest: SockAddr | None = None
            if isinstance(self.links[li], UdpInLink):
                dest = self._peer_of.get((li, self._vehicle_ids[i]))
                if dest is None:
                    self.report.withheld += len(items)  # that vehicle has not proved itself: send nothing
                    continue
            key = (li, None if dest is None else tuple(dest[:2]))
            batches.setdefault(key, (dest, []))[1].extend(b for _, b in items)
            for name, b in items:
                self.report.count(name, len(b))
        for (li, _), (dest, bufs) in batches.items():
            link = self.links[li]
            before = link.dropped
            link.write(bufs, dest)
            self.report.dropped += link.dropped - before

    def write_packets(self, per_uav: dict[int, list[tuple[str, bytes]]]) -> None:
        """Send already packed (message name, bytes) per UAV, with the same routing and counting as a tick."""
        self._write(per_uav)

    def time_boot_ms(self) -> int:
        """Milliseconds since this streamer started (the time_boot_ms of outgoing setpoints)."""
        return int((time.monotonic() - self._t_boot) * 1000)

    def send_heartbeats(self) -> None:
        """One HEARTBEAT per UAV now."""
        self._write({i: [("HEARTBEAT", enc.heartbeat())] for i, enc in enumerate(self.encoders)})

    def heartbeat_if_due(self, now: float) -> None:
        """Send heartbeats when ``now`` (monotonic s) has reached the next 1/heartbeat_hz slot."""
        if now >= self._next_hb:
            self.send_heartbeats()
            period = 1.0 / self.cfg.heartbeat_hz
            self._next_hb = max(self._next_hb + period, now - period / 2) if self._next_hb else now + period

    def send_tick(self, conv: Converted, k: int, slow: bool) -> None:
        """Pack and send sample k of ``conv`` for every UAV."""
        per_uav: dict[int, list[tuple[str, bytes]]] = {}
        tb = self.time_boot_ms()
        for pkt in iter_tick_packets(conv, k, self.encoders, self.cfg, tb, slow):
            per_uav.setdefault(pkt.uav, []).append((pkt.name, pkt.buf))
        self._write(per_uav)

    def _source_state(self, li: int, link: Link, addr: SockAddr | None) -> str:
        """Classify a sender: 'peer', 'candidate' or 'foreign'.

        'peer' is a proven vehicle or the configured udpout destination, 'candidate' a sender on a udpin link
        that still waits for a vehicle (it may prove itself), 'foreign' anything else (rejected unparsed).
        """
        if isinstance(link, UdpOutLink):
            return "peer" if same_address(addr, link.addr) else "foreign"
        if isinstance(link, UdpInLink):
            if any(same_address(addr, p) for (lj, _), p in self._peer_of.items() if lj == li):
                return "peer"
            unproven = any((li, sid) not in self._peer_of for sid in self._link_sysids[li])
            return "candidate" if unproven else "foreign"
        return "peer"  # TCP / serial: one peer by construction

    def poll(self) -> list[object]:
        """Drain every link within the tick's budget; returns the accepted messages (nothing is raised).

        Each datagram is parsed on its own (a fresh parser: garbage cannot spill over). Datagrams larger than
        ``cfg.rx.max_datagram_bytes`` or beyond ``cfg.rx.parse_budget_bytes`` of parsing per tick are dropped
        (proven vehicles are parsed first); datagrams from other addresses are rejected unparsed once every
        vehicle of the link has proved itself. With signing on only correctly signed, fresh messages count.
        """
        lim, rep = self.cfg.rx, self.report
        pending: list[tuple[int, int, int, bytes, SockAddr | None, str]] = []
        for li, link in enumerate(self.links):
            n_link = 0
            for data, addr in link.read(lim.max_chunks_per_tick):
                if link.datagram and len(data) > lim.max_datagram_bytes:
                    rep.rx_dropped += 1
                    continue
                state = self._source_state(li, link, addr)
                if state == "foreign":
                    rep.rx_rejected += 1
                    continue
                # proven vehicles first, round-robin over the links (no link starves the others); unproven
                # senders smallest first, so a flood of large crafted datagrams cannot crowd out a heartbeat
                order = n_link if state == "peer" else len(data)
                pending.append((0 if state == "peer" else 1, order, li, data, addr, state))
                n_link += 1
        pending.sort(key=lambda p: (p[0], p[1], p[2]))
        budget = lim.parse_budget_bytes
        out: list[object] = []
        for _, _, li, data, addr, state in pending:
            if len(data) > budget:
                rep.rx_dropped += 1
                continue
            budget -= len(data)
            rep.rx_parsed_bytes += len(data)
            link = self.links[li]
            parser = new_parser() if link.datagram else self.parsers[li]
            msgs, bad = parse_bytes(parser, data)
            rep.rx_bad += bad
            if self.signing is not None:
                signed = [m for m in msgs if self.signing.accept(m)]
                rep.rx_bad_signature += len(msgs) - len(signed)
                msgs = signed
            proved = False
            for m in msgs:
                for sid in self._link_sysids[li]:
                    if not is_vehicle_heartbeat(m, sid):
                        continue
                    if isinstance(link, UdpInLink) and addr is not None:
                        bound = self._peer_of.get((li, sid))
                        if bound is None:
                            self._peer_of[(li, sid)] = tuple(addr)
                            link.accept_peer(addr)
                        elif not same_address(bound, addr):
                            continue  # this sysid already proved itself elsewhere: never re-target
                    proved = True
                    rep.vehicles_seen[sid] = time.monotonic()
            if state == "candidate" and not proved:
                rep.rx_rejected += 1  # an unproven sender that proved nothing: its messages are not trusted
                continue
            rep.rx_messages += len(msgs)
            out.extend(msgs)
        return out

    def wait_heartbeats(self, timeout_s: float) -> None:
        """Block until every target vehicle has sent an autopilot HEARTBEAT, sending ours meanwhile."""
        targets = self.cfg.vehicle_sysids(self.n_uav)
        t_end = time.monotonic() + timeout_s
        while True:
            now = time.monotonic()
            self.heartbeat_if_due(now)
            self.poll()
            missing = [i for i, s in enumerate(targets) if s not in self.report.vehicles_seen]
            if not missing:
                return
            if now >= t_end:
                i = missing[0]
                more = f" (and {len(missing) - 1} more)" if len(missing) > 1 else ""
                signed = (
                    f", signing its packets with the same key ({self.report.rx_bad_signature} unsigned, "
                    "wrong-key or replayed messages were refused)"
                    if self.signing is not None
                    else ""
                )
                raise HeartbeatTimeout(
                    f"no autopilot HEARTBEAT from sysid {targets[i]} on "
                    f"'{self.link_of[i].endpoint.text}' within "
                    f"{timeout_s:g} s{more}: is the vehicle running with "
                    f"SYSID_THISMAV/MAV_SYS_ID = {targets[i]}{signed} "
                    "and sending to this endpoint?"
                )
            time.sleep(0.01)

    # ---- paced stream ----------------------------------------------------------------------------------
    def stream(
        self, batch: SetpointBatch, *, speed: float = 1.0, on_tick: Callable[[int], None] | None = None
    ) -> StreamReport:
        """Send every sample of ``batch`` at its simulated time / ``speed``; heartbeats at 1 Hz of wall time.

        A sample more than :data:`STALL_S` (or one period) late is skipped, not sent late, so after a stall
        the vehicle never receives a burst of stale setpoints.

        Raises KeyboardInterrupt / LinkError to the caller after recording ``stopped_by``; call :meth:`close`.
        """
        if not speed > 0:
            raise ValueError(f"speed={speed} must be > 0; e.g. 1 for real time, 10 for ten times faster")
        conv = convert(batch, self.cfg, self.origin)
        rep = self.report
        t0_sim = float(batch.t_s[0])
        period = 1.0 / (self.cfg.setpoint_rate_hz * speed)
        stall_s = max(period, STALL_S)
        t_prev: float | None = None
        wall0 = time.perf_counter()
        try:
            n = batch.n_samples
            for k in range(n):
                t_rel = float(batch.t_s[k]) - t0_sim
                deadline = wall0 + t_rel / speed
                now = time.perf_counter()
                if k + 1 < n and now - deadline > stall_s:
                    rep.skipped_ticks += 1  # a stall: skip the missed slots, never burst stale setpoints
                    continue
                if deadline > now:
                    time.sleep(deadline - now)
                actual = time.perf_counter()
                late = actual - deadline
                rep.lateness_s.append(late)
                if late > 0.5 * period:
                    rep.late_ticks += 1
                self.heartbeat_if_due(time.monotonic())
                self.send_tick(conv, k, is_slow_tick(t_rel, t_prev, self.cfg.slow_rate_hz))
                rep.add_clamps(conv, k)
                self.poll()
                rep.ticks += 1
                rep.sim_s = t_rel
                t_prev = t_rel
                if on_tick is not None:
                    on_tick(k)
        except KeyboardInterrupt:
            rep.stopped_by = "interrupt"
            raise
        except LinkError:
            rep.stopped_by = "error"
            raise
        finally:
            rep.wall_s = time.perf_counter() - wall0
        return rep

    def close(self) -> None:
        """Close every link (idempotent)."""
        if getattr(self, "_closed", False):
            return
        self._closed = True
        for link in self.links:
            link.close()


class MavlinkSink:
    """A :class:`sim.models.base.SetpointSink` that streams each guidance step live (ZOH-downsampled to the rate).

    Parameters
    ----------
    endpoints : one endpoint string for all UAVs, or one per UAV (e.g. ``["udpout:127.0.0.1:14550"]``).
    origin : geodetic origin of the paper frame (``scenario.geo_origin()``).
    n_uav : formation size (leader + followers).
    cfg : stream settings (profile, rate, ids, envelope); default ArduPilot at 25 Hz.
    key : 32-byte signing key or None.
    allow_remote : accept non-loopback endpoints.
    speed : pace simulated time at ``speed`` x real time (sleeping in ``send``); None = do not pace.
    wait_heartbeat_s : if given, wait up to this long for every vehicle's heartbeat when constructed.
    """

    def __init__(
        self,
        endpoints: Sequence[str] | str,
        origin: GeoOrigin,
        n_uav: int,
        cfg: MavlinkConfig | None = None,
        *,
        key: bytes | None = None,
        allow_remote: bool = False,
        speed: float | None = 1.0,
        wait_heartbeat_s: float | None = None,
    ) -> None:
        eps = [endpoints] if isinstance(endpoints, str) else list(endpoints)
        self.cfg = cfg or MavlinkConfig()
        if speed is not None and not speed > 0:
            raise ValueError(f"MavlinkSink speed={speed} must be > 0 or None (unpaced)")
        self.streamer = FormationStreamer(eps, self.cfg, origin, n_uav, key=key, allow_remote=allow_remote)
        self.speed = speed
        self._period_s = 1.0 / self.cfg.setpoint_rate_hz
        self._next_t: float | None = None
        self._t_prev: float | None = None
        self._t0_sim: float | None = None
        self._wall0 = 0.0
        try:
            if wait_heartbeat_s is not None:
                self.streamer.wait_heartbeats(wait_heartbeat_s)
        except LinkError:
            self.streamer.close()
            raise

    @property
    def report(self) -> StreamReport:
        """Counters so far."""
        return self.streamer.report

    def send(self, frame: SetpointFrame) -> None:
        """Stream this guidance step if a setpoint slot has come (t >= next slot); pace to wall time."""
        t = float(frame.t_s)
        if self._t0_sim is None:
            self._t0_sim, self._next_t, self._wall0 = t, t, time.perf_counter()
        assert self._next_t is not None
        if t + 1e-9 < self._next_t:
            return
        s = self.streamer
        t_rel = t - self._t0_sim
        if self.speed is not None:
            deadline = self._wall0 + t_rel / self.speed
            now = time.perf_counter()
            if deadline > now:
                time.sleep(deadline - now)
            late = time.perf_counter() - deadline
            s.report.lateness_s.append(late)
            if late > max(self._period_s / self.speed, STALL_S):
                # the simulation (or the host) stalled: re-anchor the pacing instead of bursting to catch up
                s.report.late_ticks += 1
                s.report.resyncs += 1
                self._wall0 += late
        conv = convert(SetpointBatch.from_frame(frame), self.cfg, s.origin)
        s.report.add_clamps(conv, 0)
        s.heartbeat_if_due(time.monotonic())
        s.send_tick(conv, 0, is_slow_tick(t_rel, self._t_prev, self.cfg.slow_rate_hz))
        s.poll()
        s.report.ticks += 1
        s.report.sim_s = t_rel
        s.report.wall_s = time.perf_counter() - self._wall0
        self._t_prev = t_rel
        # next slot on the fixed grid t0 + j / rate (no drift when dt does not divide the period)
        j = int(np.floor(t_rel / self._period_s + 1e-9)) + 1
        self._next_t = self._t0_sim + j * self._period_s

    def close(self) -> None:
        """Close the links (vehicles fall back after their own timeouts: ArduPlane 3 s, PX4 COM_OF_LOSS_T)."""
        self.streamer.close()


def live_sink_for_run(
    endpoints: Sequence[str],
    *,
    scenario: Any,
    profile: str = DEFAULT_PROFILE,
    allow_remote: bool = False,
    speed: float | None = 1.0,
    key: bytes | None = None,
    rate_hz: float | None = None,
    wait_heartbeat_s: float | None = None,
) -> MavlinkSink:
    """The :class:`MavlinkSink` ``formflight run --mavlink`` hands to the runner, built from the scenario.

    Formation size, origin and gravity come from ``scenario`` (a :class:`sim.scenario.Scenario`). Any
    refusal (non-loopback endpoint without ``allow_remote``, unreachable endpoint, bad profile) is a
    ``ValueError`` with a one-line message, so the CLI can exit 2.
    """
    try:
        cfg = MavlinkConfig(
            profile=profile, rate_hz=rate_hz, mapping=AttitudeMapping(g_mps2=float(scenario.g_mps2))
        )
        return MavlinkSink(
            list(endpoints),
            scenario.geo_origin(),
            1 + int(scenario.n_followers),
            cfg,
            key=key,
            allow_remote=allow_remote,
            speed=speed,
            wait_heartbeat_s=wait_heartbeat_s,
        )
    except LinkError as exc:
        raise ValueError(str(exc)) from None
