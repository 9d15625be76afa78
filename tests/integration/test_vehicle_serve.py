"""The ``vehicle serve`` peer in process: what it does with each profile's messages, and the guide's estimate.

Messages travel over a real loopback socket; the server is ticked (or polled) by hand with chosen clock values,
so the 3 s / 1 s fallbacks are checked without waiting for them.
"""

from __future__ import annotations

import math
import socket
from collections.abc import Iterator

import numpy as np
import pytest

pytest.importorskip("jsbsim")

from sim.frames import geodetic_from_ned, ned_from_paper  # noqa: E402
from sim.mavlink._pymav import mavlink  # noqa: E402
from sim.mavlink.encode import UavEncoder, new_parser, parse_bytes  # noqa: E402
from sim.mavlink.guide import VehicleTrack, update_track  # noqa: E402
from sim.mavlink.link import parse_endpoint  # noqa: E402
from sim.mavlink.vehicle import (  # noqa: E402
    ARDUPLANE_GUIDED_TIMEOUT_S,
    PX4_OFFBOARD_LOSS_S,
    STREAMS,
    VehicleServer,
    mode_name,
)
from sim.runner import initial_state  # noqa: E402
from sim.scenario import load_scenario  # noqa: E402

SCN = load_scenario("paper_scenario1")


def _port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Peer:
    """A ground station socket talking to one served vehicle."""

    def __init__(self, srv: VehicleServer, port: int) -> None:
        self.srv, self.port = srv, port
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.enc = UavEncoder(255, 190, 1, 1)

    def send(self, msg: object, now: float) -> None:
        self.sock.sendto(self.enc.pack(msg), ("127.0.0.1", self.port))
        for _ in range(50):  # loopback delivery is immediate, but not synchronous
            before = self.srv.counters[0].rx_messages
            self.srv.poll(now)
            if self.srv.counters[0].rx_messages > before:
                return
        raise AssertionError("the vehicle did not receive the message")

    def received(self) -> list[object]:
        out = []
        while True:
            try:
                data = self.sock.recv(4096)
            except BlockingIOError:
                return out
            out.extend(parse_bytes(new_parser(), data)[0])


def _server(mode: str, autopilot: str, port: int) -> VehicleServer:
    x0 = initial_state(SCN, np.random.default_rng(0))[:1]
    return VehicleServer([parse_endpoint(f"udpin:127.0.0.1:{port}")], [1], x0, SCN.geo_origin(),
                         aircraft="formflight_uav", autopilot=autopilot, mode=mode)


@pytest.fixture
def ardu() -> Iterator[tuple[VehicleServer, Peer]]:
    port = _port()
    srv = _server("guided", "ardupilot", port)
    peer = Peer(srv, port)
    peer.send(peer.enc.mav.heartbeat_encode(6, 8, 0, 0, 4), 0.0)
    yield srv, peer
    srv.close()


@pytest.fixture
def px4() -> Iterator[tuple[VehicleServer, Peer]]:
    port = _port()
    srv = _server("loiter", "px4", port)
    peer = Peer(srv, port)
    peer.send(peer.enc.mav.heartbeat_encode(6, 8, 0, 0, 4), 0.0)
    yield srv, peer
    srv.close()


def _att(peer: Peer, roll_rad: float, thrust: float, mask: int = 7) -> object:
    q = [math.cos(roll_rad / 2), math.sin(roll_rad / 2), 0.0, 0.0]
    return peer.enc.mav.set_attitude_target_encode(0, 1, 1, mask, q, 0, 0, 0, thrust)


def test_arduplane_axes_fall_back_3s_after_their_last_message(ardu: tuple[VehicleServer, Peer]) -> None:
    srv, peer = ardu
    peer.send(_att(peer, 0.4, 0.8), 10.0)
    a_x, a_y, a_z = srv.command_force(0, 10.0 + ARDUPLANE_GUIDED_TIMEOUT_S - 0.1)
    assert a_z == pytest.approx(a_y * math.tan(0.4), rel=1e-6) and a_x > 2.0  # banked, thrust above cruise
    # thrust alone refreshed (attitude ignored, bit 7): the attitude axis falls back, thrust stays
    peer.send(_att(peer, 0.0, 0.8, mask=7 | 0x80), 12.0)
    a_x, a_y, a_z = srv.command_force(0, 13.5)
    assert abs(a_z) < 1e-9 and a_x > 2.0 and srv.controls[0].fallbacks == 1
    a_x, a_y, a_z = srv.command_force(0, 15.5)  # both axes stale: level hold at the start speed
    assert abs(a_z) < 1e-9 and abs(a_x) < 0.5


