"""Scenario files: TOML -> validated, frozen models; every error is one line naming the field and the fix.

The schema mirrors the TOML tables ([scenario], [origin], [leader], [followers], [formations], [[schedule]],
[controller], [limits], [terrain], [planner], [jsbsim], [output], [requirements], [datalink], [navigation]).
Units live in key names; angles are degrees in TOML and radians everywhere inside.
"""

from __future__ import annotations

import contextlib
import difflib
import math
import re
from collections.abc import Callable, Sequence
from typing import Annotated, Any, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    SerializerFunctionWrapHandler,
    Strict,
    ValidationError,
    model_serializer,
    model_validator,
)

from guidance.constants import G_MPS2
from guidance.formation import Formation
from guidance.performance import FunnelParams, min_decay_rate_per_s
from guidance.ppfc import DsfcParams, PpfcParams
from guidance.saturation import OverloadLimits, SaturationMode
from planner.dem import DemError, DemPlacement, load_dem
from planner.plan import PlannerConfig
from planner.terrain import BaseTerrain, Box, Cylinder, GaussianPeak, TerrainMap, default_map, flat_map
from sim.frames import GeoOrigin, deg_from_rad
from sim.models.defaults import (
    AUTOPILOT_HZ,
    JSBSIM_AIRCRAFT,
    JSBSIM_AUTOPILOT,
    JSBSIM_PHYSICS_HZ,
    JsbsimAutopilot,
    default_outer_hz,
    nearest_rates,
)
from sim.scenario.budget import RunCost, run_cost
from sim.scenario.errors import format_validation_error
from sim.scenario.types import In, Text, check_name

# Every number is strict, finite and ranged (sim.scenario.types.In); the ranges are physical, not numerical.
#: a coordinate in the scenario frame [m] (100 km either way of the origin)
Pos = Annotated[float, In(-1e5, 1e5, "m")]
Vec3 = tuple[Pos, Pos, Pos]
#: a follower offset in the leader trajectory frame [m]
Offset = Annotated[float, In(-2000.0, 2000.0, "m")]
Offset3 = tuple[Offset, Offset, Offset]
#: a name (scenario, formation, aircraft): non-empty, no control characters
Name = Annotated[str, Text(1, 64)]
Flag = Annotated[bool, Strict()]
#: a steady wind component [m/s] (north, east, down)
Wind = Annotated[float, In(-50.0, 50.0, "m/s")]
#: longest scenario the schema accepts [s] (one day)
MAX_DURATION_S = 86400.0
#: most cells the planner's finest footprint raster may have (float64: ~320 MB; auto rasters stay near 4e6)
MAX_RASTER_CELLS = 4e7


# the core parameter classes hold the defaults; the schema reads them from there
_FUNNEL, _PPFC, _BASE = FunnelParams(), PpfcParams(), BaseTerrain()
#: the largest PPFC decay rate a scenario may ask for [1/s]
P_PER_S_MAX = 100.0
_LIMITS, _PLANNER, _DSFC = OverloadLimits(), PlannerConfig(), DsfcParams()


#: the vehicle models and formation controllers a scenario can name (the CLI choices read these)
ModelName = Literal["point-mass", "jsbsim"]
ControllerName = Literal["ppfc", "dsfc"]
#: how the guidance is computed: "numba" (compiled, sim.fast_loop), "numpy" (the reference classes of guidance/),
#: "auto" (numba when it imports, else numpy); the two agree within floating-point tolerance
KernelName = Literal["auto", "numba", "numpy"]

class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, validate_default=True, allow_inf_nan=False)


#: PlannerConfig's fields (planner.plan) -> the scenario keys that set them (degrees where the planner has radians):
#: the planner's messages name its own fields; sim.mission.plan_for re-words them in these keys
PLANNER_KEYS = {
    "start_m": "leader.position_m", "goal_m": "planner.goal_m", "theta0_rad": "leader.theta_deg",
    "psi0_rad": "leader.psi_deg", "cost_c_m": "planner.cost_c_m", "step_m": "planner.step_m",
    "dpsi_step_max_rad": "planner.dpsi_step_max_deg", "dtheta_step_max_rad": "planner.dtheta_step_max_deg",
    "theta_max_rad": "planner.theta_max_deg", "y_max_m": "planner.y_max_m", "m_theta": "planner.m_theta",
    "m_psi": "planner.m_psi", "max_expansions": "planner.max_expansions",
    "goal_radius_factor": "planner.goal_radius_factor", "footprint_raster_m": "planner.footprint_raster_m",
    "closed_xyz_m": "planner.closed_xyz_m", "closed_angle_rad": "planner.closed_angle_deg",
    "check_spacing_m": "planner.check_spacing_m",
}
_PLANNER_FIELD = re.compile(
    r"(?:PlannerConfig\.|(?<![\w.]))(" + "|".join(PLANNER_KEYS) + r")(?!\w)(?:=([-+]?[0-9][0-9.eE+-]*))?"
)


def in_scenario_keys(message: str) -> str:
    """A planner message with PlannerConfig's field names as the scenario keys (a radian value shown in degrees)."""

    def key(m: re.Match[str]) -> str:
        name, value = m.group(1), m.group(2)
        if value is None:
            return PLANNER_KEYS[name]
        if name.endswith("_rad"):
            with contextlib.suppress(ValueError):
                value = f"{math.degrees(float(value)):g}"
        return f"{PLANNER_KEYS[name]}={value}"

    return _PLANNER_FIELD.sub(key, message)


#: the ranges of scenario.dt_s and jsbsim.physics_hz (the fixes suggested for their ratio stay inside them)
DT_S_RANGE = In(1e-4, 0.1, "s")
PHYSICS_HZ_RANGE = In(10.0, 2000.0, "Hz")


#: how far from whole a step ratio may be (the checks), and the margin a suggested fix keeps inside it
_WHOLE_TOL, _FIX_TOL = 1e-6, 1e-7


def _whole_steps(ratio: float, tol: float = _WHOLE_TOL) -> bool:
    """Whether ``ratio`` (steps of one clock per step of another) is a whole number >= 1, as the runner needs."""
    return abs(ratio - round(ratio)) <= tol and round(ratio) >= 1


def _divides(hz: float, rate_hz: float, tol: float = _WHOLE_TOL) -> bool:
    """Whether ``rate_hz`` divides ``hz`` (whole steps of ``hz`` per step of ``rate_hz``; relative tolerance)."""
    every = hz / rate_hz
    return every >= 1 - 1e-9 and abs(every - round(every)) <= tol * every


def _exact_text(x: float, ok: Callable[[float], bool]) -> str:
    """The shortest decimal of ``x`` (6 to 17 significant digits) that ``ok`` accepts once read back.

    A fix a message suggests must pass the check that refused the value: ``4 / 90`` printed with ``:g`` is
    0.0444444, which is 3.999996 steps of 90 Hz (refused); 0.04444444 is accepted.
    """
    for digits in range(6, 18):
        text = f"{x:.{digits}g}"
        if ok(float(text)):
            return text
    return repr(x)


def _round_text(x: float, ok: Callable[[float], bool]) -> str | None:
    """``x`` as at most 3 significant digits if that short value is still accepted by ``ok`` (else None)."""
    text = f"{x:.3g}"
    return text if ok(float(text)) else None


