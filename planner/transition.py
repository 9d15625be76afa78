"""Formation-transition rule on leg sequences (reconstruction R42, paper Fig. 9) and the timed commands.

The search labels each leg with the formation whose footprint is safe on it (1 preferred, else 2). Flying it:

(i)   a single F1 leg between two F2 legs is flown in F2 (no switch back and forth within one leg);
(ii)  before an F2 leg, F2 is commanded at the START of the preceding F1 leg (point A), so the followers have
      one leg (T_s = l / V) to form F2; that transition leg is F1-safe, which covers the transient (6.1);
(iii) F1 is commanded again at the END of the last F2 leg of a run (point C); the next leg is F1-safe.

If the first leg is F2, F2 is commanded at t = 0. The goal leg is always F1 (the search guarantees it).
"""

from __future__ import annotations

from collections.abc import Sequence


def fill_single_f1(raw: Sequence[int]) -> list[int]:
    """Rule (i): every single F1 leg with F2 legs on both sides becomes F2."""
    out = [int(f) for f in raw]
    for f in out:
        if f not in (1, 2):
            raise ValueError(f"leg formation {f!r} must be 1 or 2")
    src = list(out)
    for k in range(1, len(src) - 1):
        if src[k] == 1 and src[k - 1] == 2 and src[k + 1] == 2:
            out[k] = 2
    return out


def commanded_formations(raw: Sequence[int]) -> list[int]:
    """Formation commanded during each leg after rules (i)-(iii): 2 on F2 legs and on the leg before them."""
    r = fill_single_f1(raw)
    n = len(r)
    return [2 if (r[k] == 2 or (k + 1 < n and r[k + 1] == 2)) else 1 for k in range(n)]


def formation_commands(raw: Sequence[int], leg_start_times_s: Sequence[float]) -> list[tuple[float, int]]:
    """Timed commands [(t_s, formation)] for legs with the given start times (formation 1 in force at t = 0).

    A command is issued at the start of each leg whose commanded formation differs from the previous one's;
    F1 after an F2 run therefore falls at the end of the last F2 leg (rule iii).
    """
    cmd = commanded_formations(raw)
    if len(leg_start_times_s) != len(cmd):
        raise ValueError(f"{len(leg_start_times_s)} leg start times for {len(cmd)} legs")
    out: list[tuple[float, int]] = []
    current = 1
    for t, f in zip(leg_start_times_s, cmd, strict=True):
        if f != current:
            out.append((float(t), f))
            current = f
    return out
