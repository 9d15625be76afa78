"""Run-time checks: fleet health (divergence), terrain strike and collision, early in the loop and exact after it."""

from __future__ import annotations

import math
import re
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from planner.terrain import TerrainMap
from sim.metrics import Proximity, closest_pair
from sim.state import THETA, FloatArray, Outcome, V

#: what a screen passed to :func:`early_stop` answers: nothing can trip / only the collision check remains (a
#: large fleet) / run every check
SCREEN_CLEAR, SCREEN_PAIRS, SCREEN_ALL = 0, 1, 2


class WallTimeout(RuntimeError):
    """A run took longer in wall time than it was allowed (a campaign's ``case_timeout_s``)."""


@dataclass(frozen=True, slots=True)
class HealthLimits:
    """When a run is declared diverged: speeds outside [min, max] x the leader's initial speed, |theta| beyond
    ``theta_max_rad``, or a formation error above ``error_max_m``.
    """

    speed_min_ratio: float = 0.25
    speed_max_ratio: float = 3.0
    theta_max_rad: float = math.radians(80.0)
    error_max_m: float = 2000.0

    def speed_bounds_mps(self, v0_mps: float) -> tuple[float, float]:
        """The speeds [m/s] a UAV must stay within, for the leader's initial speed v0_mps."""
        return self.speed_min_ratio * v0_mps, self.speed_max_ratio * v0_mps

    def __post_init__(self) -> None:
        if not 0.0 < self.speed_min_ratio < 1.0 < self.speed_max_ratio:
            raise ValueError(f"HealthLimits: need 0 < speed_min_ratio < 1 < speed_max_ratio, got "
                             f"{self.speed_min_ratio}, {self.speed_max_ratio}")
        if not 0.0 < self.theta_max_rad < math.pi / 2 or not self.error_max_m > 0.0:
            raise ValueError("HealthLimits: theta_max_rad must be in (0, pi/2) and error_max_m > 0")


def exact_outcome(
    xs: FloatArray, terrain: TerrainMap, coll_m: float, k_end: int, outcome: Outcome, detail: str, dt_s: float,
    proximity: Proximity | None = None, fault_uav: int | None = None, after_last: bool = False,
) -> tuple[int, Outcome, str, int | None]:
    """Re-check terrain and collisions at every step (the loop only checks periodically); earliest event wins.

    Returns (steps kept, outcome, detail, the UAV that ended the run: ``fault_uav`` as the loop found it unless
    an earlier event replaces it; for a collision the lower index of the pair). The loop's own event stands
    against one found at the last kept step (it checked that state itself), unless ``after_last``: the loop's
    event came after the last kept state (a vehicle fault in the step that followed it: e.g. a stall of an
    aircraft already in the ground, which the ground strike explains).
    ``proximity``: :meth:`sim.metrics.Proximity.of` of ``xs`` if the caller has it (the summary reads it too).
    """
    prox = proximity if proximity is not None else Proximity.of(xs, terrain)
    clr = prox.clearance_m
    p = xs[..., :3]
    dmin, pi, pj = prox.closest_m, prox.closest_i, prox.closest_j
    bad_t = np.flatnonzero(clr.min(axis=1) < 0)
    bad_c = np.flatnonzero(dmin < coll_m)
    first_t = int(bad_t[0]) if bad_t.size else k_end
    first_c = int(bad_c[0]) if bad_c.size else k_end
    k = min(first_t, first_c)
    if k >= k_end or (k == k_end - 1 and outcome is not Outcome.COMPLETED and not after_last):
        return k_end, outcome, detail, fault_uav
    if first_t <= first_c:
        i = int(np.argmin(clr[k]))
        msg = (
            f"UAV {i} hit the terrain at t={k * dt_s:.2f} s, x={p[k, i, 0]:.0f} m, z={p[k, i, 2]:.0f} m "
            f"({-clr[k, i]:.1f} m below the surface)"
        )
        return k + 1, Outcome.TERRAIN_STRIKE, msg, i
    i, j = int(pi[k]), int(pj[k])
    msg = f"UAVs {i} and {j} came within {dmin[k]:.2f} m at t={k * dt_s:.2f} s (collision distance {coll_m:g} m)"
    return k + 1, Outcome.COLLISION, msg, i


def health(x: FloatArray, e: FloatArray, v0_mps: float, limits: HealthLimits = HealthLimits()) -> str:
    """Empty when the state is sane, else why the run diverged (checked periodically inside the loop)."""
    if not np.isfinite(x).all():
        return "non-finite state (NaN or inf) in the fleet"
    v = x[:, V]
    v_lo, v_hi = limits.speed_bounds_mps(v0_mps)
    if v.min() < v_lo or v.max() > v_hi:
        i = int(np.argmax(np.abs(v - v0_mps)))
        return f"UAV {i} speed {v[i]:.1f} m/s left [{v_lo:.0f}, {v_hi:.0f}] m/s"
    if np.abs(x[:, THETA]).max() > limits.theta_max_rad:
        i = int(np.argmax(np.abs(x[:, THETA])))
        return (f"UAV {i} flight-path angle {math.degrees(x[i, THETA]):.0f} deg beyond "
                f"+-{math.degrees(limits.theta_max_rad):.0f} deg")
    if e.size and np.abs(e).max() > limits.error_max_m:
        return f"formation error above {limits.error_max_m:.0f} m"
    return ""


