"""JSBSim fleet model (sim/jsbsim_model.py): loading, trim, frames, faults, determinism. Fast cases only."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.frames import GeoOrigin
from sim.models.jsbsim import (
    JsbsimFleetModel,
    ModelLoadError,
    TrimError,
    available_aircraft,
    trim_sweep,
)
from sim.models.jsbsim import props as jp
from sim.scenario.schema import JsbsimSection
from sim.state import PSI, THETA, Outcome, V, VehicleFault

pytestmark = pytest.mark.jsbsim

G = 9.8
ORIGIN = GeoOrigin(lat_deg=45.0, lon_deg=7.0, alt_m=200.0)
AP_HZ = JsbsimSection().autopilot_hz


def _x0(n: int, v: float = 40.0, y: float = 300.0) -> np.ndarray:
    x = np.zeros((n, 6))
    x[:, 0] = -40.0 * np.arange(n)
    x[:, 2] = 30.0 * np.arange(n)
    x[:, 1] = y
    x[:, V] = v
    return x


def _level(n: int) -> np.ndarray:
    return np.tile([0.0, G, 0.0], (n, 1))


def _model(n: int = 2, **kw) -> JsbsimFleetModel:
    """The fleet at the autopilot rate every scenario flies (jsbsim.autopilot_hz default) unless kw says."""
    return JsbsimFleetModel(n, origin=ORIGIN, **{"autopilot_hz": AP_HZ, **kw})


def test_both_aircraft_are_available() -> None:
    assert {"formflight_uav", "c172p"} <= set(available_aircraft())


def test_unknown_aircraft_lists_the_available_ones() -> None:
    with pytest.raises(ModelLoadError, match="unknown aircraft 'b52'.*available: .*c172p.*formflight_uav"):
        _model(aircraft="b52")


def test_user_aircraft_directory_is_searched(tmp_path) -> None:
    (tmp_path / "myplane").mkdir()
    (tmp_path / "myplane" / "autopilot.toml").write_text("")
    # autopilot config without a JSBSim XML anywhere: not available, and the error says which part is missing
    assert "myplane" not in available_aircraft([tmp_path])
    with pytest.raises(ModelLoadError, match="no JSBSim model"):
        _model(aircraft="myplane", aircraft_dirs=[tmp_path])


def test_guidance_step_must_be_a_multiple_of_the_physics_step() -> None:
    m = _model(1)
    m.reset(_x0(1), _level(1), rng=np.random.default_rng(0))
    with pytest.raises(ValueError, match=r"dt_s=0.105 .*1/physics_hz = 1/120"):
        m.step(_level(1), 0.105)


def test_autopilot_rate_must_divide_the_physics_rate() -> None:
    with pytest.raises(ValueError, match="autopilot_hz=50.*physics_hz=120"):
        _model(1, autopilot_hz=50.0)


@pytest.mark.parametrize("v", [30.0, 40.0, 45.0])
def test_formflight_uav_trims_across_the_mission_speeds(v: float) -> None:
    m = _model(1)
    x = m.reset(_x0(1, v), _level(1), rng=np.random.default_rng(0))
    assert -2.0 < math.degrees(m.trim_alpha_rad[0]) < 4.0
    assert 0.05 < m.trim_controls["throttle"][0] < 0.5
    assert abs(m.trim_controls["pitch_trim"][0] + m.trim_controls["elevator"][0]) < 0.4
    assert x[0, V] == pytest.approx(v, abs=0.05)


def test_trim_failure_names_speed_altitude_and_cause() -> None:
    m = _model(2)
    x0 = _x0(2)
    x0[1, V] = 80.0
    with pytest.raises(TrimError, match=r"UAV 1 .*80\.0 m/s, altitude 500 m MSL.*too fast"):
        m.reset(x0, _level(2), rng=np.random.default_rng(0))


def test_trim_sweep_reports_failures_as_rows() -> None:
    rows = trim_sweep("formflight_uav", [40.0, 80.0])
    assert rows[0].ok and not rows[1].ok
    assert rows[0].throttle == pytest.approx(0.239, abs=0.01)


def test_reset_places_every_aircraft_at_its_paper_state() -> None:
    x0 = _x0(3)
    x0[:, PSI] = [0.0, 0.7, -2.5]  # heading positive left
    x0[:, THETA] = [0.0, 0.03, -0.02]
    m = _model(3)
    x = m.reset(x0, _level(3), rng=np.random.default_rng(0))
    np.testing.assert_allclose(x[:, :3], x0[:, :3], atol=0.3)
    np.testing.assert_allclose(x[:, V], x0[:, V], atol=0.05)
    np.testing.assert_allclose(x[:, THETA], x0[:, THETA], atol=2e-3)
    np.testing.assert_allclose(x[:, PSI], x0[:, PSI], atol=2e-3)


def test_steady_wind_keeps_the_ground_track() -> None:
    x0 = _x0(1)
    m = _model(1, wind_ned_mps=(3.0, -4.0, 0.0))
    x = m.reset(x0, _level(1), rng=np.random.default_rng(0))
    np.testing.assert_allclose(x[0, [V, THETA, PSI]], x0[0, [V, THETA, PSI]], atol=0.05)
    for _ in range(20):
        x = m.step(_level(1), 0.1)
    # straight and level over ground: heading (course) and climb unchanged, north-going track, no sideslip
    assert abs(x[0, PSI]) < 0.02 and abs(x[0, 2]) < 1.5 and abs(x[0, 1] - 300.0) < 2.0
    tel = m.telemetry()
    assert tel is not None and abs(tel.beta_rad[0]) < math.radians(1.0)


def test_moving_state_matches_the_kinematics() -> None:
    """Paper-frame position advances as dx/dt = V cos(theta) cos(psi), dz/dt = -V cos(theta) sin(psi)."""
    x0 = _x0(1)
    x0[0, PSI] = 0.6
    m = _model(1)
    x = m.reset(x0, _level(1), rng=np.random.default_rng(0))
    x1 = m.step(_level(1), 1.0)
    np.testing.assert_allclose(x1[0, 0] - x[0, 0], 40.0 * math.cos(0.6), atol=0.2)
    np.testing.assert_allclose(x1[0, 2] - x[0, 2], -40.0 * math.sin(0.6), atol=0.2)


def test_trimmed_level_flight_holds_altitude_and_speed() -> None:
    m = _model(2)
    x = m.reset(_x0(2), _level(2), rng=np.random.default_rng(0))
    for _ in range(100):
        x = m.step(_level(2), 0.1)
    assert np.all(np.abs(x[:, 1] - 300.0) < 2.0)
    assert np.all(np.abs(x[:, V] - 40.0) < 0.3)
    tel = m.telemetry()
    assert tel is not None and tel.accel_achieved_mps2.shape == (2, 3)
    np.testing.assert_allclose(tel.accel_achieved_mps2, _level(2), atol=0.1)


def _turbulent_run(seed: int) -> np.ndarray:
    m = _model(2, turbulence="milspec", turbulence_severity=3, turbulence_wind_20ft_mps=7.5)
    m.reset(_x0(2), _level(2), rng=np.random.default_rng(seed))
    out = [m.step(_level(2), 0.1) for _ in range(30)]
    return np.array(out)


def test_same_seed_gives_identical_runs_and_another_seed_differs() -> None:
    a, b, c = _turbulent_run(5), _turbulent_run(5), _turbulent_run(6)
    np.testing.assert_array_equal(a, b)
    assert np.abs(a - c).max() > 0.05


def test_ground_contact_is_a_fault() -> None:
    m = _model(1)
    m.reset(_x0(1, y=8.0), _level(1), rng=np.random.default_rng(0))
    x = None
    with pytest.raises(VehicleFault) as info:
        for _ in range(50):
            x = m.step(np.array([[0.0, 0.4 * G, 0.0]]), 0.1)
    assert info.value.outcome is Outcome.GROUND_CONTACT and info.value.uav == 0
    # when and where, after the last state the step returned: the recorded minimum stays above the limit
    assert x is not None
    t_s = m._tick / m.physics_hz
    assert f"UAV 0 touched the ground at t={t_s:.2f} s, x=" in str(info.value) and x[0, 1] > 0.3


@pytest.mark.parametrize(("autopilot_hz", "dt_s"), [(40.0, 0.1), (30.0, 0.05)])
def test_stall_is_a_fault(autopilot_hz: float, dt_s: float) -> None:
    """Also at 30 Hz under 20 Hz guidance, where every other step ends with a partial property read."""
    m = _model(2, autopilot_hz=autopilot_hz)
    m.reset(_x0(2), _level(2), rng=np.random.default_rng(0))
    u = _level(2)
    u[1] = [-8.0, 2.5 * G, 0.0]  # idle power and a sustained pull: the follower bleeds speed until it stalls
    with pytest.raises(VehicleFault, match="UAV 1 stalled") as info:
        for _ in range(round(30.0 / dt_s)):
            m.step(u, dt_s)
    assert info.value.outcome is Outcome.STALL and info.value.uav == 1


def test_non_finite_state_is_a_fault() -> None:
    m = _model(2)
    m.reset(_x0(2), _level(2), rng=np.random.default_rng(0))
    f = m._fast.copy()
    f[:, 1] = np.nan
    with pytest.raises(VehicleFault) as info:
        m._check(f)
    assert info.value.outcome is Outcome.DIVERGED and info.value.uav == 1


def test_bad_commands_and_unset_model_are_rejected() -> None:
    m = _model(1)
    with pytest.raises(RuntimeError, match="before reset"):
        m.step(_level(1), 0.1)
    m.reset(_x0(1), _level(1), rng=np.random.default_rng(0))
    with pytest.raises(ValueError, match="u_cmd shape"):
        m.step(np.full((1, 3), np.nan), 0.1)
    with pytest.raises(ValueError, match="u_cmd shape"):
        m.step(np.array([[0.0, 9.8, -np.inf]]), 0.1)
    with pytest.raises(ValueError, match=r"u_cmd shape \(2, 3\) must be \(1, 3\)"):
        m.step(np.zeros((2, 3)), 0.1)
    with pytest.raises(ValueError, match="turbulence='gusty'"):
        _model(1, turbulence="gusty")


def test_inlined_frame_maps_agree_with_sim_frames() -> None:
    """The hot-loop position map and trajectory projection equal frames.ned_from_geodetic / trajectory_rotation."""
    from guidance.frames import trajectory_rotation
    from sim.frames import ned_from_geodetic, paper_from_ned

    m = _model(3)
    x0 = _x0(3)
    x0[:, PSI] = [0.3, -1.2, 2.9]
    x0[:, THETA] = [0.05, -0.04, 0.0]
    x = m.reset(x0, _level(3), rng=np.random.default_rng(0))
    s = np.array([[g() * f for g, (_, f) in zip(getters, jp.SLOW_READS, strict=True)] for getters in m._get_slow])
    ref = paper_from_ned(ned_from_geodetic(s[:, 0], s[:, 1], s[:, 2], ORIGIN))
    np.testing.assert_allclose(x[:, :3], ref, atol=1e-6)
    # achieved specific force after a manoeuvring step: the mean NED acceleration minus gravity, rotated by
    # trajectory_rotation at the mid-step angles (the hot loop writes the rotation out)
    u = _level(3)
    u[:, 2] = [3.0, -4.0, 2.0]
    u[:, 1] += [2.0, -1.5, 0.0]
    for _ in range(3):
        x = m.step(u, 0.1)

    def v_ned() -> np.ndarray:
        return np.array([[fdm[name] * f for name, f in (jp.V_NORTH, jp.V_EAST, jp.V_DOWN)] for fdm in m._fdms])

    v0 = v_ned()
    x1 = m.step(u, 0.1)
    a_ned = (v_ned() - v0) / 0.1
    th = 0.5 * (x[:, THETA] + x1[:, THETA])
    ps = x[:, PSI] + 0.5 * ((x1[:, PSI] - x[:, PSI] + np.pi) % (2 * np.pi) - np.pi)
    f_paper = paper_from_ned(a_ned) + np.array([0.0, G, 0.0])
    want = np.einsum("nij,nj->ni", trajectory_rotation(th, ps), f_paper)
    tel = m.telemetry()
    assert tel is not None and np.abs(want[:, 2]).min() > 0.5  # the turns show in a_z
    np.testing.assert_allclose(tel.accel_achieved_mps2, want, atol=1e-9)
    # the state's position equals the affine map of the geodetic position, also after stepping
    s = np.array([[g() * f for g, (_, f) in zip(getters, jp.SLOW_READS, strict=True)] for getters in m._get_slow])
    np.testing.assert_allclose(x1[:, :3], paper_from_ned(ned_from_geodetic(s[:, 0], s[:, 1], s[:, 2], ORIGIN)),
                               atol=1e-6)


def test_telemetry_reports_the_commands_written_and_the_state_read() -> None:
    """Telemetry after a step: the controls last written to JSBSim and the attitude/air data just read."""
    m = _model(2)
    m.reset(_x0(2), _level(2), rng=np.random.default_rng(0))
    u = _level(2)
    u[1, 2] = 3.0
    for _ in range(5):
        m.step(u, 0.1)
    tel = m.telemetry()
    assert tel is not None
    for k, name in enumerate(("elevator_norm", "aileron_norm", "rudder_norm", "throttle_norm", "speedbrake_norm")):
        written = [m._fdms[i][jp.CONTROL_PROPS[k]] for i in range(2)]
        np.testing.assert_allclose(getattr(tel, name), written, rtol=0, atol=1e-12)
    np.testing.assert_allclose(tel.phi_rad, [m._fdms[i][jp.PHI[0]] for i in range(2)], atol=1e-12)
    np.testing.assert_allclose(tel.alpha_rad, [m._fdms[i][jp.ALPHA[0]] for i in range(2)], atol=1e-12)
    assert tel.phi_rad[1] > 0.1 > abs(tel.phi_rad[0])  # the follower banks right, the leader stays level


def test_autopilot_rate_is_kept_across_guidance_steps(monkeypatch) -> None:
    """A 30 Hz autopilot (every 4 physics steps) under a 40 Hz guidance step (3 physics steps) runs 30 times/s."""
    m = _model(1, autopilot_hz=30.0, autopilot="python")  # counts the Python loop's calls
    m.reset(_x0(1), _level(1), rng=np.random.default_rng(0))
    calls, outer = [], []
    step, step_outer = m.autopilot.inner_rows, m.autopilot.outer_rows
    monkeypatch.setattr(m.autopilot, "inner_rows", lambda f, dt: calls.append(dt) or step(f, dt))
    monkeypatch.setattr(m.autopilot, "outer_rows", lambda u, f, dt: outer.append(dt) or step_outer(u, f, dt))
    for _ in range(40):  # 1 s
        m.step(_level(1), 0.025)
    assert len(calls) == 30 and all(dt == pytest.approx(1 / 30) for dt in calls)
    assert len(outer) == 30 and m.outer_hz == 30.0  # the outer loops at the inner rate when that is <= 30 Hz


def test_an_aircraft_that_declares_output_files_writes_none_into_the_working_directory(tmp_path, monkeypatch) -> None:
    # c172x's XML declares <output name="JSBout172B.csv">: JSBSim would create it in the current directory
    from sim.models.jsbsim.loading import find_xml_dir, load_fdm

    monkeypatch.chdir(tmp_path)
    fdm = load_fdm("c172x", find_xml_dir("c172x", None), 120.0)
    fdm.run_ic()
    for _ in range(10):
        fdm.run()
    assert list(tmp_path.iterdir()) == []


def test_the_compiled_readout_gives_the_python_readouts_bits() -> None:
    """With the system autopilot the end-of-step readout is compiled (rk.readout): the same state, telemetry and
    next-step start values as fleet._read_end, the Python reference, on manoeuvring aircraft."""
    m = _model(3)
    m.reset(_x0(3), _level(3), rng=np.random.default_rng(0))
    u = _level(3)
    u[1, 2], u[2, 1] = 4.0, 1.3 * G
    for _ in range(10):
        m.step(u, 0.05)
    v0 = [tuple(r) for r in m._v0_a.tolist()]
    att = [tuple(r) for r in m._att_a.tolist()]
    for _ in range(6):  # the next step's ticks, then both readouts of the same FDM states
        raw = m._step_system(u.tolist(), 1, m._tick)
        m._tick += 1
    m._ctrl_rows = [tuple(g() for g in gc) for gc in m._get_ctrl]  # what the Python readout appends
    x_py, t_py = m._read_end(v0, att, 20.0)
    x_c, t_c = m._readout(raw, 20.0)
    assert np.array_equal(x_c, x_py) and np.array_equal(t_c, t_py)
    assert np.array_equal(m._att_a, np.array(m._att)) and m._hagl_a.tolist() == m._h_agl_m
    assert np.array_equal(m._v0_a, [[r[11], r[12], r[13]] for r in m._rows])
    assert abs(t_c[1, 2]) > 1.0 and t_c[1, 3] > 0.05  # the turning aircraft banks and pulls sideways: not trivial
    m.close()


def test_telemetry_after_reset_is_the_trimmed_start() -> None:
    """Sample 0 of a 6-DOF run's telemetry (before any step): the trimmed controls, the attitude read at reset and
    the steady-flight specific force (g sin(theta), g cos(theta), 0); no NaN rows in timeseries.csv/.npz."""
    m = _model(2)
    x = m.reset(_x0(2), _level(2), rng=np.random.default_rng(0))
    tel = m.telemetry()
    assert tel is not None and tel.elevator_norm is not None and tel.accel_achieved_mps2 is not None
    assert np.array_equal(tel.elevator_norm, m.trim_controls["elevator"])
    assert np.array_equal(tel.throttle_norm, m.trim_controls["throttle"])
    assert np.array_equal(tel.alpha_rad, m.trim_alpha_rad)
    np.testing.assert_allclose(tel.accel_achieved_mps2[:, 1], G * np.cos(x[:, THETA]))
    assert all(np.isfinite(getattr(tel, f)).all() for f in tel.__slots__)
    m.close()
