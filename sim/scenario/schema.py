"""Scenario files: TOML -> validated, frozen models; every error is one line naming the field and the fix.

The schema mirrors the TOML tables ([scenario], [origin], [leader], [followers], [formations], [[schedule]],
[controller], [limits], [terrain], [planner], [jsbsim], [output]). Units live in key names; angles are degrees
in TOML and radians everywhere inside.
"""

from __future__ import annotations

import difflib
import math
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from guidance.formation import Formation
from guidance.performance import FunnelParams, min_decay_rate_per_s
from guidance.ppfc import DsfcParams, PpfcParams
from guidance.saturation import OverloadLimits
from planner.terrain import BaseTerrain, Cylinder, GaussianPeak, TerrainMap, default_map, flat_map
from sim.frames import GeoOrigin
from sim.scenario.errors import format_validation_error

Vec3 = tuple[float, float, float]


# the core parameter classes hold the defaults; the schema reads them from there
_FUNNEL, _PPFC, _BASE = FunnelParams(), PpfcParams(), BaseTerrain()


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, validate_default=True)


class RunSection(_Section):
    """[scenario]: identity, timing, model and seed."""

    name: str = "unnamed"
    description: str = ""
    duration_s: float | None = Field(default=None, gt=0)
    dt_s: float = Field(default=0.05, gt=0, le=0.1)
    seed: int = Field(default=0, ge=0)
    model: Literal["point-mass", "jsbsim"] = "point-mass"
    g_mps2: float = Field(default=9.8, gt=0)


class OriginSection(_Section):
    """[origin]: geodetic position of the paper frame origin (y = 0 at alt_m above mean sea level)."""

    lat_deg: float = Field(default=47.397742, ge=-89, le=89)
    lon_deg: float = Field(default=8.545594, ge=-180, le=180)
    alt_m: float = 0.0


class LeaderSection(_Section):
    """[leader]: initial state and how the leader's path is made."""

    position_m: Vec3 = (0.0, 100.0, 0.0)
    speed_mps: float = Field(default=40.0, gt=0)
    theta_deg: float = Field(default=0.0, gt=-60, lt=60)
    psi_deg: float = 0.0
    path: Literal["straight", "plan"] = "straight"
    tracking_kp_per_s2: float = Field(default=0.04, ge=0)
    tracking_kd_per_s: float = Field(default=0.4, ge=0)


class FollowersSection(_Section):
    """[followers]: where the followers start (a formation's slots or explicit offsets)."""

    initial: str = "F1"
    initial_offsets_m: tuple[Vec3, ...] | None = None
    initial_sigma_m: float = Field(default=0.0, ge=0)


class FormationTable(_Section):
    """[formations.NAME]: follower slots (x fwd, y up, z right) [m] in the leader trajectory frame."""

    offsets_m: tuple[Vec3, ...] = Field(min_length=1)


class FormationsSection(_Section):
    """[formations]: safety distances, the formed tolerance, and the named tables."""

    model_config = ConfigDict(extra="allow", frozen=True)

    safety_distance_m: float = Field(default=10.0, gt=0)
    formed_tolerance_m: float = Field(default=0.4, gt=0)
    collision_distance_m: float = Field(default=3.0, gt=0)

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

    t_s: float = Field(ge=0)
    formation: str



class PpfcSection(_Section):
    """[controller.ppfc]: prescribed-performance controller (paper values as defaults)."""

    varpi0_factor: float = Field(default=_FUNNEL.varpi0_factor, gt=1)
    varpi_inf_m: float = Field(default=_FUNNEL.varpi_inf_m, gt=0)
    varpi0_min_m: float = Field(default=_FUNNEL.varpi0_min_m, gt=0)
    p_per_s: float = Field(default=_FUNNEL.p_per_s, gt=0)
    l_up: float = Field(default=_FUNNEL.l_up, gt=0)
    l_down: float = Field(default=_FUNNEL.l_down, gt=0)
    k1: float = Field(default=_PPFC.k1, gt=0)
    k2: float = Field(default=_PPFC.k2, ge=0)
    k3_per_s: float = Field(default=_PPFC.k3_per_s, gt=0)
    tau2_s: float = Field(default=_PPFC.tau2_s, gt=0)
    delta: float = Field(default=0.02, gt=0, lt=1)
    ts_s: float = Field(default=10.0, gt=0)
    p_bound: Literal["paper", "natural"] = "paper"
    cross_term: bool = False
    funnel_reset: bool = False

    def funnel_params(self) -> FunnelParams:
        """Envelope parameters for the guidance core."""
        return FunnelParams(
            self.varpi0_factor, self.varpi_inf_m, self.p_per_s, self.l_up, self.l_down, self.varpi0_min_m
        )

    def params(self) -> PpfcParams:
        """PPFC parameters for the guidance core."""
        return PpfcParams(
            self.funnel_params(), self.k1, self.k2, self.k3_per_s, self.tau2_s, self.cross_term, self.funnel_reset
        )


