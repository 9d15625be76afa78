"""Prescribed-performance formation controller (PPFC, reconstruction section 2, paper (5)-(14)).

Virtual control  X2c = -F1 + dX1c/dt + Lambda e1 - k1 R^-1 eps - k2 R eps                    (R17)
filter           tau2 dX2d/dt + X2d = X2c                                                     (R18)
control law      u = G2^T (-F2 + dX2d/dt - k3 e2 [- R eps])                                   (R21)
The dynamic-surface baseline (DSFC, R23) shares the filter and the control law; only X2c differs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
import numpy.typing as npt

from guidance.filters import FirstOrderFilter
from guidance.performance import Funnel, FunnelParams, transform
from guidance.relative import RelativeState, follower_force_from_leader_axes

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class PpfcParams:
    """PPFC gains (paper: k1 = 0.1, k2 = 5e-5, k3 = 3; tau2 = 0.1 s is the reconstruction's [G] choice).

    k2 is applied as the optional nonlinear damping -k2 R eps; the reconstruction found it has no effect.
    cross_term adds the backstepping term -R eps to u (default off to match the paper's 6.65 s).
    funnel_reset re-opens a channel's envelope at its current error, with the same decay p, when the error
    leaves it (2.2 b). On by default: an error pushed out by saturation or autopilot lag otherwise stays
    outside a funnel that keeps shrinking, and the follower limit-cycles (on both models).
    barrier_limit_mps bounds the barrier terms k1 R^-1 eps + k2 R eps of X2c per channel. The log barrier
    grows without bound at the envelope edge (outside it lambda is clamped 1e-9 inside, which made these terms
    1e5-1e9 m/s and every command a saturated bang-bang); clipped, the controller pushes the error back at
    most this fast, continuously across the edge. 5 m/s lies above what the built-in scenarios use (<= 4.5).
    """

    funnel: FunnelParams = field(default_factory=FunnelParams)
    k1: float = 0.1
    k2: float = 5e-5
    k3_per_s: float = 3.0
    tau2_s: float = 0.1
    cross_term: bool = False
    funnel_reset: bool = True
    barrier_limit_mps: float = 5.0

    def __post_init__(self) -> None:
        if self.k1 <= 0 or self.k3_per_s <= 0 or self.k2 < 0:
            raise ValueError("PPFC gains need k1 > 0, k3_per_s > 0, k2 >= 0")
        if self.tau2_s <= 0:
            raise ValueError(f"tau2_s={self.tau2_s} must be > 0")
        if not 0 < self.barrier_limit_mps < math.inf:
            raise ValueError(f"barrier_limit_mps={self.barrier_limit_mps} must be finite and > 0")


@dataclass(frozen=True, slots=True)
class DsfcParams:
    """Dynamic-surface baseline gains (R23). Preset "paper-like": k1 = 1.5 1/s, tau2 = 1.5 s (a fit, [G])."""

    k1_per_s: float = 1.5
    k3_per_s: float = 3.0
    tau2_s: float = 1.5
    cross_term: bool = False

    def __post_init__(self) -> None:
        if self.k1_per_s <= 0 or self.k3_per_s <= 0 or self.tau2_s <= 0:
            raise ValueError("DSFC needs k1_per_s > 0, k3_per_s > 0, tau2_s > 0")


@dataclass(frozen=True, slots=True)
class ControlOutput:
    """One guidance step for nf followers: raw command u (nf, 3), error e1 (nf, 3), clamped-channel mask."""

    u_mps2: FloatArray
    e1_m: FloatArray
    clamped: np.ndarray
    varpi_m: FloatArray | None = None  # PPFC envelope at this step (reused by the runner)


class FormationController(Protocol):
    """Common interface of PPFC and DSFC, used by the runner."""

    name: str

    def command_formation(self, t_s: float, slots_m: FloatArray, rel: RelativeState) -> None:
        """Switch the commanded slots X1c (nf, 3) at t_s (restarts the filter and, for PPFC, the funnel)."""
        ...

    def step(self, t_s: float, dt_s: float, rel: RelativeState) -> ControlOutput:
        """Commands for the interval [t_s, t_s + dt_s)."""
        ...


class _Cascade:
    """Shared second stage: filter X2c, e2 = X2 - X2d, u = G2^T(-F2 + dX2d/dt - k3 e2 - cross)."""

    def __init__(self, k3_per_s: float, tau2_s: float) -> None:
        self.k3 = k3_per_s
        self.filter = FirstOrderFilter(tau2_s)
        self.slots_m: FloatArray | None = None

    def _finish(self, x2c: FloatArray, dt_s: float, rel: RelativeState, cross: FloatArray | None) -> FloatArray:
        x2d, x2d_dot = self.filter.step(x2c, dt_s)
        w = x2d_dot - rel.f2_mps2 - self.k3 * (rel.x2_mps - x2d)
        if cross is not None:
            w = w - cross
        return follower_force_from_leader_axes(w, rel)

    def _slots(self) -> FloatArray:
        if self.slots_m is None:
            raise RuntimeError("command_formation() must be called before step()")
        return self.slots_m


class PpfcController(_Cascade):
    """PPFC for nf followers x 3 axes; the envelope is restarted at every formation command."""

    name = "ppfc"

    def __init__(self, params: PpfcParams) -> None:
        super().__init__(params.k3_per_s, params.tau2_s)
        self.params = params
        self.funnel: Funnel | None = None
        #: channel re-openings done by the funnel reset (0 unless ``funnel_reset`` and a bound was hit)
        self.n_resets = 0

    def command_formation(self, t_s: float, slots_m: FloatArray, rel: RelativeState) -> None:
        """New slots; funnel opened at e(t0) = X1 - X1c, filter re-initialised to X2c(t0) at the next step."""
        self.slots_m = np.array(slots_m, dtype=float)
        self.funnel = Funnel.start(rel.x1_m - self.slots_m, t_s, self.params.funnel)
        self.filter.value = None

    def step(self, t_s: float, dt_s: float, rel: RelativeState) -> ControlOutput:
        """R15-R21 for every follower and axis."""
        funnel = self.funnel
        assert funnel is not None, "command_formation() must be called before step()"
        e1 = rel.x1_m - self._slots()
        varpi, varpi_dot = funnel.varpi(t_s)
        eps, r, clamped = transform(e1, varpi, funnel)
        if self.params.funnel_reset and clamped.any():
            funnel.restart_channels(clamped, e1, t_s)
            self.n_resets += int(clamped.sum())
            varpi, varpi_dot = funnel.varpi(t_s)
            eps, r, _ = transform(e1, varpi, funnel)
        p = self.params
        lim = p.barrier_limit_mps
        follow = -rel.f1_mps + (varpi_dot / varpi) * e1
        barrier_1, barrier_2 = p.k1 * eps / r, p.k2 * r * eps
        x2c = follow - barrier_1 - barrier_2  # (this order keeps the unclipped values bit-identical)
        over = np.abs(barrier_1 + barrier_2) > lim
        if over.any():
            x2c = np.where(over, follow - np.copysign(lim, eps), x2c)
        # the cross term R eps [m/s^2] is bounded like the barrier: at most what k3 makes of lim
        cross = np.clip(r * eps, -lim * p.k3_per_s, lim * p.k3_per_s) if p.cross_term else None
        return ControlOutput(self._finish(x2c, dt_s, rel, cross), e1, clamped, varpi)


class DsfcController(_Cascade):
    """Dynamic-surface formation controller, the paper's baseline: X2c = -F1 + dX1c/dt - k1 e1 (R23)."""

    name = "dsfc"

    def __init__(self, params: DsfcParams) -> None:
        super().__init__(params.k3_per_s, params.tau2_s)
        self.params = params

    def command_formation(self, t_s: float, slots_m: FloatArray, rel: RelativeState) -> None:
        """New slots; the filter restarts at X2c."""
        self.slots_m = np.array(slots_m, dtype=float)
        self.filter.value = None

    def step(self, t_s: float, dt_s: float, rel: RelativeState) -> ControlOutput:
        """R23 then the shared filter and control law."""
        e1 = rel.x1_m - self._slots()
        x2c = -rel.f1_mps - self.params.k1_per_s * e1
        cross = e1 if self.params.cross_term else None
        return ControlOutput(self._finish(x2c, dt_s, rel, cross), e1, np.zeros(e1.shape, dtype=bool))
