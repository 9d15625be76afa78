"""MAVLink adapter, pure parts: frames, quaternion order, envelope clamps, resampling, config, keys."""

from __future__ import annotations

import hashlib
import math

import numpy as np
import pytest

from sim.frames import GeoOrigin, ned_from_geodetic, paper_from_ned
from sim.mavlink import (
    Envelope,
    LinkError,
    MavlinkConfig,
    SetpointBatch,
    SigningKeyError,
    check_allowed,
    convert,
    key_from_passphrase,
    load_signing_key,
    parse_endpoint,
)
from sim.mavlink.convert import (
    euler_from_quaternion,
    global_from_paper,
    kinematic_accel_ned,
    quaternion_wxyz,
)
from sim.state import PSI, THETA, V

G = 9.8
ORIGIN = GeoOrigin(47.397742, 8.545594, 400.0)


def _batch(
    n: int = 3,
    k: int = 5,
    u: tuple[float, float, float] = (0.0, G, 0.0),
    v: float = 40.0,
    theta: float = 0.0,
    psi: float = 0.0,
) -> SetpointBatch:
    t = np.arange(k) * 0.04
    x = np.zeros((k, n, 6))
    x[..., 1] = 100.0
    x[..., V], x[..., THETA], x[..., PSI] = v, theta, psi
    uu = np.broadcast_to(np.asarray(u, float), (k, n, 3)).copy()
    p = x[..., :3].copy()
    vd = np.zeros((k, n, 3))
    vd[..., 0] = v
    return SetpointBatch(t, x, uu, p, vd)


def test_quaternion_matches_pymavlink_and_inverts() -> None:
    from pymavlink.quaternion import Quaternion

    rng = np.random.default_rng(1)
    for _ in range(50):
        r, p, y = rng.uniform(-1.4, 1.4), rng.uniform(-1.4, 1.4), rng.uniform(-3.1, 3.1)
        q = quaternion_wxyz(np.array(r), np.array(p), np.array(y))
        np.testing.assert_allclose(q, Quaternion([r, p, y]).q, atol=1e-12)
        np.testing.assert_allclose(euler_from_quaternion(q), (r, p, y), atol=1e-9)


def test_quaternion_order_is_w_first() -> None:
    q = quaternion_wxyz(np.array(0.0), np.array(0.0), np.array(math.pi / 2))  # yaw east
    np.testing.assert_allclose(q, [math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4)], atol=1e-12)


def test_kinematic_accel_level_turn_climb() -> None:
    x = np.zeros((3, 6))
    x[:, V] = 40.0
    u = np.array([[0.0, G, 0.0], [0.0, G, 3.0], [2.0, G, 0.0]])
    x[1, PSI] = 0.0  # heading north, right = east
    x[2, THETA] = 0.1  # climbing
    a = kinematic_accel_ned(x, u, G)
    np.testing.assert_allclose(a[0], [0, 0, 0], atol=1e-12)  # gravity removed in level flight
    np.testing.assert_allclose(a[1], [0, 3.0, 0], atol=1e-12)  # a_z right -> east
    # climbing: a_x along velocity (north, up) plus the lift tilt back; dv/dt along v = a_x - g sin(theta)
    v_hat = np.array([math.cos(0.1), 0.0, -math.sin(0.1)])
    assert a[2] @ v_hat == pytest.approx(2.0 - G * math.sin(0.1), abs=1e-9)


def test_kinematic_accel_heading_convention() -> None:
    x = np.zeros((1, 6))
    x[0, V] = 40.0
    x[0, PSI] = math.pi / 2  # psi positive LEFT: flying west
    a = kinematic_accel_ned(x, np.array([[1.0, G, 0.0]]), G)
    np.testing.assert_allclose(a[0], [0.0, -1.0, 0.0], atol=1e-12)  # forward = west = -east


