"""The compiled guidance path (scenario.kernel = "numba") against the numpy reference on the built-in scenarios.

Tolerance: the two paths do the same arithmetic in a different order (and libm vs numpy transcendental
functions), so they differ by rounding only: states within 1e-6 m (or rad, m/s), commands within 1e-6 m/s^2
over a whole mission (measured: <= 1e-11), and the summaries' verdicts, formed times, resets and events equal.
"""

from __future__ import annotations

import numpy as np
import pytest

from sim.checks import WallTimeout
from sim.runner import RunOutput, run_scenario, use_kernel
from sim.scenario import Scenario, ScenarioError, load_scenario, parse_scenario, with_overrides

#: largest difference allowed between the paths on states [m, m/s, rad] and commands [m/s^2]
TOL = 1e-6
ARRAYS = ("x", "u_cmd_mps2", "u_raw_mps2", "p_des_m", "v_des_mps", "err_m", "bound_lo_m", "bound_up_m")


def both(scn: Scenario, **kw) -> tuple[RunOutput, RunOutput]:
    a = run_scenario(with_overrides(scn, **{"scenario.kernel": "numba"}), **kw)
    b = run_scenario(with_overrides(scn, **{"scenario.kernel": "numpy"}), **kw)
    return a, b


def assert_agree(a: RunOutput, b: RunOutput) -> None:
    ra, rb = a.result, b.result
    assert ra.x.shape == rb.x.shape
    for name in ARRAYS:
        va, vb = getattr(ra, name), getattr(rb, name)
        d = float(np.nanmax(np.abs(va - vb))) if va.size else 0.0
        assert d <= TOL, f"{name}: the paths differ by {d:.3g} (tolerance {TOL:g})"
    np.testing.assert_array_equal(ra.formation_index, rb.formation_index)
    assert ra.events == rb.events
    for key in set(ra.extra) | set(rb.extra):
        np.testing.assert_allclose(ra.extra[key], rb.extra[key], rtol=0, atol=TOL, err_msg=key)
    sa, sb = a.summary, b.summary
    assert sa.outcome == sb.outcome and sa.outcome_detail == sb.outcome_detail
    assert sa.requirements_met == sb.requirements_met
    assert sa.requirements_failed == sb.requirements_failed
    assert sa.funnel_resets == sb.funnel_resets
    assert sa.formation_time_s == sb.formation_time_s
    assert [(e.formed_at_s, e.settled_at_s) for e in sa.formation_events] == [
        (e.formed_at_s, e.settled_at_s) for e in sb.formation_events
    ]
    assert sa.max_bound_violation_m == pytest.approx(sb.max_bound_violation_m, abs=1e-6)
    assert sa.min_separation_m == pytest.approx(sb.min_separation_m, abs=1e-6)


def assert_links_agree(a: RunOutput, b: RunOutput) -> None:
    """Packets, ages and fallbacks equal; the estimation error (a float of the states) within TOL."""
    for fa, fb in zip(a.summary.followers, b.summary.followers, strict=True):
        la, lb = fa.link, fb.link
        assert la is not None and lb is not None
        for name in la.__dataclass_fields__:
            va, vb = getattr(la, name), getattr(lb, name)
            if name.startswith("est_error"):
                assert va == pytest.approx(vb, abs=TOL), name
            else:
                assert va == vb, name


def test_auto_selects_the_kernel_and_the_key_is_validated():
    scn = load_scenario("paper_scenario1")
    assert use_kernel(scn)  # numba is a dependency: "auto" compiles
    assert not use_kernel(with_overrides(scn, **{"scenario.kernel": "numpy"}))
    with pytest.raises(ScenarioError, match="scenario.kernel"):
        with_overrides(scn, **{"scenario.kernel": "fortran"})