def terrain_strike(terrain: TerrainMap, x: FloatArray, t_s: float | None = None) -> str:
    """Why the fleet state x (n_uav, 6) at ``t_s`` is below the terrain (UAV, time, position, depth), or "" when it
    is not (the message exact_outcome gives for the same step).
    """
    clr = terrain.clearance_m(x[:, :3])
    if clr.min() < 0:
        i = int(np.argmin(clr))
        at = "" if t_s is None else f"t={t_s:.2f} s, "
        return (f"UAV {i} hit the terrain at {at}x={x[i, 0]:.0f} m, z={x[i, 2]:.0f} m "
                f"({-clr[i]:.1f} m below the surface)")
    return ""


#: fleets above this many UAVs are first screened by :func:`may_collide` (below it the exact pair is as cheap)
_SCREEN_MIN_N = 64


def may_collide(p: FloatArray, dist_m: float) -> bool:
    """False only when no two of the points p (n, 3) are within dist_m of each other (a screen, no false no).

    Two points closer than dist_m share a cell of side 2 dist_m in at least one of the 8 grids shifted by 0 or
    dist_m per axis (per axis, the two grids' cell borders alternate dist_m apart), so duplicate cells in
    none of them rule every pair out: 8 integer sorts instead of a k-d tree's neighbour search.
    """
    if not np.isfinite(p).all() or not dist_m > 0:
        return True
    side = 2.0 * dist_m
    q = (p - p.min(axis=0)) / side  # >= 0
    span = np.floor(q.max(axis=0)).astype(np.int64) + 2
    if float(span[0]) * float(span[1]) * float(span[2]) >= 2.0**62:
        return True
    shifts = np.array([[a, b, c] for a in (0.0, 0.5) for b in (0.0, 0.5) for c in (0.0, 0.5)])
    cells = np.floor(q[None, :, :] + shifts[:, None, :]).astype(np.int64)  # (8, n, 3)
    keys = (cells[..., 0] * span[1] + cells[..., 1]) * span[2] + cells[..., 2]
    keys.sort(axis=1)
    return bool((keys[:, 1:] == keys[:, :-1]).any())


def collision(x: FloatArray, dist_m: float, t_s: float | None = None) -> str:
    """Why two UAVs of x (n_uav, 6) at ``t_s`` are closer than dist_m (the pair, distance and time), or "" when none
    are (the message exact_outcome gives for the same step).
    """
    if x.shape[0] > _SCREEN_MIN_N and not may_collide(x[:, :3], dist_m):
        return ""
    d, i, j = closest_pair(x[:, :3])
    if d < dist_m:
        at = "" if t_s is None else f" at t={t_s:.2f} s"
        return f"UAVs {i} and {j} came within {d:.2f} m{at} (collision distance {dist_m:g} m)"
    return ""


def named_uav(detail: str) -> int | None:
    """The UAV a check's message names first ("UAV 3 ...", "UAVs 1 and 2 ..."), None if it names none."""
    m = _UAV_RE.match(detail)
    return int(m.group(1)) if m else None


_UAV_RE = re.compile(r"^UAVs? (\d+)\b")


def early_stop(
    t_s: float,
    x: FloatArray,
    e_m: FloatArray,
    v0_mps: float,
    terrain: TerrainMap,
    collision_distance_m: float,
    wall0: float,
    wall_timeout_s: float | None,
    screen: Callable[[FloatArray, FloatArray], int] | None = None,
) -> tuple[Outcome, str, int | None] | None:
    """The loop's once-per-second checks: the wall-time limit (raises), divergence, terrain strike, collision.

    Returns the outcome, its one-line detail and the UAV it names (None: none; a collision: the lower index)
    when the run must end at this step, else None. ``screen`` (:class:`sim.fast_checks.CompiledScreen`, on the
    compiled path) is asked first: SCREEN_CLEAR skips the numpy checks, SCREEN_PAIRS leaves only the collision
    check; the outcome is the numpy checks' either way.
    """
    if wall_timeout_s is not None and time.perf_counter() - wall0 > wall_timeout_s:
        raise WallTimeout(f"still flying at t = {t_s:.1f} s after the {wall_timeout_s:g} s wall-time limit")
    level = SCREEN_ALL if screen is None else screen(x, e_m)
    if level == SCREEN_CLEAR:
        return None
    if level == SCREEN_PAIRS:
        hit = collision(x, collision_distance_m, t_s)
        return (Outcome.COLLISION, hit, named_uav(hit)) if hit else None
    bad = health(x, e_m, v0_mps)
    if bad:
        return Outcome.DIVERGED, bad, named_uav(bad)
    strike = terrain_strike(terrain, x, t_s)
    if strike:
        return Outcome.TERRAIN_STRIKE, strike, named_uav(strike)
    hit = collision(x, collision_distance_m, t_s)
    if hit:
        return Outcome.COLLISION, hit, named_uav(hit)
    return None
