"""The precomputed delivery plan gives the incremental datalink's packets exactly (issue 10), and navigation's parts."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

import sim.info.layer as layer
from sim.info.datalink import Datalink, DatalinkConfig, LatencyModel, LossModel
from sim.info.delivery import plan_applies, plan_delivery
from sim.info.navigation import Navigation, NavigationConfig
from sim.runner import run_scenario
from sim.scenario import Scenario, load_scenario, with_overrides

DT = 0.02  # a 50 Hz guidance step: link rates below, equal to, above it and not dividing it

LATENCIES = {
    "zero": LatencyModel("fixed", 0.0),
    "fixed": LatencyModel("fixed", 0.13),
    "uniform": LatencyModel("uniform", 0.02, 0.3),
    "normal": LatencyModel("normal", 0.1, 0.08),
    "lognormal": LatencyModel("lognormal", 0.06, 0.0, 0.6),
}
LOSSES = {
    "none": LossModel("none"),
    "bernoulli": LossModel("bernoulli", p=0.3),
    "all-lost": LossModel("bernoulli", p=1.0),
    "gilbert-elliott": LossModel("gilbert-elliott", p_gb=0.1, p_bg=0.3, loss_good=0.05, loss_bad=0.9),
    "ge-fast": LossModel("gilbert-elliott", p_gb=0.5, p_bg=0.5),
}


def _gens(seed: int) -> list[np.random.Generator]:
    return [np.random.default_rng(c) for c in np.random.SeedSequence(seed).spawn(2)]


def _incremental(
    cfg: DatalinkConfig, ns: int, nr: int, n_steps: int, seed: int
) -> tuple[Datalink, dict[str, np.ndarray]]:
    """Step the incremental link n_steps (payload: the send step) and record what each receiver holds."""
    g = _gens(seed)
    link = Datalink(cfg, tuple(range(ns)), tuple(range(ns, ns + nr)), 1, loss_rng=g[0], latency_rng=g[1])
    rec = {
        "held_step": np.zeros((n_steps, ns, nr), np.int64),
        "held_id": np.zeros((n_steps, ns, nr), np.int64),
        "received": np.zeros((n_steps, ns, nr), bool),
        "same_held": np.zeros((n_steps, ns), bool),
    }
    p = np.zeros((ns + nr, 3))
    link.seed_messages(0.0, np.zeros((ns, 1)))
    for k in range(n_steps):
        t = k * DT
        link.step(t, p, np.full((ns, 1), float(k)) if link.due(t) else None)
        assert (link.payload[..., 0] == link.held_step).all(), "held_step names the step the held payload was sent at"
        rec["held_step"][k], rec["held_id"][k] = link.held_step, link.held_id
        rec["received"][k], rec["same_held"][k] = link.received, link.same_held
    return link, rec


def _assert_same(cfg: DatalinkConfig, ns: int, nr: int, n_steps: int, seed: int) -> None:
    link, rec = _incremental(cfg, ns, nr, n_steps, seed)
    g = _gens(seed)
    plan = plan_delivery(cfg, ns, nr, n_steps, DT, loss_rng=g[0], latency_rng=g[1])
    for name, want in rec.items():
        np.testing.assert_array_equal(getattr(plan, name), want, err_msg=name)
    c = plan.counts
    np.testing.assert_array_equal(c.sent, link.n_sent)
    np.testing.assert_array_equal(c.delivered, link.n_delivered)
    np.testing.assert_array_equal(c.lost_model, link.n_lost_model)
    assert not c.lost_range.any() and not c.lost_terrain.any()


@pytest.mark.parametrize(("lat", "loss"), list(itertools.product(LATENCIES, LOSSES)))
def test_the_plan_gives_the_incremental_links_packets_exactly(lat: str, loss: str) -> None:
    # every latency and loss kind, in order and reordered, rates 7 / 33 / 50 / 80 Hz at 50 Hz guidance, phases
    for i, (reorder, rate, phase) in enumerate(itertools.product((False, True), (7.0, 33.0, 50.0, 80.0), (0.0, 0.037))):
        cfg = DatalinkConfig(rate_hz=rate, phase_s=(phase,), latency=LATENCIES[lat], loss=LOSSES[loss], reorder=reorder)
        _assert_same(cfg, 1, 4, 250, seed=i)


def test_several_senders_with_their_own_phases_draw_in_sending_order() -> None:
    for lat, loss in (("lognormal", "gilbert-elliott"), ("uniform", "bernoulli"), ("fixed", "ge-fast")):
        cfg = DatalinkConfig(rate_hz=20.0, phase_s=(0.0, 0.011, 0.05), latency=LATENCIES[lat], loss=LOSSES[loss])
        _assert_same(cfg, 3, 5, 400, seed=3)


def test_a_reordering_plan_really_reorders_and_holds_the_newest() -> None:
    """The comparison above could pass on trivial links: make sure some packets overtake and some are lost."""
    lat = LatencyModel("uniform", 0.0, 0.5)
    cfg = DatalinkConfig(rate_hz=50.0, latency=lat, loss=LOSSES["bernoulli"], reorder=True)
    g = _gens(5)
    plan = plan_delivery(cfg, 1, 2, 500, DT, loss_rng=g[0], latency_rng=g[1])
    assert plan.packet_lost.mean() == pytest.approx(0.3, abs=0.06)
    d = plan.delivery_step[:, 0][~plan.packet_lost[:, 0]]
    assert (np.diff(d[d < 500]) < 0).any()  # a later packet arrived first
    held = plan.held_step[:, 0, 0]
    assert (np.diff(held) >= 0).all() and held[-1] > 400  # never back to an older message


def test_counters_of_a_run_stopped_early_are_the_incremental_links_after_as_many_steps() -> None:
    cfg = DatalinkConfig(rate_hz=33.0, latency=LATENCIES["normal"], loss=LOSSES["gilbert-elliott"])
    link, _ = _incremental(cfg, 1, 3, 137, seed=9)
    g = _gens(9)
    c = plan_delivery(cfg, 1, 3, 400, DT, loss_rng=g[0], latency_rng=g[1]).counts_until(137)
    np.testing.assert_array_equal(c.sent, link.n_sent)
    np.testing.assert_array_equal(c.delivered, link.n_delivered)
    np.testing.assert_array_equal(c.lost_model, link.n_lost_model)


def test_only_position_free_links_are_planned() -> None:
    assert plan_applies(DatalinkConfig())
    assert not plan_applies(DatalinkConfig(range_m=500.0))
    assert not plan_applies(DatalinkConfig(line_of_sight=True))
    with pytest.raises(ValueError, match="range_m or line_of_sight"):
        plan_delivery(DatalinkConfig(range_m=1.0), 1, 1, 10, DT, loss_rng=_gens(0)[0], latency_rng=_gens(0)[1])


@pytest.fixture(scope="module")
def s1() -> Scenario:
    return load_scenario("paper_scenario1")


@pytest.mark.parametrize("overrides", [
    {"datalink.latency_ms": 150.0, "datalink.loss_p": 0.2},
    {"datalink.latency": "uniform", "datalink.latency_ms": 20.0, "datalink.latency_jitter_ms": 400.0,
     "datalink.reorder": True, "datalink.loss_p": 0.3, "datalink.timeout_ms": 300.0,
     "datalink.fallback": "hold_heading_altitude"},
    {"datalink.latency": "lognormal", "datalink.latency_ms": 60.0, "datalink.latency_log_sigma": 0.4,
     "datalink.loss": "gilbert-elliott", "datalink.loss_p": 0.1, "datalink.rate_hz": 7.0,
     "datalink.extrapolation": "hold", "navigation.position_sigma_m": 0.05, "navigation.velocity_sigma_mps": 0.02},
])
def test_a_planned_run_flies_exactly_as_the_incremental_link(
    s1: Scenario, overrides: dict[str, object], monkeypatch: pytest.MonkeyPatch
) -> None:
    # the numpy guidance path: both links go through InfoLayer.relative, so the flights must agree bit for bit
    # (the compiled path flies a planned link in its fused loop, the stepped one per step: equal to rounding)
    scn = with_overrides(s1, **overrides, **{"scenario.kernel": "numpy"})
    planned = run_scenario(scn)
    monkeypatch.setattr(layer, "plan_applies", lambda cfg: False)
    stepped = run_scenario(scn)
    for name in ("x", "u_cmd_mps2", "err_m"):
        np.testing.assert_array_equal(getattr(planned.result, name), getattr(stepped.result, name), err_msg=name)
    for key, col in stepped.result.extra.items():
        np.testing.assert_array_equal(planned.result.extra[key], col, err_msg=key)
    a, b = planned.summary.followers, stepped.summary.followers
    assert [f.link for f in a] == [f.link for f in b]
    assert any(f.link is not None and f.link.loss_fraction > 0 for f in a)  # a link that really lost packets


def test_a_kernel_adding_the_navigation_error_itself_gets_the_estimate() -> None:
    cfg = NavigationConfig(rate_hz=5.0, position_sigma_m=0.3, velocity_sigma_mps=0.1, bias_sigma_m=0.5, bias_tau_s=10.0)
    a, b = Navigation(cfg, 3, np.random.default_rng(2)), Navigation(cfg, 3, np.random.default_rng(2))
    x = np.zeros((3, 6))
    x[:, 3], x[:, 4], x[:, 5] = 40.0, 0.05, np.array([0.0, 0.4, -1.0])
    fixes = 0
    for k in range(60):
        t = k * 0.05
        want = a.estimate(t, x)
        if b.fix_due(t):
            b.fix(t, x)
            fixes += 1
        got = x.copy()
        got[:, :3] += b.e_p_m + b.e_v_mps * (t - b.t_fix_s)
        got[:, 3:] += b.e_motion
        np.testing.assert_array_equal(got, want)
    assert fixes == 15 and b.t_fix_s == pytest.approx(2.8)
