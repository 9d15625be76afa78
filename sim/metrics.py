"""Figures of merit of a run, computed from the full-rate arrays of a SimResult into a typed RunSummary.

Nothing here rounds: :meth:`sim.results.RunSummary.to_json` is the only place summary.json values are rounded.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from guidance.saturation import accel_ratio
from sim.results import (
    FollowerSummary,
    FormationEvent,
    LinkRecord,
    LinkSummary,
    NeighbourRecord,
    NeighbourSummary,
    PlanSummary,
    Requirements,
    RunSummary,
    SimResult,
    UnflownCommand,
    command_judged,
)
from sim.state import THETA, FloatArray, Outcome


def formed_mask(err_m: FloatArray, tol_m: float) -> np.ndarray:
    """(T, nf) True where a follower's error is within ``tol_m`` on all three axes."""
    return np.all(np.abs(err_m) <= tol_m, axis=-1)


def first_true_time(t_s: FloatArray, mask: Any, start_s: float, end_s: float) -> float | None:
    """First time in [start, end) where ``mask`` (T,) is True, else None."""
    sel = (t_s >= start_s - 1e-9) & (t_s < end_s - 1e-9) & mask
    idx = np.flatnonzero(sel)
    return float(t_s[idx[0]]) if idx.size else None


def settle_time(t_s: FloatArray, mask: Any, start_s: float, end_s: float) -> float | None:
    """Time after which ``mask`` stays True until ``end_s`` (or the run's end); None if it never settles."""
    sel = (t_s >= start_s - 1e-9) & (t_s < end_s - 1e-9)
    idx = np.flatnonzero(sel)
    if not idx.size or not mask[idx[-1]]:
        return None
    bad = idx[~mask[idx]]
    return float(t_s[idx[0]]) if not bad.size else float(t_s[bad[-1] + 1])


def bound_violation_m(res: SimResult) -> FloatArray:
    """(T, nf, 3) distance by which each error is outside its envelope (0 inside)."""
    e = res.err_m
    return np.maximum(0.0, np.maximum(e - res.bound_up_m, res.bound_lo_m - e))


def overshoot_m(res: SimResult, tol_m: float) -> FloatArray:
    """(nf, 3) largest excursion past the target, against the sign of the error at each command.

    Only channels whose error at the command exceeds ``tol_m`` count; a channel commanded to stay put has
    no overshoot by this definition (its excursions show in the envelope violation instead).
    """
    t = res.t_s
    starts = [ev.t_s for ev in res.events] + [float("inf")]
    out = np.zeros(res.err_m.shape[1:])
    for a, b in zip(starts[:-1], starts[1:], strict=True):
        seg = (t >= a - 1e-9) & (t < b - 1e-9)
        if not seg.any():
            continue
        e = res.err_m[seg]
        e0 = e[0]
        sgn = np.where(np.abs(e0) > tol_m, np.sign(e0), 0.0)
        past = np.max(-sgn * e, axis=0)
        out = np.maximum(out, np.where(sgn != 0, np.maximum(past, 0.0), 0.0))
    return out


#: Above this many UAVs, closest pairs come from a k-d tree instead of the full distance matrix.
_DENSE_MAX_N = 48


def closest_pair(p: FloatArray) -> tuple[float, int, int]:
    """Closest pair among points (n, 3): (distance, i, j) with i < j; (inf, 0, 0) for fewer than two."""
    n = p.shape[0]
    if n < 2:
        return float("inf"), 0, 0
    if n <= _DENSE_MAX_N:
        d = np.sqrt(((p[:, None, :] - p[None, :, :]) ** 2).sum(-1))
        np.fill_diagonal(d, np.inf)
        k = int(np.argmin(d))
        i, j = divmod(k, n)
        return float(d[i, j]), min(i, j), max(i, j)
    from scipy.spatial import cKDTree

    dist, idx = cKDTree(p).query(p, k=2)  # k=2 always returns (n, 2) arrays
    dd, ii = np.asarray(dist, dtype=float), np.asarray(idx)
    i = int(np.argmin(dd[:, 1]))
    j = int(ii[i, 1])
    return float(dd[i, 1]), min(i, j), max(i, j)


