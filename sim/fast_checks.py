"""The loop's once-per-second checks screened in one compiled call: the numpy checks run only when one may trip.

:func:`sim.checks.early_stop` (health, terrain strike, collision: numpy on a handful of UAVs, ~0.1 ms a call,
most of a compiled point-mass flight's time) asks a :class:`CompiledScreen` first. The screen answers "clear"
only when none of the checks can trip: the health limits are the same comparisons on the same floats; the
terrain clearance is taken on the compiled height (:func:`planner.terrain_kernel.height_at`, within a few ulp of
numpy's) and must exceed :data:`TERRAIN_MARGIN_M`; every pair's distance must exceed the collision distance by
:data:`PAIR_MARGIN`. Anything else goes to the numpy checks, which decide and word the outcome, so an outcome
and its message are the numpy path's, bit for bit (tests/unit/test_fast_checks.py).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from planner.terrain import TerrainMap
from planner.terrain_kernel import height_at, pack_terrain
from sim.checks import SCREEN_ALL, SCREEN_CLEAR, SCREEN_PAIRS, HealthLimits
from sim.state import THETA, FloatArray, V

#: a UAV the compiled height puts less than this above the terrain goes to the numpy check [m] (the two
#: heights differ by a few ulp, ~1e-13 m at a few hundred metres)
TERRAIN_MARGIN_M = 1e-6
#: a pair within (1 + PAIR_MARGIN) x the collision distance goes to the numpy check
PAIR_MARGIN = 1e-9
#: fleets above this many UAVs: the pairs are left to sim.checks.collision (its grid screen beats n^2 there)
MAX_SCREENED_PAIRS_N = 64


@njit(cache=True)
def _screen(x: FloatArray, e: FloatArray, v_lo: float, v_hi: float, theta_max: float, err_max: float,
            coll_sq: float, prm: FloatArray, peaks: FloatArray, cyl: FloatArray, boxes: FloatArray,
            dem: FloatArray, work: FloatArray) -> int:  # pragma: no cover - compiled
    """SCREEN_CLEAR, SCREEN_PAIRS or SCREEN_ALL for the fleet state x (n, 6) and formation errors e (m, 3)."""
    n = x.shape[0]
    for i in range(n):
        for c in range(6):
            if not math.isfinite(x[i, c]):
                return SCREEN_ALL
        v = x[i, V]
        if not (v_lo <= v <= v_hi) or abs(x[i, THETA]) > theta_max:
            return SCREEN_ALL
    for i in range(e.shape[0]):
        for c in range(e.shape[1]):
            if not abs(e[i, c]) <= err_max:  # NaN goes to numpy too
                return SCREEN_ALL
    for i in range(n):
        clearance = x[i, 1] - height_at(x[i, 0], x[i, 2], prm, peaks, cyl, boxes, dem, work)
        if not clearance > TERRAIN_MARGIN_M:
            return SCREEN_ALL
    if n > MAX_SCREENED_PAIRS_N:
        return SCREEN_PAIRS
    for i in range(n):
        for j in range(i + 1, n):
            dx = x[i, 0] - x[j, 0]
            dy = x[i, 1] - x[j, 1]
            dz = x[i, 2] - x[j, 2]
            if not dx * dx + dy * dy + dz * dz > coll_sq:
                return SCREEN_ALL
    return SCREEN_CLEAR


class CompiledScreen:
    """A callable ``(x (n, 6), e (m, 3)) -> SCREEN_CLEAR | SCREEN_PAIRS | SCREEN_ALL`` (sim.checks) for
    :func:`sim.checks.early_stop`: the fleet's health, terrain clearance and pair distances checked in one
    compiled call (terrain packed once).
    """

    __slots__ = ("_args", "_limits")

    def __init__(self, terrain: TerrainMap, v0_mps: float, collision_distance_m: float,
                 limits: HealthLimits | None = None) -> None:
        if not (math.isfinite(v0_mps) and v0_mps > 0.0):
            raise ValueError(f"CompiledScreen v0_mps={v0_mps} must be a finite speed > 0")
        if not collision_distance_m >= 0.0:
            raise ValueError(f"CompiledScreen collision_distance_m={collision_distance_m} must be >= 0")
        limits = HealthLimits() if limits is None else limits
        packed = pack_terrain(terrain)
        coll = collision_distance_m * (1.0 + PAIR_MARGIN)
        self._limits = (*limits.speed_bounds_mps(v0_mps), limits.theta_max_rad, limits.error_max_m, coll * coll)
        self._args = (*packed.arrays(), np.zeros(max(1, packed.peaks.shape[0])))

    def __call__(self, x: FloatArray, e: FloatArray) -> int:
        """SCREEN_CLEAR, SCREEN_PAIRS or SCREEN_ALL for the fleet state x (n_uav, 6) and formation errors e (n_f, 3)."""
        return int(_screen(x, e, *self._limits, *self._args))


__all__ = ["CompiledScreen"]
