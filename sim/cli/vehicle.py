"""``formflight vehicle serve``: JSBSim aircraft behind MAVLink endpoints, a development and test peer (not SITL)."""

from __future__ import annotations

from pathlib import Path

import click

from sim.cli.common import EXIT_BAD_RUN, EXIT_INTERRUPTED, fail, load_or_fail


@click.group("vehicle")
def vehicle() -> None:
    """MAVLink vehicles to develop and test against (JSBSim + formflight's autopilot; not ArduPilot/PX4 SITL)."""


def _rates(specs: tuple[str, ...]) -> dict[str, float]:
    from sim.mavlink.vehicle import STREAMS

    out: dict[str, float] = {}
    for spec in specs:
        name, sep, hz = spec.partition("=")
        name = name.strip().upper()
        if not sep or name not in STREAMS:
            fail(f"--rate {spec!r}: expected NAME=HZ with NAME one of {', '.join(STREAMS)}, e.g. ATTITUDE=20")
        try:
            v = float(hz)
        except ValueError:
            fail(f"--rate {spec!r}: {hz!r} is not a number of Hz")
        if not 0 <= v <= 200:
            fail(f"--rate {spec!r}: {v:g} Hz must lie in [0, 200] (0 = off)")
        out[name] = v
    return out


@vehicle.command("serve")
@click.option("--aircraft", default=None, help="JSBSim aircraft [the scenario's jsbsim.aircraft].")
@click.option("--endpoint", "endpoint_text", required=True,
              help="udpin:HOST:PORT (listen; answer the ground station that sends a HEARTBEAT) or udpout:HOST:PORT "
                   "(send to it, as SITL's --out); vehicle k of --count uses PORT + k.")
@click.option("--sysid", type=click.IntRange(1, 255), default=1, show_default=True, help="System id of vehicle 0.")
@click.option("--count", type=click.IntRange(1, 64), default=1, show_default=True,
              help="Vehicles served: vehicle k has sysid SYSID + k and port PORT + k.")
@click.option("--mode", type=click.Choice(["guided", "offboard", "auto", "loiter", "manual"]), default="guided",
              show_default=True, help="Starting mode (guided: ArduPlane GUIDED, offboard: PX4 OFFBOARD).")
@click.option("--autopilot", type=click.Choice(["ardupilot", "px4"]), default=None,
              help="Autopilot to behave as [px4 for --mode offboard, else ardupilot].")
@click.option("--scenario", default=None,
              help="Start states and origin from this scenario (file or built-in name) [the default mission].")
@click.option("--row", type=click.IntRange(min=0), default=0, show_default=True,
              help="Vehicle k starts at row ROW + k of the scenario's formation (0 = leader).")
@click.option("--rate", "rates", multiple=True, metavar="NAME=HZ",
              help="Default telemetry rate, e.g. --rate GLOBAL_POSITION_INT=20 (repeatable; 0 = off).")
@click.option("--ignore-message-interval", is_flag=True,
              help="Refuse MAV_CMD_SET_MESSAGE_INTERVAL (to test ground stations against such vehicles).")
@click.option("--start", type=click.Choice(["now", "contact", "setpoint"]), default="now", show_default=True,
              help="Fly at once (as SITL), or hold the start state until a ground station's HEARTBEAT or the "
                   "first setpoint / mode command (so a test starts from the scenario's state).")
@click.option("--duration", "duration_s", type=click.FloatRange(min=0, min_open=True), default=None,
              help="Stop after this many seconds of wall time [run until interrupted].")
