"""Benchmark: 7 JSBSim UAVs, bare JSBSim stepping vs the full fleet model (autopilot + property I/O).

Both run in this process for the same simulated time at 120 Hz (guidance step 0.05 s, the default scenario's,
unless --guidance-dt); printed: microseconds per 120 Hz tick,
real-time factor (simulated / wall time) and the ratio full / bare, for each autopilot kind ("system": the loops
generated as a JSBSim system, in C++ inside each FDM; "python": guidance.autopilot) and rate. Targets (issue 14):
the default mission <= 1.3x bare JSBSim with the inner loops at 120 Hz. The ratio compares figures measured
seconds apart in one process, so machine load cancels mostly; absolute RTFs vary 30-50 % between runs on shared
machines: state ``uptime`` with every figure.

Run:  python benchmarks/bench_jsbsim.py [--sim-s 60] [--repeats 3] [--aircraft formflight_uav] [--mission]
          [--guidance-dt 0.05] [--autopilot system python] [--autopilot-hz 30 120]
``--mission`` also flies the default 7-UAV mission (``run_scenario(..., model="jsbsim")``: guidance, metrics and
the 6-DOF fleet) per autopilot kind and rate and compares its wall time with bare JSBSim stepping for the same
simulated time (the mean of a bare run just before and one just after each mission), split into JSBSim, the
system's own cost inside JSBSim, the fleet's Python side (commands, property reads, telemetry; the terrain feed
apart) and the runner, and restated as the terms that add up to the ratio (what bounds it). Instructions per tick,
independent of the load: bench_jsbsim_instructions.py.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import numpy as np

from sim.frames import GeoOrigin
from sim.models.jsbsim import JsbsimFleetModel
from sim.state import THETA, V

G = 9.8
N_UAV = 7
GUIDANCE_DT_S = 0.05  # the default scenario's formation-guidance step (20 Hz)


def _fleet(aircraft: str, autopilot_hz: float, autopilot: str) -> tuple[JsbsimFleetModel, np.ndarray]:
    m = JsbsimFleetModel(N_UAV, aircraft=aircraft, origin=GeoOrigin(45.0, 7.0, 200.0), autopilot_hz=autopilot_hz,
                         autopilot=autopilot)
    x0 = np.zeros((N_UAV, 6))
    x0[:, 0] = -30.0 * np.arange(N_UAV)
    x0[:, 2] = 25.0 * np.arange(N_UAV)
    x0[:, 1] = 400.0
    x0[:, V] = 40.0
    return m, m.reset(x0, np.tile([0.0, G, 0.0], (N_UAV, 1)), rng=np.random.default_rng(0))


def bare_run(m: JsbsimFleetModel, sim_s: float) -> float:
    """Wall time of run() on every instance for sim_s simulated seconds, controls at trim (bare JSBSim stepping)."""
    runs = [f.run for f in m._fdms]
    n = round(sim_s * m.physics_hz)
    t0 = time.perf_counter()
    for _ in range(n):
        for run in runs:
            run()
    return time.perf_counter() - t0


def system_run(m: JsbsimFleetModel, sim_s: float, dt_s: float = GUIDANCE_DT_S) -> float:
    """Wall time of the fleet's tick loop with the "system" autopilot on, holding the level-flight command, for
    sim_s simulated seconds: run() with the due flags set on the ticks an outer (or inner) update is due, the
    commands written and the state and controls read back once per guidance step (the difference to bare_run is the
    system's own cost and the reads).
    """
    n_sub = round(dt_s * m.physics_hz)
    u_rows = [[0.0, G, 0.0]] * m.n_uav
    t0 = time.perf_counter()
    tick = 0
    for _ in range(round(sim_s * m.physics_hz / n_sub)):
        m._step_system(u_rows, n_sub, tick)
        tick += n_sub
    return time.perf_counter() - t0


def full_run(m: JsbsimFleetModel, x: np.ndarray, sim_s: float, dt_s: float = GUIDANCE_DT_S) -> float:
    """Wall time of JsbsimFleetModel.step every dt_s with gently manoeuvring commands."""
    extra = np.zeros((N_UAV, 3))
    extra[1::2, 2] = 2.0
    extra[2::2, 2] = -2.0
    t0 = time.perf_counter()
    for _ in range(round(sim_s / dt_s)):
        u = extra.copy()
        u[:, 0] += G * np.sin(x[:, THETA]) + 0.2 * (40.0 - x[:, V])
        u[:, 1] += G * np.cos(x[:, THETA]) - 0.4 * x[:, V] * x[:, THETA]
        x = m.step(u, dt_s)
    return time.perf_counter() - t0


def mission_run(repeats: int, autopilot: str, autopilot_hz: float) -> None:
    """Default mission in 6-DOF vs bare run() of 7 aircraft for the same simulated time.

    Also splits the mission's wall time into the fleet model's step (JSBSim + autopilot + property I/O; the
    terrain feed timed apart) and the rest (the runner: guidance, saturation, recording), timing
    JsbsimFleetModel.step from outside; with the "system" autopilot, bare run() of the same fleet with its system
    on gives the system's cost inside JSBSim.
    """
    from sim.runner import run_scenario
    from sim.scenario import load_scenario
    from sim.scenario.load import with_overrides

    scn = with_overrides(load_scenario(None), **{"jsbsim.autopilot": autopilot, "jsbsim.autopilot_hz": autopilot_hz})
    walls, sims, bares, models, terrains, loops, with_sys = [], [], [], [], [], [], []
    step, ground = JsbsimFleetModel.step, JsbsimFleetModel._ground_asl_ft
    loop_name = "_step_system" if autopilot == "system" else "_step_python"
    loop = getattr(JsbsimFleetModel, loop_name)
    spent = [0.0, 0.0, 0.0]

    def timed_step(self: JsbsimFleetModel, u: np.ndarray, dt_s: float) -> np.ndarray:
        t0 = time.perf_counter()
        try:
            return step(self, u, dt_s)
        finally:
            spent[0] += time.perf_counter() - t0

    def timed_ground(self: JsbsimFleetModel, x_m: np.ndarray, z_m: np.ndarray) -> list[float]:
        t0 = time.perf_counter()
        try:
            return ground(self, x_m, z_m)
        finally:
            spent[1] += time.perf_counter() - t0

    def timed_loop(self: JsbsimFleetModel, *args: object) -> object:
        t0 = time.perf_counter()
        try:
            return loop(self, *args)
        finally:
            spent[2] += time.perf_counter() - t0

    def bare_s(sim_s: float) -> float:
        m, _ = _fleet(scn.jsbsim.aircraft, scn.jsbsim.autopilot_hz, "python")
        try:
            return bare_run(m, sim_s)
        finally:
            m.close()

    for _ in range(repeats):
        # bare stepping just before and just after each mission, averaged: load drifting during the mission
        # weighs on both sides of the ratio
        before = bare_s(60.0)
        spent[0] = spent[1] = spent[2] = 0.0
        JsbsimFleetModel.step = timed_step  # type: ignore[method-assign,assignment]
        JsbsimFleetModel._ground_asl_ft = timed_ground  # type: ignore[method-assign,assignment]
        setattr(JsbsimFleetModel, loop_name, timed_loop)
        try:
            out = run_scenario(scn, model="jsbsim")
        finally:
            JsbsimFleetModel.step = step  # type: ignore[method-assign,assignment]
            JsbsimFleetModel._ground_asl_ft = ground  # type: ignore[method-assign,assignment]
            setattr(JsbsimFleetModel, loop_name, loop)
        walls.append(out.summary.wall_time_s)
        sims.append(out.summary.sim_time_s)
        models.append(spent[0])
        terrains.append(spent[1])
        loops.append(spent[2])
        bares.append(0.5 * (before * out.summary.sim_time_s / 60.0 + bare_s(out.summary.sim_time_s)))
        if autopilot == "system":
            m, _ = _fleet(scn.jsbsim.aircraft, scn.jsbsim.autopilot_hz, "system")
            with_sys.append(system_run(m, out.summary.sim_time_s))
            m.close()
    w, b, t = statistics.median(walls), statistics.median(bares), statistics.median(sims)
    md, tr, lp = statistics.median(models), statistics.median(terrains), statistics.median(loops)
    n_steps = round(t / scn.scenario.dt_s)
    us = 1e6 / n_steps
    print(f"default mission, autopilot {autopilot} {autopilot_hz:g} Hz ({out.summary.outcome.value}, {t:g} s "
          f"simulated, guidance dt {scn.scenario.dt_s} s): wall {w:.3f} s, RTF {t / w:.0f}x; bare JSBSim {b:.3f} s "
          f"(RTF {t / b:.0f}x); ratio {w / b:.2f} (fleet model alone, without the runner: {md / b:.2f})")
    inside = ("JSBSim with the system (commands written, state and controls read back)" if autopilot == "system"
              else "JSBSim with the Python autopilot (its reads, loop and writes)")
    print(f"  per guidance step: bare JSBSim {b * us:.0f} us (straight flight, controls at trim)"
          + (f", with the system on {statistics.median(with_sys) * us:.0f} us" if with_sys else ""))
    print(f"  in the mission: fleet model {md * us:.0f} us = {inside} {lp * us:.0f} us + terrain feed "
          f"{tr * us:.0f} us + readout and telemetry {(md - lp - tr) * us:.0f} us; runner {(w - md) * us:.0f} us")
    # what bounds the ratio: each part of the mission's wall time in units of bare JSBSim stepping (they add up
    # to the ratio); the system's own cost is measured on straight flight, the rest of the loop's time is the
    # mission's (manoeuvres, cache misses between the runner's work)
    s = statistics.median(with_sys) if with_sys else None
    parts = [("bare JSBSim", b)]
    if s is not None:
        parts += [("the system's own cost and the reads", s - b), ("JSBSim in the mission beyond that", lp - s)]
    else:
        parts += [("the Python autopilot and JSBSim in the mission beyond bare", lp - b)]
    parts += [("terrain feed", tr), ("readout and telemetry", md - lp - tr), ("runner", w - md)]
    print(f"  ratio {w / b:.2f} = " + " + ".join(f"{v / b:.2f} {k}" for k, v in parts)
          + (f"; the mission / bare JSBSim with the system on: {w / s:.2f}" if s is not None else ""))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sim-s", type=float, default=60.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--aircraft", default="formflight_uav")
    ap.add_argument("--autopilot", nargs="*", default=["system", "python"], choices=["system", "python"])
    ap.add_argument("--autopilot-hz", type=float, nargs="*", default=[30.0, 120.0])
    ap.add_argument("--guidance-dt", type=float, default=GUIDANCE_DT_S, help="guidance step of the bench variants [s]")
    ap.add_argument("--mission", action="store_true", help="also fly the default mission in 6-DOF")
    ap.add_argument("--mission-only", action="store_true", help="only the mission (implies --mission)")
    args = ap.parse_args()
    ticks = args.sim_s * 120.0
    print(f"{N_UAV} x {args.aircraft}, {args.sim_s:g} s simulated at 120 Hz, guidance step {args.guidance_dt:g} s, "
          f"median of {args.repeats}; load average {' '.join(f'{v:.2f}' for v in os.getloadavg())} "
          f"on {os.cpu_count()} cores")
    if not args.mission_only:
        print(f"{'variant':<30}{'us/tick':>10}{'RTF':>10}{'ratio':>8}")
    for kind in args.autopilot:
        for hz in args.autopilot_hz:
            if args.mission_only:
                continue
            bare, full = [], []
            for _ in range(args.repeats):
                m, x = _fleet(args.aircraft, hz, kind)
                full.append(full_run(m, x, args.sim_s, args.guidance_dt))
                m2, _ = _fleet(args.aircraft, hz, "python")
                bare.append(bare_run(m2, args.sim_s))
                m.close()
                m2.close()
            b, f = statistics.median(bare), statistics.median(full)
            print(f"{'bare JSBSim run()':<30}{b / ticks * 1e6:>10.1f}{args.sim_s / b:>9.0f}x{'':>8}")
            print(f"{f'full, {kind} {hz:g} Hz':<30}{f / ticks * 1e6:>10.1f}{args.sim_s / f:>9.0f}x{f / b:>8.2f}")
    if args.mission or args.mission_only:
        for kind in args.autopilot:
            for hz in args.autopilot_hz:
                mission_run(args.repeats, kind, hz)


if __name__ == "__main__":
    main()
