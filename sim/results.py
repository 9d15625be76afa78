"""Results as data: the arrays a run produces, saved to and loaded from a run directory.

Presentation (CSV, figures) lives in :mod:`sim.output.rundir` and :mod:`sim.output.plots`; this module only
holds arrays.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from sim.state import FloatArray

NPZ_NAME = "timeseries.npz"
SCENARIO_JSON = "scenario.resolved.json"


@dataclass(slots=True)
class SimResult:
    """Full-rate arrays of one run (T guidance steps, n UAVs, nf = n - 1 followers; row 0 is the leader).

    Attributes
    ----------
    t_s : (T,) time of each sample [s] (sample k is at k * dt_s).
    x : (T, n, 6) state, columns :data:`sim.state.STATE_COLUMNS` (paper frame).
    u_cmd_mps2 : (T, n, 3) applied (saturated) specific-force command, trajectory frame.
    u_raw_mps2 : (T, n, 3) command before saturation.
    p_des_m, v_des_mps : (T, n, 3) desired position / inertial velocity (paper frame).
    err_m : (T, nf, 3) follower position error e1 = X1 - X1c in the leader trajectory frame.
    bound_lo_m, bound_up_m : (T, nf, 3) prescribed envelope -l_down*varpi(t) and l_up*varpi(t).
    formation_index : (T,) index into ``formation_names`` of the formation commanded at each sample.
    extra : named (T, n) or (T, n, 3) telemetry arrays from the model (alpha_rad, elevator_norm, ...).
    """

    t_s: FloatArray
    x: FloatArray
    u_cmd_mps2: FloatArray
    u_raw_mps2: FloatArray
    p_des_m: FloatArray
    v_des_mps: FloatArray
    err_m: FloatArray
    bound_lo_m: FloatArray
    bound_up_m: FloatArray
    formation_index: np.ndarray
    formation_names: tuple[str, ...]
    events: list[dict[str, Any]] = field(default_factory=list)
    extra: dict[str, FloatArray] = field(default_factory=dict)

    @property
    def n_uav(self) -> int:
        """Number of UAVs including the leader."""
        return int(self.x.shape[1])

    def save_npz(self, run_dir: Path) -> Path:
        """Write every array to ``run_dir/timeseries.npz`` (compressed)."""
        path = Path(run_dir) / NPZ_NAME
        arrays: dict[str, Any] = {
            "t_s": self.t_s,
            "x": self.x,
            "u_cmd_mps2": self.u_cmd_mps2,
            "u_raw_mps2": self.u_raw_mps2,
            "p_des_m": self.p_des_m,
            "v_des_mps": self.v_des_mps,
            "err_m": self.err_m,
            "bound_lo_m": self.bound_lo_m,
            "bound_up_m": self.bound_up_m,
            "formation_index": self.formation_index,
            "formation_names": np.array(self.formation_names),
            "events_json": np.array(json.dumps(self.events)),
        }
        for k, v in self.extra.items():
            arrays[f"extra__{k}"] = v
        np.savez_compressed(path, **arrays)
        return path


def load_result(run_dir: Path | str) -> SimResult:
    """Read ``timeseries.npz`` of a run directory back into a :class:`SimResult`."""
    path = Path(run_dir) / NPZ_NAME
    if not path.is_file():
        raise FileNotFoundError(f"{path} not found: is {run_dir} a formflight run directory (formflight run --out)?")
    with np.load(path, allow_pickle=False) as z:
        extra = {k[len("extra__") :]: z[k] for k in z.files if k.startswith("extra__")}
        return SimResult(
            t_s=z["t_s"],
            x=z["x"],
            u_cmd_mps2=z["u_cmd_mps2"],
            u_raw_mps2=z["u_raw_mps2"],
            p_des_m=z["p_des_m"],
            v_des_mps=z["v_des_mps"],
            err_m=z["err_m"],
            bound_lo_m=z["bound_lo_m"],
            bound_up_m=z["bound_up_m"],
            formation_index=z["formation_index"],
            formation_names=tuple(str(s) for s in z["formation_names"]),
            events=json.loads(str(z["events_json"])),
            extra=extra,
        )


def load_resolved_scenario(run_dir: Path | str) -> dict[str, Any]:
    """The resolved scenario (every default filled in) a run was made from, as written next to its outputs."""
    return json.loads((Path(run_dir) / SCENARIO_JSON).read_text())