def _pair_distances(p: FloatArray) -> tuple[FloatArray, np.ndarray, np.ndarray]:
    """Distances (T, n (n - 1) / 2) of every pair i < j of p (T, n, 3), the pairs in row-major order, and i, j.

    Each distance is sqrt of the three squared differences summed in axis order, as the full (T, n, n) matrix
    takes it (the same bits, half the work); the order makes a first argmin the full matrix's first one.
    """
    n = p.shape[1]
    ii, jj = np.triu_indices(n, 1)
    return np.sqrt(((p[:, ii, :] - p[:, jj, :]) ** 2).sum(-1)), ii, jj


def _closest_of(d: FloatArray, ii: np.ndarray, jj: np.ndarray) -> tuple[FloatArray, np.ndarray, np.ndarray]:
    """Each row's closest pair of the pair distances d (T, P): distances, i, j."""
    k = d.argmin(axis=1)
    return d[np.arange(d.shape[0]), k], ii[k], jj[k]


def _nearest_of(d: FloatArray, ii: np.ndarray, jj: np.ndarray, n: int) -> FloatArray:
    """(T, n) each point's nearest other point from the pair distances d (T, P)."""
    full = np.full((d.shape[0], n, n), np.inf)
    full[:, ii, jj] = d
    full[:, jj, ii] = d
    return full.min(axis=2)


def closest_pairs(p: FloatArray) -> tuple[FloatArray, np.ndarray, np.ndarray]:
    """Closest pair at every sample of p (T, n, 3): distances (T,), indices i (T,), j (T,) with i < j."""
    t_n = p.shape[0]
    n = p.shape[1]
    if n < 2:
        return np.full(t_n, np.inf), np.zeros(t_n, int), np.zeros(t_n, int)
    if n <= _DENSE_MAX_N:
        return _closest_of(*_pair_distances(p))
    out = [closest_pair(p[k]) for k in range(t_n)]
    return np.array([o[0] for o in out]), np.array([o[1] for o in out]), np.array([o[2] for o in out])


def nearest_neighbour_m(p: FloatArray) -> FloatArray:
    """(T, n) distance from each UAV to its nearest other UAV."""
    t_n, n = p.shape[0], p.shape[1]
    if n < 2:
        return np.full((t_n, n), np.inf)
    if n <= _DENSE_MAX_N:
        d, ii, jj = _pair_distances(p)
        return _nearest_of(d, ii, jj, n)
    from scipy.spatial import cKDTree

    return np.array([np.asarray(cKDTree(p[k]).query(p[k], k=2)[0])[:, 1] for k in range(t_n)])


@dataclass(frozen=True, slots=True)
class Proximity:
    """One run's separations and terrain clearances at every step (T steps, n UAVs), computed once.

    The exact outcome check after the loop (sim.checks.exact_outcome) and the summary read the same arrays (the
    summary a prefix, :meth:`head`, when the check ends the run earlier): each pair distance and terrain height
    taken once, not three and two times. ``closest_m`` / ``closest_i`` / ``closest_j`` (T,): each step's closest
    pair (i < j); ``nearest_m`` (T, n): each UAV's nearest other UAV; ``clearance_m`` (T, n): height above the
    terrain.
    """

    closest_m: FloatArray
    closest_i: np.ndarray
    closest_j: np.ndarray
    nearest_m: FloatArray
    clearance_m: FloatArray

    def __post_init__(self) -> None:
        t_n = self.closest_m.shape[0]
        if not (self.closest_m.ndim == 1 and self.closest_i.shape == (t_n,) and self.closest_j.shape == (t_n,)
                and self.nearest_m.ndim == 2 and self.nearest_m.shape[0] == t_n
                and self.clearance_m.shape == self.nearest_m.shape):
            raise ValueError("Proximity: closest_* (T,), nearest_m and clearance_m (T, n) of one run")

    @classmethod
    def of(cls, x: FloatArray, terrain: Any) -> Proximity:
        """The proximity of the states x (T, n, >= 3) over ``terrain`` (a TerrainMap)."""
        p = x[..., :3]
        n = p.shape[1]
        if 2 <= n <= _DENSE_MAX_N:
            d, ii, jj = _pair_distances(p)
            dmin, pi, pj = _closest_of(d, ii, jj)
            nn = _nearest_of(d, ii, jj, n)
        else:
            dmin, pi, pj = closest_pairs(p)
            nn = nearest_neighbour_m(p)
        return cls(dmin, pi, pj, nn, terrain.clearance_m(p))

    def head(self, k: int) -> Proximity:
        """The first k steps."""
        return Proximity(self.closest_m[:k], self.closest_i[:k], self.closest_j[:k], self.nearest_m[:k],
                         self.clearance_m[:k])


