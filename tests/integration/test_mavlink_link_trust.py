"""Who the MAVLink link trusts, on loopback: udpin binds to the vehicle that proved itself, inbound signing
and its replay rules, bounded parsing per tick, no catch-up burst after a stall (issue 15, section D)."""

from __future__ import annotations

import os
import socket
import threading
import time

import numpy as np
import pytest

os.environ["MAVLINK20"] = "1"
from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402

from sim.frames import GeoOrigin  # noqa: E402
from sim.mavlink import FormationStreamer, HeartbeatTimeout, MavlinkConfig, MavlinkSink, SetpointBatch  # noqa: E402
from sim.mavlink.encode import SIGNING_EPOCH_S  # noqa: E402
from sim.state import PSI, SetpointFrame, V  # noqa: E402

ORIGIN = GeoOrigin(47.397742, 8.545594, 300.0)
KEY = bytes(range(1, 33))
MAV_TYPE_FIXED_WING, MAV_AUTOPILOT_ARDUPILOTMEGA = 1, 3


def _now_ts() -> int:
    return int((time.time() - SIGNING_EPOCH_S) * 1e5)


def heartbeat(sysid: int, key: bytes | None = None, timestamp: int | None = None, link_id: int = 0) -> bytes:
    """An autopilot HEARTBEAT of ``sysid``, signed with ``key`` at ``timestamp`` (10 us units) when given."""
    mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=1)
    if key is not None:
        mav.signing.secret_key = key
        mav.signing.sign_outgoing = True
        mav.signing.link_id = link_id
        mav.signing.timestamp = _now_ts() if timestamp is None else timestamp
    hb = mavlink.MAVLink_heartbeat_message(MAV_TYPE_FIXED_WING, MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, 4, 3)
    return bytes(hb.pack(mav))


