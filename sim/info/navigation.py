"""What each UAV knows of itself: a GNSS-like fix with white noise and a Gauss-Markov bias, between fixes inertial.

The estimate is the true state plus an error. At each fix (``rate_hz``) the error is drawn afresh: position
error = bias + white noise (sigma ``position_sigma_m`` per axis), velocity error white (sigma
``velocity_sigma_mps`` per axis, mapped to speed, flight-path and heading errors); the bias is a first-order
Gauss-Markov process (stationary sigma ``bias_sigma_m``, correlation time ``bias_tau_s``). Between fixes the
estimate is propagated inertially (the IMU taken as perfect over one fix interval), so the position error grows
with the velocity error held since the last fix. With every sigma zero the estimate is the truth exactly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from guidance.frames import trajectory_rotation
from sim.state import PSI, THETA, FloatArray, V

IntArray = npt.NDArray[np.int64]


#: unit normals a compiled loop's draw_fixes call holds at most (2 MB): whole runs of small fleets in one call
DRAW_BLOCK_NORMALS = 1 << 18


@dataclass(frozen=True, slots=True)
class NavigationConfig:
    """The own-state sensor of every UAV, as the scenario's [navigation] table describes it."""

    rate_hz: float = 10.0
    position_sigma_m: float = 0.0
    velocity_sigma_mps: float = 0.0
    bias_sigma_m: float = 0.0
    bias_tau_s: float = 60.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.rate_hz) and self.rate_hz > 0):
            raise ValueError(f"NavigationConfig.rate_hz = {self.rate_hz} must be finite and > 0")
        for name in ("position_sigma_m", "velocity_sigma_mps", "bias_sigma_m"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"NavigationConfig.{name} = {v} must be finite and >= 0")
        if not (math.isfinite(self.bias_tau_s) and self.bias_tau_s > 0):
            raise ValueError(f"NavigationConfig.bias_tau_s = {self.bias_tau_s} must be finite and > 0")

    @property
    def noisy(self) -> bool:
        """True when some sigma is non-zero (the estimate differs from the truth)."""
        return self.position_sigma_m > 0 or self.velocity_sigma_mps > 0 or self.bias_sigma_m > 0


@dataclass(frozen=True, slots=True)
class FixDraws:
    """The fixes of guidance steps k0 .. k1 - 1 and their random numbers, drawn up front for a compiled loop.

    Per fix j: ``steps[j]`` its guidance step, ``t_s[j]`` its time [s], ``step_bias[j]`` whether the bias takes a
    Gauss-Markov step (not at the first fix); ``z[j]`` (3, n, 3) its unit normals: bias innovation, position
    noise, velocity noise (zeros where the fix draws none; the generator's sequence is that of
    :meth:`Navigation.fix`). Fix-major, so a fix's normals are one contiguous block, drawn in place.
    """

    steps: IntArray
    t_s: FloatArray
    step_bias: npt.NDArray[np.bool_]
    z: FloatArray

    def __post_init__(self) -> None:
        m = self.steps.shape[0]
        for name in ("t_s", "step_bias"):
            if getattr(self, name).shape != (m,):
                raise ValueError(f"FixDraws.{name}: shape {getattr(self, name).shape}, must be ({m},) like steps")
        if self.z.ndim != 4 or self.z.shape[0] != m or self.z.shape[1] != 3 or self.z.shape[3] != 3:
            raise ValueError(f"FixDraws.z: shape {self.z.shape}, must be ({m}, 3, n, 3)")


