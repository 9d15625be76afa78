"""Generic fixed-step integrator, separate from the dynamics it integrates."""

from __future__ import annotations

from collections.abc import Callable
from typing import TypeVar

from sim.state import FloatArray

P = TypeVar("P")
Rhs = Callable[[FloatArray, FloatArray, P], FloatArray]


def rk4_step(f: Rhs[P], x: FloatArray, u: FloatArray, dt_s: float, p: P) -> FloatArray:
    """One classical Runge-Kutta step of dx/dt = f(x, u, p) with u held (zero-order hold) over dt_s."""
    k1 = f(x, u, p)
    k2 = f(x + (0.5 * dt_s) * k1, u, p)
    k3 = f(x + (0.5 * dt_s) * k2, u, p)
    k4 = f(x + dt_s * k3, u, p)
    return x + (dt_s / 6.0) * (k1 + 2.0 * (k2 + k3) + k4)
