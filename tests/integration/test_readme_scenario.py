"""A scenario written from README alone flies on both models with the defaults (issue 15 A3).

``scenarios/readme_v.toml``: a straight leader, three followers that start out of place, form a V (F1) and
tighten it at 30 s (F2), every controller and [jsbsim] setting at its default. Before the fix (barrier terms
unbounded outside the envelope, no funnel reset) the 6-DOF followers pitched +-47 deg, never formed and left the
envelope by ~200 m; the point-mass left it by 8 m. Tolerances below are stated against the measured values.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from guidance.ppfc import PpfcController, PpfcParams
from guidance.relative import LeaderInfo, relative_state
from scenarios import SCENARIO_DIR
from sim.runner import run_scenario
from sim.scenario import load_scenario, with_overrides

G = 9.8
#: largest envelope violation allowed [m]: point-mass measured 0.39 m (the 20 m along-track catch-up at the F2
#: command meets the 0.8 g n_x limit); 6-DOF 4.09 m (formflight_uav has about 0.45 g of excess thrust there)
ENVELOPE_TOL_M = {"point-mass": 0.5, "jsbsim": 5.0}
#: followers' flight-path angle stays near level (measured <= 8 deg on both; 47 deg before the fix)
THETA_MAX_DEG = 15.0


def _fly(model: str, **overrides: Any) -> tuple[dict[str, Any], np.ndarray]:
    scn = load_scenario(SCENARIO_DIR / "readme_v.toml")
    if overrides:
        scn = with_overrides(scn, **overrides)
    out = run_scenario(scn, model=model)
    return out.summary.to_json(), np.asarray(out.result.x)


@pytest.mark.parametrize("model", ["point-mass", "jsbsim"])
def test_readme_v_forms_by_every_deadline_on_both_models(model: str) -> None:
    s, x = _fly(model)
    assert s["outcome"] == "completed", s["outcome_detail"]
    events = s["formation_events"]
    assert [e["formation"] for e in events] == ["F1", "F2"]
    late = [(e["formation"], e["formed_at_s"], e["deadline_s"]) for e in events if not e["formed_by_deadline"]]
    assert not late, f"formed late or never: {late}"
    assert s["safety_distance_kept"], s["min_separation_m"]
    assert s["max_bound_violation_m"] <= ENVELOPE_TOL_M[model], s["max_bound_violation_m"]
    theta_deg = np.degrees(np.abs(x[:, 1:, 4])).max()
    assert theta_deg <= THETA_MAX_DEG, f"followers pitch to {theta_deg:.1f} deg: the guidance oscillates"


def test_the_defaults_are_what_makes_it_fly_on_6dof() -> None:
    """Each fix is needed: unbounded barrier (the old behaviour) loses the formation; without reset F2 is late."""
    old, x_old = _fly("jsbsim", **{"controller.ppfc.funnel_reset": False, "controller.ppfc.barrier_limit_mps": 1000.0})
    assert not any(e["formed_by_deadline"] for e in old["formation_events"])
    assert old["max_bound_violation_m"] > 50.0  # measured 198 m
    assert np.degrees(np.abs(x_old[:, 1:, 4])).max() > 30.0  # measured 47 deg
    no_reset, _ = _fly("jsbsim", **{"controller.ppfc.funnel_reset": False})
    assert not no_reset["formation_events"][1]["formed_by_deadline"]  # F2 at 41.4 s, deadline 40 s


def _rel_one_follower(offset_m: tuple[float, float, float]) -> Any:
    x = np.zeros((1, 6))
    x[0, :3] = np.array([0.0, 100.0, 0.0]) + np.asarray(offset_m)
    x[0, 3] = 40.0
    lead = LeaderInfo(np.array([0.0, 100.0, 0.0]), 40.0, 0.0, 0.0, 0.0, 0.0)
    return relative_state(lead, x, G)


def _first_command(ctrl: PpfcController, start: tuple[float, float, float], now: tuple[float, float, float],
                   t_s: float) -> np.ndarray:
    """Open the funnel at ``start`` (slot at the origin offset (-30, 0, 0)), then one step with the error at ``now``."""
    slots = np.array([[-30.0, 0.0, 0.0]])
    ctrl.command_formation(0.0, slots, _rel_one_follower(start))
    return ctrl.step(t_s, 0.05, _rel_one_follower(now)).u_mps2[0]


def test_barrier_is_bounded_and_continuous_across_the_envelope_edge() -> None:
    """Outside its envelope the PPFC pushes back at most barrier_limit_mps, continuously at the edge."""
    params = PpfcParams(funnel_reset=False)
    # funnel opened at e_z = +20 m: at t = 2 s the upper bound is 1.5*20*exp(-1.2) + ~0.1 = 9.13 m
    edge = 1.5 * 20.0 * np.exp(-0.6 * 2.0) * (1 - 0.1 / 30.0) + 0.1
    u = {}
    for name, ez in (("inside", edge - 1e-6), ("outside", edge + 1e-6), ("far", edge + 100.0)):
        u[name] = _first_command(PpfcController(params), (-30.0, 0.0, 20.0), (-30.0, 0.0, ez), 2.0)
    assert all(np.all(np.isfinite(v)) for v in u.values())
    np.testing.assert_allclose(u["inside"], u["outside"], atol=1e-3)  # continuous at the edge
    # far outside the barrier adds no more than its limit: the rest is the funnel-following term p e
    assert np.abs(u["far"][2]) < 3.0 * (params.barrier_limit_mps + 0.6 * (edge + 100.0)) + 1.0
    # the unbounded law (the old behaviour) commanded ~1e6 m/s^2 here
    old = _first_command(PpfcController(PpfcParams(funnel_reset=False, barrier_limit_mps=1e12)),
                         (-30.0, 0.0, 20.0), (-30.0, 0.0, edge + 1e-6), 2.0)
    assert np.abs(old[2]) > 1e4


def test_funnel_reset_reopens_at_the_current_error_with_the_same_decay() -> None:
    ctrl = PpfcController(PpfcParams())
    _first_command(ctrl, (-30.0, 0.0, 20.0), (-30.0, 0.0, 12.0), 2.0)  # 12 m > the 9.13 m bound: reset
    assert ctrl.n_resets == 1
    funnel = ctrl.funnel
    assert funnel is not None
    assert funnel.t0_s[0, 2] == 2.0 and funnel.varpi0_m[0, 2] == pytest.approx(1.5 * 12.0)
    varpi, varpi_dot = funnel.varpi(3.0)
    inf = funnel.params.varpi_inf_m
    assert varpi[0, 2] == pytest.approx((18.0 - inf) * np.exp(-funnel.params.p_per_s) + inf)
    assert varpi_dot[0, 2] < 0
