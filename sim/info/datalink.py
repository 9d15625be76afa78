"""The radio link between UAVs: broadcast schedule, latency, packet loss, range and terrain line of sight.

A :class:`Datalink` carries fixed-size messages (rows of floats) from senders to receivers, vectorised over the
(sender, receiver) links. Every guidance step it is told the true positions (for range and line of sight) and,
for each sender whose broadcast is due, the payload it sends; it returns nothing, and the receivers' side reads
the newest message delivered so far (:mod:`sim.info.buffer`). All random draws come from the generators it is
given (children of the scenario seed), so the same seed gives the same packets.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from sim.state import FloatArray

LatencyKind = Literal["fixed", "uniform", "normal", "lognormal"]
LossKind = Literal["none", "bernoulli", "gilbert-elliott"]
#: a vectorised terrain height query h(x_m, z_m) [m] (planner.terrain.TerrainMap.height_m)
HeightFn = Callable[[FloatArray, FloatArray], FloatArray]
#: tolerance on times compared with the guidance clock [s]
_EPS_S = 1e-9


@dataclass(frozen=True, slots=True)
class LatencyModel:
    """One-way latency of each packet [s]: fixed, uniform, normal (clipped at 0) or log-normal.

    ``value_s`` is the fixed value, the uniform low end, the normal mean or the log-normal median;
    ``jitter_s`` the uniform width (high end = value + jitter) or the normal standard deviation;
    ``log_sigma`` the log-normal shape (standard deviation of ln latency).
    """

    kind: LatencyKind = "fixed"
    value_s: float = 0.0
    jitter_s: float = 0.0
    log_sigma: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.value_s) and self.value_s >= 0):
            raise ValueError(f"LatencyModel.value_s = {self.value_s} must be finite and >= 0")
        if not (math.isfinite(self.jitter_s) and self.jitter_s >= 0):
            raise ValueError(f"LatencyModel.jitter_s = {self.jitter_s} must be finite and >= 0")
        if not (math.isfinite(self.log_sigma) and self.log_sigma >= 0):
            raise ValueError(f"LatencyModel.log_sigma = {self.log_sigma} must be finite and >= 0")
        if self.kind == "lognormal" and self.value_s <= 0:
            raise ValueError("LatencyModel: a log-normal latency needs a median value_s > 0")

    @property
    def random(self) -> bool:
        """True when packets draw their latency (not a fixed value)."""
        return self.kind != "fixed" and (self.jitter_s > 0 or self.log_sigma > 0)

    @property
    def mean_s(self) -> float:
        """Mean latency [s] (normal: of the unclipped distribution)."""
        if self.kind == "uniform":
            return self.value_s + self.jitter_s / 2
        if self.kind == "lognormal":
            return self.value_s * math.exp(self.log_sigma**2 / 2)
        return self.value_s

    def draw(self, rng: np.random.Generator, n: int) -> FloatArray:
        """Latencies [s] of ``n`` packets, shape (n,)."""
        if self.kind == "fixed" or not self.random:
            return np.full(n, self.value_s)
        if self.kind == "uniform":
            return self.value_s + self.jitter_s * rng.random(n)
        if self.kind == "normal":
            return np.maximum(0.0, rng.normal(self.value_s, self.jitter_s, n))
        return self.value_s * np.exp(self.log_sigma * rng.standard_normal(n))


@dataclass(frozen=True, slots=True)
class LossModel:
    """Packet loss: none, Bernoulli (independent drops with probability ``p``) or Gilbert-Elliott.

    Gilbert-Elliott: each link is a two-state Markov chain advanced once per packet, good -> bad with ``p_gb``
    and bad -> good with ``p_bg``; a packet is lost with ``loss_good`` in the good state, ``loss_bad`` in the
    bad one. Links start in their stationary distribution.
    """

    kind: LossKind = "none"
    p: float = 0.0
    p_gb: float = 0.0
    p_bg: float = 1.0
    loss_good: float = 0.0
    loss_bad: float = 1.0

    def __post_init__(self) -> None:
        for name in ("p", "p_gb", "p_bg", "loss_good", "loss_bad"):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0.0 <= v <= 1.0):
                raise ValueError(f"LossModel.{name} = {v} must be a probability in [0, 1]")
        if self.kind == "gilbert-elliott" and self.p_gb + self.p_bg <= 0:
            raise ValueError("LossModel: Gilbert-Elliott needs p_gb + p_bg > 0 (else the chain never moves)")

    @property
    def p_bad_stationary(self) -> float:
        """Stationary probability of the bad state, p_gb / (p_gb + p_bg) (0 unless Gilbert-Elliott)."""
        if self.kind != "gilbert-elliott":
            return 0.0
        return self.p_gb / (self.p_gb + self.p_bg)

    @property
    def stationary_loss(self) -> float:
        """Long-run fraction of packets lost by this model (range and terrain come on top)."""
        if self.kind == "none":
            return 0.0
        if self.kind == "bernoulli":
            return self.p
        pb = self.p_bad_stationary
        return self.loss_good * (1.0 - pb) + self.loss_bad * pb

    @property
    def mean_burst_packets(self) -> float:
        """Mean number of consecutive packets spent in the bad state, 1 / p_bg (inf when p_bg = 0)."""
        return math.inf if self.p_bg == 0 else 1.0 / self.p_bg

    @property
    def random(self) -> bool:
        """True when some packets are lost at random."""
        return self.stationary_loss > 0 or (self.kind == "gilbert-elliott" and self.loss_good > 0)

    def initial_bad(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """Initial Gilbert-Elliott states of ``n`` links (True = bad), drawn from the stationary distribution."""
        if self.kind != "gilbert-elliott":
            return np.zeros(n, dtype=bool)
        return rng.random(n) < self.p_bad_stationary

    def draw(self, rng: np.random.Generator, bad: np.ndarray) -> np.ndarray:
        """Losses of one packet on each link (True = lost), shape like ``bad``; advances ``bad`` in place."""
        n = bad.shape[0]
        if self.kind == "none":
            return np.zeros(n, dtype=bool)
        if self.kind == "bernoulli":
            return np.asarray(rng.random(n) < self.p)
        u = rng.random((2, n))
        bad[:] = np.where(bad, u[0] >= self.p_bg, u[0] < self.p_gb)
        return np.asarray(u[1] < np.where(bad, self.loss_bad, self.loss_good))


@dataclass(frozen=True, slots=True)
class DatalinkConfig:
    """The link as the scenario's [datalink] table describes it (times in seconds here, ms in TOML).

    rate_hz : broadcast rate of every sender; phase_s : per-sender offset of the first broadcast [s]
    (one value for all, or one per sender); range_m : largest sender-receiver distance that still
    receives (None: unlimited); line_of_sight : terrain between sender and receiver blocks the packet,
    checked every ``los_spacing_m`` along the line; reorder : packets may overtake each other (else a
    packet is never delivered before the one sent before it on the same link).
    """

    rate_hz: float = 20.0
    phase_s: tuple[float, ...] = (0.0,)
    latency: LatencyModel = LatencyModel()
    loss: LossModel = LossModel()
    range_m: float | None = None
    line_of_sight: bool = False
    los_spacing_m: float = 10.0
    reorder: bool = False

    def __post_init__(self) -> None:
        if not (math.isfinite(self.rate_hz) and self.rate_hz > 0):
            raise ValueError(f"DatalinkConfig.rate_hz = {self.rate_hz} must be finite and > 0")
        if not self.phase_s or any(not (math.isfinite(p) and p >= 0) for p in self.phase_s):
            raise ValueError(f"DatalinkConfig.phase_s = {self.phase_s} needs one or more offsets >= 0")
        if self.range_m is not None and not self.range_m > 0:
            raise ValueError(f"DatalinkConfig.range_m = {self.range_m} must be > 0 (None: unlimited)")
        if not self.los_spacing_m > 0:
            raise ValueError(f"DatalinkConfig.los_spacing_m = {self.los_spacing_m} must be > 0")

    @property
    def period_s(self) -> float:
        """Broadcast period [s]."""
        return 1.0 / self.rate_hz

    def phases_for(self, n_senders: int) -> FloatArray:
        """Per-sender phase offsets [s], shape (n_senders,)."""
        if len(self.phase_s) == 1:
            return np.full(n_senders, self.phase_s[0])
        if len(self.phase_s) != n_senders:
            raise ValueError(f"DatalinkConfig.phase_s has {len(self.phase_s)} offsets for {n_senders} senders")
        return np.asarray(self.phase_s, dtype=float)


def line_of_sight(height_m: HeightFn, a_m: FloatArray, b_m: FloatArray, spacing_m: float) -> np.ndarray:
    """Whether the straight lines a -> b (each (n, 3), y up) stay above the terrain, shape (n,).

    The segment is sampled at least every ``spacing_m`` (end points excluded: an aircraft is above its own
    ground); one vectorised height query for all lines and samples.
    """
    d = b_m - a_m
    length = np.sqrt(np.einsum("ij,ij->i", d, d))
    m = max(2, int(math.ceil(float(length.max(initial=0.0)) / spacing_m)) + 1)
    s = np.linspace(0.0, 1.0, m)[1:-1]
    pts = a_m[:, None, :] + s[None, :, None] * d[:, None, :]
    if pts.shape[1] == 0:
        return np.ones(a_m.shape[0], dtype=bool)
    h = height_m(pts[..., 0], pts[..., 2])
    return np.all(pts[..., 1] > h, axis=1)


class Datalink:
    """Packets from ``senders`` to ``receivers`` (UAV indices) under a :class:`DatalinkConfig`.

    State per link: the Gilbert-Elliott state and the arrival time of the last packet (in-order delivery).
    Per sender and receiver, the newest delivered message: :attr:`payload` (n_senders, n_receivers, P), its
    number :attr:`held_id` (1, 2, ... in sending order; 0 the briefing), its send time :attr:`sent_s` and send step
    :attr:`held_step` (the briefing: step 0). A link without range and line of sight can instead be planned
    before the run with the same packets (:func:`sim.info.delivery.plan_delivery`).
    Counters per link: packets sent, delivered, lost to the loss model, to range and to terrain.
    The guidance loop calls :meth:`step` every step; a step with nothing arriving costs no array work.
    """

    def __init__(
        self,
        config: DatalinkConfig,
        senders: tuple[int, ...],
        receivers: tuple[int, ...],
        payload_size: int,
        *,
        loss_rng: np.random.Generator,
        latency_rng: np.random.Generator,
        height_m: HeightFn | None = None,
    ) -> None:
        self.config = config
        self.senders = np.asarray(senders, dtype=int)
        self.receivers = np.asarray(receivers, dtype=int)
        ns, nr = len(senders), len(receivers)
        self._nr = nr
        self._loss_rng, self._lat_rng, self._height = loss_rng, latency_rng, height_m
        self._phase_s = [float(p) for p in config.phases_for(ns)]
        self._next_tx_s = list(self._phase_s)
        self._bad = config.loss.initial_bad(loss_rng, ns * nr).reshape(ns, nr)
        self._last_arrival_s = np.full((ns, nr), -math.inf)
        #: the newest message each receiver holds from each sender, and its number (0: the briefing)
        self.payload = np.zeros((ns, nr, payload_size))
        self.held_id = np.zeros((ns, nr), dtype=np.int64)
        self.sent_s = np.full((ns, nr), -math.inf)
        #: the guidance step the held message was sent at (0: the briefing, the step-0 message)
        self.held_step = np.zeros((ns, nr), dtype=np.int64)
        #: index of the current guidance step (one :meth:`step` call per guidance step from step 0)
        self.k = -1
        #: per link: delivered this step (reset by :meth:`step`)
        self.received = np.zeros((ns, nr), dtype=bool)
        self._received_any = False
        self._n_sent = [0] * ns
        self.n_delivered = np.zeros((ns, nr), dtype=np.int64)
        self.n_lost_model = np.zeros((ns, nr), dtype=np.int64)
        self.n_lost_range = np.zeros((ns, nr), dtype=np.int64)
        self.n_lost_terrain = np.zeros((ns, nr), dtype=np.int64)
        # packets in flight: [sender row, number, send time, arrivals, first arrival, payload, send step]; arrivals is
        # None (one time for all receivers), a bool mask (one time, these receivers) or (nr,) times (inf: lost or
        # delivered)
        self._flight: list[list[Any]] = []
        self._dist_check = config.range_m is not None
        self._los = config.line_of_sight and height_m is not None
        self._lossy = config.loss.kind != "none" and config.loss.random
        #: per sender: every receiver holds the same message (the shared-leader fast path of the followers)
        self.same_held = [True] * ns
        self._fixed_latency = not config.latency.random

    @property
    def n_sent(self) -> np.ndarray:
        """(n_senders, n_receivers) packets sent on each link."""
        return np.repeat(np.asarray(self._n_sent, dtype=np.int64)[:, None], self._nr, axis=1)

    def seed_messages(self, t_s: float, payload: FloatArray) -> None:
        """Every receiver holds ``payload`` (n_senders, P) as sent at ``t_s`` (the briefing before the run)."""
        self.payload[:] = payload[:, None, :]
        self.sent_s[:] = t_s

    def due(self, t_s: float) -> bool:
        """True when some sender's broadcast falls due at or before ``t_s``."""
        return min(self._next_tx_s) <= t_s + _EPS_S

    def step(self, t_s: float, p_true_m: FloatArray, payload: FloatArray | None) -> None:
        """Advance to ``t_s``: send the due senders' ``payload`` rows (n_senders, P), then deliver what arrived.

        ``p_true_m`` (n_uav, 3) are the true positions (range and line of sight are physics, not estimates).
        """
        self.k += 1
        if self._received_any:
            self.received[:] = False
            self._received_any = False
        if payload is not None:
            rate = self.config.rate_hz
            for s, nxt in enumerate(self._next_tx_s):
                if nxt > t_s + _EPS_S:
                    continue
                self._send(s, t_s, payload[s], p_true_m)
                # the next slot after t_s on the sender's own grid phase + j / rate (no accumulated drift)
                j = math.floor((t_s - self._phase_s[s]) * rate + 1e-6) + 1
                self._next_tx_s[s] = self._phase_s[s] + j / rate
        if self._flight:
            self._deliver(t_s)

    def _send(self, s: int, t_s: float, row: FloatArray, p_true_m: FloatArray) -> None:
        cfg = self.config
        nr = self._nr
        self._n_sent[s] += 1
        ok: np.ndarray | None = None  # None: every receiver still reachable
        if self._dist_check:
            d = p_true_m[self.receivers] - p_true_m[self.senders[s]]
            far = np.einsum("ij,ij->i", d, d) > float(cfg.range_m) ** 2  # type: ignore[arg-type]
            self.n_lost_range[s] += far
            ok = ~far
        if self._los and (ok is None or ok.any()):
            a = np.broadcast_to(p_true_m[self.senders[s]], (nr, 3))
            assert self._height is not None
            blocked = ~line_of_sight(self._height, a, p_true_m[self.receivers], cfg.los_spacing_m)
            if ok is not None:
                blocked &= ok
            self.n_lost_terrain[s] += blocked
            ok = ~blocked if ok is None else ok & ~blocked
        if self._lossy:
            lost = cfg.loss.draw(self._loss_rng, self._bad[s])
            if ok is not None:
                lost &= ok
            if lost.any():
                self.n_lost_model[s] += lost
                ok = ~lost if ok is None else ok & ~lost
        if ok is not None and not ok.any():
            return
        if self._fixed_latency:
            # one arrival time for every receiver that gets it (ok None: all); no per-link arrays, and in order
            self._flight.append(
                [s, self._n_sent[s], t_s, ok, t_s + cfg.latency.value_s, np.array(row, dtype=float), self.k]
            )
            return
        arrival = t_s + cfg.latency.draw(self._lat_rng, nr)
        if not cfg.reorder:  # never before the packet sent before it on the same link
            arrival = np.maximum(arrival, self._last_arrival_s[s])
        if ok is not None:
            arrival = np.where(ok, arrival, math.inf)
            self._last_arrival_s[s] = np.where(ok, arrival, self._last_arrival_s[s])
        else:
            self._last_arrival_s[s] = arrival
        self._flight.append(
            [s, self._n_sent[s], t_s, arrival, float(arrival.min()), np.array(row, dtype=float), self.k]
        )

    def _deliver(self, t_s: float) -> None:
        now = t_s + _EPS_S
        done = False
        for item in self._flight:
            if item[4] > now:
                continue
            s, mid, sent, arrival, row, ks = item[0], item[1], item[2], item[3], item[5], item[6]
            if arrival is None:  # one arrival time for all; in order, so newer than what they hold
                self.held_id[s] = mid
                self.held_step[s] = ks
                self.sent_s[s] = sent
                self.payload[s] = row
                self.received[s] = True
                self._received_any = True
                self.n_delivered[s] += 1
                self.same_held[s] = True
                item[4] = math.inf
                done = True
                continue
            if arrival.dtype == bool:  # fixed latency, some receivers lost it
                self.held_id[s, arrival] = mid
                self.held_step[s, arrival] = ks
                self.sent_s[s, arrival] = sent
                self.payload[s, arrival] = row
                self.received[s] = arrival
                self._received_any = True
                self.n_delivered[s] += arrival
                item[4] = math.inf
                done = True
                held = self.held_id[s]
                self.same_held[s] = bool((held == held[0]).all())
                continue
            ready = arrival <= now
            newer = ready & (sent >= self.sent_s[s])  # >=: a packet sent at t = 0 replaces the briefing
            self.held_id[s, newer] = mid
            self.held_step[s, newer] = ks
            self.payload[s, newer] = row
            self.sent_s[s, newer] = sent
            self.received[s, ready] = True
            self._received_any = True
            self.n_delivered[s] += ready
            arrival[ready] = math.inf
            item[4] = float(arrival.min())
            done = done or item[4] == math.inf
            held = self.held_id[s]
            self.same_held[s] = bool((held == held[0]).all())
        if done:
            self._flight = [item for item in self._flight if item[4] != math.inf]
