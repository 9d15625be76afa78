"""``formflight check`` and ``formflight scenarios``: validate a scenario and say what it will run."""

from __future__ import annotations

import math

import click
import numpy as np

from guidance.formation import transition_clearance_m
from sim.cli.common import (
    ERROR_PREFIX,
    check_start,
    controller_option,
    duration_option,
    fail,
    fmt_value,
    load_with_options,
    model_option,
    seed_option,
    set_option,
)
from sim.cli.notice import announce_compiles
from sim.mission import Mission
from sim.results import uav_name
from sim.scenario import Scenario, ScenarioError, builtin_scenarios, load_scenario
from sim.scenario.budget import WARN_WALL_S
from sim.scenario.schema import P_PER_S_MAX

WARNING_PREFIX = ERROR_PREFIX.replace("error", "warning")


@click.command()
@click.argument("scenario", required=False)
@controller_option
@model_option
@seed_option
@duration_option
@set_option
@click.option(
    "--quick", is_flag=True, help="Validate the file only: do not plan the leader path or trim the 6-DOF aircraft."
)
def check(
    scenario: str | None,
    controller: str | None,
    model: str | None,
    seed: int | None,
    duration_s: float | None,
    sets: tuple[str, ...],
    quick: bool,
) -> None:
    """Validate SCENARIO (file or built-in name), plan and trim as `run` would, and print what it will run.

    Takes the overrides `run` takes (--controller, --model, --seed, --duration, --set), so what it checks is
    what `run` with the same options flies. Exit 0 when `run` can start it; 2 with one line when it cannot (bad
    value, no leader path, unknown aircraft, trim failure, a run too large for memory).
    """
    if not quick:
        announce_compiles()
    scn = load_with_options(scenario, sets, controller=controller, model=model, seed=seed, duration_s=duration_s)
    lines = describe(scn)  # everything is checked before anything is printed: a failure prints one line only
    lines.append(check_start(scn))
    duration_s = None
    mission = None
    if scn.leader.path == "plan":
        if quick:
            lines.append("plan      not checked (--quick): `run` plans first and exits 2 if there is no path")
        else:
            line, mission = _check_plan(scn)
            duration_s = mission.duration_s
            lines.append(line)
    else:
        from sim.mission import build_mission

        mission = build_mission(scn)
    cost = scn.run_cost(duration_s)
    problem = cost.problem()
    if problem is not None:
        fail(problem)
    if scn.leader.path == "straight" and mission is not None:  # a planned path clears the terrain by construction
        lines.append(_check_path(scn, mission, cost.steps))
    lines.append(cost.line())
    warnings = [] if mission is None else deadline_warnings(mission) + short_deadline_warnings(scn, mission)
    if mission is not None and mission.plan is not None and scn.controller.type == "ppfc":
        line, warn = plan_p_bound(scn, mission)
        lines.append(line)
        warnings += warn
    warnings += range_warnings(scn) + crossing_warnings(scn)
    if scn.scenario.model == "jsbsim":
        lines.append("6-DOF     aircraft not loaded or trimmed (--quick)" if quick else _check_trim(scn))
        warnings += authority_warnings(scn)
    for line in lines:
        click.echo(line)
    for w in warnings:
        click.echo(f"{WARNING_PREFIX}{w}", err=True)
    if cost.wall_s > WARN_WALL_S:
        click.echo(f"{WARNING_PREFIX}this run would take about {cost.wall_s / 60:.0f} min", err=True)
    click.echo("OK")


