"""MAVLink adapter against real pymavlink receivers on loopback: decoding, ids, masks, rates, signing,
garbage, heartbeat wait, TCP/udpin links, and the .tlog round trip (also through mavlogdump.py)."""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
import threading
import time
from collections import Counter, defaultdict
from pathlib import Path

import numpy as np
import pytest

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402

from sim.frames import GeoOrigin  # noqa: E402
from sim.mavlink import (  # noqa: E402
    FormationStreamer,
    HeartbeatTimeout,
    LinkError,
    MavlinkConfig,
    MavlinkSink,
    SetpointBatch,
    convert,
    export_tlog,
    read_tlog,
)
from sim.state import PSI, THETA, SetpointFrame, V  # noqa: E402

ORIGIN = GeoOrigin(47.397742, 8.545594, 300.0)
KEY = bytes(range(1, 33))
SETPOINT_TYPE = {
    "ardupilot": "SET_ATTITUDE_TARGET",
    "px4": "SET_POSITION_TARGET_GLOBAL_INT",
    "px4-attitude": "SET_ATTITUDE_TARGET",
    "raw": "SET_POSITION_TARGET_LOCAL_NED",
}
TYPE_MASK = {"ardupilot": 7, "px4": 3576, "px4-attitude": 7, "raw": 3072}


def formation_arrays(n: int = 7, duration_s: float = 2.0, dt: float = 0.025) -> tuple[np.ndarray, ...]:
    """A manoeuvring formation: banked turns, climbs and speed changes, including envelope violations."""
    t = np.arange(int(round(duration_s / dt)) + 1) * dt
    T = t.size
    x = np.zeros((T, n, 6))
    x[..., 0] = 40.0 * t[:, None] - 30.0 * np.arange(n)
    x[..., 1] = 100.0 + 5.0 * np.arange(n)
    x[..., 2] = 15.0 * np.arange(n)
    x[..., V] = 40.0 + np.sin(t)[:, None]
    x[..., THETA] = 0.05 * np.sin(2 * t)[:, None]
    x[..., PSI] = 0.3 * np.sin(0.5 * t)[:, None] + 0.01 * np.arange(n)
    u = np.zeros((T, n, 3))
    u[..., 0] = 2.0 * np.sin(3 * t)[:, None]
    u[..., 1] = 9.8 + 4.0 * np.cos(t)[:, None]
    u[..., 2] = 14.0 * np.sin(1.5 * t)[:, None] * (1 + 0.1 * np.arange(n))
    p = x[..., :3] + 0.5
    v = np.zeros((T, n, 3))
    v[..., 0] = x[..., V]
    v[..., 2] = -1.0
    return t, x, u, p, v


class Receiver:
    """A pymavlink udpin receiver in a thread; records (arrival monotonic time, message)."""

    def __init__(self, key: bytes | None = None) -> None:
        self.conn = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=250)
        self.port = self.conn.port.getsockname()[1]
        if key is not None:  # verify every packet; the callback only counts unsigned ones (reject_count)
            self.conn.setup_signing(
                key, sign_outgoing=False, allow_unsigned_callback=lambda mav, msgid: False
            )
        self.msgs: list[tuple[float, object]] = []
        self._stop = threading.Event()
        self._th = threading.Thread(target=self._run, daemon=True)
        self._th.start()

    @property
    def endpoint(self) -> str:
        return f"udpout:127.0.0.1:{self.port}"

    def _run(self) -> None:
        while not self._stop.is_set():
            m = self.conn.recv_match(blocking=True, timeout=0.02)
            if m is not None and m.get_type() != "BAD_DATA":
                self.msgs.append((time.monotonic(), m))

    def stop(self, settle_s: float = 0.15) -> list[tuple[float, object]]:
        time.sleep(settle_s)
        self._stop.set()
        self._th.join(2.0)
        self.conn.close()
        return self.msgs

    @property
    def signing(self):  # type: ignore[no-untyped-def]
        return self.conn.mav.signing


def _batch(cfg: MavlinkConfig, n: int = 7, duration_s: float = 2.0) -> SetpointBatch:
    return SetpointBatch.from_arrays(*formation_arrays(n, duration_s), rate_hz=cfg.setpoint_rate_hz)


