"""Converted field values -> packed MAVLink 2 packets (per-UAV system ids, sequence numbers and signing).

Each UAV has its own :class:`UavEncoder` (source system id, sequence counter and signing stream), so one
socket or one ``.tlog`` can carry the whole formation.
"""

from __future__ import annotations

import hashlib
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sim.mavlink._pymav import mavlink
from sim.mavlink.config import MavlinkConfig
from sim.mavlink.convert import Converted

#: type_mask values (a set bit means "ignore").
ATT_MASK_QUAT_THRUST = 0b00000111  # ignore body roll/pitch/yaw rates: use quaternion + thrust
POS_MASK_POSITION_ONLY = 0x0DF8  # 3576: ignore velocity, acceleration, yaw, yaw rate
POS_MASK_POS_VEL_ACC = 0x0C00  # 3072: ignore yaw, yaw rate
MAV_FRAME_LOCAL_NED = 1
MAV_FRAME_GLOBAL = 0  # COMMAND_INT altitude AMSL
SPEED_TYPE_AIRSPEED = 0
MAV_TYPE_ONBOARD_CONTROLLER = 18
MAV_AUTOPILOT_INVALID = 8
MAV_STATE_ACTIVE = 4
SIGNING_EPOCH_S = 1420070400  # MAVLink 2 signing timestamps count 10 us since 2015-01-01


class SigningKeyError(ValueError):
    """A signing key file or passphrase is unusable; the message says why and how to fix it."""


def key_from_passphrase(passphrase: str) -> bytes:
    """32-byte signing key from a passphrase, as MAVProxy's ``signing setup`` derives it: sha256(ascii)."""
    try:
        raw = passphrase.encode("ascii")
    except UnicodeEncodeError:
        raise SigningKeyError(
            "--passphrase must be ASCII (MAVProxy hashes the ASCII bytes); pick another"
        ) from None
    if not raw:
        raise SigningKeyError("--passphrase is empty; give a non-empty passphrase or use --signing-key FILE")
    return hashlib.sha256(raw).digest()


def load_signing_key(path: Path | str) -> bytes:
    """Read a 32-byte key: a file of exactly 32 raw bytes, or 64 hex characters (whitespace ignored)."""
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise SigningKeyError(
            f"--signing-key {p}: cannot read ({exc.strerror}); give an existing key file"
        ) from None
    if len(data) == 32:
        return data
    text = b"".join(data.split())
    if len(text) == 64:
        try:
            return bytes.fromhex(text.decode("ascii"))
        except (ValueError, UnicodeDecodeError):
            pass
    raise SigningKeyError(
        f"--signing-key {p} holds {len(data)} bytes: expected 32 raw bytes or 64 hex characters "
        "(make one with: head -c 32 /dev/urandom > key.bin)"
    )


def signing_timestamp(unix_s: float) -> int:
    """MAVLink 2 signing timestamp (10 us units since 2015-01-01) for a Unix time."""
    return max(0, int((unix_s - SIGNING_EPOCH_S) * 1e5))


class UavEncoder:
    """Packs messages as one UAV: its source system/component id, sequence numbers and signing stream."""

    __slots__ = ("mav", "target_system", "target_component", "signed")

    def __init__(
        self,
        sysid: int,
        compid: int,
        target_system: int,
        target_component: int,
        key: bytes | None = None,
        link_id: int = 0,
        start_unix_s: float | None = None,
    ) -> None:
        self.mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.mav.robust_parsing = True
        self.target_system = target_system
        self.target_component = target_component
        self.signed = key is not None
        if key is not None:
            s = self.mav.signing
            s.secret_key = key
            s.sign_outgoing = True
            s.link_id = link_id
            s.timestamp = signing_timestamp(time.time() if start_unix_s is None else start_unix_s)

    def advance_signing_clock(self, unix_s: float) -> None:
        """Keep the signing timestamp at least ``unix_s`` (monotonic; pymavlink adds 1 per packet)."""
        if self.signed:
            self.mav.signing.timestamp = max(self.mav.signing.timestamp, signing_timestamp(unix_s))

    def pack(self, msg: object) -> bytes:
        """Serialise (and sign) one message; advances this UAV's sequence number."""
        buf: bytes = msg.pack(self.mav)  # type: ignore[attr-defined]
        self.mav.seq = (self.mav.seq + 1) % 256
        return buf

    def heartbeat(self) -> bytes:
        """HEARTBEAT as an onboard controller (MAV_TYPE_ONBOARD_CONTROLLER, MAV_AUTOPILOT_INVALID, ACTIVE)."""
        return self.pack(
            self.mav.heartbeat_encode(
                MAV_TYPE_ONBOARD_CONTROLLER, MAV_AUTOPILOT_INVALID, 0, 0, MAV_STATE_ACTIVE
            )
        )