def range_warnings(scn: Scenario) -> list[str]:
    """Formation slots farther from the leader than ``datalink.range_m``: their followers receive nothing there."""
    dl = scn.datalink
    if dl is None or dl.range_m is None:
        return []
    import numpy as np

    far = []
    for name, table in scn.formations.tables().items():
        dist_m = np.linalg.norm(np.asarray(table.offsets_m, dtype=float), axis=1)
        i = int(np.argmax(dist_m))
        if dist_m[i] > dl.range_m:
            far.append((float(dist_m[i]), name, i + 1, int((dist_m > dl.range_m).sum())))
    if not far:
        return []
    d_max_m, name, uav, n = max(far)
    return [f"datalink.range_m = {dl.range_m:g} m is shorter than the slots of {n} follower(s) in {name} (UAV {uav} "
            f"{d_max_m:.1f} m from the leader): in those slots they receive no packet (lost_to_range) and fly on their "
            f"fallback; raise datalink.range_m above {d_max_m:.0f} m if that is not the experiment"]


def short_deadline_warnings(scn: Scenario, mission: Mission) -> list[str]:
    """A planned mission whose formation switches must complete within a transition leg shorter than PPFC's T_s.

    The plan's switches (F1 <-> F2) are due at the end of their transition leg (planner.step_m / leader.speed_mps
    after the command); the envelope reaches its final width only at T_s, so a shorter leg makes them likely missed.
    """
    if mission.plan is None or not any(leg.raw_formation == 2 for leg in mission.plan.legs):
        return []
    leg_s = mission.plan.step_m / mission.plan.speed_mps
    ts = scn.controller.ppfc.ts_s
    if leg_s >= ts - 1e-9:
        return []
    need_m = ts * mission.plan.speed_mps
    return [f"the plan's formation switches are due one transition leg after their command (planner.step_m / "
            f"leader.speed_mps = {leg_s:.2f} s), before controller.ppfc.ts_s = {ts:g} s: the followers will likely "
            f"miss those deadlines (exit 3); raise planner.step_m to >= {need_m:.0f} m or lower ts_s"]


def crossing_warnings(scn: Scenario) -> list[str]:
    """Schedule changes whose followers may meet on the way: moving straight from their old to their new slots at
    the same pace (what the shrinking envelopes make of a change, roughly), two UAVs (the leader at its point)
    come closer than the safety distance, e.g. two slots swapped sides.
    """
    out = []
    prev_name, prev = "the start", np.vstack([np.zeros((1, 3)), np.asarray(scn.initial_offsets_m(), dtype=float)])
    for e in scn.schedule:
        new = scn.formation(e.formation).with_leader()
        d, i, j = min(((_closest_on_the_way(prev[i], new[i], prev[j], new[j]), i, j)
                       for i in range(len(new)) for j in range(i + 1, len(new))), default=(math.inf, 0, 0))
        if d < scn.safety_distance_m:
            out.append(f"the change {prev_name} -> {e.formation} at {e.t_s:g} s: {uav_name(i)} and {uav_name(j)}, "
                       f"moving straight to their new slots at the same pace, come within {d:.1f} m of each other "
                       f"(safety distance {scn.safety_distance_m:g} m; a run may collide, exit 1): give them slots "
                       "on their own sides")
        prev_name, prev = e.formation, new
    return out


def _closest_on_the_way(a0: np.ndarray, a1: np.ndarray, b0: np.ndarray, b1: np.ndarray) -> float:
    """Smallest distance between a0 -> a1 and b0 -> b1 flown in step (both at fraction s of the way, s in [0, 1])."""
    r0, dr = a0 - b0, (a1 - a0) - (b1 - b0)
    den = float(dr @ dr)
    s = 0.0 if den == 0.0 else min(1.0, max(0.0, -float(r0 @ dr) / den))
    return float(np.linalg.norm(r0 + s * dr))


