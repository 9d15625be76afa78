"""Run directories: summary.json, timeseries.csv/.npz, the resolved scenario and figures, written atomically.

Written through :func:`sim.output.atomic.atomic_dir`: into a hidden sibling first, then moved into place, so a
run that fails part-way never leaves a directory that looks complete, and a re-run replaces only the files
formflight wrote (the marker's manifest), never a user's own files in the directory.
"""

from __future__ import annotations

import csv
import json
import subprocess
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

# re-exported: they lived here before sim.output.atomic
from sim.output.atomic import MARKER as MARKER
from sim.output.atomic import OutputError as OutputError
from sim.output.atomic import atomic_dir as atomic_dir
from sim.output.atomic import check_out_dir as check_out_dir
from sim.results import SCENARIO_JSON, SimResult
from sim.state import STATE_COLUMNS

if TYPE_CHECKING:
    from sim.runner import RunOutput
    from sim.scenario import Scenario

SUMMARY_JSON = "summary.json"
TIMESERIES_CSV = "timeseries.csv"
MANIFEST_JSON = "manifest.json"


def git_sha() -> str | None:
    """Commit of the formflight checkout, if it is one."""
    try:
        root = Path(__file__).resolve().parent.parent
        out = subprocess.run(
            ["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5, check=False
        )
        return out.stdout.strip() or None
    except (OSError, subprocess.SubprocessError):
        return None


def manifest() -> dict[str, Any]:
    """Versions and commit that made an output (for reproducibility)."""
    import platform
    from importlib import metadata

    def ver(pkg: str) -> str | None:
        try:
            return metadata.version(pkg)
        except metadata.PackageNotFoundError:
            return None

    return {
        "formflight": ver("formflight"),
        "git_sha": git_sha(),
        "python": platform.python_version(),
        "numpy": ver("numpy"),
        "scipy": ver("scipy"),
        "jsbsim": ver("jsbsim"),
        "pymavlink": ver("pymavlink"),
        "numba": ver("numba"),
    }


def run_manifest(scn: Scenario) -> dict[str, Any]:
    """What a run was flown with beyond the scenario: the guidance path taken and, 6-DOF, the autopilot file.

    ``kernel`` is ``scenario.kernel`` resolved ("auto" -> "numba" or "numpy"); a 6-DOF run records the
    aircraft's autopilot configuration (path and SHA-256), which an ``aircraft setup`` may have rewritten, and the
    rates its loops flew at (the outer one resolved from its default).
    """
    import hashlib

    from sim.runner import use_kernel

    out: dict[str, Any] = {"kernel": "numba" if use_kernel(scn) else "numpy"}
    if scn.scenario.model == "jsbsim":
        from sim.models.defaults import default_outer_hz
        from sim.models.jsbsim.loading import resolve_aircraft

        j = scn.jsbsim
        xml_dir, config = resolve_aircraft(j.aircraft, j.aircraft_dirs)
        out["aircraft"] = {
            "name": j.aircraft,
            "xml": str(xml_dir / j.aircraft / f"{j.aircraft}.xml"),
            "autopilot_config": str(config),
            "autopilot_config_sha256": hashlib.sha256(config.read_bytes()).hexdigest(),
            "autopilot": j.autopilot,
            # the loops' rates as flown (outer_hz resolved when the scenario leaves it to the default)
            "autopilot_hz": j.autopilot_hz,
            "outer_hz": default_outer_hz(j.autopilot_hz) if j.outer_hz is None else j.outer_hz,
        }
    return out


def write_json(path: Path, data: Any) -> None:
    """JSON with a trailing newline (NaN written as null)."""
    path.write_text(json.dumps(_clean(data), indent=2) + "\n")


def _clean(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_clean(v) for v in obj]
    if isinstance(obj, float) and not np.isfinite(obj):
        return None
    if isinstance(obj, np.generic):
        return _clean(obj.item())
    return obj


def write_timeseries_csv(path: Path, res: SimResult, every: int) -> None:
    """One row per UAV per sample (every ``every``-th step): state, commands, errors, envelope, telemetry."""
    extra_cols: list[tuple[str, str, int | None]] = []
    for name, arr in res.extra.items():
        if arr.ndim == 3:
            unit = "m" if name.endswith("_m") else "mps2"  # rel_est_err_m -> rel_est_err_x_m
            extra_cols += [(f"{name.removesuffix('_' + unit)}_{ax}_{unit}", name, i) for i, ax in enumerate("xyz")]
        else:
            extra_cols.append((name, name, None))
    head = ["t_s", "id", "role", "formation", *STATE_COLUMNS, "ax_cmd_mps2", "ay_cmd_mps2", "az_cmd_mps2"]
    head += ["e_x_m", "e_y_m", "e_z_m"]
    head += [f"bound_{s}_{ax}_m" for ax in "xyz" for s in ("lo", "up")]
    head += [c[0] for c in extra_cols]
    n = res.n_uav
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(head)
        for k in range(0, res.t_s.shape[0], every):
            t = f"{res.t_s[k]:.4f}"
            form = res.formation_names[res.formation_index[k]] if res.formation_index[k] >= 0 else ""
            for i in range(n):
                row: list[Any] = [t, i, "leader" if i == 0 else "follower", form]
                row += [f"{v:.10g}" for v in res.x[k, i]]
                row += [f"{v:.10g}" for v in res.u_cmd_mps2[k, i]]
                if i == 0:
                    row += [""] * 9
                else:
                    e, lo, up = res.err_m[k, i - 1], res.bound_lo_m[k, i - 1], res.bound_up_m[k, i - 1]
                    row += [f"{v:.10g}" for v in e]
                    row += [f"{v:.10g}" for ax in range(3) for v in (lo[ax], up[ax])]
                for _, name, comp in extra_cols:
                    arr = res.extra[name]
                    v = arr[k, i] if comp is None else arr[k, i, comp]
                    row.append("" if not np.isfinite(v) else f"{v:.10g}")
                w.writerow(row)


def write_run_dir(
    out_dir: Path | str,
    run: RunOutput,
    *,
    figures: bool = True,
    companion: RunOutput | None = None,
    extra_files: dict[str, Any] | None = None,
    summary_extra: dict[str, Any] | None = None,
) -> Path:
    """Write a finished run to ``out_dir`` atomically; summary.json is ``run.summary.to_json()`` plus ``figures``.

    ``companion`` is an optional second RunOutput with the other controller, used for the PPFC-vs-DSFC figure.
    ``summary_extra`` adds top-level keys to summary.json (``formflight guide`` adds its ``guide`` record).
    """
    scn = run.scenario

    def fill(tmp: Path) -> None:
        every = int(round(scn.output.sample_dt_s / scn.scenario.dt_s))
        write_timeseries_csv(tmp / TIMESERIES_CSV, run.result, every)
        run.result.save_npz(tmp)
        write_json(tmp / SCENARIO_JSON, scn.resolved_dump())
        write_json(tmp / MANIFEST_JSON, {**manifest(), **run_manifest(scn)})
        if run.mission.plan is not None:
            write_json(tmp / "plan.json", run.mission.plan.to_json_dict())
        for name, data in (extra_files or {}).items():
            write_json(tmp / name, data)
        summary = run.summary.to_json()
        summary.update(summary_extra or {})
        if figures:
            from sim.output.plots import run_figures

            summary["figures"] = run_figures(tmp, run, companion)
        write_json(tmp / SUMMARY_JSON, summary)

    return atomic_dir(Path(out_dir), fill)
