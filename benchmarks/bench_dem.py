"""DEM terrain benchmark: load a full SRTM1 tile (3601 x 3601, generated here) cropped to a 20 km box (target
<= 2 s), height queries (target >= 1e7 points/s), plan on that box with 100 extra obstacles (target <= 1 s).

Run: ``python benchmarks/bench_dem.py [--repeat N]``. The tile is written to a temporary directory (26 MB) and
removed afterwards; nothing is downloaded. The obstacles are the 20 km planner benchmark's 100 peaks and
cylinders (planner.maps.benchmark_map) on top of the DEM ground, so the plan is comparable with bench_planner's.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from planner import dem
from planner.maps import benchmark_map
from planner.plan import PAPER_F1_OFFSETS_M, PAPER_F2_OFFSETS_M, PAPER_KW, PlannerConfig, plan_leader_path
from planner.terrain import TerrainMap

N1 = 3601
LAT0, LON0, ALT0 = 47.30, 8.30, 500.0  # the box 0..20 km north and east of the origin stays in N47E008
BOX_M = (0.0, 20000.0)


def srtm1_tile() -> np.ndarray:
    """Rolling terrain of +-25 m about 500 m AMSL (rows north to south), with a few voids."""
    lat = 48.0 - np.arange(N1) / (N1 - 1)
    lon = 8.0 + np.arange(N1) / (N1 - 1)
    a, b = np.radians(lat * 400.0)[:, None], np.radians(lon * 300.0)[None, :]
    h = 500.0 + 15.0 * np.sin(a) * np.cos(b) + 10.0 * np.sin(2.7 * a + 1.0) * np.sin(1.9 * b)
    h[1000:1003, 2000:2004] = np.nan
    return h


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    where = dem.DemPlacement(LAT0, LON0, ALT0, BOX_M, BOX_M, void="fill")
    with tempfile.TemporaryDirectory() as tmp:
        path = dem.write_hgt(Path(tmp) / "N47E008.hgt", srtm1_tile())
        loads, full = [], []
        for _ in range(args.repeat):
            dem._load_cached.cache_clear()
            t0 = time.perf_counter()
            grid = dem.load_dem((path,), where)
            loads.append(time.perf_counter() - t0)
            t0 = time.perf_counter()  # reference: the whole tile read into memory (the loader maps only the crop)
            whole = np.fromfile(path, dtype=">i2").reshape(N1, N1).astype(np.float64)
            full.append(time.perf_counter() - t0)
            del whole
        print(f"tile: {path.stat().st_size} bytes (SRTM1 {N1} x {N1}); {grid.source}")
        print(
            f"load + crop to 20 km box (+1 km margin): median {statistics.median(loads) * 1e3:.0f} ms "
            f"(target <= 2000 ms); reading the whole tile into memory alone: {statistics.median(full) * 1e3:.0f} ms"
        )

    rng = np.random.default_rng(0)
    x, z = rng.uniform(*BOX_M, 1_000_000), rng.uniform(*BOX_M, 1_000_000)
    grid.height_m(x, z)
    rates = []
    for _ in range(max(3, args.repeat)):
        t0 = time.perf_counter()
        for _ in range(5):
            grid.height_m(x, z)
        rates.append(5e6 / (time.perf_counter() - t0))
    print(
        f"DEM height queries (bilinear, 1e6 points a call): {statistics.median(rates) / 1e6:.1f} M points/s "
        "(target >= 10)"
    )

    obst = benchmark_map()
    tm = TerrainMap(base=None, dem=grid, peaks=obst.peaks, cylinders=obst.cylinders, x_range_m=BOX_M, z_range_m=BOX_M)
    xs, zs = x[:200_000], z[:200_000]
    t0 = time.perf_counter()
    tm.height_m(xs, zs)
    comp = xs.size / (time.perf_counter() - t0)
    print(
        f"composed map (DEM + {len(tm.peaks)} peaks + {len(tm.cylinders)} cylinders) height queries: "
        f"{comp / 1e6:.2f} M points/s (the analytic obstacles dominate)"
    )

    cfg = PlannerConfig(goal_m=(20000.0, 100.0, 20000.0))
    t0 = time.perf_counter()
    first = plan_leader_path(tm, cfg, f1_offsets_m=PAPER_F1_OFFSETS_M, f2_offsets_m=PAPER_F2_OFFSETS_M, **PAPER_KW)
    t_first = time.perf_counter() - t0
    times = []
    for _ in range(args.repeat):
        p = plan_leader_path(tm, cfg, f1_offsets_m=PAPER_F1_OFFSETS_M, f2_offsets_m=PAPER_F2_OFFSETS_M, **PAPER_KW)
        times.append(p.planning_time_s)
    print(
        f"plan on the 20 km DEM box with {len(tm.peaks) + len(tm.cylinders)} obstacles: first {t_first:.2f} s "
        f"(raster build {first.preprocess_time_s:.2f} s, raster {first.raster_m:g} m, cached per map), "
        f"then median {statistics.median(times) * 1e3:.0f} ms (target <= 1000 ms); length {first.length_m:.0f} m, "
        f"{first.n_f2_legs} F2 legs, {first.expansions} expansions, {first.footprint_tests} leg tests"
    )


if __name__ == "__main__":
    main()