def plan_p_bound(scn: Scenario, mission: Mission) -> tuple[str, list[str]]:
    """The p bound over a planned mission's formation switches (the plan's F1 <-> F2 commands, which the
    schema's check of the schedule cannot see) and a warning when p_per_s is below it.
    """
    pp = scn.controller.ppfc
    names = [c.formation for c in mission.commands]
    e0, p_min = scn.worst_initial_error_m(names), scn.p_min_per_s(names)
    line = (f"          plan: p >= {p_min:.4f} 1/s for ts_s={pp.ts_s:g} over its {len(names)} formation commands "
            f"(worst |e0| {e0:g} m)")
    if pp.p_per_s >= p_min:
        return line, []
    fix = (f"raise p_per_s to at least {math.ceil(p_min * 1000) / 1000:g} or allow a longer ts_s"
           if p_min <= P_PER_S_MAX else  # no allowed p reaches this ts_s (p_min scales with 1 / ts_s)
           f"no p_per_s up to {P_PER_S_MAX:g} reaches it: allow ts_s >= "
           f"{math.ceil(p_min * pp.ts_s / P_PER_S_MAX * 1000) / 1000:g} s")
    return line, [f"controller.ppfc.p_per_s = {pp.p_per_s:g} is below the plan's bound {p_min:.4f} 1/s (its formation "
                  f"switches change the slots by up to {e0:g} m): the followers will likely miss those deadlines "
                  f"(exit 3); {fix}"]


def deadline_warnings(mission: Mission) -> list[str]:
    """Formation commands whose deadline falls after the end of the run: the verdict cannot judge them."""
    return [
        f"{c.formation} commanded at {c.t_s:g} s has its deadline {c.deadline_s:g} s after the end of the run "
        f"({mission.duration_s:g} s): the run cannot show it formed in time (summary.json lists it under "
        "requirements_not_judged); lengthen scenario.duration_s"
        for c in mission.commands
        if c.deadline_s is not None and c.deadline_s > mission.duration_s + 1e-9
    ]


def _check_plan(scn: Scenario) -> tuple[str, Mission]:
    """Plan as `run` does; one summary line and the mission, or exit 2 naming why there is no path.

    A missing path is a property of the input (goal or start inside terrain, a blocked map, a box too small):
    bad input, exit 2, as in `run`, `plan` and `compare`.
    """
    from planner.sparse_astar import PlanningError
    from sim.mission import mission_from_plan, plan_for

    try:
        plan = plan_for(scn)
    except PlanningError as exc:
        fail(f"no leader path ({exc.reason}): {exc}")
    except ValueError as exc:  # inputs the planner itself refuses (e.g. a goal above planner.y_max_m)
        fail(f"planner: {exc}")
    mission = mission_from_plan(scn, plan)
    n_f2 = sum(1 for leg in plan.legs if leg.raw_formation == 2)
    line = (
        f"plan      {len(plan.legs)} legs ({n_f2} in {scn.planner.narrow_formation}), length {plan.length_m:.0f} m "
        f"(smoothed {plan.smoothed_length_m:.0f} m), {len(mission.commands)} formation commands, flight "
        f"{mission.duration_s:.1f} s; planned in {plan.planning_time_s * 1000:.0f} ms"
    )
    return line, mission


#: UAV positions one block of :func:`_check_path` places and checks at once (bounds its memory to a few MB)
_PATH_BLOCK_POINTS = 100_000


