"""``formflight guide`` loop cost: latency from telemetry receipt to setpoint sent, and CPU share, 7 vehicles.

Seven ``formflight vehicle serve`` aircraft (one process, JSBSim) on loopback send GLOBAL_POSITION_INT and
ATTITUDE at the guidance rate; the guide (in this process, :class:`sim.mavlink.guide.GuideSession`, ardupilot
profile) flies paper scenario 1 at 20 Hz and at 50 Hz (``scenario.dt_s`` 0.05 / 0.02). Per guidance tick the
latency runs from the start of the socket read that takes the telemetry in to the last setpoint written
(parse 7 x 2-3 messages, state estimates, PPFC, saturation, conversion, encoding, 7 sends). The CPU share is
the guide process's CPU time over the flight's wall time (one core = 100 %). Targets (issue 12): p99 <= 5 ms,
<= 10 % of one core. The host load is printed: the vehicle process and other work share the 2 cores.

Telemetry waits in the socket for up to one guidance period before a tick reads it (a fixed-rate loop); its
age when used is printed too (from the vehicle's time_boot_ms).

    python benchmarks/bench_guide.py [--duration 10]
"""

from __future__ import annotations

import argparse
import os
import socket
import subprocess
import sys
import time

import numpy as np

from sim.mavlink.guide import GuideOptions, GuideSession, guide_config
from sim.scenario import load_scenario, with_overrides

N_UAV = 7


def _free_base(count: int) -> int:
    for _ in range(100):
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("127.0.0.1", 0))
            base = int(s.getsockname()[1])
        try:
            socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(count)]
            for k, t in enumerate(socks):
                t.bind(("127.0.0.1", base + k))
            for t in socks:
                t.close()
            return base
        except OSError:
            continue
    raise RuntimeError("no free UDP port range")


def measure(rate_hz: float, duration_s: float) -> dict[str, float]:
    """One guided flight at ``rate_hz``; latency percentiles [us], CPU share, telemetry age at use [ms]."""
    port = _free_base(N_UAV)
    veh = subprocess.Popen([sys.executable, "-c", "import sys; from sim.cli import main; sys.exit(main())",
                            "vehicle", "serve", "--scenario", "paper_scenario1", "--endpoint",
                            f"udpin:127.0.0.1:{port}", "--count", str(N_UAV), "--start", "setpoint",
                            "--duration", str(duration_s + 30)], stdout=subprocess.DEVNULL,
                           stderr=subprocess.DEVNULL)
    try:
        scn = with_overrides(load_scenario("paper_scenario1"),
                             **{"scenario.dt_s": 1.0 / rate_hz, "output.sample_dt_s": 1.0 / rate_hz,
                                "scenario.duration_s": duration_s})
        eps = [f"udpout:127.0.0.1:{port + k}" for k in range(N_UAV)]
        session = GuideSession(scn, eps, guide_config(scn, "ardupilot", 1), GuideOptions(heartbeat_timeout_s=30.0))
        try:
            session.preflight()
            load0 = os.getloadavg()[0]
            rep = session.fly()
        finally:
            session.close()
        lat = np.asarray(session.latency_s) * 1e6
        age = rep.run.result.extra["telemetry_age_s"] * 1e3
        return {"p50_us": float(np.percentile(lat, 50)), "p99_us": float(np.percentile(lat, 99)),
                "max_us": float(lat.max()), "cpu_pct": 100.0 * float(rep.guide["cpu_share"]),
                "age_p50_ms": float(np.percentile(age, 50)), "age_p99_ms": float(np.percentile(age, 99)),
                "ticks": float(lat.size), "late": float(rep.guide["late_ticks"]), "load": load0,
                "formed": float(rep.run.summary.formation_time_s or float("nan"))}
    finally:
        veh.terminate()
        veh.wait(10)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=10.0, help="guided seconds per rate")
    args = ap.parse_args()
    print(f"guide loop, {N_UAV} vehicles (vehicle serve, JSBSim, loopback), ardupilot profile, "
          f"{args.duration:g} s per rate; target p99 <= 5000 us, CPU <= 10 % of one core")
    print(f"{'rate':>6} {'ticks':>6} {'p50 us':>8} {'p99 us':>8} {'max us':>8} {'CPU %':>6} {'age p50 ms':>11} "
          f"{'age p99 ms':>11} {'late':>5} {'load':>5}")
    for hz in (20.0, 50.0):
        r = measure(hz, args.duration)
        print(f"{hz:>4g}Hz {r['ticks']:>6.0f} {r['p50_us']:>8.0f} {r['p99_us']:>8.0f} {r['max_us']:>8.0f} "
              f"{r['cpu_pct']:>6.1f} {r['age_p50_ms']:>11.1f} {r['age_p99_ms']:>11.1f} {r['late']:>5.0f} "
              f"{r['load']:>5.2f}")
        time.sleep(1.0)


if __name__ == "__main__":
    main()