class Peer:
    """A plain UDP socket on 127.0.0.1 that records every datagram it receives (arrival time, data)."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self.sock.settimeout(0.02)
        self.addr = self.sock.getsockname()
        self.got: list[tuple[float, bytes]] = []
        self._stop = threading.Event()
        self._th = threading.Thread(target=self._run, daemon=True)
        self._th.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                data = self.sock.recv(65536)
            except (TimeoutError, OSError):
                continue
            self.got.append((time.monotonic(), data))

    def send(self, data: bytes, addr: tuple[str, int]) -> None:
        self.sock.sendto(data, addr)

    def stop(self) -> list[tuple[float, object]]:
        time.sleep(0.1)
        self._stop.set()
        self._th.join(2.0)
        self.sock.close()
        out = []
        for t, d in self.got:
            out.extend((t, m) for m in (mavlink.MAVLink(None).parse_buffer(d) or []) if m.get_type() != "BAD_DATA")
        return out


def _free_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = int(s.getsockname()[1])
    s.close()
    return port


def _batch(cfg: MavlinkConfig, n: int, duration_s: float) -> SetpointBatch:
    dt = 0.025
    t = np.arange(int(round(duration_s / dt)) + 1) * dt
    x = np.zeros((t.size, n, 6))
    x[..., 0] = 40.0 * t[:, None] - 30.0 * np.arange(n)
    x[..., 1] = 100.0
    x[..., V] = 40.0
    x[..., PSI] = 0.1
    u = np.zeros((t.size, n, 3))
    u[..., 1] = 9.8
    v = np.zeros((t.size, n, 3))
    v[..., 0] = 40.0
    return SetpointBatch.from_arrays(t, x, u, x[..., :3].copy(), v, rate_hz=cfg.setpoint_rate_hz)


def _setpoints(msgs: list[tuple[float, object]]) -> list[tuple[float, object]]:
    return [(t, m) for t, m in msgs if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED"]  # type: ignore[attr-defined]


def test_udpin_binds_to_the_proven_vehicle_and_ignores_a_one_byte_hijack() -> None:
    cfg = MavlinkConfig(profile="raw")
    port = _free_port()
    fs = FormationStreamer([f"udpin:127.0.0.1:{port}"], cfg, ORIGIN, 1)
    vehicle, attacker = Peer(), Peer()
    target = ("127.0.0.1", port)
    try:
        attacker.send(b"\x00", target)  # before the vehicle: garbage must not make the attacker the peer
        attacker.send(heartbeat(7), target)  # a valid heartbeat, but not the expected sysid
        with pytest.raises(HeartbeatTimeout):
            fs.wait_heartbeats(0.3)  # our own heartbeats go nowhere meanwhile
        vehicle.send(heartbeat(1), target)
        fs.wait_heartbeats(2.0)
        for _ in range(10):  # after the vehicle: one-byte hijacks, a foreign sysid, an impostor of sysid 1
            attacker.send(b"\x01", target)
            attacker.send(heartbeat(9), target)
            attacker.send(heartbeat(1), target)
            fs.poll()
        batch = _batch(cfg, 1, 0.5)
        rep = fs.stream(batch, speed=5.0)
    finally:
        fs.close()
        to_attacker = attacker.stop()
        to_vehicle = vehicle.stop()
    assert attacker.got == [] and to_attacker == []  # not one datagram to the attacker
    assert len(_setpoints(to_vehicle)) == batch.n_samples == 13  # every setpoint reached the vehicle
    assert rep.rx_rejected >= 30 + 2 and rep.withheld > 0 and set(rep.vehicles_seen) == {1}


def test_udpin_shared_by_two_vehicles_sends_each_its_own_setpoints() -> None:
    cfg = MavlinkConfig(profile="raw")
    port = _free_port()
    fs = FormationStreamer([f"udpin:127.0.0.1:{port}"], cfg, ORIGIN, 2)
    v1, v2 = Peer(), Peer()
    try:
        v1.send(heartbeat(1), ("127.0.0.1", port))
        v2.send(heartbeat(2), ("127.0.0.1", port))
        fs.wait_heartbeats(2.0)
        fs.stream(_batch(cfg, 2, 0.25), speed=5.0)
    finally:
        fs.close()
        m1, m2 = v1.stop(), v2.stop()
    assert {m.get_srcSystem() for _, m in _setpoints(m1)} == {1} and len(_setpoints(m1)) == 7  # type: ignore[attr-defined]
    assert {m.get_srcSystem() for _, m in _setpoints(m2)} == {2} and len(_setpoints(m2)) == 7  # type: ignore[attr-defined]


def test_signed_link_waits_only_for_a_correctly_signed_heartbeat() -> None:
    cfg = MavlinkConfig(profile="raw")
    vehicle = Peer()
    fs = FormationStreamer([f"udpout:127.0.0.1:{vehicle.addr[1]}"], cfg, ORIGIN, 1, key=KEY)
    adapter = fs.links[0].sock.getsockname()  # type: ignore[attr-defined]
    try:
        vehicle.send(heartbeat(1), adapter)  # unsigned
        vehicle.send(heartbeat(1, key=bytes(32)), adapter)  # signed with another key
        with pytest.raises(HeartbeatTimeout, match="same key"):
            fs.wait_heartbeats(0.4)
        assert fs.report.rx_bad_signature == 2 and not fs.report.vehicles_seen
        good = heartbeat(1, key=KEY)
        vehicle.send(good, adapter)
        fs.wait_heartbeats(2.0)
        seen = fs.report.vehicles_seen[1]
        time.sleep(0.05)
        vehicle.send(good, adapter)  # the same frame again: a replay
        fs.poll()
        assert fs.report.vehicles_seen[1] == seen and fs.signing is not None and fs.signing.replayed == 1
    finally:
        fs.close()
        vehicle.stop()


def test_inbound_signing_replay_rules_and_no_poisoning() -> None:
    from sim.mavlink.encode import InboundSigning, new_parser, parse_bytes

    def msg(frame: bytes) -> object:
        (m,), _ = parse_bytes(new_parser(), frame)
        return m

    now = _now_ts()
    chk = InboundSigning(KEY)
    # a forged frame (wrong key) with a huge timestamp must not move the replay window (pymavlink's does)
    assert not chk.accept(msg(heartbeat(1, key=bytes(32), timestamp=now + 10**9)))
    assert chk.accept(msg(heartbeat(1, key=KEY, timestamp=now)))
    assert not chk.accept(msg(heartbeat(1, key=KEY, timestamp=now)))  # same timestamp: replay
    assert not chk.accept(msg(heartbeat(1, key=KEY, timestamp=now - 5)))  # older: replay
    assert chk.accept(msg(heartbeat(1, key=KEY, timestamp=now + 1)))
    assert chk.accept(msg(heartbeat(1, key=KEY, timestamp=now - 10, link_id=1)))  # another stream, < 1 min old
    assert not chk.accept(msg(heartbeat(2, key=KEY, timestamp=now - 7_000_000)))  # new stream, 70 s old
    assert not chk.accept(msg(heartbeat(1)))  # unsigned
    assert (chk.accepted, chk.replayed, chk.bad_signature, chk.unsigned) == (3, 3, 1, 1)
    # and pymavlink's own check is poisoned by that forged frame: the reason formflight checks itself
    p = mavlink.MAVLink(None)
    p.signing.secret_key = KEY
    p.robust_parsing = True
    p.parse_buffer(heartbeat(1, key=bytes(32), timestamp=now + 10**9))
    assert [m.get_type() for m in p.parse_buffer(heartbeat(1, key=KEY, timestamp=now)) or []] == ["BAD_DATA"]


def test_parsing_is_bounded_per_tick_and_garbage_is_not_a_message() -> None:
    cfg = MavlinkConfig(profile="raw")
    vehicle = Peer()
    fs = FormationStreamer([f"udpout:127.0.0.1:{vehicle.addr[1]}"], cfg, ORIGIN, 1)
    adapter = fs.links[0].sock.getsockname()  # type: ignore[attr-defined]
    big = b"\xfd\x00\x00" * 21835  # 64 KB of crafted frames: ~30 ms of pymavlink parsing each
    small = (b"\xfd\x00\x00" * 600)[:1800]
    unknown = b"\xfd\x00\x00\x00\x01\x01\xff\xff\xff\x00\x00"  # a well-framed message id outside the dialect
    costs = []
    try:
        for _ in range(10):  # rounds of 2 oversized + 4 crafted in-size datagrams, then one tick's poll
            for _ in range(2):
                vehicle.send(big, adapter)
            for _ in range(4):
                vehicle.send(small, adapter)
            vehicle.send(unknown, adapter)
            time.sleep(0.01)
            t0 = time.perf_counter()
            fs.poll()
            costs.append(time.perf_counter() - t0)
        rep = fs.report
    finally:
        fs.close()
        vehicle.stop()
    assert max(costs) < 0.02, f"a poll took {max(costs) * 1e3:.1f} ms"
    assert rep.rx_dropped >= 10 * 2 + 10 * 2 and rep.rx_parsed_bytes <= 10 * cfg.rx.parse_budget_bytes
    assert rep.rx_messages == 0 and rep.rx_bad > 0  # crafted frames and unknown ids are not messages


def test_no_catch_up_burst_after_a_stall() -> None:
    cfg = MavlinkConfig(profile="raw")
    vehicle = Peer()
    fs = FormationStreamer([f"udpout:127.0.0.1:{vehicle.addr[1]}"], cfg, ORIGIN, 1)

    def stall(k: int) -> None:
        if k == 5:
            time.sleep(0.4)  # 10 setpoint periods

    try:
        rep = fs.stream(_batch(cfg, 1, 1.0), speed=1.0, on_tick=stall)
    finally:
        fs.close()
        t = np.array([t for t, _ in _setpoints(vehicle.stop())])
    # after the stall the stream resumes at its rate: never more than 2 setpoints within 20 ms
    burst = max(int(np.sum((t >= t0) & (t < t0 + 0.02))) for t0 in t)
    assert burst <= 2, f"{burst} setpoints within 20 ms"
    assert rep.skipped_ticks >= 8 and len(t) == 26 - rep.skipped_ticks


def test_live_sink_re_anchors_after_a_stall() -> None:
    cfg = MavlinkConfig(profile="raw", rate_hz=25.0)
    vehicle = Peer()
    sink = MavlinkSink(f"udpout:127.0.0.1:{vehicle.addr[1]}", ORIGIN, 1, cfg, speed=1.0)
    x = np.zeros((1, 6))
    x[0, 1], x[0, V] = 100.0, 40.0
    u = np.array([[0.0, 9.8, 0.0]])
    try:
        for k in range(25):
            if k == 5:
                time.sleep(0.4)  # the simulation stalls
            sink.send(SetpointFrame(k * 0.04, x, u, x[:, :3].copy(), np.array([[40.0, 0.0, 0.0]])))
    finally:
        sink.close()
        t = np.array([t for t, _ in _setpoints(vehicle.stop())])
    burst = max(int(np.sum((t >= t0) & (t < t0 + 0.02))) for t0 in t)
    assert burst <= 2 and sink.report.resyncs >= 1 and len(t) == 25


def test_serial_link_parse_is_bounded_and_still_finds_the_heartbeat() -> None:
    """A byte-stream link (a pty as the serial port): crafted bytes are bounded per tick, never messages."""
    master, slave = os.openpty()
    os.set_blocking(master, False)
    cfg = MavlinkConfig(profile="raw")
    fs = FormationStreamer([f"serial:{os.ttyname(slave)}:57600"], cfg, ORIGIN, 1, allow_remote=True)
    try:
        crafted = b"\xfd\x00\x00" * 682  # 2 KB of frames that are slow to parse, 32 times
        costs = []
        for _ in range(32):
            try:
                os.write(master, crafted)
            except BlockingIOError:
                pass
            t0 = time.perf_counter()
            fs.poll()
            costs.append(time.perf_counter() - t0)
        assert max(costs) < 0.02 and fs.report.rx_messages == 0 and fs.report.rx_bad > 0
        assert fs.report.rx_parsed_bytes <= 32 * cfg.rx.parse_budget_bytes
        os.write(master, heartbeat(1))
        fs.wait_heartbeats(2.0)
    finally:
        fs.close()
        os.close(master)
        os.close(slave)
    assert set(fs.report.vehicles_seen) == {1}
