"""Benchmark: JSBSim's cost per aircraft and physics tick in CPU instructions (valgrind), bare and with the system.

Wall-time ratios on this shared 2-core machine drift by 30-50 % with the other jobs' load; an instruction count
does not. Under ``valgrind --tool=callgrind`` counting only inside ``FGFDMExec::Run()``, this flies the fleet of
bench_jsbsim.py (7 x formflight_uav at 120 Hz) for ``--ticks`` ticks and for none (set-up and trim, subtracted),
once bare (controls at trim) and once with the generated autopilot system on at each ``--autopilot-hz``, and
prints instructions per aircraft-tick and the ratio to bare: the system's own share of issue 14's 1.3x budget,
whatever the load. Instructions are not time (cache misses, branches): bench_jsbsim.py --mission stays the
measure of the target; this one tells whether a change to the system made it cheaper.

Run:  python benchmarks/bench_jsbsim_instructions.py [--ticks 240] [--autopilot-hz 120 30]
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


def _child(kind: str, autopilot_hz: float, ticks: int) -> None:
    """Build the fleet, then call run() ticks times on every aircraft (the counted part)."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import bench_jsbsim

    m, _ = bench_jsbsim._fleet("formflight_uav", autopilot_hz, kind)
    runs = [f.run for f in m._fdms]
    for _ in range(ticks):
        for run in runs:
            run()


def _count(kind: str, autopilot_hz: float, ticks: int, tmp: Path) -> int:
    """Instructions inside FGFDMExec::Run() of one child run."""
    out = tmp / f"callgrind-{kind}-{autopilot_hz:g}-{ticks}.out"
    cmd = ["valgrind", "--tool=callgrind", "--toggle-collect=JSBSim::FGFDMExec::Run()",
           f"--callgrind-out-file={out}", sys.executable, __file__, "--child", kind, f"{autopilot_hz:g}", str(ticks)]
    done = subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, check=False)
    if done.returncode != 0 or not out.exists():
        tail = done.stderr.strip().splitlines()[-1:] or ["no output"]
        raise SystemExit(f"bench_jsbsim_instructions: valgrind run of {kind} failed: {tail[0]}")
    found = _TOTALS.search(out.read_text())
    out.unlink()
    if found is None:
        raise SystemExit(f"bench_jsbsim_instructions: no totals line in callgrind's output for {kind}")
    return int(found.group(1))


def per_tick(kind: str, autopilot_hz: float, ticks: int, tmp: Path) -> float:
    """Instructions per aircraft-tick of run(): ticks ticks minus none (set-up and trim cancel)."""
    return (_count(kind, autopilot_hz, ticks, tmp) - _count(kind, autopilot_hz, 0, tmp)) / (ticks * N_UAV)


def main() -> None:
    if len(sys.argv) == 5 and sys.argv[1] == "--child":
        _child(sys.argv[2], float(sys.argv[3]), int(sys.argv[4]))
        return
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ticks", type=int, default=240, help="physics ticks counted per variant (default 240)")
    ap.add_argument("--autopilot-hz", type=float, nargs="*", default=[120.0])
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


if __name__ == "__main__":
    main()
