"""Acceleration-command autopilot: trajectory-frame specific force -> elevator, aileron, rudder, throttle.

The layer that lets the paper's point-mass guidance fly a 6-DOF airframe. One object flies the whole fleet
(array interface over n aircraft; inside, a per-aircraft loop on Python floats, which is faster than numpy at
these sizes), no simulator import. Chain (shared docs, jsbsim-autopilot-mavlink.md section C):

1. lift-vector inversion (:func:`guidance.attitude.bank_and_load_factor`): (a_y, a_z) -> bank phi_c, clamped to
   the bank limit; load factor n_c = a_y / (g cos(phi)) at the measured bank (equal to |(a_y, a_z)|/g once the
   bank is reached; keeps the vertical-plane force right while rolling), clamped to the load-factor limits;
2. normal channel: q_c = (g/V)(n_c - cos(gamma) cos(phi)) + k_n (g/V)(n_c - Nz), elevator = trim + feedforward per g
   + PI on the pitch-rate error (plus a load-factor term);
3. lateral channel: p_c = k_phi (phi_c - phi), limited; aileron = trim + FF p_c + PI on the roll-rate error;
4. yaw: coordinated-turn yaw rate r_c = (g/V) sin(phi) cos(theta) and sideslip feedback -> rudder;
5. speed/energy: V_ref integrates the commanded dV/dt = a_x - g sin(gamma); thrust command = trim
   + K_ff (a_x - a_x_trim)/g + PI on (V_ref - V); below idle it deploys the speed brake (if configured).

Gains are scheduled with (V_sched / V_air)^k (k from the configuration); integrators use conditional integration
(frozen while the output saturates in the error's direction) plus a clamp. Every airframe-specific number (signs,
gains, limits) comes from ``aircraft/<name>/autopilot.toml`` through :func:`load_autopilot_params`.
"""

from __future__ import annotations

import bisect
import difflib
import math
import tomllib
from collections.abc import Sequence
from dataclasses import MISSING, dataclass, fields
from pathlib import Path

import numpy as np
import numpy.typing as npt

from guidance.constants import G_MPS2

FloatArray = npt.NDArray[np.float64]

#: Above this bank angle the load-factor floor is at least _BANKED_N_MIN (blended from wings level).
_PUSH_BANK_RAD = math.radians(15.0)
_BANKED_N_MIN = 0.2

#: Rows of the measurement block passed to :meth:`FleetAutopilot.step`, shape (N_MEAS, n_uav).
M_VAIR, M_VG, M_GAMMA, M_PHI, M_THETA, M_P, M_Q, M_R, M_NZ, M_BETA = range(10)
N_MEAS = 10


