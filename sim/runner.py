"""The scenario runner: wires reference, leader tracking, formation controller, saturation, vehicle model and sinks.

``run_scenario(scenario) -> RunOutput`` is the only entry point; it never draws figures or writes files.
"""

from __future__ import annotations

import gc
import importlib.util
import math
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from guidance.frames import trajectory_rotation
from guidance.leader import (
    LeaderTrackingParams,
    leader_command_floats,
    reference_feedforward,
    sample_reference,
)
from guidance.performance import Funnel
from guidance.ppfc import DsfcController, DsfcParams, FormationController, PpfcController, PpfcParams
from guidance.relative import LeaderInfo, relative_state
from guidance.saturation import saturate, saturate_one
from planner.terrain import TerrainMap
from sim.checks import early_stop, exact_outcome
from sim.info import InfoLayer, build_info, random_keys
from sim.info.navigation import FixDraws
from sim.metrics import Proximity, summarize
from sim.mission import Mission, build_mission, commands_not_flown
from sim.models.base import SetpointSink, VehicleModel
from sim.models.point_mass import PointMassModel
from sim.results import CommandEvent, LinkRecord, PlanSummary, Requirements, RunSummary, SimResult
from sim.scenario import Scenario, ScenarioError, with_overrides
from sim.state import PSI, THETA, FloatArray, Outcome, SetpointFrame, Telemetry, V, VehicleFault


@dataclass(frozen=True, slots=True)
class RunOutput:
    """A finished run: arrays, the typed summary (summary.json), the scenario it ran, and the mission."""

    result: SimResult
    summary: RunSummary
    scenario: Scenario
    mission: Mission


def build_model(scn: Scenario) -> VehicleModel:
    """The vehicle model named by ``scenario.model``."""
    n = scn.n_followers + 1
    if scn.scenario.model == "point-mass":
        return PointMassModel(n, scn.g_mps2)
    from sim.models.jsbsim import JsbsimFleetModel  # 6-DOF fleet; the only module importing jsbsim

    j = scn.jsbsim
    return JsbsimFleetModel(
        n,
        aircraft=j.aircraft,
        physics_hz=j.physics_hz,
        origin=scn.geo_origin(),
        wind_ned_mps=j.wind_ned_mps,
        turbulence=j.turbulence,
        turbulence_severity=j.turbulence_severity,
        turbulence_wind_20ft_mps=j.turbulence_wind_20ft_mps,
        g_mps2=scn.g_mps2,
        aircraft_dirs=[Path(d) for d in j.aircraft_dirs] or None,
        autopilot_hz=j.autopilot_hz,
        outer_hz=j.outer_hz,
        autopilot=j.autopilot,
        terrain_height_m=ground_height_fn(scn),  # JSBSim's ground under each aircraft (ground contact, AGL)
    )


def ground_height_fn(scn: Scenario) -> Callable[[FloatArray, FloatArray], FloatArray]:
    """The terrain height query a 6-DOF fleet calls every guidance step for the ground under its aircraft:
    compiled on the compiled path (numpy's per-call overhead was ~8 % of a guidance step), TerrainMap.height_m on
    the numpy reference path.
    """
    terrain = scn.terrain_map()
    if not use_kernel(scn):
        return terrain.height_m
    from planner.terrain_kernel import CompiledHeight

    return CompiledHeight(terrain)


def initial_state(scn: Scenario, rng: np.random.Generator) -> FloatArray:
    """Leader at its initial state; followers at their start offsets (leader frame) with the leader's velocity."""
    lead = scn.leader
    th, ps = math.radians(lead.theta_deg), math.radians(lead.psi_deg)
    n = scn.n_followers + 1
    x0 = np.zeros((n, 6))
    p_l = np.asarray(lead.position_m, dtype=float)
    c_l = trajectory_rotation(th, ps)
    offsets = np.asarray(scn.initial_offsets_m(), dtype=float)
    if scn.followers.initial_sigma_m > 0:
        offsets = offsets + rng.normal(0.0, scn.followers.initial_sigma_m, offsets.shape)
    x0[0, :3] = p_l
    x0[1:, :3] = p_l + offsets @ c_l
    x0[:, V], x0[:, THETA], x0[:, PSI] = lead.speed_mps, th, ps
    return x0


