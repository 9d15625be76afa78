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
from sim.info.delivery import LinkCounts
from sim.state import FloatArray

_LOSS_KIND = {"none": 0, "bernoulli": 1, "gilbert-elliott": 2}
#: terrain arrays of a link without line of sight (never read): sim.fast_link's terrain arguments
_NO_TERRAIN: tuple[FloatArray, ...] = (np.zeros(15), np.zeros((0, 5)), np.zeros((0, 4)), np.zeros((0, 5)),
                                       np.zeros((2, 2)))


@dataclass(frozen=True, slots=True)
class LiveLink:
    """One run's leader -> followers link for the compiled loop: its float and int buffers ``lf``/``li``
    (parameters, draws, state, in the segments of sim.fast_link.link_layout; updated in place by the loop) and the
    packed terrain ``terrain`` (planner.terrain_kernel.PackedTerrain.arrays).
    """

    lf: FloatArray
    li: np.ndarray
    terrain: tuple[FloatArray, ...]

    def __post_init__(self) -> None:
        from sim.fast_link import F_END, J_END, link_layout

        if self.li.dtype != np.int64 or self.lf.dtype != np.float64 or self.li.ndim != 1 or self.lf.ndim != 1:
            raise ValueError("LiveLink: lf must be a float64 and li an int64 1-D buffer (sim.fast_link.link_layout)")
        fo, jo = link_layout(*(int(v) for v in self.li[:5]))
        if self.lf.shape[0] != fo[F_END] or self.li.shape[0] != jo[J_END]:
            raise ValueError(f"LiveLink: buffers of {self.lf.shape[0]} / {self.li.shape[0]} values, the layout of "
                             f"their header needs {fo[F_END]} / {jo[J_END]}")
        if len(self.terrain) != 5:
            raise ValueError("LiveLink.terrain: the five packed terrain arrays (planner.terrain_kernel)")

    def kernel_args(self) -> tuple[np.ndarray, ...]:
        """(lf, li, *terrain): the link's arrays of :func:`sim.fast_link.link_step`, in its order."""
        return (self.lf, self.li, *self.terrain)

    def counts_now(self) -> LinkCounts:
        """The per-link counters (1, nr) so far (Datalink's n_sent, n_delivered, n_lost_*)."""
        from sim.fast_link import C_SENT, J_CNT, J_COUNTS, link_layout

        nr = int(self.li[0])
        _, jo = link_layout(*(int(v) for v in self.li[:5]))
        c = self.li[jo[J_COUNTS] : jo[J_COUNTS] + 4 * nr].reshape(4, nr)
        sent = np.full((1, nr), int(self.li[jo[J_CNT] + C_SENT]), dtype=np.int64)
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
    from sim import fast_link as fk  # the kernel's buffer layout (numba: only on the compiled path)
    from sim.info.delivery_kernel import send_steps_one

    nr = n_receivers
    if config.line_of_sight and terrain is None:
        raise ValueError("build_live_link: line_of_sight needs the packed terrain (planner.terrain_kernel)")
    t_s = np.arange(n_steps, dtype=np.float64) * dt_s
    steps = send_steps_one(t_s, float(config.phases_for(1)[0]), config.rate_hz)  # = send_steps (compiled)
    n_p = int(steps.shape[0])
    loss, lat = config.loss, config.latency
    bad = loss.initial_bad(loss_rng, nr)
    lossy = loss.kind != "none" and loss.random
    loss_u = np.zeros((n_p, 2, nr))
    if lossy:
        if loss.kind == "bernoulli":
            loss_u[:, 0] = loss_rng.random(n_p * nr).reshape(n_p, nr)
        else:
            loss_u[:] = loss_rng.random(n_p * 2 * nr).reshape(n_p, 2, nr)
    lat_s = lat.draw(latency_rng, n_p * nr) if lat.random else np.zeros(0)
    packed = _NO_TERRAIN if terrain is None or not config.line_of_sight else terrain
    n_work = max(1, packed[1].shape[0])
    fo, jo = fk.link_layout(nr, n_p, n_steps, lat_s.shape[0], n_work)
    lf = np.zeros(fo[fk.F_END])
    lf[: fk.N_LPRM] = (
        math.inf if config.range_m is None else float(config.range_m) ** 2, config.los_spacing_m, fallback_after_s,
        loss.p_gb, loss.p_bg, loss.loss_good, loss.loss_bad, loss.p, lat.value_s, _EPS_S, *fk.LOS_CACHE_EMPTY,
    )
    lf[fo[fk.F_SENT] : fo[fk.F_LAST]] = 0.0  # the briefing, sent at t = 0
    lf[fo[fk.F_LAST] : fo[fk.F_FIRST]] = -math.inf
    lf[fo[fk.F_FIRST] : fo[fk.F_FSENT]] = math.inf
    lf[fo[fk.F_ARR] : fo[fk.F_LAT]] = math.inf
    lf[fo[fk.F_LAT] : fo[fk.F_LOSS]] = lat_s
    lf[fo[fk.F_LOSS] : fo[fk.F_WORK]] = loss_u.ravel()
    li = np.zeros(jo[fk.J_END], dtype=np.int64)
    li[: fk.N_HEAD] = nr, n_p, n_steps, lat_s.shape[0], n_work
    li[jo[fk.J_PRM] : jo[fk.J_CNT]] = (config.range_m is not None, config.line_of_sight,
                                       _LOSS_KIND[loss.kind] if lossy else fk.LOSS_NONE, lat.random, config.reorder,
                                       straight)
    send_at = li[jo[fk.J_SEND] : jo[fk.J_BAD]]
    send_at[:] = -1
    send_at[steps] = np.arange(n_p, dtype=np.int64)
    li[jo[fk.J_BAD] : jo[fk.J_OK]] = bad
    return LiveLink(lf, li, tuple(np.ascontiguousarray(a, dtype=np.float64) for a in packed))


