"""Benchmark: JSBSim's cost per aircraft and physics tick in CPU instructions (valgrind), bare and with the system.

Wall-time ratios on this shared 2-core machine drift by 30-50 % with the other jobs' load; an instruction count
hardly does (about 1 % between runs). Under ``valgrind --tool=callgrind`` counting only inside
``FGFDMExec::Run()``, this flies the fleet of bench_jsbsim.py (7 x formflight_uav at 120 Hz) for ``--ticks``
ticks more than a short warm-up run (set-up, trim and the warm-up cancel), once bare (controls at trim) and once
with the generated autopilot system on at each ``--autopilot-hz``, and prints instructions per aircraft-tick and
the ratio to bare: the system's own share of issue 14's 1.3x budget, whatever the load. ``--step`` also counts
every instruction of the process (Python's included) for one guidance step of JsbsimFleetModel.step (system at
120 Hz, 0.05 s, the default map's terrain under the aircraft) and for its parts: JSBSim with the system (commands
and due flags written, the state and the controls read back after each aircraft's ticks), the terrain feed's
height query, the compiled readout (state and telemetry columns from those reads), and the rest, in
units of bare stepping of the same 6 ticks (the compiled terrain query built for a generic CPU, see _CHILD_ENV).
Instructions are not time (cache misses, branches): bench_jsbsim.py
--mission stays the measure of the target; this one tells whether a change made the work smaller.

Run:  python benchmarks/bench_jsbsim_instructions.py [--ticks 480] [--autopilot-hz 120 30] [--step]
Needs valgrind on PATH (exit 2 otherwise). Takes ~1 min per variant (valgrind runs ~50x slower).
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

N_UAV = 7  # bench_jsbsim.N_UAV (imported in the child only: the parent needs no JSBSim)
_TOTALS = re.compile(r"^totals:\s+(\d+)", re.M)


#: the parts of one guidance step that --step counts (child modes), and what they are
STEP_PARTS = (("step", "JsbsimFleetModel.step"), ("loop", "JSBSim with the system, the reads"),
              ("ground", "terrain feed (height query)"), ("read", "compiled readout"))
_STEP_DT_S = 0.05


def _child(kind: str, autopilot_hz: float, ticks: int) -> None:
    """Build the fleet, then repeat the counted part: ticks physics ticks on every aircraft (kind python/system)
    or ticks repetitions of one part of a guidance step (kind step/loop/ground/read, system at autopilot_hz).
    """
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import gc

    import bench_jsbsim
    import numpy as np

    # as the runner flies (sim.runner.gc_paused): a full collection traverses every object of the process, tens of
    # millions of instructions that one of a difference's two children pays and the other may not
    gc.disable()

    from sim.runner import ground_height_fn
    from sim.scenario import load_scenario

    fleet_kind = kind if kind in ("python", "system") else "system"
    m, _ = bench_jsbsim._fleet("formflight_uav", autopilot_hz, fleet_kind)
    if kind == "python":
        runs = [f.run for f in m._fdms]
        for _ in range(ticks):
            for run in runs:
                run()
        return
    if kind == "system":  # the fleet's own tick loop (due flags set on the ticks due), trim commands
        bench_jsbsim.system_run(m, ticks / m.physics_hz)
        return
    m.terrain_height_m = ground_height_fn(load_scenario(None))  # the runner's query (compiled on its default path)
    u = np.tile([0.0, bench_jsbsim.G, 0.0], (N_UAV, 1))
    u_rows, n_sub = u.tolist(), round(_STEP_DT_S * m.physics_hz)
    tick = [0]

    def loop() -> None:  # the fleet's tick loop with its due flags, the phase advancing as in step()
        m._step_system(u_rows, n_sub, tick[0])
        tick[0] += n_sub

    raw = m._step_system(u_rows, n_sub, 0)  # a step's reads, for the readout alone
    part = {"step": lambda: m.step(u, _STEP_DT_S), "loop": loop, "ground": lambda: m._ground_asl_ft(*m._xz),
            "read": lambda: m._readout(raw, 1.0 / _STEP_DT_S)}[kind]
    for _ in range(ticks):
        part()


def _count(kind: str, autopilot_hz: float, ticks: int, tmp: Path) -> int:
    """Instructions inside FGFDMExec::Run() (kind python/system) or of the whole process (a step part)."""
    out = tmp / f"callgrind-{kind}-{autopilot_hz:g}-{ticks}.out"
    only_run = ["--toggle-collect=JSBSim::FGFDMExec::Run()"] if kind in ("python", "system") else []
    cmd = ["valgrind", "--tool=callgrind", *only_run,
           f"--callgrind-out-file={out}", sys.executable, __file__, "--child", kind, f"{autopilot_hz:g}", str(ticks)]
    done = subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, check=False,
                          env=_CHILD_ENV)
    if done.returncode != 0 or not out.exists():
        tail = done.stderr.strip().splitlines()[-1:] or ["no output"]
        raise SystemExit(f"bench_jsbsim_instructions: valgrind run of {kind} failed: {tail[0]}")
    found = _TOTALS.search(out.read_text())
    out.unlink()
    if found is None:
        raise SystemExit(f"bench_jsbsim_instructions: no totals line in callgrind's output for {kind}")
    return int(found.group(1))


#: the children's environment: numba compiles for a generic CPU (valgrind's emulated CPU lacks the host's
#: features, so the host's cached kernels would miss and compile inside the count, in a number of instructions
#: that differs from run to run); :func:`_fill_kernel_cache` fills that cache natively first
_CHILD_ENV = {**os.environ, "NUMBA_CPU_NAME": "generic"}


def _fill_kernel_cache() -> None:
    """Load (compiling if needed) the compiled parts a step child uses, outside valgrind, for the children."""
    subprocess.run([sys.executable, __file__, "--child", "step", "120", "1"], check=True, env=_CHILD_ENV,
                   stdout=subprocess.DEVNULL)


#: repetitions flown in both counts of a difference (first calls' one-off costs cancel with the set-up's)
_WARM = 6


def per_rep(kind: str, autopilot_hz: float, reps: int, tmp: Path) -> float:
    """Instructions per repetition of a child's counted part: reps + _WARM repetitions minus _WARM."""
    return (_count(kind, autopilot_hz, reps + _WARM, tmp) - _count(kind, autopilot_hz, _WARM, tmp)) / reps