@pytest.mark.parametrize(
    ("name", "overrides"),
    [
        ("paper_mission", {}),
        ("paper_mission", {"scenario.duration_s": 4.0}),  # the run ends before the later formation commands
        ("paper_scenario1", {}),
        ("paper_scenario1", {"controller.type": "dsfc"}),
        ("paper_scenario1", {"controller.type": "dsfc", "controller.dsfc.cross_term": True}),
        ("paper_scenario1", {"controller.ppfc.cross_term": True}),
        # a small limit clips the barrier on most channels (with the cross term as well, this closed loop
        # chatters and amplifies rounding differences ~1e13-fold over 30 s: not a case for a tolerance)
        ("paper_scenario1", {"controller.ppfc.barrier_limit_mps": 0.5}),
        ("paper_scenario1", {"limits.saturation": "total", "controller.ppfc.funnel_reset": False}),
        ("readme_v", {}),
    ],
)
def test_kernel_matches_numpy(name, overrides):
    a, b = both(with_overrides(load_scenario(name), **overrides))
    assert_agree(a, b)


def test_kernel_matches_numpy_with_funnel_resets():
    # a 1.2 s, 5 m jump in a slot pushes errors out of the envelope: PPFC re-opens channels
    scn = with_overrides(load_scenario("readme_v"), **{"limits.nx_max": 0.2, "limits.nz_max": 0.3})
    a, b = both(scn)
    assert b.summary.funnel_resets > 0
    assert_agree(a, b)


@pytest.mark.parametrize(
    "overrides",
    [
        {},  # datalink_demo itself: range and line of sight (the incremental link), log-normal, bursty loss
        {"datalink.fallback": "hold_heading_altitude", "datalink.timeout_ms": 150.0},
        {"datalink.extrapolation": "hold"},
        {"datalink.topology": "all"},  # the followers broadcast too (stepped per step on both paths)
    ],
)
def test_kernel_matches_numpy_with_a_datalink(overrides):
    a, b = both(with_overrides(load_scenario("datalink_demo"), **overrides))
    assert_agree(a, b)
    assert_links_agree(a, b)


@pytest.mark.parametrize(
    "overrides",
    [
        {"datalink.latency_ms": 100.0, "datalink.loss_p": 0.3, "datalink.timeout_ms": 200.0},
        {"datalink.latency_ms": 100.0, "datalink.loss_p": 0.3, "datalink.timeout_ms": 200.0,
         "datalink.fallback": "hold_heading_altitude"},
        {"datalink.latency": "lognormal", "datalink.latency_ms": 60.0, "datalink.latency_log_sigma": 0.4,
         "datalink.loss": "gilbert-elliott", "datalink.loss_p": 0.2, "datalink.extrapolation": "hold"},
    ],
)
def test_fused_planned_link_matches_numpy(monkeypatch, overrides):
    from sim import fast_loop

    calls = []
    real = fast_loop.KernelGuidance.fly_link  # each stretch of steps (link_chunk binds the run's arguments first)
    monkeypatch.setattr(fast_loop.KernelGuidance, "fly_link", lambda self, *a: calls.append(1) or real(self, *a))
    a, b = both(with_overrides(load_scenario("paper_mission"), **overrides))
    assert len(calls) > 50  # the whole run went through the fused link loop
    assert b.summary.followers[0].link is not None and b.summary.followers[0].link.fallback_time_s > 0
    assert_agree(a, b)
    assert_links_agree(a, b)
    np.testing.assert_array_equal(a.result.extra["leader_msg_age_s"], b.result.extra["leader_msg_age_s"])


def test_kernel_matches_numpy_with_navigation_alone():
    scn = with_overrides(load_scenario("paper_scenario1"), **{
        "navigation.position_sigma_m": 0.2, "navigation.velocity_sigma_mps": 0.05, "navigation.bias_sigma_m": 0.3,
    })
    a, b = both(scn)
    assert b.summary.followers[0].link is not None and b.summary.followers[0].link.est_error_rms_m > 0.05
    assert_agree(a, b)
    assert_links_agree(a, b)


def test_kernel_matches_numpy_with_a_planned_link_and_navigation():
    scn = with_overrides(load_scenario("paper_mission"), **{
        "datalink.latency_ms": 100.0, "datalink.loss_p": 0.3, "datalink.timeout_ms": 200.0,
        "navigation.position_sigma_m": 0.05, "navigation.velocity_sigma_mps": 0.02,
    })
    a, b = both(scn)
    assert_agree(a, b)
    assert_links_agree(a, b)


