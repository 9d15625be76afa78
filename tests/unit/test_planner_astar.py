"""Sparse A* planner: paper example (gap vs detour), constraints on every leg, monotonicity in c, failures."""

from __future__ import annotations

import functools
import math
from collections import Counter

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from planner.footprint import FormationShape, bruteforce_margin_m
from planner.maps import random_map
from planner.plan import (
    PAPER_F1_OFFSETS_M,
    PAPER_F2_OFFSETS_M,
    PAPER_KW,
    Plan,
    PlannerConfig,
    plan_leader_path,
    plan_paper_example,
)
from planner.sparse_astar import REASONS, PlanningError
from planner.terrain import Cylinder, TerrainMap, default_map

F1 = FormationShape.of(PAPER_F1_OFFSETS_M)
F2 = FormationShape.of(PAPER_F2_OFFSETS_M)
GAP_CENTRE = np.array([1000.0, 1000.0])


@functools.lru_cache(maxsize=8)
def _paper(c: float) -> Plan:
    return plan_paper_example(cfg=PlannerConfig(cost_c_m=c))


def _passes_gap(plan: Plan) -> bool:
    """True when some leg passes within 60 m of the gap centre (between the two cylinders)."""
    for leg in plan.legs:
        a, b = np.array(leg.start_m)[[0, 2]], np.array(leg.end_m)[[0, 2]]
        t = np.clip(np.dot(GAP_CENTRE - a, b - a) / np.dot(b - a, b - a), 0, 1)
        if np.linalg.norm(a + t * (b - a) - GAP_CENTRE) < 60.0:
            return True
    return False


def test_c0_goes_through_the_gap_with_f2() -> None:
    p = _paper(0.0)
    assert _passes_gap(p)
    assert p.n_f2_legs >= 1
    assert [leg.raw_formation for leg in p.legs] == [1, 1, 1, 2, 1, 1, 1]  # reconstruction prototype
    assert p.length_m == pytest.approx(2828.4, abs=1.0)
    # F2 commanded at the start of the leg before the gap leg (20 s), F1 at the end of the gap leg (40 s)
    assert [f for _, f in p.formation_commands] == [2, 1]
    assert [t for t, _ in p.formation_commands] == pytest.approx([20.0, 40.0], abs=0.1)


def test_c400_detours_in_f1() -> None:
    p = _paper(400.0)
    assert not _passes_gap(p)
    assert p.n_f2_legs == 0
    assert p.formation_commands == ()
    assert 3000.0 < p.length_m < 3400.0


def test_length_ratio_within_paper_band() -> None:
    ratio = _paper(0.0).length_m / _paper(400.0).length_m
    assert 0.80 <= ratio <= 0.92  # paper 0.859, reconstruction prototype 0.891


def test_increasing_c_never_increases_f2_legs() -> None:
    counts = [_paper(c).n_f2_legs for c in (0.0, 100.0, 200.0, 400.0)]
    assert all(a >= b for a, b in zip(counts, counts[1:], strict=False))
    assert counts[0] >= 1 and counts[-1] == 0


def _assert_constraints(plan: Plan, terrain: TerrainMap, cfg: PlannerConfig, r_safe: float) -> None:
    eps = 1e-6
    prev_th = cfg.theta0_rad
    prev_ps = plan.psi0_rad
    for leg in plan.legs:
        p0, p1 = np.array(leg.start_m), np.array(leg.end_m)
        d = p1 - p0
        th = math.asin(d[1] / np.linalg.norm(d))
        ps = math.atan2(-d[2], d[0])
        assert abs(th) <= cfg.theta_max_rad + eps
        assert abs(th - prev_th) <= plan.dtheta_step_rad + eps
        assert abs((ps - prev_ps + math.pi) % (2 * math.pi) - math.pi) <= plan.dpsi_step_rad + eps
        assert np.linalg.norm(d) <= plan.step_m * cfg.goal_radius_factor + eps
        for q in (p0, p1):
            assert terrain.x_range_m[0] - eps <= q[0] <= terrain.x_range_m[1] + eps
            assert terrain.z_range_m[0] - eps <= q[2] <= terrain.z_range_m[1] + eps
            assert q[1] <= cfg.y_max_m + eps
        shape = F1 if leg.raw_formation == 1 else F2
        margin = bruteforce_margin_m(terrain, shape, p0, th, ps, float(np.linalg.norm(d)), r_safe, spacing_m=2.5)
        assert margin > 0.0, f"leg {leg.index} pierces the terrain by {-margin:.2f} m"
        prev_th, prev_ps = th, ps
    assert plan.legs[-1].raw_formation == 1
    assert np.allclose(plan.waypoints_m[0], cfg.start_m) and np.allclose(plan.waypoints_m[-1], cfg.goal_m)


