"""Generate the sample DEM ``valley_N47E008.tif`` that scenarios/dem_valley.toml flies over (run from the repo root).

A synthetic, SRTM-like 1 arc-second grid (int16 metres above mean sea level, GDAL no-data -32768, two void nodes)
around the default origin (47.397742 N, 8.545594 E, site altitude 480 m): a valley floor rising gently to the
north-east, a 600 m ridge across the diagonal of the 2 km planning box with a flat-bottomed pass 40 m above the
site and about 110 m wide at 70 m (Formation 2 fits through it at y = 100 m, Formation 1 does not), and a
deterministic +-4 m roughness. It is made from a formula, not from survey data: no licence terms attach to it
beyond the project's own. Output: 180 x 289 nodes, lat 47.380..47.430, lon 8.520..8.600 (28 kB, deflate).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from planner.dem import wgs84_radii_m, write_geotiff

LAT0, LON0, SITE_M = 47.397742, 8.545594, 480.0
NORTH, SOUTH, WEST, EAST = 47.43, 47.38, 8.52, 8.60
STEP = 1.0 / 3600.0
OUT = Path(__file__).resolve().parent / "valley_N47E008.tif"


def valley_m(x: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Height above the site [m] at scenario-frame (x north, z east) positions about the origin."""
    d = (x + z - 2000.0) / math.sqrt(2.0)  # across the ridge
    s = (x - z) / math.sqrt(2.0)  # along the ridge (0 at the box's centre)
    ridge = 600.0 * np.exp(-((d / 150.0) ** 2)) * (1.0 - (1.0 - 40.0 / 600.0) * np.exp(-((s / 80.0) ** 8)))
    floor = 0.01 * (x + z) + 4.0 * np.sin(x / 37.0) * np.cos(z / 53.0)
    return floor + ridge


def main() -> None:
    """Write the GeoTIFF next to this script."""
    lat = NORTH - STEP * np.arange(round((NORTH - SOUTH) / STEP))  # rows north to south
    lon = WEST + STEP * np.arange(round((EAST - WEST) / STEP) + 1)
    r_m, r_n = wgs84_radii_m(LAT0)
    x = np.radians(lat - LAT0)[:, None] * r_m
    z = np.radians(lon - LON0)[None, :] * r_n * math.cos(math.radians(LAT0))
    h = np.rint(SITE_M + valley_m(x, z))
    h[120, 60] = h[121, 60] = np.nan  # two voids on the valley floor (filled by terrain.void = "fill")
    h = np.where(np.isfinite(h), h, -32768.0)
    write_geotiff(
        OUT,
        h.astype(np.int16),
        north_deg=NORTH,
        west_deg=WEST,
        dlat_deg=STEP,
        dlon_deg=STEP,
        nodata=-32768,
        dtype=np.int16,
    )
    print(f"{OUT}: {h.shape[0]} x {h.shape[1]} nodes, {OUT.stat().st_size} bytes")


if __name__ == "__main__":
    main()
