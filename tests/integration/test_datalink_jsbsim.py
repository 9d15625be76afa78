"""On JSBSim, the default mission still forms over a 100 ms datalink, and the datalink demo flies (issue 10)."""

from __future__ import annotations

import pytest

from sim.runner import run_scenario
from sim.scenario import load_scenario, with_overrides

pytestmark = [pytest.mark.jsbsim, pytest.mark.slow]


def test_a_100_ms_link_still_forms_the_default_mission_on_jsbsim() -> None:
    scn = with_overrides(load_scenario(), **{"scenario.model": "jsbsim", "datalink.latency_ms": 100.0})
    sm = run_scenario(scn).summary
    # measured: completed, F1/F2/F1 formed at 7.65/26.85/47.05 s (deadlines 10/30/50 s), max violation 1.76 m
    assert sm.requirements_met, sm.requirements_failed
    assert all(ev.formed_by_deadline for ev in sm.formation_events)
    link = sm.followers[0].link
    assert link is not None and link.msg_age_max_s == pytest.approx(0.1) and link.fallback_time_s == 0.0


@pytest.mark.parametrize("model", ["point-mass", "jsbsim"])
def test_the_datalink_demo_flies_on_both_models_and_its_seed_changes_packets_and_noise(model: str) -> None:
    base = with_overrides(load_scenario("datalink_demo"), **{"scenario.model": model})
    a = run_scenario(base).summary
    b = run_scenario(with_overrides(base, **{"scenario.seed": 1})).summary
    assert a.requirements_met and b.requirements_met, (a.requirements_failed, b.requirements_failed)
    la, lb = a.followers[0].link, b.followers[0].link
    assert la is not None and lb is not None
    assert la.packets_delivered != lb.packets_delivered and la.est_error_rms_m != lb.est_error_rms_m