@dataclass(frozen=True, slots=True)
class AutopilotParams:
    """Per-airframe autopilot configuration (SI units, angles in rad, rates in rad/s).

    Signs are the sign of the body-rate response to a positive normalised surface command:
    ``elevator_nose_up_sign`` = sign(dq/d elevator), ``aileron_roll_right_sign`` = sign(dp/d aileron),
    ``rudder_yaw_right_sign`` = sign(dr/d rudder).
    """

    # airframe
    sched_speed_mps: float
    sched_exponent: float
    sched_scale_min: float
    sched_scale_max: float
    # signs
    elevator_nose_up_sign: float
    aileron_roll_right_sign: float
    rudder_yaw_right_sign: float
    # limits
    bank_max_rad: float
    load_factor_min: float
    load_factor_max: float
    roll_rate_max_radps: float
    pitch_rate_max_radps: float
    elevator_min: float
    elevator_max: float
    aileron_min: float
    aileron_max: float
    rudder_min: float
    rudder_max: float
    throttle_min: float
    throttle_max: float
    throttle_rate_per_s: float
    speed_min_mps: float
    speed_max_mps: float
    speed_ref_lead_max_mps: float
    alpha_fault_rad: float
    speed_fault_mps: float
    # roll channel
    roll_k_phi_per_s: float
    roll_kp: float
    roll_ki: float
    roll_ff: float
    roll_imax: float
    # pitch channel
    pitch_k_n: float
    pitch_kp: float
    pitch_ki: float
    pitch_k_nz: float
    pitch_ff_per_g: float
    pitch_imax: float
    # yaw channel
    yaw_k_r: float
    yaw_k_beta: float
    # speed channel
    speed_k_ff_per_g: float
    speed_kp: float
    speed_ki: float
    speed_imax: float
    speed_brake_per_throttle: float
    # command shaping
    pitch_n_tau_s: float
    # trim feedforward tables (from JSBSim trims of the airframe): the autopilot adds the change of the
    # trimmed throttle / elevator between the trim it started from and the current speed
    trim_speeds_mps: tuple[float, ...]
    trim_throttle: tuple[float, ...]
    trim_elevator: tuple[float, ...]
    #: optional: the bank of those trims [rad] (propeller torque and rudder side force are balanced by a small
    #: bank in JSBSim's level trims); the bank demand is offset by it, so a straight path (a_z = 0) asks for the
    #: bank the airframe flies straight at. Empty (the default): no offset, the loop is unchanged
    trim_bank_rad: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        tables = ("trim_speeds_mps", "trim_throttle", "trim_elevator")
        if self.trim_bank_rad != () and (
                not isinstance(self.trim_bank_rad, tuple) or len(self.trim_bank_rad) != len(self.trim_speeds_mps)
                or not all(isinstance(e, float) and math.isfinite(e) and abs(e) < 0.2 for e in self.trim_bank_rad)):
            raise ValueError(f"autopilot trim_bank_deg={self.trim_bank_rad!r}: one finite bank per trim_speeds_mps "
                             "entry, each within +-11 deg (or leave the key out)")
        for name in tables:
            v = getattr(self, name)
            if not isinstance(v, tuple) or len(v) < 2 or not all(
                    isinstance(e, float) and math.isfinite(e) for e in v):
                raise ValueError(f"autopilot {name}={v!r} must be a list of >= 2 finite numbers in autopilot.toml")
        if not len(self.trim_speeds_mps) == len(self.trim_throttle) == len(self.trim_elevator):
            raise ValueError("autopilot trim_speeds_mps, trim_throttle and trim_elevator must have the same length")
        if any(b <= a for a, b in zip(self.trim_speeds_mps, self.trim_speeds_mps[1:], strict=False)):
            raise ValueError(f"autopilot trim_speeds_mps={self.trim_speeds_mps} must increase strictly")
        for f in fields(self):
            if f.name in tables or f.name == "trim_bank_rad":
                continue
            v = getattr(self, f.name)
            if not isinstance(v, int | float) or not math.isfinite(v):
                raise ValueError(f"autopilot {f.name}={v!r} must be a finite number; fix it in autopilot.toml")
        for name in ("elevator_nose_up_sign", "aileron_roll_right_sign", "rudder_yaw_right_sign"):
            if getattr(self, name) not in (-1.0, 1.0):
                raise ValueError(f"autopilot {name}={getattr(self, name)} must be +1 or -1; measure the sign of the "
                                 "body-rate response to a positive command and set it in autopilot.toml")
        positive = ("sched_speed_mps", "bank_max_rad", "load_factor_max", "roll_rate_max_radps",
                    "pitch_rate_max_radps", "roll_k_phi_per_s", "speed_min_mps", "alpha_fault_rad",
                    "throttle_rate_per_s", "sched_scale_min")
        for name in positive:
            if getattr(self, name) <= 0.0:
                raise ValueError(f"autopilot {name}={getattr(self, name)} must be > 0; fix it in autopilot.toml")
        if not -1.0 <= self.load_factor_min <= 1.0:
            raise ValueError(f"autopilot load_factor_min={self.load_factor_min} must lie in [-1, 1] g")
        if not self.bank_max_rad < math.radians(85.0):
            raise ValueError(f"autopilot bank_max={math.degrees(self.bank_max_rad):.1f} deg must be < 85 deg")
        for lo, hi in (("load_factor_min", "load_factor_max"), ("elevator_min", "elevator_max"),
                       ("aileron_min", "aileron_max"), ("rudder_min", "rudder_max"),
                       ("throttle_min", "throttle_max"), ("speed_min_mps", "speed_max_mps"),
                       ("speed_fault_mps", "speed_min_mps"), ("sched_scale_min", "sched_scale_max")):
            if not getattr(self, lo) < getattr(self, hi):
                raise ValueError(f"autopilot {lo}={getattr(self, lo)} must be < {hi}={getattr(self, hi)}; "
                                 "fix the limits in autopilot.toml")
        if self.pitch_n_tau_s <= 0.0:
            raise ValueError(f"autopilot pitch_n_tau_s={self.pitch_n_tau_s} must be > 0 (0.1-0.2 s typical)")
        for name in ("roll_kp", "roll_ki", "roll_ff", "roll_imax", "pitch_kp", "pitch_ki", "pitch_imax",
                     "pitch_k_n", "pitch_k_nz", "yaw_k_r", "yaw_k_beta", "speed_k_ff_per_g", "speed_kp",
                     "speed_ki", "speed_imax", "speed_ref_lead_max_mps", "speed_brake_per_throttle"):
            if getattr(self, name) < 0.0:
                raise ValueError(f"autopilot {name}={getattr(self, name)} must be >= 0 (signs go in [signs])")


#: TOML keys that are given in degrees (key ends _deg / _dps) and stored in rad / rad/s.
_UNIT_SUFFIX = {"_deg": ("_rad", math.pi / 180.0), "_dps": ("_radps", math.pi / 180.0)}