DSFC_PRESETS: dict[str, dict[str, float]] = {
    # a fit that reproduces the paper's DSFC overshoot (~14 m) and response (~14 s), reconstruction section 3
    "paper-like": {"k1_per_s": 1.5, "tau2_s": 1.5, "k3_per_s": 3.0},
    # the PPFC's own gains (k1 = 0.1, tau2 = 0.1 s): overdamped, 39 s to form
    "paper-gains": {"k1_per_s": 0.1, "tau2_s": 0.1, "k3_per_s": 3.0},
}


class DsfcSection(_Section):
    """[controller.dsfc]: dynamic-surface baseline; a preset, optionally overridden per gain."""

    preset: Literal["paper-like", "paper-gains"] = "paper-like"
    k1_per_s: float | None = Field(default=None, gt=0)
    k3_per_s: float | None = Field(default=None, gt=0)
    tau2_s: float | None = Field(default=None, gt=0)
    cross_term: bool = False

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

    type: Literal["ppfc", "dsfc"] = "ppfc"
    ppfc: PpfcSection = PpfcSection()
    dsfc: DsfcSection = DsfcSection()


class LimitsSection(_Section):
    """[limits]: available overloads and how they saturate the commands (reconstruction 2.3)."""

    nx_max: float = Field(default=0.8, gt=0)
    ny_max: float = Field(default=1.5, gt=0)
    nz_max: float = Field(default=1.5, gt=0)
    saturation: Literal["manoeuvre", "total"] = "manoeuvre"


class BaseTerrainSection(_Section):
    """[terrain.base]: coefficients of the base terrain R43."""

    amplitude_m: float = _BASE.amplitude_m
    scale_m: float = Field(default=_BASE.scale_m, gt=0)
    a: float = _BASE.a
    b: float = _BASE.b
    c: float = _BASE.c
    d: float = _BASE.d
    e: float = _BASE.e
    f: float = _BASE.f
    g: float = _BASE.g


class PeakSection(_Section):
    """[[terrain.peaks]]: one Gaussian peak (R44)."""

    x_m: float
    z_m: float
    height_m: float = Field(gt=0)
    sigma_x_m: float = Field(gt=0)
    sigma_z_m: float = Field(gt=0)


class CylinderSection(_Section):
    """[[terrain.cylinders]]: one cylinder (R45)."""

    x_m: float
    z_m: float
    radius_m: float = Field(gt=0)
    height_m: float = Field(gt=0)


class TerrainSection(_Section):
    """[terrain]: a named map, or a custom one built from base/peaks/cylinders."""

    map: Literal["paper-default", "flat", "custom"] = "paper-default"
    base: BaseTerrainSection | None = None
    peaks: tuple[PeakSection, ...] = ()
    cylinders: tuple[CylinderSection, ...] = ()
    peaks_combine: Literal["max", "sum"] = "max"
    x_range_m: tuple[float, float] = (0.0, 2000.0)
    z_range_m: tuple[float, float] = (0.0, 2000.0)

    @model_validator(mode="after")
    def _custom_only(self) -> TerrainSection:
        if self.map != "custom" and (self.base is not None or self.peaks or self.cylinders):
            raise ValueError(
                f"base/peaks/cylinders are only read when map = 'custom' (map is '{self.map}'); "
                "set map = 'custom' or remove them"
            )
        if self.x_range_m[0] >= self.x_range_m[1] or self.z_range_m[0] >= self.z_range_m[1]:
            raise ValueError("x_range_m and z_range_m must be [min, max] with min < max")
        return self

    def build(self) -> TerrainMap:
        """The terrain map this section describes."""
        if self.map == "paper-default":
            return default_map()
        if self.map == "flat":
            return flat_map()
        base = BaseTerrain(**self.base.model_dump()) if self.base is not None else None
        return TerrainMap(
            base=base,
            peaks=tuple(GaussianPeak(**p.model_dump()) for p in self.peaks),
            cylinders=tuple(Cylinder(**c.model_dump()) for c in self.cylinders),
            peaks_combine=self.peaks_combine,
            x_range_m=self.x_range_m,
            z_range_m=self.z_range_m,
        )


