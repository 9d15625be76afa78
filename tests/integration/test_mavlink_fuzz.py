"""A bounded loopback fuzzer against a live ``udpin`` stream (issue 15 D, "done when").

A fake vehicle (pymavlink, 127.0.0.1, sysid 1, heartbeats at 2 Hz, signed when signing is on) receives the
setpoints while an attacker socket on 127.0.0.1 sends, in 300 fixed rounds over ~3 s: random garbage, corrupt
MAVLink 2 frames, heartbeats of another sysid, impostor heartbeats of sysid 1 (unsigned and signed with the wrong
key when signing is on, from the start; without signing, after the vehicle proved itself, since an unsigned
heartbeat cannot be told from the vehicle's), one-byte hijack datagrams, crafted in-size frames, 64 KB datagrams
(~3 MB/s) and a flood. The stream must keep its rate within 5 %, send nothing to the attacker, and count
what it refused.
"""

from __future__ import annotations

import os
import socket
import threading
import time

import numpy as np
import pytest

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402

from sim.frames import GeoOrigin  # noqa: E402
from sim.mavlink import FormationStreamer, MavlinkConfig, SetpointBatch  # noqa: E402
from sim.state import PSI, V  # noqa: E402

ORIGIN = GeoOrigin(47.397742, 8.545594, 300.0)
KEY = bytes(range(101, 133))
ROUNDS, ROUND_S = 300, 0.01
RATE_HZ, DURATION_S = 25.0, 3.0


def _batch(cfg: MavlinkConfig) -> SetpointBatch:
    t = np.arange(int(round(DURATION_S * 40)) + 1) * 0.025
    x = np.zeros((t.size, 1, 6))
    x[..., 0] = 40.0 * t[:, None]
    x[..., 1] = 100.0
    x[..., V] = 40.0
    x[..., PSI] = 0.2
    u = np.zeros((t.size, 1, 3))
    u[..., 1] = 9.8
    v = np.zeros((t.size, 1, 3))
    v[..., 0] = 40.0
    return SetpointBatch.from_arrays(t, x, u, x[..., :3].copy(), v, rate_hz=cfg.setpoint_rate_hz)


def _hb(sysid: int, key: bytes | None) -> bytes:
    mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=1)
    if key is not None:
        mav.signing.secret_key = key
        mav.signing.sign_outgoing = True
        mav.signing.timestamp = int((time.time() - 1420070400) * 1e5) + 10**7  # "newer" than the vehicle's
    return bytes(mavlink.MAVLink_heartbeat_message(1, 3, 0, 0, 4, 3).pack(mav))


class FakeVehicle(threading.Thread):
    """pymavlink vehicle on 127.0.0.1: sends its HEARTBEAT at 2 Hz and records the setpoints' arrival times."""

    def __init__(self, port: int, key: bytes | None) -> None:
        super().__init__(daemon=True)
        self.conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=1, source_component=1)
        if key is not None:  # sign ours; accept only correctly signed setpoints
            self.conn.setup_signing(key, sign_outgoing=True, allow_unsigned_callback=lambda mav, msgid: False)
        self.arrivals: list[float] = []
        self.stop = threading.Event()

    def run(self) -> None:
        next_hb = 0.0
        while not self.stop.is_set():
            now = time.monotonic()
            if now >= next_hb:
                self.conn.mav.heartbeat_send(1, 3, 0, 0, 4)  # FIXED_WING, ARDUPILOTMEGA, ACTIVE
                next_hb = now + 0.5
            m = self.conn.recv_match(blocking=True, timeout=0.005)
            if m is not None and m.get_type() == "SET_POSITION_TARGET_LOCAL_NED":
                self.arrivals.append(time.monotonic())


