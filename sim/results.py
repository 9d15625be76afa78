"""Results as data: the arrays a run produces (saved to and loaded from a run directory) and its typed summary.

:class:`RunSummary` holds the figures of merit unrounded; :meth:`RunSummary.to_json` is the only place they are
rounded, into exactly the summary.json layout. Presentation (CSV, figures) lives in :mod:`sim.output.rundir` and
:mod:`sim.output.plots`.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from sim.state import FloatArray, Outcome

if TYPE_CHECKING:
    from planner.plan import Plan

NPZ_NAME = "timeseries.npz"
SCENARIO_JSON = "scenario.resolved.json"


@dataclass(frozen=True, slots=True)
class CommandEvent:
    """A formation command as the run issued it: the step time it took effect [s], the formation, its deadline."""

    t_s: float
    formation: str
    deadline_s: float | None = None

    def to_json(self) -> dict[str, Any]:
        """The events_json entry of timeseries.npz."""
        return {"t_s": self.t_s, "formation": self.formation, "deadline_s": self.deadline_s}


@dataclass(slots=True)
class SimResult:
    """Full-rate arrays of one run (T guidance steps, n UAVs, nf = n - 1 followers; row 0 is the leader).

    Attributes
    ----------
    t_s : (T,) time of each sample [s] (sample k is at k * dt_s).
    x : (T, n, 6) state, columns :data:`sim.state.STATE_COLUMNS` (paper frame).
    u_cmd_mps2 : (T, n, 3) applied (saturated) specific-force command, trajectory frame.
    u_raw_mps2 : (T, n, 3) command before saturation.
    p_des_m, v_des_mps : (T, n, 3) desired position / inertial velocity (paper frame).
    err_m : (T, nf, 3) follower position error e1 = X1 - X1c in the leader trajectory frame.
    bound_lo_m, bound_up_m : (T, nf, 3) prescribed envelope -l_down*varpi(t) and l_up*varpi(t).
    formation_index : (T,) index into ``formation_names`` of the formation commanded at each sample.
    extra : named (T, n) or (T, n, 3) telemetry arrays from the model (alpha_rad, elevator_norm, ...).
    """

    t_s: FloatArray
    x: FloatArray
    u_cmd_mps2: FloatArray
    u_raw_mps2: FloatArray
    p_des_m: FloatArray
    v_des_mps: FloatArray
    err_m: FloatArray
    bound_lo_m: FloatArray
    bound_up_m: FloatArray
    formation_index: np.ndarray
    formation_names: tuple[str, ...]
    events: tuple[CommandEvent, ...] = ()
    extra: dict[str, FloatArray] = field(default_factory=dict)

    @property
    def n_uav(self) -> int:
        """Number of UAVs including the leader."""
        return int(self.x.shape[1])

    def save_npz(self, run_dir: Path) -> Path:
        """Write every array to ``run_dir/timeseries.npz`` (compressed)."""
        path = Path(run_dir) / NPZ_NAME
        arrays: dict[str, Any] = {
            "t_s": self.t_s,
            "x": self.x,
            "u_cmd_mps2": self.u_cmd_mps2,
            "u_raw_mps2": self.u_raw_mps2,
            "p_des_m": self.p_des_m,
            "v_des_mps": self.v_des_mps,
            "err_m": self.err_m,
            "bound_lo_m": self.bound_lo_m,
            "bound_up_m": self.bound_up_m,
            "formation_index": self.formation_index,
            "formation_names": np.array(self.formation_names),
            "events_json": np.array(json.dumps([ev.to_json() for ev in self.events])),
        }
        for k, v in self.extra.items():
            arrays[f"extra__{k}"] = v
        np.savez_compressed(path, **arrays)
        return path


def load_result(run_dir: Path | str) -> SimResult:
    """Read ``timeseries.npz`` of a run directory back into a :class:`SimResult`."""
    path = Path(run_dir) / NPZ_NAME
    if not path.is_file():
        raise FileNotFoundError(f"{path} not found: is {run_dir} a formflight run directory (formflight run --out)?")
    with np.load(path, allow_pickle=False) as z:
        extra = {k[len("extra__") :]: z[k] for k in z.files if k.startswith("extra__")}
        return SimResult(
            t_s=z["t_s"],
            x=z["x"],
            u_cmd_mps2=z["u_cmd_mps2"],
            u_raw_mps2=z["u_raw_mps2"],
            p_des_m=z["p_des_m"],
            v_des_mps=z["v_des_mps"],
            err_m=z["err_m"],
            bound_lo_m=z["bound_lo_m"],
            bound_up_m=z["bound_up_m"],
            formation_index=z["formation_index"],
            formation_names=tuple(str(s) for s in z["formation_names"]),
            events=tuple(CommandEvent(**ev) for ev in json.loads(str(z["events_json"]))),
            extra=extra,
        )


def load_resolved_scenario(run_dir: Path | str) -> dict[str, Any]:
    """The resolved scenario (every default filled in) a run was made from, as written next to its outputs."""
    return json.loads((Path(run_dir) / SCENARIO_JSON).read_text())


# ---- the typed summary (summary.json) ----------------------------------------------------------------------


def _r(v: float | None, nd: int = 4) -> float | None:
    """The rounding of summary.json: ``nd`` decimals, None kept (non-finite values become null on writing)."""
    return None if v is None else round(float(v), nd)


def fmt_quantity(v: float) -> str:
    """A number in one-line messages and verdict reasons: 3 significant digits, whole numbers from 1000."""
    return f"{v:.0f}" if abs(v) >= 999.5 else f"{v:.3g}"


def uav_name(i: int) -> str:
    """The UAV label of the figures and messages: L for the leader (index 0), U1..Un for the followers."""
    return "L" if i == 0 else f"U{i}"


@dataclass(frozen=True, slots=True)
class Requirements:
    """What a run must achieve to pass, beyond completing (from the scenario's ``[requirements]``).

    ``envelope_tolerance_m`` is the largest PPFC envelope violation allowed [m]; None: no envelope check (DSFC).
    A False flag switches that check off (reported as null).
    """

    envelope_tolerance_m: float | None = None
    formed_by_deadline: bool = True
    safety_distance_kept: bool = True

    def __post_init__(self) -> None:
        tol = self.envelope_tolerance_m
        if tol is not None and not (math.isfinite(tol) and tol >= 0):
            raise ValueError(f"Requirements: envelope_tolerance_m {tol} must be a finite number >= 0")


#: the checks of the verdict, in summary.json order
REQUIREMENT_CHECKS = ("completed", "formed_by_deadline", "safety_distance_kept", "envelope_kept")


@dataclass(frozen=True, slots=True)
class FormationEvent:
    """One formation command and how it was met (times in simulated seconds, unrounded).

    ``formed_by_deadline`` is None when the command has no deadline, or when the run could not judge it: not
    formed when the next command came or the run ended, before its deadline (see requirements_not_judged).
    """

    t_command_s: float
    formation: str
    formed_at_s: float | None
    forming_time_s: float | None
    deadline_s: float | None
    formed_by_deadline: bool | None
    settled_at_s: float | None

    def __post_init__(self) -> None:
        if self.formed_at_s is not None and self.formed_at_s < self.t_command_s - 1e-9:
            raise ValueError(f"FormationEvent {self.formation}: formed_at_s {self.formed_at_s} before its command")
        if self.deadline_s is None and self.formed_by_deadline is not None:
            raise ValueError(f"FormationEvent {self.formation}: formed_by_deadline without a deadline_s")

    def to_json(self) -> dict[str, Any]:
        """The summary.json ``formation_events`` entry (rounded to 4 decimals)."""
        return {
            "t_command_s": _r(self.t_command_s),
            "formation": self.formation,
            "formed_at_s": _r(self.formed_at_s),
            "forming_time_s": _r(self.forming_time_s),
            "deadline_s": _r(self.deadline_s),
            "formed_by_deadline": self.formed_by_deadline,
            "settled_at_s": _r(self.settled_at_s),
        }


@dataclass(frozen=True, slots=True)
class UnflownCommand:
    """A formation command of the mission the run never flew: due at or after its end (runner -> metrics)."""

    formation: str
    t_command_s: float
    deadline_s: float | None

    def to_json(self) -> dict[str, Any]:
        """The summary.json ``commands_not_flown`` entry."""
        return {"formation": self.formation, "t_command_s": _r(self.t_command_s), "deadline_s": _r(self.deadline_s)}


def command_judged(formed_at_s: float | None, deadline_s: float | None, end_s: float) -> bool:
    """Whether a command can be judged: formed, or without a deadline, or its deadline before ``end_s``.

    ``end_s`` is when the command stopped being the one flown: the next command, or the run's end (a command
    superseded before its deadline, or a run ending before it, cannot have missed that deadline).
    """
    return formed_at_s is not None or deadline_s is None or deadline_s <= end_s + 1e-9


def _judged(ev: FormationEvent, end_s: float) -> bool:
    return command_judged(ev.formed_at_s, ev.deadline_s, end_s)


def _command_ends_s(events: Sequence[FormationEvent], sim_time_s: float) -> list[float]:
    """When each command stopped being flown: the next command's time, the last one the run's end."""
    return [min(nxt.t_command_s, sim_time_s) for nxt in events[1:]] + [sim_time_s] if events else []


def _late(ev: FormationEvent) -> bool:
    """True when a command missed its deadline, or (without a deadline) never formed before the next command."""
    return ev.formed_by_deadline is False if ev.deadline_s is not None else ev.formed_at_s is None


@dataclass(frozen=True, slots=True)
class NeighbourRecord:
    """Topology "all": what each follower held of every other follower's broadcast (runner -> metrics).

    ``msg_age_s`` (T, nf, nf): [k, s, r] age at step k of the newest message of follower s held by follower r
    (the diagonal, a follower itself, is NaN); ``sent`` and ``lost`` (nf, nf): packets follower s sent to
    follower r and those lost (loss model, range, terrain; diagonal 0).
    """

    msg_age_s: FloatArray
    sent: np.ndarray
    lost: np.ndarray

    def __post_init__(self) -> None:
        nf = self.sent.shape[0]
        if self.sent.shape != (nf, nf) or self.lost.shape != (nf, nf):
            raise ValueError(f"NeighbourRecord: sent {self.sent.shape} / lost {self.lost.shape}, expected ({nf}, {nf})")
        if self.msg_age_s.ndim != 3 or self.msg_age_s.shape[1:] != (nf, nf):
            raise ValueError(f"NeighbourRecord.msg_age_s: shape {self.msg_age_s.shape}, expected (T, {nf}, {nf})")
        if (self.lost > self.sent).any():
            raise ValueError("NeighbourRecord: more packets lost than sent on a link")


@dataclass(frozen=True, slots=True)
class LinkRecord:
    """What the information layer saw in a run with a [datalink] or [navigation] (runner -> metrics).

    Per follower (nf,): packets the leader sent it, delivered, lost to the loss model, to range, to terrain;
    per step (T, nf): ``received`` (a packet arrived this step), ``on_fallback`` (newest message older than the
    timeout), ``msg_age_s`` (age of the leader information used) and ``est_err_m`` (T, nf, 3) (estimated
    minus true relative position, leader trajectory axes). ``datalink`` False: navigation only (ideal link).
    """

    datalink: bool
    sent: np.ndarray
    delivered: np.ndarray
    lost_model: np.ndarray
    lost_range: np.ndarray
    lost_terrain: np.ndarray
    received: np.ndarray
    on_fallback: np.ndarray
    msg_age_s: FloatArray
    est_err_m: FloatArray
    #: topology "all": the followers' broadcasts to each other (None: topology "leader")
    neighbours: NeighbourRecord | None = None

    def __post_init__(self) -> None:
        nf = self.sent.shape[0]
        for name in ("delivered", "lost_model", "lost_range", "lost_terrain"):
            if getattr(self, name).shape != (nf,):
                raise ValueError(f"LinkRecord.{name}: shape {getattr(self, name).shape}, expected ({nf},)")
        t = self.received.shape[0]
        for name in ("received", "on_fallback", "msg_age_s"):
            if getattr(self, name).shape != (t, nf):
                raise ValueError(f"LinkRecord.{name}: shape {getattr(self, name).shape}, expected ({t}, {nf})")
        if self.est_err_m.shape != (t, nf, 3):
            raise ValueError(f"LinkRecord.est_err_m: shape {self.est_err_m.shape}, expected ({t}, {nf}, 3)")
        nb = self.neighbours
        if nb is not None and nb.msg_age_s.shape != (t, nf, nf):
            raise ValueError(f"LinkRecord.neighbours: age shape {nb.msg_age_s.shape}, expected ({t}, {nf}, {nf})")


@dataclass(frozen=True, slots=True)
class NeighbourSummary:
    """Topology "all": one follower's view of the other followers' broadcasts (``link.neighbours`` in summary.json).

    ``count`` other followers; age [s] of their newest messages it held, mean over steps and neighbours and
    max; ``loss_fraction`` of the packets they sent it that were lost (not those in flight at the end).
    """

    count: int
    msg_age_mean_s: float
    msg_age_max_s: float
    loss_fraction: float

    def __post_init__(self) -> None:
        if not 0.0 <= self.loss_fraction <= 1.0:
            raise ValueError(f"NeighbourSummary: loss_fraction {self.loss_fraction} outside [0, 1]")
        if self.count < 0 or self.msg_age_max_s < self.msg_age_mean_s - 1e-12:
            raise ValueError("NeighbourSummary: negative count or max age below the mean")

    def to_json(self) -> dict[str, Any]:
        """The ``neighbours`` entry of a follower's ``link`` (rounded to 4 decimals)."""
        return {
            "count": self.count,
            "msg_age_mean_s": _r(self.msg_age_mean_s),
            "msg_age_max_s": _r(self.msg_age_max_s),
            "loss_fraction": _r(self.loss_fraction),
        }


