"""The information layer (issue 10): datalink timing, loss, terrain blocking, navigation, fallbacks, seeds."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest

from sim.cli import main
from sim.info.datalink import Datalink, DatalinkConfig, LatencyModel, LossModel, line_of_sight
from sim.info.navigation import Navigation, NavigationConfig
from sim.output.rundir import write_run_dir
from sim.runner import random_sources, run_scenario
from sim.scenario import Scenario, ScenarioError, load_scenario, with_overrides

DT = 0.05  # paper_scenario1's guidance step


@pytest.fixture(scope="module")
def s1() -> Scenario:
    return load_scenario("paper_scenario1")


def _link(cfg: DatalinkConfig, nr: int = 1, height=None, seed: int = 0) -> Datalink:
    g = [np.random.default_rng(c) for c in np.random.SeedSequence(seed).spawn(2)]
    return Datalink(cfg, (0,), tuple(range(1, nr + 1)), 1, loss_rng=g[0], latency_rng=g[1], height_m=height)


@pytest.mark.parametrize("k_steps", [0, 1, 3, 7])
def test_fixed_latency_of_k_steps_gives_information_k_steps_old(k_steps: int) -> None:
    link = _link(DatalinkConfig(rate_hz=1 / DT, latency=LatencyModel("fixed", k_steps * DT)))
    p = np.zeros((2, 3))
    link.seed_messages(0.0, np.array([[-1.0]]))
    for m in range(40):
        link.step(m * DT, p, np.array([[float(m)]]))  # the payload is the step it was sent at
        expect = m - k_steps if m >= k_steps else -1.0  # before the first arrival: the briefing message
        assert link.payload[0, 0, 0] == expect, f"step {m}"


def test_runner_message_age_equals_the_fixed_latency(s1: Scenario) -> None:
    scn = with_overrides(s1, **{"datalink.rate_hz": 20.0, "datalink.latency_ms": 150.0})
    res = run_scenario(scn).result
    age = res.extra["leader_msg_age_s"][:, 1:]
    k0 = 3  # from the third step on, every follower holds the packet sent three steps ago
    np.testing.assert_allclose(age[k0:], 0.15, atol=1e-9)
    np.testing.assert_allclose(age[:k0, 0], np.arange(k0) * DT, atol=1e-12)  # the briefing message at t = 0
    assert np.isnan(res.extra["leader_msg_age_s"][:, 0]).all()  # the leader receives nothing


def test_loss_one_puts_every_follower_on_its_fallback_for_the_whole_run(s1: Scenario) -> None:
    for fallback in ("hold_offset", "hold_heading_altitude"):
        scn = with_overrides(s1, **{"datalink.loss_p": 1.0, "datalink.timeout_ms": 500.0,
                                    "datalink.fallback": fallback})
        sm = run_scenario(scn).summary
        for f in sm.followers:
            assert f.link is not None
            assert f.link.packets_delivered == 0 and f.link.loss_fraction == 1.0
            assert f.link.longest_outage_s == pytest.approx(sm.sim_time_s)
            # on the fallback from the first step whose message is older than 0.5 s, to the end
            assert f.link.fallback_time_s == pytest.approx(sm.sim_time_s + DT - 0.55, abs=1e-9)
            assert f.link.fallback_entries == 1
            (start, end), = f.link.fallback_spans_s  # the fallback event, recorded
            assert start == pytest.approx(0.55) and end == pytest.approx(sm.sim_time_s + DT)  # [first, last + dt)
    # holding heading and altitude, the followers leave the formation: the command no longer forms F2
    assert sm.formation_time_s is None


def test_gilbert_elliott_empirical_loss_matches_its_stationary_rate() -> None:
    model = LossModel("gilbert-elliott", p_gb=0.05, p_bg=0.2, loss_good=0.02, loss_bad=0.9)
    # pi_bad = 0.05 / 0.25 = 0.2 -> 0.02 * 0.8 + 0.9 * 0.2 = 0.196
    assert model.stationary_loss == pytest.approx(0.196)
    rng = np.random.default_rng(3)
    bad = model.initial_bad(rng, 16)
    lost = np.mean([model.draw(rng, bad) for _ in range(25_000)])  # 400k packets
    # burst correlation rho = 1 - p_gb - p_bg = 0.75 inflates the variance ~7x: SE ~ 0.0017; 0.007 is > 4 SE
    assert abs(lost - model.stationary_loss) < 0.007
    # and the losses really come in bursts: P(lost | previous lost) far above the mean
    seq = np.array([model.draw(rng, bad)[0] for _ in range(20_000)])
    assert seq[1:][seq[:-1]].mean() > 0.5


def test_bernoulli_loss_rate_and_none() -> None:
    rng = np.random.default_rng(0)
    m = LossModel("bernoulli", p=0.3)
    assert np.mean([m.draw(rng, np.zeros(10, bool)) for _ in range(5000)]) == pytest.approx(0.3, abs=0.01)
    assert not LossModel().draw(rng, np.zeros(5, bool)).any()


def _peak(x_m, z_m):
    return 300.0 * np.exp(-(((np.asarray(x_m) - 500.0) / 100.0) ** 2) - (np.asarray(z_m) / 100.0) ** 2)


def test_terrain_blocks_the_link_behind_a_peak_and_restores_it_in_the_open() -> None:
    a = np.array([[0.0, 100.0, 0.0]])
    assert not line_of_sight(_peak, a, np.array([[1000.0, 100.0, 0.0]]), 10.0)[0]
    assert line_of_sight(_peak, a, np.array([[1000.0, 100.0, 800.0]]), 10.0)[0]
    link = _link(DatalinkConfig(rate_hz=1 / DT, line_of_sight=True), height=_peak)
    link.seed_messages(0.0, np.array([[-1.0]]))
    behind = np.array([[0.0, 100.0, 0.0], [1000.0, 100.0, 0.0]])
    open_ = np.array([[0.0, 100.0, 0.0], [1000.0, 100.0, 800.0]])
    for m in range(10):
        link.step(m * DT, behind, np.array([[float(m)]]))
    assert link.n_lost_terrain[0, 0] == 10 and link.payload[0, 0, 0] == -1.0
    link.step(10 * DT, open_, np.array([[10.0]]))
    assert link.received[0, 0] and link.payload[0, 0, 0] == 10.0 and link.n_lost_terrain[0, 0] == 10


def test_range_limit_drops_far_receivers() -> None:
    link = _link(DatalinkConfig(rate_hz=1 / DT, range_m=500.0), nr=2)
    link.step(0.0, np.array([[0.0, 0, 0], [400.0, 0, 0], [600.0, 0, 0]]), np.array([[1.0]]))
    assert link.received[0].tolist() == [True, False] and link.n_lost_range[0].tolist() == [0, 1]


def test_in_order_delivery_unless_reorder() -> None:
    lat = LatencyModel("uniform", 0.0, 0.5)
    for reorder in (False, True):
        link = _link(DatalinkConfig(rate_hz=1 / DT, latency=lat, reorder=reorder), seed=5)
        arrivals = []
        for m in range(200):
            link.step(m * DT, np.zeros((2, 3)), np.array([[float(m)]]))
            arrivals.append(link._last_arrival_s[0, 0])
        assert link.n_delivered[0, 0] > 150
        # newest-first buffer: what is held never goes back in time
        # in order: the arrival times of successive packets never decrease
        if not reorder:
            assert np.all(np.diff(arrivals) >= 0)
        else:
            assert np.any(np.diff(arrivals) < 0)


def test_broadcast_rate_and_phase() -> None:
    link = _link(DatalinkConfig(rate_hz=5.0, phase_s=(0.1,)))
    sent = []
    for m in range(41):
        before = int(link.n_sent[0, 0])
        link.step(m * DT, np.zeros((2, 3)), np.array([[float(m)]]))
        if link.n_sent[0, 0] > before:
            sent.append(round(m * DT, 6))
    assert sent == [0.1, 0.3, 0.5, 0.7, 0.9, 1.1, 1.3, 1.5, 1.7, 1.9]


def test_latency_distributions() -> None:
    rng = np.random.default_rng(1)
    assert (LatencyModel("normal", 0.01, 0.05).draw(rng, 10_000) >= 0).all()  # clipped at 0
    ln = LatencyModel("lognormal", 0.1, 0.0, 0.5)
    assert np.median(ln.draw(rng, 20_000)) == pytest.approx(0.1, rel=0.03)
    u = LatencyModel("uniform", 0.1, 0.2).draw(rng, 1000)
    assert u.min() >= 0.1 and u.max() <= 0.3


def test_zero_navigation_sigmas_give_the_truth_exactly() -> None:
    nav = Navigation(NavigationConfig(rate_hz=5.0), 3, np.random.default_rng(0))
    rng = np.random.default_rng(1)
    for m in range(30):
        x = rng.normal(size=(3, 6)) + np.array([0, 100, 0, 20, 0, 0])
        assert np.array_equal(nav.estimate(m * DT, x), x)


def test_navigation_noise_has_its_sigma_and_a_gauss_markov_bias() -> None:
    n = 4000
    nav = Navigation(NavigationConfig(rate_hz=20.0, position_sigma_m=2.0), n, np.random.default_rng(0))
    x = np.tile([0.0, 100.0, 0.0, 20.0, 0.0, 0.0], (n, 1))
    err = nav.estimate(0.0, x) - x
    assert err[:, :3].std() == pytest.approx(2.0, rel=0.03) and np.all(err[:, 3:] == 0)
    nav = Navigation(NavigationConfig(rate_hz=20.0, bias_sigma_m=1.0, bias_tau_s=10.0), n, np.random.default_rng(0))
    e0 = nav.estimate(0.0, x)[:, 0] - x[:, 0]
    e1 = nav.estimate(0.05, x)[:, 0] - x[:, 0]
    assert e0.std() == pytest.approx(1.0, rel=0.05)
    assert np.corrcoef(e0, e1)[0, 1] == pytest.approx(math.exp(-0.05 / 10.0), abs=0.01)  # slowly drifting


def test_same_seed_same_packets_and_noise_other_seed_differs(s1: Scenario) -> None:
    noisy = {"datalink.loss_p": 0.3, "datalink.latency": "normal", "datalink.latency_ms": 80.0,
             "datalink.latency_jitter_ms": 30.0, "navigation.position_sigma_m": 0.5}
    a, b, c = (run_scenario(with_overrides(s1, **noisy, **{"scenario.seed": sd})) for sd in (4, 4, 5))
    assert np.array_equal(a.result.x, b.result.x)
    assert a.summary.followers[0].link == b.summary.followers[0].link
    assert not np.array_equal(a.result.x, c.result.x)
    assert a.summary.followers[0].link != c.summary.followers[0].link
    assert set(random_sources(a.scenario)) >= {"datalink.loss", "datalink.latency", "navigation"}
    assert not {"datalink.loss", "datalink.latency", "navigation"} & set(random_sources(s1))


def test_an_ideal_datalink_flies_the_same_as_no_datalink(s1: Scenario) -> None:
    ideal = run_scenario(s1)
    linked = run_scenario(with_overrides(s1, **{"datalink.rate_hz": 20.0}))
    np.testing.assert_allclose(linked.result.x, ideal.result.x, atol=1e-9)
    np.testing.assert_allclose(linked.result.err_m, ideal.result.err_m, atol=1e-9)


def test_absent_tables_leave_the_outputs_as_before(s1: Scenario, tmp_path: Path) -> None:
    run = run_scenario(s1)
    assert "datalink" not in s1.model_dump(mode="json") and "navigation" not in s1.model_dump(mode="json")
    assert run.result.extra == {}
    write_run_dir(tmp_path / "r", run, figures=False)
    summary = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert all("link" not in f for f in summary["followers"])
    with (tmp_path / "r" / "timeseries.csv").open() as fh:
        head = next(csv.reader(fh))
    assert "leader_msg_age_s" not in head and "rel_est_err_x_m" not in head
    linked = run_scenario(with_overrides(s1, **{"datalink.latency_ms": 100.0, "navigation.position_sigma_m": 1.0}))
    write_run_dir(tmp_path / "l", linked, figures=False)
    with (tmp_path / "l" / "timeseries.csv").open() as fh:
        head = next(csv.reader(fh))
    assert {"leader_msg_age_s", "rel_est_err_x_m", "rel_est_err_y_m", "rel_est_err_z_m"} <= set(head)
    link = json.loads((tmp_path / "l" / "summary.json").read_text())["followers"][0]["link"]
    assert link["msg_age_max_s"] == pytest.approx(0.1) and link["est_error_rms_m"] > 0.5


@pytest.mark.parametrize(
    ("key", "value", "needle"),
    [
        ("datalink.latency_ms", "-5", "datalink.latency_ms"),
        ("datalink.loss_p", "1.5", "datalink.loss_p"),
        ("datalink.ge_loss_bad", "-0.1", "datalink.ge_loss_bad"),
        ("datalink.rate_hz", "0", "datalink.rate_hz"),
        ("datalink.timeout_ms", "20", "datalink.timeout_ms"),
        ("navigation.rate_hz", "-1", "navigation.rate_hz"),
    ],
)
def test_bad_values_are_one_line_errors_naming_the_key_exit_2(
    key: str, value: str, needle: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out"
    rc = main(["run", "paper_scenario1", "--set", f"{key}={value}", "--out", str(out), "--no-figures"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and not out.exists()
    assert len(err.splitlines()) == 1 and needle in err and err.startswith("formflight: error: ")


def test_gilbert_elliott_burst_too_short_for_the_loss_rate_is_refused(s1: Scenario) -> None:
    with pytest.raises(ScenarioError, match="ge_burst_packets"):
        with_overrides(s1, **{"datalink.loss": "gilbert-elliott", "datalink.loss_p": 0.9,
                              "datalink.ge_burst_packets": 2.0})


def test_check_states_the_link_and_its_stationary_loss_rate(s1: Scenario) -> None:
    from sim.cli.check import describe

    assert not [ln for ln in describe(s1) if ln.startswith(("datalink", "navigation"))]
    scn = with_overrides(s1, **{"datalink.loss": "gilbert-elliott", "datalink.ge_p_gb": 0.05, "datalink.ge_p_bg": 0.2,
                                "navigation.position_sigma_m": 0.5})
    text = "\n".join(describe(scn))
    assert "stationary loss rate 20.00%" in text and "navigation 10 Hz" in text


def test_float_and_vectorised_extrapolation_agree() -> None:
    from sim.info.buffer import extrapolate, extrapolate_one

    rng = np.random.default_rng(2)
    msg = rng.normal(size=(5, 9)) * [50, 50, 50, 1, 0.2, 1, 0.05, 0.05, 0.5] + [0, 100, 0, 40, 0, 0, 0, 0, 0]
    age = rng.uniform(0, 2, 5)
    for mode in ("hold", "dead_reckoning"):
        for straight in (np.zeros(5, bool), np.array([True, False, True, False, False])):
            v = extrapolate(msg, age, mode, straight)
            for f in range(5):
                p, sp, th, ps, thd, psd = extrapolate_one(msg[f].tolist(), float(age[f]), mode, bool(straight[f]))
                np.testing.assert_allclose(p, v.p_m[f], atol=1e-9)
                np.testing.assert_allclose([sp, th, ps, thd, psd],
                                           [v.v_mps[f], v.theta_rad[f], v.psi_rad[f], v.theta_dot_rps[f],
                                            v.psi_dot_rps[f]], atol=1e-12)


def test_dead_reckoning_of_a_turning_leader_is_second_order_accurate() -> None:
    from sim.info.buffer import extrapolate_one

    # a level coordinated turn at 40 m/s, psi_dot 0.1 rad/s: the true position after tau lies on a circle
    v, psd, tau = 40.0, 0.1, 0.2
    p, *_ = extrapolate_one([0.0, 100.0, 0.0, v, 0.0, 0.0, 0.0, psd, 0.0], tau, "dead_reckoning", False)
    r = v / psd
    truth = [r * math.sin(psd * tau), 100.0, -r * (1 - math.cos(psd * tau))]  # psi positive left: z < 0
    held, *_ = extrapolate_one([0.0, 100.0, 0.0, v, 0.0, 0.0, 0.0, psd, 0.0], tau, "hold", False)
    err_dr = np.linalg.norm(np.subtract(p, truth))
    assert err_dr < 0.01 < np.linalg.norm(np.subtract(held, truth)) / 100  # hold: tau * V = 8 m behind


def test_delay_margin_figure_draws_from_campaign_rows() -> None:
    from sim.output.delay_margin_plots import delay_margin_figure

    rows = [
        {"controller.type": c, "datalink.extrapolation": e, "datalink.loss": k, "datalink.loss_p": p,
         "datalink.latency_ms": lat, "requirements_met": lat == 0.0, "max_bound_violation_m": lat / 25}
        for c in ("ppfc", "dsfc") for e in ("hold", "dead_reckoning") for k in ("bernoulli", "gilbert-elliott")
        for p in (0.0, 0.5) for lat in (0.0, 100.0)
    ]
    fig = delay_margin_figure([("demo", rows)])
    assert len(fig.axes) == 4
    line = fig.axes[0].lines[0]  # PPFC hold vs latency: success 1 at 0 ms, 0 at 100 ms
    assert list(line.get_ydata()) == [1.0, 0.0]


def test_errors_figure_shows_message_age_and_outages(s1: Scenario) -> None:
    from sim.output.plots import errors_figure

    assert len(errors_figure(run_scenario(s1)).axes) == 6 * 3  # ideal: as before
    run = run_scenario(with_overrides(s1, **{"datalink.loss_p": 1.0, "datalink.timeout_ms": 500.0}))
    fig = errors_figure(run)
    assert len(fig.axes) == 6 * 4
    age_ax = fig.axes[3]
    assert age_ax.get_title() == "leader message age [s]" and len(age_ax.patches) == 1  # one outage: 0.55 s to the end
    assert age_ax.patches[0].get_x() == pytest.approx(0.55)


def test_an_obstacle_on_the_map_blocks_the_link_in_flight_then_the_link_comes_back(s1: Scenario) -> None:
    """A thin mast between the leader and follower 1's slot: packets lost while the mast is on the line only."""
    mast = {"x_m": 600.0, "z_m": -7.0, "radius_m": 2.0, "height_m": 500.0}
    scn = with_overrides(s1, **{"terrain.cylinders": [mast], "datalink.line_of_sight": True,
                                "datalink.los_spacing_m": 0.5})
    run = run_scenario(scn)
    f1 = run.summary.followers[0].link
    assert f1 is not None and f1.lost_to_terrain > 0 and f1.packets_delivered == f1.packets_sent - f1.lost_to_terrain
    age = run.result.extra["leader_msg_age_s"][:, 1]
    stale = run.result.t_s[age > 1e-9]
    assert stale.size == f1.lost_to_terrain and 14.0 < stale.min() and stale.max() < 17.0  # blocked near x = 600 m
    assert age[-1] == 0.0  # in the open again: fresh packets every step
    without = run_scenario(with_overrides(scn, **{"datalink.line_of_sight": False})).summary.followers[0].link
    assert without is not None and without.lost_to_terrain == 0