def autopilot_params_from_dict(data: dict[str, object], source: str = "autopilot.toml") -> AutopilotParams:
    """Build :class:`AutopilotParams` from a parsed TOML document (sections are only for grouping).

    Keys ending ``_deg`` / ``_dps`` are converted to rad / rad/s. Unknown or missing keys raise ValueError naming
    the key, the file and (for typos) the closest valid key.
    """
    names = {f.name for f in fields(AutopilotParams)}
    values: dict[str, float | tuple[float, ...]] = {}
    for section, table in data.items():
        if not isinstance(table, dict):
            raise ValueError(f"{source}: top-level key {section!r} must be a [section] table")
        for key, raw in table.items():
            name, scale = key, 1.0
            for suffix, (si_suffix, factor) in _UNIT_SUFFIX.items():
                if key.endswith(suffix):
                    name, scale = key[: -len(suffix)] + si_suffix, factor
            if name not in names:
                close = difflib.get_close_matches(name, sorted(names), n=1)
                hint = f"; did you mean {close[0]!r}?" if close else ""
                raise ValueError(f"{source}: unknown key [{section}] {key!r}{hint}")
            if isinstance(raw, list) and all(isinstance(e, int | float) and not isinstance(e, bool) for e in raw):
                values[name] = tuple(float(e) * scale for e in raw)
                continue
            if isinstance(raw, bool) or not isinstance(raw, int | float):
                raise ValueError(f"{source}: [{section}] {key} = {raw!r} must be a number")
            values[name] = float(raw) * scale
    optional = {f.name for f in fields(AutopilotParams) if f.default is not MISSING}
    missing = sorted(names - values.keys() - optional)
    if missing:
        raise ValueError(f"{source}: missing keys {', '.join(missing)}; copy them from "
                         "aircraft/formflight_uav/autopilot.toml")
    return AutopilotParams(**values)  # type: ignore[arg-type]


def load_autopilot_params(path: str | Path) -> AutopilotParams:
    """Read an airframe's ``autopilot.toml`` (see :func:`autopilot_params_from_dict`)."""
    p = Path(path)
    try:
        with p.open("rb") as fh:
            data = tomllib.load(fh)
    except FileNotFoundError:
        raise ValueError(f"autopilot configuration {p} not found; every aircraft directory needs an "
                         "autopilot.toml (copy aircraft/formflight_uav/autopilot.toml)") from None
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{p}: invalid TOML ({exc})") from None
    return autopilot_params_from_dict(data, str(p))


@dataclass(frozen=True, slots=True)
class TrimFeedforward:
    """Trimmed controls per aircraft, the autopilot's feedforward; arrays of shape (n_uav,).

    Attributes
    ----------
    elevator, aileron, rudder, throttle : normalised commands at trim (elevator on top of any pitch trim the
        simulator keeps separately).
    a_x_mps2 : tangential specific force at trim (g sin(gamma_trim)).
    """

    elevator: FloatArray
    aileron: FloatArray
    rudder: FloatArray
    throttle: FloatArray
    a_x_mps2: FloatArray


@dataclass(frozen=True, slots=True)
class SurfaceCommand:
    """What the autopilot commands each aircraft: normalised surfaces and throttle, each of shape (n_uav,).

    Signs are JSBSim's command conventions (the configuration's ``*_sign`` keys map them to the airframe);
    ``speed_brake_norm`` is 0..1 and stays 0 unless the configuration has ``speed_brake_per_throttle`` > 0.
    """

    elevator_norm: FloatArray
    aileron_norm: FloatArray
    rudder_norm: FloatArray
    throttle_norm: FloatArray
    speed_brake_norm: FloatArray

    def __post_init__(self) -> None:
        shapes = {np.shape(getattr(self, f)) for f in ("elevator_norm", "aileron_norm", "rudder_norm",
                                                        "throttle_norm", "speed_brake_norm")}
        if len(shapes) != 1 or len(next(iter(shapes))) != 1:
            raise ValueError(f"SurfaceCommand: every channel must have the same shape (n_uav,), got {shapes}")

    @classmethod
    def from_rows(cls, rows: Sequence[Sequence[float]]) -> SurfaceCommand:
        """From :meth:`FleetAutopilot.step_rows`' per-aircraft (elevator, aileron, rudder, throttle, brake)."""
        cols = np.array(rows, dtype=float).reshape(len(rows), 5).T
        return cls(cols[0], cols[1], cols[2], cols[3], cols[4])


@dataclass(frozen=True, slots=True)
class LoopSeed:
    """Per aircraft, what :meth:`FleetAutopilot.reset` derives from the trim: constant output parts and state.

    Attributes
    ----------
    base : per aircraft (elevator, aileron, throttle, rudder): trims minus the trim-table values at the trim speed.
    state : per aircraft (elevator, aileron, thrust integrators, speed reference [m/s], slew-limited throttle,
        shaped load-factor demand, bank demand [rad]), the order :meth:`FleetAutopilot.step_rows` keeps them in.
    """

    base: tuple[tuple[float, ...], ...]
    state: tuple[tuple[float, ...], ...]

    def __post_init__(self) -> None:
        if len(self.base) != len(self.state) or any(len(b) != 4 for b in self.base) or any(
                len(s) != 7 for s in self.state):
            raise ValueError("LoopSeed: base needs 4 and state 7 values per aircraft, for the same aircraft")


