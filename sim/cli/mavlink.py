"""``formflight mavlink export|stream``: a run's setpoints as a .tlog, or streamed to autopilots in real time.

Exit codes: 0 success, 1 a stream that ended badly (link lost), 130 interrupted (Ctrl-C), 2 bad input
(arguments, run directory, key, endpoint refused or unreachable, vehicles silent).
"""

from __future__ import annotations

import math
import sys
from collections.abc import Callable
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import click

from sim.cli.common import ERROR_PREFIX, fail
from sim.frames import GeoOrigin, deg_from_rad
from sim.mavlink import (
    PROFILES,
    AttitudeMapping,
    Envelope,
    LinkError,
    MavlinkConfig,
    SetpointBatch,
    SigningKeyError,
    export_tlog,
    key_from_passphrase,
    load_signing_key,
)
from sim.mavlink.config import DEFAULT_PROFILE, DEFAULT_RATE_HZ
from sim.mavlink.stream import FormationStreamer

_PROFILE_HELP = (
    "ardupilot: ArduPlane GUIDED attitude+thrust and speed/altitude commands; px4: PX4 fixed-wing offboard "
    "position; px4-attitude: PX4 offboard attitude+thrust; raw: LOCAL_NED position+velocity+acceleration"
)


#: the option defaults are the config records' own (one source)
_ENV, _MAP, _CFG = Envelope(), AttitudeMapping(), MavlinkConfig()


def _fail(msg: str, code: int = 2) -> None:
    fail(msg, code)


def _config_options(f: Callable[..., Any]) -> Callable[..., Any]:
    """Options shared by export and stream: profile, rate, ids, envelope, signing."""
    opts = [
        click.option(
            "--profile",
            type=click.Choice(PROFILES),
            default=DEFAULT_PROFILE,
            show_default=True,
            help=f"message set ({_PROFILE_HELP})",
        ),
        click.option(
            "--rate-hz",
            type=float,
            default=None,
            help="setpoint rate [Hz] (default: " + ", ".join(f"{k} {v:g}" for k, v in DEFAULT_RATE_HZ.items()) + ")",
        ),
        click.option(
            "--sysid-base",
            type=int,
            default=_CFG.sysid_base,
            show_default=True,
            help="source system id of UAV i = base + i (row 0 = leader)",
        ),
        click.option(
            "--target-sysid-base",
            type=int,
            default=None,
            help="vehicle system id of UAV i = base + i (default: same as the source id)",
        ),
        click.option("--compid", type=int, default=_CFG.compid, show_default=True, help="source component id"),
        click.option(
            "--target-compid", type=int, default=_CFG.target_compid, show_default=True, help="target component id"
        ),
        click.option(
            "--origin",
            "origin_text",
            default=None,
            help="LAT,LON,ALT of the paper-frame origin (default: the run's scenario [origin])",
        ),
        click.option(
            "--bank-max-deg",
            type=float,
            default=deg_from_rad(_ENV.bank_max_rad),
            show_default=True,
            help="clamp |roll| setpoints to this [deg] (ArduPlane ROLL_LIMIT_DEG)",
        ),
        click.option(
            "--pitch-min-deg",
            type=float,
            default=deg_from_rad(_ENV.pitch_min_rad),
            show_default=True,
            help="clamp pitch setpoints from below [deg] (ArduPlane PTCH_LIM_MIN_DEG)",
        ),
        click.option(
            "--pitch-max-deg",
            type=float,
            default=deg_from_rad(_ENV.pitch_max_rad),
            show_default=True,
            help="clamp pitch setpoints from above [deg] (ArduPlane PTCH_LIM_MAX_DEG)",
        ),
        click.option(
            "--thrust-min", type=float, default=_ENV.thrust_min, show_default=True, help="lowest thrust sent (0..1)"
        ),
        click.option(
            "--thrust-max", type=float, default=_ENV.thrust_max, show_default=True, help="highest thrust sent (0..1)"
        ),
        click.option(
            "--speed-min",
            "speed_min_mps",
            type=float,
            default=_ENV.speed_min_mps,
            show_default=True,
            help="lowest airspeed sent [m/s]; keep it inside the vehicle's AIRSPEED_MIN..MAX",
        ),
        click.option(
            "--speed-max",
            "speed_max_mps",
            type=float,
            default=_ENV.speed_max_mps,
            show_default=True,
            help="highest airspeed sent [m/s]; keep it inside the vehicle's AIRSPEED_MIN..MAX",
        ),
        click.option(
            "--thrust-cruise",
            type=float,
            default=_MAP.thrust_cruise,
            show_default=True,
            help="thrust that holds level cruise (a_x = 0); a real ArduPlane: TRIM_THROTTLE / 100",
        ),
        click.option(
            "--ax-per-thrust",
            "ax_per_thrust_mps2",
            type=float,
            default=_MAP.ax_per_thrust_mps2,
            show_default=True,
            help="specific force per unit thrust [m/s^2] (max thrust / mass)",
        ),
        click.option(
            "--px4-frame",
            type=click.Choice(["amsl", "relative"]),
            default="amsl",
            show_default=True,
            help="px4: GLOBAL_INT (AMSL) or GLOBAL_RELATIVE_ALT_INT (above home = origin)",
        ),
        click.option(
            "--px4-lookahead-s",
            type=float,
            default=_CFG.px4_lookahead_s,
            show_default=True,
            help="px4: position setpoint = desired position + lookahead * desired velocity",
        ),
        click.option(
            "--signing-key",
            type=click.Path(dir_okay=False, path_type=Path),
            default=None,
            help="sign with MAVLink 2 using this 32-byte key file (raw or 64 hex chars); incoming packets "
            "must then be signed with it too",
        ),
        click.option(
            "--passphrase",
            default=None,
            envvar="FORMFLIGHT_MAVLINK_PASSPHRASE",
            help="sign with sha256(passphrase), as MAVProxy's 'signing setup' (env "
            "FORMFLIGHT_MAVLINK_PASSPHRASE); incoming packets must then be signed with it too",
        ),
    ]
    for o in reversed(opts):
        f = o(f)
    return f


