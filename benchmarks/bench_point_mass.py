"""Point-mass speed: the default scenario's real-time factor and a 1000-follower fleet's UAV-steps per second.

Prints figures and ratios against a baseline measured in the same process: RK4 stepping of the same fleet with
constant commands (the dynamics alone), so the ratio is what guidance, saturation and recording cost on top.
Every case runs on both guidance paths (scenario.kernel = "numba", the compiled one, and "numpy", the reference).
Targets (issue 14): default mission >= 1000x real time at 20 Hz; >= 5e6 UAV-steps/s at N = 1000 through the full
loop; (issue 10) with an active datalink >= 80 % of the speed without one. Also the kernels' compile cost.

    python benchmarks/bench_point_mass.py [--repeats 5] [--n 1000]
"""

from __future__ import annotations

import argparse
import functools
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
import types

import numpy as np

from sim.info.delivery import plan_delivery
from sim.info.delivery_kernel import plan_delivery_compiled
from sim.info.layer import datalink_config, info_generators
from sim.models.integrate import rk4_step
from sim.models.point_mass import point_mass_rhs
from sim.runner import build_mission, run_info, run_scenario
from sim.scenario import load_scenario, parse_scenario, with_overrides

#: the clock of the build timings (--clock cpu: this thread's CPU time, as the runner's then)
CLOCK = time.perf_counter


def use_cpu_clock() -> None:
    """Time the runs (the runner's wall_time_s) and the builds on this thread's CPU time (time.thread_time).

    On a shared machine other work stretches wall times by 1.5-3x; a thread's CPU time counts only what the run
    itself executes (cache and core sharing still show), so ratios between cases vary less from run to run.
    """
    import sim.runner as runner

    global CLOCK
    CLOCK = time.thread_time
    runner.time = types.SimpleNamespace(perf_counter=time.thread_time)  # type: ignore[assignment]


def dynamics_only(n_uav: int, n_steps: int, dt_s: float) -> float:
    """Wall time of RK4 stepping n_uav point masses n_steps times (the baseline)."""
    x = np.zeros((n_uav, 6))
    x[:, 3] = 40.0
    u = np.zeros((n_uav, 3))
    u[:, 1] = 9.8
    t0 = time.perf_counter()
    for _ in range(n_steps):
        x = rk4_step(point_mass_rhs, x, u, dt_s, 9.8)
    return time.perf_counter() - t0


def plan_build_s(scn, n_steps: int, repeats: int, build=plan_delivery) -> float:
    """Best wall time of building the datalink delivery plan of ``scn`` (leader -> followers) for n_steps.

    ``build``: plan_delivery (the numpy reference) or plan_delivery_compiled (the compiled path's).
    """
    cfg, _ = datalink_config(scn.datalink)
    best = float("inf")
    for _ in range(repeats):
        rng_loss, rng_lat, _nav = info_generators(scn.scenario.seed)
        t0 = time.perf_counter()
        build(cfg, 1, scn.n_followers, n_steps, scn.scenario.dt_s, loss_rng=rng_loss, latency_rng=rng_lat)
        best = min(best, time.perf_counter() - t0)
    return best


def _timed(f) -> float:
    """One call of f on the benchmark's clock [s]."""
    t0 = CLOCK()
    f()
    return CLOCK() - t0


def info_build_s(scn, n_steps: int, repeats: int) -> float:
    """Median wall time of building the run's information layer (delivery plan, record, navigation) for n_steps.

    The runner builds it before its clock starts, so a run's wall_time_s leaves it out; it is part of the run.
    Built as the runner builds it (sim.runner.run_info): on the compiled path the delivery plan compiled
    (sim.info.delivery_kernel), a range / line-of-sight link's draws and packed terrain (sim.info.live).
    """
    terrain = scn.terrain_map()
    walls = []
    for _ in range(repeats):
        t0 = CLOCK()
        run_info(scn, n_steps, terrain, scn.scenario.model == "point-mass")
        walls.append(CLOCK() - t0)
    return statistics.median(walls)


