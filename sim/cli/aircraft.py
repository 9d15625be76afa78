"""``formflight aircraft``: set up, list and check JSBSim airframes for the 6-DOF model.

Exit codes: 0 verified (setup, check) or listed; 1 the airframe cannot be configured (it does not trim in level
flight, e.g. a glider; or a verification target was missed: the reason is printed and, for setup, only the report
and its figure are written); 2 bad input (unknown aircraft, bad --speeds).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import click

from sim.cli.common import EXIT_BAD_RUN, fail
from sim.models.defaults import AUTOPILOT_HZ, JSBSIM_AUTOPILOT, JSBSIM_AUTOPILOT_KINDS

#: default sweep: wide enough for small UAVs and light aircraft [m/s]
DEFAULT_SPEEDS = "15:100:5"


def _autopilot_options(f: Callable[..., None]) -> Callable[..., None]:
    """--autopilot / --autopilot-hz: how the verification flies the configuration (the scenario keys
    jsbsim.autopilot / jsbsim.autopilot_hz; defaults: what 6-DOF runs fly).
    """
    f = click.option("--autopilot-hz", default=AUTOPILOT_HZ, show_default=True, type=float,
                     help="Autopilot rate the verification flies [Hz]; must divide the 120 Hz physics and the 30 Hz "
                          "recording: 120, 60 or 30.")(f)
    return click.option("--autopilot", default=JSBSIM_AUTOPILOT, show_default=True,
                        type=click.Choice(JSBSIM_AUTOPILOT_KINDS),
                        help="Autopilot the verification flies: 'system' (the generated JSBSim system, as 6-DOF runs "
                             "fly it) or 'python' (guidance.autopilot, the reference).")(f)


def _check_autopilot(autopilot: str, autopilot_hz: float) -> None:
    """Exit 2 with one line for a rate the bench cannot fly (before any measurement)."""
    from sim.models.jsbsim.setup.harness import autopilot_every

    try:
        autopilot_every(autopilot, autopilot_hz)
    except ValueError as exc:
        fail("--" + str(exc).replace("autopilot_hz", "autopilot-hz", 1))


def _speeds(spec: str) -> list[float]:
    try:
        a, b, step = (float(x) for x in spec.split(":"))
    except ValueError:
        fail(f"--speeds {spec!r} must be A:B:STEP in m/s, e.g. {DEFAULT_SPEEDS}")
    if not (0.0 < a < b and 0.0 < step <= b - a) or (b - a) / step > 100:
        fail(f"--speeds {spec!r}: need 0 < A < B and 0 < STEP <= B - A, at most 100 speeds")
    n = int((b - a) / step + 1e-9)
    return [a + k * step for k in range(n + 1)]


def _default_out(name: str, dirs: tuple[str, ...]) -> Path:
    """Beside the XML when it is in an --aircraft-dir, else in the user's aircraft directory (never formflight's
    package folder, which is site-packages in an installed copy); scenarios and `aircraft list` find both.
    """
    from sim.models.jsbsim.loading import user_aircraft_dir

    for d in dirs:
        if (Path(d) / name / f"{name}.xml").is_file():
            return Path(d) / name / "autopilot.toml"
    return user_aircraft_dir() / name / "autopilot.toml"


@click.group()
def aircraft() -> None:
    """Set up, list and check JSBSim aircraft for `--model jsbsim`."""


@aircraft.command()
@click.argument("name")
@click.option("--aircraft-dir", "aircraft_dirs", multiple=True, help="Directory holding NAME/NAME.xml (repeatable).")
@click.option("--speeds", default=DEFAULT_SPEEDS, show_default=True, help="Trim sweep A:B:STEP [m/s].")
@click.option("--alt-m", default=500.0, show_default=True, type=float, help="Altitude of the trims [m MSL].")
@_autopilot_options
@click.option("--out", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="autopilot.toml to write (default: beside the XML in --aircraft-dir, else NAME/autopilot.toml in "
                   "the user aircraft directory: $FORMFLIGHT_AIRCRAFT_DIR, or ~/.local/share/formflight/aircraft).")
def setup(name: str, aircraft_dirs: tuple[str, ...], speeds: str, alt_m: float, autopilot: str,
          autopilot_hz: float, out: Path | None) -> None:
    """Measure NAME in JSBSim, design its autopilot configuration, verify it and write it.

    Writes autopilot.toml (a comment on every value), guidance_limits.toml (the scenario snippet with the
    guidance limits it honours), setup_report.md and setup_verification.png. Exit 1 with the reason when it does
    not trim or misses a verification target (then only the report and figure are written).
    """
    from sim.models.jsbsim import ModelLoadError
    from sim.models.jsbsim.setup import (
        FIGURE_FILE,
        REPORT_FILE,
        SNIPPET_FILE,
        ForeignFileError,
        UntrimmableError,
        check_writable,
        write_setup,
    )
    from sim.models.jsbsim.setup import setup as run_setup
    from sim.models.jsbsim.setup.run import autopilot_label

    sweep = _speeds(speeds)
    if not 0.0 <= alt_m <= 10000.0:
        fail(f"--alt-m {alt_m:g} must lie in [0, 10000] m")
    _check_autopilot(autopilot, autopilot_hz)
    target = out or _default_out(name, aircraft_dirs)
    try:  # before the measurements: a set-up that could not write its files is refused at once
        check_writable(target.parent.resolve(), [target.name, SNIPPET_FILE, REPORT_FILE, FIGURE_FILE])
    except ForeignFileError as exc:
        fail(str(exc))
    t0 = time.perf_counter()
    try:
        r = run_setup(name, sweep, alt_m=alt_m, aircraft_dirs=aircraft_dirs, autopilot=autopilot,
                      autopilot_hz=autopilot_hz)
    except ModelLoadError as exc:
        fail(str(exc))
    except UntrimmableError as exc:
        fail(f"{exc}; nothing written", EXIT_BAD_RUN)
    try:
        write_setup(r, target, write_on_miss=False)
    except ForeignFileError as exc:  # appeared while measuring
        fail(str(exc))
    if r.misses:
        from sim.models.jsbsim.setup import report_md
        from sim.models.jsbsim.setup.write import write_files

        write_files(target.parent, {REPORT_FILE: report_md(r, "Aircraft set-up")}, list(r.cases))
        fail(f"{name}: verification missed {len(r.misses)} target(s): {r.misses[0]} (report: "
             f"{target.parent / REPORT_FILE}; no autopilot.toml written)", EXIT_BAD_RUN)
    e = r.envelope
    click.echo(f"{name}: verified ({len(r.cases)} cases, {autopilot_label(r)}) in {time.perf_counter() - t0:.1f} s; "
               "trimmed "
               f"{len(r.sweep.points)} of {len(sweep)} speeds (the others and why: {REPORT_FILE}); stall "
               f"{r.sweep.stall_mps:.1f} m/s, max level {r.sweep.vmax_mps:.1f} m/s; wrote {target}")
    click.echo(f"guidance  nx/ny/nz_max {e.nx_max:g}/{e.ny_max:g}/{e.nz_max:g} g, p_per_s <= {e.p_per_s:g}, "
               f"ts_s >= {e.ts_s:g} ({target.parent / 'guidance_limits.toml'})")
    from sim.models.jsbsim import resolve_aircraft

    try:
        used = resolve_aircraft(name, aircraft_dirs)[1].resolve()
    except ModelLoadError:
        used = None
    if used is not None and used != target.resolve():
        click.echo(f"note: scenarios naming {name} use {used} (searched first); fly this one with "
                   f"--set 'jsbsim.aircraft_dirs=[\"{target.parent.parent.resolve()}\"]'", err=True)


@aircraft.command(name="list")
@click.option("--aircraft-dir", "aircraft_dirs", multiple=True, help="Extra directory to search (repeatable).")
def list_(aircraft_dirs: tuple[str, ...]) -> None:
    """Every aircraft formflight can find: name, where its XML comes from, configured or not."""
    from sim.models.jsbsim.loading import catalogue

    rows = catalogue(aircraft_dirs)
    width = max(len(r[0]) for r in rows)
    for name, source, config in rows:
        state = config or f"not configured (formflight aircraft setup {name})"
        click.echo(f"{name:<{width}}  {source:<28}  {state}")


@aircraft.command()
@click.argument("name")
@click.option("--aircraft-dir", "aircraft_dirs", multiple=True, help="Directory holding NAME/ (repeatable).")
@click.option("--speeds", default=DEFAULT_SPEEDS, show_default=True, help="Trim sweep A:B:STEP [m/s].")
@click.option("--alt-m", default=500.0, show_default=True, type=float, help="Altitude of the trims [m MSL].")
@click.option("--write-report", is_flag=True,
              help="Also write setup_report.md, its figure and guidance_limits.toml (the measured authority with "
                   "this configuration's limits) beside autopilot.toml; the configuration itself is not changed.")
@_autopilot_options
def check(name: str, aircraft_dirs: tuple[str, ...], speeds: str, alt_m: float, write_report: bool, autopilot: str,
          autopilot_hz: float) -> None:
    """Re-run the verification of NAME's existing autopilot.toml (exit 1 naming the first missed target)."""
    from sim.models.jsbsim import ModelLoadError, resolve_aircraft
    from sim.models.jsbsim.setup import UntrimmableError, check_existing
    from sim.models.jsbsim.setup.run import autopilot_label

    sweep = _speeds(speeds)
    _check_autopilot(autopilot, autopilot_hz)
    try:
        _, config = resolve_aircraft(name, aircraft_dirs)
        r = check_existing(name, config, sweep, alt_m=alt_m, aircraft_dirs=aircraft_dirs, autopilot=autopilot,
                           autopilot_hz=autopilot_hz)
    except ModelLoadError as exc:
        fail(str(exc))
    except (UntrimmableError, ValueError) as exc:
        fail(str(exc), EXIT_BAD_RUN)
    click.echo(f"{name}: verifying {config} with the {autopilot_label(r)}")
    for c in r.cases:
        figs = ", ".join(f"{k} {v:.3g}" for k, v in c.figures if "target" not in k)
        click.echo(f"{'ok    ' if c.ok else 'MISSED'} {c.name} @ {c.speed_mps:g} m/s: {figs}")
    if write_report:
        from sim.models.jsbsim.setup import REPORT_FILE, SNIPPET_FILE, ForeignFileError, report_md
        from sim.models.jsbsim.setup.write import snippet_toml, write_files

        try:
            write_files(config.parent, {REPORT_FILE: report_md(r, f"Verification of {config}"),
                                        SNIPPET_FILE: snippet_toml(name, r.envelope)}, list(r.cases))
        except ForeignFileError as exc:
            fail(str(exc))
    if r.misses:
        fail(f"{name} ({config}): {len(r.misses)} target(s) missed with the {autopilot_label(r)}: {r.misses[0]}",
             EXIT_BAD_RUN)
    click.echo(f"{name} ({config}): verified, {len(r.cases)} cases, {autopilot_label(r)}")


