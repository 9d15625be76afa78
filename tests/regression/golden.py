"""Golden regression cases: what is flown, what is kept, how it is compared, and how a difference is reported.

Shared by ``make_golden.py`` (writes ``tests/data/golden/<case>.npz``) and ``test_golden.py`` (compares a
fresh run with it). A case is a built-in scenario, a model and overrides; the run's :class:`sim.results.SimResult`
arrays are subsampled every ``stride`` guidance steps and compared with per-array, per-column absolute
tolerances. A failure lists every array out of tolerance, worst first, with its column, UAV, time, golden and
new values and the first time the tolerance was exceeded (the idea of JSBSim's FindDifferences).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sim.results import SimResult
from sim.runner import run_scenario
from sim.scenario import load_scenario, with_overrides
from sim.state import STATE_COLUMNS

GOLDEN_DIR = Path(__file__).resolve().parents[1] / "data" / "golden"

#: column names of the 3-vector arrays
_ACCEL_COLUMNS = ("a_x_mps2", "a_y_mps2", "a_z_mps2")
_VEC_COLUMNS = ("x_m", "y_m", "z_m")


@dataclass(frozen=True)
class Tolerance:
    """Absolute tolerance of one array, one value per column (last axis) or one for all columns."""

    atol: tuple[float, ...]

    def per_column(self, n_col: int) -> np.ndarray:
        """The tolerance broadcast to ``n_col`` columns."""
        if len(self.atol) not in (1, n_col):
            raise ValueError(f"tolerance has {len(self.atol)} values for {n_col} columns")
        return np.broadcast_to(np.asarray(self.atol, dtype=float), (n_col,))


# Point-mass runs are pure float64 numpy: a refactor that only reorders floating-point operations moves them by
# ~1e-9; the tolerances leave four orders of magnitude for that, and a 1 % change of one gain (k3) exceeds them
# 100-600 fold within 0.5 s (test_golden.py checks that). x: positions m, V m/s, theta and psi rad.
POINT_MASS_TOL: dict[str, Tolerance] = {
    "x": Tolerance((1e-4, 1e-4, 1e-4, 1e-5, 1e-6, 1e-6)),
    "u_cmd_mps2": Tolerance((1e-4,)),
    "err_m": Tolerance((1e-4,)),
    "bound_lo_m": Tolerance((1e-6,)),
    "bound_up_m": Tolerance((1e-6,)),
    "p_des_m": Tolerance((1e-4,)),
}
# JSBSim runs are deterministic on one JSBSim build; the tolerances allow for a different build's floating
# point (integration, table lookups), not for a change of aircraft, autopilot or trim.
JSBSIM_TOL: dict[str, Tolerance] = {
    "x": Tolerance((0.02, 0.02, 0.02, 0.005, 2e-4, 2e-4)),
    "u_cmd_mps2": Tolerance((0.01,)),
    "err_m": Tolerance((0.02,)),
    "bound_lo_m": Tolerance((1e-6,)),
    "bound_up_m": Tolerance((1e-6,)),
    "p_des_m": Tolerance((0.02,)),
    "extra__accel_achieved_mps2": Tolerance((0.02,)),
    "extra__alpha_rad": Tolerance((2e-4,)),
    "extra__phi_rad": Tolerance((2e-4,)),
    "extra__throttle_norm": Tolerance((2e-3,)),
    "extra__elevator_norm": Tolerance((2e-3,)),
}


@dataclass(frozen=True)
class GoldenCase:
    """One golden run: built-in scenario, model, scenario overrides, subsampling stride and tolerances."""

    name: str
    scenario: str
    model: str
    overrides: dict[str, float] = field(default_factory=dict)
    stride: int = 4
    tolerances: dict[str, Tolerance] = field(default_factory=lambda: POINT_MASS_TOL)

    @property
    def path(self) -> Path:
        """Where the golden file lives."""
        return GOLDEN_DIR / f"{self.name}.npz"


CASES = (
    GoldenCase("scenario1_point_mass", "paper_scenario1", "point-mass", stride=4),
    GoldenCase("mission_point_mass", "paper_mission", "point-mass", stride=10),
    GoldenCase("scenario1_jsbsim_10s", "paper_scenario1", "jsbsim", {"scenario.duration_s": 10.0}, stride=2,
               tolerances=JSBSIM_TOL),
)
CASE_BY_NAME = {c.name: c for c in CASES}


def fly(case: GoldenCase, **more_overrides: float) -> SimResult:
    """Run the case (plus ``more_overrides``, for tests that perturb it) and return its full-rate arrays."""
    scn = with_overrides(load_scenario(case.scenario), **{**case.overrides, **more_overrides})
    return run_scenario(scn, model=case.model).result


def subsample(result: SimResult, case: GoldenCase) -> dict[str, np.ndarray]:
    """The compared arrays, every ``case.stride``-th sample (plus the last), float64; events as JSON."""
    k = np.arange(0, len(result.t_s), case.stride)
    if k[-1] != len(result.t_s) - 1:
        k = np.append(k, len(result.t_s) - 1)
    arrays: dict[str, np.ndarray] = {"t_s": result.t_s[k], "formation_index": result.formation_index[k]}
    for name in case.tolerances:
        src = result.extra[name[len("extra__"):]] if name.startswith("extra__") else getattr(result, name)
        arrays[name] = np.asarray(src, dtype=np.float64)[k]
    arrays["events_json"] = np.array(json.dumps(
        [{"t_s": e.t_s, "formation": e.formation} for e in result.events]))
    return arrays


def _columns(name: str, n_col: int) -> tuple[str, ...]:
    if name == "x":
        return STATE_COLUMNS
    if name in ("u_cmd_mps2", "extra__accel_achieved_mps2"):
        return _ACCEL_COLUMNS
    if n_col == 3:
        return _VEC_COLUMNS
    return tuple(f"col{j}" for j in range(n_col))


def _uav_label(name: str, j: int) -> str:
    """err_m and the bounds are per follower (follower j + 1); the other arrays per UAV (0 = leader)."""
    return f"follower {j + 1}" if name in ("err_m", "bound_lo_m", "bound_up_m") else f"UAV {j}"


def compare(golden: dict[str, np.ndarray], new: dict[str, np.ndarray], case: GoldenCase) -> list[str]:
    """Every difference beyond tolerance as one report line, worst (largest diff / tolerance) first; [] = same."""
    gt, nt = golden["t_s"], new["t_s"]
    if gt.shape != nt.shape:  # arrays of different lengths cannot be compared sample by sample
        return [f"t_s: the run has {len(nt)} samples ending at {nt[-1]:g} s, the golden file {len(gt)} ending at "
                f"{gt[-1]:g} s (ended early or late)"]
    problems: list[tuple[float, str]] = []
    for key in ("t_s", "formation_index"):
        if not np.array_equal(golden[key], new[key]):
            idx = int(np.argmax(golden[key] != new[key]))
            problems.append((np.inf, f"{key} differs first at sample {idx} (t = {gt[idx]:g} s): golden "
                                     f"{golden[key][idx]}, new {new[key][idx]}"))
    if str(golden["events_json"]) != str(new["events_json"]):
        problems.append((np.inf, f"formation events: golden {golden['events_json']!s}, new {new['events_json']!s}"))
    t = golden["t_s"]
    for name, tol in case.tolerances.items():
        g, n = golden[name], new[name]
        if g.shape != n.shape:
            problems.append((np.inf, f"{name}: shape {n.shape}, golden {g.shape}"))
            continue
        atol = tol.per_column(g.shape[-1]) if g.ndim == 3 else tol.per_column(1)
        d = np.abs(n - g)
        bad_nan = np.isnan(n) != np.isnan(g)
        d = np.where(np.isnan(d), np.where(bad_nan, np.inf, 0.0), d)
        ratio = d / (atol if g.ndim == 3 else atol[0])
        if not (ratio > 1.0).any():
            continue
        worst = np.unravel_index(int(np.argmax(ratio)), ratio.shape)
        first_k = int(np.flatnonzero((ratio > 1.0).reshape(len(t), -1).any(axis=1))[0])
        i_t, j = int(worst[0]), int(worst[1])
        if g.ndim == 3:
            c = int(worst[2])
            col, tol_c = _columns(name, g.shape[-1])[c], float(atol[c])
        else:
            col, tol_c = "", float(atol[0])
        label = f"{name}[{col}]" if col else name
        problems.append((float(ratio[worst]),
                         f"{label} {_uav_label(name, j)} at t = {t[i_t]:g} s: golden {g[worst]:.9g}, "
                         f"new {n[worst]:.9g}, |diff| {d[worst]:.3g} > tol {tol_c:g} ({ratio[worst]:.3g}x); "
                         f"first beyond tolerance at t = {t[first_k]:g} s"))
    problems.sort(key=lambda p: -p[0])
    return [m for _, m in problems]


def load_golden(case: GoldenCase) -> dict[str, np.ndarray]:
    """The stored arrays of a case."""
    with np.load(case.path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}