def fleet_threads(big, bm, uav_steps: int, repeats: int) -> None:
    """The compiled fleet serial (the default) and on numba's threads (sim.fast_loop.PARALLEL_ENABLED), interleaved."""
    import numba

    import sim.fast_loop as fl

    sk = on(big, "numba")
    n_thr = numba.config.NUMBA_NUM_THREADS
    cases = {"serial chunk": (False, 1), "parallel chunk, 1 thread": (True, 1),
             f"parallel chunk, {n_thr} threads": (True, n_thr)}
    walls: dict[str, list[float]] = {k: [] for k in cases}
    try:
        for enabled, n in cases.values():  # warm-up (the parallel chunk compiles or loads here)
            fl.PARALLEL_ENABLED = enabled
            numba.set_num_threads(n)
            run_scenario(sk, mission=bm)
        for _ in range(repeats):
            for k, (enabled, n) in cases.items():
                fl.PARALLEL_ENABLED = enabled
                numba.set_num_threads(n)
                walls[k].append(run_scenario(sk, mission=bm).summary.wall_time_s)
    finally:
        fl.PARALLEL_ENABLED = False
        numba.set_num_threads(n_thr)
    print(f"  compiled fleet, threading layer {numba.threading_layer()}, {os.cpu_count()} CPUs, load "
          f"{os.getloadavg()[0]:.2f} ({repeats} interleaved runs; serial is the default)")
    for k, v in walls.items():
        med, best = statistics.median(v), min(v)
        print(f"    {k:26s} median {med * 1e3:6.1f} ms -> {uav_steps / med:,.0f} UAV-steps/s, "
              f"best {best * 1e3:6.1f} ms -> {uav_steps / best:,.0f}")


def big_fleet_scenario(n_followers: int, duration_s: float):
    """A leader and n followers on a 3-D grid (20 m pitch) switching to a 10 % tighter grid at t = 0."""
    side = int(np.ceil(n_followers ** (1 / 3)))
    grid = np.array([(-(i + 1) * 20.0, (j - side / 2) * 20.0, (k - side / 2) * 20.0)
                     for i in range(side) for j in range(side) for k in range(side)])[:n_followers]
    f1 = grid
    f2 = grid * np.array([0.9, 0.9, 0.9]) - np.array([2.0, 0.0, 0.0])
    data = {
        "scenario": {"name": f"fleet-{n_followers}", "duration_s": duration_s, "dt_s": 0.025},
        "leader": {"position_m": [0.0, 1000.0, 0.0]},
        "formations": {"safety_distance_m": 10.0, "F1": {"offsets_m": f1.tolist()}, "F2": {"offsets_m": f2.tolist()}},
        "schedule": [{"t_s": 0.0, "formation": "F2"}],
        "terrain": {"map": "flat"},
        "output": {"figures": False},
    }
    return parse_scenario(data, source="bench")


KERNELS = ("numba", "numpy")


def on(scn, kernel: str):
    """The scenario on the compiled ("numba") or the reference ("numpy") guidance path."""
    return with_overrides(scn, **{"scenario.kernel": kernel})


def compile_cost_s(fresh_cache: bool) -> tuple[float, float]:
    """(first run, second run) wall time [s] of a 3 s scenario-1 run in a new process.

    ``fresh_cache``: numba's cache in an empty directory, so the first run compiles every kernel (the cost a new
    install pays once); otherwise the install's own cache (what every later process pays to load it).
    """
    code = (
        "import time; from sim.runner import run_scenario; from sim.scenario import load_scenario, with_overrides;"
        "s = with_overrides(load_scenario('paper_scenario1'),"
        " **{'scenario.duration_s': 3.0, 'scenario.kernel': 'numba'});"
        "t0 = time.perf_counter(); run_scenario(s); t1 = time.perf_counter(); run_scenario(s);"
        "print(t1 - t0, time.perf_counter() - t1)"
    )
    env = dict(os.environ)
    with tempfile.TemporaryDirectory() as tmp:
        if fresh_cache:
            env["NUMBA_CACHE_DIR"] = tmp
        out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    first, second = (float(v) for v in out.stdout.split())
    return first, second