def _check_path(scn: Scenario, mission: Mission, n_steps: int) -> str:
    """A straight leader path and its commanded formation's slots against the terrain at the run's n_steps steps.

    Exit 2 at the first step where the leader's reference or a follower's slot is below the terrain (`run` would
    end there in a terrain strike: the leader starts on its straight reference and tracks it, the followers fly
    to their slots); else one line with the lowest clearance. The leader's angles are constant on a straight path,
    so each formation's slots are placed around it once, as the runner places the desired positions
    (sim.runner.desired_setpoints); each step flies the formation last commanded by then.
    """
    import numpy as np

    from guidance.leader import sample_reference
    from sim.runner import desired_setpoints
    from sim.state import PSI, THETA, V

    dt = scn.scenario.dt_s
    lead = scn.leader
    terrain = scn.terrain_map()
    names = tuple(scn.formations.tables())
    n = scn.n_followers + 1
    # slots by formation index, the last row (index -1) the start offsets (before any command), then placed around
    # a leader at the origin: offsets_m[f] (n, 3), the leader's row zero, in the inertial frame
    slots = np.stack([scn.formation(name).array() for name in names]
                     + [np.asarray(scn.initial_offsets_m(), dtype=float).reshape(-1, 3)])
    m = len(slots)
    x = np.zeros((m, 1, 6))
    x[:, 0, V] = lead.speed_mps
    x[:, 0, THETA], x[:, 0, PSI] = math.radians(lead.theta_deg), math.radians(lead.psi_deg)
    offsets_m, v_des = np.empty((m, n, 3)), np.empty((m, n, 3))
    desired_setpoints(offsets_m, v_des, x, np.zeros((m, 2)), np.zeros((m, 3)), np.zeros((m, 3)), slots)
    # the terrain is queried once per column: UAVs stacked at one (x, z) offset (a level 3-D fleet) share it
    columns = [np.unique(o[:, [0, 2]], axis=0, return_inverse=True) for o in offsets_m]
    cmd_t = np.array([c.t_s for c in mission.commands], dtype=float)
    cmd_f = np.array([names.index(c.formation) for c in mission.commands] + [-1], dtype=np.intp)

    def formation_at(t_s: np.ndarray) -> np.ndarray:
        """The formation index of each step: the last command fired by then (t_s <= t + 1e-9, as the runner)."""
        return cmd_f[np.searchsorted(cmd_t, t_s + 1e-9, side="right") - 1]

    def who(i: int, f: int) -> str:
        return "the leader (UAV 0)" if i == 0 else f"UAV {i}'s slot in {names[f] if f >= 0 else 'its start offsets'}"

    block = max(1, _PATH_BLOCK_POINTS // n)
    low = (math.inf, 0, 0)  # (clearance, step, UAV) of the lowest point of the run
    first = ""  # what is below the terrain at the first step where anything is
    for k0 in range(0, n_steps, block):
        t = np.arange(k0, min(n_steps, k0 + block), dtype=np.float64) * dt
        ref_p = sample_reference(mission.reference, t)[0]
        f_k = formation_at(t)
        p = ref_p[:, None, :] + offsets_m[f_k]
        clr = np.empty(p.shape[:2])
        for f in np.unique(f_k):
            at = f_k == f
            xz, col = columns[f]
            ground = terrain.height_m(ref_p[at, 0, None] + xz[:, 0], ref_p[at, 2, None] + xz[:, 1])
            clr[at] = p[at, :, 1] - ground[:, col.reshape(-1)]
        j = int(np.argmin(clr))
        if clr.flat[j] < low[0]:
            low = (float(clr.flat[j]), k0 + j // n, j % n)
        bad = np.flatnonzero(clr.min(axis=1) < 0)
        if bad.size and not first:
            k = int(bad[0])
            i = int(np.argmin(clr[k]))
            beside = "" if i == 0 else f" (the leader {clr[k, 0]:.1f} m above it)"
            depth = float(-clr[k, i])
            first = (f"at t={t[k]:.2f} s: {who(i, int(f_k[k]))} is {depth:.{1 if depth >= 0.1 else 3}f} m below "
                     f"the surface at x={p[k, i, 0]:.0f} m, z={p[k, i, 2]:.0f} m{beside}")
    if first:
        deepest = math.ceil(-low[0] * 10.0) / 10.0
        fail(f"the straight leader path meets the terrain {first}, so `run` would end in a terrain strike; raise "
             f"leader.position_m y by more than {deepest:.1f} m (the deepest point of the run) with a margin, change "
             'leader.psi_deg or leader.theta_deg, or use leader.path = "plan"')
    c, k, i = low
    lowest = who(i, int(formation_at(np.array([k * dt]))[0])).replace(" (UAV 0)", "")
    return (f"path      straight for {(n_steps - 1) * dt:g} s ({n_steps:,} steps), formation slots included: lowest "
            f"{c:.1f} m above the terrain ({lowest} at t={k * dt:.2f} s)")


def _check_trim(scn: Scenario) -> str:
    """Load the aircraft and trim every UAV at its initial state as `run` does; exit 2 with the reason if not."""
    import numpy as np

    from sim.runner import build_model, initial_state
    from sim.state import THETA

    try:
        vehicle = build_model(scn)
    except ImportError as exc:  # jsbsim is imported only here, on demand
        fail(f"the 6-DOF model needs the jsbsim package ({exc}); reinstall formflight with its dependencies")
    except ValueError as exc:  # ModelLoadError (unknown aircraft, lists those available) and bad model settings
        fail(str(exc))
    try:
        rng = np.random.default_rng(scn.scenario.seed)
        x0 = initial_state(scn, rng)
        g = scn.g_mps2
        u0 = np.column_stack([g * np.sin(x0[:, THETA]), g * np.cos(x0[:, THETA]), np.zeros(len(x0))])
        vehicle.reset(x0, u0, rng=rng)
    except ValueError as exc:  # TrimError names the UAV, its speed, altitude and the likely cause
        fail(str(exc))
    finally:
        vehicle.close()
    j = scn.jsbsim
    outer_hz = float(getattr(vehicle, "outer_hz", j.autopilot_hz))
    return (
        f"6-DOF     {j.aircraft}: {len(x0)} UAVs trimmed at their initial states (physics {j.physics_hz:g} Hz, "
        f"autopilot {j.autopilot} {j.autopilot_hz:g} Hz (outer loops {outer_hz:g} Hz), "
        f"wind {list(j.wind_ned_mps)} m/s NED, turbulence {j.turbulence})"
    )


def authority_warnings(scn: Scenario) -> list[str]:
    """What a 6-DOF scenario asks beyond the aircraft's measured authority (its guidance_limits.toml, written by
    `formflight aircraft setup` beside autopilot.toml); one line per key, none when the aircraft has no snippet.
    """
    import tomllib

    from sim.models.jsbsim import resolve_aircraft
    from sim.models.jsbsim.setup import SNIPPET_FILE

    j = scn.jsbsim
    try:
        _, config = resolve_aircraft(j.aircraft, j.aircraft_dirs)
    except ValueError:
        return []
    snippet = config.parent / SNIPPET_FILE
    if not snippet.is_file():
        return []
    try:
        env = tomllib.loads(snippet.read_text())
        lim, pp = env["limits"], env["controller"]["ppfc"]
        asks = [("limits.nx_max", scn.limits.nx_max, lim["nx_max"], ">"),
                ("limits.ny_max", scn.limits.ny_max, lim["ny_max"], ">"),
                ("limits.nz_max", scn.limits.nz_max, lim["nz_max"], ">")]
        if scn.controller.type == "ppfc":
            p = scn.controller.ppfc
            asks += [("controller.ppfc.p_per_s", p.p_per_s, pp["p_per_s"], ">"),
                     ("controller.ppfc.ts_s", p.ts_s, pp["ts_s"], "<"),
                     ("controller.ppfc.k3_per_s", p.k3_per_s, pp["k3_per_s"], ">")]
    except (KeyError, TypeError, tomllib.TOMLDecodeError) as exc:
        return [f"{snippet}: unreadable ({exc}); re-run `formflight aircraft setup {j.aircraft}`"]
    out = []
    for key, asked, measured, worse in asks:
        if (asked > measured) if worse == ">" else (asked < measured):
            bound = "at most" if worse == ">" else "at least"
            out.append(f"{key} = {asked:g} asks more of {j.aircraft} than it can do: its measured authority allows "
                       f"{bound} {measured:g} ({snippet})")
    return out


def describe(scn: Scenario) -> list[str]:
    """Human-readable account of what a scenario will run."""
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
        lines.append(f"formation {name}: closest pair {d:.1f} m ({uav_name(i)}-{uav_name(j)})")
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
            f"controller PPFC k1={pp.k1:g} k2={pp.k2:g} k3_per_s={pp.k3_per_s:g} tau2_s={pp.tau2_s:g} "
            f"varpi0_factor={pp.varpi0_factor:g} varpi_inf_m={pp.varpi_inf_m:g} p_per_s={pp.p_per_s:g} "
            f"l_up/l_down={pp.l_up:g}/{pp.l_down:g} cross_term={pp.cross_term} funnel_reset={pp.funnel_reset}"
        )
        if scn.schedule:
            p_min = scn.p_min_per_s()
            t_env = _envelope_time(scn)
            lines.append(
                f"          p >= {p_min:.4f} 1/s for ts_s={pp.ts_s:g} ({pp.p_bound} bound, the schedule's worst "
                f"|e0| {scn.worst_initial_error_m():g} m); envelope below {scn.formations.formed_tolerance_m:g} m "
                f"after {fmt_value(t_env, 's')}"
            )
    else:
        dp = c.dsfc.params()
        lines.append(
            f"controller DSFC ({c.dsfc.preset}) k1_per_s={dp.k1_per_s:g} k3_per_s={dp.k3_per_s:g} tau2_s={dp.tau2_s:g}"
        )
    lim = scn.limits
    lines.append(
        f"limits    nx_max={lim.nx_max:g} ny_max={lim.ny_max:g} nz_max={lim.nz_max:g} saturation={lim.saturation}"
    )
    ter = scn.terrain
    kinds = (("peak", "peaks", ter.peaks), ("cylinder", "cylinders", ter.cylinders), ("box", "boxes", ter.boxes))
    extra = ", ".join(f"{len(v)} {one if len(v) == 1 else many}" for one, many, v in kinds if v)
    dem = scn.terrain_map().dem if ter.map == "dem" else None
    lines.append(f"terrain   {ter.map}" + (f" + {extra}" if extra else "") + (f": {dem.source}" if dem else ""))
    lines += _describe_info(scn)
    return lines


def _describe_info(scn: Scenario) -> list[str]:
    """The [datalink] and [navigation] lines (none when both are absent: the ideal link and perfect navigation)."""
    out = []
    dl = scn.datalink
    if dl is not None:
        lat = f"{dl.latency} {dl.latency_ms:g} ms"
        if dl.latency in ("uniform", "normal"):
            lat += f" (jitter {dl.latency_jitter_ms:g} ms)"
        elif dl.latency == "lognormal":
            lat += f" median (log sigma {dl.latency_log_sigma:g})"
        if dl.loss == "gilbert-elliott":
            p_gb, p_bg = dl.ge_probabilities()
            loss = (f"Gilbert-Elliott p_gb={p_gb:.4g} p_bg={p_bg:.4g} loss good/bad {dl.ge_loss_good:g}/"
                    f"{dl.ge_loss_bad:g}: stationary loss rate {dl.stationary_loss:.2%}")
        else:
            loss = f"Bernoulli: loss rate {dl.stationary_loss:.2%}"
        reach = "unlimited range" if dl.range_m is None else f"range {dl.range_m:g} m"
        reach += ", terrain line of sight" if dl.line_of_sight else ""
        who = "leader -> followers" if dl.topology == "leader" else "every UAV -> every other UAV"
        out.append(f"datalink  topology {dl.topology}: {who} at {dl.rate_hz:g} Hz, latency {lat}, {loss}; {reach}")
        out.append(
            f"          followers: {dl.extrapolation}, timeout {dl.timeout_ms:g} ms -> {dl.fallback}"
            f"{', packets may reorder' if dl.reorder else ''}"
        )
        if dl.topology == "all":
            out.append("          followers fly on the leader's messages; the neighbours' are recorded "
                       "(summary followers[i].link.neighbours)")
    nav = scn.navigation
    if nav is not None:
        out.append(
            f"navigation {nav.rate_hz:g} Hz fixes, sigma {nav.position_sigma_m:g} m / {nav.velocity_sigma_mps:g} m/s, "
            f"Gauss-Markov bias sigma {nav.bias_sigma_m:g} m (tau {nav.bias_tau_s:g} s)"
        )
    return out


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
