"""Top-level leader planning: sparse A* -> transition rule -> B-spline smoothing -> leader reference and checks.

``plan_leader_path(terrain, cfg, ...)`` is the one entry point the simulator and the CLI use. Everything is SI
and radians; the scenario layer converts the TOML's degrees.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from guidance.constants import G_MPS2
from planner.footprint import FootprintChecker, FormationShape, bruteforce_margin_m
from planner.smoothing import SmoothedPath, SplineLeaderReference, angles_from_tangent, polyline_distance_m
from planner.sparse_astar import PlanningError, SearchParams, SearchResult, load_search_kernels, sparse_astar
from planner.terrain import TerrainMap
from planner.transition import commanded_formations, formation_commands

FloatArray = npt.NDArray[np.float64]

#: At most this many smoothed-curve samples flagged by the raster test are re-tested by brute force.
BRUTE_FORCE_RECHECK_MAX = 200

#: Formation tables of reconstruction section 9 (followers 1..6, leader trajectory axes [m]).
PAPER_F1_OFFSETS_M = (
    (-30.0, 0.0, -30.0),
    (-30.0, 0.0, 30.0),
    (-60.0, 0.0, 45.0),
    (-60.0, 20.0, 0.0),
    (-60.0, 0.0, -45.0),
    (-90.0, -20.0, 0.0),
)
PAPER_F2_OFFSETS_M = (
    (-30.0, 0.0, -15.0),
    (-30.0, 0.0, 15.0),
    (-60.0, 0.0, 25.0),
    (-60.0, 0.0, 0.0),
    (-60.0, 0.0, -25.0),
    (-90.0, 0.0, 0.0),
)
#: Paper example constants (R_safe, V, T_s, overloads, g).
PAPER_KW: dict[str, float] = {
    "safety_distance_m": 10.0,
    "speed_mps": 40.0,
    "ts_s": 10.0,
    "nz_max": 1.5,
    "ny_max": 1.5,
    "g_mps2": G_MPS2,
}

__all__ = [
    "PlannerConfig",
    "Plan",
    "PlanLeg",
    "SmoothingCheck",
    "PlanningError",
    "plan_leader_path",
    "turn_limits_rad",
    "PAPER_F1_OFFSETS_M",
    "PAPER_F2_OFFSETS_M",
    "PAPER_KW",
    "plan_paper_example",
]


def _vec3(name: str, v: Any) -> tuple[float, float, float]:
    t = tuple(float(x) for x in v)
    if len(t) != 3 or not all(math.isfinite(x) for x in t):
        raise ValueError(f"PlannerConfig.{name}={v!r} must be three finite numbers (x, y, z) [m]")
    return (t[0], t[1], t[2])


@dataclass(frozen=True, slots=True)
class PlannerConfig:
    """Leader planner settings (reconstruction section 7), SI units and radians.

    start_m, goal_m : (x, y, z) [m] paper frame (y up).
    psi0_rad : initial heading (positive left); None = bearing from start to goal.
    theta0_rad : initial flight-path angle.
    cost_c_m : cost c of each formation switch [m] (R39-R40).
    step_m : leg length l [m]; None = leader speed * T_s (R26).
    dpsi_step_max_rad, dtheta_step_max_rad : per-step turn / climb limits, capped by the overload limits (R27-R29).
    theta_max_rad : |theta| bound (R30). y_max_m : ceiling [m].
    m_theta, m_psi : fan density (R38): 2 m + 1 values each.
    max_expansions : search cap. goal_radius_factor : goal test radius in steps (1.5 l).
    footprint_raster_m : finest terrain raster cell of the clearance test [m]; None = 2.5 m per 2 km of map extent
        doubled per doubling of the map extent beyond 5 km (10 m at 20 km).
    closed_xyz_m, closed_angle_rad : closed-set discretisation.
    check_spacing_m : sample spacing of the clearance re-check along the smoothed curve [m].
    expansion_batch : most open nodes expanded together (1 = plain one-by-one A*; same path, slower).
    """

    start_m: tuple[float, float, float] = (0.0, 100.0, 0.0)
    goal_m: tuple[float, float, float] = (2000.0, 100.0, 2000.0)
    psi0_rad: float | None = None
    theta0_rad: float = 0.0
    cost_c_m: float = 0.0
    step_m: float | None = None
    dpsi_step_max_rad: float = math.radians(15.0)
    dtheta_step_max_rad: float = math.radians(15.0)
    theta_max_rad: float = math.radians(15.0)
    y_max_m: float = 400.0
    m_theta: int = 1
    m_psi: int = 3
    max_expansions: int = 80000
    goal_radius_factor: float = 1.5
    footprint_raster_m: float | None = None
    closed_xyz_m: float = 20.0
    closed_angle_rad: float = math.radians(5.0)
    check_spacing_m: float = 5.0
    expansion_batch: int = 128

    def __post_init__(self) -> None:
        object.__setattr__(self, "start_m", _vec3("start_m", self.start_m))
        object.__setattr__(self, "goal_m", _vec3("goal_m", self.goal_m))
        if math.dist(self.start_m, self.goal_m) < 1.0:
            raise ValueError(
                f"PlannerConfig.goal_m={self.goal_m} is within 1 m of start_m={self.start_m}: nothing to plan; "
                "move the goal"
            )
        pos = {
            "dpsi_step_max_rad": self.dpsi_step_max_rad,
            "dtheta_step_max_rad": self.dtheta_step_max_rad,
            "theta_max_rad": self.theta_max_rad,
            "goal_radius_factor": self.goal_radius_factor,
            "closed_xyz_m": self.closed_xyz_m,
            "closed_angle_rad": self.closed_angle_rad,
            "check_spacing_m": self.check_spacing_m,
        }
        if self.step_m is not None:
            pos["step_m"] = self.step_m
        if self.footprint_raster_m is not None:
            pos["footprint_raster_m"] = self.footprint_raster_m
        for k, v in pos.items():
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"PlannerConfig.{k}={v} must be a finite number > 0")
        if self.theta_max_rad >= math.pi / 2:
            raise ValueError(f"PlannerConfig.theta_max_rad={self.theta_max_rad} must be < pi/2 (try radians(15))")
        if self.goal_radius_factor < 1.0:
            raise ValueError(
                f"PlannerConfig.goal_radius_factor={self.goal_radius_factor} must be >= 1 "
                "(the goal must be reachable by one leg of up to this many steps)"
            )
        if not (math.isfinite(self.cost_c_m) and self.cost_c_m >= 0):
            raise ValueError(f"PlannerConfig.cost_c_m={self.cost_c_m} must be finite and >= 0 [m]")
        if self.psi0_rad is not None and not math.isfinite(self.psi0_rad):
            raise ValueError(f"PlannerConfig.psi0_rad={self.psi0_rad} must be finite or None (bearing to goal)")
        if abs(self.theta0_rad) > self.theta_max_rad:
            raise ValueError(f"PlannerConfig.theta0_rad={self.theta0_rad} exceeds theta_max_rad={self.theta_max_rad}")
        if not math.isfinite(self.y_max_m):
            raise ValueError(f"PlannerConfig.y_max_m={self.y_max_m} must be finite [m]")
        for k in ("m_theta", "m_psi", "max_expansions", "expansion_batch"):
            v = getattr(self, k)
            lo = 0 if k in ("m_theta", "m_psi") else 1
            if int(v) != v or v < lo:
                raise ValueError(f"PlannerConfig.{k}={v} must be an integer >= {lo}")


@dataclass(frozen=True, slots=True)
class PlanLeg:
    """One leg of the plan.

    formation : formation commanded while flying it (after the transition rule R42), 1 or 2.
    raw_formation : the search's choice (1 = F1-safe, 2 = only F2-safe); the footprint guaranteed on the leg.
    start_s_m, end_s_m / start_t_s, end_t_s : arc length / time of its boundary points on the smoothed path.
    """

    index: int
    start_m: tuple[float, float, float]
    end_m: tuple[float, float, float]
    length_m: float
    theta_rad: float
    psi_rad: float
    raw_formation: int
    formation: int
    start_s_m: float
    end_s_m: float
    start_t_s: float
    end_t_s: float


@dataclass(frozen=True, slots=True)
class SmoothingCheck:
    """Properties of the smoothed path (section 10).

    clearance_ok : every sample of the curve (one short leg per ``check_spacing_m``, local heading and climb) clears
        the terrain with the footprint of the formation guaranteed on its leg (raw formation). Samples are tested
        with the search's conservative raster test; the n_flagged_samples it rejects are re-tested by dense
        sampling of the analytic terrain (their smallest clearance margin: min_flagged_margin_m); n_unsafe_samples
        of n_samples fail that too, the first at arc length first_unsafe_s_m (nan if none).
    """

    max_deviation_m: float
    max_curvature_per_m: float
    curvature_limit_per_m: float
    max_abs_theta_rad: float
    clearance_ok: bool
    n_samples: int
    n_unsafe_samples: int
    first_unsafe_s_m: float
    n_flagged_samples: int = 0
    min_flagged_margin_m: float = math.nan


@dataclass(frozen=True, slots=True)
class Plan:
    """A planned leader path: polyline, legs, formation schedule, smoothed reference and its checks."""

    waypoints_m: FloatArray
    legs: tuple[PlanLeg, ...]
    length_m: float
    smoothed_length_m: float
    cost_m: float
    #: the search's wall time [s] (after the compiled kernels are loaded)
    planning_time_s: float
    #: the footprint checker's build (height raster; cached per map) [s]
    preprocess_time_s: float
    expansions: int
    footprint_tests: int
    formation_commands: tuple[tuple[float, int], ...]
    reference: SplineLeaderReference
    smoothing: SmoothingCheck
    step_m: float
    dpsi_step_rad: float
    dtheta_step_rad: float
    speed_mps: float
    cost_c_m: float
    #: cell size of the footprint height raster the search used [m]
    raster_m: float
    #: the leader's initial heading the fan of legs starts from [rad]
    psi0_rad: float
    #: loading the compiled search on this process's first plan (0 later; a minute compiling after an install) [s]
    kernel_load_time_s: float = 0.0

    @property
    def n_f2_legs(self) -> int:
        """Number of legs the search had to fly in Formation 2."""
        return sum(1 for leg in self.legs if leg.raw_formation == 2)

    def to_json_dict(self) -> dict[str, Any]:
        """JSON-ready summary (plan.json): SI units; angles in degrees with _deg names."""
        sm = self.smoothing
        return {
            "length_m": self.length_m,
            "smoothed_length_m": self.smoothed_length_m,
            "cost_m": self.cost_m,
            "cost_c_m": self.cost_c_m,
            "planning_time_s": self.planning_time_s,
            "preprocess_time_s": self.preprocess_time_s,
            "kernel_load_time_s": self.kernel_load_time_s,
            "expansions": self.expansions,
            "footprint_tests": self.footprint_tests,
            "step_m": self.step_m,
            "dpsi_step_deg": math.degrees(self.dpsi_step_rad),
            "dtheta_step_deg": math.degrees(self.dtheta_step_rad),
            "speed_mps": self.speed_mps,
            "duration_s": self.reference.duration_s,
            "waypoints": self.waypoints_m.tolist(),
            "legs": [
                {
                    "index": g.index,
                    "formation": g.formation,
                    "raw_formation": g.raw_formation,
                    "start_m": list(g.start_m),
                    "end_m": list(g.end_m),
                    "length_m": g.length_m,
                    "theta_deg": math.degrees(g.theta_rad),
                    "psi_deg": math.degrees(g.psi_rad),
                    "start_t_s": g.start_t_s,
                    "end_t_s": g.end_t_s,
                }
                for g in self.legs
            ],
            "formation_commands": [{"t_s": t, "formation": f} for t, f in self.formation_commands],
            "smoothing": {
                "max_deviation_m": sm.max_deviation_m,
                "max_curvature_per_m": sm.max_curvature_per_m,
                "curvature_limit_per_m": sm.curvature_limit_per_m,
                "max_abs_theta_deg": math.degrees(sm.max_abs_theta_rad),
                "clearance_ok": sm.clearance_ok,
                "n_samples": sm.n_samples,
                "n_unsafe_samples": sm.n_unsafe_samples,
                "first_unsafe_s_m": None if math.isnan(sm.first_unsafe_s_m) else sm.first_unsafe_s_m,
                "n_flagged_samples": sm.n_flagged_samples,
                "min_flagged_margin_m": None if math.isnan(sm.min_flagged_margin_m) else sm.min_flagged_margin_m,
            },
        }


def search_params(
    cfg: PlannerConfig, terrain: TerrainMap, step_m: float, dpsi_step_rad: float, dtheta_step_rad: float
) -> SearchParams:
    """The sparse A*'s parameters from a planner configuration, the map's box and the per-step limits (one place)."""
    return SearchParams(
        step_m=step_m,
        dpsi_step_rad=dpsi_step_rad,
        dtheta_step_rad=dtheta_step_rad,
        theta_max_rad=cfg.theta_max_rad,
        y_max_m=cfg.y_max_m,
        m_theta=cfg.m_theta,
        m_psi=cfg.m_psi,
        cost_c_m=cfg.cost_c_m,
        max_expansions=cfg.max_expansions,
        goal_radius_m=cfg.goal_radius_factor * step_m,
        closed_xyz_m=cfg.closed_xyz_m,
        closed_angle_rad=cfg.closed_angle_rad,
        x_range_m=terrain.x_range_m,
        z_range_m=terrain.z_range_m,
        expansion_batch=cfg.expansion_batch,
    )


def turn_limits_rad(
    step_m: float, speed_mps: float, g_mps2: float, nz_max: float, ny_max: float
) -> tuple[float, float]:
    """Overload limits on the per-step heading and climb change (R27-R29): (dpsi_lim, dtheta_lim) [rad]."""
    r_h = speed_mps**2 / (g_mps2 * nz_max)
    dpsi = 2.0 * math.atan(step_m / r_h)
    if ny_max <= 1.0:
        return dpsi, 0.0
    r_v = speed_mps**2 / (g_mps2 * (ny_max - 1.0))
    return dpsi, 2.0 * math.atan(step_m / r_v)


def auto_raster_m(terrain: TerrainMap) -> float:
    """Default finest raster: 2.5 m up to 5 km map extent, doubling with the extent (memory ~ (extent/cell)^2)."""
    ext = max(terrain.x_range_m[1] - terrain.x_range_m[0], terrain.z_range_m[1] - terrain.z_range_m[0])
    return 2.5 * 2.0 ** math.ceil(math.log2(ext / 5000.0)) if ext > 5000.0 else 2.5


def _check_smoothed(
    checker: FootprintChecker,
    path: SmoothedPath,
    shapes: dict[int, FormationShape],
    leg_bounds_s: FloatArray,
    raw: npt.NDArray[np.int_],
    waypoints_m: FloatArray,
    speed_mps: float,
    curvature_limit: float,
    spacing_m: float,
) -> SmoothingCheck:
    n = max(2, int(math.ceil(path.length_m / spacing_m)) + 1)
    s = np.linspace(0.0, path.length_m, n)
    p, tan, k = path.geometry(s)
    theta, _, _, _ = angles_from_tangent(tan, k, speed_mps)
    dev = polyline_distance_m(p, waypoints_m)
    seg = np.diff(p, axis=0)
    seg_len = np.linalg.norm(seg, axis=1)
    seg_th = np.arcsin(np.clip(seg[:, 1] / np.maximum(seg_len, 1e-12), -1.0, 1.0))
    seg_ps = np.arctan2(-seg[:, 2], seg[:, 0])
    mid = 0.5 * (s[1:] + s[:-1])
    leg_of = np.clip(np.searchsorted(leg_bounds_s, mid, side="right") - 1, 0, raw.size - 1)
    form = raw[leg_of]
    ok = np.ones(n - 1, dtype=bool)
    for f, shape in shapes.items():
        sel = np.flatnonzero(form == f)
        if sel.size:
            ok[sel] = checker.safe(shape, p[:-1][sel], seg_th[sel], seg_ps[sel], seg_len[sel])
    flagged = np.flatnonzero(~ok)
    # The raster test is conservative by about one cell; samples it flags are re-tested against the analytic
    # terrain by dense sampling (1.5 m), up to BRUTE_FORCE_RECHECK_MAX of them (the rest count as unsafe).
    margins = np.full(flagged.size, -math.inf)
    for q, i in enumerate(flagged[:BRUTE_FORCE_RECHECK_MAX].tolist()):
        margins[q] = bruteforce_margin_m(
            checker.terrain,
            shapes[int(form[i])],
            p[i],
            float(seg_th[i]),
            float(seg_ps[i]),
            float(seg_len[i]),
            checker.safety_distance_m,
            spacing_m=1.5,
        )
    bad = flagged[margins <= 0.0]
    return SmoothingCheck(
        max_deviation_m=float(dev.max()),
        max_curvature_per_m=float(np.linalg.norm(k, axis=1).max()),
        curvature_limit_per_m=curvature_limit,
        max_abs_theta_rad=float(np.abs(theta).max()),
        clearance_ok=bool(bad.size == 0),
        n_samples=int(n - 1),
        n_unsafe_samples=int(bad.size),
        first_unsafe_s_m=float(s[bad[0]]) if bad.size else math.nan,
        n_flagged_samples=int(flagged.size),
        min_flagged_margin_m=float(margins.min()) if flagged.size else math.nan,
    )


def plan_leader_path(
    terrain: TerrainMap,
    cfg: PlannerConfig,
    *,
    f1_offsets_m: npt.ArrayLike,
    f2_offsets_m: npt.ArrayLike,
    safety_distance_m: float,
    speed_mps: float,
    ts_s: float,
    nz_max: float,
    ny_max: float,
    g_mps2: float,
) -> Plan:
    """Plan the leader's path over ``terrain`` so that the whole formation clears it (reconstruction 5-10).

    Parameters
    ----------
    terrain : analytic map (planner.terrain.TerrainMap); the map box bounds the search.
    cfg : planner settings.
    f1_offsets_m, f2_offsets_m : (n_followers, 3) slots of Formation 1 / 2 in leader trajectory axes [m].
    safety_distance_m : R_safe [m].
    speed_mps : leader speed V [m/s]; ts_s : longest formation-forming time T_s [s] (l = V T_s by default).
    nz_max, ny_max : overload limits (R27-R29); g_mps2 : gravity [m/s^2].

    Raises
    ------
    PlanningError : no path (``reason`` says why). ValueError : invalid inputs.
    """
    for name, v in (
        ("safety_distance_m", safety_distance_m),
        ("speed_mps", speed_mps),
        ("ts_s", ts_s),
        ("nz_max", nz_max),
        ("ny_max", ny_max),
        ("g_mps2", g_mps2),
    ):
        if not (math.isfinite(v) and (v >= 0 if name == "safety_distance_m" else v > 0)):
            raise ValueError(f"plan_leader_path {name}={v} must be finite and > 0")
    shapes = {1: FormationShape.of(f1_offsets_m), 2: FormationShape.of(f2_offsets_m)}
    step = cfg.step_m if cfg.step_m is not None else speed_mps * ts_s
    dpsi_lim, dth_lim = turn_limits_rad(step, speed_mps, g_mps2, nz_max, ny_max)
    dpsi = min(cfg.dpsi_step_max_rad, dpsi_lim)
    dth = min(cfg.dtheta_step_max_rad, dth_lim)
    raster = cfg.footprint_raster_m if cfg.footprint_raster_m is not None else auto_raster_m(terrain)

    t0 = time.perf_counter()
    checker = FootprintChecker(terrain, safety_distance_m, max(s.extent_m for s in shapes.values()), raster)
    preprocess_s = time.perf_counter() - t0
    start = np.array(cfg.start_m)
    goal = np.array(cfg.goal_m)
    psi0 = cfg.psi0_rad
    if psi0 is None:
        psi0 = math.atan2(-(goal[2] - start[2]), goal[0] - start[0])
    prm = search_params(cfg, terrain, step, dpsi, dth)
    load_s = load_search_kernels(checker, shapes, start, cfg.theta0_rad, psi0, prm)
    t1 = time.perf_counter()
    res: SearchResult = sparse_astar(checker, shapes, start, goal, cfg.theta0_rad, psi0, prm)
    t2 = time.perf_counter()

    path = SmoothedPath(res.waypoints_m)
    ref = SplineLeaderReference(path, speed_mps)
    bounds_s = path.project_s(res.waypoints_m)
    bounds_s[0], bounds_s[-1] = 0.0, path.length_m
    raw = res.raw_formation
    cmd = commanded_formations(raw.tolist())
    commands = formation_commands(raw.tolist(), (bounds_s[:-1] / speed_mps).tolist())
    legs = tuple(
        PlanLeg(
            index=j,
            start_m=tuple(float(v) for v in res.waypoints_m[j]),  # type: ignore[arg-type]
            end_m=tuple(float(v) for v in res.waypoints_m[j + 1]),  # type: ignore[arg-type]
            length_m=float(res.length_m[j]),
            theta_rad=float(res.theta_rad[j]),
            psi_rad=float(res.psi_rad[j]),
            raw_formation=int(raw[j]),
            formation=int(cmd[j]),
            start_s_m=float(bounds_s[j]),
            end_s_m=float(bounds_s[j + 1]),
            start_t_s=float(bounds_s[j] / speed_mps),
            end_t_s=float(bounds_s[j + 1] / speed_mps),
        )
        for j in range(raw.size)
    )
    check = _check_smoothed(
        checker,
        path,
        shapes,
        bounds_s,
        raw,
        res.waypoints_m,
        speed_mps,
        nz_max * g_mps2 / speed_mps**2,
        cfg.check_spacing_m,
    )
    return Plan(
        waypoints_m=res.waypoints_m,
        legs=legs,
        length_m=float(res.length_m.sum()),
        smoothed_length_m=path.length_m,
        cost_m=float(res.cost),
        planning_time_s=t2 - t1,
        preprocess_time_s=preprocess_s,
        kernel_load_time_s=load_s,
        expansions=res.expansions,
        footprint_tests=res.footprint_tests,
        formation_commands=tuple(commands),
        reference=ref,
        smoothing=check,
        step_m=step,
        dpsi_step_rad=dpsi,
        dtheta_step_rad=dth,
        speed_mps=speed_mps,
        cost_c_m=cfg.cost_c_m,
        raster_m=float(raster),
        psi0_rad=float(psi0),
    )


def plan_paper_example(terrain: TerrainMap | None = None, cfg: PlannerConfig | None = None) -> Plan:
    """Plan on the reconstruction's example (default map, formation tables of section 9, V = 40 m/s, T_s = 10 s)."""
    from planner.terrain import default_map

    return plan_leader_path(
        terrain if terrain is not None else default_map(),
        cfg if cfg is not None else PlannerConfig(),
        f1_offsets_m=PAPER_F1_OFFSETS_M,
        f2_offsets_m=PAPER_F2_OFFSETS_M,
        **PAPER_KW,
    )
