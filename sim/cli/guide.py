"""``formflight guide``: formation guidance in the loop with MAVLink vehicles (SITL, hardware or ``vehicle serve``)."""

from __future__ import annotations

import sys
from pathlib import Path

import click

from sim.cli.common import (
    EXIT_BAD_RUN,
    EXIT_INTERRUPTED,
    exit_code,
    fail,
    fmt_value,
    load_or_fail,
    parse_sets,
    slug,
    verdict_text,
)
from sim.cli.notice import announce_compiles
from sim.mavlink.config import PROFILES


@click.command()
@click.argument("scenario")
@click.option("--vehicle", "vehicles", multiple=True, required=True, metavar="ENDPOINT",
              help="MAVLink endpoint of one UAV, in row order (leader first), or one shared by all (repeatable).")
@click.option("--profile", type=click.Choice(PROFILES), required=True,
              help="Setpoint messages: ardupilot (ArduPlane GUIDED), px4 / px4-attitude (PX4 OFFBOARD), raw.")
@click.option("--leader", type=click.Choice(["guided", "observed"]), default="guided", show_default=True,
              help="guided: formflight flies the leader along the reference too; observed: the leader flies its "
                   "own mission and only followers are guided.")
@click.option("--out", "out_dir", type=click.Path(path_type=Path),
              help="Output directory [runs/<scenario>-guide-<profile>].")
@click.option("--sysid-base", type=click.IntRange(1, 255), default=1, show_default=True,
              help="Vehicle k (row k) has system id SYSID_BASE + k.")
@click.option("--set-mode", is_flag=True,
              help="Switch vehicles to GUIDED / OFFBOARD (PX4: after 1 s of streaming). Never arms.")
@click.option("--allow-remote", is_flag=True, help="Allow non-loopback endpoints and serial ports (real vehicles!).")
@click.option("--signing-key", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="MAVLink 2 signing key file (32 raw bytes or 64 hex): outbound signed, inbound must be.")
@click.option("--duration", "duration_s", type=click.FloatRange(min=0, min_open=True),
              help="Guided time [s] (overrides scenario.duration_s).")
@click.option("--set", "sets", multiple=True, metavar="KEY=VALUE", help="Override a dotted scenario key (repeatable).")
@click.option("--telemetry-timeout", "telemetry_timeout_s", type=click.FloatRange(min=0.05), default=1.0,
              show_default=True, help="Setpoints stop to a vehicle whose telemetry is older than this [s].")
@click.option("--heartbeat-timeout", "heartbeat_timeout_s", type=click.FloatRange(min=0.1), default=10.0,
              show_default=True, help="Pre-flight wait for every vehicle's HEARTBEAT [s].")
@click.option("--telemetry-hz", type=click.FloatRange(min=0.5, max=100.0), default=None,
              help="Rate asked for GLOBAL_POSITION_INT [Hz] [the scenario rate, at most 50]; ATTITUDE, VFR_HUD at 1/4.")
@click.option("--figures/--no-figures", default=None, help="Draw the PNG figures [from the file: output.figures].")
def guide(scenario: str, vehicles: tuple[str, ...], profile: str, leader: str, out_dir: Path | None,
          sysid_base: int, set_mode: bool, allow_remote: bool, signing_key: Path | None, duration_s: float | None,
          sets: tuple[str, ...], telemetry_timeout_s: float, heartbeat_timeout_s: float,
          telemetry_hz: float | None, figures: bool | None) -> None:
    """Guide the formation of SCENARIO with MAVLink vehicles in closed loop and write its run directory.

    Telemetry in, the same leader reference, PPFC/DSFC and saturation as 'formflight run', setpoints out at the
    scenario rate, paced to wall time. Exit 0 requirements met, 1 ended badly (collision, left the map box, no
    heartbeat, wrong mode, link lost), 2 bad input, 3 requirements not met, 130 Ctrl-C.
    """
    announce_compiles()
    from sim.mavlink import LinkError, SigningKeyError, load_signing_key
    from sim.mavlink.guide import GuideOptions, GuideSession, PreflightError, guide_config
    from sim.output.rundir import OutputError, check_out_dir, write_run_dir
    from sim.scenario import ScenarioError

    over = parse_sets(sets)
    if duration_s is not None:
        over["scenario.duration_s"] = duration_s
    scn = load_or_fail(scenario, {"scenario.duration_s": "--duration"} if duration_s is not None else None, **over)
    out = out_dir or Path("runs") / f"{slug(scn.name)}-guide-{profile}"
    try:
        check_out_dir(out, "guide")
    except OutputError as exc:
        fail(str(exc))
    n = scn.n_followers + 1
    if len(vehicles) not in (1, n):
        fail(f"{len(vehicles)} --vehicle endpoints for {n} UAVs: give one shared endpoint or exactly {n} "
             "(one per UAV, leader first)")
    if sysid_base + n - 1 > 255:
        fail(f"--sysid-base {sysid_base} + {n - 1} UAVs exceeds system id 255; lower it")
    try:
        key = load_signing_key(signing_key) if signing_key is not None else None
        opts = GuideOptions(leader=leader, telemetry_timeout_s=telemetry_timeout_s,
                            heartbeat_timeout_s=heartbeat_timeout_s, telemetry_hz=telemetry_hz, set_mode=set_mode)
        session = GuideSession(scn, list(vehicles), guide_config(scn, profile, sysid_base), opts, key=key,
                               allow_remote=allow_remote)
    except (LinkError, SigningKeyError, ValueError) as exc:
        fail(str(exc))
    except ScenarioError as exc:
        fail(str(exc))
    try:
        try:
            session.preflight()
        except (PreflightError, LinkError) as exc:
            _warn(session.warnings)
            session.close()
            fail(f"pre-flight: {exc}", EXIT_BAD_RUN)
        _warn(session.warnings)
        click.echo(f"guide: {n} vehicles ready ({profile}, leader {leader}); guiding {scn.name} for "
                   f"{scn.scenario.duration_s:g} s", err=True)
        report = session.fly()
    except KeyboardInterrupt:
        session.close()
        fail("interrupted; setpoints stopped (the vehicles fall back after their own timeouts); no output "
             "directory written", EXIT_INTERRUPTED)
    except LinkError as exc:
        session.close()
        fail(f"MAVLink link lost: {exc}; nothing written (an earlier output in --out is unchanged)", EXIT_BAD_RUN)
    session.close()
    draw = scn.output.figures if figures is None else figures
    try:
        write_run_dir(out, report.run, figures=draw, summary_extra={"guide": report.guide},
                      extra_files={"guide.json": report.guide})
    except OutputError as exc:
        fail(str(exc))
    s = report.run.summary
    for e in report.events:
        who = "all" if e.uav is None else f"UAV {e.uav} (sysid {e.sysid})"
        click.echo(f"event t={e.t_s:.2f} s {who}: {e.kind}: {e.detail}", err=True)
    lat = report.guide["latency_us"]
    click.echo(
        f"{scn.name}: {verdict_text(s)} | {s.controller} via {profile} | formed {fmt_value(s.formation_time_s, 's')} | "
        f"bound violation {fmt_value(s.max_bound_violation_m, 'm')} | "
        f"min separation {fmt_value(s.min_separation_m, 'm')} | latency p50 {lat['p50']:.0f} us p99 {lat['p99']:.0f} us"
    )
    click.echo(f"outputs: {out}")
    sys.exit(exit_code([s]))


def _warn(lines: list[str]) -> None:
    for w in lines:
        click.echo(f"warning: {w}", err=True)
