"""Acceleration autopilot (guidance/autopilot.py): configuration loading, signs, limits, anti-windup, batching."""

from __future__ import annotations

import math
import tomllib

import numpy as np
import pytest

from aircraft import AIRCRAFT_DIR
from guidance.autopilot import (
    M_GAMMA,
    M_NZ,
    M_PHI,
    M_VAIR,
    M_VG,
    N_MEAS,
    FleetAutopilot,
    TrimFeedforward,
    autopilot_params_from_dict,
    load_autopilot_params,
)
from sim.scenario.schema import JsbsimSection

G = 9.8
#: one autopilot period at the rate every scenario flies (jsbsim.autopilot_hz, 30 Hz; one source: the schema)
AP_HZ = JsbsimSection().autopilot_hz
DT_AP = 1.0 / AP_HZ
CONFIGS = sorted(p.parent.name for p in AIRCRAFT_DIR.glob("*/autopilot.toml"))


def _level_meas(n: int, v: float = 40.0) -> np.ndarray:
    m = np.zeros((N_MEAS, n))
    m[M_VAIR] = v
    m[M_VG] = v
    m[M_NZ] = 1.0
    return m


def _trim(n: int) -> TrimFeedforward:
    return TrimFeedforward(
        elevator=np.full(n, 0.02), aileron=np.full(n, -0.01), rudder=np.full(n, 0.015),
        throttle=np.full(n, 0.3), a_x_mps2=np.zeros(n),
    )


def _autopilot(name: str, n: int, v: float = 40.0) -> FleetAutopilot:
    ap = FleetAutopilot(load_autopilot_params(AIRCRAFT_DIR / name / "autopilot.toml"), n, G)
    ap.reset(_trim(n), np.full(n, v))
    return ap


def test_both_airframes_ship_a_configuration() -> None:
    assert {"formflight_uav", "c172p"} <= set(CONFIGS)


@pytest.mark.parametrize("name", CONFIGS)
def test_configuration_loads_with_degrees_converted(name: str) -> None:
    path = AIRCRAFT_DIR / name / "autopilot.toml"
    raw = tomllib.loads(path.read_text())
    p = load_autopilot_params(path)
    assert p.bank_max_rad == pytest.approx(math.radians(raw["limits"]["bank_max_deg"]))
    assert p.alpha_fault_rad == pytest.approx(math.radians(raw["limits"]["alpha_fault_deg"]))
    assert len(p.trim_speeds_mps) == len(p.trim_throttle) == len(p.trim_elevator)


def _raw(name: str = "formflight_uav") -> dict:
    return tomllib.loads((AIRCRAFT_DIR / name / "autopilot.toml").read_text())


def test_typo_in_key_suggests_the_valid_one() -> None:
    raw = _raw()
    raw["roll"]["roll_kpp"] = raw["roll"].pop("roll_kp")
    with pytest.raises(ValueError, match="roll_kpp.*did you mean 'roll_kp'"):
        autopilot_params_from_dict(raw)


def test_missing_key_is_named() -> None:
    raw = _raw()
    del raw["yaw"]["yaw_k_beta"]
    with pytest.raises(ValueError, match="missing keys yaw_k_beta"):
        autopilot_params_from_dict(raw)


@pytest.mark.parametrize(
    ("section", "key", "value", "match"),
    [
        ("signs", "elevator_nose_up_sign", 0.5, "must be \\+1 or -1"),
        ("limits", "bank_max_deg", 89.0, "must be < 85 deg"),
        ("limits", "load_factor_max", -1.0, "load_factor_max"),
        ("trim", "trim_speeds_mps", [40.0, 30.0, 50.0, 55.0, 60.0, 65.0, 70.0, 75.0, 80.0], "increase strictly"),
    ],
)
def test_invalid_values_are_rejected(section: str, key: str, value: object, match: str) -> None:
    raw = _raw()
    raw[section][key] = value
    with pytest.raises(ValueError, match=match):
        autopilot_params_from_dict(raw)


def test_missing_file_names_the_fix(tmp_path) -> None:
    with pytest.raises(ValueError, match="not found.*copy aircraft/formflight_uav/autopilot.toml"):
        load_autopilot_params(tmp_path / "nope" / "autopilot.toml")