def _sample_fix(dt_s: float, sample_dt_s: float) -> str:
    """The whole multiple of ``dt_s`` nearest ``sample_dt_s``, as a value the sample check accepts."""
    k = max(1, round(sample_dt_s / dt_s))
    return _exact_text(dt_s * k, lambda v: _whole_steps(v / dt_s, _FIX_TOL))


def _dt_physics_fix(dt_s: float, hz: float, sample_dt_s: float) -> str:
    """Why ``dt_s`` is not a whole number of JSBSim steps at ``hz``, and fixes that pass every check they touch.

    Offered: the round physics rates that are whole multiples of 1 / dt_s next to the current one; the dt_s of whole
    steps nearest the current one (its shortest exact decimal) and the nearest round one; each dt_s with the
    output.sample_dt_s to go with it when the current sample interval is not a multiple of it.
    """
    head = (f"scenario.dt_s = {dt_s:g} s must be a whole number of JSBSim steps (jsbsim.physics_hz = {hz:g} Hz: "
            f"{dt_s * hz:.9g} steps); ")
    fixes = []
    per_s = 1.0 / dt_s
    m = dt_s * hz
    rates = []
    for k in sorted({max(1, math.floor(m)), max(1, math.ceil(m))}):
        text = _round_text(k * per_s, lambda r: _whole_steps(dt_s * r, _FIX_TOL) and PHYSICS_HZ_RANGE.contains(r))
        if text is not None and float(text) != hz:
            rates.append(text)
    if rates:
        fixes.append(f"jsbsim.physics_hz = {' or '.join(rates)} (whole multiples of 1 / dt_s)")

    def dt_ok(v: float) -> bool:
        return _whole_steps(v * hz, _FIX_TOL) and DT_S_RANGE.contains(v)

    ks = [k for k in range(1, math.floor(DT_S_RANGE.hi * hz + 1e-9) + 1) if DT_S_RANGE.contains(k / hz)]
    nearest = sorted(ks, key=lambda k: (abs(k - m), k))
    dts = [(_exact_text(nearest[0] / hz, dt_ok), nearest[0])] if nearest else []
    round_dt = next(((t, k) for k in nearest if (t := _round_text(k / hz, dt_ok)) is not None), None)
    if round_dt is not None and (not dts or round_dt[1] != dts[0][1]):
        dts.append(round_dt)
    for text, k in dts:
        new_dt = float(text)
        sample = text if round(sample_dt_s / new_dt) <= 1 else _sample_fix(new_dt, sample_dt_s)
        with_sample = "" if _whole_steps(sample_dt_s / new_dt) else f" with output.sample_dt_s = {sample}"
        fixes.append(f"dt_s = {text} ({k} step{'s' if k > 1 else ''}){with_sample}")
    return head + ("use e.g. " + ", or ".join(fixes) if fixes else "change dt_s or jsbsim.physics_hz")


class RunSection(_Section):
    """[scenario]: identity, timing, model and seed."""

    name: Name = "unnamed"
    description: Annotated[str, Text(0, 1000)] = ""
    duration_s: Annotated[float, In(0.0, MAX_DURATION_S, "s", lo_open=True)] | None = None
    dt_s: Annotated[float, DT_S_RANGE] = 0.05
    seed: Annotated[int, In(0, 2**63 - 1)] = 0
    model: ModelName = "point-mass"
    kernel: KernelName = "auto"
    g_mps2: Annotated[float, In(1.0, 30.0, "m/s^2")] = G_MPS2


class OriginSection(_Section):
    """[origin]: geodetic position of the paper frame origin (y = 0 at alt_m above mean sea level)."""

    lat_deg: Annotated[float, In(-89.0, 89.0, "deg")] = 47.397742
    lon_deg: Annotated[float, In(-180.0, 180.0, "deg")] = 8.545594
    #: the default place (Zurich) is about 488 m above sea level: exported tracks and MAVLink altitudes are above it
    alt_m: Annotated[float, In(-500.0, 9000.0, "m")] = 488.0


class LeaderSection(_Section):
    """[leader]: initial state and how the leader's path is made."""

    position_m: Vec3 = (0.0, 100.0, 0.0)
    speed_mps: Annotated[float, In(10.0, 150.0, "m/s")] = 40.0
    theta_deg: Annotated[float, In(-60.0, 60.0, "deg", lo_open=True, hi_open=True)] = 0.0
    psi_deg: Annotated[float, In(-360.0, 360.0, "deg")] = 0.0
    path: Literal["straight", "plan"] = "straight"
    tracking_kp_per_s2: Annotated[float, In(0.0, 10.0, "1/s^2")] = 0.04
    tracking_kd_per_s: Annotated[float, In(0.0, 10.0, "1/s")] = 0.4


class FollowersSection(_Section):
    """[followers]: where the followers start (a formation's slots or explicit offsets)."""

    initial: Name = "F1"
    initial_offsets_m: tuple[Offset3, ...] | None = None
    initial_sigma_m: Annotated[float, In(0.0, 100.0, "m")] = 0.0


class FormationTable(_Section):
    """[formations.NAME]: follower slots (x fwd, y up, z right) [m] in the leader trajectory frame."""

    offsets_m: tuple[Offset3, ...] = Field(min_length=1)


class FormationsSection(_Section):
    """[formations]: safety distances, the formed tolerance, and the named tables."""

    model_config = ConfigDict(extra="allow", frozen=True)

    safety_distance_m: Annotated[float, In(0.0, 1000.0, "m", lo_open=True)] = 10.0
    formed_tolerance_m: Annotated[float, In(0.0, 100.0, "m", lo_open=True)] = 0.4
    collision_distance_m: Annotated[float, In(0.0, 1000.0, "m", lo_open=True)] = 3.0

    def tables(self) -> dict[str, FormationTable]:
        """Named formation tables (every extra sub-table of [formations])."""
        return dict(self.model_extra or {})

    @model_validator(mode="before")
    @classmethod
    def _parse_tables(cls, data: Any) -> Any:
        if not isinstance(data, dict):
            return data
        out = dict(data)
        known = {"safety_distance_m", "formed_tolerance_m", "collision_distance_m"}
        for key, val in data.items():
            if key in known:
                continue
            bad_name = check_name(key, "formation table name")
            if bad_name is not None:
                raise ValueError(bad_name)
            if not isinstance(val, dict):
                hint = difflib.get_close_matches(key, sorted(known), n=1)
                extra = f" Did you mean '{hint[0]}'?" if hint else ""
                raise ValueError(
                    f"'{key}' is neither a setting nor a formation table ([formations.{key}] with offsets_m).{extra}"
                )
            try:
                out[key] = FormationTable.model_validate(val)
            except ValidationError as exc:
                raise ValueError(format_validation_error(FormationTable, exc, f"formations.{key}")) from None
        return out


class ScheduleEntry(_Section):
    """[[schedule]]: command a formation at a time."""

    t_s: Annotated[float, In(0.0, MAX_DURATION_S, "s")]
    formation: Name



