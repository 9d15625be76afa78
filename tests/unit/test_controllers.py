"""PPFC and DSFC on the paper's single-follower case and on the fleet (reconstruction sections 2, 3, 12)."""

from __future__ import annotations

import numpy as np
import pytest

from guidance.ppfc import DsfcController, DsfcParams, PpfcController, PpfcParams
from guidance.relative import LeaderInfo, relative_state
from guidance.saturation import OverloadLimits, accel_ratio, saturate
from sim.models.point_mass import PointMassModel

G = 9.8


def fly(ctrl, start_offsets, target_offsets, *, duration_s=20.0, dt_s=0.01, limits=None):
    """Leader straight and level at 40 m/s; followers start at start_offsets, target_offsets commanded at t=0."""
    start = np.atleast_2d(np.asarray(start_offsets, float))
    target = np.atleast_2d(np.asarray(target_offsets, float))
    nf = len(start)
    limits = limits or OverloadLimits()
    x0 = np.zeros((nf + 1, 6))
    x0[:, 3] = 40.0
    x0[0, :3] = (0.0, 100.0, 0.0)
    x0[1:, :3] = x0[0, :3] + start
    model = PointMassModel(nf + 1, G)
    x = model.reset(x0, np.zeros((nf + 1, 3)), rng=np.random.default_rng(0))
    n = int(round(duration_s / dt_s))
    errs, lo, up, ratio = [], [], [], []
    for k in range(n):
        t = k * dt_s
        lead = LeaderInfo(x[0, :3].copy(), x[0, 3], x[0, 4], x[0, 5], 0.0, 0.0)
        rel = relative_state(lead, x[1:], G)
        if k == 0:
            ctrl.command_formation(t, target, rel)
        out = ctrl.step(t, dt_s, rel)
        u = saturate(out.u_mps2, x[1:, 4], limits)
        errs.append(out.e1_m.copy())
        if hasattr(ctrl, "funnel"):
            b = ctrl.funnel.bounds(t)
            lo.append(b[0])
            up.append(b[1])
        ratio.append(accel_ratio(u, x[1:, 4], limits).max())
        x = model.step(np.vstack([[0.0, G, 0.0], u]), dt_s)
    t = np.arange(n) * dt_s
    return t, np.array(errs), (np.array(lo), np.array(up)) if lo else None, max(ratio)


def settle(t, e, tol=0.4):
    ok = np.all(np.abs(e.reshape(len(t), -1)) <= tol, axis=1)
    bad = np.flatnonzero(~ok)
    return t[bad[-1] + 1] if bad.size else t[0]


@pytest.mark.parametrize(
    ("start", "target"),
    [((-60, 0, 45), (-60, 0, 25)), ((-90, -20, 0), (-90, 0, 0)), ((-60, 20, 0), (-60, 0, 0))],
    ids=["F3_ez+20", "F6_ey-20_climb", "F4_ey+20"],
)
def test_ppfc_paper_case_inside_envelope_and_forms_in_time(start, target):
    t, e, (lo, up), ratio = fly(PpfcController(PpfcParams()), [start], [target])
    assert np.all(e >= lo - 1e-9) and np.all(e <= up + 1e-9), "error left its prescribed envelope"
    ts = settle(t, e)
    assert 5.5 <= ts <= 8.0, f"formed in {ts:.2f} s (paper 6.65 s, reconstruction 6.61 s)"
    assert ratio <= 1.0 + 1e-12
    axis = int(np.argmax(np.abs(e[0, 0])))
    sign = np.sign(e[0, 0, axis])
    assert np.all(sign * e[:, 0, axis] > -0.3), "no overshoot past the slot beyond l_down * varpi0"


def test_ppfc_reading_a_violates_for_climbing_follower():
    """Reconstruction 2.3: under reading A, follower 6 (must climb 20 m) leaves its funnel (paper PPFC, no reset)."""
    t, e, (lo, up), _ = fly(PpfcController(PpfcParams(funnel_reset=False)), [(-90, -20, 0)], [(-90, 0, 0)],
                           limits=OverloadLimits(saturation="total"))
    assert np.any(e < lo - 1e-6) or np.any(e > up + 1e-6)


