"""Topology "all": every follower broadcasts its own estimate to every other UAV, on the leader's link model.

The followers' messages have the leader's fields (:data:`sim.info.buffer.LEADER_FIELDS`): position, speed and
angles of the sender's own estimate, the rates as the change of that estimate over the last guidance step (zero
at step 0). Each follower has its own phase and its own loss and latency draws, from generators spawned after
the leader's (so the leader -> follower packets are those of topology "leader"). A position-free link is
planned before the run (:mod:`sim.info.delivery`), otherwise stepped (:class:`sim.info.datalink.Datalink`).
The followers' controllers still fly on the leader's messages; this keeps the neighbour information for
neighbour-based controllers (:meth:`NeighbourLink.rows`) and the summary (:class:`sim.results.NeighbourRecord`).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from sim.info.buffer import N_FIELDS
from sim.info.datalink import Datalink, DatalinkConfig, HeightFn
from sim.info.delivery import DeliveryPlan, plan_applies, plan_delivery
from sim.results import NeighbourRecord
from sim.scenario import ScenarioError
from sim.state import PSI, THETA, FloatArray, V

#: largest (steps x senders x receivers) the neighbour record may hold (~33 bytes each with its plan)
MAX_LINK_STEPS = 20_000_000


class NeighbourRows(NamedTuple):
    """What every UAV (column r, UAV index) holds of every follower (row s: UAV s + 1) at one step.

    ``held_step`` (nf, n) the step of the held message; ``age_s`` (nf, n) its age; ``messages`` (nf, n, N_FIELDS)
    the messages themselves. A follower's own column is its current estimate (this step, age 0).
    """

    held_step: np.ndarray
    age_s: FloatArray
    messages: FloatArray


class NeighbourLink:
    """The followers' broadcasts of one run of ``n_steps`` guidance steps (senders 1..nf, receivers 0..nf).

    :meth:`step` is called once per guidance step in order from step 0 with the UAVs' own estimates.
    The link's draws include a follower's link to itself; it is never used (its own column is its estimate).
    """

    def __init__(
        self,
        config: DatalinkConfig,
        n_uav: int,
        n_steps: int,
        dt_s: float,
        *,
        loss_rng: np.random.Generator,
        latency_rng: np.random.Generator,
        height_m: HeightFn | None = None,
    ) -> None:
        nf = self.nf = n_uav - 1
        size = n_steps * nf * n_uav
        if size > MAX_LINK_STEPS:
            raise ScenarioError(
                f"datalink.topology = 'all' with {nf} followers over {n_steps} steps records {size:,} link-steps "
                f"(more than {MAX_LINK_STEPS:,}); use topology = 'leader', fewer followers or a shorter run"
            )
        self.dt_s = dt_s
        self._t_s = np.arange(n_steps, dtype=np.float64) * dt_s
        #: every UAV's own estimate at every step (the followers' broadcasts are read from it)
        self.own = np.zeros((n_steps, n_uav, 6))
        self._uav = np.arange(1, n_uav)
        self._k_run = 0
        self.plan: DeliveryPlan | None = None
        self.link: Datalink | None = None
        if plan_applies(config):
            self.plan = plan_delivery(config, nf, n_uav, n_steps, dt_s, loss_rng=loss_rng, latency_rng=latency_rng)
            self.held_step = self.plan.held_step
            self.age_s = self._t_s[:, None, None] - self._t_s[self.held_step]
        else:
            self.link = Datalink(
                config, tuple(range(1, n_uav)), tuple(range(n_uav)), N_FIELDS,
                loss_rng=loss_rng, latency_rng=latency_rng, height_m=height_m if config.line_of_sight else None,
            )
            self.held_step = np.zeros((n_steps, nf, n_uav), dtype=np.int64)
            self.age_s = np.zeros((n_steps, nf, n_uav))

    def step(self, k: int, t_s: float, x_est: FloatArray, x: FloatArray) -> None:
        """Step ``k`` at ``t_s``: keep the estimates ``x_est`` (n, 6); an incremental link sends and delivers
        (``x`` the true states, for range and line of sight).
        """
        self.own[k] = x_est
        self._k_run = k + 1
        link = self.link
        if link is None:
            return
        now = np.full(self.nf, k, dtype=np.int64)
        if k == 0:
            link.seed_messages(t_s, self.messages(now))
        link.step(t_s, x[:, :3], self.messages(now) if link.due(t_s) else None)
        self.held_step[k] = link.held_step
        self.age_s[k] = t_s - link.sent_s

    def messages(self, held_step: np.ndarray) -> FloatArray:
        """The followers' messages (nf, ..., N_FIELDS) of the steps ``held_step`` (nf, ...), row s from UAV s + 1."""
        u = self._uav.reshape((self.nf,) + (1,) * (held_step.ndim - 1))
        cur = self.own[held_step, u]
        prev = self.own[np.maximum(held_step - 1, 0), u]
        rate = (cur - prev) / self.dt_s  # 0 at step 0 (prev is cur)
        out = np.empty(held_step.shape + (N_FIELDS,))
        out[..., :6] = cur
        out[..., 6], out[..., 7], out[..., 8] = rate[..., THETA], rate[..., PSI], rate[..., V]
        return out

    def rows(self, k: int) -> NeighbourRows:
        """What every UAV holds of every follower at step ``k`` (after :meth:`step` k)."""
        held = self.held_step[k].copy()
        age = self.age_s[k].copy()
        s = np.arange(self.nf)
        held[s, s + 1] = k
        age[s, s + 1] = 0.0
        return NeighbourRows(held, age, self.messages(held))

    def record(self, k_end: int) -> NeighbourRecord:
        """The followers' view of each other over steps 0 .. k_end - 1 (counters over the steps run)."""
        if self.plan is not None:
            c = self.plan.counts_until(self._k_run)
            sent, lost = c.sent, c.lost_model + c.lost_range + c.lost_terrain
        else:
            assert self.link is not None
            ln = self.link
            sent, lost = ln.n_sent, ln.n_lost_model + ln.n_lost_range + ln.n_lost_terrain
        sent, lost = sent[:, 1:].copy(), lost[:, 1:].copy()  # receivers: the followers
        age = self.age_s[:k_end, :, 1:].copy()
        d = np.arange(self.nf)
        age[:, d, d] = np.nan
        sent[d, d] = 0
        lost[d, d] = 0
        return NeighbourRecord(age, sent, lost)


__all__ = ["MAX_LINK_STEPS", "NeighbourLink", "NeighbourRows"]