def random_sources(scn: Scenario) -> tuple[str, ...]:
    """The scenario keys that make a run depend on its seed (empty: every seed flies the same run).

    The seed feeds the initial perturbation of the followers, on the 6-DOF model JSBSim's turbulence, and the
    datalink's packets and the navigation noise (children of the seed, :func:`sim.info.layer.info_generators`).
    """
    out = []
    if scn.followers.initial_sigma_m > 0:
        out.append("followers.initial_sigma_m")
    if scn.scenario.model == "jsbsim" and scn.jsbsim.turbulence != "none":
        out.append("jsbsim.turbulence")
    return (*out, *random_keys(scn))


def requirements_for(scn: Scenario) -> Requirements:
    """The verdict's requirements of a scenario: its [requirements], the envelope tolerance for PPFC only."""
    req = scn.requirements
    tol = (
        req.envelope_tolerance_for(scn.scenario.model, scn.formations.formed_tolerance_m)
        if scn.controller.type == "ppfc" else None
    )
    return Requirements(tol, req.formed_by_deadline, req.safety_distance_kept)


def use_kernel(scn: Scenario) -> bool:
    """True when the run's guidance takes the compiled path (``scenario.kernel``; "auto": when numba imports)."""
    kernel = scn.scenario.kernel
    if kernel != "auto":
        return kernel == "numba"
    return importlib.util.find_spec("numba") is not None  # a dependency; a broken install falls back to numpy


def controller_params(scn: Scenario) -> PpfcParams | DsfcParams:
    """The gains of the controller ``controller.type`` names."""
    c = scn.controller
    return c.ppfc.params() if c.type == "ppfc" else c.dsfc.params()


def make_controller(scn: Scenario) -> FormationController:
    """PPFC or DSFC as ``controller.type`` says."""
    p = controller_params(scn)
    return PpfcController(p) if isinstance(p, PpfcParams) else DsfcController(p)


def run_info(
    scn: Scenario, n_steps: int, terrain: TerrainMap, point_mass: bool, checked_plan: bool = True
) -> InfoLayer | None:
    """The run's information layer (None: the ideal one), built as the run needs it: on the compiled point-mass
    path the delivery plan compiled and a range / line-of-sight link for the fused loop (on the packed terrain).
    """
    compiled = use_kernel(scn)
    packed = None
    dl = scn.datalink
    if compiled and point_mass and dl is not None and (dl.range_m is not None or dl.line_of_sight):
        from planner.terrain_kernel import pack_terrain  # the live link's (a planned link needs no terrain)

        packed = pack_terrain(terrain).arrays()
    return build_info(scn, n_steps, terrain.height_m, packed, compiled=compiled, checked_plan=checked_plan)


def run_scenario(
    scn: Scenario,
    *,
    controller: str | None = None,
    model: str | None = None,
    seed: int | None = None,
    sinks: Sequence[SetpointSink] = (),
    progress: bool = False,
    mission: Mission | None = None,
    wall_timeout_s: float | None = None,
) -> RunOutput:
    """Fly a scenario and return its arrays and summary.

    ``controller``, ``model`` and ``seed`` override the file's values (re-validated). Physical failures end the
    run early with an :class:`~sim.state.Outcome`; they are not raised. A run still flying after
    ``wall_timeout_s`` seconds of wall time raises :class:`sim.checks.WallTimeout` (checked once per simulated
    second, so it costs nothing).
    """
    scn = with_overrides(
        scn, **{"controller.type": controller, "scenario.model": model, "scenario.seed": seed}
    ) if (controller or model or seed is not None) else scn
    rng = np.random.default_rng(scn.scenario.seed)
    mission = mission or build_mission(scn)
    vehicle = build_model(scn)
    try:
        with gc_paused():
            try:
                return _fly(scn, mission, vehicle, rng, sinks, progress, wall_timeout_s)
            except _LinkCut as cut:  # a planned range / line-of-sight link would cut a packet: fly it stepped
                vehicle.close()
                vehicle = build_model(scn)
                return _fly(scn, mission, vehicle, np.random.default_rng(scn.scenario.seed), sinks, progress,
                            wall_timeout_s, checked_plan=False, wall_before_s=cut.wall_s)
    finally:
        vehicle.close()
        for s in sinks:
            s.close()