def test_arduplane_guided_change_speed_sets_the_hold(ardu: tuple[VehicleServer, Peer]) -> None:
    srv, peer = ardu
    peer.send(peer.enc.mav.command_int_encode(1, 1, 0, mavlink.MAV_CMD_GUIDED_CHANGE_SPEED, 0, 0, 0.0, 35.0,
                                              0.0, 0.0, 0, 0, 0.0), 1.0)
    assert srv.controls[0].hold_speed_mps == 35.0
    a_x, _, _ = srv.command_force(0, 1.0)  # nothing fresh: hold, slowing towards 35 m/s
    assert a_x < -1.0


def test_not_guided_ignores_setpoints(px4: tuple[VehicleServer, Peer]) -> None:
    srv, peer = px4
    peer.send(_att(peer, 0.4, 0.8), 1.0)
    assert srv.controls[0].setpoints == 0 and srv.controls[0].ignored == 1
    assert abs(srv.command_force(0, 1.1)[2]) < 1e-9


def test_px4_offboard_needs_a_stream_then_flies_to_the_point(px4: tuple[VehicleServer, Peer]) -> None:
    srv, peer = px4
    mode = peer.enc.mav.command_long_encode(1, 1, mavlink.MAV_CMD_DO_SET_MODE, 0, 1, 6, 0, 0, 0, 0, 0)
    peer.send(mode, 1.0)
    assert srv.controls[0].mode == "loiter"  # denied: no setpoint stream yet
    acks = [m for m in peer.received() if m.get_type() == "COMMAND_ACK"]
    assert acks and acks[-1].result == 2
    # a target 500 m east of the north-flying vehicle
    x = srv.x[0]
    lat, lon, alt = geodetic_from_ned(ned_from_paper(x[:3]) + np.array([0.0, 500.0, 0.0]), SCN.geo_origin())
    tgt = peer.enc.mav.set_position_target_global_int_encode(0, 1, 1, 5, 3576, int(lat * 1e7), int(lon * 1e7),
                                                             float(alt), 0, 0, 0, 0, 0, 0, 0, 0)
    peer.send(tgt, 2.0)
    peer.send(mode, 2.1)
    assert srv.controls[0].mode == "offboard"
    peer.send(tgt, 2.2)
    assert srv.command_force(0, 2.3)[2] > 2.0  # turning right, towards the east
    assert abs(srv.command_force(0, 2.2 + PX4_OFFBOARD_LOSS_S + 0.1)[2]) < 1e-9  # loss: level hold
    assert srv.controls[0].fallbacks == 1


def test_message_interval_and_heartbeat(ardu: tuple[VehicleServer, Peer]) -> None:
    srv, peer = ardu
    req = peer.enc.mav.command_long_encode(1, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                           STREAMS["ATTITUDE"], 1e6 / 25, 0, 0, 0, 0, 0)
    peer.send(req, 1.0)
    assert srv.per_rates[0]["ATTITUDE"] == pytest.approx(25.0)
    srv.publish(1.0)
    msgs = peer.received()
    hb = [m for m in msgs if m.get_type() == "HEARTBEAT"]
    assert hb and mode_name(hb[0].autopilot, hb[0].custom_mode) == "guided" and hb[0].custom_mode == 15
    assert any(m.get_type() == "COMMAND_ACK" and m.result == 0 for m in msgs)
    srv.honour_intervals = False
    peer.send(req, 2.0)
    assert any(m.get_type() == "COMMAND_ACK" and m.result == 3 for m in peer.received())


def test_guide_estimate_matches_the_vehicle_state(ardu: tuple[VehicleServer, Peer]) -> None:
    """GLOBAL_POSITION_INT from the peer -> the guide's paper-frame state: cm and 1e-3 rad of the truth."""
    srv, peer = ardu
    for k in range(30):  # fly a little with a right bank so psi and theta are not trivial
        peer.send(_att(peer, 0.3, 0.4), 0.1 * k)
        srv.tick(0.1 * k)
    srv.publish(1e6)
    pos = [m for m in peer.received() if m.get_type() == "GLOBAL_POSITION_INT"][-1]
    tr = VehicleTrack(1)
    boot = pos.time_boot_ms / 1000.0
    update_track(tr, pos, boot + 5.0, SCN.geo_origin())
    x_est, age = tr.state(boot + 5.0, dead_reckon=False)
    assert age == 0.0  # the first sample fixes the clock offset
    truth = srv.x[0]
    assert np.abs(x_est[:3] - truth[:3]).max() < 0.05
    assert x_est[3] == pytest.approx(truth[3], abs=0.02)
    assert x_est[4] == pytest.approx(truth[4], abs=2e-3) and x_est[5] == pytest.approx(truth[5], abs=2e-3)
    assert truth[5] < -0.01  # it did turn right (psi positive left)
