"""Prescribed performance: the shrinking envelope, the error transformation and the decay-rate bound.

varpi(t) = (varpi0 - varpi_inf) exp(-p (t - t0)) + varpi_inf                               (R11, paper (5))
-l_down varpi < e < l_up varpi, l_up/l_down chosen by the sign of e(t0)                    (R12, paper (6))
eps = 0.5 ln[(lambda + l_down) / (l_up - lambda)], lambda = e / varpi                       (R14, paper (8))
r = d eps / d e = 1/(2 varpi) [1/(lambda + l_down) + 1/(l_up - lambda)]                     (R16)
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]

#: lambda is kept this far inside (-l_down, l_up) before the log (reconstruction 2.2).
LAMBDA_MARGIN = 1e-9


@dataclass(frozen=True, slots=True)
class FunnelParams:
    """Envelope parameters (paper values as defaults).

    varpi0_factor: varpi0 = factor * |e(t0)|; varpi_inf_m: steady bound; p_per_s: p;
    l_up, l_down: bound scalings for e(t0) > 0 (mirrored for e(t0) < 0);
    varpi0_min_m: varpi0 for channels whose |e(t0)| <= varpi_inf_m, with l_up = l_down = 1 (reconstruction [G]).
    """

    varpi0_factor: float = 1.5
    varpi_inf_m: float = 0.1
    p_per_s: float = 0.6
    l_up: float = 1.0
    l_down: float = 0.01
    varpi0_min_m: float = 1.5

    def __post_init__(self) -> None:
        if self.varpi0_factor <= 1.0:
            raise ValueError(
                f"varpi0_factor={self.varpi0_factor} must be > 1 so the initial error starts inside the envelope"
            )
        if self.varpi_inf_m <= 0:
            raise ValueError(f"varpi_inf_m={self.varpi_inf_m} must be > 0")
        if self.p_per_s <= 0:
            raise ValueError(f"p_per_s={self.p_per_s} must be > 0")
        if not (0 < self.l_down <= self.l_up):
            raise ValueError(f"need 0 < l_down ({self.l_down}) <= l_up ({self.l_up})")
        if self.varpi0_min_m <= self.varpi_inf_m:
            raise ValueError(
                f"varpi0_min_m={self.varpi0_min_m} must exceed varpi_inf_m={self.varpi_inf_m}"
            )


@dataclass(slots=True)
class Funnel:
    """Per-channel envelope state for nf followers x 3 axes; restarted at every formation command."""

    varpi0_m: FloatArray
    l_up: FloatArray
    l_down: FloatArray
    t0_s: FloatArray
    params: FunnelParams

    @classmethod
    def start(cls, e0_m: FloatArray, t0_s: float, params: FunnelParams) -> Funnel:
        """Open a funnel at the current errors e0 (nf, 3) (R12)."""
        e0 = np.asarray(e0_m, dtype=float)
        big = np.abs(e0) > params.varpi_inf_m
        varpi0 = np.where(big, params.varpi0_factor * np.abs(e0), params.varpi0_min_m)
        pos = e0 >= 0
        l_up = np.where(big, np.where(pos, params.l_up, params.l_down), 1.0)
        l_down = np.where(big, np.where(pos, params.l_down, params.l_up), 1.0)
        return cls(varpi0, l_up, l_down, np.full(e0.shape, float(t0_s)), params)

    def restart_channels(self, mask: np.ndarray, e_m: FloatArray, t_s: float) -> None:
        """Re-open the channels in ``mask`` at their current error (the optional "funnel reset", 2.2 b)."""
        fresh = Funnel.start(e_m, t_s, self.params)
        for name in ("varpi0_m", "l_up", "l_down", "t0_s"):
            getattr(self, name)[mask] = getattr(fresh, name)[mask]

    def varpi(self, t_s: float) -> tuple[FloatArray, FloatArray]:
        """Envelope varpi(t) and its rate (nf, 3) [m, m/s]."""
        inf = self.params.varpi_inf_m
        decay = (self.varpi0_m - inf) * np.exp(-self.params.p_per_s * (t_s - self.t0_s))
        return decay + inf, -self.params.p_per_s * decay

    def bounds(self, t_s: float, varpi_m: FloatArray | None = None) -> tuple[FloatArray, FloatArray]:
        """Lower and upper bounds (-l_down varpi, l_up varpi) at t, each (nf, 3) [m]."""
        w = self.varpi(t_s)[0] if varpi_m is None else varpi_m
        return -self.l_down * w, self.l_up * w


def transform(e_m: FloatArray, varpi_m: FloatArray, funnel: Funnel) -> tuple[FloatArray, FloatArray, np.ndarray]:
    """Transformed error eps, gain r = d eps / d e and the mask of channels whose lambda had to be clamped."""
    raw = e_m / varpi_m
    lam = np.minimum(np.maximum(raw, LAMBDA_MARGIN - funnel.l_down), funnel.l_up - LAMBDA_MARGIN)
    clamped = lam != raw
    a = lam + funnel.l_down
    b = funnel.l_up - lam
    eps = 0.5 * np.log(a / b)
    r = (0.5 / varpi_m) * (1.0 / a + 1.0 / b)
    return eps, r, clamped


PBound = Literal["paper", "natural"]


def min_decay_rate_per_s(
    varpi0_m: float, varpi_inf_m: float, ts_s: float, delta: float, e0_m: float, formula: PBound = "paper"
) -> float:
    """Smallest p that forms the formation within T_s (reconstruction section 4).

    ``natural`` (R24): varpi(T_s) <= delta |e0|, p >= ln[(varpi0 - varpi_inf)/(delta |e0| - varpi_inf)] / T_s,
    which needs delta |e0| > varpi_inf. ``paper`` (R25): p >= ln[(varpi0 - varpi_inf)/varpi_inf] / T_s, which
    reproduces the paper's 0.57 exactly. Raises ValueError when the natural bound cannot be met at all.
    """
    if ts_s <= 0:
        raise ValueError(f"ts_s={ts_s} must be > 0")
    if varpi0_m <= varpi_inf_m:
        return 0.0
    if formula == "paper":
        return math.log((varpi0_m - varpi_inf_m) / varpi_inf_m) / ts_s
    target = delta * abs(e0_m) - varpi_inf_m
    if target <= 0:
        raise ValueError(
            f"natural p bound needs delta*|e0| = {delta * abs(e0_m):.3g} m > varpi_inf_m = {varpi_inf_m} m; "
            "lower varpi_inf_m, raise delta, or use p_bound = 'paper'"
        )
    return max(0.0, math.log((varpi0_m - varpi_inf_m) / target) / ts_s)
