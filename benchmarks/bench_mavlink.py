"""MAVLink adapter speed: pack/send throughput, CPU share of a paced 7 UAV x 50 Hz stream, pacing jitter.

Run: ``python benchmarks/bench_mavlink.py [--seconds 10]``. Prints figures and ratios against baselines
measured in the same process (a bare ``socket.sendto`` of a pre-packed buffer; pymavlink's own encode+pack).
"""

from __future__ import annotations

import argparse
import socket
import time

import numpy as np

from sim.frames import GeoOrigin
from sim.mavlink import MavlinkConfig, SetpointBatch, convert
from sim.mavlink._pymav import mavlink
from sim.mavlink.encode import iter_tick_packets, make_encoders
from sim.mavlink.stream import FormationStreamer
from sim.state import PSI, THETA, V

ORIGIN = GeoOrigin(47.397742, 8.545594, 0.0)
KEY = bytes(range(32))


def formation(n: int, duration_s: float, dt: float = 0.025) -> SetpointBatch:
    """A manoeuvring n-UAV formation sampled every dt (like a run's arrays)."""
    t = np.arange(int(round(duration_s / dt)) + 1) * dt
    T = t.size
    x = np.zeros((T, n, 6))
    x[..., 0] = 40.0 * t[:, None] - 30.0 * np.arange(n)
    x[..., 1] = 100.0
    x[..., V] = 40.0
    x[..., THETA] = 0.02 * np.sin(t)[:, None]
    x[..., PSI] = 0.2 * np.sin(0.3 * t)[:, None]
    u = np.zeros((T, n, 3))
    u[..., 1] = 9.8 + np.cos(t)[:, None]
    u[..., 2] = 5.0 * np.sin(t)[:, None]
    v = np.zeros((T, n, 3))
    v[..., 0] = 40.0
    return SetpointBatch(t, x, u, x[..., :3].copy(), v)


def sink_socket() -> tuple[socket.socket, str]:
    """A bound loopback UDP socket nobody reads (the kernel drops overflow; the sender's cost is the same)."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    return s, f"udpout:127.0.0.1:{s.getsockname()[1]}"


def rate(fn, n: int) -> float:  # type: ignore[no-untyped-def]
    """Calls per second of fn over n calls (best of 3)."""
    best = float("inf")
    for _ in range(3):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        best = min(best, time.perf_counter() - t0)
    return n / best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=10.0, help="length of the paced real-time window [s]")
    ap.add_argument("--n-uav", type=int, default=7)
    ap.add_argument("--rate-hz", type=float, default=50.0)
    args = ap.parse_args()
    n = args.n_uav

    print("== pack / send throughput (single thread) ==")
    rx, ep = sink_socket()
    addr = rx.getsockname()
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=191)
    msg = mav.set_attitude_target_encode(0, 1, 1, 7, [1.0, 0.0, 0.0, 0.0], 0, 0, 0, 0.5)
    pre = msg.pack(mav)
    base_send = rate(lambda: tx.sendto(pre, addr), 20000)
    base_pack = rate(lambda: msg.pack(mav), 20000)
    enc_pack = rate(
        lambda: mav.set_attitude_target_encode(0, 1, 1, 7, [1.0, 0.0, 0.0, 0.0], 0, 0, 0, 0.5).pack(mav),
        20000,
    )
    mav_s = mavlink.MAVLink(None, srcSystem=1, srcComponent=191)
    mav_s.signing.secret_key, mav_s.signing.sign_outgoing = KEY, True
    signed_pack = rate(lambda: msg.pack(mav_s), 20000)
    print(f"baseline socket.sendto (pre-packed 51 B):  {base_send:10.0f} msg/s")
    print(f"pymavlink pack() unsigned / signed:        {base_pack:10.0f} / {signed_pack:.0f} msg/s")
    print(f"pymavlink encode+pack unsigned:            {enc_pack:10.0f} msg/s")

    for prof in ("ardupilot", "px4", "raw"):
        for key in (None, KEY):
            cfg = MavlinkConfig(profile=prof, rate_hz=args.rate_hz)
            batch = formation(n, 20.0)
            batch = SetpointBatch.from_arrays(
                batch.t_s, batch.x, batch.u_mps2, batch.p_des_m, batch.v_des_mps, args.rate_hz
            )
            t0 = time.perf_counter()
            conv = convert(batch, cfg, ORIGIN)
            t_conv = time.perf_counter() - t0
            encs = make_encoders(cfg, n, key)
            t0 = time.perf_counter()
            n_msg = 0
            for k in range(batch.n_samples):
                for pkt in iter_tick_packets(conv, k, encs, cfg, k * 20, k % 50 == 0):
                    tx.sendto(pkt.buf, addr)
                    n_msg += 1
            dt = time.perf_counter() - t0
            print(
                f"adapter {prof:9s} {'signed  ' if key else 'unsigned'}: convert "
                f"{t_conv / batch.n_samples * 1e6:6.1f} us/tick ({n} UAVs), encode+pack+send "
                f"{n_msg / dt:8.0f} msg/s = {n_msg / dt / base_send:.2f} x bare sendto"
            )
    tx.close()

    print("\n== live sink (MavlinkSink.send per 40 Hz guidance step, unpaced, 25 Hz stream) ==")
    from sim.mavlink import MavlinkSink
    from sim.state import SetpointFrame

    b = formation(n, 20.0)
    frames = [
        SetpointFrame(float(b.t_s[k]), b.x[k], b.u_mps2[k], b.p_des_m[k], b.v_des_mps[k])
        for k in range(b.n_samples)
    ]
    for prof in ("ardupilot", "raw"):
        sink = MavlinkSink(ep, ORIGIN, n, MavlinkConfig(profile=prof), speed=None)
        c0 = time.process_time()
        for f in frames:
            sink.send(f)
        cpu = time.process_time() - c0
        sink.close()
        print(
            f"{prof:9s}: {cpu / len(frames) * 1e6:6.1f} us CPU per guidance step ({sink.report.ticks} of "
            f"{len(frames)} steps streamed) = {100 * cpu / b.t_s[-1]:.2f} % of one core at real time"
        )

    print(f"\n== paced stream: {n} UAVs x {args.rate_hz:g} Hz, real time, {args.seconds:g} s window ==")
    for prof, key in (("ardupilot", None), ("ardupilot", KEY), ("raw", KEY)):
        cfg = MavlinkConfig(profile=prof, rate_hz=args.rate_hz)
        b = formation(n, args.seconds)
        b = SetpointBatch.from_arrays(b.t_s, b.x, b.u_mps2, b.p_des_m, b.v_des_mps, args.rate_hz)
        fs = FormationStreamer([ep], cfg, ORIGIN, n, key=key)
        w0, c0 = time.perf_counter(), time.process_time()
        rep = fs.stream(b, speed=1.0)
        wall, cpu = time.perf_counter() - w0, time.process_time() - c0
        fs.close()
        p50, p99, mx = rep.jitter_us()
        msg_rate = rep.packets / wall
        print(
            f"{prof:9s} {'signed  ' if key else 'unsigned'}: {rep.packets} packets in {wall:.2f} s "
            f"({msg_rate:.0f} msg/s), CPU {100 * cpu / wall:.2f} % of one core (target <= 5 %), "
            f"tick lateness p50 {p50:.0f} us, p99 {p99:.0f} us, max {mx:.0f} us, late ticks {rep.late_ticks}"
        )
    rx.close()


if __name__ == "__main__":
    main()