@dataclass(frozen=True, slots=True)
class LinkSummary:
    """One follower's information figures (summary.json ``followers[i].link``; only with [datalink]/[navigation]).

    Message age [s] of the leader information it used (mean, 95th percentile, max); ``loss_fraction`` of the
    leader's packets to it lost (loss model, range, terrain; not those in flight at the end);
    ``longest_outage_s``: longest time without a packet arriving (start to end); ``fallback_time_s`` and
    ``fallback_entries``: time on the fallback and how often it began (``fallback_spans_s``: when, the
    fallback events; each step on the fallback counts as its dt, so ``fallback_time_s`` = steps on it x dt =
    the spans' total); estimation error [m]: RMS and max of the norm of estimated minus true relative position.
    """

    msg_age_mean_s: float
    msg_age_p95_s: float
    msg_age_max_s: float
    packets_sent: int
    packets_delivered: int
    loss_fraction: float
    lost_to_range: int
    lost_to_terrain: int
    longest_outage_s: float
    fallback_time_s: float
    fallback_entries: int
    est_error_rms_m: float
    est_error_max_m: float
    #: each time on the fallback: [start, end) [s], start = its first step on the fallback, end = its last + dt
    #: (a one-step outage lasts dt; one lasting to the run's end ends dt after the last sample); they add up to
    #: ``fallback_time_s``
    fallback_spans_s: tuple[tuple[float, float], ...] = ()
    #: topology "all": the other followers' broadcasts as this follower held them (None: topology "leader")
    neighbours: NeighbourSummary | None = None

    def __post_init__(self) -> None:
        if len(self.fallback_spans_s) != self.fallback_entries:
            raise ValueError("LinkSummary: one fallback span per fallback entry")
        if any(b <= a for a, b in self.fallback_spans_s):
            raise ValueError("LinkSummary: a fallback span must end after it starts")
        if abs(sum(b - a for a, b in self.fallback_spans_s) - self.fallback_time_s) > 1e-6:
            raise ValueError("LinkSummary: the fallback spans must add up to fallback_time_s")
        if not 0.0 <= self.loss_fraction <= 1.0:
            raise ValueError(f"LinkSummary: loss_fraction {self.loss_fraction} outside [0, 1]")
        if self.packets_delivered > self.packets_sent:
            raise ValueError("LinkSummary: more packets delivered than sent")

    def to_json(self) -> dict[str, Any]:
        """The ``link`` entry of a follower in summary.json (rounded to 4 decimals)."""
        return {
            "msg_age_mean_s": _r(self.msg_age_mean_s),
            "msg_age_p95_s": _r(self.msg_age_p95_s),
            "msg_age_max_s": _r(self.msg_age_max_s),
            "packets_sent": self.packets_sent,
            "packets_delivered": self.packets_delivered,
            "loss_fraction": _r(self.loss_fraction),
            "lost_to_range": self.lost_to_range,
            "lost_to_terrain": self.lost_to_terrain,
            "longest_outage_s": _r(self.longest_outage_s),
            "fallback_time_s": _r(self.fallback_time_s),
            "fallback_entries": self.fallback_entries,
            "est_error_rms_m": _r(self.est_error_rms_m),
            "est_error_max_m": _r(self.est_error_max_m),
            "fallback_spans_s": [[_r(a), _r(b)] for a, b in self.fallback_spans_s],
            **({} if self.neighbours is None else {"neighbours": self.neighbours.to_json()}),
        }