@dataclass(frozen=True, slots=True)
class Packet:
    """One packed message: which UAV, its message name, and the bytes."""

    uav: int
    name: str
    buf: bytes


def make_encoders(
    cfg: MavlinkConfig, n_uav: int, key: bytes | None = None, start_unix_s: float | None = None
) -> list[UavEncoder]:
    """One encoder per UAV with the configured source ids and targets."""
    src = cfg.source_sysids(n_uav)
    dst = cfg.vehicle_sysids(n_uav)
    return [
        UavEncoder(src[i], cfg.compid, dst[i], cfg.target_compid, key, cfg.link_id, start_unix_s)
        for i in range(n_uav)
    ]


def is_slow_tick(t_s: float, t_prev_s: float | None, rate_hz: float) -> bool:
    """True when [t_prev, t] crosses a multiple of 1 / rate_hz (always for the first tick)."""
    if t_prev_s is None:
        return True
    return int(t_s * rate_hz + 1e-9) > int(t_prev_s * rate_hz + 1e-9)


def tick_messages(
    conv: Converted, k: int, i: int, enc: UavEncoder, cfg: MavlinkConfig, time_boot_ms: int, slow: bool
) -> list[object]:
    """The messages of sample k for UAV i (not yet packed): the profile's setpoint, plus slow channels."""
    m = enc.mav
    ts, tc = enc.target_system, enc.target_component
    msgs: list[object] = []
    tb = int(time_boot_ms) & 0xFFFFFFFF
    if conv.q_wxyz is not None:
        assert conv.thrust is not None
        q = conv.q_wxyz[k, i]
        msgs.append(
            m.set_attitude_target_encode(
                tb,
                ts,
                tc,
                ATT_MASK_QUAT_THRUST,
                [float(q[0]), float(q[1]), float(q[2]), float(q[3])],
                0.0,
                0.0,
                0.0,
                float(conv.thrust[k, i]),
            )
        )
        if slow and conv.speed_mps is not None and conv.alt_amsl_m is not None:
            msgs.append(
                m.command_int_encode(
                    ts,
                    tc,
                    MAV_FRAME_GLOBAL,
                    mavlink.MAV_CMD_GUIDED_CHANGE_SPEED,
                    0,
                    0,
                    float(SPEED_TYPE_AIRSPEED),
                    float(conv.speed_mps[k, i]),
                    float(cfg.speed_accel_mps2),
                    0.0,
                    0,
                    0,
                    0.0,
                )
            )
            msgs.append(
                m.command_int_encode(
                    ts,
                    tc,
                    MAV_FRAME_GLOBAL,
                    mavlink.MAV_CMD_GUIDED_CHANGE_ALTITUDE,
                    0,
                    0,
                    0.0,
                    0.0,
                    float(cfg.alt_rate_mps),
                    0.0,
                    0,
                    0,
                    float(conv.alt_amsl_m[k, i]),
                )
            )
    elif conv.lat_e7 is not None:
        assert conv.lon_e7 is not None and conv.alt_m is not None
        msgs.append(
            m.set_position_target_global_int_encode(
                tb,
                ts,
                tc,
                cfg.px4_frame,
                POS_MASK_POSITION_ONLY,
                int(conv.lat_e7[k, i]),
                int(conv.lon_e7[k, i]),
                float(conv.alt_m[k, i]),
                0.0,
                0.0,
                0.0,
                0.0,
                0.0,
                0.0,
                0.0,
                0.0,
            )
        )
    else:
        assert conv.pos_ned_m is not None and conv.vel_ned_mps is not None and conv.acc_ned_mps2 is not None
        p, v, a = conv.pos_ned_m[k, i], conv.vel_ned_mps[k, i], conv.acc_ned_mps2[k, i]
        msgs.append(
            m.set_position_target_local_ned_encode(
                tb,
                ts,
                tc,
                MAV_FRAME_LOCAL_NED,
                POS_MASK_POS_VEL_ACC,
                float(p[0]),
                float(p[1]),
                float(p[2]),
                float(v[0]),
                float(v[1]),
                float(v[2]),
                float(a[0]),
                float(a[1]),
                float(a[2]),
                0.0,
                0.0,
            )
        )
    return msgs