def obstacle_wall_distance_m(terrain: Any, x: FloatArray) -> FloatArray | None:
    """(T, n) horizontal distance of each UAV to the nearest obstacle wall it is below the top of (None: no walls).

    The walls are the cylinders' and the boxes' (buildings: the distance to the rectangle, 0 inside it); vertical
    clearance alone hides how close a UAV passes beside a vertical obstacle (the gap's cylinders, a street).
    """
    cyl = getattr(terrain, "cylinders", ())
    boxes = getattr(terrain, "boxes", ())
    if not cyl and not boxes:
        return None
    best = np.full(x.shape[:-1], np.inf)
    px, py, pz = x[..., 0], x[..., 1], x[..., 2]
    for c in cyl:
        d = np.hypot(px - c.x_m, pz - c.z_m) - c.radius_m
        best = np.minimum(best, np.where(py < c.height_m, d, np.inf))
    for b in boxes:
        dx = np.maximum(np.maximum(b.x_min_m - px, px - b.x_max_m), 0.0)
        dz = np.maximum(np.maximum(b.z_min_m - pz, pz - b.z_max_m), 0.0)
        best = np.minimum(best, np.where(py < b.height_m, np.hypot(dx, dz), np.inf))
    return best


def longest_gap_s(received: np.ndarray, dt_s: float) -> FloatArray:
    """(nf,) longest time [s] between packet arrivals per follower, counting from the first sample to the last.

    ``received`` (T, nf): a packet arrived at that step. No arrival at all: the run's length (T - 1) dt.
    """
    t_n, nf = received.shape
    out = np.zeros(nf)
    for f in range(nf):
        k = np.concatenate(([0], np.flatnonzero(received[:, f]), [max(t_n - 1, 0)]))
        out[f] = np.diff(k).max(initial=0) * dt_s
    return out


def _spans(mask: np.ndarray, dt_s: float) -> tuple[tuple[float, float], ...]:
    """[start, end) [s] of each run of True in ``mask`` (T,): each sample k stands for [k dt, (k + 1) dt).

    So end = the last True sample's time + dt (a one-sample run lasts dt, not zero) and the spans add up to
    ``mask.sum() * dt``, the same time :func:`link_summaries` reports as ``fallback_time_s``.
    """
    d = np.diff(np.concatenate(([0], mask.astype(np.int8), [0])))
    return tuple((float(a * dt_s), float(b * dt_s))
                 for a, b in zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1), strict=True))