class PpfcSection(_Section):
    """[controller.ppfc]: prescribed-performance controller (paper values as defaults)."""

    varpi0_factor: Annotated[float, In(1.0, 100.0, lo_open=True)] = _FUNNEL.varpi0_factor
    varpi_inf_m: Annotated[float, In(0.0, 100.0, "m", lo_open=True)] = _FUNNEL.varpi_inf_m
    varpi0_min_m: Annotated[float, In(0.0, 1000.0, "m", lo_open=True)] = _FUNNEL.varpi0_min_m
    p_per_s: Annotated[float, In(0.0, P_PER_S_MAX, "1/s", lo_open=True)] = _FUNNEL.p_per_s
    l_up: Annotated[float, In(0.0, 100.0, lo_open=True)] = _FUNNEL.l_up
    l_down: Annotated[float, In(0.0, 100.0, lo_open=True)] = _FUNNEL.l_down
    k1: Annotated[float, In(0.0, 1000.0, lo_open=True)] = _PPFC.k1
    k2: Annotated[float, In(0.0, 1000.0)] = _PPFC.k2
    k3_per_s: Annotated[float, In(0.0, 1000.0, "1/s", lo_open=True)] = _PPFC.k3_per_s
    tau2_s: Annotated[float, In(0.0, 100.0, "s", lo_open=True)] = _PPFC.tau2_s
    delta: Annotated[float, In(0.0, 1.0, lo_open=True, hi_open=True)] = 0.02
    ts_s: Annotated[float, In(0.0, 3600.0, "s", lo_open=True)] = 10.0
    p_bound: Literal["paper", "natural"] = "paper"
    cross_term: Flag = False
    funnel_reset: Flag = _PPFC.funnel_reset
    barrier_limit_mps: Annotated[float, In(0.0, 1000.0, "m/s", lo_open=True)] = _PPFC.barrier_limit_mps

    def funnel_params(self) -> FunnelParams:
        """Envelope parameters for the guidance core."""
        return FunnelParams(
            self.varpi0_factor, self.varpi_inf_m, self.p_per_s, self.l_up, self.l_down, self.varpi0_min_m
        )

    def params(self) -> PpfcParams:
        """PPFC parameters for the guidance core."""
        return PpfcParams(
            self.funnel_params(), self.k1, self.k2, self.k3_per_s, self.tau2_s, self.cross_term, self.funnel_reset,
            self.barrier_limit_mps,
        )


DSFC_PRESETS: dict[str, dict[str, float]] = {
    # a fit that reproduces the paper's DSFC overshoot (~14 m) and response (~14 s), reconstruction section 3
    "paper-like": {"k1_per_s": _DSFC.k1_per_s, "tau2_s": _DSFC.tau2_s, "k3_per_s": _DSFC.k3_per_s},
    # the PPFC's own gains (k1 = 0.1, tau2 = 0.1 s): overdamped, 39 s to form
    "paper-gains": {"k1_per_s": _PPFC.k1, "tau2_s": _PPFC.tau2_s, "k3_per_s": _PPFC.k3_per_s},
}


class DsfcSection(_Section):
    """[controller.dsfc]: dynamic-surface baseline; a preset, optionally overridden per gain."""

    preset: Literal["paper-like", "paper-gains"] = "paper-like"
    k1_per_s: Annotated[float, In(0.0, 1000.0, "1/s", lo_open=True)] | None = None
    k3_per_s: Annotated[float, In(0.0, 1000.0, "1/s", lo_open=True)] | None = None
    tau2_s: Annotated[float, In(0.0, 100.0, "s", lo_open=True)] | None = None
    cross_term: Flag = False

    def params(self) -> DsfcParams:
        """Preset values with any explicit override applied."""
        base = dict(DSFC_PRESETS[self.preset])
        for key in ("k1_per_s", "k3_per_s", "tau2_s"):
            val = getattr(self, key)
            if val is not None:
                base[key] = val
        return DsfcParams(base["k1_per_s"], base["k3_per_s"], base["tau2_s"], self.cross_term)


class ControllerSection(_Section):
    """[controller]: which formation controller flies, and both controllers' parameters."""

    type: ControllerName = "ppfc"
    ppfc: PpfcSection = PpfcSection()
    dsfc: DsfcSection = DsfcSection()


class LimitsSection(_Section):
    """[limits]: available overloads and how they saturate the commands (reconstruction 2.3)."""

    nx_max: Annotated[float, In(0.0, 10.0, "g", lo_open=True)] = _LIMITS.nx_max
    ny_max: Annotated[float, In(0.0, 10.0, "g", lo_open=True)] = _LIMITS.ny_max
    nz_max: Annotated[float, In(0.0, 10.0, "g", lo_open=True)] = _LIMITS.nz_max
    saturation: SaturationMode = _LIMITS.saturation


class BaseTerrainSection(_Section):
    """[terrain.base]: coefficients of the base terrain R43."""

    amplitude_m: Annotated[float, In(-1000.0, 1000.0, "m")] = _BASE.amplitude_m
    scale_m: Annotated[float, In(0.0, 1e5, "m", lo_open=True)] = _BASE.scale_m
    a: Annotated[float, In(-100.0, 100.0)] = _BASE.a
    b: Annotated[float, In(-100.0, 100.0)] = _BASE.b
    c: Annotated[float, In(-100.0, 100.0)] = _BASE.c
    d: Annotated[float, In(-100.0, 100.0)] = _BASE.d
    e: Annotated[float, In(-100.0, 100.0)] = _BASE.e
    f: Annotated[float, In(-100.0, 100.0)] = _BASE.f
    g: Annotated[float, In(-100.0, 100.0)] = _BASE.g


class PeakSection(_Section):
    """[[terrain.peaks]]: one Gaussian peak (R44)."""

    x_m: Pos
    z_m: Pos
    height_m: Annotated[float, In(0.0, 9000.0, "m", lo_open=True)]
    sigma_x_m: Annotated[float, In(0.0, 1e5, "m", lo_open=True)]
    sigma_z_m: Annotated[float, In(0.0, 1e5, "m", lo_open=True)]


class CylinderSection(_Section):
    """[[terrain.cylinders]]: one cylinder (R45)."""

    x_m: Pos
    z_m: Pos
    radius_m: Annotated[float, In(0.0, 1e4, "m", lo_open=True)]
    height_m: Annotated[float, In(0.0, 9000.0, "m", lo_open=True)]


class BoxSection(_Section):
    """[[terrain.boxes]]: one building, an axis-aligned block; height_m is its top's y (like a cylinder's)."""

    x_min_m: Pos
    x_max_m: Pos
    z_min_m: Pos
    z_max_m: Pos
    height_m: Annotated[float, In(-1000.0, 9000.0, "m")]

    @model_validator(mode="after")
    def _ordered(self) -> BoxSection:
        if self.x_min_m >= self.x_max_m or self.z_min_m >= self.z_max_m:
            raise ValueError("a box needs x_min_m < x_max_m and z_min_m < z_max_m")
        return self


