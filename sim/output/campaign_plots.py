"""Campaign figures: success rate per factor level (95 % Wilson intervals) and metric distributions per level."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from sim.output.plot_style import new_figure, save_figure


@dataclass(frozen=True, slots=True)
class LevelRate:
    """The success rate of one factor level with its 95 % interval (fractions in [0, 1])."""

    label: str
    n: int
    rate: float
    lo: float
    hi: float


class _Level(Protocol):
    @property
    def label(self) -> str: ...
    @property
    def rows(self) -> tuple[int, ...]: ...


class _Factor(Protocol):
    @property
    def factor(self) -> str: ...
    @property
    def levels(self) -> Sequence[_Level]: ...


def success_rate_figure(path: Path, rates: Sequence[tuple[str, Sequence[LevelRate]]]) -> str:
    """One panel per factor: the fraction of cases that met their requirements per level, with its 95 % CI."""
    n = len(rates)
    fig = new_figure(max(4.0, 3.6 * n), 3.4)
    axes = fig.subplots(1, n, squeeze=False)[0]
    for ax, (factor, levels) in zip(axes, rates, strict=True):
        x = np.arange(len(levels))
        r = np.array([lv.rate for lv in levels]) * 100
        # clipped at 0: at a rate of 0 or 100 % the interval's own bound can sit a rounding error inside it
        err = np.maximum([r - np.array([lv.lo for lv in levels]) * 100, np.array([lv.hi for lv in levels]) * 100 - r],
                         0.0)
        ax.bar(x, r, color="tab:blue", alpha=0.75)
        ax.errorbar(x, r, yerr=err, fmt="none", ecolor="black", capsize=4)
        ax.set_xticks(x, [f"{lv.label}\n(n={lv.n})" for lv in levels], fontsize=8)
        ax.set_ylim(0, 105)
        ax.set_xlabel(factor)
        ax.set_ylabel("requirements met [%]")
        ax.grid(axis="y", alpha=0.3)
    fig.suptitle("Success rate per factor level (95 % Wilson interval)")
    return save_figure(fig, path)


def distribution_figure(
    path: Path, rows: Sequence[Mapping[str, Any]], factors: Sequence[_Factor], metrics: Sequence[tuple[str, str]]
) -> str:
    """Box plots of each metric (rows of panels) per level of each factor (columns)."""
    fig = new_figure(max(4.0, 3.6 * len(factors)), 2.6 * len(metrics))
    axes = fig.subplots(len(metrics), len(factors), squeeze=False)
    for j, fl in enumerate(factors):
        for i, (key, label) in enumerate(metrics):
            ax = axes[i][j]
            data, names = [], []
            for lev in fl.levels:
                vals = [rows[k].get(key) for k in lev.rows]
                x = np.asarray([v for v in vals if isinstance(v, int | float) and not isinstance(v, bool)
                                and math.isfinite(v)], dtype=float)
                data.append(x if x.size else np.array([np.nan]))
                names.append(lev.label)
            ax.boxplot(data, tick_labels=names, showfliers=True)
            ax.tick_params(axis="x", labelsize=7)
            ax.set_ylabel(label, fontsize=8)
            if i == len(metrics) - 1:
                ax.set_xlabel(fl.factor)
            ax.grid(axis="y", alpha=0.3)
    fig.suptitle("Distributions per factor level")
    return save_figure(fig, path)
