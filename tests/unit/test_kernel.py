"""The compiled kernels against their numpy references, piece by piece (tolerance: rounding, 1e-12 relative)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from guidance.kernel import LV_PSD, N_VIEW, formation_step, pack_params, saturate_followers
from guidance.leader import LeaderTrackingParams
from guidance.performance import FunnelParams
from guidance.ppfc import DsfcController, DsfcParams, PpfcController, PpfcParams
from guidance.relative import relative_state_each
from guidance.saturation import OverloadLimits, saturate
from sim.fast_loop import KernelGuidance, command_steps, leader_views, nav_fix
from sim.info.buffer import extrapolate_one
from sim.info.navigation import Navigation, NavigationConfig
from sim.models.integrate import rk4_step
from sim.models.point_mass import point_mass_rhs
from sim.models.point_mass_kernel import rk4_point_mass


def states(rng: np.random.Generator, n: int) -> np.ndarray:
    x = np.empty((n, 6))
    x[:, :3] = rng.uniform(-200, 200, (n, 3))
    x[:, 3] = rng.uniform(25, 60, n)
    x[:, 4] = rng.uniform(-0.3, 0.3, n)
    x[:, 5] = rng.uniform(-np.pi, np.pi, n)
    return x


def test_rk4_kernel_matches_numpy(rng):
    x = states(rng, 50)
    u = rng.normal(0, 8, (50, 3)) + [0.0, 9.8, 0.0]
    ref = rk4_step(point_mass_rhs, x, u, 0.05, 9.8)
    got = x.copy()
    rk4_point_mass(got, u, 0.05, 9.8)
    np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-12)
    assert not np.array_equal(got, x)


@pytest.mark.parametrize("saturation", ["manoeuvre", "total"])
def test_saturation_kernel_matches_numpy(rng, saturation):
    x = states(rng, 40)
    u = rng.normal(0, 30, (40, 3))
    lim = OverloadLimits(saturation=saturation)
    prm, iprm = pack_params(PpfcParams(), lim, LeaderTrackingParams(), 0.05, 9.8)
    out = np.empty_like(u)
    trig = np.stack([np.cos(x[:, 4]), np.sin(x[:, 4])], axis=1)
    saturate_followers(u, trig, prm, iprm, out)
    np.testing.assert_allclose(out, saturate(u, x[:, 4], lim), rtol=0, atol=1e-12)
    assert (out != u).any()


def views_of(rng: np.random.Generator, nf: int) -> np.ndarray:
    v = np.empty((nf, N_VIEW))
    v[:, :6] = states(rng, nf)
    v[:, 6:] = rng.normal(0, 0.05, (nf, 2))
    return v


@pytest.mark.parametrize(
    "params",
    [PpfcParams(), PpfcParams(cross_term=True), PpfcParams(barrier_limit_mps=0.2), PpfcParams(funnel_reset=False),
     DsfcParams(), DsfcParams(cross_term=True)],
    ids=["ppfc", "ppfc-cross", "ppfc-clip", "ppfc-no-reset", "dsfc", "dsfc-cross"],
)
def test_formation_step_matches_the_controllers(rng, params):
    """Per-follower leader views, a formation command, then steps whose errors leave the envelope (resets)."""
    nf = 12
    lead = views_of(rng, nf)
    x_f = lead[:, :6] + np.concatenate([rng.normal(0, 20, (nf, 3)), rng.normal(0, 0.05, (nf, 3))], axis=1)
    slots = rng.normal(0, 30, (nf, 3))
    g = 9.8
    ref = PpfcController(params) if isinstance(params, PpfcParams) else DsfcController(params)
    prm, iprm = pack_params(params, OverloadLimits(), LeaderTrackingParams(), 0.05, g)
    tables = slots[None].copy()
    kg_slots, funnel, filt = np.zeros((nf, 3)), np.zeros((4, nf, 3)), np.zeros((nf, 3))
    istate = np.zeros(3, dtype=np.int64)
    u, e, x1, trig = np.empty((nf, 3)), np.empty((nf, 3)), np.empty((nf, 3)), np.empty((nf, 4))
    for step in range(6):
        t = step * 0.05
        rel = relative_state_each(lead[:, :3], lead[:, 3], lead[:, 4], lead[:, 5], lead[:, 6], lead[:, LV_PSD],
                                  x_f, g)
        if step == 0:
            ref.command_formation(t, slots, rel)
        out = ref.step(t, 0.05, rel)
        formation_step(t, lead, x_f, 0 if step == 0 else -1, tables, kg_slots, funnel, filt, istate, prm, iprm,
                       u, e, x1, trig)
        np.testing.assert_allclose(x1, rel.x1_m, rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(e, out.e1_m, rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(u, out.u_mps2, rtol=1e-9, atol=1e-9)
        np.testing.assert_array_equal(trig, np.stack([np.cos(x_f[:, 4]), np.sin(x_f[:, 4]), np.cos(x_f[:, 5]),
                                                      np.sin(x_f[:, 5])], axis=1))
        # kick the followers so errors leave the shrinking envelope
        x_f[:, :3] += rng.normal(0, 3.0, (nf, 3))
    assert istate[1] == getattr(ref, "n_resets", 0)
    if isinstance(params, PpfcParams) and params.funnel_reset:
        assert istate[1] > 0


NO_TRIG = np.zeros((0, 4))


@pytest.mark.parametrize("mode", ["dead_reckoning", "hold"])
def test_leader_views_match_the_buffer(rng, mode):
    msgs = np.concatenate([states(rng, 30), rng.normal(0, 0.05, (30, 3))], axis=1)
    held = rng.integers(0, 30, 8)
    age = rng.uniform(0, 1.5, 8)
    straight = rng.random(8) < 0.4
    out = np.empty((8, N_VIEW))
    got = leader_views(msgs, held, age, straight, False, mode == "dead_reckoning", out, NO_TRIG)
    for f in range(8):
        p, v, th, ps, thd, psd = extrapolate_one(msgs[held[f]].tolist(), float(age[f]), mode, bool(straight[f]))
        np.testing.assert_allclose(got[f], [*p, v, th, ps, thd, psd], rtol=1e-13, atol=1e-12)
    assert leader_views(msgs, held, age, straight, True, True, out, NO_TRIG).shape == (1, N_VIEW)


@pytest.mark.parametrize("mode", ["dead_reckoning", "hold"])
def test_leader_views_on_shared_messages_are_each_followers_own(rng, mode):
    """Followers on the same message, age and mode copy an earlier one's view (VIEW_MEMO): the bits of their own."""
    msgs = np.concatenate([states(rng, 5), rng.normal(0, 0.05, (5, 3))], axis=1)
    nf = 40
    held = rng.integers(0, 3, nf)
    age = np.array([0.05, 0.1, 0.0])[held]
    age[7::9] += 0.05  # the same message, held longer
    age[np.flatnonzero(age == 0.0)[1::2]] = -0.0  # signed zeros are not the same age
    straight = held == 2
    straight[4::6] = ~straight[4::6]
    out = np.empty((nf, N_VIEW))
    got = leader_views(msgs, held, age, straight, False, mode == "dead_reckoning", out, NO_TRIG).copy()
    for f in range(nf):
        one = np.empty((1, N_VIEW))
        np.testing.assert_array_equal(leader_views(msgs, held[f : f + 1], age[f : f + 1], straight[f : f + 1], False,
                                                   mode == "dead_reckoning", one, NO_TRIG), got[f : f + 1],
                                      err_msg=str(f))
    assert len({tuple(r) for r in got}) < nf  # followers did share views
    # the messages' cos/sin handed in (as the fused loop keeps them): the same views, bit for bit
    trig = np.array([[math.cos(m[4]), math.sin(m[4]), math.cos(m[5]), math.sin(m[5])] for m in msgs.tolist()])
    np.testing.assert_array_equal(leader_views(msgs, held, age, straight, False, mode == "dead_reckoning", out, trig),
                                  got)
    if mode == "dead_reckoning":  # and they are used: other cos/sin, other views
        assert not np.array_equal(leader_views(msgs, held, age, straight, False, True, out, trig[::-1].copy()), got)