@pytest.mark.parametrize("name", CONFIGS)
def test_trim_state_and_trim_command_return_the_trim_controls(name: str) -> None:
    p = load_autopilot_params(AIRCRAFT_DIR / name / "autopilot.toml")
    v = min(max(40.0, p.speed_min_mps + 1.0), p.speed_max_mps - 1.0)  # a trim inside the configured speed range
    ap = _autopilot(name, 3, v)
    meas = _level_meas(3, v)
    # a configuration with a trimmed-bank table trims at that bank: the trim state flies it (the turn-rate and
    # 1/cos terms of a 0.1-0.4 deg bank move the surfaces by < 1e-3)
    tol = 1e-12
    if p.trim_bank_rad:
        meas[M_PHI] = np.interp(v, p.trim_speeds_mps, p.trim_bank_rad)
        tol = 1e-3
    out = ap.step(np.tile([0.0, G, 0.0], (3, 1)), meas, DT_AP)
    np.testing.assert_allclose(out.elevator_norm, 0.02, atol=tol)
    np.testing.assert_allclose(out.aileron_norm, -0.01, atol=tol)
    np.testing.assert_allclose(out.rudder_norm, 0.015, atol=tol)
    np.testing.assert_allclose(out.throttle_norm, 0.3, atol=1e-12)


def _with_bank_table(bank_deg: list[float] | None) -> FleetAutopilot:
    data = tomllib.loads((AIRCRAFT_DIR / "formflight_uav" / "autopilot.toml").read_text())
    if bank_deg is not None:
        data["trim"]["trim_bank_deg"] = bank_deg
    ap = FleetAutopilot(autopilot_params_from_dict(data), 2, G)
    ap.reset(_trim(2), np.full(2, 40.0))
    return ap


def test_trimmed_bank_table_offsets_the_bank_demand_and_its_absence_changes_nothing() -> None:
    speeds = load_autopilot_params(AIRCRAFT_DIR / "formflight_uav" / "autopilot.toml").trim_speeds_mps
    u = np.array([[0.5, G, 0.0], [-0.3, 1.2 * G, 2.0]])
    meas = _level_meas(2)
    meas[M_PHI] = [0.01, -0.02]
    plain, zeros = _with_bank_table(None), _with_bank_table([0.0] * len(speeds))
    ramp = _with_bank_table([0.1 * k for k in range(len(speeds))])  # 0.1 deg more per trim speed
    for _ in range(5):
        a, b, c = (ap.step(u, meas, DT_AP) for ap in (plain, zeros, ramp))
    assert all(np.array_equal(getattr(a, f), getattr(b, f)) for f in a.__slots__)  # bit-identical
    want = np.radians(np.interp(40.0, speeds, [0.1 * k for k in range(len(speeds))]))
    np.testing.assert_allclose(ramp.phi_cmd_rad - plain.phi_cmd_rad, want, atol=1e-12)
    assert not np.array_equal(c.aileron_norm, a.aileron_norm)
    with pytest.raises(ValueError, match="trim_bank_deg"):
        _with_bank_table([0.0])  # one bank per trim speed


@pytest.mark.parametrize("name", CONFIGS)
def test_right_turn_and_pull_up_move_the_surfaces_the_configured_way(name: str) -> None:
    ap = _autopilot(name, 2)
    p = ap.params
    u = np.array([[0.0, G, 3.0], [0.0, 1.4 * G, 0.0]])
    out = ap.step(u, _level_meas(2), DT_AP)
    # roll right: aileron moves in the sign that gives positive p
    assert np.sign(out.aileron_norm[0] - (-0.01)) == p.aileron_roll_right_sign
    # pull up: elevator moves in the sign that gives positive q
    assert np.sign(out.elevator_norm[1] - 0.02) == p.elevator_nose_up_sign
    bank_trim = float(np.interp(40.0, p.trim_speeds_mps, p.trim_bank_rad)) if p.trim_bank_rad else 0.0
    assert ap.phi_cmd_rad[0] == pytest.approx(math.atan2(3.0, G) + bank_trim)


def test_bank_and_load_factor_demands_are_limited() -> None:
    ap = _autopilot("formflight_uav", 2)
    p = ap.params
    u = np.array([[0.0, G, 50.0], [0.0, 6.0 * G, 0.0]])
    for _ in range(round(3 * AP_HZ)):  # 3 s: let the load-factor prefilter settle
        ap.step(u, _level_meas(2), DT_AP)
    assert ap.phi_cmd_rad[0] == pytest.approx(p.bank_max_rad)
    assert ap.n_cmd[1] == pytest.approx(p.load_factor_max, rel=1e-6)


def test_integrators_do_not_wind_up_while_saturated() -> None:
    p = _autopilot("formflight_uav", 1).params
    meas = _level_meas(1)
    meas[M_PHI] = -1.0  # large bank error and a roll rate the wrong way: the aileron saturates
    meas[5] = -2.0  # M_P
    u = np.array([[0.0, G, G * math.tan(p.bank_max_rad)]])
    released = []
    for n_saturated in (round(2 * AP_HZ), round(20 * AP_HZ)):  # 2 s and 20 s at the limit
        ap = _autopilot("formflight_uav", 1)
        for _ in range(n_saturated):
            out = ap.step(u, meas, DT_AP)
        assert out.aileron_norm[0] == pytest.approx(p.aileron_max)
        released.append(ap.step(np.array([[0.0, G, 0.0]]), _level_meas(1), DT_AP).aileron_norm[0])
    # no accumulation while saturated: the output after release does not depend on how long it lasted
    assert released[0] == pytest.approx(released[1], abs=1e-12)
    assert abs(released[0] - (-0.01)) <= p.roll_imax + 1e-9