def _build_config(kw: dict[str, Any]) -> tuple[MavlinkConfig, bytes | None]:
    try:
        env = Envelope(
            bank_max_rad=math.radians(kw["bank_max_deg"]),
            pitch_min_rad=math.radians(kw["pitch_min_deg"]),
            pitch_max_rad=math.radians(kw["pitch_max_deg"]),
            thrust_min=kw["thrust_min"],
            thrust_max=kw["thrust_max"],
            speed_min_mps=kw["speed_min_mps"],
            speed_max_mps=kw["speed_max_mps"],
        )
        cfg = MavlinkConfig(
            profile=kw["profile"],
            rate_hz=kw["rate_hz"],
            sysid_base=kw["sysid_base"],
            target_sysid_base=kw["target_sysid_base"],
            compid=kw["compid"],
            target_compid=kw["target_compid"],
            px4_frame=5 if kw["px4_frame"] == "amsl" else 6,
            px4_lookahead_s=kw["px4_lookahead_s"],
            envelope=env,
            mapping=AttitudeMapping(
                thrust_cruise=kw["thrust_cruise"], ax_per_thrust_mps2=kw["ax_per_thrust_mps2"]
            ),
        )
    except ValueError as exc:
        _fail(str(exc))
    if kw["signing_key"] is not None and kw["passphrase"] is not None:
        _fail("give either --signing-key FILE or --passphrase TEXT, not both")
    try:
        if kw["signing_key"] is not None:
            return cfg, load_signing_key(kw["signing_key"])
        if kw["passphrase"] is not None:
            return cfg, key_from_passphrase(kw["passphrase"])
    except SigningKeyError as exc:
        _fail(str(exc))
    return cfg, None


def _parse_origin(text: str) -> GeoOrigin:
    try:
        parts = [float(v) for v in text.split(",")]
        if len(parts) not in (2, 3):
            raise ValueError
        return GeoOrigin(*parts)
    except (ValueError, TypeError) as exc:
        detail = f" ({exc})" if str(exc) else ""
        _fail(f"--origin '{text}' must be LAT,LON[,ALT] in degrees and metres, e.g. 47.3977,8.5456,0{detail}")
    raise AssertionError


def _origin_from_run(run_dir: Path, override: str | None) -> GeoOrigin:
    if override is not None:
        return _parse_origin(override)
    from sim.results import load_resolved_scenario

    try:
        o: Any = load_resolved_scenario(run_dir).get("origin")
        return GeoOrigin(float(o["lat_deg"]), float(o["lon_deg"]), float(o.get("alt_m", 0.0)))
    except (OSError, ValueError, TypeError, KeyError, AttributeError):
        _fail(f"{run_dir}: no [origin] in scenario.resolved.json; pass --origin LAT,LON,ALT")
    raise AssertionError


def _load_run(run_dir: Path) -> Any:
    from sim.results import load_result

    try:
        return load_result(run_dir)
    except FileNotFoundError as exc:
        _fail(str(exc))
    except (OSError, ValueError, KeyError) as exc:
        _fail(f"{run_dir}: timeseries.npz is unreadable ({exc}); re-run formflight run --out {run_dir}")
    raise AssertionError


