"""The information layer between the true states and the guidance: who knows what, when.

:func:`build_info` returns None for a scenario without [datalink] and [navigation] (the runner then reads the
truth, exactly as before). Otherwise :class:`InfoLayer` gives each UAV its own-state estimate
(:mod:`sim.info.navigation`), carries the leader's broadcast of its estimate to every follower
(:mod:`sim.info.datalink`) and hands each follower its view of the leader now (:mod:`sim.info.buffer`), and it
records what it did for the summary (:class:`sim.results.LinkRecord`).
"""

from __future__ import annotations

from dataclasses import replace
from typing import NamedTuple

import numpy as np

from guidance.frames import trajectory_rotation
from guidance.relative import LeaderInfo, RelativeState, relative_state, relative_state_each
from sim.info.buffer import N_FIELDS, BufferConfig, extrapolate_one, hold_heading_altitude_command
from sim.info.datalink import Datalink, DatalinkConfig, HeightFn, LatencyModel, LossModel
from sim.info.delivery import DeliveryPlan, plan_applies, plan_delivery
from sim.info.live import LinkCheck, LiveLink, build_link_check, build_live_link
from sim.info.navigation import Navigation, NavigationConfig
from sim.info.neighbours import NeighbourLink, NeighbourRows
from sim.results import LinkRecord
from sim.scenario import Scenario
from sim.scenario.schema import DatalinkSection, NavigationSection
from sim.state import FloatArray, V, Y

#: spawn keys of the seed's child generators: (loss, latency, navigation); independent of the runner's own stream
STREAM_LOSS, STREAM_LATENCY, STREAM_NAVIGATION = 0, 1, 2
#: topology "all": the followers' broadcasts draw from two further children (loss, latency)
STREAM_NEIGHBOUR_LOSS, STREAM_NEIGHBOUR_LATENCY = 3, 4


def datalink_config(sec: DatalinkSection) -> tuple[DatalinkConfig, BufferConfig]:
    """The link and buffer records of a [datalink] table (ms -> s)."""
    phases = sec.phase_offset_ms if isinstance(sec.phase_offset_ms, tuple) else (sec.phase_offset_ms,)
    latency = LatencyModel(sec.latency, sec.latency_ms / 1000.0, sec.latency_jitter_ms / 1000.0, sec.latency_log_sigma)
    if sec.loss == "bernoulli":
        loss = LossModel("bernoulli", p=sec.loss_p or 0.0)
    else:
        p_gb, p_bg = sec.ge_probabilities()
        loss = LossModel("gilbert-elliott", p_gb=p_gb, p_bg=p_bg, loss_good=sec.ge_loss_good, loss_bad=sec.ge_loss_bad)
    link = DatalinkConfig(
        rate_hz=sec.rate_hz,
        phase_s=tuple(p / 1000.0 for p in phases),
        latency=latency,
        loss=loss,
        range_m=sec.range_m,
        line_of_sight=sec.line_of_sight,
        los_spacing_m=sec.los_spacing_m,
        reorder=sec.reorder,
    )
    return link, BufferConfig(sec.extrapolation, sec.timeout_ms / 1000.0, sec.fallback)


def navigation_config(sec: NavigationSection) -> NavigationConfig:
    """The navigation record of a [navigation] table."""
    return NavigationConfig(sec.rate_hz, sec.position_sigma_m, sec.velocity_sigma_mps, sec.bias_sigma_m, sec.bias_tau_s)


def info_generators(seed: int) -> list[np.random.Generator]:
    """The (loss, latency, navigation) generators: children spawned from the scenario seed."""
    return [np.random.default_rng(c) for c in np.random.SeedSequence(seed).spawn(3)]


def neighbour_generators(seed: int) -> list[np.random.Generator]:
    """The followers' broadcast (loss, latency) generators: the seed's children 3 and 4 (0-2 as before)."""
    return [np.random.default_rng(c) for c in np.random.SeedSequence(seed).spawn(5)[3:]]