def iter_tick_packets(
    conv: Converted, k: int, encoders: list[UavEncoder], cfg: MavlinkConfig, time_boot_ms: int, slow: bool
) -> Iterator[Packet]:
    """Packed messages of sample k for every UAV, in UAV order."""
    for i, enc in enumerate(encoders):
        for msg in tick_messages(conv, k, i, enc, cfg, time_boot_ms, slow):
            yield Packet(i, msg.get_type(), enc.pack(msg))  # type: ignore[attr-defined]


def new_parser() -> object:
    """A tolerant MAVLink 2 parser for incoming bytes (bad data becomes BAD_DATA, never an exception)."""
    p = mavlink.MAVLink(None)
    p.robust_parsing = True
    return p


def parse_bytes(parser: object, data: bytes) -> tuple[list[object], int]:
    """Parse a chunk of incoming bytes: (messages, number of bad or unparsable packets).

    Only messages of a known type with a correct CRC count as messages: ``BAD_DATA`` (bad prefix, CRC or
    length) and ``MAVLink_unknown`` (an id outside the dialect, which is what garbage often decodes to)
    are bad.
    """
    try:
        msgs = parser.parse_buffer(data) or []  # type: ignore[attr-defined]
    except Exception:  # noqa: BLE001 - hostile input must never stop a stream
        return [], 1
    good = [m for m in msgs if m.get_type() != "BAD_DATA" and not isinstance(m, mavlink.MAVLink_unknown)]
    return good, len(msgs) - len(good)


#: MAVLink 2 signing: a new stream's first timestamp may lag the local clock by at most 1 minute (10 us units).
NEW_STREAM_MAX_LAG = 6_000_000


class InboundSigning:
    """Checks incoming MAVLink 2 signatures and their replay rules (the MAVLink signing specification).

    A message is accepted only if it is signed, its 48-bit signature equals sha256(key + frame)[:6], and
    its timestamp is newer than the last accepted one of its (link id, sysid, compid) stream; a stream's
    first timestamp may lag the local timestamp (the newest one seen, at least the wall clock) by at most
    one minute. The state changes only on an accepted message, so a forged frame cannot poison the replay
    window (pymavlink records the timestamp before it checks the signature).
    """

    __slots__ = ("key", "timestamp", "streams", "unsigned", "bad_signature", "replayed", "accepted")

    def __init__(self, key: bytes, now_unix_s: float | None = None) -> None:
        if len(key) != 32:
            raise SigningKeyError(f"signing key has {len(key)} bytes; expected 32")
        self.key = key
        self.timestamp = signing_timestamp(time.time() if now_unix_s is None else now_unix_s)
        self.streams: dict[tuple[int, int, int], int] = {}
        self.unsigned = self.bad_signature = self.replayed = self.accepted = 0

    def accept(self, msg: Any) -> bool:
        """Whether ``msg`` (a parsed pymavlink message) is correctly signed and fresh; counts the reason."""
        buf = bytes(getattr(msg, "_msgbuf", b""))
        header = getattr(msg, "_header", None)
        if (
            len(buf) < 12 + 13
            or buf[0] != mavlink.PROTOCOL_MARKER_V2
            or header is None
            or not header.incompat_flags & mavlink.MAVLINK_IFLAG_SIGNED
        ):
            self.unsigned += 1
            return False
        if hashlib.sha256(self.key + buf[:-6]).digest()[:6] != buf[-6:]:
            self.bad_signature += 1
            return False
        link_id = buf[-13]
        ts = int.from_bytes(buf[-12:-6], "little")
        stream = (link_id, int(header.srcSystem), int(header.srcComponent))
        last = self.streams.get(stream)
        if (last is not None and ts <= last) or (last is None and ts + NEW_STREAM_MAX_LAG < self.timestamp):
            self.replayed += 1
            return False
        self.streams[stream] = ts
        self.timestamp = max(self.timestamp, ts)
        self.accepted += 1
        return True


def is_vehicle_heartbeat(msg: Any, sysid: int) -> bool:
    """A HEARTBEAT from system ``sysid`` sent by an autopilot (not by a GCS or another onboard controller)."""
    return bool(
        msg.get_type() == "HEARTBEAT"
        and msg.get_srcSystem() == sysid
        and msg.autopilot != MAV_AUTOPILOT_INVALID
    )