def test_global_round_trip_and_direction() -> None:
    p = np.array([[0.0, 0.0, 0.0], [1000.0, 50.0, 0.0], [0.0, 0.0, 1000.0], [-123.4, 7.0, 567.8]])
    lat, lon, alt = global_from_paper(p, ORIGIN)
    assert lat.dtype == np.int64
    assert lat[0] == round(ORIGIN.lat_deg * 1e7) and lon[0] == round(ORIGIN.lon_deg * 1e7)
    assert lat[1] > lat[0] and lon[1] == lon[0]  # x = north
    assert lon[2] > lon[0] and lat[2] == lat[0]  # z = east
    np.testing.assert_allclose(alt, ORIGIN.alt_m + p[:, 1])
    back = paper_from_ned(ned_from_geodetic(lat / 1e7, lon / 1e7, alt, ORIGIN))
    np.testing.assert_allclose(back, p, atol=0.012)  # degE7 resolution ~1.1 cm


def test_attitude_level_cruise_is_trim() -> None:
    cfg = MavlinkConfig(profile="ardupilot")
    c = convert(_batch(), cfg, ORIGIN)
    np.testing.assert_allclose(c.roll_rad, 0.0)
    np.testing.assert_allclose(c.pitch_rad, cfg.mapping.alpha_1g_rad)  # gamma 0 + alpha at 1 g, ref speed
    np.testing.assert_allclose(c.thrust, cfg.mapping.thrust_cruise)
    np.testing.assert_allclose(c.speed_mps, 40.0)
    np.testing.assert_allclose(c.alt_amsl_m, ORIGIN.alt_m + 100.0)
    assert not c.clamped.any() and sum(c.clamp_counts.values()) == 0


def test_attitude_bank_follows_lift_vector_and_clamps() -> None:
    cfg = MavlinkConfig(profile="ardupilot")
    c = convert(_batch(u=(0.0, G, G * math.tan(math.radians(30)))), cfg, ORIGIN)
    np.testing.assert_allclose(c.roll_rad, math.radians(30), atol=1e-12)  # right turn = right wing down
    c = convert(_batch(u=(0.0, G, 3 * G)), cfg, ORIGIN)
    np.testing.assert_allclose(c.roll_rad, cfg.envelope.bank_max_rad)
    assert c.clamped.all() and c.clamp_counts["bank"] == c.clamped.size


def test_thrust_and_pitch_clamps_counted() -> None:
    cfg = MavlinkConfig(profile="px4-attitude")
    c = convert(_batch(u=(20.0, 4 * G, 0.0)), cfg, ORIGIN)
    np.testing.assert_allclose(c.thrust, 1.0)
    np.testing.assert_allclose(c.pitch_rad, cfg.envelope.pitch_max_rad)
    assert c.clamp_counts["thrust"] == 15 and c.clamp_counts["pitch"] == 15
    assert int(c.clamped.sum()) == 15  # a message counts once however many fields it clamps
    c = convert(_batch(u=(-20.0, G, 0.0)), cfg, ORIGIN)
    np.testing.assert_allclose(c.thrust, 0.0)


def test_speed_clamp_raw_and_px4() -> None:
    b = _batch(v=80.0)
    for prof in ("raw", "px4"):
        c = convert(b, MavlinkConfig(profile=prof, envelope=Envelope(speed_max_mps=50.0)), ORIGIN)
        assert c.clamp_counts["speed"] == 15
    c = convert(b, MavlinkConfig(profile="raw", envelope=Envelope(speed_max_mps=50.0)), ORIGIN)
    np.testing.assert_allclose(np.linalg.norm(c.vel_ned_mps, axis=-1), 50.0)