class LeaderRows(NamedTuple):
    """What each of the nf followers holds of the leader at one guidance step (views, not copies; do not write).

    ``held_step`` (nf,) int64: the step whose leader message it holds (:attr:`InfoLayer.messages` row);
    ``age_s`` (nf,) that message's age; ``on_fallback`` (nf,) older than the timeout; ``straight`` (nf,) the rows
    to extrapolate in a straight line (on a ``hold_offset`` fallback); ``same``: every follower holds the same
    packet (the shared-leader fast path).
    """

    held_step: np.ndarray
    age_s: FloatArray
    on_fallback: np.ndarray
    straight: np.ndarray
    same: bool


class InfoLayer:
    """Own-state estimates and the leader -> followers link of one run of ``n_steps`` guidance steps.

    A link whose delivery ignores the positions (no range_m, no line_of_sight) is planned before the run
    (:func:`sim.info.delivery.plan_delivery`: the same packets as the incremental :class:`Datalink`), and the
    per-step record (message age, fallback, arrivals) is filled up front; otherwise the incremental link is
    stepped every guidance step. Either way :meth:`leader_rows` gives the followers' rows of the current step.
    For the compiled point-mass loop the range / line-of-sight link is instead a :class:`sim.info.live.LiveLink`
    (``compiled_terrain`` given) that the loop steps itself, filling the same records.
    """

    def __init__(
        self, scn: Scenario, n_steps: int, height_m: HeightFn | None = None,
        compiled_terrain: tuple[FloatArray, ...] | None = None, *, compiled: bool = False,
        checked_plan: bool = True,
    ) -> None:
        n = scn.n_followers + 1
        nf = self.nf = n - 1
        dt_s = scn.scenario.dt_s
        rng_loss, rng_lat, rng_nav = info_generators(scn.scenario.seed)
        self.nav = Navigation(navigation_config(scn.navigation), n, rng_nav) if scn.navigation is not None else None
        self.link: Datalink | None = None
        self.plan: DeliveryPlan | None = None
        #: the range / line-of-sight link stepped in the compiled loop (compiled_terrain given; else :attr:`link`)
        self.live: LiveLink | None = None
        #: a range / line-of-sight link flown on its plan, checked in the compiled loop (``checked_plan``)
        self.check: LinkCheck | None = None
        #: topology "all": the followers' broadcasts (None: topology "leader")
        self.neighbours: NeighbourLink | None = None
        self._x_est_now: FloatArray | None = None
        self.buffer = BufferConfig()
        #: the leader's message of every step (row k: what it sent, or would have sent, at step k)
        self.messages = np.zeros((n_steps, N_FIELDS))
        self.rec_age = np.zeros((n_steps, nf))
        self.rec_fb = np.zeros((n_steps, nf), dtype=bool)
        self.rec_rx = np.zeros((n_steps, nf), dtype=bool)
        self.rec_err = np.zeros((n_steps, nf, 3))
        self._no = np.zeros(nf, dtype=bool)
        self._yes = np.ones(nf, dtype=bool)
        self._k_run = 0
        if scn.datalink is not None:
            cfg, self.buffer = datalink_config(scn.datalink)
            if scn.datalink.topology == "all":
                # one phase per sender (leader first) or one for all; the followers' links on their own draws
                nb_cfg = replace(cfg, phase_s=cfg.phase_s[1:]) if len(cfg.phase_s) > 1 else cfg
                cfg = replace(cfg, phase_s=cfg.phase_s[:1])
                nb_loss, nb_lat = neighbour_generators(scn.scenario.seed)
                self.neighbours = NeighbourLink(
                    nb_cfg, n, n_steps, dt_s, loss_rng=nb_loss, latency_rng=nb_lat, height_m=height_m
                )
            if plan_applies(cfg):
                if compiled:  # the same plan, built by compiled loops (the numpy build stays the reference)
                    from sim.info.delivery_kernel import plan_delivery_compiled

                    self.plan = plan_delivery_compiled(
                        cfg, 1, nf, n_steps, dt_s, loss_rng=rng_loss, latency_rng=rng_lat
                    )
                else:
                    self.plan = plan_delivery(cfg, 1, nf, n_steps, dt_s, loss_rng=rng_loss, latency_rng=rng_lat)
            elif compiled_terrain is not None and self.neighbours is None and checked_plan:
                # planned as if nothing were cut (then the very packets of the stepped link), checked by the loop
                from sim.info.delivery_kernel import plan_delivery_compiled

                self.plan = plan_delivery_compiled(
                    replace(cfg, range_m=None, line_of_sight=False), 1, nf, n_steps, dt_s, loss_rng=rng_loss,
                    latency_rng=rng_lat,
                )
                self.check = build_link_check(cfg, nf, n_steps, dt_s, compiled_terrain)
            elif compiled_terrain is not None and self.neighbours is None:
                self.live = build_live_link(
                    cfg, nf, n_steps, dt_s, self.buffer.timeout_s + 1e-9, self.buffer.fallback == "hold_offset",
                    loss_rng=rng_loss, latency_rng=rng_lat, terrain=compiled_terrain,
                )
            else:
                self.link = Datalink(
                    cfg, (0,), tuple(range(1, n)), N_FIELDS,
                    loss_rng=rng_loss, latency_rng=rng_lat,
                    height_m=height_m if cfg.line_of_sight else None,
                )
        #: fallback hold_offset: a timed-out follower flies on the leader extrapolated in a straight line
        self._straight = self.buffer.fallback == "hold_offset"
        if self.plan is not None:
            t_s = np.arange(n_steps, dtype=np.float64) * dt_s
            self.held_step = np.ascontiguousarray(self.plan.held_step[:, 0, :])
            self.rec_age = t_s[:, None] - t_s[self.held_step]
            self.rec_fb = self.rec_age > self.buffer.timeout_s + 1e-9
            self.rec_rx = np.ascontiguousarray(self.plan.received[:, 0, :])
            self._same = self.plan.same_held[:, 0].tolist()
        else:
            # without a link every follower holds the current message; with the incremental or the live one, filled
            # per step
            self.held_step = np.repeat(np.arange(n_steps, dtype=np.int64)[:, None], nf, axis=1)
            if self.link is None and self.live is None:
                self.rec_rx[:] = True
            self._same = [True] * n_steps
        self.rec_straight = self.rec_fb if self._straight else np.zeros_like(self.rec_fb)
        #: per step: every follower holds the same packet (written by the compiled loop of a live link)
        self.rec_same = np.ones(n_steps, dtype=bool)
        self._was_fb = np.zeros(nf, dtype=bool)
        self._hold_alt_m = np.zeros(nf)
        self._hold_v_mps = np.zeros(nf)

    @property
    def datalink(self) -> bool:
        """True when the scenario has a [datalink] (planned or incremental)."""
        return self.plan is not None or self.link is not None or self.live is not None

    def leader_rows(
        self, k: int, t_s: float, message: list[float], x: FloatArray, x_est: FloatArray | None = None
    ) -> LeaderRows:
        """The followers' rows of step ``k`` at ``t_s``, after the leader sent ``message`` (N_FIELDS floats).

        Called once per guidance step in order from step 0; ``x`` the true states (range and terrain of the
        incremental link). A planned link (or none) costs only the message's copy into :attr:`messages` and
        row indexing; the incremental link is stepped. Topology "all" also keeps every UAV's own estimate
        ``x_est`` (n, 6) for the followers' broadcasts (default: what :meth:`estimate` returned last).
        """
        if self.live is not None:
            raise ValueError("InfoLayer.leader_rows: a live link is stepped by the compiled loop (mark_run)")
        self.messages[k] = message
        self._k_run = k + 1
        if self.neighbours is not None:
            own = x_est if x_est is not None else self._x_est_now
            if own is None:
                raise ValueError("InfoLayer.leader_rows: topology 'all' needs x_est (or estimate() called first)")
            self.neighbours.step(k, t_s, own, x)
        link = self.link
        if link is not None:
            if k == 0:
                link.seed_messages(t_s, self.messages[:1])
            link.step(t_s, x[:, :3], self.messages[k : k + 1] if link.due(t_s) else None)
            self.rec_rx[k] = link.received[0]
            self.held_step[k] = link.held_step[0]
            self.rec_age[k] = t_s - link.sent_s[0]
            fb = self.rec_fb[k] = self.rec_age[k] > self.buffer.timeout_s + 1e-9
            if self._straight:
                self.rec_straight[k] = fb
            self._same[k] = link.same_held[0]
        return LeaderRows(self.held_step[k], self.rec_age[k], self.rec_fb[k], self.rec_straight[k], self._same[k])

    def mark_run(self, k_run: int) -> None:
        """Steps 0 .. k_run - 1 ran in a compiled loop that wrote :attr:`messages` itself (no leader_rows calls)."""
        if self.neighbours is not None:
            raise ValueError("InfoLayer.mark_run: topology 'all' records every step through leader_rows")
        self._k_run = k_run

    def estimate(self, t_s: float, x: FloatArray) -> FloatArray:
        """Every UAV's estimate of its own state at ``t_s`` (the truth ``x`` itself without [navigation])."""
        est = x if self.nav is None else self.nav.estimate(t_s, x)
        self._x_est_now = est
        return est

    def neighbour_rows(self, k: int) -> NeighbourRows | None:
        """Topology "all": what every UAV holds of every follower at step ``k`` (None: topology "leader")."""
        return None if self.neighbours is None else self.neighbours.rows(k)

    def relative(
        self, k: int, t_s: float, message: list[float], x: FloatArray, x_est: FloatArray, g_mps2: float
    ) -> tuple[RelativeState, np.ndarray]:
        """Each follower's relative state at step ``k`` from what it knows, and who is on its fallback (nf,).

        ``message`` (N_FIELDS floats) is what the leader sends now; ``x`` the true states (range, terrain),
        ``x_est`` the estimates (the followers' own states). Without [datalink] every follower has ``message``
        itself, age 0. When every follower holds the same message (the common case) the leader view is
        extrapolated once, in floats, and the shared-leader :func:`relative_state` is used.
        """
        rows = self.leader_rows(k, t_s, message, x, x_est)
        held = rows.held_step
        if rows.same:  # scalars: every follower holds the same message
            msg = self.messages[int(held[0])].tolist()
            return self._shared(msg, float(rows.age_s[0]), bool(rows.straight[0]), x_est, g_mps2), rows.on_fallback
        # followers holding different messages: extrapolate each distinct message once (floats), then gather
        mode = self.buffer.extrapolation
        ages, flat = rows.age_s.tolist(), rows.straight.tolist()
        done: dict[int, list[float]] = {}
        out = []
        for f, i in enumerate(held.tolist()):
            row = done.get(i)
            if row is None:
                p, v, th, ps, thd, psd = extrapolate_one(self.messages[i].tolist(), ages[f], mode, flat[f])
                row = done[i] = [*p, v, th, ps, thd, psd]
            out.append(row)
        m = np.array(out)
        rel = relative_state_each(m[:, :3], m[:, 3], m[:, 4], m[:, 5], m[:, 6], m[:, 7], x_est[1:], g_mps2)
        return rel, rows.on_fallback

    def _shared(
        self, msg: list[float], age_s: float, straight: bool, x_est: FloatArray, g_mps2: float
    ) -> RelativeState:
        p, v, th, ps, thd, psd = extrapolate_one(msg, age_s, self.buffer.extrapolation, straight)
        leader = LeaderInfo(np.array(p), v, th, ps, thd, psd, trajectory_rotation(th, ps))
        return relative_state(leader, x_est[1:], g_mps2)

    @property
    def hold_heading_altitude(self) -> bool:
        """True when followers on fallback leave the formation to hold heading and altitude."""
        return self.datalink and self.buffer.fallback == "hold_heading_altitude"

    def fallback_commands(
        self, x_est_f: FloatArray, on_fallback: np.ndarray, u_f: FloatArray, g_mps2: float
    ) -> FloatArray:
        """Followers' commands (nf, 3) with the rows on a ``hold_heading_altitude`` fallback replaced.

        Altitude and speed are held at their estimates when the fallback began.
        """
        entering = on_fallback & ~self._was_fb
        if entering.any():
            self._hold_alt_m[entering] = x_est_f[entering, Y]
            self._hold_v_mps[entering] = x_est_f[entering, V]
        self._was_fb = on_fallback.copy()
        if not on_fallback.any():
            return u_f
        u_hold = hold_heading_altitude_command(x_est_f, self._hold_alt_m, self._hold_v_mps, g_mps2)
        return np.where(on_fallback[:, None], u_hold, u_f)

    def record(self, k_end: int) -> LinkRecord:
        """What happened over steps 0 .. k_end - 1."""
        z = np.zeros(self.nf, dtype=np.int64)
        if self.plan is not None:
            c = self.plan.counts_until(self._k_run)
            sent, delivered, lost_m, lost_r, lost_t = c.sent[0], c.delivered[0], c.lost_model[0], z, z
        elif self.live is not None:
            c = self.live.counts_now()
            sent, delivered, lost_m, lost_r, lost_t = c.sent[0], c.delivered[0], c.lost_model[0], c.lost_range[0], \
                c.lost_terrain[0]
        elif self.link is not None:
            link = self.link
            sent, delivered = link.n_sent[0], link.n_delivered[0]
            lost_m, lost_r, lost_t = link.n_lost_model[0], link.n_lost_range[0], link.n_lost_terrain[0]
        else:
            sent = delivered = lost_m = lost_r = lost_t = z
        return LinkRecord(
            datalink=self.datalink,
            sent=sent.copy(),
            delivered=delivered.copy(),
            lost_model=lost_m.copy(),
            lost_range=lost_r.copy(),
            lost_terrain=lost_t.copy(),
            received=self.rec_rx[:k_end].copy(),
            on_fallback=self.rec_fb[:k_end].copy(),
            msg_age_s=self.rec_age[:k_end].copy(),
            est_err_m=self.rec_err[:k_end].copy(),
            neighbours=None if self.neighbours is None else self.neighbours.record(k_end),
        )


