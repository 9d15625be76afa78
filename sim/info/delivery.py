"""A datalink's whole delivery schedule computed before the run, for links whose delivery ignores the state.

Without a range limit and line of sight, which packet reaches which receiver and when depends only on the
schedule, the loss and the latency draws, not on where the UAVs fly. :func:`plan_delivery` computes it for every
guidance step at once, vectorised, drawing from the same generators in the same order as the incremental
:class:`sim.info.datalink.Datalink`, so it gives the very same packets; the guidance loop then only indexes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sim.info.datalink import _EPS_S, DatalinkConfig

IntArray = np.ndarray
_NONE = np.zeros(0, dtype=np.int64)


@dataclass(frozen=True, slots=True)
class LinkCounts:
    """Per-link counters (n_senders, n_receivers) over the steps run: sent, delivered, lost (model, range, terrain)."""

    sent: IntArray
    delivered: IntArray
    lost_model: IntArray
    lost_range: IntArray
    lost_terrain: IntArray

    def __post_init__(self) -> None:
        shape = self.sent.shape
        for name in ("delivered", "lost_model", "lost_range", "lost_terrain"):
            if getattr(self, name).shape != shape:
                raise ValueError(f"LinkCounts.{name}: shape {getattr(self, name).shape}, expected {shape}")


@dataclass(frozen=True, slots=True)
class DeliveryPlan:
    """What every receiver holds from every sender at every guidance step of a run (n_steps, ns, nr arrays).

    ``held_step[k, s, r]``: the guidance step whose message from sender s receiver r holds at step k after that
    step's deliveries (messages are sent at guidance step times; the briefing before the run is the step-0
    message, held step 0). ``held_id``: its packet number (1, 2, ... per sender in sending order; 0 the
    briefing), ``received[k, s, r]``: a packet arrived at step k; ``same_held[k, s]``: every receiver holds the
    same packet from s (the followers' shared-leader fast path). Per packet (P packets in sending order):
    ``packet_sender``, ``packet_step`` (its send step), ``packet_lost`` (P, nr) to the loss model and
    ``delivery_step`` (P, nr) (n_steps: lost, or still in flight at the end). :attr:`counts` are the per-link
    counters over the whole plan; :meth:`counts_until` over the first steps of a run that stopped early.
    """

    held_step: IntArray
    held_id: IntArray
    received: np.ndarray
    same_held: np.ndarray
    packet_sender: IntArray
    packet_step: IntArray
    packet_lost: np.ndarray
    delivery_step: IntArray

    def __post_init__(self) -> None:
        if self.held_step.ndim != 3:
            raise ValueError(f"DeliveryPlan.held_step: shape {self.held_step.shape}, expected (n_steps, ns, nr)")
        t, ns, nr = self.held_step.shape
        for name in ("held_id", "received"):
            if getattr(self, name).shape != (t, ns, nr):
                raise ValueError(f"DeliveryPlan.{name}: shape {getattr(self, name).shape}, expected {(t, ns, nr)}")
        if self.same_held.shape != (t, ns):
            raise ValueError(f"DeliveryPlan.same_held: shape {self.same_held.shape}, expected {(t, ns)}")
        p = self.packet_sender.shape[0]
        if self.packet_step.shape != (p,) or self.packet_lost.shape != (p, nr) or self.delivery_step.shape != (p, nr):
            raise ValueError("DeliveryPlan: packet arrays disagree on the number of packets or receivers")

    @property
    def n_steps(self) -> int:
        """Guidance steps the plan covers."""
        return int(self.held_step.shape[0])

    @property
    def counts(self) -> LinkCounts:
        """Per-link counters over every step of the plan."""
        return self.counts_until(self.n_steps)

    def counts_until(self, k_run: int) -> LinkCounts:
        """Per-link counters over steps 0 .. k_run - 1 (what the incremental link counted after k_run steps)."""
        _, ns, nr = self.held_step.shape
        sent_p = self.packet_step < k_run
        per_sender = np.bincount(self.packet_sender[sent_p], minlength=ns).astype(np.int64)
        lost = np.zeros((ns, nr), dtype=np.int64)
        delivered = np.zeros((ns, nr), dtype=np.int64)
        for s in range(ns):
            rows = sent_p & (self.packet_sender == s)
            lost[s] = self.packet_lost[rows].sum(axis=0)
            delivered[s] = (self.delivery_step[self.packet_sender == s] < k_run).sum(axis=0)
        zero = np.zeros((ns, nr), dtype=np.int64)
        return LinkCounts(np.repeat(per_sender[:, None], nr, axis=1), delivered, lost, zero, zero.copy())


def plan_applies(config: DatalinkConfig) -> bool:
    """True when delivery ignores the UAVs' positions (no range limit, no line of sight): a plan can be built."""
    return config.range_m is None and not config.line_of_sight


def send_steps(config: DatalinkConfig, n_senders: int, t_s: np.ndarray) -> list[IntArray]:
    """Per sender, the guidance steps at which it broadcasts (the incremental link's schedule, exactly).

    A sender sends at the first step at or after its next slot; the slot after that is the next one on its own
    grid ``phase + j / rate_hz`` after the send time (at most one packet per step, no accumulated drift).
    """
    rate = config.rate_hz
    thr = t_s + _EPS_S
    n_steps = t_s.shape[0]
    after = np.arange(1, n_steps + 1)
    out = []
    for ph in config.phases_for(n_senders).tolist():
        # the send step that follows a send at each step k (vectorised), then chased from the first send
        nxt = ph + (np.floor((t_s - ph) * rate + 1e-6) + 1) / rate
        follow = np.maximum(np.searchsorted(thr, nxt, side="left"), after).tolist()
        ks: list[int] = []
        k = int(np.searchsorted(thr, ph, side="left"))
        while k < n_steps:
            ks.append(k)
            k = follow[k]
        out.append(np.asarray(ks, dtype=np.int64))
    return out


def _gilbert_elliott_states(u0: np.ndarray, bad0: np.ndarray, p_gb: float, p_bg: float) -> np.ndarray:
    """The Gilbert-Elliott states (P, nr) after each packet, from the uniforms ``u0`` (P, nr) and initial ``bad0``.

    The chain's step bad' = (u >= p_bg) if bad else (u < p_gb) is, per draw, a reset (both branches agree), a
    keep or a flip; the state is the last reset's value (or the initial state) with the flips since toggling it.
    """
    a = u0 < p_gb  # the next state from good
    b = u0 >= p_bg  # the next state from bad
    reset = a == b
    flip = a & ~b
    p = u0.shape[0]
    idx = np.where(reset, np.arange(p)[:, None], -1)
    last = np.maximum.accumulate(idx, axis=0)  # last reset at or before each packet (-1: none)
    nflip = np.cumsum(flip, axis=0, dtype=np.int64)
    cols = np.arange(u0.shape[1])[None, :]
    lc = np.maximum(last, 0)
    base = np.where(last >= 0, a[lc, cols], bad0[None, :])
    flips_since = nflip - np.where(last >= 0, nflip[lc, cols], 0)
    return np.asarray(base ^ (flips_since % 2 == 1))


def plan_delivery(
    config: DatalinkConfig,
    n_senders: int,
    n_receivers: int,
    n_steps: int,
    dt_s: float,
    *,
    loss_rng: np.random.Generator,
    latency_rng: np.random.Generator,
) -> DeliveryPlan:
    """The delivery plan of ``n_steps`` guidance steps of ``dt_s`` (step k at t = k dt_s) of a position-free link.

    Draws as :class:`sim.info.datalink.Datalink` does: the Gilbert-Elliott initial states at construction,
    then per packet in sending order (by step, then sender) its losses on every link, and its latencies on
    every link only when some receiver still gets it.
    """
    if not plan_applies(config):
        raise ValueError("plan_delivery: a link with range_m or line_of_sight depends on the positions; use Datalink")
    ns, nr = n_senders, n_receivers
    t_s = np.arange(n_steps, dtype=np.float64) * dt_s
    loss, lat = config.loss, config.latency
    bad0 = loss.initial_bad(loss_rng, ns * nr).reshape(ns, nr)
    lossy = loss.kind != "none" and loss.random
    if nr > 1 and not lossy and not lat.random:  # no draws: every receiver gets every packet at the same step
        one = plan_delivery(config, ns, 1, n_steps, dt_s, loss_rng=loss_rng, latency_rng=latency_rng)
        return DeliveryPlan(
            np.repeat(one.held_step, nr, axis=2), np.repeat(one.held_id, nr, axis=2),
            np.repeat(one.received, nr, axis=2), one.same_held, one.packet_sender, one.packet_step,
            np.repeat(one.packet_lost, nr, axis=1), np.repeat(one.delivery_step, nr, axis=1),
        )
    steps = send_steps(config, ns, t_s)
    sender = np.concatenate([np.full(len(st), s, dtype=np.int64) for s, st in enumerate(steps)] + [_NONE])
    pstep = np.concatenate([*steps, _NONE])
    order = np.lexsort((sender, pstep))  # sending order: by step, then sender
    sender, pstep = sender[order], pstep[order]
    n_p = int(pstep.shape[0])
    lost = np.zeros((n_p, nr), dtype=bool)
    if lossy:
        if loss.kind == "bernoulli":
            lost = loss_rng.random(n_p * nr).reshape(n_p, nr) < loss.p
        else:
            u = loss_rng.random(n_p * 2 * nr).reshape(n_p, 2, nr)
            for s in range(ns):
                rows = np.flatnonzero(sender == s)
                bad = _gilbert_elliott_states(u[rows, 0], bad0[s], loss.p_gb, loss.p_bg)
                lost[rows] = u[rows, 1] < np.where(bad, loss.loss_bad, loss.loss_good)
    ok = ~lost
    t_send = t_s[pstep]
    if not lat.random:
        arrival = np.repeat((t_send + lat.value_s)[:, None], nr, axis=1)
    else:
        drawn = ok.any(axis=1)  # a packet lost on every link draws no latency
        arrival = np.full((n_p, nr), math.inf)
        arrival[drawn] = t_send[drawn, None] + lat.draw(latency_rng, int(drawn.sum()) * nr).reshape(-1, nr)
        if not config.reorder:  # never before the packet sent before it on the same link
            for s in range(ns):
                rows = np.flatnonzero(sender == s)
                a = arrival[rows]
                cm = np.maximum.accumulate(np.where(ok[rows], a, -math.inf), axis=0)
                arrival[rows] = cm
    arrival = np.where(ok, arrival, math.inf)
    dstep = np.searchsorted(t_s + _EPS_S, arrival.ravel(), side="left").reshape(n_p, nr).astype(np.int64)
    held_id, received = _held(dstep, sender, ns, nr, n_steps)
    held_step = np.empty_like(held_id)
    for s in range(ns):
        lookup = np.concatenate(([0], pstep[sender == s]))
        held_step[:, s, :] = lookup[held_id[:, s, :]]
    same = (held_id == held_id[:, :, :1]).all(axis=2) if nr else np.ones((n_steps, ns), dtype=bool)
    return DeliveryPlan(held_step, held_id, received, same, sender, pstep, lost, dstep)


def _held(dstep: IntArray, sender: IntArray, ns: int, nr: int, n_steps: int) -> tuple[IntArray, np.ndarray]:
    """Per step, sender and receiver the newest packet number held (0: the briefing) and whether one arrived.

    Receiver r holds a packet numbered >= i at step k exactly when some packet numbered >= i has arrived by k:
    with E[i] the earliest arrival among packets i, i + 1, ... (non-decreasing in i), the number held is the count
    of i with E[i] <= k.
    """
    held = np.zeros((n_steps, ns, nr), dtype=np.int64)
    received = np.zeros((n_steps, ns, nr), dtype=bool)
    cols = np.arange(nr)[None, :]
    for s in range(ns):
        d = dstep[sender == s]
        if not d.shape[0]:
            continue
        e = np.minimum.accumulate(d[::-1], axis=0)[::-1]
        cnt = np.bincount((e * nr + cols).ravel(), minlength=(n_steps + 1) * nr).reshape(n_steps + 1, nr)
        held[:, s, :] = np.cumsum(cnt[:n_steps], axis=0)
        arrived = np.bincount((d * nr + cols).ravel(), minlength=(n_steps + 1) * nr).reshape(n_steps + 1, nr)
        received[:, s, :] = arrived[:n_steps] > 0
    return held, received


__all__ = ["DeliveryPlan", "LinkCounts", "plan_applies", "plan_delivery", "send_steps"]