@pytest.mark.parametrize("profile", ["ardupilot", "px4", "px4-attitude", "raw"])
def test_every_message_decodes_with_ids_and_masks(profile: str) -> None:
    cfg = MavlinkConfig(profile=profile, sysid_base=11, target_sysid_base=21, compid=191, target_compid=1)
    batch = _batch(cfg)
    rx = Receiver()
    fs = FormationStreamer([rx.endpoint], cfg, ORIGIN, 7)
    try:
        rep = fs.stream(batch, speed=20.0)
    finally:
        fs.close()
    msgs = [m for _, m in rx.stop()]
    assert len(msgs) == rep.packets  # every packet sent arrived and decoded
    types = Counter(m.get_type() for m in msgs)
    assert types == Counter(rep.by_type)
    sp = [m for m in msgs if m.get_type() == SETPOINT_TYPE[profile]]
    assert len(sp) == 7 * batch.n_samples
    assert {m.get_srcSystem() for m in msgs} == set(range(11, 18))
    assert {m.get_srcComponent() for m in msgs} == {191}
    assert {m.type_mask for m in sp} == {TYPE_MASK[profile]}
    for m in sp:
        assert m.target_system == m.get_srcSystem() + 10 and m.target_component == 1
    hb = [m for m in msgs if m.get_type() == "HEARTBEAT"]
    assert hb and all(m.type == mavlink.MAV_TYPE_ONBOARD_CONTROLLER for m in hb)
    if profile == "ardupilot":
        cmds = Counter(m.command for m in msgs if m.get_type() == "COMMAND_INT")
        assert cmds[43000] == cmds[43001] == 7 * 3  # 1 Hz slow channel over [0, 2] s: t = 0, 1, 2
        assert rep.clamped_messages > 0 and rep.clamp_counts["bank"] > 0  # the test path exceeds 45 deg
        bank = [
            abs(np.arctan2(2 * (m.q[0] * m.q[1] + m.q[2] * m.q[3]), 1 - 2 * (m.q[1] ** 2 + m.q[2] ** 2)))
            for m in sp
        ]
        assert max(bank) <= cfg.envelope.bank_max_rad + 1e-6
    if profile == "px4":
        assert {m.coordinate_frame for m in sp} == {5}
    if profile == "raw":
        assert {m.coordinate_frame for m in sp} == {1}
    # sequence numbers run per UAV without gaps
    seqs = defaultdict(list)
    for m in msgs:
        seqs[m.get_srcSystem()].append(m.get_seq())
    for s in seqs.values():
        assert np.all(np.diff(s) % 256 == 1)


def test_rates_within_5_percent() -> None:
    """7 UAVs x 50 Hz paced at 4x for 0.75 s of wall time: per-UAV setpoint rate and 1 Hz heartbeat."""
    cfg = MavlinkConfig(profile="px4-attitude", rate_hz=50.0)
    batch = _batch(cfg, duration_s=3.0)
    rx = Receiver()
    fs = FormationStreamer([rx.endpoint], cfg, ORIGIN, 7)
    try:
        fs.stream(batch, speed=4.0)
    finally:
        fs.close()
    msgs = rx.stop()
    for sid in range(1, 8):
        ts = np.array(
            [t for t, m in msgs if m.get_srcSystem() == sid and m.get_type() == "SET_ATTITUDE_TARGET"]
        )
        assert _rate_hz(ts) == pytest.approx(50.0 * 4.0, rel=0.05)
    # heartbeat: 1 Hz of wall time on a longer, slower stream of a single UAV
    cfg1 = MavlinkConfig(profile="px4", rate_hz=20.0)
    rx = Receiver()
    fs = FormationStreamer([rx.endpoint], cfg1, ORIGIN, 1)
    try:
        fs.stream(_batch(cfg1, n=1, duration_s=2.1), speed=1.0)
    finally:
        fs.close()
    hb = np.array([t for t, m in rx.stop() if m.get_type() == "HEARTBEAT"])
    assert hb.size == 3
    assert _rate_hz(hb) == pytest.approx(1.0, rel=0.05)


def _rate_hz(arrival_s: np.ndarray) -> float:
    """Rate from a least-squares fit of arrival time against index (one late wake-up cannot skew it)."""
    k = np.arange(arrival_s.size)
    return float(1.0 / np.polyfit(k, arrival_s, 1)[0])