_GC_LOCK = threading.Lock()
_gc_users = 0
_gc_was_on = False


@contextmanager
def gc_paused() -> Iterator[None]:
    """Python's cyclic garbage collector off while runs fly (on again after the last one, if it was on).

    A run makes no reference cycles worth collecting, but its arrays trigger young-generation passes: in a 7 ms
    point-mass flight they cost up to 0.5-5 ms at random, the largest noise in its timing (refcounting still frees
    everything at once). Counted, so that runs flown in parallel threads (Dask workers) nest.
    """
    global _gc_users, _gc_was_on
    with _GC_LOCK:
        if _gc_users == 0:
            _gc_was_on = gc.isenabled()
            gc.disable()
        _gc_users += 1
    try:
        yield
    finally:
        with _GC_LOCK:
            _gc_users -= 1
            if _gc_users == 0 and _gc_was_on:
                gc.enable()


class _LinkCut(Exception):
    """A range / line-of-sight link flown on its plan would cut a packet at step ``k``: the run is flown again on the
    stepped link (sim.info.live.LinkCheck); ``wall_s`` the wall time the first attempt took (counted in the run's).
    """

    def __init__(self, k: int, wall_s: float) -> None:
        super().__init__(f"the planned link would cut a packet at step {k}")
        self.k, self.wall_s = k, wall_s