@pytest.mark.parametrize("c", [0.0, 400.0])
def test_paper_plans_satisfy_constraints(c: float) -> None:
    _assert_constraints(_paper(c), default_map(), PlannerConfig(cost_c_m=c), PAPER_KW["safety_distance_m"])


def _random_map_outcomes(max_examples: int, derandomize: bool) -> Counter[str]:
    """Plan on hypothesis-drawn random maps; check every leg of each plan; count plans and failure reasons.

    A planning failure is an outcome (counted by reason), not a pass: the callers assert how many really planned.
    """
    outcomes: Counter[str] = Counter()

    @settings(max_examples=max_examples, derandomize=derandomize, database=None, deadline=None,
              suppress_health_check=[HealthCheck.too_slow])
    @given(seed=st.integers(0, 10_000), c=st.sampled_from([0.0, 400.0]))
    def prop(seed: int, c: float) -> None:
        tm = random_map(
            np.random.default_rng(seed),
            size_m=2000.0,
            n_obstacles=6,
            cylinder_fraction=0.5,
            clear_points_m=((0.0, 0.0), (2000.0, 2000.0)),
            clear_radius_m=200.0,
        )
        cfg = PlannerConfig(cost_c_m=c, max_expansions=6000, footprint_raster_m=5.0, closed_xyz_m=40.0)
        try:
            plan = plan_leader_path(tm, cfg, f1_offsets_m=PAPER_F1_OFFSETS_M, f2_offsets_m=PAPER_F2_OFFSETS_M,
                                    **PAPER_KW)
        except PlanningError as exc:
            assert exc.reason in {"blocked", "expansion_limit"}, exc
            outcomes[exc.reason] += 1
            return
        _assert_constraints(plan, tm, cfg, PAPER_KW["safety_distance_m"])
        outcomes["planned"] += 1

    prop()
    return outcomes


def test_random_map_plans_satisfy_constraints() -> None:
    """Property: on random maps every planned leg respects turn, climb, bounds and footprint clearance.

    Measured over 208 maps of this generator: 199 plan, 6 blocked, 3 hit the expansion limit. The default run
    draws a fixed set of 8 (derandomized): at least 6 of them must plan, so the property is really exercised.
    """
    outcomes = _random_map_outcomes(8, derandomize=True)
    assert sum(outcomes.values()) == 8 and outcomes["planned"] >= 6, outcomes


@pytest.mark.slow
def test_random_map_plans_satisfy_constraints_long() -> None:
    """The same property on 80 freshly drawn maps; at least 85 % must plan (measured 96 %)."""
    outcomes = _random_map_outcomes(80, derandomize=False)
    assert outcomes["planned"] >= 0.85 * sum(outcomes.values()), outcomes


def _plan(tm: TerrainMap, **kw: object) -> Plan:
    return plan_leader_path(
        tm,
        PlannerConfig(**kw),
        f1_offsets_m=PAPER_F1_OFFSETS_M,  # type: ignore[arg-type]
        f2_offsets_m=PAPER_F2_OFFSETS_M,
        **PAPER_KW,
    )


def _reason(tm: TerrainMap, **kw: object) -> PlanningError:
    with pytest.raises(PlanningError) as info:
        _plan(tm, **kw)
    err = info.value
    assert err.reason in REASONS
    assert "\n" not in str(err) and len(str(err)) > 20
    return err


def test_start_inside_cylinder() -> None:
    tm = TerrainMap(base=None, cylinders=(Cylinder(20.0, 20.0, 50.0, 300.0),))
    assert _reason(tm).reason == "start_in_terrain"


def test_goal_inside_cylinder() -> None:
    tm = TerrainMap(base=None, cylinders=(Cylinder(1980.0, 1980.0, 50.0, 300.0),))
    assert _reason(tm).reason == "goal_in_terrain"


