"""Autopilot flying JSBSim: step responses, acceleration tracking, wind/turbulence, the second airframe.

A small harness stands in for the runner: leader straight and level, followers under constant commands, at the
rates every scenario flies: autopilot at the scenario default ``jsbsim.autopilot_hz`` (120 Hz, the generated
JSBSim system), JSBSim at 120 Hz, guidance commands every ``scenario.dt_s`` = 0.05 s. Stated bounds
(formflight_uav; measured at 40 m/s with the Python autopilot at 30 Hz:
bank rise 0.20 s, load-factor rise 0.17 s, a_x rise 0.10 s with 9 % overshoot, |beta| 1.1 deg):
* bank step 0 -> 30 deg: 63 % rise <= 0.35 s, overshoot <= 10 %, |beta| <= 2 deg;
* load factor step 1 -> 1.5 g: 63 % rise <= 0.4 s, overshoot <= 10 %;
* tangential step a_x 0 -> 2 m/s^2: 63 % rise <= 0.4 s, overshoot <= 35 % (the speed channel is an outer loop,
  at 30 Hz by default: measured 31 % at 30 m/s, 14 % at 40 m/s, 4 % at 45 m/s; 26 / 11 / 3 % with every loop at
  120 Hz);
* constant commands: achieved vs commanded RMS <= 0.2 m/s^2 per axis after a 2 s transient.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.frames import GeoOrigin
from sim.models.jsbsim import JsbsimFleetModel
from sim.scenario.schema import JsbsimSection
from sim.state import PSI, THETA, V

pytestmark = pytest.mark.jsbsim

G = 9.8
ORIGIN = GeoOrigin(lat_deg=45.0, lon_deg=7.0, alt_m=200.0)
#: the autopilot rate every scenario flies unless it sets jsbsim.autopilot_hz (one source: the scenario schema)
AP_HZ = JsbsimSection().autopilot_hz
DT = 1.0 / AP_HZ  # one autopilot period: sample the responses finely
GUIDANCE_DT = 0.05  # the built-in scenarios' scenario.dt_s


def _fleet(n: int, v: float = 40.0, aircraft: str = "formflight_uav", **kw) -> tuple[JsbsimFleetModel, np.ndarray]:
    m = JsbsimFleetModel(n, aircraft=aircraft, origin=ORIGIN, **{"autopilot_hz": AP_HZ, **kw})
    x0 = np.zeros((n, 6))
    x0[:, 2] = 100.0 * np.arange(n)
    x0[:, 1] = 400.0
    x0[:, V] = v
    return m, m.reset(x0, np.tile([0.0, G, 0.0], (n, 1)), rng=np.random.default_rng(3))


def _rise_and_overshoot(t: np.ndarray, y: np.ndarray, y0: float, y1: float) -> tuple[float, float]:
    frac = (y - y0) / (y1 - y0)
    return float(t[np.argmax(frac >= 0.63)]), float(max(0.0, frac.max() - 1.0))


def _step_responses(v: float) -> dict[str, float]:
    m, _ = _fleet(3, v)
    u = np.tile([0.0, G, 0.0], (3, 1))
    u[0] = [0.0, G, G * math.tan(math.radians(30.0))]
    u[1] = [0.0, 1.5 * G, 0.0]
    u[2] = [2.0, G, 0.0]
    n = int(2.0 / DT)
    phi, beta, a = np.zeros(n), np.zeros(n), np.zeros((n, 3, 3))
    for k in range(n):
        m.step(u, DT)
        tel = m.telemetry()
        assert tel is not None
        phi[k], beta[k], a[k] = tel.phi_rad[0], tel.beta_rad[0], tel.accel_achieved_mps2
    t = DT * np.arange(1, n + 1)
    out = {}
    out["bank_rise_s"], out["bank_overshoot"] = _rise_and_overshoot(t, np.degrees(phi), 0.0, 30.0)
    out["beta_max_deg"] = float(np.degrees(np.abs(beta).max()))
    out["n_rise_s"], out["n_overshoot"] = _rise_and_overshoot(t, a[:, 1, 1] / G, 1.0, 1.5)
    out["ax_rise_s"], out["ax_overshoot"] = _rise_and_overshoot(t, a[:, 2, 0], 0.0, 2.0)
    out["n_final"] = float(a[-20:, 1, 1].mean() / G)
    out["bank_final_deg"] = float(np.degrees(phi[-20:].mean()))
    return out


def _check_steps(r: dict[str, float]) -> None:
    assert r["bank_rise_s"] <= 0.35 and r["bank_overshoot"] <= 0.10, r
    assert abs(r["bank_final_deg"] - 30.0) < 1.5, r
    assert r["beta_max_deg"] <= 2.0, r
    assert r["n_rise_s"] <= 0.4 and r["n_overshoot"] <= 0.10, r
    assert abs(r["n_final"] - 1.5) < 0.05, r
    assert r["ax_rise_s"] <= 0.4 and r["ax_overshoot"] <= 0.35, r


def test_step_responses_at_cruise() -> None:
    _check_steps(_step_responses(40.0))


@pytest.mark.parametrize("v", [30.0, 45.0])
def test_step_responses_across_the_speed_range(v: float) -> None:
    _check_steps(_step_responses(v))


def _hold(x: np.ndarray, extra: np.ndarray, v_ref: float = 40.0) -> np.ndarray:
    """Stand-in for guidance: level-flight specific force plus ``extra``, with the weak speed and flight-path
    feedback that guidance provides (pure acceleration commands leave V and theta neutrally stable)."""
    u = extra.copy()
    u[:, 0] += G * np.sin(x[:, THETA]) + 0.2 * (v_ref - x[:, V])
    u[:, 1] += G * np.cos(x[:, THETA]) - 0.4 * x[:, V] * x[:, THETA]
    return u


def _tracking_rms(
    m: JsbsimFleetModel, x: np.ndarray, extra: np.ndarray, t_s: float, dt: float = GUIDANCE_DT
) -> tuple[np.ndarray, np.ndarray]:
    """Fly ``_hold`` commands for t_s; RMS (n_uav, 3) of achieved - commanded after 2 s, and the final state."""
    err = []
    for k in range(int(round(t_s / dt))):
        u = _hold(x, extra)
        x = m.step(u, dt)
        tel = m.telemetry()
        assert tel is not None
        if k * dt >= 2.0:
            err.append(tel.accel_achieved_mps2 - u)
    return np.sqrt(np.mean(np.square(err), axis=0)), x


def test_constant_commands_are_tracked_within_0_2_mps2() -> None:
    """Leader straight and level; followers turn both ways, pull, push and speed up (sustainable commands)."""
    m, x = _fleet(5)
    extra = np.array([  # on top of level flight
        [0.0, 0.0, 0.0],
        [0.0, 0.0, 4.0],
        [0.0, 0.0, -5.0],
        [0.0, 1.5, 0.0],
        [0.8, -1.0, 2.0],
    ])
    rms, _ = _tracking_rms(m, x, extra, 12.0)
    assert rms.max() <= 0.2, rms


def test_leader_flies_straight_and_level_among_manoeuvring_followers() -> None:
    m, x0 = _fleet(3)
    u = np.array([[0.0, G, 0.0], [0.0, G, 3.0], [0.5, G, -3.0]])
    for _ in range(100):
        x = m.step(u, 0.1)
    # 10 s at 40 m/s: 400 m north, no lateral or vertical drift, speed held
    assert x[0, 0] == pytest.approx(400.0, abs=2.0)
    assert abs(x[0, 2] - x0[0, 2]) < 1.0 and abs(x[0, 1] - x0[0, 1]) < 2.0
    assert x[0, V] == pytest.approx(40.0, abs=0.3)
    # followers turned the way they were told (psi positive left): right turn -> psi decreases
    assert x[1, PSI] < -0.5 and x[2, PSI] > 0.5


def test_wind_and_turbulence_stay_controlled() -> None:
    m, x = _fleet(3, wind_ned_mps=(4.0, -3.0, 0.0), turbulence="milspec", turbulence_severity=3,
                  turbulence_wind_20ft_mps=7.5)
    extra = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 3.0], [0.3, 1.0, 0.0]])
    rms, _ = _tracking_rms(m, x, extra, 20.0)
    assert rms.max() <= 1.5, rms  # moderate turbulence: controlled, not exact
    tel = m.telemetry()
    assert tel is not None and np.all(np.abs(tel.phi_rad) < m.params.bank_max_rad + 0.2)


@pytest.mark.slow
def test_long_turning_flight_in_turbulence_has_bounded_errors() -> None:
    m, x = _fleet(7, turbulence="milspec", turbulence_severity=4, turbulence_wind_20ft_mps=10.0)
    extra = np.zeros((7, 3))
    extra[1::2, 2] = 4.0
    extra[2::2, 2] = -4.0
    rms, _ = _tracking_rms(m, x, extra, 120.0)
    assert rms.max() <= 2.0, rms


def test_c172p_flies_level_and_turns_with_its_own_configuration() -> None:
    m, x0 = _fleet(2, aircraft="c172p")
    extra = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, G * math.tan(math.radians(20.0))]])
    rms, x = _tracking_rms(m, x0, extra, 15.0)
    tel = m.telemetry()
    assert tel is not None
    assert abs(x[0, 1] - x0[0, 1]) < 5.0 and abs(x[0, V] - 40.0) < 1.0
    assert math.degrees(tel.phi_rad[1]) == pytest.approx(20.0, abs=2.0)
    assert abs(math.degrees(tel.beta_rad[1])) < 3.0
    assert rms.max() <= 0.3, rms
