"""The planner still finds its reference plans (tests/data/planner/reference_plans.npz) and they stay safe.

Reference: plans of the planner with its machine-independent tie order (the open list pops equal ranks in
front order; before, np.argpartition's CPU-dependent order: 7 of the 22 cases were other paths, 6 of equal cost,
random2_c0 now 2.8 m cheaper), made by ``tests/regression/make_planner_reference.py``. Tolerances: waypoints
1e-6 m (same lattice nodes; only float summation order may differ), raw formations exact, cost 1e-6 m; a case
that had no path must fail with the same reason. The footprint guarantee is checked independently of the
search's raster test: every leg clears the analytic terrain for its raw formation by brute-force sampling (2 m),
and the smoothed curve's re-check passes.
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


#: the SIMD levels numpy dispatches to on x86 (newest first); disabling the newer ones forces older code paths
_X86_LEVELS = ("AVX512_ICL", "X86_V4", "X86_V3")


def _disable_sets() -> list[str]:
    from numpy._core._multiarray_umath import __cpu_dispatch__, __cpu_features__

    have = [f for f in _X86_LEVELS if f in __cpu_dispatch__ and __cpu_features__.get(f)]
    return [" ".join(have[: i + 1]) for i in range(len(have))]


@pytest.mark.parametrize("disabled", _disable_sets() or [pytest.param("", marks=pytest.mark.skip("no x86 SIMD"))])
def test_plans_do_not_depend_on_the_cpu(disabled: str, reference: dict[str, np.ndarray], tmp_path) -> None:
    """With numpy's newer SIMD paths disabled (as on an older CPU) the tie-heavy cases plan the same paths.

    np.argpartition's order among tied ranks depended on them (7 of these 22 cases changed); the open list now
    selects in a machine-independent order, so a campaign's workers agree whatever CPUs they run on.
    """
    import os
    import subprocess
    import sys
    from pathlib import Path

    names = ["default_c250", "default_c400", "random1_c0", "random2_c0", "random3_c300"]
    out = tmp_path / "wp.npz"
    code = (
        "import sys, numpy as np; sys.path.insert(0, sys.argv[1]); from planner_cases import CASES, plan_case; "
        "names = sys.argv[3].split(','); "
        "np.savez(sys.argv[2], **{c.name: plan_case(c).waypoints_m for c in CASES if c.name in names})"
    )
    env = {**os.environ, "NPY_DISABLE_CPU_FEATURES": disabled}
    proc = subprocess.run([sys.executable, "-c", code, str(Path(__file__).parent), str(out), ",".join(names)],
                          env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    with np.load(out) as z:
        for name in names:
            assert np.array_equal(z[name].shape, reference[f"{name}__waypoints_m"].shape), name
            assert float(np.max(np.abs(z[name] - reference[f"{name}__waypoints_m"]))) <= WAYPOINT_TOL_M, name
