"""Acceleration-command autopilot: trajectory-frame specific force -> elevator, aileron, rudder, throttle.

The layer that lets the paper's point-mass guidance fly a 6-DOF airframe. Vectorised over the fleet (arrays of
n aircraft), pure numpy, no simulator import. Chain (shared docs, jsbsim-autopilot-mavlink.md section C):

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

import difflib
import math
import tomllib
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np
import numpy.typing as npt

from guidance.attitude import bank_and_load_factor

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

    def __post_init__(self) -> None:
        tables = ("trim_speeds_mps", "trim_throttle", "trim_elevator")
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
            if f.name in tables:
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
    missing = sorted(names - values.keys())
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


class FleetAutopilot:
    """Stateful, vectorised autopilot for n aircraft; call :meth:`reset` after trimming, then :meth:`step`.

    Parameters
    ----------
    params : airframe configuration.
    n_uav : number of aircraft.
    g_mps2 : gravity used by the lift-vector inversion and the feedforwards.
    """

    def __init__(self, params: AutopilotParams, n_uav: int, g_mps2: float = 9.8) -> None:
        if n_uav < 1:
            raise ValueError(f"FleetAutopilot n_uav={n_uav} must be >= 1")
        self.params = params
        self.n_uav = n_uav
        self.g_mps2 = g_mps2
        z = np.zeros(n_uav)
        self._trim = TrimFeedforward(z.copy(), z.copy(), z.copy(), z.copy(), z.copy())
        # stacked PI channels: rows elevator (pitch rate), aileron (roll rate), throttle (speed)
        self._integ = np.zeros((3, n_uav))
        self._err_buf = np.zeros((3, n_uav))
        self._sign_col = np.array([[params.elevator_nose_up_sign], [params.aileron_roll_right_sign], [0.0]])
        self._one_row2 = np.array([[0.0], [0.0], [1.0]])
        self._kp = np.array([[params.pitch_kp], [params.roll_kp], [params.speed_kp]])
        self._base = np.zeros((3, n_uav))
        self._n_floor_span = max(params.load_factor_min, _BANKED_N_MIN) - params.load_factor_min
        self._ki = np.array([[params.pitch_ki], [params.roll_ki], [params.speed_ki]])
        self._imax = np.array([[params.pitch_imax], [params.roll_imax], [params.speed_imax]])
        # the speed channel's range extends below idle into the speed brake (if the airframe has one)
        brake_range = 1.0 / params.speed_brake_per_throttle if params.speed_brake_per_throttle > 0 else 0.0
        self._thrust_lo = params.throttle_min - brake_range
        self._lo = np.array([[params.elevator_min], [params.aileron_min], [self._thrust_lo]])
        self._hi = np.array([[params.elevator_max], [params.aileron_max], [params.throttle_max]])
        self._v_ref = z.copy()
        self._thr = z.copy()
        self._n_f = np.ones(n_uav)
        self._cos_bank_max = math.cos(params.bank_max_rad)
        self._tab_v = np.array(params.trim_speeds_mps)
        self._tab_thr = np.array(params.trim_throttle)
        self._tab_elev = np.array(params.trim_elevator)
        self._thr_tab0 = z.copy()
        self._elev_tab0 = z.copy()
        #: last bank and load-factor demands (after limits), for telemetry and tests
        self.phi_cmd_rad = z.copy()
        self.n_cmd = z.copy()
        self.reset(self._trim, z)

    def reset(self, trim: TrimFeedforward, v_mps: FloatArray, v_air_mps: FloatArray | None = None) -> None:
        """Seed feedforwards with the trimmed controls, clear the integrators and set V_ref to the speed.

        v_mps : (n_uav,) ground speed at trim (the speed loop's variable); v_air_mps : airspeed at trim
        (defaults to v_mps; differs in wind), where the elevator trim table is anchored.
        """
        self._trim = trim
        self._integ = np.zeros((3, self.n_uav))
        self._v_ref[:] = np.asarray(v_mps, dtype=float)
        self._thr[:] = trim.throttle
        self._n_f[:] = 1.0
        self._thr_tab0 = np.interp(self._v_ref, self._tab_v, self._tab_thr)
        v_air = self._v_ref if v_air_mps is None else np.asarray(v_air_mps, dtype=float)
        self._elev_tab0 = np.interp(v_air, self._tab_v, self._tab_elev)
        # constant parts of the stacked PI outputs: trims minus the table values at the trim speed
        p = self.params
        self._base = np.stack([
            trim.elevator - self._elev_tab0,
            np.asarray(trim.aileron, dtype=float).copy(),
            trim.throttle - self._thr_tab0 - p.speed_k_ff_per_g * trim.a_x_mps2 / self.g_mps2,
        ])
        self.phi_cmd_rad[:] = 0.0
        self.n_cmd[:] = 1.0

    @property
    def speed_ref_mps(self) -> FloatArray:
        """Current speed reference (n_uav,) [m/s]."""
        return self._v_ref.copy()

    def step(self, u_cmd_mps2: FloatArray, meas: FloatArray, dt_s: float) -> FloatArray:
        """Surface and throttle commands for one autopilot period.

        Parameters
        ----------
        u_cmd_mps2 : (n_uav, 3) specific-force command in each trajectory frame [a_x, a_y up, a_z right].
        meas : (>= N_MEAS, n_uav) measurements, rows M_VAIR (true airspeed m/s), M_VG (ground speed m/s),
            M_GAMMA (flight-path angle rad), M_PHI, M_THETA (rad), M_P, M_Q, M_R (body rates rad/s),
            M_NZ (normal load factor, +1 level), M_BETA (sideslip rad); further rows are ignored.
        dt_s : period [s] (integrators and V_ref advance by it).

        Returns
        -------
        (5, n_uav) normalised commands: elevator, aileron, rudder, throttle, speed brake (0..1; zero unless
        the configuration has ``speed_brake_per_throttle`` > 0 and the speed loop wants less than idle thrust).
        """
        # Written for few small-array numpy calls: at n = 7 each call costs about as much as the arithmetic
        # (about 55 us per call for any n <= ~50; a per-aircraft loop on Python floats measured the same at n = 7).
        p = self.params
        g = self.g_mps2
        mx, mn = np.maximum, np.minimum
        v_air = mx(meas[M_VAIR], 1.0)
        ratio = p.sched_speed_mps / v_air
        sched = ratio * ratio if p.sched_exponent == 2.0 else ratio**p.sched_exponent
        sched = mn(mx(sched, p.sched_scale_min), p.sched_scale_max)
        g_over_v = g / v_air
        phi = meas[M_PHI]
        cos3 = np.cos(meas[M_GAMMA : M_THETA + 1])  # cos gamma, cos phi, cos theta
        sin2 = np.sin(meas[M_GAMMA : M_PHI + 1])  # sin gamma, sin phi
        cos_phi = cos3[1]

        # 1. lift-vector inversion and envelope limits
        phi_c, _ = bank_and_load_factor(u_cmd_mps2, g)
        phi_c = mn(mx(phi_c, -p.bank_max_rad), p.bank_max_rad)
        # load factor for the commanded vertical-plane component at the CURRENT bank: while the aircraft rolls
        # into a turn, n = |(a_y, a_z)|/g along a still-level lift vector would climb it (n -> hypot once the
        # bank is reached); this keeps a_y right during the roll and leaves the lateral lag to the roll loop
        n_c = u_cmd_mps2[:, 1] / (g * mx(cos_phi, self._cos_bank_max))
        # negative lift is only for wings-level push-overs: banked, it would push the wrong way sideways
        bank = mn(mx(np.abs(phi_c), np.abs(phi)) * (1.0 / _PUSH_BANK_RAD), 1.0)
        n_c = mn(mx(n_c, p.load_factor_min + self._n_floor_span * bank), p.load_factor_max)
        # first-order shaping of the load-factor demand: the bare airframe's short period is lightly damped
        # (zeta ~ 0.4) and a step in n_c would overshoot by ~20 %
        self._n_f = n_c = self._n_f + (n_c - self._n_f) * min(1.0, dt_s / p.pitch_n_tau_s)
        self.phi_cmd_rad = phi_c
        self.n_cmd = n_c

        err = self._err_buf
        # 2. normal channel: pitch-rate demand from the load-factor demand
        n_err = n_c - meas[M_NZ]
        q_c = g_over_v * (n_c - cos3[0] * cos_phi + p.pitch_k_n * n_err)
        q_c = mn(mx(q_c, -p.pitch_rate_max_radps), p.pitch_rate_max_radps)
        err[0] = q_c - meas[M_Q] + p.pitch_k_nz * n_err
        # 3. lateral channel: roll-rate demand from the bank error
        p_c = mn(mx(p.roll_k_phi_per_s * (phi_c - phi), -p.roll_rate_max_radps), p.roll_rate_max_radps)
        err[1] = p_c - meas[M_P]
        # 5. speed channel: V_ref follows the commanded dV/dt, kept within V +- lead so it cannot run away
        v_g = meas[M_VG]
        a_x = u_cmd_mps2[:, 0]
        lead = p.speed_ref_lead_max_mps
        v_ref = self._v_ref + (a_x - g * sin2[0]) * dt_s
        v_ref = mn(mx(v_ref, mx(v_g - lead, p.speed_min_mps)), mn(v_g + lead, p.speed_max_mps))
        self._v_ref = v_ref
        err[2] = v_ref - v_g

        # PI channels stacked (elevator, aileron, thrust): out = base + feedforwards + k_i (kp err + integ)
        k_i = self._sign_col * sched + self._one_row2  # output per unit PI: sign * schedule; 1 for thrust
        out = self._base + k_i * (self._kp * err + self._integ)
        out[0] += np.interp(v_air, self._tab_v, self._tab_elev) + k_i[0] * (p.pitch_ff_per_g * (n_c - 1.0))
        out[1] += (p.aileron_roll_right_sign * p.roll_ff) * ratio * p_c
        out[2] += np.interp(v_ref, self._tab_v, self._tab_thr) + (p.speed_k_ff_per_g / g) * a_x
        clipped = mn(mx(out, self._lo), self._hi)
        # conditional integration: no increment where the output saturates and the increment pushes further out
        d = err * (self._ki * dt_s)
        d *= (out - clipped) * d * k_i <= 0.0
        self._integ = mn(mx(self._integ + d, -self._imax), self._imax)

        res = np.empty((5, self.n_uav))
        res[0:2] = clipped[0:2]
        # 4. coordinated-turn rudder with sideslip feedback (beta > 0: yaw right to null it)
        yaw_right = p.yaw_k_r * (g_over_v * sin2[1] * cos3[2] - meas[M_R]) + p.yaw_k_beta * meas[M_BETA]
        res[2] = mn(mx(self._trim.rudder + (p.rudder_yaw_right_sign * sched) * yaw_right, p.rudder_min),
                    p.rudder_max)
        # thrust below idle goes to the speed brake; throttle slew limit (motor spool-up)
        thrust = clipped[2]
        step_max = p.throttle_rate_per_s * dt_s
        self._thr = res[3] = self._thr + mn(mx(mx(thrust, p.throttle_min) - self._thr, -step_max), step_max)
        res[4] = mx(p.throttle_min - thrust, 0.0) * p.speed_brake_per_throttle
        return res