def test_start_and_goal_out_of_bounds() -> None:
    tm = TerrainMap(base=None)
    assert _reason(tm, start_m=(-10.0, 100.0, 0.0)).reason == "start_out_of_bounds"
    assert _reason(tm, goal_m=(2000.0, 500.0, 2000.0)).reason == "goal_out_of_bounds"


def test_goal_walled_off_is_blocked() -> None:
    wall = tuple(Cylinder(600.0, z, 60.0, 1000.0) for z in np.arange(-40.0, 1100.0, 100.0))
    tm = TerrainMap(base=None, cylinders=wall, x_range_m=(0.0, 1000.0), z_range_m=(0.0, 1000.0))
    err = _reason(
        tm,
        goal_m=(1000.0, 100.0, 1000.0),
        m_psi=1,
        y_max_m=150.0,
        closed_xyz_m=60.0,
        closed_angle_rad=math.radians(15.0),
    )
    assert err.reason == "blocked"


def test_expansion_limit() -> None:
    err = _reason(default_map(), cost_c_m=400.0, max_expansions=50)
    assert err.reason == "expansion_limit"
    assert "max_expansions=50" in str(err)


def test_step_override_changes_leg_length() -> None:
    p = _plan(TerrainMap(base=None), step_m=200.0)
    assert p.step_m == 200.0
    assert all(leg.length_m <= 300.0 + 1e-6 for leg in p.legs)
    assert [leg.length_m for leg in p.legs[:-1]] == pytest.approx([200.0] * (len(p.legs) - 1))


def test_config_validation_names_the_field() -> None:
    with pytest.raises(ValueError, match="cost_c_m"):
        PlannerConfig(cost_c_m=-1.0)
    with pytest.raises(ValueError, match="theta_max_rad"):
        PlannerConfig(theta_max_rad=2.0)
    with pytest.raises(ValueError, match="start_m"):
        PlannerConfig(start_m=(0.0, 1.0))  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="nothing to plan"):
        PlannerConfig(start_m=(5.0, 100.0, 5.0), goal_m=(5.0, 100.0, 5.0))


def test_batched_expansion_finds_the_plain_astar_path() -> None:
    tm = TerrainMap(base=None, cylinders=(Cylinder(1000.0, 1000.0, 150.0, 600.0),))
    plain = _plan(tm, expansion_batch=1, cost_c_m=0.0)
    batched = _plan(tm, cost_c_m=0.0)
    assert batched.length_m == pytest.approx(plain.length_m, abs=1e-6)
    assert batched.expansions >= plain.expansions


def test_open_list_pops_smallest_ranks_in_order() -> None:
    from planner.sparse_astar import _OpenList

    rng = np.random.default_rng(5)
    q = _OpenList()
    ref: dict[int, float] = {}
    nxt = 0
    for _ in range(120):
        n_push = int(rng.integers(0, 2000))
        ids = np.arange(nxt, nxt + n_push, dtype=np.int64)
        rank = np.round(rng.uniform(0.0, 1000.0, n_push) + nxt * 0.01, 3)
        nxt += n_push
        q.push(ids, rank)
        ref.update(zip(ids.tolist(), rank.tolist(), strict=True))
        n_pop = int(rng.integers(1, 1400))
        got = q.pop(n_pop)
        want = sorted(ref.values())[: min(n_pop, len(ref))]
        assert [ref[i] for i in got.tolist()] == want
        for i in got.tolist():
            del ref[i]


def test_the_compiled_planner_is_loaded_outside_the_timed_search(monkeypatch):
    """The first plan of a process loads the kernels before its clock starts and reports that time apart."""
    from planner import sparse_astar as sa
    from planner.plan import plan_paper_example

    monkeypatch.setattr(sa, "_KERNELS", {"loaded": False})
    first = plan_paper_example()
    second = plan_paper_example()
    assert first.kernel_load_time_s > 0.0 and second.kernel_load_time_s == 0.0
    assert np.array_equal(first.waypoints_m, second.waypoints_m)  # the warm-up search changes nothing
    assert first.to_json_dict()["kernel_load_time_s"] == first.kernel_load_time_s