@dataclass(frozen=True, slots=True)
class LinkCheck:
    """A range / line-of-sight link flown on its delivery plan, checked in the compiled loop (sim.fast_link.link_cut).

    Planned as if nothing were cut, such a link draws what the stepped link draws and delivers what it delivers
    until a packet would be cut; the loop checks every packet (``sends`` (T,): the steps the leader sends at) on the
    true states and stops at the first that would be, and the run is flown again on the stepped link
    (:class:`LiveLink`). ``vlf``: the float parameters and the line-of-sight cache (sim.fast_link.L_*), then scratch;
    ``vint``: the header (sim.fast_link.V_*: on, range, line of sight, the step it would cut, -1: none), one flag per
    receiver; ``terrain``: the packed terrain.
    """

    vlf: FloatArray
    vint: np.ndarray
    sends: np.ndarray
    terrain: tuple[FloatArray, ...]

    def __post_init__(self) -> None:
        from sim.fast_link import N_LPRM, N_VHEAD

        if self.vlf.dtype != np.float64 or self.vlf.ndim != 1 or self.vlf.shape[0] < N_LPRM + 1:
            raise ValueError("LinkCheck.vlf: float64, the link's parameters and scratch (sim.fast_link.N_LPRM + n)")
        if self.vint.dtype != np.int64 or self.vint.ndim != 1 or self.vint.shape[0] < N_VHEAD:
            raise ValueError("LinkCheck.vint: int64, the header sim.fast_link.N_VHEAD then one flag per receiver")
        if self.sends.dtype != np.bool_ or self.sends.ndim != 1 or len(self.terrain) != 5:
            raise ValueError("LinkCheck: sends (T,) bool and the five packed terrain arrays")

    @property
    def cut_step(self) -> int | None:
        """The first step the loop found a packet would be cut at (None: none so far)."""
        from sim.fast_link import V_CUT

        k = int(self.vint[V_CUT])
        return None if k < 0 else k

    def kernel_args(self) -> tuple[np.ndarray, ...]:
        """(vlf, vint, sends): the check's arrays of sim.fast_loop.point_mass_link_chunk, in its order."""
        return (self.vlf, self.vint, self.sends)


def build_link_check(
    config: DatalinkConfig, n_receivers: int, n_steps: int, dt_s: float, terrain: tuple[FloatArray, ...],
) -> LinkCheck:
    """The check of a range / line-of-sight ``config`` flown on its plan: its sending steps, range, terrain."""
    from sim import fast_link as fk
    from sim.info.delivery_kernel import send_steps_one

    t_s = np.arange(n_steps, dtype=np.float64) * dt_s
    steps = send_steps_one(t_s, float(config.phases_for(1)[0]), config.rate_hz)
    sends = np.zeros(n_steps, dtype=np.bool_)
    sends[steps] = True
    vlf = np.zeros(fk.N_LPRM + max(1, terrain[1].shape[0]))
    vlf[fk.L_RANGE2] = math.inf if config.range_m is None else float(config.range_m) ** 2
    vlf[fk.L_SPACING] = config.los_spacing_m
    vlf[fk.L_CX0 : fk.L_CUB + 1] = fk.LOS_CACHE_EMPTY
    vint = np.zeros(fk.N_VHEAD + n_receivers, dtype=np.int64)
    vint[: fk.N_VHEAD] = 1, config.range_m is not None, config.line_of_sight, -1
    return LinkCheck(vlf, vint, sends, tuple(np.ascontiguousarray(a, dtype=np.float64) for a in terrain))


def idle_link_check(n_receivers: int) -> tuple[np.ndarray, ...]:
    """:meth:`LinkCheck.kernel_args` of no check (the loop's argument when the link is not a checked plan)."""
    from sim import fast_link as fk

    vint = np.zeros(fk.N_VHEAD + n_receivers, dtype=np.int64)
    vint[fk.V_CUT] = -1
    return (np.zeros(fk.N_LPRM + 1), vint, np.zeros(0, dtype=np.bool_))


def idle_link_args(n_receivers: int) -> tuple[np.ndarray, ...]:
    """:meth:`LiveLink.kernel_args` of a link that never sends (the compiled loop's argument when no link is live)."""
    cfg = DatalinkConfig()
    return build_live_link(cfg, n_receivers, 0, 1.0, math.inf, False, loss_rng=np.random.default_rng(0),
                           latency_rng=np.random.default_rng(0), terrain=None).kernel_args()


__all__ = ["LinkCheck", "LiveLink", "build_link_check", "build_live_link", "idle_link_args", "idle_link_check"]