class TerrainSection(_Section):
    """[terrain]: a ground (paper-default, flat, custom base, or a DEM) with peaks, cylinders and boxes on top."""

    map: Literal["paper-default", "flat", "custom", "dem"] = "paper-default"
    base: BaseTerrainSection | None = None
    #: DEM tile(s) for map = "dem": SRTM .hgt or GeoTIFF; a relative path is relative to the scenario file
    dem_path: Annotated[str, Text(1, 4096)] | tuple[Annotated[str, Text(1, 4096)], ...] | None = None
    #: DEM voids: "fill" (nearest valid node) or "refuse" (an error naming the first void)
    void: Literal["fill", "refuse"] = "fill"
    peaks: tuple[PeakSection, ...] = ()
    cylinders: tuple[CylinderSection, ...] = ()
    boxes: tuple[BoxSection, ...] = ()
    peaks_combine: Literal["max", "sum"] = "max"
    x_range_m: tuple[Pos, Pos] = (0.0, 2000.0)
    z_range_m: tuple[Pos, Pos] = (0.0, 2000.0)

    @model_validator(mode="after")
    def _custom_only(self) -> TerrainSection:
        if self.map != "custom" and self.base is not None:
            raise ValueError(
                f"base is only read when map = 'custom' (map is '{self.map}'); set map = 'custom' or remove it "
                "(peaks, cylinders and boxes add to any map)"
            )
        if (self.map == "dem") != (self.dem_path is not None):
            raise ValueError(
                "map = 'dem' needs dem_path (a .hgt or .tif file, or a list of tiles)"
                if self.map == "dem"
                else f"dem_path is only read when map = 'dem' (map is '{self.map}'); set map = 'dem' or remove it"
            )
        if self.x_range_m[0] >= self.x_range_m[1] or self.z_range_m[0] >= self.z_range_m[1]:
            raise ValueError("x_range_m and z_range_m must be [min, max] with min < max")
        return self

    def dem_paths(self) -> tuple[str, ...]:
        """The DEM tiles as a tuple (empty unless map = 'dem')."""
        if self.dem_path is None:
            return ()
        return (self.dem_path,) if isinstance(self.dem_path, str) else tuple(self.dem_path)

    def build(self, origin: GeoOrigin | None = None) -> TerrainMap:
        """The terrain map this section describes (a DEM needs the scenario's ``origin``; cached per file)."""
        peaks = tuple(GaussianPeak(**p.model_dump()) for p in self.peaks)
        cylinders = tuple(Cylinder(**c.model_dump()) for c in self.cylinders)
        boxes = tuple(Box(**b.model_dump()) for b in self.boxes)
        if self.map in ("paper-default", "flat"):
            ref = default_map() if self.map == "paper-default" else flat_map()
            if not (peaks or cylinders or boxes):
                return ref
            return TerrainMap(
                base=ref.base,
                peaks=ref.peaks + peaks,
                cylinders=ref.cylinders + cylinders,
                peaks_combine=ref.peaks_combine,
                x_range_m=ref.x_range_m,
                z_range_m=ref.z_range_m,
                boxes=boxes,
            )
        dem = None
        if self.map == "dem":
            if origin is None:
                raise ValueError("terrain map = 'dem' needs the scenario origin; build it with Scenario.terrain_map()")
            where = DemPlacement(origin.lat_deg, origin.lon_deg, origin.alt_m, self.x_range_m, self.z_range_m,
                                 void=self.void)
            dem = load_dem(self.dem_paths(), where)
        base = BaseTerrain(**self.base.model_dump()) if self.base is not None else None
        return TerrainMap(
            base=base,
            peaks=peaks,
            cylinders=cylinders,
            peaks_combine=self.peaks_combine,
            x_range_m=self.x_range_m,
            z_range_m=self.z_range_m,
            boxes=boxes,
            dem=dem,
        )

    def resolved(self, terrain: TerrainMap) -> dict[str, Any]:
        """The terrain written out in full for scenario.resolved.json.

        A named analytic map becomes the equivalent ``map = "custom"`` table (every base coefficient, peak and
        cylinder), so it can be copied and edited; a DEM keeps its (absolute) paths and the additions.
        """
        data: dict[str, Any] = self.model_dump(mode="json")
        if self.map in ("paper-default", "flat"):
            b = terrain.base
            data.update(
                map="custom",
                base=None if b is None else {k: getattr(b, k) for k in BaseTerrainSection.model_fields},
                peaks=[{k: getattr(pk, k) for k in PeakSection.model_fields} for pk in terrain.peaks],
                cylinders=[{k: getattr(c, k) for k in CylinderSection.model_fields} for c in terrain.cylinders],
                peaks_combine=terrain.peaks_combine,
                x_range_m=list(terrain.x_range_m),
                z_range_m=list(terrain.z_range_m),
            )
        return data


class PlannerSection(_Section):
    """[planner]: sparse A* leader planning (reconstruction section 7); start and heading come from [leader]."""

    #: required when leader.path = "plan" (no silent default goal)
    goal_m: Vec3 | None = None
    cost_c_m: Annotated[float, In(0.0, 1e5, "m")] = _PLANNER.cost_c_m
    step_m: Annotated[float, In(1.0, 1e4, "m")] | None = _PLANNER.step_m
    dpsi_step_max_deg: Annotated[float, In(0.0, 180.0, "deg", lo_open=True, hi_open=True)] = deg_from_rad(
        _PLANNER.dpsi_step_max_rad
    )
    dtheta_step_max_deg: Annotated[float, In(0.0, 90.0, "deg", lo_open=True, hi_open=True)] = deg_from_rad(
        _PLANNER.dtheta_step_max_rad
    )
    theta_max_deg: Annotated[float, In(0.0, 90.0, "deg", lo_open=True, hi_open=True)] = deg_from_rad(
        _PLANNER.theta_max_rad
    )
    y_max_m: Annotated[float, In(0.0, 20000.0, "m", lo_open=True)] = _PLANNER.y_max_m
    m_theta: Annotated[int, In(0, 5)] = _PLANNER.m_theta
    m_psi: Annotated[int, In(0, 10)] = _PLANNER.m_psi
    max_expansions: Annotated[int, In(1, 2_000_000)] = _PLANNER.max_expansions
    goal_radius_factor: Annotated[float, In(1.0, 10.0)] = _PLANNER.goal_radius_factor
    footprint_raster_m: Annotated[float, In(0.1, 1000.0, "m")] | None = _PLANNER.footprint_raster_m
    closed_xyz_m: Annotated[float, In(0.1, 1000.0, "m")] = _PLANNER.closed_xyz_m
    closed_angle_deg: Annotated[float, In(0.01, 180.0, "deg")] = deg_from_rad(_PLANNER.closed_angle_rad)
    check_spacing_m: Annotated[float, In(0.1, 1000.0, "m")] = _PLANNER.check_spacing_m
    wide_formation: Name = "F1"
    narrow_formation: Name = "F2"
    psi0_from_leader: Flag = True