def test_dsfc_paper_like_overshoots_by_metres_where_ppfc_does_not():
    start, target = [(-60, 0, 45)], [(-60, 0, 25)]
    _, e_d, _, _ = fly(DsfcController(DsfcParams()), start, target, duration_s=25)
    _, e_p, _, _ = fly(PpfcController(PpfcParams()), start, target, duration_s=25)
    over_d = -e_d[:, 0, 2].min()
    over_p = max(0.0, -e_p[:, 0, 2].min())
    assert over_d > 8.0, f"DSFC paper-like overshoot {over_d:.1f} m (paper 14 m, reconstruction 13.5 m)"
    assert over_p < 0.3


def test_fleet_vectorised_equals_loop_over_single_followers():
    f1 = np.array([[-30, 0, -30], [-30, 0, 30], [-60, 0, 45], [-60, 20, 0], [-60, 0, -45], [-90, -20, 0]], float)
    f2 = np.array([[-30, 0, -15], [-30, 0, 15], [-60, 0, 25], [-60, 0, 0], [-60, 0, -25], [-90, 0, 0]], float)
    _, e_all, _, _ = fly(PpfcController(PpfcParams()), f1, f2, duration_s=8)
    for i in range(6):
        _, e_one, _, _ = fly(PpfcController(PpfcParams()), f1[i : i + 1], f2[i : i + 1], duration_s=8)
        np.testing.assert_allclose(e_all[:, i], e_one[:, 0], atol=1e-9)


def test_funnel_reset_option_reopens_violated_channels():
    """A 25 m longitudinal error is beyond what n_x = 0.8 keeps inside the funnel (reconstruction 12).

    Without the reset the error leaves its funnel (measured by 1.13 m) and nothing is re-opened; with it the
    channel is re-opened (measured: once) and the error stays inside the controller's funnel at every step,
    then forms (measured 7.4 s).
    """
    plain = PpfcController(PpfcParams(funnel_reset=False))
    _, e, (lo, up), _ = fly(plain, [(-35, 0, 0)], [(-60, 0, 0)], duration_s=15)
    assert plain.n_resets == 0
    assert float(np.max(np.maximum(e - up, lo - e))) > 0.5
    ctrl = PpfcController(PpfcParams(funnel_reset=True))
    t, e, (lo, up), _ = fly(ctrl, [(-35, 0, 0)], [(-60, 0, 0)], duration_s=15)
    assert ctrl.n_resets >= 1
    assert np.all(e >= lo - 1e-9) and np.all(e <= up + 1e-9), "error outside the re-opened funnel"
    assert settle(t, e) < 9.0


def test_cross_term_keeps_longitudinal_20m_error_inside_envelope():
    """Reconstruction 12: e_x0 = 20 m marginally violates the funnel; the cross term -R eps fixes it (6.23 s)."""
    no_reset = PpfcParams(funnel_reset=False)  # the paper's PPFC: its own funnel is the prescribed one
    t, e, (lo, up), _ = fly(PpfcController(no_reset), [(-40, 0, 0)], [(-60, 0, 0)], duration_s=15)
    plain_violation = float(np.max(np.maximum(e - up, lo - e)))
    t, e, (lo, up), _ = fly(PpfcController(PpfcParams(cross_term=True, funnel_reset=False)), [(-40, 0, 0)],
                            [(-60, 0, 0)], duration_s=15)
    assert np.all(e >= lo - 1e-9) and np.all(e <= up + 1e-9)
    assert plain_violation > 0.0
    assert 5.5 <= settle(t, e) <= 7.5


def test_leader_float_command_equals_vector_form(rng):
    from guidance.frames import trajectory_rotation
    from guidance.leader import (
        LeaderTrackingParams,
        ReferencePoint,
        leader_command,
        leader_command_floats,
        reference_feedforward,
    )

    prm = LeaderTrackingParams()
    for _ in range(20):
        rp, rv, ra = rng.normal(0, 100, 3), rng.normal(0, 40, 3), rng.normal(0, 3, 3)
        p = rp + rng.normal(0, 5, 3)
        th, ps, v = rng.uniform(-0.3, 0.3), rng.uniform(-3, 3), rng.uniform(30, 45)
        c = trajectory_rotation(th, ps)
        want = leader_command(ReferencePoint(rp, rv, ra), p, c[0] * v, c, prm, G)
        ff = reference_feedforward(rp[None], rv[None], ra[None], prm, G)[0].tolist()
        got = leader_command_floats(ff, p.tolist(), th, ps, v, prm)
        np.testing.assert_allclose(got, want, atol=1e-10)