def build_info(
    scn: Scenario, n_steps: int, height_m: HeightFn | None = None,
    compiled_terrain: tuple[FloatArray, ...] | None = None, *, compiled: bool = False, checked_plan: bool = True,
) -> InfoLayer | None:
    """The information layer of a scenario, or None for the ideal one (no [datalink], no [navigation]).

    ``compiled_terrain`` (planner.terrain_kernel.PackedTerrain.arrays of the terrain ``height_m`` queries): a range /
    line-of-sight link of topology "leader" is built for the compiled loop: planned and checked
    (:attr:`InfoLayer.check`, ``checked_plan``) or stepped (:attr:`InfoLayer.live`). ``compiled``: the compiled
    path's run; its delivery plan is built by :mod:`sim.info.delivery_kernel` (the same plan).
    """
    if scn.datalink is None and scn.navigation is None:
        return None
    return InfoLayer(scn, n_steps, height_m, compiled_terrain, compiled=compiled, checked_plan=checked_plan)


def random_keys(scn: Scenario) -> tuple[str, ...]:
    """The [datalink]/[navigation] keys whose draws depend on the seed."""
    out = []
    if scn.datalink is not None:
        cfg, _ = datalink_config(scn.datalink)
        if cfg.loss.random:
            out.append("datalink.loss")
        if cfg.latency.random:
            out.append("datalink.latency")
    if scn.navigation is not None and navigation_config(scn.navigation).noisy:
        out.append("navigation")
    return tuple(out)


__all__ = [
    "InfoLayer", "LeaderRows", "build_info", "datalink_config", "info_generators", "navigation_config",
    "neighbour_generators", "random_keys",
]
