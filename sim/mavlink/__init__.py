"""MAVLink adapter: formflight setpoints as ArduPilot / PX4 / raw MAVLink 2, streamed live or as .tlog.

The only package that imports pymavlink (via :mod:`sim.mavlink._pymav`, which sets MAVLINK20 first).
Profiles and what each autopilot does with them: :data:`sim.mavlink.config.PROFILE_DOC`.
"""

from __future__ import annotations

from sim.mavlink.config import (
    DEFAULT_PROFILE,
    PROFILE_DOC,
    PROFILES,
    AttitudeMapping,
    Envelope,
    MavlinkConfig,
    RxLimits,
)
from sim.mavlink.convert import Converted, SetpointBatch, convert
from sim.mavlink.encode import InboundSigning, SigningKeyError, key_from_passphrase, load_signing_key
from sim.mavlink.link import Endpoint, LinkError, check_allowed, parse_endpoint
from sim.mavlink.stream import (
    FormationStreamer,
    HeartbeatTimeout,
    MavlinkSink,
    StreamReport,
    live_sink_for_run,
)
from sim.mavlink.tlog import ExportReport, export_tlog, read_tlog

__all__ = [
    "DEFAULT_PROFILE",
    "PROFILES",
    "PROFILE_DOC",
    "AttitudeMapping",
    "Converted",
    "Endpoint",
    "Envelope",
    "ExportReport",
    "FormationStreamer",
    "HeartbeatTimeout",
    "InboundSigning",
    "LinkError",
    "MavlinkConfig",
    "MavlinkSink",
    "RxLimits",
    "SetpointBatch",
    "SigningKeyError",
    "StreamReport",
    "check_allowed",
    "convert",
    "export_tlog",
    "key_from_passphrase",
    "live_sink_for_run",
    "load_signing_key",
    "parse_endpoint",
    "read_tlog",
]