class Attacker(threading.Thread):
    """Fixed rounds of hostile datagrams to the stream's port; records whatever is sent back to it."""

    def __init__(self, port: int, signing: bool) -> None:
        super().__init__(daemon=True)
        self.target = ("127.0.0.1", port)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.signing = signing
        self.received: list[bytes] = []
        #: unsigned, a forged heartbeat of sysid 1 is a vehicle until one proved itself: impostors start after
        self.vehicle_bound = threading.Event()
        self.sent = 0
        self.sent_bytes = 0

    def _send(self, data: bytes) -> None:
        try:
            self.sock.sendto(data, self.target)
            self.sent += 1
            self.sent_bytes += len(data)
        except (BlockingIOError, ConnectionRefusedError):
            pass

    def run(self) -> None:
        rng = np.random.default_rng(15)
        good = _hb(1, None)
        corrupt = bytearray(good)
        corrupt[-3] ^= 0xFF  # bad CRC
        crafted = (b"\xfd\x00\x00" * 700)[:2000]  # in-size frames that are slow to parse
        oversized = b"\xfd\x00\x00" * 21835  # 64 KB
        foreign = _hb(9, None)
        impostors = [_hb(1, None)] + ([_hb(1, bytes(32))] if self.signing else [])
        t0 = time.monotonic()
        for k in range(ROUNDS):
            self._send(b"\x01")  # the one-byte hijack attempt
            self._send(rng.bytes(int(rng.integers(2, 400))))
            self._send(bytes(corrupt))
            self._send(b"\xfd" + rng.bytes(30))
            self._send(foreign)
            if self.signing or self.vehicle_bound.is_set():
                for imp in impostors:
                    self._send(imp)
            self._send(crafted)
            if k % 2 == 0:
                self._send(oversized)
            for _ in range(8):  # the flood
                self._send(rng.bytes(24))
            try:
                while True:
                    self.received.append(self.sock.recv(65536))
            except (BlockingIOError, ConnectionRefusedError):
                pass
            time.sleep(max(0.0, t0 + (k + 1) * ROUND_S - time.monotonic()))

    def close(self) -> None:
        try:
            while True:
                self.received.append(self.sock.recv(65536))
        except (BlockingIOError, ConnectionRefusedError):
            pass
        self.sock.close()


def _free_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = int(s.getsockname()[1])
    s.close()
    return port


@pytest.mark.parametrize("signing", [False, True], ids=["unsigned", "signed"])
def test_udpin_stream_survives_loopback_fuzz(signing: bool) -> None:
    cfg = MavlinkConfig(profile="raw", rate_hz=RATE_HZ)
    key = KEY if signing else None
    port = _free_port()
    fs = FormationStreamer([f"udpin:127.0.0.1:{port}"], cfg, ORIGIN, 1, key=key)
    attacker = Attacker(port, signing)
    vehicle = FakeVehicle(port, key)
    batch = _batch(cfg)
    try:
        attacker.start()
        time.sleep(0.05)  # the attacker speaks first
        vehicle.start()
        fs.wait_heartbeats(3.0)
        attacker.vehicle_bound.set()
        rep = fs.stream(batch)
    finally:
        fs.close()
        attacker.join(10.0)
        attacker.close()
        time.sleep(0.1)
        vehicle.stop.set()
        vehicle.join(2.0)
        vehicle.conn.close()
    arr = np.asarray(vehicle.arrivals)
    rate = (arr.size - 1) / (arr[-1] - arr[0]) if arr.size > 1 else 0.0
    p50, p99, worst = rep.jitter_us()
    c = {k: getattr(rep, k, "n/a") for k in ("rx_rejected", "rx_dropped", "rx_bad_signature", "rx_parsed_bytes")}
    figures = (
        f"fuzz {'signed' if signing else 'unsigned'}: setpoints {arr.size}/{batch.n_samples} at {rate:.2f} Hz "
        f"(nominal {RATE_HZ:g}); attacker sent {attacker.sent} datagrams / {attacker.sent_bytes / 1e6:.1f} MB, "
        f"got {len(attacker.received)} back; rejected {c['rx_rejected']}, dropped {c['rx_dropped']}, "
        f"bad {rep.rx_bad}, bad-signature {c['rx_bad_signature']}, accepted {rep.rx_messages}; "
        f"parsed {c['rx_parsed_bytes']} B over {rep.ticks} ticks; lateness p50 {p50:.0f} us p99 {p99:.0f} us "
        f"max {worst:.0f} us"
    )
    print("\n" + figures)
    assert attacker.received == [], figures  # not one datagram to the attacker's address
    assert abs(rate - RATE_HZ) <= 0.05 * RATE_HZ, figures
    assert arr.size >= 0.95 * batch.n_samples, figures
    assert rep.rx_rejected > 0 and rep.rx_dropped > 0 and rep.rx_bad > 0, figures
    assert rep.rx_parsed_bytes <= (rep.ticks + 400) * cfg.rx.parse_budget_bytes, figures  # 400: heartbeat wait
    if signing:
        assert rep.rx_bad_signature > 0, figures