@dataclass(frozen=True, slots=True)
class LoopConstants:
    """The per-aircraft loop's constants, derived once from :class:`AutopilotParams` (named, not positional)."""

    g: float  #: gravity [m/s^2]
    v_sched: float  #: gain-schedule reference airspeed [m/s]
    sched_exp: float  #: gain-schedule exponent
    sched_lo: float  #: gain-schedule scale, lower clamp
    sched_hi: float  #: gain-schedule scale, upper clamp
    cos_bank_max: float  #: cos of the bank limit
    bank_max: float  #: bank limit [rad]
    n_min: float  #: load-factor floor (wings level)
    n_floor_span: float  #: rise of the load-factor floor when banked
    n_max: float  #: load-factor ceiling
    inv_push_bank: float  #: 1 / bank above which push-overs are not allowed [1/rad]
    n_tau: float  #: load-factor demand shaping time constant [s]
    k_n: float  #: load-factor error gain in the pitch-rate demand
    q_max: float  #: pitch-rate limit [rad/s]
    k_nz: float  #: load-factor feedback in the elevator error [rad/s]
    k_phi: float  #: bank-error gain [1/s]
    p_max: float  #: roll-rate limit [rad/s]
    lead: float  #: speed reference lead limit [m/s]
    v_min: float  #: speed range, min [m/s]
    v_max: float  #: speed range, max [m/s]
    sign_e: float  #: elevator sign (+1: positive command pitches nose up)
    sign_a: float  #: aileron sign (+1: positive rolls right)
    kp_e: float  #: elevator proportional gain
    kp_a: float  #: aileron proportional gain
    kp_t: float  #: throttle proportional gain [1/(m/s)]
    ki_e: float  #: elevator integral gain
    ki_a: float  #: aileron integral gain
    ki_t: float  #: throttle integral gain
    imax_e: float  #: elevator integrator limit
    imax_a: float  #: aileron integrator limit
    imax_t: float  #: throttle integrator limit
    ff_e: float  #: elevator feedforward per g of load factor
    ff_a: float  #: signed aileron feedforward per roll-rate demand
    ff_t: float  #: throttle feedforward per (m/s^2) of a_x
    lo_e: float  #: elevator min
    hi_e: float  #: elevator max
    lo_a: float  #: aileron min
    hi_a: float  #: aileron max
    lo_t: float  #: speed-channel output min (below idle = speed brake)
    hi_t: float  #: throttle max
    k_r: float  #: yaw-rate gain of the coordinated-turn rudder
    k_beta: float  #: sideslip gain of the rudder
    sign_r: float  #: rudder sign (+1: positive yaws right)
    lo_r: float  #: rudder min
    hi_r: float  #: rudder max
    thr_min: float  #: idle throttle
    thr_rate: float  #: throttle slew limit [1/s]
    brake_per: float  #: speed brake per unit of throttle below idle

    @classmethod
    def from_params(cls, p: AutopilotParams, g_mps2: float) -> LoopConstants:
        """Constants of :meth:`FleetAutopilot.step_rows` for an airframe configuration."""
        g = float(g_mps2)
        # the speed channel's range extends below idle into the speed brake (if the airframe has one)
        brake_range = 1.0 / p.speed_brake_per_throttle if p.speed_brake_per_throttle > 0 else 0.0
        return cls(
            g=g,
            v_sched=float(p.sched_speed_mps),
            sched_exp=float(p.sched_exponent),
            sched_lo=float(p.sched_scale_min),
            sched_hi=float(p.sched_scale_max),
            cos_bank_max=math.cos(p.bank_max_rad),
            bank_max=float(p.bank_max_rad),
            n_min=float(p.load_factor_min),
            n_floor_span=max(p.load_factor_min, _BANKED_N_MIN) - p.load_factor_min,
            n_max=float(p.load_factor_max),
            inv_push_bank=1.0 / _PUSH_BANK_RAD,
            n_tau=float(p.pitch_n_tau_s),
            k_n=float(p.pitch_k_n),
            q_max=float(p.pitch_rate_max_radps),
            k_nz=float(p.pitch_k_nz),
            k_phi=float(p.roll_k_phi_per_s),
            p_max=float(p.roll_rate_max_radps),
            lead=float(p.speed_ref_lead_max_mps),
            v_min=float(p.speed_min_mps),
            v_max=float(p.speed_max_mps),
            sign_e=float(p.elevator_nose_up_sign),
            sign_a=float(p.aileron_roll_right_sign),
            kp_e=float(p.pitch_kp),
            kp_a=float(p.roll_kp),
            kp_t=float(p.speed_kp),
            ki_e=float(p.pitch_ki),
            ki_a=float(p.roll_ki),
            ki_t=float(p.speed_ki),
            imax_e=float(p.pitch_imax),
            imax_a=float(p.roll_imax),
            imax_t=float(p.speed_imax),
            ff_e=float(p.pitch_ff_per_g),
            ff_a=p.aileron_roll_right_sign * p.roll_ff,
            ff_t=p.speed_k_ff_per_g / g,
            lo_e=float(p.elevator_min),
            hi_e=float(p.elevator_max),
            lo_a=float(p.aileron_min),
            hi_a=float(p.aileron_max),
            lo_t=p.throttle_min - brake_range,
            hi_t=float(p.throttle_max),
            k_r=float(p.yaw_k_r),
            k_beta=float(p.yaw_k_beta),
            sign_r=float(p.rudder_yaw_right_sign),
            lo_r=float(p.rudder_min),
            hi_r=float(p.rudder_max),
            thr_min=float(p.throttle_min),
            thr_rate=float(p.throttle_rate_per_s),
            brake_per=float(p.speed_brake_per_throttle),
        )