def link_summaries(link: LinkRecord, dt_s: float) -> list[LinkSummary]:
    """Per-follower information figures of a run with a [datalink] or [navigation].

    The longest outage is the longest time between packet arrivals, from the start (the briefing message at
    t = 0 is not a packet) to the end: with every packet lost it is the run's length.
    """
    t_n, nf = link.received.shape
    outage = longest_gap_s(link.received, dt_s)
    fb = link.on_fallback
    entries = (np.diff(fb.astype(np.int8), axis=0, prepend=0) == 1).sum(axis=0) if t_n else np.zeros(nf, int)
    err = np.sqrt(np.einsum("tfi,tfi->tf", link.est_err_m, link.est_err_m))
    lost = link.lost_model + link.lost_range + link.lost_terrain  # packets still in flight at the end are not lost
    out = []
    for f in range(nf):
        age = link.msg_age_s[:, f]
        sent = int(link.sent[f])
        out.append(
            LinkSummary(
                msg_age_mean_s=float(age.mean()),
                msg_age_p95_s=float(np.percentile(age, 95)),
                msg_age_max_s=float(age.max()),
                packets_sent=sent,
                packets_delivered=int(link.delivered[f]),
                loss_fraction=float(lost[f] / sent) if sent else 0.0,
                lost_to_range=int(link.lost_range[f]),
                lost_to_terrain=int(link.lost_terrain[f]),
                longest_outage_s=float(outage[f]) if link.datalink else 0.0,
                fallback_time_s=float(fb[:, f].sum()) * dt_s,
                fallback_entries=int(entries[f]),
                est_error_rms_m=float(np.sqrt(np.mean(err[:, f] ** 2))),
                est_error_max_m=float(err[:, f].max()),
                fallback_spans_s=_spans(fb[:, f], dt_s),
                neighbours=None if link.neighbours is None else neighbour_summary(link.neighbours, f),
            )
        )
    return out


def neighbour_summary(nb: NeighbourRecord, f: int) -> NeighbourSummary:
    """Follower ``f``'s (0-based) view of the other followers' broadcasts (topology "all")."""
    others = [s for s in range(nb.sent.shape[0]) if s != f]
    if not others or nb.msg_age_s.shape[0] == 0:
        return NeighbourSummary(len(others), 0.0, 0.0, 0.0)
    age = nb.msg_age_s[:, others, f]
    sent, lost = int(nb.sent[others, f].sum()), int(nb.lost[others, f].sum())
    return NeighbourSummary(len(others), float(age.mean()), float(age.max()), lost / sent if sent else 0.0)