def test_speed_reference_follows_the_commanded_tangential_force() -> None:
    ap = _autopilot("formflight_uav", 1)
    u = np.array([[1.0, G, 0.0]])
    for _ in range(round(AP_HZ)):  # 1 s
        ap.step(u, _level_meas(1), DT_AP)
    # 1 s at dV/dt = 1 m/s^2 (level): +1 m/s, inside the reference lead limit
    assert ap.speed_ref_mps[0] == pytest.approx(41.0, abs=1e-9)
    # climbing at gamma: dV/dt = a_x - g sin(gamma); a_x = g sin(gamma) holds the speed
    ap2 = _autopilot("formflight_uav", 1)
    meas = _level_meas(1)
    meas[M_GAMMA] = 0.1
    for _ in range(round(AP_HZ)):
        ap2.step(np.array([[G * math.sin(0.1), G, 0.0]]), meas, DT_AP)
    assert ap2.speed_ref_mps[0] == pytest.approx(40.0, abs=1e-9)


def test_fleet_step_equals_single_aircraft_steps() -> None:
    rng = np.random.default_rng(7)
    n = 5
    fleet = _autopilot("formflight_uav", n)
    singles = [_autopilot("formflight_uav", 1) for _ in range(n)]
    for _ in range(20):
        u = np.column_stack([rng.normal(0, 1, n), G + rng.normal(0, 3, n), rng.normal(0, 4, n)])
        meas = _level_meas(n) + rng.normal(0, 0.02, (N_MEAS, n))
        meas[M_VAIR] = meas[M_VG] = 35.0 + 10 * rng.random(n)
        out = fleet.step(u, meas, DT_AP)
        for i, s in enumerate(singles):
            one = s.step(u[i : i + 1], meas[:, i : i + 1], DT_AP)
            for ch in ("elevator_norm", "aileron_norm", "rudder_norm", "throttle_norm", "speed_brake_norm"):
                np.testing.assert_allclose(getattr(out, ch)[i], getattr(one, ch)[0], rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("name", CONFIGS)
def test_hard_deceleration_uses_the_speed_brake_only_where_configured(name: str) -> None:
    ap = _autopilot(name, 1)
    out = ap.step(np.array([[-0.8 * G, G, 0.0]]), _level_meas(1), DT_AP)
    assert out.throttle_norm[0] < 0.3  # throttle reduced (slew-limited) toward idle
    if ap.params.speed_brake_per_throttle > 0:
        assert 0.0 < out.speed_brake_norm[0] <= 1.0 + 1e-12
    else:
        assert out.speed_brake_norm[0] == 0.0



def test_scalar_lift_vector_inversion_equals_the_shared_one() -> None:
    """step_rows inlines guidance.attitude.bank_and_load_factor per aircraft: same bank demand."""
    from guidance.attitude import bank_and_load_factor

    rng = np.random.default_rng(3)
    n = 6
    ap = _autopilot("formflight_uav", n)
    u = np.column_stack([np.zeros(n), rng.normal(G, 8.0, n), rng.normal(0.0, 6.0, n)])
    u[0, 1] = -3.0  # negative lift demand: kept lift-up
    ap.step(u, _level_meas(n), DT_AP)
    want = np.clip(bank_and_load_factor(u, G)[0], -ap.params.bank_max_rad, ap.params.bank_max_rad)
    np.testing.assert_allclose(ap.phi_cmd_rad, want, rtol=0, atol=1e-12)


def test_step_rows_equals_the_array_interface() -> None:
    rng = np.random.default_rng(11)
    n = 4
    a, b = _autopilot("c172p", n), _autopilot("c172p", n)
    for _ in range(30):
        u = np.column_stack([rng.normal(0, 2, n), G + rng.normal(0, 3, n), rng.normal(0, 4, n)])
        meas = _level_meas(n) + rng.normal(0, 0.05, (N_MEAS, n))
        rows = b.step_rows(u.tolist(), [[*col, 123.0] for col in meas.T.tolist()], DT_AP)  # extra entries ignored
        cmd = a.step(u, meas, DT_AP)
        np.testing.assert_array_equal(np.stack([cmd.elevator_norm, cmd.aileron_norm, cmd.rudder_norm,
                                                cmd.throttle_norm, cmd.speed_brake_norm]), np.array(rows).T)