def test_signed_stream_verifies_and_wrong_or_missing_key_rejected() -> None:
    cfg = MavlinkConfig(profile="ardupilot")
    batch = _batch(cfg, n=3, duration_s=1.0)
    results = {}
    for name, tx_key, rx_key in (("good", KEY, KEY), ("wrong", KEY, bytes(32)), ("unsigned", None, KEY)):
        rx = Receiver(key=rx_key)
        fs = FormationStreamer([rx.endpoint], cfg, ORIGIN, 3, key=tx_key)
        try:
            rep = fs.stream(batch, speed=20.0)
        finally:
            fs.close()
        msgs = rx.stop()
        results[name] = (rep.packets, len(msgs), rx.signing)
    sent, got, sig = results["good"]
    assert got == sent and sig.goodsig_count == sent and sig.badsig_count == 0
    sent, got, sig = results["wrong"]
    assert got == 0 and sig.badsig_count == sent
    sent, got, sig = results["unsigned"]
    assert got == 0 and sig.reject_count == sent


def _drain(sock: socket.socket, settle_s: float = 0.15) -> list[object]:
    """Every MAVLink message queued on a plain UDP socket (each datagram parsed on its own)."""
    time.sleep(settle_s)
    sock.setblocking(False)
    out: list[object] = []
    while True:
        try:
            data = sock.recv(65536)
        except BlockingIOError:
            return out
        out.extend(m for m in (mavlink.MAVLink(None).parse_buffer(data) or []) if m.get_type() != "BAD_DATA")


def test_garbage_on_adapter_socket_does_not_crash_and_heartbeat_wait() -> None:
    cfg = MavlinkConfig(profile="raw")
    vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # the udpout destination, also the replier
    vehicle.bind(("127.0.0.1", 0))
    vehicle.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
    stranger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    fs = FormationStreamer([f"udpout:127.0.0.1:{vehicle.getsockname()[1]}"], cfg, ORIGIN, 2)
    adapter_addr = fs.links[0].sock.getsockname()  # type: ignore[attr-defined]
    rng = np.random.default_rng(7)
    try:
        # valid heartbeats of both vehicles, but from a socket that is not the udpout destination
        for sid in (1, 2):
            m = mavlink.MAVLink(None, srcSystem=sid, srcComponent=1)
            stranger.sendto(mavlink.MAVLink_heartbeat_message(1, 3, 0, 0, 4, 3).pack(m), adapter_addr)
        for k in range(300):
            junk = rng.bytes(int(rng.integers(1, 300)))
            if k % 3 == 0:
                junk = b"\xfd" + junk  # MAVLink 2 magic followed by noise
            if k % 5 == 0:
                junk = b"\xfe\x09" + junk  # MAVLink 1 header start
            vehicle.sendto(junk, adapter_addr)
        # a truncated but otherwise valid packet, and a corrupted CRC
        mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        hb = mavlink.MAVLink_heartbeat_message(1, 3, 0, 0, 4, 3).pack(mav)
        vehicle.sendto(hb[:7], adapter_addr)
        vehicle.sendto(hb[:-2] + b"\x00\x00", adapter_addr)
        with pytest.raises(HeartbeatTimeout, match=r"sysid 1 on 'udpout:127\.0\.0\.1:\d+'"):
            fs.wait_heartbeats(0.3)  # only garbage and strangers so far
        assert fs.report.rx_rejected == 2 and fs.report.rx_messages == 0 and fs.report.rx_bad > 0
        for sid in (1, 2):
            m = mavlink.MAVLink(None, srcSystem=sid, srcComponent=1)
            vehicle.sendto(mavlink.MAVLink_heartbeat_message(1, 3, 0, 0, 4, 3).pack(m), adapter_addr)
        fs.wait_heartbeats(2.0)
        _drain(vehicle, 0.0)
        rep = fs.stream(_batch(cfg, n=2, duration_s=0.5), speed=10.0)
        msgs = _drain(vehicle)
    finally:
        fs.close()
        vehicle.close()
        stranger.close()
    assert rep.rx_bad > 0 and set(rep.vehicles_seen) == {1, 2} and rep.rx_messages == 2
    assert sum(1 for m in msgs if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED") == 2 * 13


def test_udpin_replies_to_vehicle_and_tcp_client() -> None:
    cfg = MavlinkConfig(profile="px4")
    # udpin: the adapter listens; the "vehicle" speaks first and then receives setpoints
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()
    fs = FormationStreamer([f"udpin:127.0.0.1:{port}"], cfg, ORIGIN, 1)
    veh = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=1, source_component=1)
    try:
        veh.mav.heartbeat_send(1, 12, 0, 0, 4)
        fs.wait_heartbeats(2.0)
        fs.stream(_batch(cfg, n=1, duration_s=0.5), speed=10.0)
        got = []
        t_end = time.monotonic() + 1.0
        while time.monotonic() < t_end:
            m = veh.recv_match(blocking=True, timeout=0.05)
            if m is None:
                if got:
                    break
                continue
            got.append(m.get_type())
    finally:
        fs.close()
        veh.close()
    assert got.count("SET_POSITION_TARGET_GLOBAL_INT") == 6
    # tcp client to a local server; then a refused port is a clear LinkError
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)
    tport = srv.getsockname()[1]
    fs = FormationStreamer([f"tcp:127.0.0.1:{tport}"], cfg, ORIGIN, 1)
    conn, _ = srv.accept()
    try:
        rep = fs.stream(_batch(cfg, n=1, duration_s=0.5), speed=10.0)
        time.sleep(0.05)
        data = conn.recv(65536)
    finally:
        fs.close()
        conn.close()
        srv.close()
    parser = mavlink.MAVLink(None)
    assert len(parser.parse_buffer(data) or []) == rep.packets
    with pytest.raises(LinkError, match="cannot connect"):
        FormationStreamer([f"tcp:127.0.0.1:{tport}"], cfg, ORIGIN, 1)
    with pytest.raises(LinkError, match="refused"):
        FormationStreamer(["udpout:10.1.2.3:14550"], cfg, ORIGIN, 1)
    with pytest.raises(LinkError, match="/dev/ttyFORMFLIGHT0"):
        FormationStreamer(["/dev/ttyFORMFLIGHT0,57600"], cfg, ORIGIN, 1, allow_remote=True)
    with pytest.raises(LinkError, match="2 endpoints for 3 UAVs"):
        FormationStreamer(["udpout:127.0.0.1:1", "udpout:127.0.0.1:2"], cfg, ORIGIN, 3)


