"""The compiled delivery-plan build (sim.info.delivery_kernel) gives the numpy plan_delivery's plan exactly."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from sim.info.datalink import DatalinkConfig, LatencyModel, LossModel
from sim.info.delivery import DeliveryPlan, plan_delivery, send_steps
from sim.info.delivery_kernel import plan_delivery_compiled, send_steps_one
from sim.info.layer import build_info
from sim.scenario import load_scenario, with_overrides

LATENCIES = {
    "zero": LatencyModel("fixed", 0.0),
    "fixed": LatencyModel("fixed", 0.13),
    "uniform": LatencyModel("uniform", 0.02, 0.3),
    "normal": LatencyModel("normal", 0.01, 0.08),  # clipped at 0 often: arrivals at the send step
    "lognormal": LatencyModel("lognormal", 0.06, 0.0, 0.6),
    "long": LatencyModel("uniform", 0.5, 3.0),  # tens of steps in flight: the arrival search's bisection
}
LOSSES = {
    "none": LossModel("none"),
    "bernoulli": LossModel("bernoulli", p=0.3),
    "all-lost": LossModel("bernoulli", p=1.0),
    "gilbert-elliott": LossModel("gilbert-elliott", p_gb=0.1, p_bg=0.3, loss_good=0.05, loss_bad=0.9),
    "ge-fast": LossModel("gilbert-elliott", p_gb=0.5, p_bg=0.5),
    "ge-lossless": LossModel("gilbert-elliott", p_gb=0.2, p_bg=0.4, loss_good=0.0, loss_bad=0.0),
}


def _gens(seed: int) -> list[np.random.Generator]:
    return [np.random.default_rng(c) for c in np.random.SeedSequence(seed).spawn(2)]


def _both(cfg: DatalinkConfig, ns: int, nr: int, n_steps: int, dt_s: float, seed: int) -> tuple[DeliveryPlan, ...]:
    a, b = _gens(seed), _gens(seed)
    ref = plan_delivery(cfg, ns, nr, n_steps, dt_s, loss_rng=a[0], latency_rng=a[1])
    got = plan_delivery_compiled(cfg, ns, nr, n_steps, dt_s, loss_rng=b[0], latency_rng=b[1])
    return ref, got


def _assert_equal(ref: DeliveryPlan, got: DeliveryPlan, label: str) -> None:
    for name in ref.__dataclass_fields__:
        want, have = getattr(ref, name), getattr(got, name)
        assert have.dtype == want.dtype and have.shape == want.shape, f"{label}: {name} {have.dtype}{have.shape}"
        np.testing.assert_array_equal(have, want, err_msg=f"{label}: {name}")


@pytest.mark.parametrize(("lat", "loss"), list(itertools.product(LATENCIES, LOSSES)))
def test_the_compiled_plan_is_the_numpy_plan(lat: str, loss: str) -> None:
    # in order and reordered; link rates below, at, above and not dividing 50 Hz guidance; one phase or one per
    # sender; one receiver, several, several senders
    cases = itertools.product((False, True), (7.0, 33.0, 50.0, 80.0), (0.0, 0.037), ((1, 1), (1, 6), (3, 4)))
    for i, (reorder, rate, phase, (ns, nr)) in enumerate(cases):
        phases = (phase,) if ns == 1 or i % 2 else tuple(phase + 0.011 * s for s in range(ns))
        cfg = DatalinkConfig(rate_hz=rate, phase_s=phases, latency=LATENCIES[lat], loss=LOSSES[loss], reorder=reorder)
        ref, got = _both(cfg, ns, nr, 300, 0.02, seed=i)
        _assert_equal(ref, got, f"{lat}/{loss} case {i}")


def test_random_configurations_and_steps() -> None:
    rng = np.random.default_rng(11)
    kinds = list(itertools.product(LATENCIES.values(), LOSSES.values()))
    for i in range(60):
        lat, loss = kinds[int(rng.integers(len(kinds)))]
        ns, nr = int(rng.integers(1, 4)), int(rng.integers(1, 9))
        dt = float(rng.choice([0.01, 0.025, 0.05, 0.1 / 3]))
        phases = tuple(rng.uniform(0.0, 0.3, ns).tolist()) if rng.random() < 0.5 else (float(rng.uniform(0, 0.3)),)
        cfg = DatalinkConfig(rate_hz=float(rng.uniform(1.0, 60.0)), phase_s=phases, latency=lat, loss=loss,
                             reorder=bool(rng.random() < 0.3))
        ref, got = _both(cfg, ns, nr, int(rng.integers(1, 900)), dt, seed=100 + i)
        _assert_equal(ref, got, f"random case {i}: {cfg}")


def test_the_comparison_sees_real_traffic() -> None:
    """The plans compared above are not trivial: packets lost, in flight, reordered, receivers disagreeing."""
    cfg = DatalinkConfig(rate_hz=50.0, latency=LATENCIES["uniform"], loss=LOSSES["gilbert-elliott"], reorder=True)
    ref, got = _both(cfg, 1, 5, 500, 0.02, seed=4)
    _assert_equal(ref, got, "traffic")
    assert 0.05 < got.packet_lost.mean() < 0.6
    assert (~got.same_held[:, 0]).sum() > 50
    d = got.delivery_step[:, 0][~got.packet_lost[:, 0]]
    assert (np.diff(d[d < 500]) < 0).any()


def test_send_steps_kernel_is_the_numpy_schedule() -> None:
    for rate, phase, dt in itertools.product((3.0, 7.0, 20.0, 33.3, 50.0, 90.0), (0.0, 0.013, 0.5, 40.0),
                                             (0.02, 0.05, 0.1 / 3)):
        t_s = np.arange(1200, dtype=np.float64) * dt
        want = send_steps(DatalinkConfig(rate_hz=rate, phase_s=(phase,)), 1, t_s)[0]
        np.testing.assert_array_equal(send_steps_one(t_s, phase, rate), want, err_msg=f"{rate} {phase} {dt}")


def test_the_compiled_path_builds_the_compiled_plan_and_the_numpy_path_the_numpy_one() -> None:
    scn = with_overrides(load_scenario("paper_scenario1"), **{
        "datalink.latency": "lognormal", "datalink.latency_ms": 60.0, "datalink.latency_log_sigma": 0.4,
        "datalink.loss": "gilbert-elliott", "datalink.loss_p": 0.1,
    })
    a, b = build_info(scn, 400, compiled=True), build_info(scn, 400)
    assert a is not None and b is not None and a.plan is not None and b.plan is not None
    _assert_equal(b.plan, a.plan, "info layer")
    for name in ("held_step", "rec_age", "rec_fb", "rec_rx", "rec_straight"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
