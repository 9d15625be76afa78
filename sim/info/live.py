"""The inputs and state of the compiled range / line-of-sight link (:func:`sim.fast_link.link_step`).

A link with a range limit or terrain line of sight depends on where the UAVs fly, so it cannot be planned before
the run (:mod:`sim.info.delivery`); but its random draws do not: every packet draws its losses on every link,
and its latencies on every link only when some receiver still gets it. :func:`build_live_link` draws the losses
of every packet and a pool of latencies (one per link and packet, consumed in order by the packets that reach
someone) from the link's generators in :class:`sim.info.datalink.Datalink`'s order (a generator's n draws in one
call are its n draws one by one), so the compiled step gives the very same packets as the incremental link.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sim.info.datalink import _EPS_S, DatalinkConfig
from sim.info.delivery import LinkCounts, send_steps
from sim.state import FloatArray

# the kernel's parameter layout (sim.fast_link L_*, I_*, C_*, K_*: kept in step, tests/unit/test_fast_link.py)
_N_LPRM, _N_LIPRM, _N_CNT = 10, 6, 3
_LOSS_KIND = {"none": 0, "bernoulli": 1, "gilbert-elliott": 2}
#: terrain arrays of a link without line of sight (never read): sim.fast_link's terrain arguments
_NO_TERRAIN: tuple[FloatArray, ...] = (np.zeros(15), np.zeros((0, 5)), np.zeros((0, 4)), np.zeros((0, 5)),
                                       np.zeros((2, 2)))


@dataclass(frozen=True, slots=True)
class LiveLink:
    """One run's leader -> followers link for the compiled loop: parameters, draws, state (arrays, in place).

    ``lprm``/``liprm`` the parameters, ``send_at`` (T,) the packet sent at each step (-1: none), ``loss_u``
    (P, 2, nr) each packet's uniforms (Gilbert-Elliott: transition, loss; Bernoulli: row 0), ``lat_s`` (P nr,)
    the latency pool [s]; the state: Gilbert-Elliott ``bad`` (nr,), ``cnt`` (sent, latencies used, first packet
    in flight), per receiver the held packet ``held_id`` / ``held_step`` / ``sent_s`` and the last arrival
    ``last_arrival_s``, ``counts`` (4, nr) delivered / lost model / range / terrain, packets in flight
    ``fl_*``; ``terrain`` the packed terrain (planner.terrain_kernel.PackedTerrain.arrays), ``work`` scratch.
    """

    lprm: FloatArray
    liprm: np.ndarray
    send_at: np.ndarray
    loss_u: FloatArray
    lat_s: FloatArray
    bad: np.ndarray
    cnt: np.ndarray
    held_id: np.ndarray
    held_step: np.ndarray
    sent_s: FloatArray
    last_arrival_s: FloatArray
    counts: np.ndarray
    fl_arrival: FloatArray
    fl_first: FloatArray
    fl_sent: FloatArray
    fl_step: np.ndarray
    ok: np.ndarray
    terrain: tuple[FloatArray, ...]
    work: FloatArray

    def __post_init__(self) -> None:
        nr = self.held_id.shape[0]
        n_p = self.fl_first.shape[0]
        if self.lprm.shape != (_N_LPRM,) or self.liprm.shape != (_N_LIPRM,) or self.cnt.shape != (_N_CNT,):
            raise ValueError("LiveLink: lprm, liprm or cnt has the wrong length for sim.fast_link")
        short = bool(self.liprm[3]) and self.lat_s.shape[0] < n_p * nr  # random latency: one per packet and link
        if self.loss_u.shape != (n_p, 2, nr) or self.fl_arrival.shape != (n_p, nr) or short:
            raise ValueError(f"LiveLink: draws or flight arrays disagree with {n_p} packets to {nr} receivers")
        if self.counts.shape != (4, nr) or len(self.terrain) != 5:
            raise ValueError("LiveLink: counts must be (4, nr) and terrain the five packed terrain arrays")
        if int(self.send_at.max(initial=-1)) >= n_p:
            raise ValueError("LiveLink.send_at names a packet beyond the draws")

    def kernel_args(self) -> tuple[np.ndarray, ...]:
        """The arrays of :func:`sim.fast_link.link_step` from ``lprm`` to ``work``, in its order."""
        return (self.lprm, self.liprm, self.send_at, self.loss_u, self.lat_s, self.bad, self.cnt, self.held_id,
                self.held_step, self.sent_s, self.last_arrival_s, self.counts, self.fl_arrival, self.fl_first,
                self.fl_sent, self.fl_step, self.ok, *self.terrain, self.work)

    def counts_now(self) -> LinkCounts:
        """The per-link counters (1, nr) so far (Datalink's n_sent, n_delivered, n_lost_*)."""
        nr = self.held_id.shape[0]
        c = self.counts
        sent = np.full((1, nr), int(self.cnt[0]), dtype=np.int64)
        return LinkCounts(sent, c[0:1].copy(), c[1:2].copy(), c[2:3].copy(), c[3:4].copy())


def build_live_link(
    config: DatalinkConfig,
    n_receivers: int,
    n_steps: int,
    dt_s: float,
    fallback_after_s: float,
    straight: bool,
    *,
    loss_rng: np.random.Generator,
    latency_rng: np.random.Generator,
    terrain: tuple[FloatArray, ...] | None,
) -> LiveLink:
    """The compiled link of ``n_steps`` guidance steps of ``dt_s`` (one sender, the leader; ``n_receivers``).

    Draws as :class:`sim.info.datalink.Datalink` does: the Gilbert-Elliott initial states first, then each packet's
    losses (all packets, in sending order), and from the latency generator a pool of one latency per packet and
    link. ``fallback_after_s``: a message older than this puts its follower on the fallback; ``straight``: the
    fallback flies a straight-line leader (hold_offset). ``terrain``: the packed terrain (needed for line of sight).
    """
    nr = n_receivers
    if config.line_of_sight and terrain is None:
        raise ValueError("build_live_link: line_of_sight needs the packed terrain (planner.terrain_kernel)")
    t_s = np.arange(n_steps, dtype=np.float64) * dt_s
    steps = send_steps(config, 1, t_s)[0]
    n_p = int(steps.shape[0])
    send_at = np.full(n_steps, -1, dtype=np.int64)
    send_at[steps] = np.arange(n_p, dtype=np.int64)
    loss, lat = config.loss, config.latency
    bad = np.ascontiguousarray(loss.initial_bad(loss_rng, nr))
    loss_u = np.zeros((n_p, 2, nr))
    lossy = loss.kind != "none" and loss.random
    if lossy:
        if loss.kind == "bernoulli":
            loss_u[:, 0] = loss_rng.random(n_p * nr).reshape(n_p, nr)
        else:
            loss_u[:] = loss_rng.random(n_p * 2 * nr).reshape(n_p, 2, nr)
    lat_s = np.ascontiguousarray(lat.draw(latency_rng, n_p * nr)) if lat.random else np.zeros(0)
    lprm = np.array([
        math.inf if config.range_m is None else float(config.range_m) ** 2, config.los_spacing_m, fallback_after_s,
        loss.p_gb, loss.p_bg, loss.loss_good, loss.loss_bad, loss.p, lat.value_s, _EPS_S,
    ])
    liprm = np.array([config.range_m is not None, config.line_of_sight, _LOSS_KIND[loss.kind] if lossy else 0,
                      lat.random, config.reorder, straight], dtype=np.int64)
    packed = _NO_TERRAIN if terrain is None or not config.line_of_sight else terrain
    return LiveLink(
        lprm=lprm, liprm=liprm, send_at=send_at, loss_u=loss_u, lat_s=lat_s, bad=bad,
        cnt=np.zeros(_N_CNT, dtype=np.int64), held_id=np.zeros(nr, dtype=np.int64),
        held_step=np.zeros(nr, dtype=np.int64), sent_s=np.zeros(nr), last_arrival_s=np.full(nr, -math.inf),
        counts=np.zeros((4, nr), dtype=np.int64), fl_arrival=np.full((n_p, nr), math.inf),
        fl_first=np.full(n_p, math.inf), fl_sent=np.zeros(n_p), fl_step=np.zeros(n_p, dtype=np.int64),
        ok=np.ones(nr, dtype=np.bool_), terrain=tuple(np.ascontiguousarray(a, dtype=np.float64) for a in packed),
        work=np.zeros(max(1, packed[1].shape[0])),
    )


def idle_link_args(n_receivers: int) -> tuple[np.ndarray, ...]:
    """:meth:`LiveLink.kernel_args` of a link that never sends (the compiled loop's argument when no link is live)."""
    cfg = DatalinkConfig()
    return build_live_link(cfg, n_receivers, 0, 1.0, math.inf, False, loss_rng=np.random.default_rng(0),
                           latency_rng=np.random.default_rng(0), terrain=None).kernel_args()


__all__ = ["LiveLink", "build_live_link", "idle_link_args"]