@aircraft.command(name="export-system")
@click.argument("name")
@click.option("--aircraft-dir", "aircraft_dirs", multiple=True, help="Directory holding NAME/ (repeatable).")
@click.option("--physics-hz", default=120.0, show_default=True, type=float, help="JSBSim rate the file is for [Hz].")
@click.option("--autopilot-hz", default=120.0, show_default=True, type=float,
              help="Inner-loop rate [Hz] (attitude and rate loops); must divide --physics-hz.")
@click.option("--outer-hz", default=None, type=float,
              help="Outer-loop rate [Hz] (gain schedule, bank and load-factor demands, speed channel); must divide "
                   "--autopilot-hz. Default: as 6-DOF runs fly it (30 Hz at 120 Hz).")
@click.option("--out", required=True, type=click.Path(dir_okay=False, path_type=Path), help="System file to write.")
@click.option("--force", is_flag=True, help="Replace --out even if it is not a system file formflight wrote.")
def export_system(name: str, aircraft_dirs: tuple[str, ...], physics_hz: float, autopilot_hz: float,
                  outer_hz: float | None, out: Path, force: bool) -> None:
    """Write NAME's autopilot as a JSBSim <system> file (what the 6-DOF model loads into every aircraft).

    Include it in an aircraft with <system file="..."/>; its header says which properties to set.
    """
    from guidance.autopilot import load_autopilot_params
    from guidance.constants import G_MPS2
    from sim.models.defaults import default_outer_hz, nearest_rates, whole_ratio
    from sim.models.jsbsim.autopilot_system import GENERATED_MARK, system_xml
    from sim.models.jsbsim.loading import ModelLoadError, resolve_aircraft

    if not (10.0 <= physics_hz <= 2000.0):
        fail(f"--physics-hz {physics_hz:g} must lie in [10, 2000] Hz (120 is the 6-DOF model's)")
    every = whole_ratio(physics_hz, autopilot_hz)
    if not every:
        fail(f"--autopilot-hz {autopilot_hz:g} must divide --physics-hz {physics_hz:g} (e.g. 120, 60, 40 or 30)")
    outer = default_outer_hz(autopilot_hz) if outer_hz is None else outer_hz
    n_inner = whole_ratio(autopilot_hz, outer)
    if not n_inner:
        near = nearest_rates(autopilot_hz, outer, 2)[::-1]
        fail(f"--outer-hz {outer:g} must divide --autopilot-hz {autopilot_hz:g} (e.g. "
             f"{' or '.join(f'{a:.6g}' for a in near)} with {autopilot_hz:g}, or leave it out: "
             f"{default_outer_hz(autopilot_hz):g})")
    try:
        _, config = resolve_aircraft(name, aircraft_dirs)
        params = load_autopilot_params(config)
    except (ModelLoadError, ValueError) as exc:
        fail(str(exc))
    if out.is_dir():
        fail(f"--out {out}: is a directory; give a file name")
    if out.exists() and not force and (not out.is_file() or GENERATED_MARK not in out.read_text(errors="replace")):
        fail(f"--out {out} exists and is not a system file formflight wrote; choose another --out, or pass --force "
             "to replace it")
    text = system_xml(params, G_MPS2, dt_s=every / physics_hz, execrate=every, outer_execrate=every * n_inner)
    tmp = out.with_name(f".{out.name}.tmp")
    try:
        tmp.write_text(text, encoding="utf-8")
        tmp.replace(out)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        fail(f"--out {out}: cannot write ({exc.strerror})")
    click.echo(f"{name}: autopilot system ({config}), inner loops at {autopilot_hz:g} Hz and outer loops at "
               f"{autopilot_hz / n_inner:g} Hz of {physics_hz:g} Hz, written to {out}")