def per_tick(kind: str, autopilot_hz: float, ticks: int, tmp: Path) -> float:
    """Instructions per aircraft-tick of run() (set-up, trim and the first ticks cancel)."""
    return per_rep(kind, autopilot_hz, ticks, tmp) / N_UAV


def main() -> None:
    if len(sys.argv) == 5 and sys.argv[1] == "--child":
        _child(sys.argv[2], float(sys.argv[3]), int(sys.argv[4]))
        return
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ticks", type=int, default=480, help="physics ticks counted per variant (default 480; "
                    "--step counts a sixth as many guidance steps per part)")
    ap.add_argument("--autopilot-hz", type=float, nargs="*", default=[120.0])
    ap.add_argument("--step", action="store_true", help="also count one guidance step of the fleet and its parts")
    args = ap.parse_args()
    if args.ticks < 1:
        ap.exit(2, f"bench_jsbsim_instructions: --ticks={args.ticks} must be >= 1\n")
    if shutil.which("valgrind") is None:
        ap.exit(2, "bench_jsbsim_instructions: valgrind is not on PATH; install it (apt-get install valgrind)\n")
    print(f"{N_UAV} x formflight_uav at 120 Hz, {args.ticks} ticks counted per variant, instructions inside "
          f"FGFDMExec::Run() (valgrind callgrind; independent of the load, {os.cpu_count()} cores)")
    with tempfile.TemporaryDirectory(prefix="ff-callgrind-") as d:
        tmp = Path(d)
        bare = per_tick("python", 120.0, args.ticks, tmp)
        print(f"{'bare JSBSim run()':<34}{bare:>10.0f} instructions per aircraft-tick")
        for hz in args.autopilot_hz:
            s = per_tick("system", hz, args.ticks, tmp)
            print(f"{f'with the system at {hz:g} Hz':<34}{s:>10.0f} instructions per aircraft-tick, "
                  f"{s / bare:.3f}x bare (the system: +{s - bare:.0f})")
        if args.step:
            reps = max(1, args.ticks // 6)  # guidance steps counted per part
            _fill_kernel_cache()
            bare_step = bare * N_UAV * round(_STEP_DT_S * 120.0)
            # the cheap parts (~1e5 instructions each) repeated 20x more: the process's own count varies by ~1e7
            # between runs (imports, numba's loading), more than 80 repetitions of them
            counts = {k: per_rep(k, 120.0, reps * (1 if k in ("step", "loop") else 20), tmp) for k, _ in STEP_PARTS}
            rest = counts["step"] - counts["loop"] - counts["ground"] - counts["read"]
            print(f"one {_STEP_DT_S:g} s guidance step (system at 120 Hz, {reps} steps counted; bare JSBSim "
                  f"{bare_step:.0f} instructions = 1):")
            for k, what in STEP_PARTS:
                print(f"  {what:<34}{counts[k]:>10.0f} instructions, {counts[k] / bare_step:.3f}")
            print(f"  {'the rest of step()':<34}{rest:>10.0f} instructions, {rest / bare_step:.3f}")


if __name__ == "__main__":
    main()
