"""The single import of pymavlink in formflight (MAVLink 2, ardupilotmega dialect, a superset of common)."""

from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"  # must precede the mavutil import: selects the v2.0 dialects

from pymavlink import mavutil  # type: ignore[import-untyped]  # noqa: E402
from pymavlink.dialects.v20 import ardupilotmega as mavlink  # type: ignore[import-untyped]  # noqa: E402

__all__ = ["mavlink", "mavutil"]
