"""The planner still finds its reference plans (tests/data/planner/reference_plans.npz) and they stay safe.

Reference: plans of the planner as of commit d19a8f3 (before the issue-14 speed work), made by
``tests/regression/make_planner_reference.py``. Tolerances: waypoints 1e-6 m (same lattice nodes; only float
summation order may differ), raw formations exact, cost 1e-6 m; a case that had no path must fail with the same
reason. The footprint guarantee is checked independently of the search's raster test: every leg clears the
analytic terrain for its raw formation by brute-force sampling (2 m), and the smoothed curve's re-check passes.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from planner_cases import CASES, REFERENCE_PATH, PlannerCase, case_map, plan_case

from planner.footprint import FormationShape, bruteforce_margin_m
from planner.plan import PAPER_F1_OFFSETS_M, PAPER_F2_OFFSETS_M, PAPER_KW, Plan
from planner.sparse_astar import PlanningError

SHAPES = {1: FormationShape.of(PAPER_F1_OFFSETS_M), 2: FormationShape.of(PAPER_F2_OFFSETS_M)}
WAYPOINT_TOL_M = 1e-6
COST_TOL_M = 1e-6

_PARAMS = [pytest.param(c, id=c.name) for c in CASES]


@pytest.fixture(scope="module")
def reference() -> dict[str, np.ndarray]:
    with np.load(REFERENCE_PATH) as z:
        return {k: z[k] for k in z.files}


def test_reference_file_describes_the_cases(reference: dict[str, np.ndarray]) -> None:
    """CASES edited without regenerating the file is caught here."""
    meta = json.loads(str(reference["meta_json"]))
    assert meta["cases"] == [c.name for c in CASES]


@pytest.mark.parametrize("case", _PARAMS)
def test_plan_matches_reference(case: PlannerCase, reference: dict[str, np.ndarray]) -> None:
    got = plan_case(case)
    fail_key = f"{case.name}__failure"
    if fail_key in reference:
        assert isinstance(got, PlanningError), f"{case.name}: reference had no path, now {got!r}"
        assert got.reason == str(reference[fail_key])
        return
    assert isinstance(got, Plan), f"{case.name}: no path now ({got})"
    want_wp = reference[f"{case.name}__waypoints_m"]
    assert got.waypoints_m.shape == want_wp.shape, f"{case.name}: {len(got.legs)} legs, reference {len(want_wp) - 1}"
    err = float(np.max(np.abs(got.waypoints_m - want_wp)))
    assert err <= WAYPOINT_TOL_M, f"{case.name}: waypoints differ by up to {err:.3g} m"
    raw = [leg.raw_formation for leg in got.legs]
    assert raw == reference[f"{case.name}__raw_formation"].tolist()
    assert got.cost_m == pytest.approx(float(reference[f"{case.name}__cost_m"]), abs=COST_TOL_M)
    _assert_footprint_guarantee(case, got)


def _assert_footprint_guarantee(case: PlannerCase, plan: Plan) -> None:
    """Every leg clears the analytic terrain for the formation the search guaranteed on it (R37, brute force)."""
    tm = case_map(case.map_name)
    for leg in plan.legs:
        margin = bruteforce_margin_m(
            tm,
            SHAPES[leg.raw_formation],
            np.array(leg.start_m),
            leg.theta_rad,
            leg.psi_rad,
            leg.length_m,
            PAPER_KW["safety_distance_m"],
            spacing_m=2.0,
        )
        assert margin > 0.0, f"{case.name} leg {leg.index} (F{leg.raw_formation}) margin {margin:.2f} m"
    assert plan.smoothing.clearance_ok
