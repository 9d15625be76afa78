"""First-order command filter of dynamic surface control, tau dX/dt + X = X_c (R18, paper (12))."""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]


class FirstOrderFilter:
    """Exact discretisation for a zero-order-held input; consistent even when tau << dt (reconstruction 2.2).

    ``step`` returns the filtered value at the start of the interval and its mean derivative over the interval.
    """

    __slots__ = ("tau_s", "value")

    def __init__(self, tau_s: float) -> None:
        if tau_s <= 0:
            raise ValueError(f"tau2_s={tau_s} must be > 0")
        self.tau_s = tau_s
        self.value: FloatArray | None = None

    def reset(self, x: FloatArray) -> None:
        """Set the filter output to x (used at t0: X2d(t0) = X2c(t0))."""
        self.value = np.array(x, dtype=float)

    def step(self, x_c: FloatArray, dt_s: float) -> tuple[FloatArray, FloatArray]:
        """Advance by dt_s with input x_c held; return (X_d at interval start, dX_d/dt over the interval)."""
        if self.value is None:
            self.reset(x_c)
        xd = self.value
        assert xd is not None
        nxt = x_c + (xd - x_c) * math.exp(-dt_s / self.tau_s)
        self.value = nxt
        return xd, (nxt - xd) / dt_s