class Navigation:
    """Own-state estimates of ``n_uav`` UAVs; :meth:`estimate` is called once per guidance step, in time order.

    A compiled loop may add the error itself: at a step where :meth:`fix_due`, call :meth:`fix`; then the
    estimate is x + (``e_p_m`` + ``e_v_mps`` (t - ``t_fix_s``), ``e_motion``), what :meth:`estimate` returns.
    Or it takes the fixes itself: :meth:`draw_fixes` gives a stretch's fixes and random numbers (starting from
    :attr:`bias_m`), and the loop applies them as :meth:`fix` does (sim.fast_loop.nav_fix).
    """

    def __init__(self, config: NavigationConfig, n_uav: int, rng: np.random.Generator) -> None:
        self.config = config
        self._rng = rng
        self._n = n_uav
        self._period_s = 1.0 / config.rate_hz
        self._next_fix_s = 0.0
        self._fix_count = 0
        self._t_fix_s = 0.0
        # error at the last fix: position (n, 3), inertial velocity (n, 3), speed/angle errors (n, 3)
        self._e_p = np.zeros((n_uav, 3))
        self._e_v = np.zeros((n_uav, 3))
        sb = config.bias_sigma_m
        self._bias = rng.normal(0.0, sb, (n_uav, 3)) if sb > 0 else np.zeros((n_uav, 3))
        self._err = np.zeros((n_uav, 6))

    def fix_due(self, t_s: float) -> bool:
        """True when a fix falls due at ``t_s`` (then :meth:`fix` before adding the error)."""
        return t_s + 1e-9 >= self._next_fix_s

    @property
    def bias_m(self) -> FloatArray:
        """Gauss-Markov position bias (n, 3) [m] as of the last fix (drawn at start: the stationary law)."""
        return self._bias

    @property
    def e_p_m(self) -> FloatArray:
        """Position error (n, 3) at the last fix [m]; the error at t is ``e_p_m + e_v_mps (t - t_fix_s)``."""
        return self._e_p

    @property
    def e_v_mps(self) -> FloatArray:
        """Inertial velocity error (n, 3) held since the last fix [m/s]."""
        return self._e_v

    @property
    def t_fix_s(self) -> float:
        """Time of the last fix [s] (0 before the first)."""
        return self._t_fix_s

    @property
    def e_motion(self) -> FloatArray:
        """Errors (n, 3) of speed [m/s], flight-path and heading angles [rad], held since the last fix."""
        return self._err[:, 3:]

    def fix(self, t_s: float, x: FloatArray) -> None:
        """Take the fix due at ``t_s`` with the true states ``x`` (n, 6): fresh errors drawn, bias advanced."""
        cfg, rng, n = self.config, self._rng, self._n
        if cfg.bias_sigma_m > 0 and self._fix_count > 0:
            a = math.exp(-(t_s - self._t_fix_s) / cfg.bias_tau_s)
            self._bias = a * self._bias + cfg.bias_sigma_m * math.sqrt(1.0 - a * a) * rng.standard_normal((n, 3))
        if cfg.position_sigma_m > 0:
            self._e_p = self._bias + cfg.position_sigma_m * rng.standard_normal((n, 3))
        else:
            self._e_p = self._bias
        if cfg.velocity_sigma_mps > 0:
            w = cfg.velocity_sigma_mps * rng.standard_normal((n, 3))
            v, th, ps = x[:, V], x[:, THETA], x[:, PSI]
            # w along the velocity, the up-normal and the right-lateral axes -> errors of V, theta, psi
            self._err[:, 3] = w[:, 0]
            self._err[:, 4] = w[:, 1] / v
            self._err[:, 5] = -w[:, 2] / (v * np.cos(th))
            # the same error as an inertial vector: rows of C(theta, psi) are those axes
            self._e_v = np.einsum("fi,fij->fj", w, trajectory_rotation(th, ps))
        self._t_fix_s = t_s
        self._fix_count += 1
        self._next_fix_s = self._fix_count * self._period_s

    def draw_block_steps(self, stretch_steps: int) -> int:
        """Steps per :meth:`draw_fixes` call: whole stretches of ``stretch_steps``, ~DRAW_BLOCK_NORMALS at most."""
        return stretch_steps * max(1, DRAW_BLOCK_NORMALS // (9 * self._n * stretch_steps))

    def draw_fixes(self, k0: int, k1: int, dt_s: float) -> FixDraws:
        """The fixes falling due at guidance steps k0 .. k1 - 1 (step k at k dt_s), their random numbers drawn.

        Advances the fix schedule as :meth:`fix` would (fix c at the first step after the last fix with
        k dt + 1e-9 >= c / rate_hz) and draws from the generator in the same order, in one or two calls (a
        Generator's normals are one sequence whatever the call sizes); the errors are left to the caller's loop
        (sim.fast_loop.nav_fix). Stretches must come in order, each after the last.
        """
        cfg, n, c0 = self.config, self._n, self._fix_count
        # at most one fix per step, and none due after step k1 - 1 (two spare for the rounding of the bound)
        due_by_end = int(math.floor(((k1 - 1) * dt_s + 1e-9) * cfg.rate_hz)) + 1 - c0 + 2
        cnt = c0 + np.arange(max(min(k1 - k0, due_by_end), 0), dtype=np.int64)
        due = cnt * self._period_s
        first = np.ceil((due - 1e-9) / dt_s).astype(np.int64) - 2  # a step or two before the first one due
        while True:
            late = ~(first * dt_s + 1e-9 >= due)
            if not late.any():
                break
            first[late] += 1
        if first.size:
            first[0] = max(first[0], k0)
        i = np.arange(first.size, dtype=np.int64)
        steps = i + np.maximum.accumulate(first - i) if first.size else first  # each after the fix before
        steps = steps[steps < k1]
        m = steps.shape[0]
        t_s = (steps * dt_s).astype(np.float64)
        sb = cfg.bias_sigma_m > 0
        step_bias = (cnt[:m] > 0) & sb
        kinds = [r for r, on in ((0, sb), (1, cfg.position_sigma_m > 0), (2, cfg.velocity_sigma_mps > 0)) if on]
        j0 = 1 if m and c0 == 0 and sb else 0  # the first fix draws no bias step
        rng = self._rng
        if len(kinds) == 3:  # every normal drawn straight into its place (a fix's block is contiguous)
            z = np.empty((m, 3, n, 3))
            if j0:
                z[0, 0] = 0.0
                rng.standard_normal(out=z[0, 1:])
            if m > j0:
                rng.standard_normal(out=z[j0:])
        else:
            z = np.zeros((m, 3, n, 3))
            if j0 and len(kinds) > 1:
                d = rng.standard_normal((len(kinds) - 1, n, 3))
                for r_i, r in enumerate(kinds[1:]):
                    z[0, r] = d[r_i]
            if m > j0 and kinds:
                d = rng.standard_normal((m - j0, len(kinds), n, 3))
                for r_i, r in enumerate(kinds):
                    z[j0:, r] = d[:, r_i]
        if m:
            self._t_fix_s = float(t_s[-1])
            self._fix_count = c0 + m
            self._next_fix_s = self._fix_count * self._period_s
        return FixDraws(steps, t_s, step_bias, z)

    def estimate(self, t_s: float, x: FloatArray) -> FloatArray:
        """The UAVs' estimates of their own states at ``t_s`` given the true states ``x`` (n_uav, 6)."""
        if self.fix_due(t_s):
            self.fix(t_s, x)
        self._err[:, :3] = self._e_p + self._e_v * (t_s - self._t_fix_s)
        return x + self._err