@dataclass(frozen=True, slots=True)
class FollowerSummary:
    """Figures of merit of one follower (``id`` 1..nf; UAV index = id)."""

    id: int
    formation_time_s: float | None
    max_bound_violation_m: float
    max_overshoot_m: float
    min_separation_m: float
    min_terrain_clearance_m: float
    max_accel_ratio: float
    max_raw_accel_ratio: float
    saturated_fraction: float
    final_error_m: tuple[float, float, float]
    #: only with a [datalink] or [navigation] (else left out of summary.json)
    link: LinkSummary | None = None

    def __post_init__(self) -> None:
        if self.id < 1:
            raise ValueError(f"FollowerSummary: id {self.id} must be >= 1 (0 is the leader)")
        if len(self.final_error_m) != 3:
            raise ValueError(f"FollowerSummary {self.id}: final_error_m needs 3 components")

    def to_json(self) -> dict[str, Any]:
        """The summary.json ``followers`` entry (rounded to 4 decimals)."""
        return {
            "id": self.id,
            "formation_time_s": _r(self.formation_time_s),
            "max_bound_violation_m": _r(self.max_bound_violation_m),
            "max_overshoot_m": _r(self.max_overshoot_m),
            "min_separation_m": _r(self.min_separation_m),
            "min_terrain_clearance_m": _r(self.min_terrain_clearance_m),
            "max_accel_ratio": _r(self.max_accel_ratio),
            "max_raw_accel_ratio": _r(self.max_raw_accel_ratio),
            "saturated_fraction": _r(self.saturated_fraction),
            "final_error_m": [_r(v) for v in self.final_error_m],
            **({} if self.link is None else {"link": self.link.to_json()}),
        }