NAV = {"navigation.position_sigma_m": 0.2, "navigation.velocity_sigma_mps": 0.05, "navigation.bias_sigma_m": 0.3,
       "navigation.rate_hz": 7.0, "datalink.latency_ms": 100.0, "datalink.loss_p": 0.2}


def test_navigation_fixes_drawn_per_stretch_or_per_run_fly_the_same(monkeypatch):
    """The compiled loop's fixes drawn a stretch at a time (a big fleet) or all at once (a small one): bit for bit."""
    from sim.info import navigation

    scn = with_overrides(load_scenario("paper_scenario1"), **{**NAV, "scenario.kernel": "numba"})
    whole = run_scenario(scn)
    monkeypatch.setattr(navigation, "DRAW_BLOCK_NORMALS", 1)
    per_stretch = run_scenario(scn)
    for name in ARRAYS:
        np.testing.assert_array_equal(getattr(whole.result, name), getattr(per_stretch.result, name), err_msg=name)
    b = run_scenario(with_overrides(scn, **{"scenario.kernel": "numpy"}))
    assert_agree(whole, b)
    assert_links_agree(whole, b)


def test_sinks_with_navigation_get_the_same_frames_on_both_paths():
    scn = with_overrides(load_scenario("paper_scenario1"), **{**NAV, "scenario.duration_s": 4.0})
    ra, rb = Recorder(), Recorder()
    run_scenario(with_overrides(scn, **{"scenario.kernel": "numba"}), sinks=[ra])
    run_scenario(with_overrides(scn, **{"scenario.kernel": "numpy"}), sinks=[rb])
    assert len(ra.frames) == len(rb.frames) == 81
    for fa, fb in zip(ra.frames, rb.frames, strict=True):
        assert fa[0] == fb[0]
        for va, vb in zip(fa[1:], fb[1:], strict=True):
            np.testing.assert_allclose(va, vb, rtol=0, atol=TOL)


def fleet(n_followers: int, duration_s: float) -> Scenario:
    side = int(np.ceil(n_followers ** (1 / 3)))
    grid = np.array([(-(i + 1) * 20.0, (j - side / 2) * 20.0, (k - side / 2) * 20.0)
                     for i in range(side) for j in range(side) for k in range(side)])[:n_followers]
    return parse_scenario({
        "scenario": {"name": "fleet", "duration_s": duration_s, "dt_s": 0.025},
        "leader": {"position_m": [0.0, 1000.0, 0.0]},
        "formations": {"safety_distance_m": 10.0, "F1": {"offsets_m": grid.tolist()},
                       "F2": {"offsets_m": (grid * 0.9 - [2.0, 0.0, 0.0]).tolist()}},
        "schedule": [{"t_s": 0.0, "formation": "F2"}, {"t_s": 1.0, "formation": "F1"}],
        "terrain": {"map": "flat"},
        "output": {"figures": False},
    })


@pytest.mark.slow  # compiles the parallel chunk (~17 s once per numba cache)
def test_the_parallel_fleet_chunk_flies_bit_for_bit_the_serial_one_whatever_the_threads(monkeypatch):
    import numba

    import sim.fast_loop as fl

    scn = with_overrides(fleet(300, 3.0), **{"scenario.kernel": "numba"})
    serial = run_scenario(scn)
    monkeypatch.setattr(fl, "PARALLEL_ENABLED", True)
    threads = numba.get_num_threads()
    try:
        outs = []
        for n_threads in (1, min(2, numba.config.NUMBA_NUM_THREADS)):
            numba.set_num_threads(n_threads)
            outs.append(run_scenario(scn))
    finally:
        numba.set_num_threads(threads)
    assert serial.summary.funnel_resets > 100  # the reset count is summed over the blocks
    for out in outs:
        for name in ARRAYS:
            np.testing.assert_array_equal(getattr(out.result, name), getattr(serial.result, name), err_msg=name)
        assert out.summary.funnel_resets == serial.summary.funnel_resets
        assert out.summary.formation_events == serial.summary.formation_events