def summarize(
    res: SimResult,
    scn: Any,
    *,
    terrain: Any,
    outcome: Outcome,
    detail: str,
    fault_uav: int | None,
    model: str,
    controller: str,
    wall_time_s: float,
    sim_time_s: float,
    formation_command_times_s: tuple[float, ...] = (),
    funnel_resets: int = 0,
    plan: PlanSummary | None = None,
    requirements: Requirements | None = None,
    link: LinkRecord | None = None,
    proximity: Proximity | None = None,
    commands_not_flown: tuple[UnflownCommand, ...] = (),
) -> RunSummary:
    """The figures of merit of a run, unrounded (summary.json is :meth:`RunSummary.to_json`).

    ``scn`` is the :class:`sim.scenario.Scenario` the run flew (tolerance, safety distance, limits, dt).
    ``link`` (runs with a [datalink] or [navigation]) adds each follower's information figures.
    ``proximity``: the run's separations and clearances if already taken (:meth:`Proximity.of` of ``res.x``).
    ``commands_not_flown``: the mission's commands the run ended before (listed, their deadlines not judged).
    """
    tol = scn.formations.formed_tolerance_m
    t = res.t_s
    limits = scn.overload_limits()
    nf = res.err_m.shape[1]
    formed = formed_mask(res.err_m, tol)
    all_formed = formed.all(axis=1) if nf else np.ones(t.shape, dtype=bool)
    events: list[FormationEvent] = []
    starts = [ev.t_s for ev in res.events]
    ends = starts[1:] + [float("inf")]
    for ev, a, b in zip(res.events, starts, ends, strict=True):
        t_f = first_true_time(t, all_formed, a, b)
        dl = ev.deadline_s
        # not formed when the next command came or the run ended, before the deadline: not judged (None)
        judged = command_judged(t_f, dl, min(b, sim_time_s))
        events.append(
            FormationEvent(
                t_command_s=a,
                formation=ev.formation,
                formed_at_s=t_f,
                forming_time_s=None if t_f is None else t_f - a,
                deadline_s=dl,
                formed_by_deadline=None if dl is None or not judged else bool(t_f is not None and t_f <= dl + 1e-9),
                settled_at_s=settle_time(t, all_formed, a, b),
            )
        )
    first_cmd = starts[0] if starts else 0.0
    formation_time = first_true_time(t, all_formed, first_cmd, float("inf"))

    viol = bound_violation_m(res)
    over = overshoot_m(res, tol)
    prox = proximity if proximity is not None else Proximity.of(res.x, terrain)
    if prox.closest_m.shape[0] != t.shape[0]:
        raise ValueError(f"summarize: proximity of {prox.closest_m.shape[0]} steps for a run of {t.shape[0]}")
    dmin, pi, pj, nn, clearance = prox.closest_m, prox.closest_i, prox.closest_j, prox.nearest_m, prox.clearance_m
    k_min = int(np.argmin(dmin))
    i_min, j_min = int(pi[k_min]), int(pj[k_min])
    wall = obstacle_wall_distance_m(terrain, res.x)
    ratio = accel_ratio(res.u_cmd_mps2, res.x[..., THETA], limits)
    raw_ratio = accel_ratio(res.u_raw_mps2, res.x[..., THETA], limits)
    sat = np.any(raw_ratio > 1.0 + 1e-9, axis=-1)

    links = link_summaries(link, scn.scenario.dt_s) if link is not None else None
    followers = []
    for f in range(nf):
        i = f + 1
        e_end = res.err_m[-1, f]
        followers.append(
            FollowerSummary(
                id=i,
                formation_time_s=first_true_time(t, formed[:, f], first_cmd, float("inf")),
                max_bound_violation_m=float(viol[:, f].max() if viol.size else 0.0),
                max_overshoot_m=float(over[f].max()),
                min_separation_m=float(nn[:, i].min()),
                min_terrain_clearance_m=float(clearance[:, i].min()),
                max_accel_ratio=float(ratio[:, i].max()),
                max_raw_accel_ratio=float(raw_ratio[:, i].max()),
                saturated_fraction=float(sat[:, i].mean()),
                final_error_m=(float(e_end[0]), float(e_end[1]), float(e_end[2])),
                link=None if links is None else links[f],
            )
        )
    return RunSummary(
        outcome=outcome,
        outcome_detail=detail,
        fault_uav=fault_uav,
        scenario=scn.name,
        model=model,
        controller=controller,
        seed=scn.scenario.seed,
        dt_s=scn.scenario.dt_s,
        n_uav=res.n_uav,
        sim_time_s=float(sim_time_s),
        wall_time_s=float(wall_time_s),
        formed_tolerance_m=tol,
        formation_time_s=formation_time,
        settling_time_s=settle_time(t, all_formed, first_cmd, ends[0] if starts else float("inf")),
        formation_events=tuple(events),
        max_bound_violation_m=float(viol.max() if viol.size else 0.0),
        bound_violation_time_s=float(np.any(viol > 0, axis=(1, 2)).sum()) * scn.scenario.dt_s,
        max_overshoot_m=float(over.max() if over.size else 0.0),
        min_separation_m=float(dmin.min()),
        min_separation_pair=(i_min, j_min),
        min_separation_t_s=float(t[k_min]),
        safety_distance_m=scn.formations.safety_distance_m,
        min_terrain_clearance_m=float(clearance.min()),
        min_terrain_clearance_uav=int(np.unravel_index(int(np.argmin(clearance)), clearance.shape)[1]),
        min_obstacle_distance_m=None if wall is None else float(wall.min()),
        max_accel_ratio=float(ratio.max()),
        max_raw_accel_ratio=float(raw_ratio.max()),
        saturated_fraction=float(sat[:, 1:].mean() if nf else 0.0),
        followers=tuple(followers),
        formation_command_times_s=tuple(formation_command_times_s),
        funnel_resets=funnel_resets,
        plan=plan,
        requirements=requirements or Requirements(),
        commands_not_flown=commands_not_flown,
    )
