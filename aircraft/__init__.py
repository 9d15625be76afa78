"""JSBSim aircraft models authored by formflight, plus per-airframe autopilot configuration.

Layout: ``aircraft/<name>/<name>.xml`` (JSBSim model) and ``aircraft/<name>/autopilot.toml``.
"""

from pathlib import Path

#: Directory holding one sub-directory per aircraft.
AIRCRAFT_DIR = Path(__file__).resolve().parent