class JsbsimSection(_Section):
    """[jsbsim]: the 6-DOF fleet (used when scenario.model = "jsbsim" or --model jsbsim)."""

    aircraft: Name = JSBSIM_AIRCRAFT
    physics_hz: Annotated[float, PHYSICS_HZ_RANGE] = JSBSIM_PHYSICS_HZ
    autopilot_hz: Annotated[float, In(0.0, 2000.0, "Hz", lo_open=True)] = AUTOPILOT_HZ
    #: the outer loops' rate (gain schedule, bank and load-factor demands, speed channel); autopilot_hz must be a
    #: whole multiple of it; None: sim.models.defaults.default_outer_hz (30 Hz at 120 Hz, autopilot_hz if slower)
    outer_hz: Annotated[float, In(0.0, 2000.0, "Hz", lo_open=True)] | None = None
    #: where the autopilot's loops run: "system" (a JSBSim system generated from autopilot.toml, in C++ inside
    #: each aircraft) or "python" (guidance.autopilot, the reference)
    autopilot: JsbsimAutopilot = JSBSIM_AUTOPILOT
    wind_ned_mps: tuple[Wind, Wind, Wind] = (0.0, 0.0, 0.0)
    turbulence: Literal["none", "milspec"] = "none"
    #: MIL-F-8785C probability-of-exceedance index: 3 light, 4 moderate, 6 severe (0 = off: only with "none")
    turbulence_severity: Annotated[int, In(0, 7)] = 3
    #: None = from the severity (15/30/45 kt light/moderate/severe); JSBSim reads W20 below 1000 ft above sea
    #: level and the severity above 2000 ft (blended between), so both keys act at every mission altitude
    turbulence_wind_20ft_mps: Annotated[float, In(0.0, 50.0, "m/s")] | None = None
    aircraft_dirs: tuple[Annotated[str, Text(1, 4096)], ...] = ()

    @model_validator(mode="before")
    @classmethod
    def _autopilot_at_the_physics_rate(cls, data: Any) -> Any:
        """A [jsbsim] table that sets physics_hz but not autopilot_hz flies the loops at its physics rate."""
        if isinstance(data, dict) and "physics_hz" in data and "autopilot_hz" not in data:
            return {**data, "autopilot_hz": data["physics_hz"]}
        return data

    @model_validator(mode="after")
    def _milspec_on(self) -> JsbsimSection:
        if self.turbulence == "milspec" and self.turbulence_severity == 0:
            raise ValueError(
                "turbulence_severity = 0 turns JSBSim's MIL-spec turbulence off at every altitude; use "
                "turbulence = 'none', or a severity 1..7 (3 light, 4 moderate, 6 severe)"
            )
        return self


class OutputSection(_Section):
    """[output]: sampling of timeseries.csv and whether figures are drawn."""

    sample_dt_s: Annotated[float, In(1e-4, 60.0, "s")] = 0.05
    figures: Flag = True


Prob = Annotated[float, In(0.0, 1.0)]
#: a time in milliseconds (latencies, offsets; up to one minute)
Millis = Annotated[float, In(0.0, 60000.0, "ms")]


class DatalinkSection(_Section):
    """[datalink]: the leader's broadcast to the followers (absent: an ideal link, the truth at every step).

    Latency: ``latency = "fixed" | "uniform" | "normal" | "lognormal"`` with ``latency_ms`` (the fixed value,
    the uniform low end, the normal mean or the log-normal median), ``latency_jitter_ms`` (uniform width or
    normal sd) and ``latency_log_sigma``. Loss: ``loss = "bernoulli"`` with ``loss_p``, or
    ``"gilbert-elliott"`` with either ``ge_p_gb`` and ``ge_p_bg`` (transition probabilities per packet) or
    ``loss_p`` (the stationary loss rate) and ``ge_burst_packets`` (mean burst length), and ``ge_loss_good`` /
    ``ge_loss_bad``. A follower whose newest message is older than ``timeout_ms`` flies its ``fallback``.
    ``topology = "all"``: every UAV broadcasts on the same link model (own phase, own draws).
    """

    rate_hz: Annotated[float, In(0.0, 1000.0, "Hz", lo_open=True)] = 20.0
    #: who broadcasts: "leader" (the leader's state to every follower, as in the paper) or "all" (every UAV its
    #: own estimate to every other; the followers still fly on the leader's messages, the rest is recorded)
    topology: Literal["leader", "all"] = "leader"
    #: the first broadcast of each sender after t = 0: one value for all, or one per sender (topology "all":
    #: the leader then each follower)
    phase_offset_ms: Millis | tuple[Millis, ...] = 0.0
    latency: Literal["fixed", "uniform", "normal", "lognormal"] = "fixed"
    latency_ms: Millis = 0.0
    latency_jitter_ms: Millis = 0.0
    latency_log_sigma: Annotated[float, In(0.0, 5.0)] = 0.0
    reorder: Flag = False
    loss: Literal["bernoulli", "gilbert-elliott"] = "bernoulli"
    loss_p: Prob | None = None
    ge_p_gb: Prob | None = None
    ge_p_bg: Prob | None = None
    ge_burst_packets: Annotated[float, In(1.0, 1e6, "packets")] = 5.0
    ge_loss_good: Prob = 0.0
    ge_loss_bad: Prob = 1.0
    range_m: Annotated[float, In(0.0, 1e6, "m", lo_open=True)] | None = None
    line_of_sight: Flag = False
    los_spacing_m: Annotated[float, In(0.1, 1000.0, "m")] = 10.0
    extrapolation: Literal["hold", "dead_reckoning"] = "dead_reckoning"
    timeout_ms: Annotated[float, In(0.0, 3.6e6, "ms", lo_open=True)] = 1000.0
    fallback: Literal["hold_offset", "hold_heading_altitude"] = "hold_offset"

    def ge_probabilities(self) -> tuple[float, float]:
        """Gilbert-Elliott (p_gb, p_bg): as given, or from ``loss_p`` and ``ge_burst_packets`` (h = 1, k = 0)."""
        if self.ge_p_gb is not None and self.ge_p_bg is not None:
            return self.ge_p_gb, self.ge_p_bg
        p = self.loss_p or 0.0
        if p >= 1.0:
            return 1.0, 0.0
        p_bg = 1.0 / self.ge_burst_packets
        return p * p_bg / (1.0 - p), p_bg

    @model_validator(mode="after")
    def _check_link(self) -> DatalinkSection:
        period_ms = 1000.0 / self.rate_hz
        if self.timeout_ms < period_ms:
            raise ValueError(
                f"datalink.timeout_ms = {self.timeout_ms:g} is shorter than the broadcast period "
                f"{period_ms:g} ms (rate_hz = {self.rate_hz:g}): every follower would time out between messages; "
                f"use timeout_ms >= {period_ms:g}"
            )
        if self.latency == "lognormal" and self.latency_ms <= 0:
            raise ValueError("datalink.latency_ms must be > 0 for latency = 'lognormal' (it is the median)")
        if self.loss == "gilbert-elliott":
            given = (self.ge_p_gb is not None, self.ge_p_bg is not None)
            if any(given) and not all(given):
                raise ValueError(
                    "datalink: give both ge_p_gb and ge_p_bg, or neither (then loss_p and ge_burst_packets)"
                )
            if all(given) and self.loss_p is not None:
                raise ValueError(
                    "datalink.loss_p and ge_p_gb/ge_p_bg both given: give the transition probabilities, or the "
                    "stationary loss_p with ge_burst_packets, not both"
                )
            p_gb, p_bg = self.ge_probabilities()
            if p_gb + p_bg <= 0:
                raise ValueError("datalink.ge_p_gb + ge_p_bg must be > 0 (the Gilbert-Elliott chain never moves)")
            if p_gb > 1.0:
                p = self.loss_p or 0.0
                raise ValueError(
                    f"datalink.ge_burst_packets = {self.ge_burst_packets:g} is too short for loss_p = {p:g}: "
                    f"raise it to at least {p / (1.0 - p):.4g} packets"
                )
        else:
            for key in ("ge_p_gb", "ge_p_bg"):
                if getattr(self, key) is not None:
                    raise ValueError(f"datalink.{key} applies to loss = 'gilbert-elliott' only; set loss or drop it")
        return self

    @property
    def stationary_loss(self) -> float:
        """Long-run fraction of packets the loss model drops (range and terrain blocking come on top)."""
        if self.loss == "bernoulli":
            return self.loss_p or 0.0
        p_gb, p_bg = self.ge_probabilities()
        pb = p_gb / (p_gb + p_bg)
        return self.ge_loss_good * (1.0 - pb) + self.ge_loss_bad * pb


