"""Campaign files shipped with formflight (``formflight campaign NAME``)."""

from pathlib import Path

CAMPAIGN_DIR = Path(__file__).resolve().parent
