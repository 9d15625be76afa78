"""The delivery plan built by compiled loops: :func:`sim.info.delivery.plan_delivery`'s plan, the same arrays.

The numpy build stays the reference; this one does its per-packet and per-step work (send schedule,
Gilbert-Elliott chains, in-order arrivals, held packets) in numba loops instead of dozens of small array
operations, so a run's information layer costs ~0.1 ms instead of 1-2.5 ms. The random numbers are drawn
from the same generators, in the same calls and order, so every array equals the numpy build's (tested).
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
from numba import njit

from sim.info.datalink import _EPS_S, DatalinkConfig
from sim.info.delivery import DeliveryPlan, plan_applies
from sim.state import FloatArray

IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]


@njit(cache=True)
def send_steps_one(t_s: FloatArray, phase_s: float, rate_hz: float) -> IntArray:  # pragma: no cover
    """One sender's broadcast steps (:func:`sim.info.delivery.send_steps`, the same float operations)."""
    n = t_s.shape[0]
    out = np.empty(n, dtype=np.int64)
    m = 0
    k = 0
    while k < n and t_s[k] + _EPS_S < phase_s:  # searchsorted(t_s + eps, phase, "left")
        k += 1
    while k < n:
        out[m] = k
        m += 1
        nxt = phase_s + (np.floor((t_s[k] - phase_s) * rate_hz + 1e-6) + 1.0) / rate_hz
        i = k + 1  # max(searchsorted(t_s + eps, nxt, "left"), k + 1): the grid is increasing
        while i < n and t_s[i] + _EPS_S < nxt:
            i += 1
        k = i
    return out[:m].copy()


@njit(cache=True)
def gilbert_elliott_lost(
    u: FloatArray, sender: IntArray, bad0: BoolArray, p_gb: float, p_bg: float, loss_good: float, loss_bad: float
) -> BoolArray:  # pragma: no cover
    """Losses (P, nr) of packets in sending order from uniforms ``u`` (P, 2, nr): each link's chain stepped per packet.

    As :meth:`sim.info.datalink.LossModel.draw`: bad' = (u0 >= p_bg) if bad else (u0 < p_gb), lost = u1 < the
    loss probability of the new state; ``bad0`` (ns, nr) the initial states.
    """
    n_p, nr = u.shape[0], u.shape[2]
    bad = bad0.copy()
    lost = np.empty((n_p, nr), dtype=np.bool_)
    for p in range(n_p):
        s = sender[p]
        for r in range(nr):
            b = (u[p, 0, r] >= p_bg) if bad[s, r] else (u[p, 0, r] < p_gb)
            bad[s, r] = b
            lost[p, r] = u[p, 1, r] < (loss_bad if b else loss_good)
    return lost


@njit(cache=True)
def _first_at_or_after(thr: FloatArray, a: float, k0: int) -> int:  # pragma: no cover
    """searchsorted(thr, a, "left"): the first index with thr[i] >= a (len(thr) if none), searched from k0.

    Arrivals fall a few steps after their send step ``k0``: a short forward scan, then bisection.
    """
    n = thr.shape[0]
    lo = k0
    if lo > 0 and thr[lo - 1] >= a:  # before the hint (not for latencies >= 0): bisect from the start
        lo = 0
    stop = min(lo + 16, n)
    while lo < stop and thr[lo] < a:
        lo += 1
    if lo < stop:
        return lo
    hi = n
    while lo < hi:
        mid = (lo + hi) >> 1
        if thr[mid] < a:
            lo = mid + 1
        else:
            hi = mid
    return lo


@njit(cache=True)
def delivery_steps(
    t_s: FloatArray, pstep: IntArray, sender: IntArray, ns: int, lost: BoolArray, drawn_lat_s: FloatArray,
    random_latency: bool, latency_s: float, reorder: bool,
) -> IntArray:  # pragma: no cover
    """Delivery step (P, nr) of every packet on every link (n_steps: lost, or still in flight at the end).

    ``drawn_lat_s`` (D * nr,): the latencies drawn, nr per packet that some receiver gets (in sending order);
    without ``random_latency`` every packet takes ``latency_s``. In order (not ``reorder``) a packet never
    arrives before the one sent before it on the same link.
    """
    n_steps = t_s.shape[0]
    n_p, nr = lost.shape
    thr = t_s + _EPS_S
    last = np.full((ns, nr), -math.inf)
    out = np.empty((n_p, nr), dtype=np.int64)
    j = 0
    for p in range(n_p):
        t, s = t_s[pstep[p]], sender[p]
        row = j
        if random_latency:
            for r in range(nr):
                if not lost[p, r]:  # a packet lost on every link draws no latency
                    j += 1
                    break
        for r in range(nr):
            if lost[p, r]:
                out[p, r] = n_steps
                continue
            if random_latency:
                a = t + drawn_lat_s[row * nr + r]
                if not reorder:
                    a = max(last[s, r], a)
                    last[s, r] = a
            else:
                a = t + latency_s
            out[p, r] = _first_at_or_after(thr, a, pstep[p])
    return out