def test_px4_carrot_ahead_and_raw_ned() -> None:
    b = _batch()
    c = convert(b, MavlinkConfig(profile="px4", px4_lookahead_s=2.0), ORIGIN)
    lat0, _, _ = global_from_paper(b.p_des_m, ORIGIN)
    assert (c.lat_e7 > lat0).all()  # 80 m north of the desired point
    c = convert(b, MavlinkConfig(profile="px4", px4_frame=6), ORIGIN)
    np.testing.assert_allclose(c.alt_m, 100.0)  # relative to home = origin
    c = convert(b, MavlinkConfig(profile="raw"), ORIGIN)
    np.testing.assert_allclose(c.pos_ned_m[..., 2], -100.0)
    np.testing.assert_allclose(c.vel_ned_mps[..., 0], 40.0)
    np.testing.assert_allclose(c.acc_ned_mps2, 0.0, atol=1e-12)


def test_zoh_resampling() -> None:
    dt, T = 0.025, 121
    t = np.arange(T) * dt
    x = np.zeros((T, 2, 6))
    x[..., 0] = np.arange(T)[:, None]  # sample index
    z = np.zeros((T, 2, 3))
    b = SetpointBatch.from_arrays(t, x, z, z, z, 10.0)
    np.testing.assert_allclose(b.t_s, np.arange(31) * 0.1, atol=1e-12)
    np.testing.assert_array_equal(b.x[:, 0, 0], np.arange(31) * 4)
    b = SetpointBatch.from_arrays(t, x, z, z, z, 30.0)  # 1/30 s is not a multiple of dt: hold the latest
    expect = np.floor(np.arange(b.n_samples) / 30.0 / dt + 1e-9)
    np.testing.assert_array_equal(b.x[:, 0, 0], expect)


def test_config_validation_names_field() -> None:
    with pytest.raises(ValueError, match="profile"):
        MavlinkConfig(profile="inav")
    with pytest.raises(ValueError, match="2 Hz"):
        MavlinkConfig(profile="px4", rate_hz=1.0)
    with pytest.raises(ValueError, match="bank_max_rad"):
        Envelope(bank_max_rad=2.0)
    with pytest.raises(ValueError, match="sysid_base"):
        MavlinkConfig(sysid_base=250).source_sysids(7)
    cfg = MavlinkConfig(sysid_base=11, target_sysid_base=1)
    assert cfg.source_sysids(3) == (11, 12, 13) and cfg.vehicle_sysids(3) == (1, 2, 3)
    assert MavlinkConfig(sysid_base=5).vehicle_sysids(2) == (5, 6)


@pytest.mark.parametrize(
    ("text", "kind", "loop"),
    [
        ("udpout:127.0.0.1:14550", "udpout", True),
        ("udpin:127.0.0.1:14550", "udpin", True),
        ("udp:localhost:14550", "udpin", True),
        ("tcp:[::1]:5760", "tcp", True),
        # classified by the address they resolve to, not by their spelling (issue 15 D)
        ("udpout:127.1:14550", "udpout", True),
        ("udpout:0x7f000001:14550", "udpout", True),
        ("udpin:[::ffff:127.0.0.1]:14550", "udpin", True),
        ("udpout:LOCALHOST:14550", "udpout", True),
        ("udpout:127.255.255.254:14550", "udpout", True),
        ("udpout:[::ffff:10.0.0.1]:14550", "udpout", False),
        ("udpout:0x0a000001:14550", "udpout", False),
        ("udpin:[::]:14550", "udpin", False),
        ("udpout:localhost.invalid:14550", "udpout", False),
        ("udpin:0.0.0.0:14550", "udpin", False),
        ("udpout:192.168.1.20:14550", "udpout", False),
        ("tcp:sitl.example.org:5760", "tcp", False),
        ("/dev/ttyUSB0,57600", "serial", False),
        ("serial:/dev/ttyACM0:115200", "serial", False),
    ],
)
def test_endpoint_parse_and_loopback_refusal(text: str, kind: str, loop: bool) -> None:
    ep = parse_endpoint(text)
    assert ep.kind == kind and ep.is_loopback is loop
    if loop:
        check_allowed(ep, allow_remote=False)
    else:
        with pytest.raises(LinkError, match="--allow-remote"):
            check_allowed(ep, allow_remote=False)
        check_allowed(ep, allow_remote=True)