class PlannerSection(_Section):
    """[planner]: sparse A* leader planning (reconstruction section 7); start and heading come from [leader]."""

    goal_m: Vec3 = (2000.0, 100.0, 2000.0)
    cost_c_m: float = Field(default=0.0, ge=0)
    step_m: float | None = Field(default=None, gt=0)
    dpsi_step_max_deg: float = Field(default=15.0, gt=0, lt=180)
    dtheta_step_max_deg: float = Field(default=15.0, gt=0, lt=90)
    theta_max_deg: float = Field(default=15.0, gt=0, lt=90)
    y_max_m: float = 400.0
    m_theta: int = Field(default=1, ge=0, le=5)
    m_psi: int = Field(default=3, ge=0, le=10)
    max_expansions: int = Field(default=80000, ge=1)
    goal_radius_factor: float = Field(default=1.5, ge=1)
    footprint_raster_m: float | None = Field(default=None, gt=0)
    closed_xyz_m: float = Field(default=20.0, gt=0)
    closed_angle_deg: float = Field(default=5.0, gt=0)
    check_spacing_m: float = Field(default=5.0, gt=0)
    wide_formation: str = "F1"
    narrow_formation: str = "F2"
    psi0_from_leader: bool = True


class JsbsimSection(_Section):
    """[jsbsim]: the 6-DOF fleet (used when scenario.model = "jsbsim" or --model jsbsim)."""

    aircraft: str = "formflight_uav"
    physics_hz: float = Field(default=120.0, ge=10, le=2000)
    autopilot_hz: float = Field(default=30.0, gt=0)
    wind_ned_mps: Vec3 = (0.0, 0.0, 0.0)
    turbulence: Literal["none", "milspec"] = "none"
    turbulence_severity: int = Field(default=3, ge=0, le=7)
    turbulence_wind_20ft_mps: float = Field(default=7.5, ge=0, le=50)
    aircraft_dirs: tuple[str, ...] = ()


class OutputSection(_Section):
    """[output]: sampling of timeseries.csv and whether figures are drawn."""

    sample_dt_s: float = Field(default=0.05, gt=0)
    figures: bool = True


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

    def planner_config(self, *, cost_c_m: float | None = None, step_m: float | None = None) -> Any:
        """PlannerConfig for planner.plan (start and heading from [leader]; degrees converted here)."""
        from planner.plan import PlannerConfig

        pl, lead = self.planner, self.leader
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

    def worst_initial_error_m(self) -> float:
        """Largest |e_j(t0)| over the formation commands of the schedule (for the p bound, R24/R25)."""
        prev = self.initial_offsets_m()
        worst = 0.0
        tables = self.formations.tables()
        for entry in self.schedule:
            new = tables[entry.formation].offsets_m
            for a, b in zip(prev, new, strict=True):
                worst = max(worst, max(abs(ai - bi) for ai, bi in zip(a, b, strict=True)))
            prev = new
        return worst

    def p_min_per_s(self) -> float:
        """Smallest p meeting the settling time T_s for the worst initial error of the schedule."""
        pp = self.controller.ppfc
        e0 = self.worst_initial_error_m()
        varpi0 = max(pp.varpi0_factor * e0, pp.varpi0_min_m)
        return min_decay_rate_per_s(varpi0, pp.varpi_inf_m, pp.ts_s, pp.delta, e0, pp.p_bound)

    # ---- cross-field checks ------------------------------------------------------------------------------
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
            sub = dt * self.jsbsim.physics_hz
            if abs(sub - round(sub)) > 1e-6 or round(sub) < 1:
                raise ValueError(
                    f"scenario.dt_s = {dt:g} s must be a whole number of JSBSim steps (jsbsim.physics_hz = "
                    f"{self.jsbsim.physics_hz:g} Hz); use e.g. dt_s = {max(1, round(sub)) / self.jsbsim.physics_hz:g}"
                )
        ratio = self.output.sample_dt_s / dt
        if abs(ratio - round(ratio)) > 1e-6 or round(ratio) < 1:
            raise ValueError(
                f"output.sample_dt_s = {self.output.sample_dt_s:g} must be a whole multiple of "
                f"scenario.dt_s = {dt:g}; e.g. {dt * max(1, round(ratio)):g}"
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
                raise ValueError(
                    f"controller.ppfc.p_per_s = {pp.p_per_s:g} is too small for ts_s = {pp.ts_s:g} s: the minimum "
                    f"is {p_min:.4f} 1/s ({pp.p_bound} bound, worst initial error "
                    f"{self.worst_initial_error_m():g} m); raise p_per_s to at least {math.ceil(p_min * 1000) / 1000:g}"
                    " or allow a longer ts_s"
                )
        return self


def _unknown(field: str, value: str, options: dict[str, Any]) -> str:
    hint = difflib.get_close_matches(value, list(options), n=1)
    tail = f" Did you mean '{hint[0]}'?" if hint else ""
    return f"{field} = '{value}' is not a formation; known: {', '.join(options)}.{tail}"