def _fly(
    scn: Scenario,
    mission: Mission,
    vehicle: VehicleModel,
    rng: np.random.Generator,
    sinks: Sequence[SetpointSink],
    progress: bool,
    wall_timeout_s: float | None = None,
    *,
    checked_plan: bool = True,
    wall_before_s: float = 0.0,
) -> RunOutput:
    g = scn.g_mps2
    dt = scn.scenario.dt_s
    n_steps = int(round(mission.duration_s / dt)) + 1
    limits = scn.overload_limits()
    track = LeaderTrackingParams(scn.leader.tracking_kp_per_s2, scn.leader.tracking_kd_per_s)
    ctrl = make_controller(scn)
    funnel_params = scn.controller.ppfc.funnel_params()
    tables = {k: np.asarray(v.offsets_m, dtype=float) for k, v in scn.formations.tables().items()}
    names = tuple(tables)
    n = scn.n_followers + 1
    nf = n - 1

    x0 = initial_state(scn, rng)
    u0 = np.zeros((n, 3))
    u0[:, 0] = g * np.sin(x0[:, THETA])
    u0[:, 1] = g * np.cos(x0[:, THETA])
    x = vehicle.reset(x0, u0, rng=rng)
    tel0 = vehicle.telemetry()  # the start's (sample 0), for models that report telemetry

    rec_x = np.empty((n_steps, n, 6))
    rec_u = np.empty((n_steps, n, 3))
    rec_raw = np.empty((n_steps, n, 3))
    rec_pd = np.empty((n_steps, n, 3))
    rec_vd = np.empty((n_steps, n, 3))
    rec_e = np.empty((n_steps, nf, 3))
    rec_lo = np.empty((n_steps, nf, 3))
    rec_up = np.empty((n_steps, nf, 3))
    rec_f = np.zeros(n_steps, dtype=np.int16)
    rec_w = np.zeros((n_steps, 2))  # leader theta_dot, psi_dot [rad/s] as broadcast

    commands = list(mission.commands)
    next_cmd = 0
    slots = np.asarray(scn.initial_offsets_m(), dtype=float)
    f_idx = names.index(scn.followers.initial) if scn.followers.initial in names else -1
    ref_funnel: Funnel | None = None
    funnels: list[tuple[int, Funnel]] = []  # (first step, envelope prescribed at that command)
    tels: list[Telemetry] = []
    events: list[CommandEvent] = []
    outcome, detail, fault_uav = Outcome.COMPLETED, "", None
    fault_after = False  # the loop's event came after the last recorded state (a vehicle fault in a step)
    # early-stop checks only; the exact terrain/collision pass runs on every step after the loop
    check_every = max(1, int(round(1.0 / dt)))
    terrain = scn.terrain_map()
    compiled = use_kernel(scn)
    point_mass = isinstance(vehicle, PointMassModel)
    # a range / line-of-sight link on its checked plan only when no sink streams the run live (no second attempt)
    info = run_info(scn, n_steps, terrain, point_mass, checked_plan and not sinks)
    coll = scn.formations.collision_distance_m
    v0 = scn.leader.speed_mps
    e_zero = np.zeros((nf, 3))

    ref_p, ref_v, ref_a = sample_reference(mission.reference, np.arange(n_steps, dtype=np.float64) * dt)
    ff_arr = reference_feedforward(ref_p, ref_v, ref_a, track, g)
    ff = ff_arr.tolist()
    u_all = np.empty((n, 3))
    bar = _progress_bar(n_steps, scn.name) if progress else None
    wall0 = time.perf_counter()
    k_end = n_steps
    n_resets = 0
    if compiled:
        from sim.fast_link import V_CUT
        from sim.fast_loop import KernelGuidance, command_steps
        from sim.info.live import idle_link_args, idle_link_check

        def fix_arrays(f: FixDraws) -> tuple[np.ndarray, ...]:
            return f.steps, f.t_s, f.step_bias, f.z

        cmd_at, cmd_k = command_steps([(c.t_s, names.index(c.formation)) for c in commands], n_steps, dt)
        if not cmd_k or cmd_k[0] != 0:
            raise ScenarioError("schedule: no formation command at t = 0; add [[schedule]] t_s = 0.0")
        kg = KernelGuidance(
            controller_params(scn), limits, track, dt, g, tables=np.stack([tables[name] for name in names]),
            cmd_at=cmd_at, ff=ff_arr, slots0=slots, f_idx0=f_idx,
        )
        rec_g = (rec_u, rec_raw, rec_e, rec_f, rec_w)
        # whole stretches of steps in one compiled call: all but the incremental link stepped in Python (a range /
        # line-of-sight link on the 6-DOF model) and topology "all" (the followers' broadcasts, with the estimates)
        planned = info is not None and info.link is None and info.neighbours is None
        fused = point_mass and (info is None or planned)
        nav = None if info is None else info.nav
        plan_rows: tuple[np.ndarray, ...] = ()
        live = info is not None and info.live is not None
        link_args = info.live.kernel_args() if info is not None and info.live is not None else idle_link_args(nf)
        check = None if info is None else info.check
        check_args = idle_link_check(nf) if check is None else check.kernel_args()
        if check is not None:  # the idle link's buffers, the terrain the check reads
            link_args = (*link_args[:2], *check.terrain)
        if info is not None and planned:
            same = info.rec_same if info.plan is None else info.plan.same_held[:, 0]
            plan_rows = (info.messages, info.held_step, info.rec_age, info.rec_straight, info.rec_fb,
                         np.ascontiguousarray(same), info.rec_err)
        # the once-per-second checks screened in one compiled call (the numpy checks run when one may trip)
        from sim.fast_checks import CompiledScreen

        screen = CompiledScreen(terrain, v0, coll)
        screen(np.array(x, dtype=float), e_zero)  # load it from numba's cache before the clock starts
        xb = np.array(x, dtype=float)  # the compiled point-mass state (advanced in place)
        dr = info is not None and info.buffer.extrapolation == "dead_reckoning"
        # load the compiled loop (from numba's cache) before the clock starts: an empty stretch of steps
        fix0 = None
        if fused and info is None:
            kg.chunk(0, 0, False, xb, (rec_x, *rec_g))
        elif fused and info is not None:
            if nav is not None:
                nc = nav.config
                kg.start_navigation(nc.position_sigma_m, nc.velocity_sigma_mps, nc.bias_sigma_m, nc.bias_tau_s,
                                    nav.bias_m)
            fix0 = None if nav is None else fix_arrays(nav.draw_fixes(0, 0, dt))
            kg.link_chunk(0, 0, False, xb, plan_rows, dr, info.hold_heading_altitude, fix0, (rec_x, *rec_g), live,
                          link_args, info.rec_rx, check_args)
        wall0 = time.perf_counter() - wall_before_s
        k, pre, ci = 0, False, 0
        fix_end, fixes, stretch = 0, fix0, 1 if sinks else check_every  # stretches end at k1 = 1 + m stretch
        while True:
            if fused:
                k1 = k + 1 if sinks else min(-(-k // check_every) * check_every, n_steps - 1) + 1
                if info is None:
                    kg.chunk(k, k1, pre, xb, (rec_x, *rec_g))
                else:
                    if nav is not None and k >= fix_end:  # fixes drawn for whole stretches ahead, taken in the loop
                        fix_end = min(n_steps, k1 + nav.draw_block_steps(stretch) - stretch)
                        fixes = fix_arrays(nav.draw_fixes(k, fix_end, dt))
                    kg.fly_link(k, k1, pre, fixes)  # on the arguments bound by the warm-up's link_chunk
                    if check is not None and check.vint[V_CUT] >= 0:  # check.cut_step, without its import per call
                        raise _LinkCut(int(check.vint[V_CUT]), time.perf_counter() - wall0)
                    info.mark_run(k1)
                x = xb
            else:
                k1 = k + 1
                t = k * dt
                rec_x[k] = x
                if info is None:
                    kg.step(k, x, rec_g)
                else:
                    x_est = info.estimate(t, x)
                    msg_k = kg.leader(k, x_est, rec_u, rec_raw, rec_w)
                    rows = info.leader_rows(k, t, msg_k.tolist(), x, x_est)
                    on_fallback = rows.on_fallback
                    views = kg.views(info.messages, rows.held_step, rows.age_s, rows.straight, rows.same, dr)
                    kg.formation(k, views, x_est[1:], rec_raw[k, 1:], rec_e[k])
                    xt = x[0].tolist()  # the envelope and formation metrics stay on the true states
                    x1_true = (x[1:, :3] - x[0, :3]) @ trajectory_rotation(xt[THETA], xt[PSI]).T
                    info.rec_err[k] = kg.x1_m - x1_true
                    rec_e[k] = x1_true - kg.slots
                    if info.hold_heading_altitude:
                        rec_raw[k, 1:] = info.fallback_commands(x_est[1:], on_fallback, rec_raw[k, 1:], g)
                    kg.saturate(rec_raw[k, 1:], rec_u[k, 1:])
                    rec_f[k] = kg.formation_index
                if k == 0:
                    # the first step loaded the per-step kernels from numba's cache (about 1 s): the clock starts
                    # after it, as it does after the fused loop's warm-up (wall_time_s measures the flight)
                    wall0 = time.perf_counter()
            kl = k1 - 1
            while ci < len(cmd_k) and cmd_k[ci] <= kl:  # commands after the run's end never fire
                kc, cmd = cmd_k[ci], commands[ci]
                # the envelope prescribed at the command, on the true error (the last command of a step wins)
                e_c = rec_e[kc] + (kg.tables[cmd_at[kc]] - tables[cmd.formation])
                funnels.append((kc, Funnel.start(e_c, kc * dt, funnel_params)))
                events.append(CommandEvent(round(kc * dt, 9), cmd.formation, cmd.deadline_s))
                ci += 1
            if sinks:
                slots_now = kg.tables[rec_f[kl]] if rec_f[kl] >= 0 else slots
                desired_setpoints(rec_pd[kl : kl + 1], rec_vd[kl : kl + 1], rec_x[kl : kl + 1], rec_w[kl : kl + 1],
                                  ref_p[kl : kl + 1], ref_v[kl : kl + 1], slots_now[None])
                frame = SetpointFrame(kl * dt, rec_x[kl], rec_u[kl], rec_pd[kl], rec_vd[kl])
                for s in sinks:
                    s.send(frame)
            if bar is not None:
                bar.update(k1 - k)
            if kl % check_every == 0:
                stop = early_stop(kl * dt, rec_x[kl], rec_e[kl] if nf else e_zero, v0, terrain, coll,
                                   wall0, wall_timeout_s, screen)
                if stop is not None:
                    (outcome, detail, fault_uav), k_end = stop, kl + 1
                    break
            if kl == n_steps - 1:
                break
            if not fused:
                if point_mass:
                    kg.rk4(xb, rec_u[kl])
                    x = xb
                else:
                    try:
                        x = vehicle.step(rec_u[kl].copy(), dt)
                    except VehicleFault as fault:
                        outcome, detail, fault_uav, fault_after = fault.outcome, str(fault), fault.uav, True
                        k_end = kl + 1
                        break
                    tel = vehicle.telemetry()
                    if tel is not None:
                        tels.append(tel)
            k, pre = k1, True
        if point_mass:
            vehicle.x = xb.copy()  # type: ignore[attr-defined]
        n_resets = kg.n_resets
    else:
        for k in range(n_steps):
            t = k * dt
            # every UAV flies on its own estimate (the truth itself without [navigation] and [datalink])
            x_est = x if info is None else info.estimate(t, x)
            x0l = x_est[0].tolist()
            th_l, ps_l, v_l = x0l[THETA], x0l[PSI], x0l[V]
            c_l = trajectory_rotation(th_l, ps_l)
            u_l_raw = leader_command_floats(ff[k], x0l, th_l, ps_l, v_l, track)
            u_all[0] = u_l_raw
            ct_l = math.cos(th_l)
            u_l_sat = saturate_one(u_l_raw, th_l, limits)
            leader = LeaderInfo(
                x_est[0, :3].copy(), v_l, th_l, ps_l, (u_l_sat[1] - g * ct_l) / v_l, -u_l_sat[2] / (v_l * ct_l), c_l
            )
            if info is None:
                rel = relative_state(leader, x[1:], g)
                x1_true = rel.x1_m
            else:
                # the leader broadcasts its estimate; each follower acts on what it has received, extrapolated
                msg = [
                    *x0l[:3], v_l, th_l, ps_l, leader.theta_dot_rps, leader.psi_dot_rps, u_l_sat[0] - g * math.sin(th_l)
                ]
                rel, on_fallback = info.relative(k, t, msg, x, x_est, g)
                xt = x[0].tolist()  # the envelope and formation metrics stay on the true states
                x1_true = (x[1:, :3] - x[0, :3]) @ trajectory_rotation(xt[THETA], xt[PSI]).T
                info.rec_err[k] = rel.x1_m - x1_true
            while next_cmd < len(commands) and commands[next_cmd].t_s <= t + 1e-9:
                cmd = commands[next_cmd]
                slots = tables[cmd.formation]
                f_idx = names.index(cmd.formation)
                ctrl.command_formation(t, slots, rel)
                ref_funnel = Funnel.start(x1_true - slots, t, funnel_params)
                funnels.append((k, ref_funnel))
                events.append(CommandEvent(round(t, 9), cmd.formation, cmd.deadline_s))
                next_cmd += 1
            if next_cmd == 0:
                raise ScenarioError("schedule: no formation command at t = 0; add [[schedule]] t_s = 0.0")
            out = ctrl.step(t, dt, rel)
            u_f = out.u_mps2
            e_now = out.e1_m
            if info is not None:
                e_now = x1_true - slots
                if info.hold_heading_altitude:
                    u_f = info.fallback_commands(x_est[1:], on_fallback, u_f, g)
            u_all[1:] = u_f
            u = np.empty((n, 3))
            u[0] = u_l_sat
            if nf:
                trig = rel.trig_f
                u[1:] = saturate(u_f, x_est[1:, THETA], limits, None if trig is None else (trig[1], trig[0]))
            # the envelope prescribed at the last command; a funnel reset inside PPFC does not move it

            rec_x[k] = x
            rec_u[k] = u
            rec_raw[k] = u_all
            rec_e[k] = e_now
            rec_f[k] = f_idx
            rec_w[k] = leader.theta_dot_rps, leader.psi_dot_rps
            if sinks:
                desired_setpoints(rec_pd[k : k + 1], rec_vd[k : k + 1], rec_x[k : k + 1], rec_w[k : k + 1],
                                  ref_p[k : k + 1], ref_v[k : k + 1], slots[None])
                frame = SetpointFrame(t, rec_x[k], rec_u[k], rec_pd[k], rec_vd[k])
                for s in sinks:
                    s.send(frame)
            if bar is not None and k % 50 == 0:
                bar.update(min(50, n_steps - k))

            if k % check_every == 0:
                stop = early_stop(k * dt, x, e_now if e_now.size else e_zero, v0, terrain, coll,
                                   wall0, wall_timeout_s)
                if stop is not None:
                    (outcome, detail, fault_uav), k_end = stop, k + 1
                    break
            if k == n_steps - 1:
                break
            try:
                x = vehicle.step(u, dt)
            except VehicleFault as fault:
                outcome, detail, fault_uav, fault_after = fault.outcome, str(fault), fault.uav, True
                k_end = k + 1
                break
            tel = vehicle.telemetry()
            if tel is not None:
                tels.append(tel)
    wall = time.perf_counter() - wall0
    if bar is not None:
        bar.close()

    if not sinks:
        # each step's slots: the formation it flew (rec_f), the initial offsets before the first command (-1)
        if nf:
            slot_tables = np.stack([*(tables[name] for name in names), np.asarray(scn.initial_offsets_m(), float)])
            slots_k = slot_tables[rec_f[:k_end]]
        else:
            slots_k = np.zeros((k_end, 0, 3))
        desired_setpoints(rec_pd[:k_end], rec_vd[:k_end], rec_x[:k_end], rec_w[:k_end], ref_p[:k_end],
                          ref_v[:k_end], slots_k)
    envelope_bounds(rec_lo, rec_up, funnels, k_end, dt)
    extra = _stack_telemetry(tels, k_end, tel0)
    prox = Proximity.of(rec_x[:k_end], terrain)  # read by the exact check and the summary
    k_end, outcome, detail, fault_uav = exact_outcome(rec_x[:k_end], terrain, coll, k_end, outcome, detail, dt,
                                                      prox, fault_uav, fault_after)
    # the exact check may end the run before commands the loop fired up to its once-per-second check: those were
    # never flown (commands_not_flown), not flown and unjudged
    events = [ev for ev in events if ev.t_s <= (k_end - 1) * dt + 1e-9]
    link = None
    if info is not None:
        link = info.record(k_end)
        extra.update(_link_columns(link, n))
    ks = slice(0, k_end)
    result = SimResult(
        t_s=np.arange(k_end, dtype=np.float64) * dt,
        x=rec_x[ks],
        u_cmd_mps2=rec_u[ks],
        u_raw_mps2=rec_raw[ks],
        p_des_m=rec_pd[ks],
        v_des_mps=rec_vd[ks],
        err_m=rec_e[ks],
        bound_lo_m=rec_lo[ks],
        bound_up_m=rec_up[ks],
        formation_index=rec_f[ks],
        formation_names=names,
        events=tuple(events),
        extra={key: val[:k_end] for key, val in extra.items()},
    )
    summary = summarize(
        result,
        scn,
        terrain=terrain,
        outcome=outcome,
        detail=detail,
        fault_uav=fault_uav,
        model=vehicle.name,
        controller=ctrl.name,
        wall_time_s=wall,
        sim_time_s=(k_end - 1) * dt,
        formation_command_times_s=tuple(c.t_s for c in mission.commands),
        funnel_resets=n_resets or int(getattr(ctrl, "n_resets", 0)),
        plan=None if mission.plan is None else PlanSummary.from_plan(mission.plan),
        requirements=requirements_for(scn),
        proximity=prox.head(k_end),
        link=link,
        commands_not_flown=commands_not_flown(mission, len(events)),
    )
    return RunOutput(result, summary, scn, mission)


def desired_setpoints(
    p_des: FloatArray,
    v_des: FloatArray,
    x: FloatArray,
    w: FloatArray,
    ref_p: FloatArray,
    ref_v: FloatArray,
    slots: FloatArray,
) -> None:
    """Fill desired positions/velocities (T, n, 3): leader = its reference; follower = leader + C_L^T slot.

    v_des of a follower is v_l + C_L^T (omega_L x slot), the velocity of its slot point (R4).
    """
    th, ps, v = x[:, 0, THETA], x[:, 0, PSI], x[:, 0, V]
    c_l = trajectory_rotation(th, ps)  # (T, 3, 3)
    st, ct = np.sin(th), np.cos(th)
    om = np.stack([w[:, 1] * st, w[:, 1] * ct, w[:, 0]], axis=-1)  # (T, 3)
    p_des[:, 0] = ref_p
    v_des[:, 0] = ref_v
    p_des[:, 1:] = x[:, :1, :3] + np.einsum("tfi,tij->tfj", slots, c_l)
    wx = np.cross(om[:, None, :], slots)
    v_des[:, 1:] = (c_l[:, 0, :] * v[:, None])[:, None, :] + np.einsum("tfi,tij->tfj", wx, c_l)


def envelope_bounds(
    lo: FloatArray, up: FloatArray, funnels: list[tuple[int, Funnel]], k_end: int, dt_s: float
) -> None:
    """Fill the prescribed envelope (T, nf, 3) after the run: each command's funnel until the next command.

    A PPFC funnel reset moves the controller's own funnel, not this one, so violations stay measured against
    the envelope prescribed at the command.
    """
    bounds = [k for k, _ in funnels[1:]] + [k_end]
    for (k0, funnel), k1 in zip(funnels, bounds, strict=True):
        if k1 <= k0:
            continue
        t = (np.arange(k0, k1, dtype=np.float64) * dt_s)[:, None, None]
        inf, p = funnel.params.varpi_inf_m, funnel.params.p_per_s
        w = (funnel.varpi0_m - inf) * np.exp(-p * (t - funnel.t0_s)) + inf
        lo[k0:k1] = -funnel.l_down * w
        up[k0:k1] = funnel.l_up * w


def _link_columns(link: LinkRecord, n: int) -> dict[str, FloatArray]:
    """timeseries columns of the information layer: (T, n) message age, (T, n, 3) estimation error (leader NaN)."""
    t_n = link.msg_age_s.shape[0]
    age = np.full((t_n, n), np.nan)
    age[:, 1:] = link.msg_age_s
    err = np.full((t_n, n, 3), np.nan)
    err[:, 1:] = link.est_err_m
    return {"leader_msg_age_s": age, "rel_est_err_m": err}


def _stack_telemetry(tels: list[Telemetry], k_end: int, tel0: Telemetry | None = None) -> dict[str, FloatArray]:
    """Telemetry after step k describes sample k + 1; sample 0 is the model's telemetry after reset (``tel0``, the
    trimmed start on JSBSim), NaN without one.
    """
    first = tels[0] if tels else tel0
    if first is None:
        return {}
    out: dict[str, FloatArray] = {}
    for name in first.__slots__:
        if getattr(first, name) is None:
            continue
        vals = np.stack([getattr(tm, name) for tm in tels[: k_end - 1]]) if tels else None
        shape = np.shape(getattr(first, name))
        arr = np.full((k_end, *shape), np.nan)
        if vals is not None:
            arr[1 : 1 + len(vals)] = vals
        v0 = None if tel0 is None else getattr(tel0, name)
        if v0 is not None:
            arr[0] = v0
        out[name] = arr
    return out


def _progress_bar(total: int, name: str) -> Any:
    from tqdm import tqdm

    return tqdm(total=total, desc=name, unit="step", disable=None, leave=False, mininterval=0.5)