class FleetAutopilot:
    """Stateful autopilot for n aircraft; call :meth:`reset` after trimming, then :meth:`step` (or :meth:`step_rows`).

    The arithmetic runs per aircraft on Python floats (:meth:`step_rows`): at fleet sizes of a few to a few tens
    every numpy call on (n,) arrays costs about 1 us whatever n, and the chain needs about 80 of them, so the plain
    float loop is 3-4x cheaper at n = 7 (measured: 16 us against 55 us per call). :meth:`step` is the array
    interface over the same code.

    Parameters
    ----------
    params : airframe configuration.
    n_uav : number of aircraft.
    g_mps2 : gravity used by the lift-vector inversion and the feedforwards.
    """

    def __init__(self, params: AutopilotParams, n_uav: int, g_mps2: float = G_MPS2) -> None:
        if n_uav < 1:
            raise ValueError(f"FleetAutopilot n_uav={n_uav} must be >= 1")
        self.params = params
        self.n_uav = n_uav
        self.g_mps2 = g_mps2
        p = params
        self._tab_v = tuple(float(v) for v in p.trim_speeds_mps)
        self._tab_thr = tuple(float(v) for v in p.trim_throttle)
        self._tab_elev = tuple(float(v) for v in p.trim_elevator)
        self._tab_bank = tuple(float(v) for v in p.trim_bank_rad)
        #: constants of the per-aircraft loop, read into locals once per call
        self._k = LoopConstants.from_params(p, g_mps2)
        z = np.zeros(n_uav)
        self._trim = TrimFeedforward(z.copy(), z.copy(), z.copy(), z.copy(), z.copy())
        # per-aircraft state (Python floats): PI integrators (elevator, aileron, thrust), speed reference,
        # slew-limited throttle, filtered load-factor demand (= last n demand), last bank demand; constant output
        # parts (see reset)
        self._s: list[list[float]] = []
        self._h: list[list[float]] = []
        self._base: list[tuple[float, float, float, float]] = []
        self.reset(self._trim, z)

    def reset(self, trim: TrimFeedforward, v_mps: FloatArray, v_air_mps: FloatArray | None = None) -> None:
        """Seed feedforwards with the trimmed controls, clear the integrators and set V_ref to the speed.

        v_mps : (n_uav,) ground speed at trim (the speed loop's variable); v_air_mps : airspeed at trim
        (defaults to v_mps; differs in wind), where the elevator trim table is anchored.
        """
        self._trim = trim
        n = self.n_uav
        v_ref = np.broadcast_to(np.asarray(v_mps, dtype=float), (n,))
        v_air = v_ref if v_air_mps is None else np.broadcast_to(np.asarray(v_air_mps, dtype=float), (n,))
        thr_tab0 = np.interp(v_ref, self._tab_v, self._tab_thr)
        elev_tab0 = np.interp(v_air, self._tab_v, self._tab_elev)
        k_ff_per_g = self.params.speed_k_ff_per_g
        thr = np.broadcast_to(np.asarray(trim.throttle, dtype=float), (n,))
        # constant parts of the PI outputs: trims minus the table values at the trim speed
        base = np.stack([
            np.asarray(trim.elevator, dtype=float) - elev_tab0,
            np.broadcast_to(np.asarray(trim.aileron, dtype=float), (n,)),
            thr - thr_tab0 - k_ff_per_g * np.asarray(trim.a_x_mps2, dtype=float) / self.g_mps2,
            np.broadcast_to(np.asarray(trim.rudder, dtype=float), (n,)),
        ])
        self._base = [tuple(col) for col in base.T.tolist()]
        self._s = [[0.0, 0.0, 0.0, vr, th, 1.0, 0.0] for vr, th in zip(v_ref.tolist(), thr.tolist(), strict=True)]
        # what the inner loops hold between outer updates (outer_rows): k_e, k_a, k_r (sign * schedule), g/V,
        # cos(gamma), aileron feedforward * schedule ratio, elevator offset, trimmed bank, speed brake, the
        # throttle the slew limiter moves to
        self._h = [[0.0] * 9 + [th] for th in thr.tolist()]

    def loop_seed(self) -> LoopSeed:
        """The loop's per-aircraft constants and state as :meth:`reset` left them (to seed another implementation
        of the same loop, e.g. the JSBSim system generated from :class:`LoopConstants`).
        """
        return LoopSeed(base=tuple(self._base), state=tuple(tuple(s) for s in self._s))

    @property
    def speed_ref_mps(self) -> FloatArray:
        """Current speed reference (n_uav,) [m/s]."""
        return np.array([s[3] for s in self._s])

    @property
    def phi_cmd_rad(self) -> FloatArray:
        """Last bank demand (n_uav,) [rad] after limits (telemetry and tests)."""
        return np.array([s[6] for s in self._s])

    @property
    def n_cmd(self) -> FloatArray:
        """Last load-factor demand (n_uav,) after limits and shaping (telemetry and tests)."""
        return np.array([s[5] for s in self._s])

    def step(self, u_cmd_mps2: FloatArray, meas: FloatArray, dt_s: float) -> SurfaceCommand:
        """Surface and throttle commands for one autopilot period (array interface of :meth:`step_rows`).

        Parameters
        ----------
        u_cmd_mps2 : (n_uav, 3) specific-force command in each trajectory frame [a_x, a_y up, a_z right].
        meas : (>= N_MEAS, n_uav) measurements, rows M_VAIR (true airspeed m/s), M_VG (ground speed m/s),
            M_GAMMA (flight-path angle rad), M_PHI, M_THETA (rad), M_P, M_Q, M_R (body rates rad/s),
            M_NZ (normal load factor, +1 level), M_BETA (sideslip rad); further rows are ignored.
        dt_s : period [s] (integrators and V_ref advance by it).

        Returns
        -------
        The normalised commands of every aircraft (the speed brake is zero unless the configuration has
        ``speed_brake_per_throttle`` > 0 and the speed loop wants less than idle thrust).
        """
        u = np.asarray(u_cmd_mps2, dtype=float).tolist()
        m = np.asarray(meas, dtype=float)[:N_MEAS].T.tolist()
        return SurfaceCommand.from_rows(self.step_rows(u, m, dt_s))

    def step_rows(self, u_rows: Sequence[Sequence[float]], meas_rows: Sequence[Sequence[float]],
                  dt_s: float) -> list[tuple[float, float, float, float, float]]:
        """:meth:`step` on Python sequences: u_rows[i] = (a_x, a_y, a_z), meas_rows[i] = the N_MEAS
        (or more; further entries are ignored) measurements of aircraft i in M_* order; returns per aircraft
        (elevator, aileron, rudder, throttle, speed brake).

        One update of both rates: :meth:`outer_rows` then :meth:`inner_rows` with the same period (a single-rate
        autopilot). The 6-DOF fleet's hot path: per-aircraft Python floats, 3-4x cheaper than arrays at a few
        aircraft. :meth:`step` wraps it into a :class:`SurfaceCommand`.
        """
        self.outer_rows(u_rows, meas_rows, dt_s)
        return self.inner_rows(meas_rows, dt_s)

    def outer_rows(self, u_rows: Sequence[Sequence[float]], meas_rows: Sequence[Sequence[float]],
                   dt_s: float) -> None:
        """The outer update (period dt_s): gain schedule, lift-vector inversion (bank and shaped load-factor
        demands), speed reference, the speed channel (throttle demand, speed brake) and what the inner loops
        hold between outer updates (schedule, g/V, cos(gamma), the elevator's trim-table and feedforward offset).

        Run it before :meth:`inner_rows` on the ticks both update (a two-rate autopilot: the attitude and rate
        loops at the physics rate, these at a few tens of Hz, as flight controllers split them). The arithmetic
        is :meth:`step_rows`' own, in its order: both at one rate give the single-rate loop's bits.
        """
        k = self._k
        g = k.g
        v_sched = k.v_sched
        sched_exp = k.sched_exp
        sched_lo = k.sched_lo
        sched_hi = k.sched_hi
        cos_bank_max = k.cos_bank_max
        bank_max = k.bank_max
        n_min = k.n_min
        n_floor_span = k.n_floor_span
        n_max = k.n_max
        inv_push_bank = k.inv_push_bank
        lead = k.lead
        v_min = k.v_min
        v_max = k.v_max
        sign_e = k.sign_e
        sign_a = k.sign_a
        sign_r = k.sign_r
        kp_t = k.kp_t
        ki_t = k.ki_t
        imax_t = k.imax_t
        ff_e = k.ff_e
        ff_a = k.ff_a
        ff_t = k.ff_t
        lo_t = k.lo_t
        hi_t = k.hi_t
        thr_min = k.thr_min
        brake_per = k.brake_per
        tab_v, tab_thr, tab_elev, tab_bank = self._tab_v, self._tab_thr, self._tab_elev, self._tab_bank
        n_tab = len(tab_v)
        bisect_right = bisect.bisect_right
        n_gain = min(1.0, dt_s / k.n_tau)
        dki_t = ki_t * dt_s
        sqr = sched_exp == 2.0
        cos, sin = math.cos, math.sin
        for u, m, s, b, h in zip(u_rows, meas_rows, self._s, self._base, self._h, strict=True):
            a_x, a_y, a_z = u
            v_air, v_g, gamma, phi = m[0], m[1], m[2], m[3]
            if v_air < 1.0:
                v_air = 1.0
            ratio = v_sched / v_air
            sched = ratio * ratio if sqr else ratio**sched_exp
            sched = sched_lo if sched < sched_lo else (sched_hi if sched > sched_hi else sched)
            cos_phi = cos(phi)

            # 1. lift-vector inversion (guidance.attitude.bank_and_load_factor, scalar; a unit test checks it
            # against that function) and envelope limits
            phi_c = math.atan2(a_z, a_y if a_y > 0.5 else 0.5)
            phi_t = 0.0
            if tab_bank:  # the trimmed bank at this airspeed (np.interp written out): straight flight flies it
                j = bisect_right(tab_v, v_air)
                if 0 < j < n_tab:
                    x0 = tab_v[j - 1]
                    y0 = tab_bank[j - 1]
                    phi_t = (tab_bank[j] - y0) / (tab_v[j] - x0) * (v_air - x0) + y0
                else:
                    phi_t = tab_bank[0] if j == 0 else tab_bank[-1]
                phi_c += phi_t
            phi_c = -bank_max if phi_c < -bank_max else (bank_max if phi_c > bank_max else phi_c)
            # load factor for the commanded vertical-plane component at the CURRENT bank: while the aircraft
            # rolls into a turn, n = |(a_y, a_z)|/g along a still-level lift vector would climb it (n -> hypot
            # once the bank is reached); this keeps a_y right during the roll, the lateral lag is the roll loop's
            n_c = a_y / (g * (cos_phi if cos_phi > cos_bank_max else cos_bank_max))
            # negative lift is only for wings-level push-overs: banked, it would push the wrong way sideways
            bank = phi_c if phi_c > 0.0 else -phi_c
            abs_phi = phi if phi > 0.0 else -phi
            bank = (bank if bank > abs_phi else abs_phi) * inv_push_bank
            n_lo = n_min + n_floor_span * (bank if bank < 1.0 else 1.0)
            n_c = n_lo if n_c < n_lo else n_c
            n_c = n_max if n_c > n_max else n_c
            # first-order shaping of the load-factor demand: the bare airframe's short period is lightly damped
            # (zeta ~ 0.4) and a step in n_c would overshoot by ~20 %
            n_f = s[5]
            n_c = n_f + (n_c - n_f) * n_gain
            s[5] = n_c
            s[6] = phi_c

            # 5. speed channel: V_ref follows the commanded dV/dt, kept within V +- lead so it cannot run away
            v_ref = s[3] + (a_x - g * sin(gamma)) * dt_s
            lo = v_g - lead
            hi = v_g + lead
            lo = v_min if lo < v_min else lo
            hi = v_max if hi > v_max else hi
            v_ref = lo if v_ref < lo else v_ref
            v_ref = hi if v_ref > hi else v_ref
            s[3] = v_ref
            e_t = v_ref - v_g

            # what the inner loops hold: k = sign * schedule, and the elevator's trim-table feedforward
            # (np.interp written out, constant beyond the table ends) plus its load-factor feedforward
            k_e = sign_e * sched
            j = bisect_right(tab_v, v_air)
            if 0 < j < n_tab:
                x0 = tab_v[j - 1]
                y0 = tab_elev[j - 1]
                elev_tab = (tab_elev[j] - y0) / (tab_v[j] - x0) * (v_air - x0) + y0
            else:
                elev_tab = tab_elev[0] if j == 0 else tab_elev[-1]
            h[0] = k_e
            h[1] = sign_a * sched
            h[2] = sign_r * sched
            h[3] = g / v_air
            h[4] = cos(gamma)
            h[5] = ff_a * ratio
            h[6] = elev_tab + k_e * (ff_e * (n_c - 1.0))
            h[7] = phi_t

            # speed PI: out = base + feedforwards + kp err + integ
            i_t = s[2]
            j = bisect_right(tab_v, v_ref)
            if 0 < j < n_tab:
                x0 = tab_v[j - 1]
                y0 = tab_thr[j - 1]
                thr_tab = (tab_thr[j] - y0) / (tab_v[j] - x0) * (v_ref - x0) + y0
            else:
                thr_tab = tab_thr[0] if j == 0 else tab_thr[-1]
            o_t = (b[2] + (kp_t * e_t + i_t)) + (thr_tab + ff_t * a_x)
            c_t = lo_t if o_t < lo_t else (hi_t if o_t > hi_t else o_t)
            # conditional integration: no increment where the output saturates and the increment pushes further
            d = e_t * dki_t
            if (o_t - c_t) * d <= 0.0:
                i_t += d
                s[2] = -imax_t if i_t < -imax_t else (imax_t if i_t > imax_t else i_t)
            # thrust below idle goes to the speed brake; the throttle slews towards the rest (inner_rows)
            h[8] = (thr_min - c_t) * brake_per if c_t < thr_min else 0.0
            h[9] = c_t if c_t > thr_min else thr_min

    def inner_rows(self, meas_rows: Sequence[Sequence[float]],
                   dt_s: float) -> list[tuple[float, float, float, float, float]]:
        """The inner update (period dt_s): pitch (load factor and pitch rate), roll (bank and roll rate) and
        coordinated-turn yaw loops and the throttle's slew limit, on what the last :meth:`outer_rows` holds;
        returns per aircraft (elevator, aileron, rudder, throttle, speed brake), the brake as the outer update
        left it.
        """
        k = self._k
        k_n = k.k_n
        q_max = k.q_max
        k_nz = k.k_nz
        k_phi = k.k_phi
        p_max = k.p_max
        kp_e = k.kp_e
        kp_a = k.kp_a
        imax_e = k.imax_e
        imax_a = k.imax_a
        lo_e = k.lo_e
        hi_e = k.hi_e
        lo_a = k.lo_a
        hi_a = k.hi_a
        k_r = k.k_r
        k_beta = k.k_beta
        lo_r = k.lo_r
        hi_r = k.hi_r
        dki_e, dki_a = k.ki_e * dt_s, k.ki_a * dt_s
        step_max = k.thr_rate * dt_s
        cos, sin = math.cos, math.sin
        out: list[tuple[float, float, float, float, float]] = []
        for m, s, b, h in zip(meas_rows, self._s, self._base, self._h, strict=True):
            phi, theta, p, q, r, nz, beta = m[3], m[4], m[5], m[6], m[7], m[8], m[9]
            k_e, k_a, k_rs, g_over_v, cos_gamma, ff_ratio, e_off, phi_t, brake, thr_to = h
            n_c, phi_c = s[5], s[6]
            # 2. normal channel: pitch-rate demand from the load-factor demand
            n_err = n_c - nz
            q_c = g_over_v * (n_c - cos_gamma * cos(phi) + k_n * n_err)
            q_c = -q_max if q_c < -q_max else (q_max if q_c > q_max else q_c)
            e_e = q_c - q + k_nz * n_err
            # 3. lateral channel: roll-rate demand from the bank error
            p_c = k_phi * (phi_c - phi)
            p_c = -p_max if p_c < -p_max else (p_max if p_c > p_max else p_c)
            e_a = p_c - p
            # PI channels: out = base + feedforwards + k (kp err + integ), k = sign * schedule
            i_e, i_a = s[0], s[1]
            o_e = (b[0] + k_e * (kp_e * e_e + i_e)) + e_off
            o_a = (b[1] + k_a * (kp_a * e_a + i_a)) + ff_ratio * p_c
            c_e = lo_e if o_e < lo_e else (hi_e if o_e > hi_e else o_e)
            c_a = lo_a if o_a < lo_a else (hi_a if o_a > hi_a else o_a)
            # conditional integration: no increment where the output saturates and the increment pushes further
            d = e_e * dki_e
            if (o_e - c_e) * d * k_e <= 0.0:
                i_e += d
                s[0] = -imax_e if i_e < -imax_e else (imax_e if i_e > imax_e else i_e)
            d = e_a * dki_a
            if (o_a - c_a) * d * k_a <= 0.0:
                i_a += d
                s[1] = -imax_a if i_a < -imax_a else (imax_a if i_a > imax_a else i_a)

            # 4. coordinated-turn rudder with sideslip feedback (beta > 0: yaw right to null it)
            # (turn rate from the bank beyond the trimmed one, which flies straight)
            yaw_right = k_r * (g_over_v * sin(phi - phi_t) * cos(theta) - r) + k_beta * beta
            rud = b[3] + k_rs * yaw_right
            rud = lo_r if rud < lo_r else (hi_r if rud > hi_r else rud)
            # throttle slew limit (motor spool-up) towards the speed channel's demand
            thr = s[4]
            dthr = thr_to - thr
            thr += -step_max if dthr < -step_max else (step_max if dthr > step_max else dthr)
            s[4] = thr
            out.append((c_e, c_a, rud, thr, brake))
        return out
