"""The generated JSBSim system against the Python autopilot it mirrors (guidance.autopilot, the reference).

Same fleet, same commands, same rate: a 30 deg bank step, a 1.5 g load-factor step and a +2 m/s^2 speed step,
flown 4 s under the built-in scenarios' 20 Hz guidance. The two differ only in timing (JSBSim evaluates the
system after integrating the state, before refreshing airspeed, alpha, beta and Nz), so they agree far more
closely than the reference agrees with itself at another rate. Stated tolerances (measured, inner loops at 120 Hz
and outer at 30 Hz, the default: formflight_uav 0.07 m, 0.55 deg, 0.15 m/s^2, controls 0.04; c172p 0.10 m,
0.09 deg, 0.05 m/s^2, 0.03; every loop at 30 Hz 0.17 m / 1.0 deg / 0.25 m/s^2 and 0.08 m / 0.10 deg /
0.04 m/s^2; the reference at 30 Hz vs the default: 0.17 m, 1.4 deg, 0.26 m/s^2, controls 0.15).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from sim.frames import GeoOrigin
from sim.models.jsbsim import JsbsimFleetModel
from sim.models.jsbsim import autopilot_system as aps
from sim.models.jsbsim import fleet as fleet_module
from sim.models.jsbsim import props as jp
from sim.state import Outcome, V, VehicleFault

pytestmark = pytest.mark.jsbsim

G = 9.8
ORIGIN = GeoOrigin(47.397742, 8.545594, 488.0)
#: (position m, bank deg, achieved specific force m/s^2, surface commands) tolerances
TOL = {120.0: (0.2, 1.0, 0.3, 0.06), 30.0: (0.4, 2.0, 0.5, 0.1)}


def _fleet(kind: str, hz: float, aircraft: str, v: float,
           outer_hz: float | None = None) -> tuple[JsbsimFleetModel, np.ndarray]:
    m = JsbsimFleetModel(3, aircraft=aircraft, origin=ORIGIN, autopilot_hz=hz, autopilot=kind, outer_hz=outer_hz)
    x0 = np.zeros((3, 6))
    x0[:, 2] = 100.0 * np.arange(3)
    x0[:, 1] = 400.0
    x0[:, V] = v
    return m, m.reset(x0, np.tile([0.0, G, 0.0], (3, 1)), rng=np.random.default_rng(3))


def _steps(kind: str, hz: float, aircraft: str, v: float, t_s: float = 4.0,
           outer_hz: float | None = None) -> dict[str, np.ndarray]:
    m, x = _fleet(kind, hz, aircraft, v, outer_hz)
    u = np.tile([0.0, G, 0.0], (3, 1))
    u[0] = [0.0, G, G * math.tan(math.radians(30.0))]
    u[1] = [0.0, 1.5 * G, 0.0]
    u[2] = [2.0, G, 0.0]
    rec: dict[str, list[np.ndarray]] = {"pos": [], "phi": [], "acc": [], "ctrl": []}
    for _ in range(round(t_s / 0.05)):
        x = m.step(u, 0.05)
        tel = m.telemetry()
        assert tel is not None
        rec["pos"].append(x[:, :3].copy())
        rec["phi"].append(np.degrees(tel.phi_rad))
        rec["acc"].append(tel.accel_achieved_mps2.copy())
        rec["ctrl"].append(np.stack([tel.elevator_norm, tel.aileron_norm, tel.rudder_norm, tel.throttle_norm]))
    m.close()
    return {k: np.array(v) for k, v in rec.items()}


@pytest.mark.parametrize(("aircraft", "v"), [("formflight_uav", 40.0), ("c172p", 50.0)])
@pytest.mark.parametrize("hz", [120.0, 30.0])
def test_system_and_python_reference_agree_on_step_responses(aircraft: str, v: float, hz: float) -> None:
    ref, sys_ = _steps("python", hz, aircraft, v), _steps("system", hz, aircraft, v)
    tol_pos, tol_phi, tol_acc, tol_ctrl = TOL[hz]
    d = {k: float(np.abs(sys_[k] - ref[k]).max()) for k in ref}
    assert d["pos"] < tol_pos and d["phi"] < tol_phi and d["acc"] < tol_acc and d["ctrl"] < tol_ctrl, d
    # both actually flew the steps (a comparison of two aircraft that ignore the commands would pass trivially)
    assert abs(ref["phi"][-20:, 0].mean() - 30.0) < 2.0 and abs(sys_["phi"][-20:, 0].mean() - 30.0) < 2.0
    assert abs(sys_["acc"][-20:, 1, 1].mean() / G - 1.5) < 0.08


@pytest.mark.parametrize(("hz", "outer_hz"), [(120.0, 120.0), (120.0, 40.0), (60.0, 30.0)])
def test_system_and_reference_agree_at_other_outer_rates(hz: float, outer_hz: float) -> None:
    """One rate (outer = inner: the single-rate loop) and other nestings: the system's clock-free flags and the
    reference's schedule agree; the outer rate is in effect (120/120 and 120/30 differ beyond the agreement)."""
    ref = _steps("python", hz, "formflight_uav", 40.0, outer_hz=outer_hz)
    sys_ = _steps("system", hz, "formflight_uav", 40.0, outer_hz=outer_hz)
    tol_pos, tol_phi, tol_acc, tol_ctrl = TOL[120.0]
    d = {k: float(np.abs(sys_[k] - ref[k]).max()) for k in ref}
    assert d["pos"] < tol_pos and d["phi"] < tol_phi and d["acc"] < tol_acc and d["ctrl"] < tol_ctrl, d
    if (hz, outer_hz) == (120.0, 120.0):
        two_rate = _steps("python", 120.0, "formflight_uav", 40.0)  # the default: outer loops at 30 Hz
        assert float(np.abs(two_rate["ctrl"][:, 3] - ref["ctrl"][:, 3]).max()) > 1e-3  # the throttle's slew steps


