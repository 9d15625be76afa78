"""The range / line-of-sight datalink stepped inside the compiled point-mass loop (sim.fast_link) against the
incremental :class:`sim.info.datalink.Datalink` (the compiled per-step path, and the numpy reference).

Same packets: the counters (sent, delivered, lost to the model, range and terrain), the arrivals, the message
ages and the fallbacks are equal; the flown paths agree within TOL (the fused and the per-step loops do the same
arithmetic in a slightly different order: rounding only), and so do the verdicts.
"""

from __future__ import annotations

import numpy as np
import pytest

import sim.info.layer as layer
import sim.runner as runner
from sim.results import LinkRecord
from sim.runner import RunOutput, run_scenario
from sim.scenario import Scenario, load_scenario, with_overrides

#: largest path difference allowed between the fused and the per-step loops [m, m/s, rad], and the numpy path
TOL = 1e-6
ARRAYS = ("x", "u_cmd_mps2", "u_raw_mps2", "err_m", "bound_lo_m", "bound_up_m")
MAST = {"x_m": 600.0, "z_m": -7.0, "radius_m": 2.0, "height_m": 500.0}  # between the leader and follower 1 (s1)
PEAK = {"x_m": 600.0, "z_m": -7.0, "height_m": 500.0, "sigma_x_m": 2.0, "sigma_z_m": 2.0}


def fly(scn: Scenario, path: str, monkeypatch: pytest.MonkeyPatch) -> tuple[RunOutput, LinkRecord, str]:
    """One run on ``path`` ("fused": the default compiled loop, "live": the same with the checked plan off (the link
    stepped in the compiled loop), "stepped": compiled, the link per step in Python, "numpy": the reference), its
    link record and how the compiled loop flew the link: "checked" (on its plan, checked), "live" (stepped in the
    loop) or "python"."""
    got: list[tuple[LinkRecord, str]] = []
    real_record = layer.InfoLayer.record

    def record(self: layer.InfoLayer, k_end: int) -> LinkRecord:
        rec = real_record(self, k_end)
        got.append((rec, "live" if self.live is not None else "checked" if self.check is not None else "python"))
        return rec

    with monkeypatch.context() as m:
        m.setattr(layer.InfoLayer, "record", record)
        if path == "stepped":  # no packed terrain: the information layer builds the incremental Datalink
            real_build = runner.build_info
            m.setattr(runner, "build_info", lambda scn, n, h, packed=None, **kw: real_build(scn, n, h, None, **kw))
        if path == "live":
            real_info = runner.run_info
            m.setattr(runner, "run_info", lambda scn, n, t, pm, checked_plan=True: real_info(scn, n, t, pm, False))
        kernel = "numpy" if path == "numpy" else "numba"
        out = run_scenario(with_overrides(scn, **{"scenario.kernel": kernel}))
    assert len(got) == 1
    return out, got[0][0], got[0][1]