def reference_steps(times: list[float], n_steps: int, dt: float) -> list[int]:
    """The numpy loop's rule: at step k, fire every pending command with t_s <= k dt + 1e-9."""
    fired, nxt = [], 0
    for k in range(n_steps):
        while nxt < len(times) and times[nxt] <= k * dt + 1e-9:
            fired.append(k)
            nxt += 1
    return fired


@pytest.mark.parametrize("dt", [0.05, 0.01, 0.025, 0.1 / 3])
def test_command_steps_follow_the_loop_rule(rng, dt):
    times = sorted([0.0, 20.0, 20.0, 40.0 - 1e-10, 3 * dt, 7.3, 1e4] + rng.uniform(0, 60, 20).tolist())
    n_steps = int(round(60.0 / dt)) + 1
    cmd_at, steps = command_steps([(t, i % 3) for i, t in enumerate(times)], n_steps, dt)
    assert steps == reference_steps(times, n_steps, dt)
    assert (cmd_at >= 0).sum() == len(set(steps))


def test_kernel_guidance_packs_one_source_of_parameters():
    p = PpfcParams(funnel=FunnelParams(p_per_s=0.9), k1=0.2)
    kg = KernelGuidance(p, OverloadLimits(nx_max=0.5), LeaderTrackingParams(), 0.05, 9.8,
                        tables=np.zeros((1, 2, 3)), cmd_at=np.zeros(3, dtype=np.int64), ff=np.zeros((3, 3)),
                        slots0=np.zeros((2, 3)), f_idx0=-1)
    assert kg.formation_index == -1 and kg.n_resets == 0
    from guidance import kernel as gk

    assert kg.prm[gk.P_P] == 0.9 and kg.prm[gk.P_K1] == 0.2 and kg.prm[gk.P_BX] == pytest.approx(0.5 * 9.8)