@click.option("--signing-key", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="MAVLink 2 signing key (32 raw bytes or 64 hex): inbound must be signed with it, outbound is.")
@click.option("--allow-remote", is_flag=True, help="Allow non-loopback endpoints.")
def serve(aircraft: str | None, endpoint_text: str, sysid: int, count: int, mode: str, autopilot: str | None,
          scenario: str | None, row: int, rates: tuple[str, ...], ignore_message_interval: bool, start: str,
          duration_s: float | None, signing_key: Path | None, allow_remote: bool) -> None:
    """Serve COUNT JSBSim aircraft as MAVLink vehicles, paced to wall time (Ctrl-C stops; exit 130).

    ArduPlane GUIDED: SET_ATTITUDE_TARGET roll/pitch/thrust, each axis back to level hold 3 s after its last
    message. PX4 OFFBOARD: position targets flown towards, level hold after 1 s without one. A development and
    test peer, not a replacement for ArduPilot or PX4 SITL.
    """
    import numpy as np

    from sim.mavlink import LinkError, SigningKeyError, load_signing_key, parse_endpoint
    from sim.mavlink.link import Endpoint, check_allowed
    from sim.runner import initial_state

    scn = load_or_fail(scenario)
    ap = autopilot or ("px4" if mode == "offboard" else "ardupilot")
    if (ap, mode) in (("ardupilot", "offboard"), ("px4", "guided")):
        fail(f"--mode {mode} is not a mode of --autopilot {ap}; use guided with ardupilot, offboard with px4")
    n_rows = scn.n_followers + 1
    if row + count > n_rows:
        fail(f"--row {row} + --count {count} exceeds the {n_rows} UAVs of scenario '{scn.name}'; lower them")
    if sysid + count - 1 > 255:
        fail(f"--sysid {sysid} + --count {count} exceeds system id 255; lower --sysid")
    try:
        ep = parse_endpoint(endpoint_text)
        if ep.kind not in ("udpin", "udpout"):
            fail(f"--endpoint {endpoint_text!r}: vehicle serve speaks UDP only; use udpin:HOST:PORT or "
                 "udpout:HOST:PORT")
        if ep.port + count - 1 > 65535:
            fail(f"--endpoint port {ep.port} + --count {count} exceeds 65535; lower the port")
        eps = [Endpoint(f"{ep.kind}:{ep.host}:{ep.port + k}", ep.kind, host=ep.host, port=ep.port + k)
               for k in range(count)]
        for e in eps:
            check_allowed(e, allow_remote)
        key = load_signing_key(signing_key) if signing_key is not None else None
    except (LinkError, SigningKeyError) as exc:
        fail(str(exc))
    x0 = initial_state(scn, np.random.default_rng(scn.scenario.seed))[row:row + count]
    from sim.mavlink.vehicle import VehicleServer

    try:
        server = VehicleServer(eps, [sysid + k for k in range(count)], x0, scn.geo_origin(),
                               aircraft=aircraft or scn.jsbsim.aircraft, autopilot=ap, mode=mode, key=key,
                               allow_remote=allow_remote, rates_hz=_rates(rates),
                               honour_intervals=not ignore_message_interval, start=start, g_mps2=scn.g_mps2,
                               physics_hz=scn.jsbsim.physics_hz,
                               aircraft_dirs=list(scn.jsbsim.aircraft_dirs) or None,
                               jsbsim_autopilot=scn.jsbsim.autopilot, autopilot_hz=scn.jsbsim.autopilot_hz,
                               outer_hz=scn.jsbsim.outer_hz)
    except LinkError as exc:
        fail(str(exc))
    except ValueError as exc:  # unknown aircraft, trim failure
        fail(str(exc))
    where = f"{eps[0].text}" + (f" .. port {eps[-1].port}" if count > 1 else "")
    click.echo(f"vehicle serve: {count} x {aircraft or scn.jsbsim.aircraft} as {ap} in {mode.upper()}, sysid "
               f"{sysid}{f'..{sysid + count - 1}' if count > 1 else ''} on {where} (a test peer, not SITL)",
               err=True)
    code = 0
    try:
        server.serve(duration_s)
    except KeyboardInterrupt:
        code = EXIT_INTERRUPTED
    except RuntimeError as exc:  # VehicleFault (stall, ground contact), LinkError
        click.echo(f"formflight: error: vehicle stopped: {exc}", err=True)
        code = EXIT_BAD_RUN
    finally:
        status = server.status()
        server.close()
    click.echo(status, err=True)
    raise SystemExit(code)