@dataclass(frozen=True, slots=True)
class PlanSummary:
    """The leader plan a planned mission flew (summary.json ``plan``; plan.json has the full plan)."""

    length_m: float
    smoothed_length_m: float
    cost_c_m: float
    step_m: float
    planning_time_s: float
    expansions: int
    legs: tuple[int, ...]
    n_f2_legs: int
    smoothed_clearance_ok: bool

    @classmethod
    def from_plan(cls, plan: Plan) -> PlanSummary:
        """The headline figures of a planner result."""
        return cls(
            length_m=plan.length_m,
            smoothed_length_m=plan.smoothed_length_m,
            cost_c_m=plan.cost_c_m,
            step_m=plan.step_m,
            planning_time_s=plan.planning_time_s,
            expansions=plan.expansions,
            legs=tuple(leg.formation for leg in plan.legs),
            n_f2_legs=plan.n_f2_legs,
            smoothed_clearance_ok=plan.smoothing.clearance_ok,
        )

    def to_json(self) -> dict[str, Any]:
        """The summary.json ``plan`` entry (lengths to 2 decimals, planning time to 4)."""
        return {
            "length_m": round(self.length_m, 2),
            "smoothed_length_m": round(self.smoothed_length_m, 2),
            "cost_c_m": self.cost_c_m,
            "step_m": self.step_m,
            "planning_time_s": round(self.planning_time_s, 4),
            "expansions": self.expansions,
            "legs": list(self.legs),
            "n_f2_legs": self.n_f2_legs,
            "smoothed_clearance_ok": self.smoothed_clearance_ok,
        }


