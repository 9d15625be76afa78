"""Regenerate the planner's reference plans in tests/data/planner/reference_plans.npz (only on purpose).

``tests/regression/test_planner_reference.py`` checks that the sparse A* still finds these plans (waypoints,
per-leg raw formations, cost) on the default map, other costs and start/goal pairs, random 2 km maps and the
20 km benchmark map. Regenerate only when a planner change that moves the paths is intended, and say why in
the commit message.

    python tests/regression/make_planner_reference.py
"""

from __future__ import annotations

import json
import subprocess
import sys
from datetime import UTC, datetime

import numpy as np
from planner_cases import CASES, REFERENCE_PATH, plan_case

from planner.sparse_astar import PlanningError


def _git_head() -> str:
    try:
        return subprocess.run(
            ["git", "rev-parse", "HEAD"], capture_output=True, text=True, check=True, cwd=REFERENCE_PATH.parent
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def main() -> int:
    """Plan every case and store its waypoints, raw formations and cost."""
    arrays: dict[str, np.ndarray] = {}
    for case in CASES:
        p = plan_case(case)
        if isinstance(p, PlanningError):
            arrays[f"{case.name}__failure"] = np.array(p.reason)
            print(f"{case.name}: no path ({p.reason}): {p}")
            continue
        arrays[f"{case.name}__waypoints_m"] = p.waypoints_m
        arrays[f"{case.name}__raw_formation"] = np.array([leg.raw_formation for leg in p.legs], dtype=np.int64)
        arrays[f"{case.name}__cost_m"] = np.array(p.cost_m)
        print(
            f"{case.name}: {len(p.legs)} legs, length {p.length_m:.2f} m, cost {p.cost_m:.2f} m, "
            f"{p.n_f2_legs} F2 legs, {p.expansions} expansions"
        )
    meta = {
        "git_head": _git_head(),
        "created_utc": datetime.now(UTC).isoformat(timespec="seconds"),
        "numpy": np.__version__,
        "cases": [c.name for c in CASES],
    }
    REFERENCE_PATH.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(REFERENCE_PATH, meta_json=np.array(json.dumps(meta)), **arrays)  # type: ignore[arg-type]
    print(f"{REFERENCE_PATH}: {len(CASES)} cases")
    return 0


if __name__ == "__main__":
    sys.exit(main())