class NavigationSection(_Section):
    """[navigation]: every UAV's GNSS-like own-state estimate (absent: each UAV knows its state exactly)."""

    rate_hz: Annotated[float, In(0.0, 1000.0, "Hz", lo_open=True)] = 10.0
    position_sigma_m: Annotated[float, In(0.0, 1000.0, "m")] = 0.0
    velocity_sigma_mps: Annotated[float, In(0.0, 100.0, "m/s")] = 0.0
    #: stationary sd of the first-order Gauss-Markov position bias, and its correlation time
    bias_sigma_m: Annotated[float, In(0.0, 1000.0, "m")] = 0.0
    bias_tau_s: Annotated[float, In(0.01, 1e6, "s")] = 60.0


#: [requirements] default PPFC envelope tolerance on the 6-DOF model [m]. On the point-mass model the default is
#: formations.formed_tolerance_m (the law tracks its envelope up to saturation, so the envelope is kept to the
#: precision at which a formation counts as formed). 6-DOF airframes lag the commanded acceleration (attitude,
#: thrust: ~0.45 g available against the 0.8 g the guidance may command); measured worst violations: 1.76 m
#: (paper mission, formflight_uav), 2.57 m (c172p_mission), 4.09 m (readme_v, a thrust-limited 20 m catch-up).
#: 5 m passes those and still fails a follower that has lost its envelope (tens to hundreds of metres).
JSBSIM_ENVELOPE_TOLERANCE_M = 5.0


class RequirementsSection(_Section):
    """[requirements]: what a run must achieve to pass (the verdict next to the physical outcome).

    A completed outcome is always required; ``formed_by_deadline`` and ``safety_distance_kept`` can be switched
    off (their check is then reported as null); the envelope check applies to PPFC only.
    """

    #: PPFC: largest envelope violation allowed [m]; None: formed_tolerance_m on point-mass, 5 m on jsbsim
    envelope_tolerance_m: Annotated[float, In(0.0, 1000.0, "m")] | None = None
    #: every formation command formed by its deadline (a command without one: before the next command)
    formed_by_deadline: Flag = True
    #: the closest pair never nearer than formations.safety_distance_m
    safety_distance_kept: Flag = True

    def envelope_tolerance_for(self, model: str, formed_tolerance_m: float) -> float:
        """The envelope tolerance [m] in force for ``model`` (the file's value, else the model's default)."""
        if self.envelope_tolerance_m is not None:
            return self.envelope_tolerance_m
        return JSBSIM_ENVELOPE_TOLERANCE_M if model == "jsbsim" else formed_tolerance_m