def test_the_due_flags_follow_the_rates_across_guidance_steps() -> None:
    """Runs of (outer due, inner due, ticks) for 6-tick guidance steps: outer every 4 ticks, inner every tick."""
    m, _ = _fleet("system", 120.0, "formflight_uav", 40.0)
    assert (m.autopilot_every, m.outer_every, m.outer_hz) == (1, 4, 30.0)
    assert m._schedule(0, 6) == [(1, 1, 1), (0, 1, 3), (1, 1, 1), (0, 1, 1)]
    assert m._schedule(6, 6) == [(0, 1, 2), (1, 1, 1), (0, 1, 3)]
    m.close()
    slow, _ = _fleet("system", 30.0, "formflight_uav", 40.0, outer_hz=15.0)
    assert slow._schedule(0, 6) == [(1, 1, 1), (0, 0, 3), (0, 1, 1), (0, 0, 1)]
    slow.close()
    with pytest.raises(ValueError, match="outer_hz=50.0 must divide autopilot_hz=120.0"):
        JsbsimFleetModel(1, origin=ORIGIN, outer_hz=50.0)


def test_the_comparison_detects_a_wrong_loop(monkeypatch) -> None:
    """A system generated with the aileron sign flipped fails the agreement by far: the test can fail."""
    orig = aps.system_xml

    def flipped(params, g, **kw):  # type: ignore[no-untyped-def]
        return orig(dataclasses.replace(params, aileron_roll_right_sign=-params.aileron_roll_right_sign), g, **kw)

    ref = _steps("python", 120.0, "formflight_uav", 40.0, t_s=1.0)
    monkeypatch.setattr(fleet_module.aps, "system_xml", flipped)
    try:
        bad = _steps("system", 120.0, "formflight_uav", 40.0, t_s=1.0)
    except VehicleFault:  # rolled away and stalled: detected as well
        return
    assert float(np.abs(bad["phi"] - ref["phi"]).max()) > 10.0


def test_system_mode_writes_only_the_commands_and_reports_the_controls_it_set() -> None:
    m, x = _fleet("system", 120.0, "formflight_uav", 40.0)
    u = np.tile([0.0, G, 0.0], (3, 1))
    u[0, 2] = 3.0
    m.step(u, 0.05)
    tel = m.telemetry()
    assert tel is not None
    for i, fdm in enumerate(m._fdms):
        assert fdm[aps.AZ_CMD] == u[i, 2]
        assert tel.aileron_norm[i] == fdm[jp.AILERON_CMD] and tel.throttle_norm[i] == fdm[jp.THROTTLE_CMD]
    assert tel.aileron_norm[0] != tel.aileron_norm[1]  # the banking aircraft moved its ailerons
    assert np.allclose(m.speed_ref_mps, m.loop_state[:, 3]) and m.loop_state.shape == (3, 7)


@pytest.mark.parametrize("hz", [120.0, 30.0])
def test_stall_is_detected_with_the_system(hz: float) -> None:
    m, _ = _fleet("system", hz, "formflight_uav", 40.0)
    u = np.tile([0.0, G, 0.0], (3, 1))
    u[1] = [-8.0, 2.5 * G, 0.0]  # idle power and a sustained pull
    with pytest.raises(VehicleFault, match="UAV 1 stalled") as info:
        for _ in range(600):
            m.step(u, 0.05)
    assert info.value.outcome is Outcome.STALL


def test_an_unknown_autopilot_kind_is_refused() -> None:
    with pytest.raises(ValueError, match="autopilot='c\\+\\+' must be one of system, python"):
        JsbsimFleetModel(1, origin=ORIGIN, autopilot="c++")


@pytest.mark.skipif("trim_bank_rad" not in {f.name for f in dataclasses.fields(fleet_module.AutopilotParams)},
                    reason="the configuration has no trimmed-bank table")
def test_a_trimmed_bank_table_is_mirrored(monkeypatch) -> None:
    """With a trimmed-bank table (straight flight at a small bank) the two still agree, and both fly the offset."""
    load = fleet_module.load_autopilot_params

    def banked(path):  # type: ignore[no-untyped-def]
        p = load(path)
        return dataclasses.replace(p, trim_bank_rad=tuple(math.radians(3.0) for _ in p.trim_speeds_mps))

    monkeypatch.setattr(fleet_module, "load_autopilot_params", banked)
    ref, sys_ = _steps("python", 120.0, "formflight_uav", 40.0), _steps("system", 120.0, "formflight_uav", 40.0)
    tol_pos, tol_phi, tol_acc, tol_ctrl = TOL[120.0]
    d = {k: float(np.abs(sys_[k] - ref[k]).max()) for k in ref}
    assert d["pos"] < tol_pos and d["phi"] < tol_phi and d["acc"] < tol_acc and d["ctrl"] < tol_ctrl, d
    # the level-flying aircraft (load-factor step, no lateral command) holds the 3 deg offset
    assert abs(sys_["phi"][-20:, 1].mean() - 3.0) < 1.0