@dataclass(frozen=True, slots=True)
class OtherControllerSummary:
    """Headline figures of the same scenario flown with the other controller (for the PPFC-vs-DSFC figure)."""

    controller: str
    outcome: Outcome
    formation_time_s: float | None
    settling_time_s: float | None
    max_overshoot_m: float
    max_bound_violation_m: float
    min_separation_m: float

    def to_json(self) -> dict[str, Any]:
        """The summary.json ``other_controller`` entry (rounded to 4 decimals)."""
        return {
            "controller": self.controller,
            "outcome": self.outcome.value,
            "formation_time_s": _r(self.formation_time_s),
            "settling_time_s": _r(self.settling_time_s),
            "max_overshoot_m": _r(self.max_overshoot_m),
            "max_bound_violation_m": _r(self.max_bound_violation_m),
            "min_separation_m": _r(self.min_separation_m),
        }


@dataclass(frozen=True, slots=True)
class RunSummary:
    """Figures of merit of one run, unrounded (see README "Outputs"); :meth:`to_json` writes summary.json.

    Built by :func:`sim.metrics.summarize`. ``followers`` holds one record per follower (UAV 1..nf);
    ``min_separation_pair`` and ``min_terrain_clearance_uav`` are UAV indices (0 = leader).
    """

    outcome: Outcome
    outcome_detail: str
    fault_uav: int | None
    scenario: str
    model: str
    controller: str
    seed: int
    dt_s: float
    n_uav: int
    sim_time_s: float
    wall_time_s: float
    formed_tolerance_m: float
    formation_time_s: float | None
    settling_time_s: float | None
    formation_events: tuple[FormationEvent, ...]
    max_bound_violation_m: float
    bound_violation_time_s: float
    max_overshoot_m: float
    min_separation_m: float
    min_separation_pair: tuple[int, int]
    min_separation_t_s: float
    safety_distance_m: float
    min_terrain_clearance_m: float
    min_terrain_clearance_uav: int
    min_obstacle_distance_m: float | None
    max_accel_ratio: float
    max_raw_accel_ratio: float
    saturated_fraction: float
    followers: tuple[FollowerSummary, ...]
    formation_command_times_s: tuple[float, ...]
    funnel_resets: int
    plan: PlanSummary | None = None
    other_controller: OtherControllerSummary | None = None
    requirements: Requirements = Requirements()
    commands_not_flown: tuple[UnflownCommand, ...] = ()

    def __post_init__(self) -> None:
        if self.n_uav < 1:
            raise ValueError(f"RunSummary: n_uav {self.n_uav} must be >= 1")
        if len(self.followers) != self.n_uav - 1:
            raise ValueError(f"RunSummary: {len(self.followers)} follower records for {self.n_uav - 1} followers")
        i, j = self.min_separation_pair
        if self.n_uav > 1 and not 0 <= i < j < self.n_uav:
            raise ValueError(f"RunSummary: min_separation_pair {self.min_separation_pair} is not a pair of UAVs")

    @property
    def completed(self) -> bool:
        """True when the run flew to its end (the physical outcome, not the verdict)."""
        return self.outcome is Outcome.COMPLETED

    @property
    def real_time_factor(self) -> float | None:
        """Simulated over wall-clock time (None when the wall time is zero)."""
        return self.sim_time_s / self.wall_time_s if self.wall_time_s > 0 else None

    @property
    def safety_distance_kept(self) -> bool:
        """True when the closest pair never came nearer than the safety distance."""
        return bool(self.min_separation_m >= self.safety_distance_m)

    def requirement_checks(self) -> dict[str, bool | None]:
        """Each check of the verdict (:data:`REQUIREMENT_CHECKS`): True/False, None where it does not apply.

        A formation command whose deadline lies after the run's end (and that has not formed) is not judged;
        ``formed_by_deadline`` is None when no command could be judged.
        """
        req = self.requirements
        tol = req.envelope_tolerance_m
        ends = _command_ends_s(self.formation_events, self.sim_time_s)
        judged = [ev for ev, end in zip(self.formation_events, ends, strict=True) if _judged(ev, end)]
        return {
            "completed": self.completed,
            "formed_by_deadline": (
                all(not _late(ev) for ev in judged) if req.formed_by_deadline and judged else None
            ),
            "safety_distance_kept": self.safety_distance_kept if req.safety_distance_kept else None,
            "envelope_kept": None if tol is None else bool(self.max_bound_violation_m <= tol),
        }

    @property
    def requirements_met(self) -> bool:
        """The verdict: completed and no applicable requirement failed."""
        return all(v is not False for v in self.requirement_checks().values())

    @property
    def requirements_unjudged(self) -> tuple[str, ...]:
        """Formation commands the run could not judge: not formed when it ended, before their deadline, and the
        commands with a deadline it never reached (:attr:`commands_not_flown`).

        They do not fail the verdict (a short ``--duration`` run is not a failed mission) but are always reported,
        so a scenario whose own duration ends before a deadline does not pass silently.
        """
        q = fmt_quantity
        ends = _command_ends_s(self.formation_events, self.sim_time_s)
        return tuple(
            f"{ev.formation} commanded at {q(ev.t_command_s)} s not formed when "
            + (f"the run ended at {q(end)} s" if end >= self.sim_time_s - 1e-9
               else f"the next command came at {q(end)} s")
            + f", before its deadline {q(ev.deadline_s)} s"
            for ev, end in zip(self.formation_events, ends, strict=True)
            if not _judged(ev, end) and ev.deadline_s is not None
        ) + tuple(
            f"{c.formation} due at {q(c.t_command_s)} s never commanded: the run ended at {q(self.sim_time_s)} s, "
            f"before it (deadline {q(c.deadline_s)} s)"
            for c in self.commands_not_flown if c.deadline_s is not None
        )

    @property
    def requirements_failed(self) -> tuple[str, ...]:
        """One line per failed requirement, saying what was measured against what was required."""
        q = fmt_quantity
        checks = self.requirement_checks()
        out: list[str] = []
        if not checks["completed"]:
            out.append(f"outcome {self.outcome.value}" + (f" ({self.outcome_detail})" if self.outcome_detail else ""))
        if checks["formed_by_deadline"] is False:
            ends = _command_ends_s(self.formation_events, self.sim_time_s)
            for ev, end in zip(self.formation_events, ends, strict=True):
                if not (_judged(ev, end) and _late(ev)):
                    continue
                got = "never formed" if ev.formed_at_s is None else f"formed at {q(ev.formed_at_s)} s"
                what = f"{ev.formation} commanded at {q(ev.t_command_s)} s"
                out.append(
                    f"{what} never formed" if ev.deadline_s is None
                    else f"{what} not formed by its deadline {q(ev.deadline_s)} s, {got}"
                )
        if checks["safety_distance_kept"] is False:
            i, j = self.min_separation_pair
            out.append(
                f"min separation {q(self.min_separation_m)} m < safety distance {q(self.safety_distance_m)} m, "
                f"{uav_name(i)}-{uav_name(j)} at {q(self.min_separation_t_s)} s"
            )
        if checks["envelope_kept"] is False:
            worst = max(self.followers, key=lambda f: f.max_bound_violation_m)
            out.append(
                f"max envelope violation {q(self.max_bound_violation_m)} m > tolerance "
                f"{q(self.requirements.envelope_tolerance_m or 0.0)} m, {uav_name(worst.id)}"
            )
        return tuple(out)

    def other_controller_brief(self) -> OtherControllerSummary:
        """This run's headline figures, for another run's ``other_controller`` entry."""
        return OtherControllerSummary(
            self.controller,
            self.outcome,
            self.formation_time_s,
            self.settling_time_s,
            self.max_overshoot_m,
            self.max_bound_violation_m,
            self.min_separation_m,
        )

    def to_json(self) -> dict[str, Any]:
        """summary.json content: the only place values are rounded (4 decimals; real-time factor 1)."""
        rtf = self.real_time_factor
        out: dict[str, Any] = {
            "outcome": self.outcome.value,
            "outcome_detail": self.outcome_detail,
            "fault_uav": self.fault_uav,
            "requirements_met": self.requirements_met,
            "requirements": self.requirement_checks(),
            "requirements_failed": list(self.requirements_failed),
            "requirements_not_judged": list(self.requirements_unjudged),
            "envelope_tolerance_m": self.requirements.envelope_tolerance_m,
            "scenario": self.scenario,
            "model": self.model,
            "controller": self.controller,
            "seed": self.seed,
            "dt_s": self.dt_s,
            "n_uav": self.n_uav,
            "sim_time_s": _r(self.sim_time_s),
            "wall_time_s": _r(self.wall_time_s),
            "real_time_factor": _r(rtf, 1),
            "formed_tolerance_m": self.formed_tolerance_m,
            "formation_time_s": _r(self.formation_time_s),
            "settling_time_s": _r(self.settling_time_s),
            "formation_events": [ev.to_json() for ev in self.formation_events],
            "max_bound_violation_m": _r(self.max_bound_violation_m),
            "bound_violation_time_s": _r(self.bound_violation_time_s),
            "max_overshoot_m": _r(self.max_overshoot_m),
            "min_separation_m": _r(self.min_separation_m),
            "min_separation_pair": list(self.min_separation_pair),
            "min_separation_t_s": _r(self.min_separation_t_s),
            "safety_distance_m": self.safety_distance_m,
            "safety_distance_kept": self.safety_distance_kept,
            "min_terrain_clearance_m": _r(self.min_terrain_clearance_m),
            "min_terrain_clearance_uav": self.min_terrain_clearance_uav,
            "min_obstacle_distance_m": _r(self.min_obstacle_distance_m),
            "max_accel_ratio": _r(self.max_accel_ratio),
            "max_raw_accel_ratio": _r(self.max_raw_accel_ratio),
            "saturated_fraction": _r(self.saturated_fraction),
            "followers": [f.to_json() for f in self.followers],
            "formation_command_times_s": [round(t, 4) for t in self.formation_command_times_s],
            "commands_not_flown": [c.to_json() for c in self.commands_not_flown],
            "funnel_resets": self.funnel_resets,
        }
        if self.plan is not None:
            out["plan"] = self.plan.to_json()
        if self.other_controller is not None:
            out["other_controller"] = self.other_controller.to_json()
        return out