def test_one_endpoint_per_uav() -> None:
    cfg = MavlinkConfig(profile="raw")
    rxs = [Receiver() for _ in range(3)]
    fs = FormationStreamer([r.endpoint for r in rxs], cfg, ORIGIN, 3)
    try:
        fs.stream(_batch(cfg, n=3, duration_s=0.4), speed=10.0)
    finally:
        fs.close()
    for i, r in enumerate(rxs):
        assert {m.get_srcSystem() for _, m in r.stop(0.05)} == {i + 1}


def test_sink_streams_live_downsampled() -> None:
    t, x, u, p, v = formation_arrays(n=2, duration_s=1.0)
    cfg = MavlinkConfig(profile="ardupilot", rate_hz=10.0)
    rx = Receiver()
    sink = MavlinkSink(rx.endpoint, ORIGIN, 2, cfg, speed=10.0)
    for k in range(t.size):  # the runner calls send() every 25 ms guidance step
        sink.send(SetpointFrame(float(t[k]), x[k], u[k], p[k], v[k]))
    sink.close()
    msgs = [m for _, m in rx.stop()]
    att = [m for m in msgs if m.get_type() == "SET_ATTITUDE_TARGET"]
    assert len(att) == 2 * 11  # t = 0, 0.1, ..., 1.0
    assert sink.report.ticks == 11


def _decoded_setpoints(path: Path, profile: str) -> list[tuple[int, object]]:
    return [(ts, m) for ts, m in read_tlog(path) if m.get_type() == SETPOINT_TYPE[profile]]