def _parse_start(text: str | None, run_dir: Path) -> float:
    if text is None:
        try:
            return (run_dir / "timeseries.npz").stat().st_mtime
        except OSError:
            return 0.0
    try:
        return float(text)
    except ValueError:
        pass
    try:
        dt = datetime.fromisoformat(text.replace("Z", "+00:00"))
    except ValueError:
        _fail(f"--start-time '{text}' is neither Unix seconds nor ISO 8601 (e.g. 2026-05-01T12:00:00Z)")
    if dt.tzinfo is None:
        dt = dt.replace(tzinfo=UTC)
    return dt.timestamp()


def _clamp_line(counts: dict[str, int], total: int) -> str:
    detail = ", ".join(f"{k} {v}" for k, v in sorted(counts.items()) if v)
    return f"clamped setpoints: {total}" + (f" ({detail})" if detail else "")


@click.group("mavlink")
def mavlink_cmd() -> None:
    """Send a run's setpoints as MAVLink: a .tlog file, or a real-time stream to ArduPilot / PX4."""


@mavlink_cmd.command("export")
@click.argument("run_dir", type=click.Path(path_type=Path))
@click.option(
    "--out",
    "out_path",
    type=click.Path(dir_okay=False, path_type=Path),
    required=True,
    help="the .tlog to write (atomically)",
)
@click.option(
    "--start-time",
    default=None,
    help="timestamp of t = 0: Unix seconds or ISO 8601 (default: when the run was written)",
)
@click.option("--force", is_flag=True, help="Replace an existing --out file (formflight cannot tell its own .tlog).")
@_config_options
def export_cmd(run_dir: Path, out_path: Path, start_time: str | None, force: bool, **kw: Any) -> None:
    """Write RUN_DIR's setpoints for the whole formation as a timestamped .tlog (one sysid per UAV).

    An existing --out file is never replaced without --force.
    """
    from sim.output.atomic import OutputError, check_out_file

    cfg, key = _build_config(kw)
    if not run_dir.is_dir():
        _fail(f"{run_dir} is not a directory; give a run directory written by formflight run --out")
    try:
        check_out_file(out_path, force=force)
    except OutputError as exc:
        _fail(str(exc))
    result = _load_run(run_dir)
    origin = _origin_from_run(run_dir, kw["origin_text"])
    start = _parse_start(start_time, run_dir)
    try:
        cfg.source_sysids(result.n_uav)
        batch = SetpointBatch.from_result(result, cfg.setpoint_rate_hz)
        rep = export_tlog(batch, cfg, origin, out_path, start_unix_s=start, key=key)
    except ValueError as exc:
        _fail(str(exc))
    except OSError as exc:
        _fail(f"cannot write {out_path} ({exc.strerror}); check the directory")
    types = ", ".join(f"{k} {v}" for k, v in sorted(rep.by_type.items()))
    click.echo(
        f"wrote {out_path}: {rep.packets} packets ({types}), {rep.bytes_written} B, {rep.n_uav} UAVs "
        f"(sysids {cfg.source_sysids(rep.n_uav)[0]}..{cfg.source_sysids(rep.n_uav)[-1]}), "
        f"{rep.duration_s:.2f} s at {cfg.setpoint_rate_hz:g} Hz, profile {cfg.profile}"
        f"{', signed' if key else ''}"
    )
    click.echo(_clamp_line(rep.clamp_counts, rep.clamped_messages))


def _run_scenario_source(path: Path) -> tuple[Any, GeoOrigin]:
    try:
        from sim.runner import run_scenario
        from sim.scenario import ScenarioError, load_scenario
    except ImportError as exc:  # pragma: no cover - the runner ships with formflight
        _fail(f"cannot stream a scenario: {exc}; stream a run directory instead")
    try:
        scn = load_scenario(path if path.is_file() else str(path))
    except (ScenarioError, FileNotFoundError) as exc:
        _fail(f"{path}: not a run directory, and as a scenario: {exc}")
    from sim.cli.common import check_start

    check_start(scn)  # a start under the terrain or in a collision: bad input, as in `check` and `run`
    click.echo(f"running scenario {path} before streaming ...", err=True)
    try:
        out = run_scenario(scn)
    except ScenarioError as exc:
        _fail(str(exc))
    return out.result, scn.geo_origin()