@njit(cache=True)
def held_packets(
    dstep: IntArray, sender: IntArray, pstep: IntArray, ns: int, n_steps: int
) -> tuple[IntArray, IntArray, BoolArray, BoolArray]:  # pragma: no cover
    """(held_step, held_id, received (n_steps, ns, nr), same_held (n_steps, ns)) from the delivery steps.

    The newest packet (by sending order) delivered by each step, as :func:`sim.info.delivery._held` counts it:
    receiver r holds packet i or a newer one once any of packets i, i + 1, ... has arrived.
    """
    n_p, nr = dstep.shape
    held_id = np.zeros((n_steps, ns, nr), dtype=np.int64)
    held_step = np.zeros((n_steps, ns, nr), dtype=np.int64)
    received = np.zeros((n_steps, ns, nr), dtype=np.bool_)
    same = np.ones((n_steps, ns), dtype=np.bool_)
    lookup = np.zeros(n_p + 1, dtype=np.int64)
    first = np.empty(nr, dtype=np.int64)
    for s in range(ns):
        m = 0
        for p in range(n_p):
            if sender[p] == s:
                m += 1
                lookup[m] = pstep[p]
        if m == 0:
            continue
        cnt = np.zeros((n_steps + 1, nr), dtype=np.int64)
        first[:] = n_steps
        for p in range(n_p - 1, -1, -1):  # E[i]: the earliest arrival among packets i, i + 1, ... of sender s
            if sender[p] != s:
                continue
            for r in range(nr):
                d = dstep[p, r]
                if d < first[r]:
                    first[r] = d
                cnt[first[r], r] += 1
                if d < n_steps:
                    received[d, s, r] = True
        h = np.zeros(nr, dtype=np.int64)
        for k in range(n_steps):
            for r in range(nr):
                h[r] += cnt[k, r]
                held_id[k, s, r] = h[r]
                held_step[k, s, r] = lookup[h[r]]
                if h[r] != h[0]:
                    same[k, s] = False
    return held_step, held_id, received, same


def plan_delivery_compiled(
    config: DatalinkConfig,
    n_senders: int,
    n_receivers: int,
    n_steps: int,
    dt_s: float,
    *,
    loss_rng: np.random.Generator,
    latency_rng: np.random.Generator,
) -> DeliveryPlan:
    """:func:`sim.info.delivery.plan_delivery` with its loops compiled: the same plan, the same draws."""
    if not plan_applies(config):
        raise ValueError("plan_delivery: a link with range_m or line_of_sight depends on the positions; use Datalink")
    ns, nr = n_senders, n_receivers
    t_s = np.arange(n_steps, dtype=np.float64) * dt_s
    loss, lat = config.loss, config.latency
    bad0 = loss.initial_bad(loss_rng, ns * nr).reshape(ns, nr)
    steps = [send_steps_one(t_s, float(ph), float(config.rate_hz)) for ph in config.phases_for(ns).tolist()]
    if ns == 1:
        sender, pstep = np.zeros(steps[0].shape[0], dtype=np.int64), steps[0]
    else:
        sender = np.concatenate([np.full(len(st), s, dtype=np.int64) for s, st in enumerate(steps)])
        pstep = np.concatenate(steps)
        order = np.lexsort((sender, pstep))  # sending order: by step, then sender
        sender, pstep = sender[order], pstep[order]
    n_p = int(pstep.shape[0])
    if loss.kind != "none" and loss.random:
        if loss.kind == "bernoulli":
            lost = loss_rng.random(n_p * nr).reshape(n_p, nr) < loss.p
        else:
            u = loss_rng.random(n_p * 2 * nr).reshape(n_p, 2, nr)
            lost = gilbert_elliott_lost(u, sender, bad0, loss.p_gb, loss.p_bg, loss.loss_good, loss.loss_bad)
    else:
        lost = np.zeros((n_p, nr), dtype=bool)
    if lat.random:
        n_drawn = int((~lost).any(axis=1).sum()) if nr else 0
        drawn = lat.draw(latency_rng, n_drawn * nr)
    else:
        drawn = np.zeros(0)
    dstep = delivery_steps(t_s, pstep, sender, ns, lost, drawn, lat.random, float(lat.value_s), config.reorder)
    held_step, held_id, received, same = held_packets(dstep, sender, pstep, ns, n_steps)
    return DeliveryPlan(held_step, held_id, received, same, sender, pstep, lost, dstep)


__all__ = ["delivery_steps", "gilbert_elliott_lost", "held_packets", "plan_delivery_compiled", "send_steps_one"]
