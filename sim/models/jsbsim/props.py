"""JSBSim property names and their unit conversions: the only file that knows JSBSim's ft/kts/deg names.

:mod:`sim.models.jsbsim` reads and writes JSBSim exclusively through the names and factors defined here, so a
property typo (JSBSim silently creates unknown properties on write) or a unit slip has exactly one place to live.
Each read channel is a ``(property, factor)`` pair: SI value = JSBSim value * factor.
"""

from __future__ import annotations

import math

from sim.frames import FT_TO_M, M_TO_FT

LBF_TO_N = 4.4482216152605
DEG_TO_RAD = math.pi / 180.0

# ---- initial conditions (written before run_ic) ------------------------------------------------------------
IC_LAT_GEOD_DEG = "ic/lat-geod-deg"
IC_LON_GC_DEG = "ic/long-gc-deg"
IC_H_SL_FT = "ic/h-sl-ft"
IC_TERRAIN_ELEVATION_FT = "ic/terrain-elevation-ft"
#: ground height under the aircraft (FGPropagate), written every guidance step from the scenario terrain
TERRAIN_ELEVATION_ASL_FT = "position/terrain-elevation-asl-ft"
IC_VT_FPS = "ic/vt-fps"
IC_VG_FPS = "ic/vg-fps"
IC_GAMMA_DEG = "ic/gamma-deg"
IC_PSI_TRUE_DEG = "ic/psi-true-deg"
IC_PHI_DEG = "ic/phi-deg"
IC_TARGET_NLF = "ic/targetNlf"
IC_VN_FPS = "ic/vn-fps"  # ground velocity, NED
IC_VE_FPS = "ic/ve-fps"
IC_VD_FPS = "ic/vd-fps"
# Steady wind at the IC (kept through the trim): horizontal magnitude and the direction it blows TOWARD
# (measured: dir = atan2(east, north)); ic/vw-north-fps etc. silently do not stick in jsbsim 1.3.3, and the
# trim resets atmosphere/wind-* to the IC's wind.
IC_VW_MAG_FPS = "ic/vw-mag-fps"
IC_VW_DIR_DEG = "ic/vw-dir-deg"
IC_VW_DOWN_FPS = "ic/vw-down-fps"

# ---- simulation control ------------------------------------------------------------------------------------
DO_SIMPLE_TRIM = "simulation/do_simple_trim"
TRIM_FULL = 1
SET_RUNNING = "propulsion/set-running"
ENGINE_SET_RUNNING = "propulsion/engine[{i}]/set-running"
MIXTURE_CMD = "fcs/mixture-cmd-norm"
MAGNETO_CMD = "propulsion/magneto_cmd"
STARTER_CMD = "propulsion/starter_cmd"
#: propeller pitch control per engine: 0 = manual pitch (blade-angle set directly), 1 = governor
PROP_CONSTANT_SPEED_MODE = "propulsion/engine[{i}]/constant-speed-mode"
PROP_BLADE_ANGLE_DEG = "propulsion/engine[{i}]/blade-angle"
RANDOM_SEED_ATMOSPHERE = "atmosphere/randomseed"
RANDOM_SEED_SIMULATION = "simulation/randomseed"

# ---- wind and turbulence (written; NED, ft/s) -------------------------------------------------------------
WIND_NORTH_FPS = "atmosphere/wind-north-fps"
WIND_EAST_FPS = "atmosphere/wind-east-fps"
WIND_DOWN_FPS = "atmosphere/wind-down-fps"
TURB_TYPE = "atmosphere/turb-type"
TURB_TYPE_NONE = 0
TURB_TYPE_MILSPEC = 3  # MIL-F-8785C / MIL-HDBK-1797 Dryden
TURB_MILSPEC_W20_FPS = "atmosphere/turbulence/milspec/windspeed_at_20ft_AGL-fps"
TURB_MILSPEC_SEVERITY = "atmosphere/turbulence/milspec/severity"

# ---- controls (written each autopilot period, normalised) ------------------------------------------------
ELEVATOR_CMD = "fcs/elevator-cmd-norm"
AILERON_CMD = "fcs/aileron-cmd-norm"
RUDDER_CMD = "fcs/rudder-cmd-norm"
THROTTLE_CMD = "fcs/throttle-cmd-norm"
SPEEDBRAKE_CMD = "fcs/speedbrake-cmd-norm"  # a standard JSBSim FCS property; models without a brake ignore it
PITCH_TRIM_CMD = "fcs/pitch-trim-cmd-norm"
#: autopilot output row order (guidance.autopilot.FleetAutopilot.step) -> property
CONTROL_PROPS = (ELEVATOR_CMD, AILERON_CMD, RUDDER_CMD, THROTTLE_CMD, SPEEDBRAKE_CMD)

# ---- state reads: (property, factor to SI) ----------------------------------------------------------------
#: read every autopilot period (sim.models.jsbsim arranges them in the autopilot's measurement layout)
VT = ("velocities/vt-fps", FT_TO_M)  # true airspeed [m/s]
V_NORTH = ("velocities/v-north-fps", FT_TO_M)  # ground velocity NED [m/s]
V_EAST = ("velocities/v-east-fps", FT_TO_M)
V_DOWN = ("velocities/v-down-fps", FT_TO_M)
PHI = ("attitude/phi-rad", 1.0)
THETA = ("attitude/theta-rad", 1.0)
P = ("velocities/p-rad_sec", 1.0)
Q = ("velocities/q-rad_sec", 1.0)
R = ("velocities/r-rad_sec", 1.0)
NZ = ("accelerations/Nz", 1.0)  # normal load factor, +1 in level flight
BETA = ("aero/beta-rad", 1.0)
ALPHA = ("aero/alpha-rad", 1.0)

#: position and surfaces, read once per guidance step
LAT = ("position/lat-geod-deg", 1.0)  # degrees kept: frames.ned_from_geodetic takes degrees
LON = ("position/long-gc-deg", 1.0)
H_SL = ("position/h-sl-meters", 1.0)
H_AGL = ("position/h-agl-ft", FT_TO_M)
ELEVATOR_POS = ("fcs/elevator-pos-rad", 1.0)
AILERON_POS = ("fcs/left-aileron-pos-rad", 1.0)
RUDDER_POS = ("fcs/rudder-pos-rad", 1.0)
THROTTLE_POS = ("fcs/throttle-pos-norm", 1.0)
SLOW_READS = (LAT, LON, H_SL, H_AGL)
S_LAT, S_LON, S_HSL, S_HAGL = range(len(SLOW_READS))

#: normalised command readbacks written by the trim (feedforward capture)
TRIM_READS = (ELEVATOR_CMD, AILERON_CMD, RUDDER_CMD, THROTTLE_CMD, PITCH_TRIM_CMD)
N_CONTROLS = len(CONTROL_PROPS)


def ft_from_m(x_m: float) -> float:
    """Metres -> feet (JSBSim IC and wind properties)."""
    return x_m * M_TO_FT


def fps_from_mps(v_mps: float) -> float:
    """m/s -> ft/s."""
    return v_mps * M_TO_FT


def deg_from_rad(a_rad: float) -> float:
    """rad -> deg (JSBSim IC angles)."""
    return a_rad / DEG_TO_RAD