def guidance_step_cost_us(scn, repeats: int) -> tuple[float, float]:
    """Per-step cost [us] of the model-agnostic guidance step alone (what a JSBSim run pays per guidance step).

    Replays the recorded states of a point-mass run through the numpy reference (leader command, relative
    state, PPFC, saturation, as sim.runner does per step) and through KernelGuidance.step; best of ``repeats``.
    """
    from guidance.frames import trajectory_rotation
    from guidance.leader import LeaderTrackingParams, leader_command_floats, reference_feedforward, sample_reference
    from guidance.relative import LeaderInfo, relative_state
    from guidance.saturation import saturate, saturate_one
    from sim.fast_loop import KernelGuidance
    from sim.runner import controller_params, make_controller

    out = run_scenario(on(scn, "numpy"))
    xs, dt, g = out.result.x, scn.scenario.dt_s, scn.g_mps2
    n_steps, n = xs.shape[0], xs.shape[1]
    limits = scn.overload_limits()
    track = LeaderTrackingParams(scn.leader.tracking_kp_per_s2, scn.leader.tracking_kd_per_s)
    ref = build_mission(scn).reference
    rp, rv, ra = sample_reference(ref, np.arange(n_steps, dtype=np.float64) * dt)
    ff_arr = reference_feedforward(rp, rv, ra, track, g)
    ff = ff_arr.tolist()
    slots = np.asarray(scn.formations.tables()[scn.schedule[0].formation].offsets_m, dtype=float)

    def numpy_pass() -> float:
        ctrl = make_controller(scn)
        t0 = time.perf_counter()
        for k in range(n_steps):
            x = xs[k]
            x0l = x[0].tolist()
            th, ps, v = x0l[4], x0l[5], x0l[3]
            c_l = trajectory_rotation(th, ps)
            u_raw = leader_command_floats(ff[k], x0l, th, ps, v, track)
            u_sat = saturate_one(u_raw, th, limits)
            ct = math.cos(th)
            lead = LeaderInfo(x[0, :3].copy(), v, th, ps, (u_sat[1] - g * ct) / v, -u_sat[2] / (v * ct), c_l)
            rel = relative_state(lead, x[1:], g)
            if k == 0:
                ctrl.command_formation(0.0, slots, rel)
            o = ctrl.step(k * dt, dt, rel)
            u = np.empty((n, 3))
            u[0] = u_sat
            trig = rel.trig_f
            assert trig is not None
            u[1:] = saturate(o.u_mps2, x[1:, 4], limits, (trig[1], trig[0]))
        return time.perf_counter() - t0

    def kernel_pass() -> float:
        cmd_at = np.full(n_steps, -1, dtype=np.int64)
        cmd_at[0] = 0
        kg = KernelGuidance(controller_params(scn), limits, track, dt, g, tables=slots[None], cmd_at=cmd_at,
                            ff=ff_arr, slots0=slots, f_idx0=-1)
        rec = (np.empty((n_steps, n, 3)), np.empty((n_steps, n, 3)), np.empty((n_steps, n - 1, 3)),
               np.empty(n_steps, dtype=np.int16), np.empty((n_steps, 2)))
        t0 = time.perf_counter()
        for k in range(n_steps):
            kg.step(k, xs[k], rec)
        return time.perf_counter() - t0

    kernel_pass()  # warm-up (loads the compiled kernel)
    t_np = min(numpy_pass() for _ in range(repeats))
    t_nb = min(kernel_pass() for _ in range(repeats))
    return t_np / n_steps * 1e6, t_nb / n_steps * 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--n", type=int, default=1000, help="followers in the big-fleet case")
    ap.add_argument("--part", choices=("all", "mission", "links", "fleet"), default="all",
                    help="one part only: compile cost + guidance step + mission, the datalink cases, the fleet")
    ap.add_argument("--clock", choices=("wall", "cpu"), default="wall",
                    help="time runs and builds on the wall clock or on this thread's CPU time (less disturbed by "
                         "other work on a shared machine)")
    args = ap.parse_args()
    if args.clock == "cpu":
        use_cpu_clock()
        print("clock: this thread's CPU time (time.thread_time), the runs' wall_time_s and the builds")
    print(f"load: {os.getloadavg()[0]:.2f} {os.getloadavg()[1]:.2f} {os.getloadavg()[2]:.2f} (1, 5, 15 min)")

    if args.part in ("all", "mission"):
        cold, warm = compile_cost_s(True)
        hit, _ = compile_cost_s(False)
        print(f"compiled kernels: first run with an empty numba cache {cold:.2f} s (compiling, once per install), "
              f"with the cache {hit:.3f} s (loading, once per process); a later run {warm * 1e3:.1f} ms")

    base_scn = load_scenario()
    mission = build_mission(base_scn)
    if args.part in ("all", "mission"):
        s1 = load_scenario("paper_scenario1")
        g_np, g_nb = guidance_step_cost_us(s1, args.repeats)
        print(f"guidance step alone, 7 UAVs (any model; a JSBSim run pays it per guidance step): numpy {g_np:.1f} us, "
              f"numba {g_nb:.1f} us per step ({g_np / g_nb:.1f}x)")
        for dt in (base_scn.scenario.dt_s, 0.025):
            scn = with_overrides(base_scn, **{"scenario.dt_s": dt, "output.sample_dt_s": 0.05})
            n_steps = int(round(mission.duration_s / dt)) + 1
            base = statistics.median(dynamics_only(scn.n_followers + 1, n_steps, dt) for _ in range(3))
            tag = "default" if dt == base_scn.scenario.dt_s else "finer"
            print(f"{tag} '{scn.name}' at dt {dt:g} s: {mission.duration_s:.1f} s simulated, {n_steps} steps, 7 UAVs "
                  f"(dynamics only, numpy RK4: {base * 1e3:.1f} ms -> {mission.duration_s / base:.0f}x real time)")
            med: dict[str, float] = {}
            for kernel in KERNELS:
                sk = on(scn, kernel)
                run_scenario(sk, mission=mission)  # warm-up
                walls = [run_scenario(sk, mission=mission).summary.wall_time_s for _ in range(args.repeats)]
                w = med[kernel] = statistics.median(walls)
                print(f"  {kernel:5s} full loop median {w * 1e3:7.1f} ms -> {mission.duration_s / w:6.0f}x real time "
                      f"(target >= 1000x at 20 Hz); full / dynamics-only {w / base:.2f}")
            print(f"  numba / numpy speed-up {med['numpy'] / med['numba']:.1f}x")

    if args.part in ("all", "links"):
        # issue 10: the same default mission with an active datalink (the ideal link bypasses the information layer)
        links = {
            "100 ms link": {"datalink.latency_ms": 100.0},
            "100 ms link, 10 % loss": {"datalink.latency_ms": 100.0, "datalink.loss_p": 0.1},
            "log-normal, bursty 10 %": {
                "datalink.latency": "lognormal", "datalink.latency_ms": 60.0, "datalink.latency_log_sigma": 0.4,
                "datalink.loss": "gilbert-elliott", "datalink.loss_p": 0.1,
            },
            "navigation only (no datalink)": {
                "navigation.position_sigma_m": 0.05, "navigation.velocity_sigma_mps": 0.02,
                "navigation.bias_sigma_m": 0.1,
            },
            "log-normal, bursty 10 %, nav": {
                "datalink.latency": "lognormal", "datalink.latency_ms": 60.0, "datalink.latency_log_sigma": 0.4,
                "datalink.loss": "gilbert-elliott", "datalink.loss_p": 0.1, "navigation.position_sigma_m": 0.05,
                "navigation.velocity_sigma_mps": 0.02, "navigation.bias_sigma_m": 0.1,
            },
            "datalink_demo link (range, LOS)": {
                "datalink.latency": "lognormal", "datalink.latency_ms": 60.0, "datalink.latency_log_sigma": 0.4,
                "datalink.loss": "gilbert-elliott", "datalink.loss_p": 0.1, "datalink.range_m": 2000.0,
                "datalink.line_of_sight": True,
            },
        }
        ref_min = 0.0
        n_mission = int(round(mission.duration_s / base_scn.scenario.dt_s)) + 1
        for kernel in KERNELS:
            scns = {"no datalink": on(base_scn, kernel), **{k: on(with_overrides(base_scn, **v), kernel)
                                                             for k, v in links.items()}}
            walls_k: dict[str, list[float]] = {k: [] for k in scns}
            for s in scns.values():
                run_scenario(s, mission=mission)  # warm-up
            for _ in range(args.repeats):  # interleaved, so a change of machine load hits every case alike
                for k, s in scns.items():
                    walls_k[k].append(run_scenario(s, mission=mission).summary.wall_time_s)
            # the information layer is built before the run's clock starts: added here (the honest figure)
            build = {k: info_build_s(s, n_mission, args.repeats) for k, s in scns.items()}
            ref, best = statistics.median(walls_k["no datalink"]), min(walls_k["no datalink"])
            ref_min = best if kernel == "numba" else ref_min
            print(f"default mission with a datalink, {kernel} path ({args.repeats} interleaved runs; target >= 80 % of "
                  "the speed without; 'run' = the flight (wall_time_s) + the information layer's build (delivery "
                  "plan), the headline; 'flight' = wall_time_s alone; best = the run least disturbed by other load)")
            for k, w_k in walls_k.items():
                w, w_min, b = statistics.median(w_k), min(w_k), build[k]
                print(f"  {k:32s} run median {(w + b) * 1e3:7.1f} ms ({ref / (w + b):6.1%} of no link), "
                      f"best {(w_min + b) * 1e3:7.1f} ms -> {mission.duration_s / (w_min + b):5.0f}x real time "
                      f"({best / (w_min + b):6.1%}) | flight median {w * 1e3:7.1f} ms ({ref / w:6.1%}), "
                      f"best {w_min * 1e3:7.1f} ms ({best / w_min:6.1%}); build {b * 1e3:6.2f} ms")
            nav_k, nav_only = "log-normal, bursty 10 %, nav", "navigation only (no datalink)"
            r_nav = statistics.median(walls_k[nav_only]) + build[nav_only]
            r_both = statistics.median(walls_k[nav_k]) + build[nav_k]
            b_nav, b_both = min(walls_k[nav_only]) + build[nav_only], min(walls_k[nav_k]) + build[nav_k]
            print(f"  the bursty link on top of navigation noise: {r_both * 1e3:.1f} ms = {r_nav / r_both:.1%} of "
                  f"navigation without a link ({r_nav * 1e3:.1f} ms), best {b_nav / b_both:.1%}")
            nav_scn = scns[nav_k]
            nc = nav_scn.navigation
            n_fix = int(math.floor(mission.duration_s * nc.rate_hz)) + 1
            n_normals = 9 * (nav_scn.n_followers + 1) * n_fix  # bias, position, velocity: 3 each per UAV and fix
            rng = np.random.default_rng(0)
            t_draw = min(_timed(functools.partial(rng.standard_normal, n_normals)) for _ in range(args.repeats))
            print(f"  (the target is the link's: with navigation noise the sensor model adds its own random draws, "
                  f"{n_normals} normals per mission = {t_draw * 1e3:.2f} ms with numpy's generator in this process, "
                  f"{t_draw / ref:.1%} of the no-link run, on top of its per-step estimates)")

    if args.part in ("all", "fleet"):
        big = big_fleet_scenario(args.n, 5.0)
        bm = build_mission(big)
        steps = int(round(5.0 / 0.025)) + 1
        base = dynamics_only(args.n + 1, steps, 0.025)
        print(f"fleet of {args.n} followers: {steps} steps (dynamics only, numpy RK4: {base:6.3f} s -> "
              f"{(args.n + 1) * steps / base:,.0f} UAV-steps/s)")
        fleet_w: dict[str, float] = {}
        for kernel in KERNELS:
            sk = on(big, kernel)
            walls = [run_scenario(sk, mission=bm).summary.wall_time_s for _ in range(max(2, args.repeats // 2))]
            w = fleet_w[kernel] = statistics.median(walls)
            rate = (args.n + 1) * steps / w
            print(f"  {kernel:5s} full loop {w:6.3f} s -> {rate:,.0f} UAV-steps/s (target >= 5,000,000); "
                  f"full / dynamics-only {w / base:.2f}")
        w = fleet_w["numba"]
        print(f"  numba / numpy speed-up {fleet_w['numpy'] / w:.1f}x")
        fleet_threads(big, bm, (args.n + 1) * steps, args.repeats)

    if args.part in ("all",):
        # issue 10: the delivery plan of a position-free link is built once before the run (the bursty log-normal link)
        bursty = {k: v for k, v in links["log-normal, bursty 10 %, nav"].items() if k.startswith("datalink.")}
        n_def = int(round(mission.duration_s / base_scn.scenario.dt_s)) + 1
        print("delivery plan build (log-normal, bursty 10 % link; best of the repeats): numpy reference / compiled")
        for tag, s_b, n_b, ref_b in ((f"default mission ({n_def} steps, {base_scn.n_followers} followers)", base_scn,
                                      n_def, ref_min), (f"fleet of {args.n} followers ({steps} steps)", big, steps, w)):
            p_np = plan_build_s(with_overrides(s_b, **bursty), n_b, args.repeats)
            p_nb = plan_build_s(with_overrides(s_b, **bursty), n_b, args.repeats, plan_delivery_compiled)
            print(f"  {tag:44s} {p_np * 1e3:7.2f} ms / {p_nb * 1e3:7.2f} ms ({p_np / p_nb:4.1f}x; compiled "
                  f"{p_nb / ref_b:6.2%} of its no-link run)")


if __name__ == "__main__":
    main()