def assert_same_link(a: LinkRecord, b: LinkRecord) -> None:
    for name in ("sent", "delivered", "lost_model", "lost_range", "lost_terrain", "received", "on_fallback",
                 "msg_age_s"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    np.testing.assert_allclose(a.est_err_m, b.est_err_m, rtol=0, atol=TOL)


def max_path_difference(a: RunOutput, b: RunOutput) -> float:
    assert a.result.x.shape == b.result.x.shape
    return max(float(np.nanmax(np.abs(getattr(a.result, n) - getattr(b.result, n)))) for n in ARRAYS)


def assert_same_verdict(a: RunOutput, b: RunOutput) -> None:
    sa, sb = a.summary, b.summary
    assert sa.outcome == sb.outcome and sa.outcome_detail == sb.outcome_detail
    assert sa.requirements_met == sb.requirements_met and sa.requirements_failed == sb.requirements_failed
    assert sa.formation_time_s == sb.formation_time_s and sa.funnel_resets == sb.funnel_resets
    for fa, fb in zip(sa.followers, sb.followers, strict=True):
        assert fa.link is not None and fb.link is not None
        assert fa.link.packets_delivered == fb.link.packets_delivered
        assert fa.link.fallback_time_s == fb.link.fallback_time_s


DEMO = "datalink_demo"
S1_LOS = {"datalink.line_of_sight": True, "datalink.los_spacing_m": 0.5}
MISSION_LIVE = {"datalink.range_m": 2000.0, "datalink.line_of_sight": True, "datalink.latency": "lognormal",
                "datalink.latency_ms": 60.0, "datalink.latency_log_sigma": 0.4, "datalink.loss": "gilbert-elliott",
                "datalink.loss_p": 0.1}


@pytest.mark.parametrize(
    ("name", "overrides", "expect"),
    [
        (DEMO, {}, "model"),  # the built-in scenario: range, line of sight, log-normal, bursty loss, navigation
        (DEMO, {"datalink.range_m": 70.0}, "range"),  # the rear followers are cut off, the others not
        ("paper_scenario1", {**S1_LOS, "terrain.cylinders": [MAST]}, "terrain"),  # a mast on follower 1's line
        ("paper_scenario1", {**S1_LOS, "terrain.peaks": [PEAK]}, "terrain"),  # a needle peak there instead
        (DEMO, {"datalink.latency": "fixed", "datalink.latency_ms": 100.0}, "model"),
        (DEMO, {"datalink.latency": "uniform", "datalink.latency_ms": 40.0, "datalink.latency_jitter_ms": 80.0},
         "model"),
        (DEMO, {"datalink.latency": "normal", "datalink.latency_ms": 50.0, "datalink.latency_jitter_ms": 40.0},
         "model"),
        (DEMO, {"datalink.reorder": True, "datalink.latency_log_sigma": 1.0}, "model"),
        (DEMO, {"datalink.fallback": "hold_heading_altitude", "datalink.timeout_ms": 150.0}, "fallback"),
        (DEMO, {"datalink.extrapolation": "hold"}, "model"),
        (DEMO, {"datalink.loss": "bernoulli", "datalink.loss_p": 1.0, "scenario.duration_s": 20.0}, "all lost"),
        ("paper_mission", MISSION_LIVE, "model"),  # no navigation
        ("paper_mission", {**MISSION_LIVE, "datalink.range_m": 60.0, "datalink.loss": "bernoulli",
                           "datalink.loss_p": 0.3, "navigation.position_sigma_m": 0.05}, "range"),
    ],
)
def test_fused_live_link_gives_the_incremental_links_packets(monkeypatch, name, overrides, expect):
    """The default compiled loop flies the link on its checked plan, and again stepped in the loop when a packet
    would be cut (range, terrain); stepped in the loop from the start; stepped in Python; numpy: the same packets."""
    scn = with_overrides(load_scenario(name), **overrides)
    fused, rec_f, mode_f = fly(scn, "fused", monkeypatch)
    live, rec_l, mode_l = fly(scn, "live", monkeypatch)
    stepped, rec_s, mode_s = fly(scn, "stepped", monkeypatch)
    ref, rec_n, mode_n = fly(scn, "numpy", monkeypatch)
    assert mode_f == ("live" if expect in ("range", "terrain") else "checked")  # flown again when a link is cut
    assert mode_l == "live" and mode_s == mode_n == "python"
    assert_same_link(rec_f, rec_s)
    assert_same_link(rec_l, rec_s)
    assert_same_link(rec_f, rec_n)
    assert max_path_difference(fused, stepped) <= TOL
    assert max_path_difference(live, stepped) <= TOL
    assert max_path_difference(fused, ref) <= TOL
    assert_same_verdict(fused, stepped)
    assert_same_verdict(live, stepped)
    assert_same_verdict(fused, ref)
    np.testing.assert_array_equal(fused.result.extra["leader_msg_age_s"], stepped.result.extra["leader_msg_age_s"])
    # the case exercises what it names (else it would prove nothing)
    sent = rec_f.sent
    assert sent.min() > 0
    if expect == "range":
        assert rec_f.lost_range.max() > 0 and rec_f.lost_range.min() < sent.min()
    elif expect == "terrain":
        assert rec_f.lost_terrain[0] > 0
    elif expect == "all lost":
        assert rec_f.delivered.sum() == 0 and rec_f.on_fallback[-1].all()
    elif expect == "fallback":
        assert rec_f.on_fallback.any()
    else:
        assert rec_f.lost_model.sum() > 0 and rec_f.delivered.sum() > 0


def test_fused_live_link_over_a_dem(monkeypatch):
    """dem_valley (DEM ground, a building, a mast) with line of sight: the terrain kernel's DEM in the loop."""
    scn = with_overrides(load_scenario("dem_valley"), **{**MISSION_LIVE, "datalink.los_spacing_m": 2.0,
                                                         "scenario.duration_s": 40.0})
    fused, rec_f, mode = fly(scn, "fused", monkeypatch)
    live, rec_l, mode_l = fly(scn, "live", monkeypatch)
    stepped, rec_s, _ = fly(scn, "stepped", monkeypatch)
    assert mode in ("checked", "live") and mode_l == "live"
    assert_same_link(rec_f, rec_s)
    assert_same_link(rec_l, rec_s)
    assert max_path_difference(fused, stepped) <= TOL
    assert max_path_difference(live, stepped) <= TOL
    assert_same_verdict(fused, stepped)


def test_fused_live_link_is_deterministic_and_seeded(monkeypatch):
    scn = load_scenario(DEMO)
    a, ra, _ = fly(scn, "fused", monkeypatch)
    b, rb, _ = fly(scn, "fused", monkeypatch)
    c, rc, _ = fly(with_overrides(scn, **{"scenario.seed": 1}), "fused", monkeypatch)
    for n in ARRAYS:
        np.testing.assert_array_equal(getattr(a.result, n), getattr(b.result, n), err_msg=n)
    assert_same_link(ra, rb)
    assert not np.array_equal(ra.received, rc.received)  # another seed: other packets