def test_one_big_normal_draw_is_the_successive_small_draws():
    a, b = np.random.default_rng(7), np.random.default_rng(7)
    small = np.stack([a.standard_normal((5, 3)) for _ in range(9)])
    np.testing.assert_array_equal(b.standard_normal((9, 5, 3)), small)
    assert a.standard_normal() == b.standard_normal()


@pytest.mark.parametrize(("rate_hz", "chunks"), [(7.0, (1, 13, 20, 3, 40, 1, 22)), (30.0, (20, 20, 60))])
@pytest.mark.parametrize("sigmas", [(0.3, 0.1, 0.5), (0.0, 0.1, 0.0), (0.2, 0.0, 0.4)])
def test_fixes_drawn_up_front_and_taken_in_the_kernel_give_the_estimate(rng, rate_hz, chunks, sigmas):
    """Navigation.draw_fixes + nav_fix reproduce Navigation.estimate: same fix steps, errors, generator use."""
    ps, vs, sb = sigmas
    cfg = NavigationConfig(rate_hz=rate_hz, position_sigma_m=ps, velocity_sigma_mps=vs, bias_sigma_m=sb,
                           bias_tau_s=10.0)
    n, dt = 4, 0.05  # 30 Hz > 20 Hz guidance: a fix at every step, the schedule falling behind
    ref, nav = Navigation(cfg, n, np.random.default_rng(3)), Navigation(cfg, n, np.random.default_rng(3))
    sig, bias, err, t_fix = np.array([ps, vs, sb, 10.0]), nav.bias_m.copy(), np.zeros((3, n, 3)), np.zeros(1)
    k, fixes = 0, 0
    for size in chunks:
        d = nav.draw_fixes(k, k + size, dt)
        j = 0
        for kk in range(k, k + size):
            x = states(rng, n)
            want = ref.estimate(kk * dt, x)
            if j < d.steps.shape[0] and d.steps[j] == kk:
                trig_x = np.stack([np.cos(x[:, 4]), np.sin(x[:, 4]), np.cos(x[:, 5]), np.sin(x[:, 5])], axis=1)
                nav_fix(x, bool(d.step_bias[j]), float(d.t_s[j]), d.z[j], sig, bias, err, t_fix, trig_x)
                j += 1
            got = x.copy()
            got[:, :3] += err[0] + err[1] * (kk * dt - t_fix[0])
            got[:, 3:] += err[2]
            np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)
        assert j == d.steps.shape[0]
        fixes += j
        k += size
    assert fixes == ref._fix_count and nav._next_fix_s == ref._next_fix_s
    assert nav._rng.standard_normal() == ref._rng.standard_normal()  # the same draws used up
    assert fixes > 10 and np.any(err != 0)
