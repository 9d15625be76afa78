"""Campaign engine speed: cases per hour on 1 and 2 Dask workers, parallel efficiency, per-case overhead.

The baseline, measured in the same process, is the runner called in a plain loop on the same cases
(``run_case`` without Dask). Reported per model (point-mass, JSBSim 6-DOF):

- cases/hour on 1 and on 2 workers (wall time of ``run_campaign``, cluster start-up excluded and reported apart);
- parallel efficiency = (cases/hour on 2 workers) / (2 x cases/hour on 1 worker);
- per-case overhead of the engine = (1-worker time - plain-loop time) / plain-loop time;
- the same on 1 worker with one case per Dask task (``batch=1``, the engine's granularity before batching).

Targets (issue 9): efficiency >= 85 % for 6-DOF cases on a 2-core machine; overhead <= 5 %. The machine's load
while measuring is printed (os.getloadavg) because both figures degrade when other work shares the cores.

    python benchmarks/bench_campaign.py [--cases 24] [--jsbsim-cases 16]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

from sim.experiments.campaign.engine import CaseTask, dask_client, run_campaign, run_case
from sim.experiments.campaign.spec import CampaignPlan, parse_campaign


def make_plan(model: str, n_cases: int, duration_s: float) -> CampaignPlan:
    """Paper scenario 1 with a random initial spread (and, on 6-DOF, a random wind), n cases."""
    random: dict[str, object] = {"followers.initial_sigma_m": {"dist": "uniform", "low": 0.0, "high": 3.0}}
    if model == "jsbsim":
        random["jsbsim.wind_ned_mps"] = {"dist": "wind", "speed_mps": [0.0, 6.0]}
    return parse_campaign({
        "campaign": {"name": f"bench-{model}", "scenario": "paper_scenario1", "model": model, "seed": 1,
                     "samples": n_cases},
        "grid": {"scenario.duration_s": [duration_s]},
        "random": random,
    }, source="bench")


def plain_loop_s(plan: CampaignPlan) -> float:
    """The baseline: every case through the same task function, in this process, one after the other."""
    base = plan.base.model_dump(mode="python")
    t0 = time.perf_counter()
    for c in plan.cases:
        res = run_case(base, CaseTask(c, plan.model, None, None))
        assert res.summary is not None, res.detail
    return time.perf_counter() - t0


def engine_s(plan: CampaignPlan, workers: int, batch: int | None = None) -> tuple[float, float]:
    """(cluster start-up s, wall time of the whole campaign s: tasks, Parquet writes and merge, campaign.json)."""
    t0 = time.perf_counter()
    with dask_client(workers, None) as client:
        startup = time.perf_counter() - t0
        warm = make_plan(plan.model, workers, 2.0)  # import the simulator on every worker first
        with tempfile.TemporaryDirectory() as tmp:
            run_campaign(warm, Path(tmp) / "w", client=client, echo=lambda s: None)
            t1 = time.perf_counter()
            counts = run_campaign(plan, Path(tmp) / "c", client=client, echo=lambda s: None, batch=batch)
            wall = time.perf_counter() - t1
    assert counts.failed == 0
    return startup, wall


def bench(model: str, n_cases: int, duration_s: float) -> None:
    """Print the figures for one model."""
    plan = make_plan(model, n_cases, duration_s)
    run_case(plan.base.model_dump(mode="python"), CaseTask(plan.cases[0], plan.model, None, None))  # warm-up
    loop = plain_loop_s(plan)
    start1, one = engine_s(plan, 1)
    start2, two = engine_s(plan, 2)
    _, single = engine_s(plan, 1, batch=1)
    per_h = 3600.0 * n_cases
    eff = (per_h / two) / (2 * per_h / one)
    overhead = (one - loop) / loop
    print(f"{model}: {n_cases} cases of {duration_s:g} s simulated (paper scenario 1, 7 UAVs)")
    print(f"  plain loop      {loop:7.2f} s  {per_h / loop:9.0f} cases/h  ({1000 * loop / n_cases:.0f} ms/case)")
    print(f"  1 Dask worker   {one:7.2f} s  {per_h / one:9.0f} cases/h  (cluster start {start1:.1f} s apart)")
    print(f"  2 Dask workers  {two:7.2f} s  {per_h / two:9.0f} cases/h  (cluster start {start2:.1f} s apart)")
    print(f"  1 worker, 1 case per task {single:5.2f} s  {per_h / single:9.0f} cases/h  "
          f"(overhead {1000 * (single - loop) / n_cases:+.1f} ms/case)")
    print(f"  parallel efficiency {100 * eff:.0f} %   engine overhead per case {100 * overhead:+.1f} % "
          f"({1000 * (one - loop) / n_cases:+.1f} ms/case)")


def main() -> None:
    """Run both models."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=24, help="point-mass cases")
    ap.add_argument("--jsbsim-cases", type=int, default=16, help="6-DOF cases (0: point-mass only)")
    args = ap.parse_args()
    print(f"load average before: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    if args.cases > 0:
        bench("point-mass", args.cases, 30.0)
    if args.jsbsim_cases > 0:
        bench("jsbsim", args.jsbsim_cases, 30.0)
    print(f"load average after: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