def test_numeric_loopback_forms_stream_to_loopback() -> None:
    """The odd spellings open and reach 127.0.0.1 (they are loopback once resolved)."""
    import socket

    from sim.mavlink.link import open_link

    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.settimeout(1.0)
    port = rx.getsockname()[1]
    try:
        for host in ("127.1", "0x7f000001", "LOCALHOST", "2130706433"):
            link = open_link(parse_endpoint(f"udpout:{host}:{port}"))
            link.write([host.encode()])
            link.close()
            assert rx.recv(100) == host.encode()
    finally:
        rx.close()


def test_endpoint_count_message_names_no_option() -> None:
    from sim.mavlink.stream import assign_endpoints

    with pytest.raises(LinkError) as err:
        assign_endpoints(["udpout:127.0.0.1:1", "udpout:127.0.0.1:2"], 3)
    assert "--to" not in str(err.value) and "one endpoint for all UAVs or exactly 3" in str(err.value)


@pytest.mark.parametrize(
    "text",
    ["udpout:127.0.0.1", "udpout:127.0.0.1:http", "tcp:1.2.3.4:70000", "carrier-pigeon", "/dev/ttyS0,1234"],
)
def test_bad_endpoints(text: str) -> None:
    with pytest.raises(LinkError):
        parse_endpoint(text)


def test_signing_keys(tmp_path) -> None:  # type: ignore[no-untyped-def]
    assert key_from_passphrase("hunter2") == hashlib.sha256(b"hunter2").digest()  # MAVProxy's derivation
    raw = bytes(range(32))
    (tmp_path / "k.bin").write_bytes(raw)
    (tmp_path / "k.hex").write_text(raw.hex() + "\n")
    (tmp_path / "bad").write_bytes(b"short")
    assert load_signing_key(tmp_path / "k.bin") == raw
    assert load_signing_key(tmp_path / "k.hex") == raw
    with pytest.raises(SigningKeyError, match="32 raw bytes"):
        load_signing_key(tmp_path / "bad")
    with pytest.raises(SigningKeyError, match="cannot read"):
        load_signing_key(tmp_path / "missing")
    with pytest.raises(SigningKeyError, match="ASCII"):
        key_from_passphrase("pässword")


def test_default_mapping_matches_formflight_uav_trims() -> None:
    """Level 1 g flight: the pitch estimate reproduces the JSBSim trim alpha of formflight_uav at 30 and 40 m/s
    (aircraft/formflight_uav/autopilot.toml [trim]: alpha 2.435 and 0.273 deg), thrust its trim throttle at 40."""
    cfg = MavlinkConfig(profile="ardupilot")
    for v, alpha_deg in ((30.0, 2.435), (40.0, 0.273)):
        c = convert(_batch(v=v), cfg, ORIGIN)
        assert math.degrees(float(c.pitch_rad[0, 0])) == pytest.approx(alpha_deg, abs=0.1)
    c = convert(_batch(v=40.0), cfg, ORIGIN)
    assert float(c.thrust[0, 0]) == pytest.approx(0.239, abs=1e-9)
    # a 60 deg banked 2 g turn asks for more thrust (induced drag) and more pitch than level flight
    t = convert(_batch(v=40.0, u=(0.0, G, G * math.sqrt(3))), cfg, ORIGIN)
    assert float(t.thrust[0, 0]) > 0.239 and float(t.pitch_rad[0, 0]) > float(c.pitch_rad[0, 0])


def test_rx_limits_validate_and_bound_the_frame() -> None:
    from sim.mavlink import RxLimits

    assert RxLimits().max_datagram_bytes >= 280  # one MAVLink 2 frame always fits
    for name, bad in (("max_datagram_bytes", 100), ("parse_budget_bytes", 0), ("max_chunks_per_tick", True)):
        with pytest.raises(ValueError, match=f"RxLimits.{name}"):
            RxLimits(**{name: bad})
