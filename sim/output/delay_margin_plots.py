"""The delay-margin figure: success rate and max envelope violation against latency and loss, PPFC and DSFC.

Reads the ``cases.parquet`` dataset of delay-margin campaigns (``campaigns/delay_margin*.toml``: a grid over
``controller.type``, ``datalink.extrapolation``, ``datalink.loss``, ``datalink.loss_p`` and
``datalink.latency_ms``) and draws, per campaign, the two metrics against latency (lines: controller x
extrapolation, over every loss setting) and against the loss rate (lines: controller x loss model x
extrapolation, over every latency).

    python -m sim.output.delay_margin_plots /tmp/dm /tmp/dmm --out docs/figures/delay_margin.png
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from sim.output.plot_style import CONTROLLER_COLOURS, new_figure, save_figure

_LS = {"hold": "--", "dead_reckoning": "-", "bernoulli": "-", "gilbert-elliott": ":"}
_LABEL = {
    "hold": "hold", "dead_reckoning": "dead reckoning", "bernoulli": "Bernoulli", "gilbert-elliott": "bursty (G-E)"
}


def read_cases(campaign_dir: Path) -> tuple[str, list[dict[str, Any]]]:
    """The campaign's name and its case rows (one per case, the latest attempt)."""
    import json

    import pyarrow.parquet as pq

    root = Path(campaign_dir)
    name = json.loads((root / "campaign.json").read_text()).get("campaign", {}).get("name", root.name)
    rows = pq.read_table(root / "cases.parquet").to_pylist()
    latest = {r["hash"]: r for r in rows}
    return str(name), list(latest.values())


def _series(
    rows: Sequence[dict[str, Any]], x_key: str, sel: dict[str, Any]
) -> tuple[list[float], list[float], list[float]]:
    """(x levels, success rate, median max envelope violation) of the rows matching ``sel``."""
    xs = sorted({float(r[x_key]) for r in rows})
    rate, viol = [], []
    for x in xs:
        cell = [r for r in rows if float(r[x_key]) == x and all(r[k] == v for k, v in sel.items())]
        rate.append(float(np.mean([bool(r["requirements_met"]) for r in cell])) if cell else float("nan"))
        viol.append(float(np.median([r["max_bound_violation_m"] for r in cell])) if cell else float("nan"))
    return xs, rate, viol


def delay_margin_figure(campaigns: Sequence[tuple[str, Sequence[dict[str, Any]]]]) -> Any:
    """2 rows (success rate, median max envelope violation) x 2 columns (vs latency, vs loss) per campaign."""
    nc = len(campaigns)
    fig = new_figure(5.2 * 2 * nc, 7.5)
    axs = fig.subplots(2, 2 * nc, squeeze=False)
    for c, (name, rows) in enumerate(campaigns):
        a_lat, a_loss = 2 * c, 2 * c + 1
        for ctrl in ("ppfc", "dsfc"):
            colour = CONTROLLER_COLOURS.get(ctrl)
            for ex in ("hold", "dead_reckoning"):
                sel = {"controller.type": ctrl, "datalink.extrapolation": ex}
                x, rate, viol = _series(rows, "datalink.latency_ms", sel)
                lab = f"{ctrl.upper()}, {_LABEL[ex]}"
                axs[0][a_lat].plot(x, rate, _LS[ex], marker="o", ms=3, color=colour, label=lab)
                axs[1][a_lat].plot(x, viol, _LS[ex], marker="o", ms=3, color=colour, label=lab)
            for kind in ("bernoulli", "gilbert-elliott"):
                for ex, mk in (("hold", "x"), ("dead_reckoning", "o")):
                    sel = {"controller.type": ctrl, "datalink.loss": kind, "datalink.extrapolation": ex}
                    x, rate, viol = _series(rows, "datalink.loss_p", sel)
                    x = [100 * v for v in x]
                    lab = f"{ctrl.upper()}, {_LABEL[kind]}, {_LABEL[ex]}"
                    axs[0][a_loss].plot(x, rate, _LS[kind], marker=mk, ms=4, color=colour, label=lab)
                    axs[1][a_loss].plot(x, viol, _LS[kind], marker=mk, ms=4, color=colour, label=lab)
        axs[0][a_lat].set_title(f"{name}: vs latency\n(each point: every loss setting)", fontsize=9)
        axs[0][a_loss].set_title(f"{name}: vs loss\n(each point: every latency)", fontsize=9)
        for r in range(2):
            axs[r][a_lat].set_xlabel("latency [ms]")
            axs[r][a_loss].set_xlabel("loss rate [%] (stationary)")
            for a in (a_lat, a_loss):
                axs[r][a].grid(alpha=0.3)
                axs[r][a].legend(fontsize=7)
        for a in (a_lat, a_loss):
            axs[0][a].set_ylim(-0.05, 1.05)
            axs[0][a].set_ylabel("requirements met (fraction)")
            axs[1][a].set_ylabel("max envelope violation [m] (median)")
            axs[1][a].set_ylim(bottom=0.0)
    fig.suptitle("Delay margin: PPFC and DSFC over a datalink (point-mass)")
    return fig


def main(argv: list[str] | None = None) -> None:
    """Draw the figure from one or more campaign directories."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dirs", nargs="+", type=Path, help="delay-margin campaign output directories")
    ap.add_argument("--out", type=Path, required=True, help="figure file (.png)")
    args = ap.parse_args(argv)
    fig = delay_margin_figure([read_cases(d) for d in args.dirs])
    print(save_figure(fig, args.out))


if __name__ == "__main__":
    main()