class Scenario(_Section):
    """A whole scenario, validated. Build with :func:`load_scenario` or :func:`parse_scenario`."""

    scenario: RunSection = RunSection()
    origin: OriginSection = OriginSection()
    leader: LeaderSection = LeaderSection()
    followers: FollowersSection = FollowersSection()
    formations: FormationsSection
    schedule: tuple[ScheduleEntry, ...] = ()
    controller: ControllerSection = ControllerSection()
    limits: LimitsSection = LimitsSection()
    terrain: TerrainSection = TerrainSection()
    planner: PlannerSection = PlannerSection()
    jsbsim: JsbsimSection = JsbsimSection()
    output: OutputSection = OutputSection()
    requirements: RequirementsSection = RequirementsSection()
    #: absent (None) = an ideal link / perfect navigation; then left out of every dump, so outputs stay as before
    datalink: DatalinkSection | None = None
    navigation: NavigationSection | None = None

    @model_serializer(mode="wrap")
    def _drop_absent_info(self, handler: SerializerFunctionWrapHandler) -> dict[str, Any]:
        data: dict[str, Any] = handler(self)
        for key in ("datalink", "navigation"):
            if data.get(key, 0) is None:
                del data[key]
        return data

    # ---- derived views -------------------------------------------------------------------------------------
    @property
    def name(self) -> str:
        """Scenario name."""
        return self.scenario.name

    @property
    def g_mps2(self) -> float:
        """Gravity [m/s^2]."""
        return self.scenario.g_mps2

    @property
    def safety_distance_m(self) -> float:
        """Safety distance R_safe [m]."""
        return self.formations.safety_distance_m

    def formation(self, name: str) -> Formation:
        """The named formation table."""
        return Formation(name, self.formations.tables()[name].offsets_m)

    def formation_names(self) -> tuple[str, ...]:
        """Names of every formation table, in file order."""
        return tuple(self.formations.tables())

    def overload_limits(self) -> OverloadLimits:
        """Saturation limits for the guidance core."""
        lim = self.limits
        return OverloadLimits(lim.nx_max, lim.ny_max, lim.nz_max, lim.saturation, self.g_mps2)

    def planner_config(self, *, cost_c_m: float | None = None, step_m: float | None = None) -> PlannerConfig:
        """PlannerConfig for planner.plan (start and heading from [leader]; degrees converted here)."""
        pl, lead = self.planner, self.leader
        if pl.goal_m is None:
            raise ValueError("planner.goal_m is required to plan; set e.g. goal_m = [2000.0, 100.0, 2000.0]")
        return PlannerConfig(
            start_m=lead.position_m,
            goal_m=pl.goal_m,
            psi0_rad=math.radians(lead.psi_deg) if pl.psi0_from_leader else None,
            theta0_rad=math.radians(lead.theta_deg),
            cost_c_m=pl.cost_c_m if cost_c_m is None else cost_c_m,
            step_m=pl.step_m if step_m is None else step_m,
            dpsi_step_max_rad=math.radians(pl.dpsi_step_max_deg),
            dtheta_step_max_rad=math.radians(pl.dtheta_step_max_deg),
            theta_max_rad=math.radians(pl.theta_max_deg),
            y_max_m=pl.y_max_m,
            m_theta=pl.m_theta,
            m_psi=pl.m_psi,
            max_expansions=pl.max_expansions,
            goal_radius_factor=pl.goal_radius_factor,
            footprint_raster_m=pl.footprint_raster_m,
            closed_xyz_m=pl.closed_xyz_m,
            closed_angle_rad=math.radians(pl.closed_angle_deg),
            check_spacing_m=pl.check_spacing_m,
        )

    def geo_origin(self) -> GeoOrigin:
        """Geodetic origin of the paper frame."""
        return GeoOrigin(self.origin.lat_deg, self.origin.lon_deg, self.origin.alt_m)

    def terrain_map(self) -> TerrainMap:
        """The terrain this scenario flies over (a DEM is placed about [origin]; loaded once per file and origin)."""
        return self.terrain.build(self.geo_origin())

    def resolved_dump(self) -> dict[str, Any]:
        """The scenario as scenario.resolved.json writes it: every default filled in, the terrain in full."""
        data: dict[str, Any] = self.model_dump(mode="json")
        data["terrain"] = self.terrain.resolved(self.terrain_map())
        return data

    def initial_offsets_m(self) -> tuple[Vec3, ...]:
        """Follower start offsets in the leader trajectory frame [m]."""
        f = self.followers
        if f.initial_offsets_m is not None:
            return f.initial_offsets_m
        return self.formations.tables()[f.initial].offsets_m

    @property
    def n_followers(self) -> int:
        """Number of followers."""
        return len(self.initial_offsets_m())

    def worst_initial_error_m(self, formations: Sequence[str] | None = None) -> float:
        """Largest |e_j(t0)| over a sequence of commanded formations (for the p bound, R24/R25): the schedule's, or
        ``formations`` (names, in command order: a planned mission's F1 / F2 switches), from the start offsets.
        """
        prev = self.initial_offsets_m()
        worst = 0.0
        tables = self.formations.tables()
        for name in (formations if formations is not None else [e.formation for e in self.schedule]):
            new = tables[name].offsets_m
            for a, b in zip(prev, new, strict=True):
                worst = max(worst, max(abs(ai - bi) for ai, bi in zip(a, b, strict=True)))
            prev = new
        return worst

    def run_cost(self, duration_s: float | None = None) -> RunCost:
        """Estimated steps, memory and wall time of this run.

        A planned run without duration_s gets a lower bound from the straight line to the goal, unless
        ``duration_s`` gives the plan's duration.
        """
        s, lead = self.scenario, self.leader
        dur, lower = duration_s or s.duration_s, False
        if dur is None:
            goal = self.planner.goal_m or lead.position_m
            dur, lower = max(math.dist(lead.position_m, goal) / lead.speed_mps, s.dt_s), True
        return run_cost(
            dur, s.dt_s, self.n_followers + 1, model=s.model, physics_hz=self.jsbsim.physics_hz, lower_bound=lower,
            compiled=s.kernel != "numpy",
        )

    def p_min_per_s(self, formations: Sequence[str] | None = None) -> float:
        """Smallest p meeting the settling time T_s for the worst initial error of the schedule (or of the
        commanded ``formations``, see :meth:`worst_initial_error_m`).
        """
        pp = self.controller.ppfc
        e0 = self.worst_initial_error_m(formations)
        varpi0 = max(pp.varpi0_factor * e0, pp.varpi0_min_m)
        return min_decay_rate_per_s(varpi0, pp.varpi_inf_m, pp.ts_s, pp.delta, e0, pp.p_bound)

    # ---- cross-field checks ------------------------------------------------------------------------------
    def _check_link_senders(self) -> None:
        """A tuple of datalink phases has one offset per sender: the leader, or (topology "all") every UAV."""
        dl = self.datalink
        if dl is None or not isinstance(dl.phase_offset_ms, tuple) or len(dl.phase_offset_ms) == 1:
            return
        n = 1 if dl.topology == "leader" else self.n_followers + 1
        if len(dl.phase_offset_ms) != n:
            who = "the leader only" if n == 1 else f"the leader and {self.n_followers} followers"
            raise ValueError(
                f"datalink.phase_offset_ms has {len(dl.phase_offset_ms)} offsets but topology = '{dl.topology}' "
                f"has {n} sender(s) ({who}); give one value for all or {n}"
            )

    def _check_globe(self) -> None:
        """The scenario's area must not reach a pole or the antimeridian: the geodetic mapping does not wrap."""
        pts = [self.leader.position_m, *((x, 0.0, z) for x in self.terrain.x_range_m for z in self.terrain.z_range_m)]
        if self.leader.path == "plan" and self.planner.goal_m is not None:
            pts.append(self.planner.goal_m)
        reach_m = max(max(abs(p[0]), abs(p[2])) for p in pts) + 2000.0  # + the largest formation offset
        o = self.origin
        dlat = math.degrees(reach_m / 6_371_000.0)
        dlon = dlat / max(math.cos(math.radians(abs(o.lat_deg) + dlat)), 1e-9) if abs(o.lat_deg) + dlat < 90 else 360
        if abs(o.lat_deg) + dlat >= 90.0 or abs(o.lon_deg) + dlon >= 180.0:
            where = "a pole" if abs(o.lat_deg) + dlat >= 90 else "the antimeridian"
            raise ValueError(
                f"origin (lat_deg = {o.lat_deg:g}, lon_deg = {o.lon_deg:g}): the scenario's area "
                f"({reach_m / 1000:.0f} km around the origin) reaches {where}, where the geodetic mapping would wrap; "
                "move the origin"
            )

    def _check_ground(self) -> None:
        """A DEM terrain must build (readable, covering the origin and the box) with the leader's start above it.

        (For the analytic maps ``formflight check`` tests every UAV's start against the terrain.)
        """
        if self.terrain.map != "dem":
            return
        try:
            terrain = self.terrain_map()
        except DemError as exc:
            raise ValueError(f"terrain: {exc}") from None
        x, y, z = self.leader.position_m
        h = float(terrain.height_m(x, z))
        if y < h:
            raise ValueError(
                f"leader.position_m = [{x:g}, {y:g}, {z:g}] is under the ground: the terrain there is at y = {h:.1f} m "
                f"({self.origin.alt_m + h:.1f} m AMSL with origin.alt_m = {self.origin.alt_m:g}); raise the start's y "
                "or move it"
            )

    @model_validator(mode="after")
    def _check(self) -> Scenario:
        tables = self.formations.tables()
        if not tables:
            raise ValueError(
                "formations: no formation table; add e.g. [formations.F1] with offsets_m = [[-30, 0, -30], ...]"
            )
        sizes = {k: len(v.offsets_m) for k, v in tables.items()}
        if len(set(sizes.values())) > 1:
            raise ValueError(f"formations: every table needs the same number of followers, got {sizes}")
        r_safe = self.formations.safety_distance_m
        if self.formations.collision_distance_m >= r_safe:
            raise ValueError(
                f"formations.collision_distance_m = {self.formations.collision_distance_m:g} m must be below "
                f"safety_distance_m = {r_safe:g} m (a collision is closer than the safety distance); lower it"
            )
        for key in tables:
            d, i, j = Formation(key, tables[key].offsets_m).closest_pair()
            if d < r_safe:
                who = "the leader" if i == 0 else f"follower {i}"
                raise ValueError(
                    f"formations.{key}.offsets_m: {who} and follower {j} are {d:.1f} m apart, closer than "
                    f"formations.safety_distance_m = {r_safe:g} m; move them apart or lower the safety distance"
                )
        f = self.followers
        if f.initial_offsets_m is None:
            if f.initial == "offsets" and "offsets" not in tables:
                raise ValueError(f"followers.initial = 'offsets' needs followers.initial_offsets_m = [[x, y, z], ...] "
                                 f"(one per follower), or name a formation: {', '.join(tables)}")
            if f.initial not in tables:
                raise ValueError(_unknown("followers.initial", f.initial, tables))
        elif len(f.initial_offsets_m) != next(iter(sizes.values())):
            raise ValueError(
                f"followers.initial_offsets_m: {len(f.initial_offsets_m)} offsets but the formations have "
                f"{next(iter(sizes.values()))} followers; give one [x, y, z] per follower"
            )
        last = -1.0
        for k, entry in enumerate(self.schedule):
            if entry.formation not in tables:
                raise ValueError(_unknown(f"schedule[{k}].formation", entry.formation, tables))
            if entry.t_s < last:
                raise ValueError(f"schedule[{k}].t_s = {entry.t_s:g}: entries must be in time order")
            last = entry.t_s
        if self.leader.path == "plan":
            if self.planner.goal_m is None:
                raise ValueError(
                    "planner.goal_m is required when leader.path = 'plan' (there is no default goal); "
                    "add [planner] goal_m = [x, y, z] in metres, e.g. [2000.0, 100.0, 2000.0]"
                )
            th, th_max = self.leader.theta_deg, self.planner.theta_max_deg
            if abs(th) > th_max:
                raise ValueError(
                    f"leader.theta_deg = {th:g} is beyond planner.theta_max_deg = {th_max:g} deg: a planned path "
                    "starts within the climb limit; use |theta_deg| <= theta_max_deg"
                )
            try:  # the planner's own record refuses what it cannot plan from (e.g. a goal at the start)
                self.planner_config()
            except ValueError as exc:
                raise ValueError(f"planner: {exc}; check [leader] and [planner]") from None
            raster = self.planner.footprint_raster_m
            ter = self.terrain
            if raster is not None:
                cells = (ter.x_range_m[1] - ter.x_range_m[0]) * (ter.z_range_m[1] - ter.z_range_m[0]) / raster**2
                if cells > MAX_RASTER_CELLS:
                    raise ValueError(
                        f"planner.footprint_raster_m = {raster:g} m: {cells:.3g} raster cells over the terrain box, "
                        f"more than {MAX_RASTER_CELLS:.0e} (memory); use a coarser raster or omit it (auto: 2.5 m "
                        "per 5 km of map extent)"
                    )
            for key in ("wide_formation", "narrow_formation"):
                val = getattr(self.planner, key)
                if val not in tables:
                    raise ValueError(_unknown(f"planner.{key}", val, tables))
        if self.leader.path == "straight":
            if self.scenario.duration_s is None:
                raise ValueError(
                    "scenario.duration_s is required when leader.path = 'straight'; set e.g. duration_s = 30.0"
                )
            if not self.schedule:
                raise ValueError("schedule: empty; add [[schedule]] with t_s and formation (e.g. t_s = 0.0)")
        dur = self.scenario.duration_s
        for k, entry in enumerate(self.schedule):
            if dur is not None and entry.t_s >= dur:
                raise ValueError(
                    f"schedule[{k}].t_s = {entry.t_s:g} is not before scenario.duration_s = {dur:g}; "
                    "move the command earlier or lengthen the run"
                )
        dt = self.scenario.dt_s
        if self.scenario.model == "jsbsim":
            if not _whole_steps(dt * self.jsbsim.physics_hz):
                raise ValueError(_dt_physics_fix(dt, self.jsbsim.physics_hz, self.output.sample_dt_s))
            jsb = self.jsbsim
            if not _divides(jsb.physics_hz, jsb.autopilot_hz):
                hz = jsb.physics_hz
                rates = [_exact_text(hz / m, lambda a: _divides(hz, a, _FIX_TOL)) for m in (1, 2, 3, 4)]
                raise ValueError(
                    f"jsbsim.autopilot_hz = {jsb.autopilot_hz:g} Hz must divide jsbsim.physics_hz = "
                    f"{hz:g} Hz (whole physics steps per autopilot step); e.g. {', '.join(rates)} with {hz:g}"
                )
            if jsb.outer_hz is not None and not _divides(jsb.autopilot_hz, jsb.outer_hz):
                hz, want = jsb.autopilot_hz, jsb.outer_hz
                rates = [_exact_text(a, lambda a: _divides(hz, a, _FIX_TOL)) for a in nearest_rates(hz, want, 3)]
                raise ValueError(
                    f"jsbsim.outer_hz = {want:g} Hz must divide jsbsim.autopilot_hz = {hz:g} Hz (whole inner updates "
                    f"per outer update); e.g. {', '.join(rates)} with {hz:g}, or leave it out "
                    f"({default_outer_hz(hz):g} Hz)"
                )
        self._check_globe()
        self._check_ground()
        self._check_link_senders()
        if not _whole_steps(self.output.sample_dt_s / dt):
            raise ValueError(
                f"output.sample_dt_s = {self.output.sample_dt_s:g} must be a whole multiple of "
                f"scenario.dt_s = {dt:g}; e.g. {_sample_fix(dt, self.output.sample_dt_s)}"
            )
        too_costly = self.run_cost().problem()
        if too_costly is not None:
            dur = self.scenario.duration_s
            raise ValueError(
                f"scenario (dt_s = {dt:g} s, duration_s = {'the plan' if dur is None else f'{dur:g} s'}): {too_costly}"
            )
        pp = self.controller.ppfc
        if pp.l_down > pp.l_up:
            raise ValueError(
                f"controller.ppfc.l_down = {pp.l_down:g} must not exceed l_up = {pp.l_up:g}; "
                "l_up scales the bound on the side of the initial error"
            )
        if pp.varpi0_min_m <= pp.varpi_inf_m:
            raise ValueError(
                f"controller.ppfc.varpi0_min_m = {pp.varpi0_min_m:g} must exceed varpi_inf_m = {pp.varpi_inf_m:g}"
            )
        if self.controller.type == "ppfc" and self.schedule:
            p_min = self.p_min_per_s()
            if pp.p_per_s < p_min:
                why = (f"controller.ppfc.p_per_s = {pp.p_per_s:g} is too small for ts_s = {pp.ts_s:g} s: the minimum "
                       f"is {p_min:.4f} 1/s ({pp.p_bound} bound, worst initial error "
                       f"{self.worst_initial_error_m():g} m)")
                if p_min > P_PER_S_MAX:  # no allowed p reaches this ts_s: only a longer one helps
                    ts_min = math.ceil(p_min * pp.ts_s / P_PER_S_MAX * 1000) / 1000
                    raise ValueError(f"{why}, above the largest p_per_s ({P_PER_S_MAX:g}); allow ts_s >= {ts_min:g} s")
                raise ValueError(f"{why}; raise p_per_s to at least {math.ceil(p_min * 1000) / 1000:g} or allow a "
                                 "longer ts_s")
        return self


def _unknown(field: str, value: str, options: dict[str, Any]) -> str:
    hint = difflib.get_close_matches(value, list(options), n=1)
    tail = f" Did you mean '{hint[0]}'?" if hint else ""
    return f"{field} = '{value}' is not a formation; known: {', '.join(options)}.{tail}"
