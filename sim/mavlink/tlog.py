"""``.tlog`` export: the formation's setpoints as timestamped MAVLink 2 packets, written atomically.

A tlog record is an 8-byte big-endian count of microseconds since the Unix epoch followed by one raw packet
(the format MAVProxy/QGroundControl write and mavlogdump.py, MAVExplorer and Mission Planner read).
"""

from __future__ import annotations

import os
import struct
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

from sim.files import chmod_like_new_file
from sim.frames import GeoOrigin
from sim.mavlink._pymav import mavutil
from sim.mavlink.config import MavlinkConfig
from sim.mavlink.convert import SetpointBatch, convert
from sim.mavlink.encode import is_slow_tick, iter_tick_packets, make_encoders

_TS = struct.Struct(">Q")


@dataclass(slots=True)
class ExportReport:
    """What an export wrote: packet counts per message type, clamped setpoints, file size, time span."""

    path: Path
    n_uav: int
    n_samples: int
    packets: int = 0
    by_type: dict[str, int] = field(default_factory=dict)
    clamped_messages: int = 0
    clamp_counts: dict[str, int] = field(default_factory=dict)
    bytes_written: int = 0
    start_unix_s: float = 0.0
    duration_s: float = 0.0


def export_tlog(
    batch: SetpointBatch,
    cfg: MavlinkConfig,
    origin: GeoOrigin,
    out_path: Path | str,
    *,
    start_unix_s: float,
    key: bytes | None = None,
) -> ExportReport:
    """Write ``batch`` (already resampled at the stream rate) as a .tlog at simulated timestamps.

    Sample k is stamped start_unix_s + (t_k - t_0); HEARTBEATs are emitted per UAV at ``cfg.heartbeat_hz`` and
    the ArduPilot slow channels at ``cfg.slow_rate_hz`` of simulated time. The file appears only when
    complete.
    """
    out = Path(out_path)
    n = batch.n_uav
    conv = convert(batch, cfg, origin)
    encoders = make_encoders(cfg, n, key, start_unix_s)
    rep = ExportReport(out, n, batch.n_samples, start_unix_s=start_unix_s)
    rep.clamped_messages = int(conv.clamped.sum())
    rep.clamp_counts = dict(conv.clamp_counts)
    t0 = float(batch.t_s[0])
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{out.name}.", suffix=".part", dir=out.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            t_prev: float | None = None
            for k in range(batch.n_samples):
                t_rel = float(batch.t_s[k]) - t0
                usec = int(round((start_unix_s + t_rel) * 1e6))
                stamp = _TS.pack(usec)
                for enc in encoders:
                    enc.advance_signing_clock(start_unix_s + t_rel)
                if is_slow_tick(t_rel, t_prev, cfg.heartbeat_hz):
                    for enc in encoders:
                        buf = enc.heartbeat()
                        f.write(stamp + buf)
                        rep.packets += 1
                        rep.by_type["HEARTBEAT"] = rep.by_type.get("HEARTBEAT", 0) + 1
                        rep.bytes_written += 8 + len(buf)
                slow = is_slow_tick(t_rel, t_prev, cfg.slow_rate_hz)
                for pkt in iter_tick_packets(conv, k, encoders, cfg, int(round(t_rel * 1000)), slow):
                    f.write(stamp + pkt.buf)
                    rep.packets += 1
                    rep.by_type[pkt.name] = rep.by_type.get(pkt.name, 0) + 1
                    rep.bytes_written += 8 + len(pkt.buf)
                t_prev = t_rel
            rep.duration_s = float(batch.t_s[-1]) - t0
        chmod_like_new_file(tmp)
        os.replace(tmp, out)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    return rep


def read_tlog(path: Path | str, types: tuple[str, ...] | None = None) -> list[tuple[int, object]]:
    """Every message of a .tlog as (timestamp_us, message), in file order (pymavlink's own reader)."""
    conn = mavutil.mavlink_connection(str(path), dialect="ardupilotmega")
    out: list[tuple[int, object]] = []
    try:
        while True:
            msg = conn.recv_match(type=list(types) if types else None, blocking=False)
            if msg is None:
                break
            if msg.get_type() == "BAD_DATA":
                continue
            out.append((int(round(msg._timestamp * 1e6)), msg))
    finally:
        conn.close()
    return out
