"""``formflight guide`` against ``formflight vehicle serve`` on loopback (issue 12).

Every test is bounded: the vehicle processes get a wall-time ``--duration`` and are killed at teardown; guided
flights are short versions of paper scenario 1 (real-time paced, 4..12 s of flight).
"""

from __future__ import annotations

import json
import math
import os
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("jsbsim")
pytest.importorskip("pymavlink")

SCENARIO = "paper_scenario1"
N_UAV = 7
EXE = [sys.executable, "-c", "import sys; from sim.cli import main; sys.exit(main())"]


def _free_base(count: int) -> int:
    """A base port with ``count`` consecutive free UDP ports on 127.0.0.1."""
    for _ in range(200):
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("127.0.0.1", 0))
            base = s.getsockname()[1]
        if base + count > 65000:
            continue
        socks = []
        try:
            for k in range(count):
                t = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(t)
                t.bind(("127.0.0.1", base + k))
            return base
        except OSError:
            continue
        finally:
            for t in socks:
                t.close()
    raise RuntimeError("no free UDP port range")


class Vehicles:
    """``formflight vehicle serve`` processes, killed at teardown."""

    def __init__(self) -> None:
        self.procs: list[subprocess.Popen[str]] = []

    def start(self, port: int, *args: str, sysid: int = 1, count: int = N_UAV, duration_s: float = 40.0,
              row: int = 0) -> subprocess.Popen[str]:
        cmd = [*EXE, "vehicle", "serve", "--scenario", SCENARIO, "--endpoint", f"udpin:127.0.0.1:{port}",
               "--sysid", str(sysid), "--count", str(count), "--row", str(row), "--duration", str(duration_s),
               *args]
        p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                             env={**os.environ, "PYTHONUNBUFFERED": "1"})
        self.procs.append(p)
        return p

    def stop(self) -> list[str]:
        errs = []
        for p in self.procs:
            if p.poll() is None:
                p.terminate()
            try:
                _, err = p.communicate(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
                _, err = p.communicate()
            errs.append(err)
        return errs


@pytest.fixture
def vehicles() -> Iterator[Vehicles]:
    v = Vehicles()
    yield v
    v.stop()


#: how long guide waits for the vehicles' first HEARTBEAT: they start with it, and under a loaded 2-core machine
#: loading JSBSim and trimming N_UAV aircraft has taken more than guide's 10 s default (the tests are not about it)
VEHICLE_START_S = "30"


def _guide(port: int, out: Path, *args: str, timeout_s: float = 60.0,
           n: int = N_UAV) -> subprocess.CompletedProcess[str]:
    eps = [a for k in range(n) for a in ("--vehicle", f"udpout:127.0.0.1:{port + k}")]
    wait = () if "--heartbeat-timeout" in args else ("--heartbeat-timeout", VEHICLE_START_S)
    return subprocess.run([*EXE, "guide", SCENARIO, *eps, "--out", str(out), "--no-figures", *wait, *args],
                          capture_output=True, text=True, timeout=timeout_s)


def _run_jsbsim(tmp: Path, duration_s: float) -> dict:
    r = subprocess.run([*EXE, "run", SCENARIO, "--model", "jsbsim", "--duration", str(duration_s), "--out",
                        str(tmp / "sim"), "--no-figures"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    return json.loads((tmp / "sim" / "summary.json").read_text())


#: guided flight vs ``formflight run --model jsbsim`` of the same scenario. The differences come from the loop:
#: the guide sees 20 Hz telemetry 0-100 ms old (dead-reckoned), attitude setpoints instead of the
#: acceleration commands (the vehicle inverts the AttitudeMapping; the GUIDED_CHANGE_SPEED/ALTITUDE channels
#: are not flown while the attitude axes are fresh), 1 cm/s and 1e-7 deg quantisation, and the scheduling of
#: two processes on a shared host.
TOL_FORMED_S = 1.5
TOL_SEPARATION_M = 3.0
TOL_CLEARANCE_M = 3.0
MAX_BOUND_VIOLATION_M = 2.5  # half the 6-DOF envelope tolerance of [requirements] (5 m)


def _close_to_run(guided: dict, sim: dict) -> None:
    assert guided["formation_time_s"] is not None
    assert abs(guided["formation_time_s"] - sim["formation_time_s"]) <= TOL_FORMED_S, (guided, sim)
    assert abs(guided["min_separation_m"] - sim["min_separation_m"]) <= TOL_SEPARATION_M
    assert abs(guided["min_terrain_clearance_m"] - sim["min_terrain_clearance_m"]) <= TOL_CLEARANCE_M
    assert guided["max_bound_violation_m"] <= MAX_BOUND_VIOLATION_M


def test_ardupilot_formation_matches_run(tmp_path: Path, vehicles: Vehicles) -> None:
    """7 ArduPlane-GUIDED vehicles: every formation formed by its deadline, safety distance kept, metrics near run."""
    duration = 12.0
    port = _free_base(N_UAV)
    vehicles.start(port, "--start", "setpoint")
    r = _guide(port, tmp_path / "g", "--profile", "ardupilot", "--duration", str(duration))
    assert r.returncode == 0, r.stderr + r.stdout
    s = json.loads((tmp_path / "g" / "summary.json").read_text())
    assert s["requirements_met"] is True
    assert s["requirements"]["formed_by_deadline"] and s["requirements"]["safety_distance_kept"]
    assert s["model"] == "mavlink-ardupilot" and s["guide"]["events"] == []
    # --start setpoint: the leader waited at the start (a few m: its frozen state reports 40 m/s, dead-reckoned)
    assert s["guide"]["leader_start_offset_m"] < 5.0
    ticks = [v["setpoint_ticks"] for v in s["guide"]["vehicles"]]
    assert ticks == [ticks[0]] * N_UAV and ticks[0] > 200
    assert all(v["mode"] == "guided" and v["telemetry_hz_measured"] >= 12 for v in s["guide"]["vehicles"])
    head = (tmp_path / "g" / "timeseries.csv").read_text().splitlines()[0].split(",")
    assert "telemetry_age_s" in head
    _close_to_run(s, _run_jsbsim(tmp_path, duration))


def test_raw_profile_on_offboard_vehicles(tmp_path: Path, vehicles: Vehicles) -> None:
    """The raw profile (position, velocity, kinematic acceleration) flown by PX4-OFFBOARD peers forms too."""
    duration = 12.0
    port = _free_base(N_UAV)
    vehicles.start(port, "--start", "setpoint", "--mode", "offboard")
    r = _guide(port, tmp_path / "g", "--profile", "raw", "--duration", str(duration))
    assert r.returncode == 0, r.stderr + r.stdout
    s = json.loads((tmp_path / "g" / "summary.json").read_text())
    assert s["requirements_met"] is True
    assert s["guide"]["stream"]["by_type"]["SET_POSITION_TARGET_LOCAL_NED"] > 200 * N_UAV
    assert all(v["autopilot"] == "px4" and v["mode"] == "offboard" for v in s["guide"]["vehicles"])
    _close_to_run(s, _run_jsbsim(tmp_path, duration))


def test_telemetry_loss_stops_guidance_to_that_vehicle(tmp_path: Path, vehicles: Vehicles) -> None:
    """Vehicle 6's process ends mid-flight: its setpoints stop within the timeout, the others go on, event logged."""
    port = _free_base(N_UAV)
    vehicles.start(port, "--start", "setpoint", count=6)
    lone = vehicles.start(port + 6, "--start", "setpoint", sysid=7, count=1, row=6, duration_s=8.0)
    timeout = 0.5
    r = _guide(port, tmp_path / "g", "--profile", "ardupilot", "--duration", "9", "--telemetry-timeout",
               str(timeout))
    assert lone.poll() is not None  # it really ended during the flight
    s = json.loads((tmp_path / "g" / "summary.json").read_text())
    assert r.returncode in (0, 3), r.stderr
    ev = [e for e in s["guide"]["events"] if e["kind"] == "telemetry_lost"]
    assert [e["sysid"] for e in ev] == [7]
    v = {x["sysid"]: x for x in s["guide"]["vehicles"]}
    assert v[7]["withheld_ticks"] > 0 and all(v[k]["withheld_ticks"] == 0 for k in range(1, 7))
    # setpoints to sysid 7 stopped within the timeout of its last telemetry; the others got every tick
    from sim.results import load_result

    res = load_result(tmp_path / "g")
    age, sent = res.extra["telemetry_age_s"], res.extra["setpoint_sent"]
    assert ev[0]["t_s"] > 1.0 and res.t_s[-1] == pytest.approx(9.0)  # mid-flight, and the flight went on
    assert not np.any((age[:, 6] > timeout) & (sent[:, 6] > 0))
    assert sent[-1, 6] == 0 and np.all(sent[:, :6] == 1)
    assert (age[:, 6] > timeout).sum() > 20  # it really was lost for a while


def test_wrong_mode_reported_before_guidance(tmp_path: Path, vehicles: Vehicles) -> None:
    """Vehicles in AUTO: guide says what to do, exits 1, sends no setpoints, writes nothing; --set-mode fixes it."""
    port = _free_base(N_UAV)
    vehicles.start(port, "--start", "setpoint", "--mode", "auto", "--ignore-message-interval", duration_s=25.0)
    r = _guide(port, tmp_path / "g", "--profile", "ardupilot", "--duration", "2")
    assert r.returncode == 1, r.stderr
    assert "is in AUTO, not GUIDED" in r.stderr and "--set-mode" in r.stderr
    assert "did not honour MAV_CMD_SET_MESSAGE_INTERVAL" in r.stderr
    assert not (tmp_path / "g").exists()
    r2 = _guide(port, tmp_path / "g2", "--profile", "ardupilot", "--duration", "2", "--set-mode")
    assert r2.returncode in (0, 3), r2.stderr
    s = json.loads((tmp_path / "g2" / "summary.json").read_text())
    assert sum(e["kind"] == "mode_set" for e in s["guide"]["events"]) == N_UAV
    assert all(v["mode"] == "guided" for v in s["guide"]["vehicles"])
    errs = vehicles.stop()
    # the first guide sent no setpoint: all the accepted ones came after --set-mode
    assert "0 ignored" in errs[0]


def test_px4_set_mode_streams_first(tmp_path: Path, vehicles: Vehicles) -> None:
    """PX4 in LOITER: --set-mode streams setpoints before DO_SET_MODE (PX4 refuses OFFBOARD otherwise)."""
    port = _free_base(N_UAV)
    vehicles.start(port, "--start", "setpoint", "--mode", "loiter", "--autopilot", "px4", duration_s=25.0)
    r = _guide(port, tmp_path / "g", "--profile", "px4", "--duration", "2")
    assert r.returncode == 1 and "is in LOITER, not OFFBOARD" in r.stderr and "streams" in r.stderr
    r2 = _guide(port, tmp_path / "g2", "--profile", "px4", "--duration", "2", "--set-mode")
    assert r2.returncode in (0, 3), r2.stderr
    s = json.loads((tmp_path / "g2" / "summary.json").read_text())
    assert all(v["mode"] == "offboard" for v in s["guide"]["vehicles"])
    assert s["guide"]["stream"]["by_type"]["SET_POSITION_TARGET_GLOBAL_INT"] > 0


def test_signed_link_right_key_flies(tmp_path: Path, vehicles: Vehicles) -> None:
    """Both sides signed with the same key: heartbeats, telemetry and setpoints are accepted."""
    key = tmp_path / "key.bin"
    key.write_bytes(bytes(range(32)))
    port = _free_base(N_UAV)
    vehicles.start(port, "--start", "setpoint", "--signing-key", str(key), duration_s=20.0)
    r = _guide(port, tmp_path / "g", "--profile", "ardupilot", "--duration", "3", "--signing-key", str(key))
    assert r.returncode in (0, 3), r.stderr
    s = json.loads((tmp_path / "g" / "summary.json").read_text())
    assert s["guide"]["stream"]["rx_bad_signature"] == 0 and s["guide"]["vehicles"][0]["setpoint_ticks"] > 50
    errs = vehicles.stop()
    assert "bad signature 0" in errs[0]
    assert " 0 setpoints" not in errs[0]


def test_signed_vehicle_ignores_wrong_key(tmp_path: Path) -> None:
    """A vehicle signed with key A ignores setpoints signed with key B (and unsigned ones); key A's are flown."""
    from sim.mavlink._pymav import mavlink
    from sim.mavlink.encode import UavEncoder
    from sim.mavlink.link import parse_endpoint
    from sim.mavlink.vehicle import VehicleServer
    from sim.runner import initial_state
    from sim.scenario import load_scenario

    scn = load_scenario(SCENARIO)
    x0 = initial_state(scn, np.random.default_rng(0))[:1]
    key_a, key_b = bytes(range(32)), bytes(range(1, 33))
    port = _free_base(1)
    srv = VehicleServer([parse_endpoint(f"udpin:127.0.0.1:{port}")], [1], x0, scn.geo_origin(),
                        aircraft="formflight_uav", key=key_a, start="setpoint")
    try:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.bind(("127.0.0.1", 0))

        def send(key: bytes | None) -> None:
            enc = UavEncoder(1, 191, 1, 1, key)
            sock.sendto(enc.heartbeat(), ("127.0.0.1", port))
            q = [math.cos(0.1), math.sin(0.1), 0.0, 0.0]  # 11.5 deg right
            sock.sendto(enc.pack(enc.mav.set_attitude_target_encode(0, 1, 1, 7, q, 0, 0, 0, 0.3)),
                        ("127.0.0.1", port))
            t_end = time.monotonic() + 0.3
            while time.monotonic() < t_end:
                srv.tick(time.monotonic())
                time.sleep(srv.dt_s)

        ctl, c = srv.controls[0], srv.counters[0]
        send(key_b)
        send(None)
        assert ctl.setpoints == 0 and c.rx_bad_signature >= 4 and not srv.started
        send(key_a)
        assert ctl.setpoints == 1 and srv.started and ctl.roll_rad == pytest.approx(0.2, abs=1e-6)
        assert mavlink.MAVLINK_IFLAG_SIGNED  # the dialect signs
    finally:
        srv.close()


def test_bad_input_exits_2_and_writes_nothing(tmp_path: Path) -> None:
    cases = [
        (["guide", SCENARIO, "--vehicle", "udpout:127.0.0.1:14550", "--vehicle", "udpout:127.0.0.1:14551",
          "--profile", "ardupilot"], "2 --vehicle endpoints for 7 UAVs"),
        (["guide", SCENARIO, "--vehicle", "udpout:8.8.8.8:14550", "--profile", "ardupilot"], "--allow-remote"),
        (["guide", SCENARIO, "--vehicle", "udpout:127.0.0.1:14550", "--profile", "ardupilot", "--sysid-base",
          "250"], "--sysid-base 250"),
        (["vehicle", "serve", "--scenario", SCENARIO, "--endpoint", "udpin:127.0.0.1:14550", "--row", "6",
          "--count", "2"], "--row 6 + --count 2"),
        (["vehicle", "serve", "--endpoint", "udpin:127.0.0.1:14550", "--mode", "offboard", "--autopilot",
          "ardupilot"], "--mode offboard is not a mode of --autopilot ardupilot"),
    ]
    for args, text in cases:
        r = subprocess.run([*EXE, *args, *(["--out", str(tmp_path / "g")] if args[0] == "guide" else [])],
                           capture_output=True, text=True, timeout=60)
        assert r.returncode == 2, (args, r.stderr)
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("formflight: error: ") and text in lines[0], r.stderr
        assert not (tmp_path / "g").exists()


def test_no_heartbeat_exits_1(tmp_path: Path) -> None:
    port = _free_base(1)
    r = subprocess.run([*EXE, "guide", SCENARIO, "--vehicle", f"udpout:127.0.0.1:{port}", "--profile", "ardupilot",
                        "--heartbeat-timeout", "0.5", "--out", str(tmp_path / "g")],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 1 and "no autopilot HEARTBEAT from sysid 1" in r.stderr
    assert not (tmp_path / "g").exists()


def test_ctrl_c_stops_cleanly(tmp_path: Path, vehicles: Vehicles) -> None:
    import signal

    port = _free_base(N_UAV)
    vehicles.start(port, "--start", "setpoint")
    eps = [a for k in range(N_UAV) for a in ("--vehicle", f"udpout:127.0.0.1:{port + k}")]
    p = subprocess.Popen([*EXE, "guide", SCENARIO, *eps, "--profile", "ardupilot", "--out", str(tmp_path / "g"),
                          "--no-figures", "--heartbeat-timeout", VEHICLE_START_S],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert p.stderr is not None
        line = p.stderr.readline()  # the "ready" line comes once guidance starts
        assert "vehicles ready" in line, line
        time.sleep(1.0)
        p.send_signal(signal.SIGINT)
        _, err = p.communicate(timeout=20)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 130, err
    assert "interrupted; setpoints stopped" in err and not (tmp_path / "g").exists()


def test_collision_distance_stops_guidance_for_all(tmp_path: Path, vehicles: Vehicles) -> None:
    """Sysid 7 served at row 5's start (on top of sysid 6): guidance stops for all before a setpoint, exit 1."""
    port = _free_base(N_UAV)
    vehicles.start(port, "--start", "setpoint", count=6)
    vehicles.start(port + 6, "--start", "setpoint", sysid=7, count=1, row=5)
    r = _guide(port, tmp_path / "g", "--profile", "ardupilot", "--duration", "5")
    assert r.returncode == 1, r.stderr
    s = json.loads((tmp_path / "g" / "summary.json").read_text())
    assert s["outcome"] == "collision" and s["sim_time_s"] == 0.0
    assert s["min_separation_pair"] == [5, 6] and s["min_separation_m"] < 3.0
    stop = [e for e in s["guide"]["events"] if e["kind"] == "stopped"]
    assert len(stop) == 1 and "guidance stopped for all" in stop[0]["detail"]
    assert all(v["setpoint_ticks"] == 0 for v in s["guide"]["vehicles"])
    assert s["guide"]["stream"]["by_type"].get("SET_ATTITUDE_TARGET", 0) == 0


@pytest.mark.slow  # two vehicle processes start at their own first contact: under load the leader can start
# ~0.5 s before the followers (a 20 m along-track jump after the envelopes were prescribed), so it is flaky
def test_observed_leader_followers_form(tmp_path: Path, vehicles: Vehicles) -> None:
    """--leader observed: the leader flies its own mission (AUTO, level); only the 6 followers get setpoints."""
    port = _free_base(N_UAV)
    vehicles.start(port, "--start", "contact", "--mode", "auto", count=1)
    vehicles.start(port + 1, "--start", "contact", sysid=2, count=6, row=1)
    r = _guide(port, tmp_path / "g", "--profile", "ardupilot", "--leader", "observed", "--duration", "12")
    assert r.returncode == 0, r.stderr + r.stdout
    s = json.loads((tmp_path / "g" / "summary.json").read_text())
    v = s["guide"]["vehicles"]
    assert v[0]["mode"] == "auto" and v[0]["setpoint_ticks"] == 0
    assert all(x["setpoint_ticks"] > 200 for x in v[1:])
    assert s["requirements"]["formed_by_deadline"] and s["requirements"]["safety_distance_kept"]


def test_guided_leader_far_from_its_reference_is_warned(tmp_path: Path, vehicles: Vehicles) -> None:
    """Vehicles that fly at once (as SITL) are past the reference start by the time guidance begins: warned."""
    port = _free_base(N_UAV)
    vehicles.start(port, "--start", "now", duration_s=20.0)
    time.sleep(2.0)
    r = _guide(port, tmp_path / "g", "--profile", "ardupilot", "--duration", "0.5")
    assert r.returncode in (0, 3), r.stderr
    assert "from the start of the reference" in r.stderr and "--leader observed" in r.stderr
    s = json.loads((tmp_path / "g" / "summary.json").read_text())
    assert s["guide"]["leader_start_offset_m"] > 50.0
