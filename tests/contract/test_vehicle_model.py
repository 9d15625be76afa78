"""The :class:`sim.models.base.VehicleModel` contract, checked on every model (Gymnasium's ``check_env`` idea).

Each model in :data:`MODELS` must: expose ``name`` and ``n_uav``; return from ``reset`` and ``step`` a finite
(n_uav, 6) float state in the paper frame (x forward, y up, z right; psi positive left) that later steps do not
mutate; report ``telemetry()`` as None or a :class:`~sim.state.Telemetry` whose arrays are (n_uav,) or
(n_uav, 3) and finite; fly the commands with the sign conventions the runner assumes (a_z > 0 turns right, a_y
above g climbs, a_x > 0 speeds up); give the same run for the same seed on a fresh instance, and on one instance
reset again (JSBSim does not meet the latter yet: a strict xfail); give a different run for another seed when
the model is random (JSBSim with MIL-spec turbulence) and the same run when it is not; allow ``close()`` twice.

A new model is added to :data:`MODELS` with a builder; every check then runs on it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, fields

import numpy as np
import pytest

from sim.frames import GeoOrigin
from sim.models.base import VehicleModel
from sim.models.point_mass import PointMassModel
from sim.state import N_STATE, PSI, THETA, Telemetry, V

G = 9.8
N_UAV = 3
DT_S = 0.05  # the built-in scenarios' guidance step (20 Hz); 6 JSBSim physics steps at 120 Hz
ORIGIN = GeoOrigin(lat_deg=47.397742, lon_deg=8.545594, alt_m=0.0)
#: 300 m up: above the altitude below which JSBSim's MIL-spec model takes its intensity from the 20 ft wind only
ALT_M = 300.0


@dataclass(frozen=True)
class ModelSpec:
    """How to build one model for the contract: name, builder (turbulent or not), and whether seeds matter."""

    name: str
    build: Callable[[bool], VehicleModel]
    random_when_turbulent: bool


def _point_mass(turbulent: bool) -> VehicleModel:
    return PointMassModel(N_UAV, G)  # no turbulence model: the builder ignores the flag


def _jsbsim(turbulent: bool) -> VehicleModel:
    from sim.models.jsbsim import JsbsimFleetModel

    return JsbsimFleetModel(N_UAV, origin=ORIGIN, g_mps2=G, autopilot_hz=30.0,
                            turbulence="milspec" if turbulent else "none", turbulence_severity=3,
                            turbulence_wind_20ft_mps=7.5)


MODELS = [
    ModelSpec("point-mass", _point_mass, random_when_turbulent=False),
    pytest.param(ModelSpec("jsbsim", _jsbsim, random_when_turbulent=True), marks=pytest.mark.jsbsim, id="jsbsim"),
]


def _x0() -> np.ndarray:
    """Three UAVs in a loose line abreast, level at 40 m/s heading north (psi = 0)."""
    x = np.zeros((N_UAV, N_STATE))
    x[:, 0] = -30.0 * np.arange(N_UAV)
    x[:, 1] = ALT_M
    x[:, 2] = 40.0 * np.arange(N_UAV)
    x[:, V] = 40.0
    return x


def _level(x: np.ndarray) -> np.ndarray:
    """Specific force of steady straight flight along the current flight path: (g sin theta, g cos theta, 0)."""
    u = np.zeros((len(x), 3))
    u[:, 0] = G * np.sin(x[:, THETA])
    u[:, 1] = G * np.cos(x[:, THETA])
    return u


def _fly(model: VehicleModel, seed: int, n_steps: int, extra: np.ndarray | None = None) -> np.ndarray:
    """reset with ``seed``, then ``n_steps`` steps of level flight plus ``extra`` (n_uav, 3); states (n+1, n_uav, 6)."""
    x = model.reset(_x0(), _level(_x0()), rng=np.random.default_rng(seed))
    out = [np.array(x, copy=True)]
    for _ in range(n_steps):
        u = _level(x) if extra is None else _level(x) + extra
        x = model.step(u, DT_S)
        out.append(np.array(x, copy=True))
    return np.array(out)


@pytest.fixture(params=MODELS, ids=lambda s: s.name)
def spec(request: pytest.FixtureRequest) -> ModelSpec:
    """One model of :data:`MODELS`."""
    return request.param


def _check_state(x: object, where: str) -> np.ndarray:
    assert isinstance(x, np.ndarray), f"{where}: state is a {type(x).__name__}, not an ndarray"
    assert x.shape == (N_UAV, N_STATE), f"{where}: state shape {x.shape}, want {(N_UAV, N_STATE)}"
    assert x.dtype == np.float64, f"{where}: state dtype {x.dtype}"
    assert np.isfinite(x).all(), f"{where}: non-finite state {x}"
    return x


def test_reset_step_telemetry_close_protocol(spec: ModelSpec) -> None:
    model = spec.build(False)
    try:
        assert model.name == spec.name and isinstance(model.name, str)
        assert model.n_uav == N_UAV
        x0 = _x0()
        x = _check_state(model.reset(x0, _level(x0), rng=np.random.default_rng(0)), "reset")
        # reset places the aircraft where asked (a 6-DOF model trims there: positions exact, speed and angles close)
        np.testing.assert_allclose(x[:, :3], x0[:, :3], atol=0.05)
        np.testing.assert_allclose(x[:, V], x0[:, V], atol=0.2)
        np.testing.assert_allclose(x[:, THETA:], x0[:, THETA:], atol=0.01)
        kept = []
        for k in range(10):
            x = _check_state(model.step(_level(x), DT_S), f"step {k}")
            kept.append((x, x.copy()))
            tel = model.telemetry()
            assert tel is None or isinstance(tel, Telemetry), f"telemetry is a {type(tel).__name__}"
            if tel is not None:
                for f in fields(tel):
                    val = getattr(tel, f.name)
                    if val is None:
                        continue
                    want = (N_UAV, 3) if f.name.startswith("accel") else (N_UAV,)
                    assert np.shape(val) == want, f"telemetry.{f.name} shape {np.shape(val)}, want {want}"
                    assert np.isfinite(val).all(), f"telemetry.{f.name} non-finite: {val}"
        for k, (ret, snap) in enumerate(kept):
            np.testing.assert_array_equal(ret, snap, err_msg=f"the state returned by step {k} was mutated later")
        # 10 steps of 0.05 s level flight at 40 m/s north: 20 m forward, no climb, no turn
        np.testing.assert_allclose(x[:, 0] - x0[:, 0], 20.0, atol=0.3)
        np.testing.assert_allclose(x[:, 1], ALT_M, atol=0.3)
        np.testing.assert_allclose(x[:, 2], x0[:, 2], atol=0.3)
    finally:
        model.close()
    model.close()  # idempotent


def test_commands_have_the_runner_sign_conventions(spec: ModelSpec) -> None:
    """a_z > 0 turns right (psi down, z up), a_y above g climbs, a_x > 0 speeds up: one UAV per command."""
    model = spec.build(False)
    extra = np.array([[0.0, 0.0, 3.0], [0.0, 2.0, 0.0], [1.0, 0.0, 0.0]])
    try:
        xs = _fly(model, 0, 40, extra)  # 2 s
    finally:
        model.close()
    x0, x = xs[0], xs[-1]
    assert x[0, PSI] < -0.05 and x[0, 2] > x0[0, 2] + 1.0, f"a_z > 0 did not turn right: {x[0]}"
    assert x[1, THETA] > 0.02 and x[1, 1] > x0[1, 1] + 1.0, f"a_y > g did not climb: {x[1]}"
    assert x[2, V] > x0[2, V] + 0.8, f"a_x = 1 m/s^2 for 2 s did not speed up: {x[2]}"


def test_same_seed_same_run_on_a_fresh_instance(spec: ModelSpec) -> None:
    """Random or not, a seed fixes the run (what the runner relies on: one fresh model per run)."""
    m1, m2 = spec.build(True), spec.build(True)
    try:
        a = _fly(m1, 11, 30)
        b = _fly(m2, 11, 30)
    finally:
        m1.close()
        m2.close()
    np.testing.assert_array_equal(a, b)


#: JsbsimFleetModel.reset re-trims from the previous run's state and does not restart JSBSim's turbulence
#: generator, so a second reset of one instance gives another run (measured: 2e-9 m without turbulence, 0.13 m
#: with it). The runner builds a fresh model per run, so runs are reproducible; a reused instance is not.
_RESET_NOT_FULL = pytest.mark.xfail(strict=True, reason="JsbsimFleetModel.reset carries state over (see above)")


@pytest.mark.parametrize("turbulent", [False, True], ids=["calm", "turbulent"])
def test_reset_again_repeats_the_run(spec: ModelSpec, turbulent: bool, request: pytest.FixtureRequest) -> None:
    """Gymnasium's check: reset with the same seed on the same instance repeats the run exactly."""
    if spec.name == "jsbsim":
        request.applymarker(_RESET_NOT_FULL)
    model = spec.build(turbulent)
    try:
        a, b = _fly(model, 11, 30), _fly(model, 11, 30)
    finally:
        model.close()
    np.testing.assert_array_equal(a, b)


def test_another_seed_differs_exactly_when_the_model_is_random(spec: ModelSpec) -> None:
    m1, m2 = spec.build(True), spec.build(True)
    try:
        a, b = _fly(m1, 11, 30), _fly(m2, 12, 30)
    finally:
        m1.close()
        m2.close()
    diff = float(np.abs(a - b).max())
    if spec.random_when_turbulent:
        assert diff > 0.01, f"{spec.name} with turbulence: seeds 11 and 12 give the same run (max diff {diff:g})"
    else:
        assert diff == 0.0, f"{spec.name} is deterministic, yet seeds 11 and 12 differ by {diff:g}"


@pytest.mark.jsbsim
def test_jsbsim_without_turbulence_ignores_the_seed() -> None:
    """The seed only drives the turbulence: without it, seeds give identical 6-DOF runs."""
    m1, m2 = _jsbsim(False), _jsbsim(False)
    try:
        a, b = _fly(m1, 11, 20), _fly(m2, 12, 20)
    finally:
        m1.close()
        m2.close()
    np.testing.assert_array_equal(a, b)
