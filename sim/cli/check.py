"""``formflight check`` and ``formflight scenarios``: validate a scenario and say what it will run."""

from __future__ import annotations

import math

import click

from sim.cli.common import fmt_value, load_or_fail
from sim.scenario import Scenario, ScenarioError, builtin_scenarios, load_scenario


@click.command()
@click.argument("scenario", required=False)
def check(scenario: str | None) -> None:
    """Validate SCENARIO (file or built-in name) and print what it will run."""
    scn = load_or_fail(scenario)
    for line in describe(scn):
        click.echo(line)
    click.echo("OK")


def describe(scn: Scenario) -> list[str]:
    """Human-readable account of what a scenario will run."""
    from guidance.formation import transition_clearance_m

    s, c, lead = scn.scenario, scn.controller, scn.leader
    lines = [f"scenario  {scn.name}: {s.description}".rstrip(": ")]
    dur = s.duration_s
    steps = "from the plan" if dur is None else f"{int(round(dur / s.dt_s))} steps"
    lines.append(
        f"run       model={s.model}  duration={'plan length / V' if dur is None else f'{dur:g} s'}  "
        f"dt={s.dt_s:g} s ({steps})  seed={s.seed}"
    )
    lines.append(
        f"leader    start {list(lead.position_m)} m, V={lead.speed_mps:g} m/s, theta={lead.theta_deg:g} deg, "
        f"psi={lead.psi_deg:g} deg, path={lead.path}"
    )
    start = scn.followers.initial if scn.followers.initial_offsets_m is None else "explicit offsets"
    lines.append(f"followers {scn.n_followers}, starting at {start} (sigma {scn.followers.initial_sigma_m:g} m)")
    for name in scn.formation_names():
        f = scn.formation(name)
        d, i, j = f.closest_pair()
        lines.append(f"formation {name}: closest pair {d:.1f} m ({'L' if i == 0 else 'F' + str(i)}-F{j})")
    names = scn.formation_names()
    for a in names:
        for b in names:
            if a != b and scn.formation(a).contains(scn.formation(b)):
                dd, i, j = transition_clearance_m(scn.formation(a), scn.formation(b))
                lines.append(f"          {b} lies inside {a} (R31); {a}<->{b} transition clearance >= {dd:.1f} m")
    lines.append(
        f"          safety distance {scn.safety_distance_m:g} m, formed within {scn.formations.formed_tolerance_m:g} m"
    )
    for e in scn.schedule:
        lines.append(f"schedule  t={e.t_s:g} s -> {e.formation}")
    if c.type == "ppfc":
        pp = c.ppfc
        lines.append(
            f"controller PPFC k1={pp.k1:g} k2={pp.k2:g} k3={pp.k3_per_s:g} 1/s tau2={pp.tau2_s:g} s "
            f"varpi0={pp.varpi0_factor:g}|e0| varpi_inf={pp.varpi_inf_m:g} m p={pp.p_per_s:g} 1/s "
            f"l_up/l_down={pp.l_up:g}/{pp.l_down:g} cross_term={pp.cross_term} funnel_reset={pp.funnel_reset}"
        )
        if scn.schedule:
            p_min = scn.p_min_per_s()
            t_env = _envelope_time(scn)
            lines.append(
                f"          p >= {p_min:.4f} 1/s for Ts={pp.ts_s:g} s ({pp.p_bound} bound, worst |e0| "
                f"{scn.worst_initial_error_m():g} m); envelope below {scn.formations.formed_tolerance_m:g} m "
                f"after {fmt_value(t_env, 's')}"
            )
    else:
        dp = c.dsfc.params()
        lines.append(
            f"controller DSFC ({c.dsfc.preset}) k1={dp.k1_per_s:g} 1/s k3={dp.k3_per_s:g} 1/s tau2={dp.tau2_s:g} s"
        )
    lim = scn.limits
    lines.append(f"limits    n_x={lim.nx_max:g} n_y={lim.ny_max:g} n_z={lim.nz_max:g} ({lim.saturation})")
    lines.append(f"terrain   {scn.terrain.map}")
    return lines


def _envelope_time(scn: Scenario) -> float | None:
    """When l_up * varpi(t) of the worst channel drops below the formed tolerance."""
    pp = scn.controller.ppfc
    e0 = scn.worst_initial_error_m()
    w0 = max(pp.varpi0_factor * e0, pp.varpi0_min_m)
    tol = scn.formations.formed_tolerance_m / pp.l_up
    if tol <= pp.varpi_inf_m:
        return None
    return math.log((w0 - pp.varpi_inf_m) / (tol - pp.varpi_inf_m)) / pp.p_per_s if w0 > tol else 0.0


@click.command()
def scenarios() -> None:
    """List the built-in scenarios."""
    for name, path in builtin_scenarios().items():
        try:
            desc = load_scenario(path).scenario.description
        except ScenarioError as exc:
            desc = f"(invalid: {exc})"
        click.echo(f"{name:28s} {desc}")