def test_kernel_matches_numpy_on_a_1000_follower_fleet():
    a, b = both(fleet(1000, 2.0))
    assert_agree(a, b)


class Recorder:
    """A SetpointSink that keeps every frame."""

    def __init__(self) -> None:
        self.frames: list = []

    def send(self, frame) -> None:
        self.frames.append((frame.t_s, frame.x.copy(), frame.u_cmd_mps2.copy(), frame.p_des_m.copy()))

    def close(self) -> None:
        pass


def test_sinks_get_the_same_frames_on_both_paths():
    scn = with_overrides(load_scenario("paper_scenario1"), **{"scenario.duration_s": 3.0})
    ra, rb = Recorder(), Recorder()
    run_scenario(with_overrides(scn, **{"scenario.kernel": "numba"}), sinks=[ra])
    run_scenario(with_overrides(scn, **{"scenario.kernel": "numpy"}), sinks=[rb])
    assert len(ra.frames) == len(rb.frames) == 61
    for fa, fb in zip(ra.frames, rb.frames, strict=True):
        assert fa[0] == fb[0]
        for va, vb in zip(fa[1:], fb[1:], strict=True):
            np.testing.assert_allclose(va, vb, rtol=0, atol=TOL)


def test_terrain_strike_on_both_paths():
    scn = with_overrides(load_scenario("paper_scenario1"), **{"leader.position_m": [0.0, 25.0, 0.0]})
    a, b = both(scn)
    assert a.summary.outcome.value == "terrain_strike"
    assert_agree(a, b)


def test_collision_on_both_paths():
    scn = with_overrides(load_scenario("paper_scenario1"), **{"followers.initial_sigma_m": 0.0})
    # two followers start 1 m apart: a collision at the first check
    offs = [list(o) for o in scn.initial_offsets_m()]
    offs[1] = [offs[0][0], offs[0][1], offs[0][2] + 1.0]
    data = scn.model_dump(mode="python", exclude_none=True)
    data["followers"]["initial_offsets_m"] = offs
    data["controller"]["ppfc"]["p_per_s"] = 1.0  # the settling-time check sees the larger initial error
    a, b = both(parse_scenario(data))
    assert a.summary.outcome.value == "collision"
    assert_agree(a, b)


def test_divergence_is_caught_on_the_kernel_path(monkeypatch, scenario1):
    from sim import fast_loop

    real = fast_loop.KernelGuidance.chunk

    def bad_chunk(self, k0, k1, pre_step, x, rec):
        real(self, k0, k1, pre_step, x, rec)
        if k1 > 30:
            x[2, 1] = np.nan
            rec[0][k1 - 1, 2, 1] = np.nan

    monkeypatch.setattr(fast_loop.KernelGuidance, "chunk", bad_chunk)
    out = run_scenario(with_overrides(scenario1, **{"scenario.kernel": "numba"}))
    assert out.summary.outcome.value == "diverged" and "non-finite" in out.summary.outcome_detail
    assert out.summary.sim_time_s == pytest.approx(2.0)  # the check at the end of the chunk that broke


@pytest.mark.parametrize("kernel", ["numba", "numpy"])
def test_wall_timeout_on_both_paths(kernel, scenario1):
    with pytest.raises(WallTimeout):
        run_scenario(with_overrides(scenario1, **{"scenario.kernel": kernel}), wall_timeout_s=1e-9)


def test_same_seed_same_kernel_outputs(scenario1):
    scn = with_overrides(scenario1, **{"followers.initial_sigma_m": 2.0, "scenario.seed": 7})
    a, b = run_scenario(scn), run_scenario(scn)
    np.testing.assert_array_equal(a.result.x, b.result.x)
    np.testing.assert_array_equal(a.result.u_cmd_mps2, b.result.u_cmd_mps2)


@pytest.mark.jsbsim
def test_kernel_matches_numpy_on_jsbsim():
    scn = with_overrides(load_scenario("paper_scenario1"), **{"scenario.model": "jsbsim", "scenario.duration_s": 4.0})
    a, b = both(scn)
    assert_agree(a, b)
