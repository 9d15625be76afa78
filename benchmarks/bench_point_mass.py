"""Point-mass speed: the default scenario's real-time factor and a 1000-follower fleet's UAV-steps per second.

Prints figures and ratios against a baseline measured in the same process: RK4 stepping of the same fleet with
constant commands (the dynamics alone), so the ratio is what guidance, saturation and recording cost on top.
Targets (issue 2): default scenario >= 200x real time; >= 2e6 UAV-steps/s at N = 1000.

    python benchmarks/bench_point_mass.py [--repeats 5] [--n 1000]
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from sim.info.delivery import plan_delivery
from sim.info.layer import datalink_config, info_generators
from sim.models.integrate import rk4_step
from sim.models.point_mass import point_mass_rhs
from sim.runner import build_mission, run_scenario
from sim.scenario import load_scenario, parse_scenario, with_overrides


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


def plan_build_s(scn, n_steps: int, repeats: int) -> float:
    """Best wall time of building the datalink delivery plan of ``scn`` (leader -> followers) for n_steps."""
    cfg, _ = datalink_config(scn.datalink)
    best = float("inf")
    for _ in range(repeats):
        rng_loss, rng_lat, _nav = info_generators(scn.scenario.seed)
        t0 = time.perf_counter()
        plan_delivery(cfg, 1, scn.n_followers, n_steps, scn.scenario.dt_s, loss_rng=rng_loss, latency_rng=rng_lat)
        best = min(best, time.perf_counter() - t0)
    return best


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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--n", type=int, default=1000, help="followers in the big-fleet case")
    args = ap.parse_args()

    base_scn = load_scenario()
    mission = build_mission(base_scn)
    for dt in (base_scn.scenario.dt_s, 0.025):
        scn = with_overrides(base_scn, **{"scenario.dt_s": dt, "output.sample_dt_s": 0.05})
        run_scenario(scn, mission=mission)  # warm-up
        walls = [run_scenario(scn, mission=mission).summary.wall_time_s for _ in range(args.repeats)]
        n_steps = int(round(mission.duration_s / dt)) + 1
        base = statistics.median(dynamics_only(scn.n_followers + 1, n_steps, dt) for _ in range(3))
        w = statistics.median(walls)
        tag = "default" if dt == base_scn.scenario.dt_s else "finer"
        print(f"{tag} '{scn.name}' at dt {dt:g} s: {mission.duration_s:.1f} s simulated, {n_steps} steps, 7 UAVs")
        rtf = mission.duration_s / w
        print(f"  full loop     median {w * 1e3:7.1f} ms  -> {rtf:6.0f}x real time  (target >= 200x)")
        print(f"  dynamics only median {base * 1e3:7.1f} ms  -> {mission.duration_s / base:6.0f}x real time")
        print(f"  ratio full / dynamics-only: {w / base:.2f}")

    # issue 10: the same default mission with an active datalink (the ideal link bypasses the information layer)
    links = {
        "100 ms link": {"datalink.latency_ms": 100.0},
        "100 ms link, 10 % loss": {"datalink.latency_ms": 100.0, "datalink.loss_p": 0.1},
        "log-normal, bursty 10 %, nav": {
            "datalink.latency": "lognormal", "datalink.latency_ms": 60.0, "datalink.latency_log_sigma": 0.4,
            "datalink.loss": "gilbert-elliott", "datalink.loss_p": 0.1, "navigation.position_sigma_m": 0.05,
            "navigation.velocity_sigma_mps": 0.02, "navigation.bias_sigma_m": 0.1,
        },
    }
    scns = {"no datalink": base_scn, **{k: with_overrides(base_scn, **v) for k, v in links.items()}}
    walls: dict[str, list[float]] = {k: [] for k in scns}
    for s in scns.values():
        run_scenario(s, mission=mission)  # warm-up
    for _ in range(args.repeats):  # interleaved, so a change of machine load hits every case alike
        for k, s in scns.items():
            walls[k].append(run_scenario(s, mission=mission).summary.wall_time_s)
    ref, ref_min = statistics.median(walls["no datalink"]), min(walls["no datalink"])
    print(f"default mission with a datalink ({args.repeats} interleaved runs; target >= 80 % of the speed; the best"
          " run is the figure least disturbed by other load)")
    for k, w_k in walls.items():
        w, w_min = statistics.median(w_k), min(w_k)
        print(f"  {k:30s} median {w * 1e3:7.1f} ms ({ref / w:6.1%} of no link)  best {w_min * 1e3:7.1f} ms "
              f"-> {mission.duration_s / w_min:5.0f}x real time ({ref_min / w_min:6.1%})")

    big = big_fleet_scenario(args.n, 5.0)
    bm = build_mission(big)
    steps = int(round(5.0 / 0.025)) + 1
    walls = [run_scenario(big, mission=bm).summary.wall_time_s for _ in range(max(1, args.repeats // 2))]
    w = statistics.median(walls)
    base = dynamics_only(args.n + 1, steps, 0.025)
    rate = (args.n + 1) * steps / w
    print(f"fleet of {args.n} followers: {steps} steps")
    print(f"  full loop     {w:6.3f} s -> {rate:,.0f} UAV-steps/s  (target >= 2,000,000)")
    print(f"  dynamics only {base:6.3f} s -> {(args.n + 1) * steps / base:,.0f} UAV-steps/s; ratio {w / base:.2f}")

    # issue 10: the delivery plan of a position-free link is built once before the run (the bursty log-normal link)
    bursty = {k: v for k, v in links["log-normal, bursty 10 %, nav"].items() if k.startswith("datalink.")}
    n_def = int(round(mission.duration_s / base_scn.scenario.dt_s)) + 1
    p_def = plan_build_s(with_overrides(base_scn, **bursty), n_def, args.repeats)
    p_big = plan_build_s(with_overrides(big, **bursty), steps, args.repeats)
    print("delivery plan build (log-normal, bursty 10 % link; best of the repeats)")
    print(f"  default mission ({n_def} steps, {base_scn.n_followers} followers) {p_def * 1e3:7.2f} ms "
          f"({p_def / ref_min:6.2%} of its best no-link run)")
    print(f"  fleet of {args.n} followers ({steps} steps)       {p_big * 1e3:7.2f} ms "
          f"({p_big / w:6.2%} of its no-link run)")


if __name__ == "__main__":
    main()