@mavlink_cmd.command("stream")
@click.argument("source", type=click.Path(path_type=Path))
@click.option(
    "--to",
    "endpoints",
    multiple=True,
    required=True,
    help="udpout:HOST:PORT, udpin:HOST:PORT, tcp:HOST:PORT or /dev/ttyX[,BAUD]; once for all UAVs or "
    "once per UAV",
)
@click.option("--speed", type=float, default=1.0, show_default=True, help="replay speed (x real time)")
@click.option(
    "--wait-heartbeat",
    is_flag=True,
    help="wait for every vehicle's autopilot HEARTBEAT (its sysid; signed when signing) before streaming",
)
@click.option(
    "--timeout",
    "timeout_s",
    type=float,
    default=10.0,
    show_default=True,
    help="seconds to wait for heartbeats / TCP connect",
)
@click.option(
    "--allow-remote", is_flag=True, help="allow non-loopback hosts and serial ports (real vehicles!)"
)
@_config_options
def stream_cmd(
    source: Path,
    endpoints: tuple[str, ...],
    speed: float,
    wait_heartbeat: bool,
    timeout_s: float,
    allow_remote: bool,
    **kw: Any,
) -> None:
    """Stream SOURCE (a run directory, or a scenario that is run first) in real time to the endpoints."""
    cfg, key = _build_config(kw)
    if not speed > 0:
        _fail(f"--speed {speed} must be > 0 (1 = real time)")
    if not timeout_s > 0:
        _fail(f"--timeout {timeout_s} must be > 0 seconds")
    if source.is_dir():
        result = _load_run(source)
        origin = _origin_from_run(source, kw["origin_text"])
    else:  # a scenario file or a built-in scenario name: run it first
        if not source.is_file() and source.suffix:
            _fail(
                f"{source} does not exist; give a run directory, a scenario .toml or a built-in scenario name"
            )
        result, origin = _run_scenario_source(source)
        if kw["origin_text"] is not None:
            origin = _parse_origin(kw["origin_text"])
    try:
        batch = SetpointBatch.from_result(result, cfg.setpoint_rate_hz)
        streamer = FormationStreamer(
            list(endpoints),
            cfg,
            origin,
            result.n_uav,
            key=key,
            allow_remote=allow_remote,
            connect_timeout_s=timeout_s,
        )
    except (LinkError, ValueError) as exc:
        _fail(str(exc))
    ids = cfg.source_sysids(result.n_uav)
    where = ", ".join(endpoints)
    if not wait_heartbeat and any(e.strip().lower().startswith(("udpin:", "udp:")) for e in endpoints):
        click.echo(
            "note: udpin endpoints send nothing until the vehicle has sent its autopilot HEARTBEAT; "
            "add --wait-heartbeat to start only once it has",
            err=True,
        )
    try:
        if wait_heartbeat:
            click.echo(
                f"waiting up to {timeout_s:g} s for heartbeats of sysids {cfg.vehicle_sysids(result.n_uav)}",
                err=True,
            )
            try:
                streamer.wait_heartbeats(timeout_s)
            except LinkError as exc:
                streamer.close()
                _fail(str(exc))
        click.echo(
            f"streaming {result.n_uav} UAVs (sysids {ids[0]}..{ids[-1]}) to {where}: profile {cfg.profile}, "
            f"{cfg.setpoint_rate_hz:g} Hz, speed x{speed:g}, {batch.t_s[-1] - batch.t_s[0]:.1f} s simulated"
            f"{', signed' if key else ''}; Ctrl-C stops",
            err=True,
        )
        rep = streamer.stream(batch, speed=speed)
    except KeyboardInterrupt:
        streamer.close()
        r = streamer.report
        click.echo(
            f"stream interrupted (Ctrl-C) at t = {r.sim_s:.2f} s; links closed; {r.summary()}", err=True
        )
        click.echo(
            "vehicles fall back on their own: ArduPlane after 3 s per axis, PX4 after COM_OF_LOSS_T", err=True
        )
        sys.exit(130)
    except LinkError as exc:
        streamer.close()
        r = streamer.report
        click.echo(
            f"{ERROR_PREFIX}stream stopped at t = {r.sim_s:.2f} s: {exc}; links closed; {r.summary()}", err=True
        )
        sys.exit(1)
    streamer.close()
    click.echo(f"stream finished: {rep.summary()}")  # the summary holds the clamp counts (printed once)


#: the group sim/cli.py registers (``main.add_command(sim.cli.mavlink.mavlink)``)
mavlink = mavlink_cmd
cmd = mavlink_cmd

__all__ = ["cmd", "mavlink", "mavlink_cmd"]
