"""What a run will cost before it starts: steps, memory of the recorded arrays and a rough wall time.

The runner records every guidance step of every UAV in memory (state, commands, errors, envelopes) and then
post-processes them, so memory grows with steps x UAVs; a tiny ``dt_s`` or a huge fleet can exhaust the machine
long before the run ends. :func:`run_cost` estimates that from the scenario alone; validation refuses a run past
:data:`MAX_MEMORY_BYTES` or :data:`MAX_WALL_S`, and ``formflight check`` prints the estimate and warns past
:data:`WARN_WALL_S`. The coefficients are measured (README benchmarks, a 2-core machine): they are meant to be
right within a factor of about two, not exact.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

#: peak memory per guidance step [bytes]: per UAV (recorded arrays, their post-processing copies) and fixed
#: (reference samples, feed-forward rows); measured 4.9 kB/step for 7 UAVs (paper scenario 1 at dt 1 ms)
BYTES_PER_UAV_STEP, BYTES_PER_STEP = 650.0, 400.0
#: point-mass wall time per guidance step [s]: fixed part (runner, guidance) and per UAV (1000-follower bench),
#: on the numpy reference path (``scenario.kernel = "numpy"``) and on the compiled one (the default)
PM_S_PER_STEP, PM_S_PER_UAV_STEP = 150e-6, 0.5e-6
PM_COMPILED_S_PER_STEP, PM_COMPILED_S_PER_UAV_STEP = 10e-6, 0.3e-6
#: JSBSim wall time per physics step per aircraft [s], and per guidance step (runner, autopilot I/O)
JSB_S_PER_UAV_PHYSICS_STEP, JSB_S_PER_STEP = 6e-6, 150e-6
#: refuse a run whose recorded arrays would exceed this [bytes]
MAX_MEMORY_BYTES = 2e9
#: refuse a run estimated to take longer than this [s]
MAX_WALL_S = 6 * 3600.0
#: ``check`` warns past this estimated wall time [s]
WARN_WALL_S = 600.0


@dataclass(frozen=True, slots=True)
class RunCost:
    """Estimated cost of one run (``duration_s`` is a lower bound when the plan's length is not yet known)."""

    duration_s: float
    duration_is_lower_bound: bool
    steps: int
    n_uav: int
    memory_bytes: float
    wall_s: float

    def __post_init__(self) -> None:
        if self.steps < 1 or self.n_uav < 1 or not (math.isfinite(self.memory_bytes) and math.isfinite(self.wall_s)):
            raise ValueError(f"RunCost: need steps >= 1, n_uav >= 1 and finite estimates, got {self}")

    def problem(self) -> str | None:
        """Why this run is refused (one line with the fix), or None."""
        what = f"{self.steps:,} steps x {self.n_uav} UAVs"
        fix = "use a larger scenario.dt_s, a shorter scenario.duration_s or fewer followers"
        if self.memory_bytes > MAX_MEMORY_BYTES:
            return (
                f"the run would need about {self.memory_bytes / 1e9:.1f} GB of memory ({what}), more than the "
                f"{MAX_MEMORY_BYTES / 1e9:.1f} GB limit; {fix}"
            )
        if self.wall_s > MAX_WALL_S:
            return (
                f"the run would take about {self.wall_s / 3600:.0f} h ({what}), more than the "
                f"{MAX_WALL_S / 3600:.0f} h limit; {fix}"
            )
        return None

    def line(self) -> str:
        """One line for ``formflight check``."""
        at_least = "at least " if self.duration_is_lower_bound else ""
        return (
            f"cost      {at_least}{self.steps:,} steps x {self.n_uav} UAVs: memory ~{_size(self.memory_bytes)}, "
            f"wall time {_about(_duration(self.wall_s))} (rough estimate)"
        )


def run_cost(
    duration_s: float,
    dt_s: float,
    n_uav: int,
    *,
    model: str = "point-mass",
    physics_hz: float = 120.0,
    lower_bound: bool = False,
    compiled: bool = False,
) -> RunCost:
    """Estimate the steps, peak memory and wall time of flying ``n_uav`` UAVs for ``duration_s`` at ``dt_s``.

    ``compiled``: the guidance runs on the compiled path (point-mass: the fused loop; about 20x faster).
    """
    steps = int(round(duration_s / dt_s)) + 1
    memory = steps * (BYTES_PER_STEP + BYTES_PER_UAV_STEP * n_uav)
    if model == "jsbsim":
        per_step = JSB_S_PER_STEP + JSB_S_PER_UAV_PHYSICS_STEP * n_uav * max(1.0, dt_s * physics_hz)
    elif compiled:
        per_step = PM_COMPILED_S_PER_STEP + PM_COMPILED_S_PER_UAV_STEP * n_uav
    else:
        per_step = PM_S_PER_STEP + PM_S_PER_UAV_STEP * n_uav
    return RunCost(duration_s, lower_bound, steps, n_uav, memory, steps * per_step)


def _size(b: float) -> str:
    return f"{b / 1e9:.1f} GB" if b >= 1e9 else f"{b / 1e6:.0f} MB" if b >= 1e6 else f"{b / 1e3:.0f} kB"


def _about(d: str) -> str:
    return d if d.startswith("<") else f"~{d}"


def _duration(s: float) -> str:
    if s < 0.05:
        return "< 0.1 s"
    return f"{s / 3600:.1f} h" if s >= 3600 else f"{s / 60:.0f} min" if s >= 60 else f"{s:.1f} s"
