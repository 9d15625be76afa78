"""JSBSim 6-DOF fleet: N FGFDMExec instances stepped in lockstep, flown by the acceleration autopilot.

Implements :class:`sim.models.base.VehicleModel` (``name = "jsbsim"``) so the runner swaps it for the point-mass model.
The only module importing ``jsbsim``; property names and imperial units come from :mod:`sim.models.jsbsim.props`.

Frames: JSBSim flies on the WGS-84 earth; every aircraft starts at the geodetic point that
:func:`sim.frames.geodetic_from_ned` gives for its paper-frame position about the scenario origin, and its
state is mapped back with :func:`sim.frames.ned_from_geodetic` (its affine coefficients) and NED -> paper
(north, up = -down, east).
V, theta and psi come from the ground velocity (V = |v_ground|, theta = asin(-v_d/V), psi = -atan2(v_e, v_n)),
so the state means what the point-mass state means. JSBSim's ground is the plane y = 0 (the origin altitude).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from itertools import chain
from pathlib import Path

import jsbsim
import numpy as np

from guidance.autopilot import (
    M_BETA,
    M_GAMMA,
    M_NZ,
    M_P,
    M_PHI,
    M_Q,
    M_R,
    M_THETA,
    M_VAIR,
    M_VG,
    N_MEAS,
    AutopilotParams,
    FleetAutopilot,
    TrimFeedforward,
    load_autopilot_params,
)
from guidance.constants import G_MPS2
from sim.frames import (
    GeoOrigin,
    geodetic_from_ned,
    ned_from_geodetic,
    ned_from_paper,
)
from sim.models.defaults import (
    AUTOPILOT_HZ,
    JSBSIM_AIRCRAFT,
    JSBSIM_AUTOPILOT,
    JSBSIM_AUTOPILOT_KINDS,
    JSBSIM_PHYSICS_HZ,
    default_outer_hz,
    whole_ratio,
)
from sim.models.jsbsim import autopilot_system as aps
from sim.models.jsbsim import props as jp
from sim.models.jsbsim import readout_kernel as rk
from sim.models.jsbsim.loading import ModelLoadError, load_fdm, resolve_aircraft, start_engines, write_system_file
from sim.models.jsbsim.trim import TrimError, trim_level
from sim.state import PSI, THETA, FloatArray, Outcome, Telemetry, V, VehicleFault

# Per-aircraft row of the per-autopilot-period read: the autopilot's measurement rows (guidance.autopilot M_*)
# first, so the row is passed to it as is (M_VG and M_GAMMA come from the ground velocity), then alpha and the
# ground velocity (north, east, down).
_FAST_LAYOUT = ("vt", "vg", "gamma", "phi", "theta", "p", "q", "r", "nz", "beta", "alpha", "vn", "ve", "vd")
F_VT, F_PHI, F_THETA, F_NZ, F_BETA, F_ALPHA, F_VN, F_VE, F_VD = 0, 3, 4, 8, 9, 10, 11, 12, 13
assert (M_VAIR, M_VG, M_GAMMA, M_PHI, M_THETA, M_P, M_Q, M_R, M_NZ, M_BETA) == tuple(range(N_MEAS))
#: properties read per autopilot period, in the order the hot loop unpacks them
_FAST_READS = (jp.VT, jp.PHI, jp.THETA, jp.P, jp.Q, jp.R, jp.NZ, jp.BETA, jp.ALPHA, jp.V_NORTH, jp.V_EAST, jp.V_DOWN)
# the hot loop applies one factor to the speeds and none to the angles, rates and load factor: check that this is
# what jsbsim_props says
_SPEED_FT = jp.VT[1]
assert jp.N_CONTROLS == 5  # the hot loop writes elevator, aileron, rudder, throttle, speed brake
assert all(f == _SPEED_FT for _, f in (jp.VT, jp.V_NORTH, jp.V_EAST, jp.V_DOWN))
assert all(f == 1.0 for _, f in (jp.PHI, jp.THETA, jp.P, jp.Q, jp.R, jp.NZ, jp.BETA, jp.ALPHA))
TURBULENCE_KINDS = ("none", "milspec")
#: an aircraft less than this above the ground fed to JSBSim has touched it (GROUND_CONTACT) [m]
GROUND_CONTACT_M = 0.3

#: JSBSim's MIL-F-8785C model (FGWinds::Turbulence) by altitude ABOVE SEA LEVEL h: below 1000 ft the intensity
#: is sigma_w = 0.1 W20 (the wind at 20 ft) and the severity index is not read; above 2000 ft only the
#: severity's probability-of-exceedance curve (Fig. 7) counts; in between the two blend linearly. Severity 0
#: switches the model off at every altitude.
MILSPEC_LOW_ALT_FT, MILSPEC_HIGH_ALT_FT = 1000.0, 2000.0
#: Fig. 7 of MIL-F-8785C (JSBSim's POE table) at its lowest altitude, 500 ft: sigma [ft/s] for index 1..7
#: (probability of exceedance 2e-1, 1e-1, 1e-2, 1e-3, 1e-4, 1e-5, 1e-6)
_MILSPEC_SIGMA_500FT_FPS = (3.2, 4.2, 6.6, 8.6, 11.8, 15.6, 18.7)
_KT_MPS = 1852.0 / 3600.0


def milspec_wind_20ft_mps(severity: int) -> float:
    """20 ft wind [m/s] that gives MIL-F-8785C low-altitude turbulence of this severity index (1..7).

    The spec defines light (index 3, POE 1e-2), moderate (4, 1e-3) and severe (6, 1e-5) as W20 = 15, 30 and
    45 kt. Index 5 lies halfway in log10(POE) between moderate and severe (37.5 kt); indices 1, 2 and 7 scale
    the nearest defined one by the ratio of the Fig. 7 intensities at 500 ft (7.3, 9.5 and 53.9 kt). Used
    when a scenario gives a severity but no ``turbulence_wind_20ft_mps``, so that the severity also acts
    below 1000 ft, where JSBSim reads only W20.
    """
    if not 1 <= severity <= 7:
        raise ValueError(f"MIL-spec severity {severity} has no 20 ft wind; use 1..7 (3 light, 4 moderate, 6 severe)")
    defined_kt = {3: 15.0, 4: 30.0, 5: 37.5, 6: 45.0}
    if severity in defined_kt:
        kt = defined_kt[severity]
    else:
        ref = 3 if severity < 3 else 6
        kt = defined_kt[ref] * _MILSPEC_SIGMA_500FT_FPS[severity - 1] / _MILSPEC_SIGMA_500FT_FPS[ref - 1]
    return kt * _KT_MPS


class JsbsimFleetModel:
    """N JSBSim aircraft in lockstep under one vectorised autopilot (a :class:`sim.models.base.VehicleModel`).

    Parameters
    ----------
    n_uav : number of aircraft (row 0 is the leader).
    aircraft : aircraft name (see :func:`available_aircraft`).
    physics_hz : JSBSim integration rate [Hz]; guidance steps must be integer multiples of 1/physics_hz.
    origin : geodetic position of the paper frame's origin.
    wind_ned_mps : steady wind (north, east, down) [m/s], the velocity of the air mass.
    turbulence : "none" or "milspec" (MIL-F-8785C Dryden, JSBSim turb-type 3).
    turbulence_severity : MIL-F-8785C probability-of-exceedance index 1..7 (3 light, 4 moderate, 6 severe);
        JSBSim reads it above 1000 ft above sea level (see ``MILSPEC_LOW_ALT_FT``). 0 (JSBSim: off) is refused
        with "milspec"; use "none".
    turbulence_wind_20ft_mps : wind speed at 20 ft that sets the MIL-spec intensity below 1000 ft above sea
        level [m/s]; None (default) derives it from the severity (:func:`milspec_wind_20ft_mps`: 15/30/45 kt
        for light/moderate/severe), so the severity acts at every altitude.
    g_mps2 : gravity used by the autopilot and the achieved-acceleration estimate.
    aircraft_dirs : extra directories searched (first) for ``<name>/<name>.xml`` and ``<name>/autopilot.toml``.
    autopilot_hz : inner-loop rate [Hz] (pitch, roll and yaw loops: attitude and rate); must divide physics_hz.
    outer_hz : outer-loop rate [Hz] (gain schedule, bank and load-factor demands, speed channel); autopilot_hz
        must be a whole multiple of it; None: :func:`sim.models.defaults.default_outer_hz` (30 Hz at 120 Hz).
    autopilot : where the autopilot's loops run: "system" (generated from the configuration as a JSBSim system,
        :mod:`sim.models.jsbsim.autopilot_system`, evaluated in C++ inside each FDM; Python writes only the
        specific-force command once per guidance step) or "python" (:class:`guidance.autopilot.FleetAutopilot`,
        the reference, called from the physics loop).
    terrain_height_m : terrain height [m above y = 0] at paper-frame (x, z) arrays, e.g. ``TerrainMap.height_m``;
        fed to JSBSim (``position/terrain-elevation-asl-ft`` = origin.alt_m + h under each aircraft) at reset and
        at the start of every guidance step, so altitude above ground and ground contact are real. None: the
        ground is the y = 0 plane.
    """

    name = "jsbsim"

    def __init__(
        self,
        n_uav: int,
        *,
        aircraft: str = JSBSIM_AIRCRAFT,
        physics_hz: float = JSBSIM_PHYSICS_HZ,
        origin: GeoOrigin,
        wind_ned_mps: Sequence[float] = (0.0, 0.0, 0.0),
        turbulence: str = "none",
        turbulence_severity: int = 3,
        turbulence_wind_20ft_mps: float | None = None,
        g_mps2: float = G_MPS2,
        aircraft_dirs: Sequence[str | Path] | None = None,
        autopilot_hz: float = AUTOPILOT_HZ,
        terrain_height_m: Callable[[FloatArray, FloatArray], FloatArray] | None = None,
        autopilot: str = JSBSIM_AUTOPILOT,
        outer_hz: float | None = None,
    ) -> None:
        if n_uav < 1:
            raise ValueError(f"JsbsimFleetModel n_uav={n_uav} must be >= 1")
        if not 10.0 <= physics_hz <= 2000.0:
            raise ValueError(f"jsbsim physics_hz={physics_hz} must lie in [10, 2000] Hz; 120 is the default")
        if turbulence not in TURBULENCE_KINDS:
            raise ValueError(f"jsbsim turbulence={turbulence!r} must be one of {', '.join(TURBULENCE_KINDS)}")
        if not 0 <= int(turbulence_severity) <= 7:
            raise ValueError(f"jsbsim turbulence_severity={turbulence_severity} must be an integer 0..7 "
                             "(0 off, 3 light, 4 moderate, 6 severe)")
        if turbulence == "milspec" and int(turbulence_severity) == 0:
            raise ValueError("jsbsim turbulence_severity=0 turns JSBSim's MIL-spec turbulence off at every "
                             "altitude; use turbulence = 'none', or a severity 1..7 (3 light, 4 moderate, 6 severe)")
        if turbulence_wind_20ft_mps is None:
            turbulence_wind_20ft_mps = (milspec_wind_20ft_mps(int(turbulence_severity))
                                        if turbulence == "milspec" else 0.0)
        if not 0.0 <= turbulence_wind_20ft_mps <= 50.0:
            raise ValueError(f"jsbsim turbulence_wind_20ft_mps={turbulence_wind_20ft_mps} must lie in [0, 50] m/s")
        wind = np.asarray(wind_ned_mps, dtype=float)
        if wind.shape != (3,) or not np.all(np.isfinite(wind)):
            raise ValueError(f"jsbsim wind_ned_mps={wind_ned_mps!r} must be three finite numbers (north, east, down)")
        every = whole_ratio(physics_hz, autopilot_hz)
        if not every:
            raise ValueError(f"jsbsim autopilot_hz={autopilot_hz} must divide physics_hz={physics_hz} "
                             "(physics_hz / autopilot_hz a whole number >= 1), e.g. 30, 40 or 60 with 120")
        n_inner = whole_ratio(autopilot_hz, default_outer_hz(autopilot_hz) if outer_hz is None else outer_hz)
        if not n_inner:
            raise ValueError(f"jsbsim outer_hz={outer_hz} must divide autopilot_hz={autopilot_hz} "
                             "(autopilot_hz / outer_hz a whole number >= 1), e.g. 30 or 40 with 120")
        if autopilot not in JSBSIM_AUTOPILOT_KINDS:
            raise ValueError(f"jsbsim autopilot={autopilot!r} must be one of {', '.join(JSBSIM_AUTOPILOT_KINDS)} "
                             "('system': the loops in JSBSim, 'python': the reference)")
        self._n = n_uav
        self.aircraft = aircraft
        self.autopilot_kind = autopilot
        self._system = autopilot == "system"
        self.physics_hz = float(physics_hz)
        self.origin = origin
        self.wind_ned_mps = wind
        self.turbulence = turbulence
        self.turbulence_severity = int(turbulence_severity)
        self.turbulence_wind_20ft_mps = float(turbulence_wind_20ft_mps)
        self.g_mps2 = g_mps2
        self.autopilot_hz = float(autopilot_hz)
        self.autopilot_every = every
        #: physics ticks per outer update (a multiple of autopilot_every) and the outer rate [Hz]
        self.outer_every = every * n_inner
        self.outer_hz = self.physics_hz / self.outer_every
        xml_dir, config_path = resolve_aircraft(aircraft, aircraft_dirs)
        self.params: AutopilotParams = load_autopilot_params(config_path)
        self.autopilot = FleetAutopilot(self.params, n_uav, g_mps2)
        system_path = None
        if self._system:
            #: the generated system's text (aps.system_xml), loaded into every FDM
            self.system_xml = aps.system_xml(self.params, g_mps2, dt_s=self.autopilot_every / self.physics_hz,
                                             execrate=self.autopilot_every, outer_execrate=self.outer_every,
                                             clock=False)
            system_path = write_system_file(self.system_xml)
        self._fdms = [load_fdm(aircraft, xml_dir, self.physics_hz, system_path) for _ in range(n_uav)]
        pms = [f.get_property_manager() for f in self._fdms]
        if self._system:
            # the system's inputs and state (written at reset), its command inputs (every guidance step) and the
            # controls it wrote (read back for the telemetry)
            self._set_enable = [self._node(pm, aps.ENABLE).set_double_value for pm in pms]
            # the flags that run the outer and (below the physics rate) the inner channel on the ticks due
            self._set_outer_due = [self._node(pm, aps.OUTER_DUE).set_double_value for pm in pms]
            self._set_inner_due = ([self._node(pm, aps.INNER_DUE).set_double_value for pm in pms]
                                   if self.autopilot_every > 1 else [])
            self._set_seed = [tuple(self._node(pm, n).set_double_value for n in (*aps.BASE_PROPS, *aps.STATE_PROPS))
                              for pm in pms]
            self._get_state = [tuple(self._node(pm, n).get_double_value for n in aps.STATE_PROPS) for pm in pms]
            self._set_cmd = [tuple(self._node(pm, n).set_double_value for n in (aps.AX_CMD, aps.AY_CMD, aps.AZ_CMD))
                             for pm in pms]
            self._get_ctrl = [tuple(self._node(pm, n).get_double_value for n in jp.CONTROL_PROPS) for pm in pms]
        # per aircraft: bound getters of the fast reads (_FAST_READS order) and the position reads
        # (jp.SLOW_READS), bound setters of the controls (jp.CONTROL_PROPS); cached nodes, no name lookups
        self._get_fast = [tuple(self._node(pm, name).get_double_value for name, _ in _FAST_READS) for pm in pms]
        self._get_slow = [tuple(self._node(pm, name).get_double_value for name, _ in jp.SLOW_READS) for pm in pms]
        self._set_ctrl = [tuple(self._node(pm, name).set_double_value for name in jp.CONTROL_PROPS) for pm in pms]
        self._runs = [f.run for f in self._fdms]
        if self._system:  # the compiled end-of-step readout's getters per aircraft, rk.R_* order then the controls
            self._get_end = [(gf[0], gf[8], gf[1], gf[7], gf[9], gf[10], gf[11], *gs, *gc)
                             for gf, gs, gc in zip(self._get_fast, self._get_slow, self._get_ctrl, strict=True)]
            assert all(len(g) == rk.N_READ for g in self._get_end)
        self.terrain_height_m = terrain_height_m
        self._set_terrain = [self._node(pm, jp.TERRAIN_ELEVATION_ASL_FT).set_double_value for pm in pms]
        #: paper-frame (x, z) of every aircraft at the end of the last step (where the ground is looked up)
        self._xz: tuple[FloatArray, FloatArray] = (np.zeros(n_uav), np.zeros(n_uav))
        #: last fast read per aircraft, _FAST_LAYOUT order (the autopilot's N_MEAS rows first)
        self._rows: list[list[float]] = [[0.0] * len(_FAST_LAYOUT) for _ in range(n_uav)]
        #: last controls written per aircraft (jp.CONTROL_PROPS order)
        self._ctrl_rows: list[tuple[float, float, float, float, float]] = [(0.0,) * 5 for _ in range(n_uav)]
        #: last (theta, psi) per aircraft (the start of the next step's mid-step frame) and height above y = 0
        self._att: list[tuple[float, float]] = [(0.0, 0.0)] * n_uav
        self._h_agl_m = [0.0] * n_uav
        self._telemetry: Telemetry | None = None
        self._ready = False
        self._tick = 0
        #: _schedule's runs per (tick within the outer period, ticks per step)
        self._schedules: dict[tuple[int, int], list[tuple[int, int, int]]] = {}
        # affine coefficients of frames.ned_from_geodetic: north = n0 + kn * lat, east = e0 + ke * lon
        base = ned_from_geodetic(0.0, 0.0, origin.alt_m, origin)
        unit = ned_from_geodetic(1.0, 1.0, origin.alt_m, origin)
        self._geo_affine = (float(base[0]), float(unit[0] - base[0]), float(base[1]), float(unit[1] - base[1]))
        # the compiled readout's constants (rk.K_* order) and its per-aircraft state: ground velocity NED and
        # (theta, psi) at the start of the next step, height above ground
        (_, f_lat), (_, f_lon), (_, f_hsl), (_, f_hagl) = jp.SLOW_READS
        self._end_k = np.array([*self._geo_affine, origin.alt_m, f_lat, f_lon, f_hsl, f_hagl, g_mps2, _SPEED_FT,
                                self.params.alpha_fault_rad, self.params.speed_fault_mps, GROUND_CONTACT_M],
                               dtype=float)
        assert len(self._end_k) == rk.N_CONST
        self._v0_a = np.zeros((n_uav, 3))
        self._att_a = np.zeros((n_uav, 2))
        self._hagl_a = np.zeros(n_uav)
        if self._system:  # load the compiled readout now (numba's cache, or a compile): not in a paced loop's step
            rk.readout(np.zeros(rk.N_READ * n_uav), self._v0_a, self._att_a, self._end_k, 1.0, self._hagl_a)

    @staticmethod
    def _node(pm: jsbsim.FGPropertyManager, name: str) -> jsbsim.FGPropertyNode:
        node = pm.get_node(name, False)
        if node is None:
            raise ModelLoadError(f"JSBSim model lacks property {name!r}; the aircraft must provide it "
                                 "(see aircraft/README.md, 'adding an aircraft')")
        return node

    @property
    def n_uav(self) -> int:
        """Number of aircraft."""
        return self._n

    # ---- reset / trim ---------------------------------------------------------------------------------
    def reset(self, x0: FloatArray, u0_mps2: FloatArray, *, rng: np.random.Generator) -> FloatArray:
        """Place and trim every aircraft at x0 (n_uav, 6) (wings level, constant speed); return the real state.

        u0 is accepted for the protocol; the aircraft is trimmed in steady straight flight at x0's speed and
        flight-path angle, which is what u0 = (g sin(theta), g cos(theta), 0) describes. Turbulence seeds are
        drawn from ``rng`` (one per aircraft), so the same seed gives identical runs.
        Raises :class:`TrimError` naming the UAV, speed, altitude and likely cause when a trim fails.
        """
        x0 = np.asarray(x0, dtype=float)
        if x0.shape != (self._n, 6) or not np.all(np.isfinite(x0)):
            raise ValueError(f"jsbsim reset x0 shape {x0.shape} must be ({self._n}, 6) and finite")
        seeds = rng.integers(1, 2**31 - 1, size=self._n)
        self._tick = 0  # a fault found at reset is dated t = 0 (_when)
        p_ned = ned_from_paper(x0[:, :3])
        lat, lon, alt = geodetic_from_ned(p_ned, self.origin)
        ground = self._ground_asl_ft(x0[:, 0], x0[:, 2])
        trims = np.zeros((len(jp.TRIM_READS), self._n))
        wn, we, wd = (jp.fps_from_mps(float(w)) for w in self.wind_ned_mps)
        if self._system:  # JSBSim's trim must not see the autopilot
            for off in self._set_enable:
                off(0.0)
            for due in (*self._set_outer_due, *self._set_inner_due):
                due(0.0)
        for i, fdm in enumerate(self._fdms):
            v_g, gamma, psi = float(x0[i, V]), float(x0[i, THETA]), float(x0[i, PSI])
            chi = -psi
            v_ground_ned = v_g * np.array([math.cos(gamma) * math.cos(chi), math.cos(gamma) * math.sin(chi),
                                           -math.sin(gamma)])
            v_air_ned = v_ground_ned - self.wind_ned_mps
            v_air = float(np.linalg.norm(v_air_ned))
            if v_air < 1.0:
                raise TrimError(f"UAV {i}: airspeed {v_air:.1f} m/s at ground speed {v_g:.1f} m/s in the wind "
                                f"{self.wind_ned_mps.tolist()} m/s cannot fly; raise the initial speed")
            heading_air = math.atan2(v_air_ned[1], v_air_ned[0])
            gamma_air = math.asin(max(-1.0, min(1.0, -v_air_ned[2] / v_air)))
            fdm[jp.IC_LAT_GEOD_DEG] = float(lat[i])
            fdm[jp.IC_LON_GC_DEG] = float(lon[i])
            fdm[jp.IC_TERRAIN_ELEVATION_FT] = ground[i]
            fdm[jp.IC_H_SL_FT] = jp.ft_from_m(float(alt[i]))
            fdm[jp.IC_PHI_DEG] = 0.0
            # heading along the air-relative velocity (no sideslip), then the ground velocity, then the wind
            # (JSBSim keeps the ground velocity when the wind is set after it)
            fdm[jp.IC_PSI_TRUE_DEG] = jp.deg_from_rad(heading_air) % 360.0
            fdm[jp.IC_VN_FPS] = jp.fps_from_mps(float(v_ground_ned[0]))
            fdm[jp.IC_VE_FPS] = jp.fps_from_mps(float(v_ground_ned[1]))
            fdm[jp.IC_VD_FPS] = jp.fps_from_mps(float(v_ground_ned[2]))
            fdm[jp.IC_VW_MAG_FPS] = math.hypot(wn, we)
            fdm[jp.IC_VW_DIR_DEG] = math.degrees(math.atan2(we, wn)) % 360.0
            fdm[jp.IC_VW_DOWN_FPS] = wd
            fdm[jp.TURB_TYPE] = jp.TURB_TYPE_NONE
            for name in jp.CONTROL_PROPS:
                fdm[name] = 0.0
            fdm[jp.PITCH_TRIM_CMD] = 0.0
            fdm.run_ic()
            start_engines(fdm)
            self._trim(i, fdm, v_air, float(alt[i]), gamma_air)
            for k, name in enumerate(jp.TRIM_READS):
                trims[k, i] = fdm[name]
            fdm[jp.RANDOM_SEED_ATMOSPHERE] = int(seeds[i])
            if self.turbulence == "milspec":
                fdm[jp.TURB_TYPE] = jp.TURB_TYPE_MILSPEC
                fdm[jp.TURB_MILSPEC_SEVERITY] = self.turbulence_severity
                fdm[jp.TURB_MILSPEC_W20_FPS] = jp.fps_from_mps(self.turbulence_wind_20ft_mps)
        self._read_fast()
        x = self._read_state()
        self._xz = (x[:, 0].copy(), x[:, 2].copy())
        self._v0_a[:] = [(row[F_VN], row[F_VE], row[F_VD]) for row in self._rows]
        self._att_a[:] = self._att
        f = self._fast
        ff = TrimFeedforward(
            elevator=trims[0].copy(), aileron=trims[1].copy(), rudder=trims[2].copy(), throttle=trims[3].copy(),
            a_x_mps2=self.g_mps2 * np.sin(x[:, THETA]),
        )
        #: trimmed controls (n_uav,) per channel, plus the pitch trim JSBSim keeps; for reports and tests
        self.trim_controls = {k: trims[j].copy() for j, k in
                              enumerate(("elevator", "aileron", "rudder", "throttle", "pitch_trim"))}
        self.trim_alpha_rad = f[F_ALPHA].copy()
        self.autopilot.reset(ff, x[:, V], f[F_VT].copy())
        self._ctrl_rows = [(c[0], c[1], c[2], c[3], 0.0) for c in trims[:4].T.tolist()]
        if self._system:  # the system starts where the reference would: same constants, same state
            seed = self.autopilot.loop_seed()
            for setters, base, state, on in zip(self._set_seed, seed.base, seed.state, self._set_enable, strict=True):
                for put, value in zip(setters, (*base, *state), strict=True):
                    put(value)
                on(1.0)
        # the telemetry of the trimmed start (sample 0): steady straight flight, whose specific force is
        # (g sin(theta), g cos(theta), 0) in the trajectory frame, the attitude read and the trimmed controls
        th = x[:, THETA]
        self._telemetry = Telemetry(
            accel_achieved_mps2=np.stack([self.g_mps2 * np.sin(th), self.g_mps2 * np.cos(th), np.zeros(self._n)], 1),
            phi_rad=f[F_PHI].copy(), alpha_rad=f[F_ALPHA].copy(), beta_rad=f[F_BETA].copy(),
            elevator_norm=trims[0].copy(), aileron_norm=trims[1].copy(), rudder_norm=trims[2].copy(),
            throttle_norm=trims[3].copy(), speedbrake_norm=np.zeros(self._n),
        )
        self._tick = 0
        self._ready = True
        return x.copy()

    def _ground_asl_ft(self, x_m: FloatArray, z_m: FloatArray) -> list[float]:
        """Ground elevation [ft above sea level] under paper-frame positions (the y = 0 plane without a terrain)."""
        alt0 = self.origin.alt_m
        if self.terrain_height_m is None:
            return [jp.ft_from_m(alt0)] * len(x_m)
        k = jp.ft_from_m(1.0)  # Python floats: the numpy expression's values, without its two array operations
        return [(h + alt0) * k for h in np.asarray(self.terrain_height_m(x_m, z_m), dtype=float).tolist()]

    def _trim(self, i: int, fdm: jsbsim.FGFDMExec, v_air: float, alt_m: float, gamma_rad: float) -> None:
        where = (f"UAV {i} ({self.aircraft}) at airspeed {v_air:.1f} m/s, altitude {alt_m:.0f} m MSL, "
                 f"flight-path angle {math.degrees(gamma_rad):.1f} deg")
        trim_level(fdm, self.params, where, v_air, gamma_rad)

    # ---- stepping -------------------------------------------------------------------------------------
    # Per-aircraft Python floats throughout: at fleet sizes of a few to a few tens a numpy call costs ~1 us
    # whatever its size, more than the arithmetic; property reads and writes are bound-method calls (~40 ns).
    def _read_fast(self) -> None:
        """Read the per-autopilot-period properties of every aircraft into ``self._rows``; stall/NaN check."""
        a_max, v_fault = self.params.alpha_fault_rad, self.params.speed_fault_mps
        ok = True
        sqrt, asin = math.sqrt, math.asin
        rows = self._rows
        for i, (g_vt, g_phi, g_th, g_p, g_q, g_r, g_nz, g_beta, g_alpha, g_vn, g_ve, g_vd) in enumerate(
                self._get_fast):
            vt = g_vt() * _SPEED_FT
            alpha = g_alpha()
            vn = g_vn() * _SPEED_FT
            ve = g_ve() * _SPEED_FT
            vd = g_vd() * _SPEED_FT
            vg = sqrt(vn * vn + ve * ve + vd * vd)
            sg = -vd / (vg if vg > 1e-6 else 1e-6)
            rows[i] = [vt, vg, asin(-1.0 if sg < -1.0 else (1.0 if sg > 1.0 else sg)), g_phi(), g_th(), g_p(),
                       g_q(), g_r(), g_nz(), g_beta(), alpha, vn, ve, vd]
            if not (-a_max < alpha < a_max and vt > v_fault):  # NaN fails too
                ok = False
        if not ok:
            self._check(self._fast)

    @property
    def _fast(self) -> FloatArray:
        """The last fast read as an array (len(_FAST_LAYOUT), n_uav) (diagnostics, reset, tests)."""
        return np.array(self._rows).T

    def _read_state(self) -> FloatArray:
        """Paper-frame state (n_uav, 6) from the last fast read plus the position reads."""
        # frames.ned_from_geodetic is affine in (lat, lon, alt): its coefficients, taken from it once in
        # __init__, give the paper position without re-deriving the radii every step (test_jsbsim_model checks)
        n0, kn, e0, ke = self._geo_affine
        alt0 = self.origin.alt_m
        (_, f_lat), (_, f_lon), (_, f_hsl), (_, f_hagl) = jp.SLOW_READS
        x_rows = []
        h_agl = self._h_agl_m
        atan2 = math.atan2
        for i, (row, (g_lat, g_lon, g_hsl, g_hagl)) in enumerate(zip(self._rows, self._get_slow, strict=True)):
            x_rows.append((n0 + kn * (g_lat() * f_lat), g_hsl() * f_hsl - alt0, e0 + ke * (g_lon() * f_lon),
                           row[1], row[2], -atan2(row[F_VE], row[F_VN])))
            h_agl[i] = g_hagl() * f_hagl
        self._att = [(r[4], r[5]) for r in x_rows]
        return np.array(x_rows)

    def _read_end(self, v0: list[tuple[float, float, float]], x0: list[tuple[float, float]],
                  inv_t: float) -> tuple[FloatArray, FloatArray]:
        """End of a guidance step: :meth:`_read_fast` + :meth:`_read_state` fused, plus the telemetry rows.

        v0 / x0 : per aircraft the ground velocity NED and (theta, psi) at the start of the step; inv_t : 1 / step.
        Returns the state (n_uav, 6) and (n_uav, 11) telemetry columns: achieved specific force (3), phi, alpha,
        beta, then the controls last written (jp.CONTROL_PROPS order).

        The achieved specific force is the mean over the step in the trajectory frame at mid-step (same
        convention as the commands): rows of frames.trajectory_rotation (R1) written out, x (c_th c_ps, s_th,
        -c_th s_ps), y (-s_th c_ps, c_th, s_th s_ps), z (s_ps, 0, c_ps), applied to (north, up, east) NED
        acceleration minus gravity; test_jsbsim_model checks it against trajectory_rotation.
        """
        a_max, v_fault = self.params.alpha_fault_rad, self.params.speed_fault_mps
        n0, kn, e0, ke = self._geo_affine
        alt0 = self.origin.alt_m
        (_, f_lat), (_, f_lon), (_, f_hsl), (_, f_hagl) = jp.SLOW_READS
        g = self.g_mps2
        ok = True
        sqrt, asin, atan2, cos, sin = math.sqrt, math.asin, math.atan2, math.cos, math.sin
        pi, two_pi = math.pi, 2.0 * math.pi
        rows, h_agl = self._rows, self._h_agl_m
        out = []
        # all of the autopilot's row only if the next guidance step starts with a Python autopilot update
        full = not self._system and self._tick % self.autopilot_every == 0
        for i, ((g_vt, g_phi, g_th, g_p, g_q, g_r, g_nz, g_beta, g_alpha, g_vn, g_ve, g_vd),
                (g_lat, g_lon, g_hsl, g_hagl), (vn0, ve0, vd0), (th0, ps0), c) in enumerate(
                zip(self._get_fast, self._get_slow, v0, x0, self._ctrl_rows, strict=True)):
            vt = g_vt() * _SPEED_FT
            alpha = g_alpha()
            phi = g_phi()
            beta = g_beta()
            vn = g_vn() * _SPEED_FT
            ve = g_ve() * _SPEED_FT
            vd = g_vd() * _SPEED_FT
            vg = sqrt(vn * vn + ve * ve + vd * vd)
            sg = -vd / (vg if vg > 1e-6 else 1e-6)
            gamma = asin(-1.0 if sg < -1.0 else (1.0 if sg > 1.0 else sg))
            psi = -atan2(ve, vn)
            if full:
                rows[i] = [vt, vg, gamma, phi, g_th(), g_p(), g_q(), g_r(), g_nz(), beta, alpha, vn, ve, vd]
            else:  # the next autopilot update reads its own row first; keep what the state needs
                row = rows[i]
                row[0], row[1], row[2], row[3], row[9], row[10], row[11], row[12], row[13] = (
                    vt, vg, gamma, phi, beta, alpha, vn, ve, vd)
            h_agl[i] = g_hagl() * f_hagl
            if not (-a_max < alpha < a_max and vt > v_fault):  # NaN fails too
                ok = False
            # achieved specific force (see docstring); paper y is up: specific force = acceleration - gravity
            a_n = (vn - vn0) * inv_t
            a_e = (ve - ve0) * inv_t
            f_up = g - (vd - vd0) * inv_t
            th = 0.5 * (th0 + gamma)
            ps = ps0 + 0.5 * ((psi - ps0 + pi) % two_pi - pi)
            ct, st, cp, sp = cos(th), sin(th), cos(ps), sin(ps)
            h = a_n * cp - a_e * sp  # horizontal component along the heading
            out.append((n0 + kn * (g_lat() * f_lat), g_hsl() * f_hsl - alt0, e0 + ke * (g_lon() * f_lon),
                        vg, gamma, psi, ct * h + st * f_up, ct * f_up - st * h, sp * a_n + cp * a_e,
                        phi, alpha, beta) + c)
        self._check_ground([(r[0], r[2]) for r in out])  # first: a grounded aircraft trips the stall limits too
        if not ok:
            if not full:
                self._read_fast()  # complete rows for the diagnosis (raises)
            self._check(self._fast)
        arr = np.array(out)
        self._att = [(r[4], r[5]) for r in out]
        return arr[:, :6].copy(), arr[:, 6:]

    def _readout(self, raw: list[float], inv_t: float) -> tuple[FloatArray, FloatArray]:
        """:meth:`_read_end` compiled (rk.readout, the same bits) for the "system" autopilot, on the reads that
        :meth:`_step_system` returned: the state and the telemetry columns (achieved specific force, phi, alpha,
        beta, the controls the system wrote); inv_t : 1 / step.
        """
        arr, ok, ground = rk.readout(np.array(raw), self._v0_a, self._att_a, self._end_k, inv_t, self._hagl_a)
        if ground >= 0 or not ok:
            self._h_agl_m = self._hagl_a.tolist()
            self._check_ground(arr[:, [0, 2]].tolist())  # first: a grounded aircraft trips the stall limits too
            self._read_fast()  # complete rows for the diagnosis (raises)
            self._check(self._fast)
        return arr[:, :6].copy(), arr[:, 6:]

    def _when(self, i: int, x_m: float | None = None, z_m: float | None = None) -> str:
        """'at t=..., x=... m, z=... m' of a fault found at the end of this step (after the last recorded state)."""
        where = "" if x_m is None or z_m is None else f", x={x_m:.0f} m, z={z_m:.0f} m"
        return f"at t={self._tick / self.physics_hz:.2f} s{where}"

    def _check_ground(self, xz_m: Sequence[tuple[float, float]] | None = None) -> None:
        """Raise GROUND_CONTACT for an aircraft under GROUND_CONTACT_M above the ground fed to JSBSim (h_agl of the
        last read; xz_m: the aircraft's paper-frame (x, z) then, for the message).
        """
        h_agl = self._h_agl_m
        if min(h_agl) < GROUND_CONTACT_M:
            i = next(j for j, h in enumerate(h_agl) if h < GROUND_CONTACT_M)
            where = "the y = 0 plane" if self.terrain_height_m is None else "the terrain"
            at = self._when(i, *xz_m[i]) if xz_m is not None else self._when(i)
            raise VehicleFault(Outcome.GROUND_CONTACT, i,
                               f"UAV {i} touched the ground {at} (height {h_agl[i]:.2f} m above {where}, under the "
                               f"{GROUND_CONTACT_M:g} m contact limit)")

    def _check(self, f: FloatArray) -> None:
        p = self.params
        if np.abs(f[F_ALPHA]).max() < p.alpha_fault_rad and f[F_VT].min() > p.speed_fault_mps:
            return  # fast path; NaN fails both comparisons and falls through
        bad = ~np.isfinite(f).all(axis=0)
        if bad.any():
            i = int(np.argmax(bad))
            raise VehicleFault(Outcome.DIVERGED, i, f"UAV {i}: JSBSim state became non-finite {self._when(i)}")
        stalled = (np.abs(f[F_ALPHA]) > p.alpha_fault_rad) | (f[F_VT] < p.speed_fault_mps)
        if stalled.any():
            i = int(np.argmax(stalled))
            alpha_deg, lim_deg, vt = math.degrees(f[F_ALPHA, i]), math.degrees(p.alpha_fault_rad), f[F_VT, i]
            if abs(f[F_ALPHA, i]) > p.alpha_fault_rad:  # say which limit it broke, the other value beside it
                why = f"alpha {alpha_deg:.1f} deg beyond +-{lim_deg:.0f} deg (airspeed {vt:.1f} m/s)"
            else:
                why = (f"airspeed {vt:.1f} m/s below {p.speed_fault_mps:.0f} m/s (alpha {alpha_deg:.1f} deg, "
                       f"limit +-{lim_deg:.0f} deg)")
            raise VehicleFault(Outcome.STALL, i, f"UAV {i} stalled {self._when(i)}: {why}")

    def step(self, u_cmd_mps2: FloatArray, dt_s: float) -> FloatArray:
        """Hold u_cmd (n_uav, 3) for dt_s [s] (an integer number of physics steps); return the state (n_uav, 6).

        Raises ValueError for a dt_s that is not a multiple of 1/physics_hz, and :class:`sim.state.VehicleFault`
        on a non-finite state (DIVERGED), a stall (alpha or airspeed beyond the configured limits) or
        ground contact (GROUND_CONTACT).
        """
        if not self._ready:
            raise RuntimeError("JsbsimFleetModel.step called before reset")
        n_sub_f = dt_s * self.physics_hz
        n_sub = round(n_sub_f)
        if n_sub < 1 or abs(n_sub_f - n_sub) > 1e-6 * max(1.0, n_sub_f):
            raise ValueError(f"guidance step dt_s={dt_s} s must be an integer multiple of the JSBSim physics step "
                             f"1/physics_hz = 1/{self.physics_hz:g} s; change dt_s or physics_hz")
        u = np.asarray(u_cmd_mps2, dtype=float)
        u_rows = u.tolist()
        if u.shape != (self._n, 3) or not all(map(math.isfinite, chain.from_iterable(u_rows))):
            raise ValueError(f"jsbsim step u_cmd shape {u.shape} must be ({self._n}, 3) and finite")
        tick0 = self._tick  # the autopilot keeps its own phase across guidance steps
        if self.terrain_height_m is not None:  # one write per aircraft per guidance step: the ground under it
            for s_g, g_ft in zip(self._set_terrain, self._ground_asl_ft(*self._xz), strict=True):
                s_g(g_ft)
        if self._system:
            raw = self._step_system(u_rows, n_sub, tick0)
            self._tick = tick0 + n_sub
            x, t = self._readout(raw, self.physics_hz / n_sub)
        else:
            v0 = [(row[F_VN], row[F_VE], row[F_VD]) for row in self._rows]
            x0 = self._att
            self._step_python(u_rows, n_sub, tick0)
            self._tick = tick0 + n_sub
            x, t = self._read_end(v0, x0, self.physics_hz / n_sub)
        self._xz = (x[:, 0].copy(), x[:, 2].copy())
        # the telemetry fields are views of the columns of one fresh array
        self._telemetry = Telemetry(
            accel_achieved_mps2=t[:, 0:3], phi_rad=t[:, 3], alpha_rad=t[:, 4], beta_rad=t[:, 5],
            elevator_norm=t[:, 6], aileron_norm=t[:, 7], rudder_norm=t[:, 8], throttle_norm=t[:, 9],
            speedbrake_norm=t[:, 10],
        )
        return x

    def _schedule(self, tick0: int, n_sub: int) -> list[tuple[int, int, int]]:
        """The ticks of a guidance step as runs of (outer due, inner due, ticks): outer updates every outer_every
        ticks, inner ones every autopilot_every, counted from the reset (an outer tick is an inner tick too).
        """
        runs: list[tuple[int, int, int]] = []
        for k in range(n_sub):
            t = tick0 + k
            flags = (int(t % self.outer_every == 0), int(t % self.autopilot_every == 0))
            if runs and runs[-1][:2] == flags:
                runs[-1] = (*flags, runs[-1][2] + 1)
            else:
                runs.append((*flags, 1))
        return runs

    def _step_python(self, u_rows: list[list[float]], n_sub: int, tick0: int) -> None:
        """n_sub physics ticks with the Python autopilot: outer_rows every outer_every ticks, inner_rows (read,
        compute, write) every autopilot_every.
        """
        dt_in = self.autopilot_every / self.physics_hz
        dt_out = self.outer_every / self.physics_hz
        runs, every, outer_every, setters = self._runs, self.autopilot_every, self.outer_every, self._set_ctrl
        ap = self.autopilot
        for k in range(n_sub):
            t = tick0 + k
            if t % every == 0:
                if k:  # at k = 0 the read that ended the previous step is current
                    self._tick = t  # a fault found in this read is dated here (_when)
                    self._read_fast()
                if t % outer_every == 0:
                    ap.outer_rows(u_rows, self._rows, dt_out)
                ctrl = self._ctrl_rows = ap.inner_rows(self._rows, dt_in)
                for (s_e, s_a, s_r, s_t, s_b), (c_e, c_a, c_r, c_t, c_b) in zip(setters, ctrl, strict=True):
                    s_e(c_e)
                    s_a(c_a)
                    s_r(c_r)
                    s_t(c_t)
                    s_b(c_b)
            for run in runs:
                run()

    def _step_system(self, u_rows: list[list[float]], n_sub: int, tick0: int) -> list[float]:
        """n_sub physics ticks with the autopilot inside JSBSim: write the command, run with the due flags set on
        the ticks an update is due; return the end-of-step reads (rk.N_READ per aircraft, for :meth:`_readout`),
        each aircraft's read right after its ticks, while its property tree is in the cache.
        """
        raw: list[float] = []
        put = raw.extend
        key = (tick0 % self.outer_every, n_sub)
        sched = self._schedules.get(key)
        if sched is None:  # the pattern repeats every outer period: computed once per phase and step length
            sched = self._schedules[key] = self._schedule(tick0, n_sub)
        inner_flags = bool(self._set_inner_due)
        for i, ((s_x, s_y, s_z), (a_x, a_y, a_z), run, gets) in enumerate(zip(self._set_cmd, u_rows, self._runs,
                                                                                self._get_end, strict=True)):
            s_x(a_x)
            s_y(a_y)
            s_z(a_z)
            s_out = self._set_outer_due[i]
            s_in = self._set_inner_due[i] if inner_flags else None
            for o, n, count in sched:  # a flag set for a run of ticks is read by JSBSim in each of them
                if o:
                    s_out(1.0)
                if n and s_in is not None:
                    s_in(1.0)
                for _ in range(count):
                    run()
                if o:
                    s_out(0.0)
                if n and s_in is not None:
                    s_in(0.0)
            put([get() for get in gets])
        return raw

    def telemetry(self) -> Telemetry | None:
        """Achieved accelerations (trajectory frame), phi, alpha, beta, surface and throttle commands over the
        last step (after reset: the trimmed start's).
        """
        return self._telemetry

    @property
    def speed_ref_mps(self) -> FloatArray:
        """The autopilot's current speed references (n_uav,) [m/s]."""
        if self._system:
            return np.array([g[3]() for g in self._get_state])
        return self.autopilot.speed_ref_mps

    @property
    def loop_state(self) -> FloatArray:
        """The autopilot loop's state (n_uav, 7), :class:`guidance.autopilot.LoopSeed` ``state`` order (tests)."""
        if self._system:
            return np.array([[g() for g in gs] for gs in self._get_state])
        return np.array(self.autopilot.loop_seed().state)

    def close(self) -> None:
        """Drop the JSBSim instances."""
        self._get_fast = []
        self._get_slow = []
        self._set_ctrl = []
        self._runs = []
        self._fdms = []
        self._ready = False