@pytest.mark.parametrize("profile", ["ardupilot", "px4", "raw"])
def test_tlog_round_trip_exact(tmp_path: Path, profile: str) -> None:
    cfg = MavlinkConfig(profile=profile)
    batch = _batch(cfg, n=4, duration_s=2.0)
    start = 1_767_225_600.0  # 2026-01-01T00:00:00Z
    out = tmp_path / "sp.tlog"
    rep = export_tlog(batch, cfg, ORIGIN, out, start_unix_s=start, key=KEY)
    assert out.is_file() and not list(tmp_path.glob("*.part"))
    conv = convert(batch, cfg, ORIGIN)
    got = _decoded_setpoints(out, profile)
    assert len(got) == batch.n_samples * 4
    f32 = np.float32
    for j, (ts, m) in enumerate(got):
        k, i = divmod(j, 4)
        assert m.get_srcSystem() == i + 1
        assert ts == round((start + batch.t_s[k] - batch.t_s[0]) * 1e6)
        assert m.time_boot_ms == round((batch.t_s[k] - batch.t_s[0]) * 1000)
        if profile == "ardupilot":
            assert list(m.q) == [float(f32(c)) for c in conv.q_wxyz[k, i]]
            assert m.thrust == float(f32(conv.thrust[k, i]))
        elif profile == "px4":
            assert (m.lat_int, m.lon_int) == (conv.lat_e7[k, i], conv.lon_e7[k, i])
            assert m.alt == float(f32(conv.alt_m[k, i]))
        else:
            assert [m.x, m.y, m.z] == [float(f32(c)) for c in conv.pos_ned_m[k, i]]
            assert [m.vx, m.vy, m.vz] == [float(f32(c)) for c in conv.vel_ned_mps[k, i]]
            assert [m.afx, m.afy, m.afz] == [float(f32(c)) for c in conv.acc_ned_mps2[k, i]]
    if profile == "raw":  # and the positions are the run's desired positions (paper -> NED)
        pos = np.array([[m.x, m.y, m.z] for _, m in got]).reshape(batch.n_samples, 4, 3)
        np.testing.assert_allclose(pos[..., 0], batch.p_des_m[..., 0], atol=1e-3)
        np.testing.assert_allclose(pos[..., 1], batch.p_des_m[..., 2], atol=1e-3)
        np.testing.assert_allclose(pos[..., 2], -batch.p_des_m[..., 1], atol=1e-3)
    assert rep.packets == len(read_tlog(out))
    # signed with KEY: a verifying reader accepts every packet
    parser = mavlink.MAVLink(None)
    parser.signing.secret_key = KEY
    packets = _tlog_packets(out.read_bytes())
    assert len(packets) == rep.packets
    for usec, pkt in packets:
        assert usec >= start * 1e6
        assert parser.parse_buffer(pkt)[0].get_type() != "BAD_DATA"
    assert parser.signing.goodsig_count == rep.packets and parser.signing.badsig_count == 0


def _tlog_packets(data: bytes) -> list[tuple[int, bytes]]:
    """Split a tlog by hand: [8-byte big-endian us][MAVLink 2 packet] records, nothing else in between."""
    out, i = [], 0
    while i < len(data):
        usec = int.from_bytes(data[i : i + 8], "big")
        assert data[i + 8] == 0xFD
        n = 12 + data[i + 9] + (13 if data[i + 10] & 1 else 0)
        out.append((usec, data[i + 8 : i + 8 + n]))
        i += 8 + n
    return out


def _mavlogdump() -> list[str]:
    exe = shutil.which("mavlogdump.py") or str(Path(sys.executable).parent / "mavlogdump.py")
    return [sys.executable, exe]


def test_mavlogdump_reads_export(tmp_path: Path) -> None:
    cfg = MavlinkConfig(profile="px4")
    batch = _batch(cfg, n=3, duration_s=1.0)
    out = tmp_path / "px4.tlog"
    export_tlog(batch, cfg, ORIGIN, out, start_unix_s=1_767_225_600.0)
    res = subprocess.run(
        [*_mavlogdump(), "--types", "SET_POSITION_TARGET_GLOBAL_INT", str(out)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert res.returncode == 0, res.stderr
    lines = [ln for ln in res.stdout.splitlines() if "SET_POSITION_TARGET_GLOBAL_INT" in ln]
    assert len(lines) == 3 * batch.n_samples
    assert lines[0].startswith("2026-01-01 ")


def test_live_sink_through_the_runner() -> None:
    """``formflight run --mavlink``: the runner feeds the sink every guidance step; 25 Hz arrives per UAV."""
    from sim.mavlink import live_sink_for_run
    from sim.runner import run_scenario
    from sim.scenario import load_scenario, with_overrides

    # 40 Hz guidance so the 25 Hz stream is not limited by the guidance rate
    scn = with_overrides(
        load_scenario("paper_scenario1"), **{"scenario.duration_s": 1.0, "scenario.dt_s": 0.025}
    )
    rx = Receiver()
    sink = live_sink_for_run([rx.endpoint], scenario=scn, profile="raw", speed=None)
    out = run_scenario(scn, sinks=(sink,))
    msgs = [m for _, m in rx.stop()]
    n = out.result.n_uav
    sp = [m for m in msgs if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED"]
    assert len(sp) == n * sink.report.ticks and sink.report.ticks >= 25
    first = {m.get_srcSystem(): m for m in reversed(sp)}  # the first message of every UAV
    for i in range(n):
        p = out.result.p_des_m[0, i]
        assert [first[i + 1].x, first[i + 1].y, first[i + 1].z] == pytest.approx(
            [p[0], p[2], -p[1]], abs=1e-3
        )
    with pytest.raises(ValueError, match="--allow-remote"):
        live_sink_for_run(["udpout:192.0.2.1:14550"], scenario=scn)
