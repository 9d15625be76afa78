"""Example and built-in scenario files (TOML); see README "Scenario format"."""

from pathlib import Path

SCENARIO_DIR = Path(__file__).resolve().parent
