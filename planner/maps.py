"""Generated terrain maps (tests, benchmarks): base terrain plus random Gaussian peaks and cylinders (R43-R46).

Randomness only through the injected ``np.random.Generator``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from planner.terrain import BaseTerrain, Cylinder, GaussianPeak, TerrainMap


def random_map(
    rng: np.random.Generator,
    *,
    size_m: float = 2000.0,
    n_obstacles: int = 10,
    cylinder_fraction: float = 0.3,
    peak_height_m: tuple[float, float] = (150.0, 800.0),
    peak_sigma_m: tuple[float, float] = (60.0, 250.0),
    cylinder_radius_m: tuple[float, float] = (40.0, 200.0),
    cylinder_height_m: tuple[float, float] = (150.0, 600.0),
    clear_points_m: Sequence[tuple[float, float]] = (),
    clear_radius_m: float = 300.0,
    base: BaseTerrain | None = None,
) -> TerrainMap:
    """Square map [0, size_m]^2 with ``n_obstacles`` random peaks and cylinders.

    Parameters
    ----------
    rng : source of randomness.
    size_m : map side [m].
    n_obstacles : number of obstacles; a fraction ``cylinder_fraction`` are cylinders, the rest Gaussian peaks.
    peak_height_m, peak_sigma_m, cylinder_radius_m, cylinder_height_m : uniform ranges [m].
    clear_points_m : (x, z) points (e.g. start and goal) kept free of obstacles within ``clear_radius_m``
        (cylinder edge or peak 2-sigma radius).
    base : base terrain (default: the paper's base terrain, hills of +-14 m).
    """
    if size_m <= 0 or n_obstacles < 0 or not 0.0 <= cylinder_fraction <= 1.0:
        raise ValueError(
            f"random_map: size_m={size_m} must be > 0, n_obstacles={n_obstacles} >= 0, "
            f"cylinder_fraction={cylinder_fraction} in [0, 1]"
        )
    clear = np.array(clear_points_m, dtype=float).reshape(-1, 2)
    peaks: list[GaussianPeak] = []
    cyls: list[Cylinder] = []
    n_cyl = int(round(cylinder_fraction * n_obstacles))
    attempts = 0
    while len(peaks) + len(cyls) < n_obstacles and attempts < 100 * max(n_obstacles, 1):
        attempts += 1
        x, z = rng.uniform(0.0, size_m, 2)
        if len(cyls) < n_cyl:
            r = rng.uniform(*cylinder_radius_m)
            reach = r
        else:
            sx, sz = rng.uniform(*peak_sigma_m, 2)
            reach = 2.0 * max(sx, sz)
        if clear.size and np.min(np.hypot(clear[:, 0] - x, clear[:, 1] - z)) < clear_radius_m + reach:
            continue
        if len(cyls) < n_cyl:
            cyls.append(Cylinder(float(x), float(z), float(r), float(rng.uniform(*cylinder_height_m))))
        else:
            peaks.append(GaussianPeak(float(x), float(z), float(rng.uniform(*peak_height_m)), float(sx), float(sz)))
    return TerrainMap(
        base=base if base is not None else BaseTerrain(),
        peaks=tuple(peaks),
        cylinders=tuple(cyls),
        x_range_m=(0.0, float(size_m)),
        z_range_m=(0.0, float(size_m)),
    )


def benchmark_map(seed: int = 7, size_m: float = 20000.0, n_obstacles: int = 100) -> TerrainMap:
    """The benchmark's generated map: 20 km x 20 km, 100 obstacles, start (0, 0) and goal corner kept clear."""
    rng = np.random.default_rng(seed)
    return random_map(
        rng,
        size_m=size_m,
        n_obstacles=n_obstacles,
        peak_sigma_m=(100.0, 500.0),
        cylinder_radius_m=(100.0, 500.0),
        clear_points_m=((0.0, 0.0), (size_m, size_m)),
        clear_radius_m=math.hypot(200.0, 200.0),
    )
