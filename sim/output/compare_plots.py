"""Figures of a point-mass vs JSBSim comparison: overlays of both runs (point-mass solid, JSBSim dashed on top).

Orientation, names and colours follow :mod:`sim.output.plot_style` (top view north up / east right, UAVs L and
U1..Un with one colour each). Presentation only; the numbers are in ``comparison.json``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from sim.output.plot_style import (
    TIME_LABEL,
    new_figure,
    save_figure,
    style_top_view,
    top_view_xy,
    uav_colour,
    uav_label,
    uav_name,
)

AXES = ("x", "y", "z")
SOLID_ALPHA = 0.6
"""The point-mass (solid) lines are translucent and drawn first, so the dashed JSBSim lines over them stay visible."""


def _model_handles() -> list[Any]:
    return [
        Line2D([], [], color="0.3", ls="-", alpha=SOLID_ALPHA, label="point-mass (solid)"),
        Line2D([], [], color="0.3", ls="--", label="JSBSim (dashed)"),
    ]


def compare_trajectories_figure(pm: Any, six: Any) -> Figure:
    """Top view (north up, east right) of every UAV on both models."""
    fig = new_figure(7.5, 7.5)
    ax = fig.add_subplot()
    for i in range(pm.result.n_uav):
        c = uav_colour(i)
        e, n = top_view_xy(pm.result.x[:, i, 0], pm.result.x[:, i, 2])
        ax.plot(e, n, "-", color=c, lw=1.6, alpha=SOLID_ALPHA, label=uav_label(i), zorder=2)
    for i in range(six.result.n_uav):
        e, n = top_view_xy(six.result.x[:, i, 0], six.result.x[:, i, 2])
        ax.plot(e, n, "--", color=uav_colour(i), lw=1.2, zorder=3)
    style_top_view(ax)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_title("Trajectories, top view: point-mass (solid) vs JSBSim (dashed)")
    handles, _ = ax.get_legend_handles_labels()
    ax.legend(handles=handles + _model_handles(), fontsize=7, ncol=2, loc="best")
    return fig


def compare_errors_figure(pm: Any, six: Any) -> Figure:
    """Every follower's error per axis on both models, over the point-mass run's envelope."""
    nf = pm.result.err_m.shape[1]
    fig = new_figure(9, 8.5)
    axs = fig.subplots(3, 1, sharex=True)
    for k, a in enumerate(AXES):
        for j in range(nf):
            c = uav_colour(j + 1)
            axs[k].plot(pm.result.t_s, pm.result.err_m[:, j, k], "-", color=c, lw=1.2, alpha=SOLID_ALPHA, zorder=2)
            axs[k].plot(six.result.t_s, six.result.err_m[:, j, k], "--", color=c, lw=0.9, zorder=3)
        if nf:
            axs[k].fill_between(
                pm.result.t_s,
                pm.result.bound_lo_m[:, :, k].min(axis=1),
                pm.result.bound_up_m[:, :, k].max(axis=1),
                color="0.88",
                zorder=1,
            )
        axs[k].set_ylabel(f"e_{a} [m]")
        axs[k].grid(alpha=0.3)
        finite = np.abs(pm.result.err_m[:, :, k])
        finite = finite[np.isfinite(finite)]
        lim = (float(finite.max()) if finite.size else 0.0) * 1.5 + 1.0
        axs[k].set_ylim(-lim, lim)
    axs[0].set_title("Follower errors (leader trajectory frame): point-mass (solid) vs JSBSim (dashed)")
    handles: list[Any] = [Line2D([], [], color=uav_colour(j + 1), lw=1.2, label=uav_label(j + 1)) for j in range(nf)]
    handles += _model_handles()
    handles.append(Line2D([], [], color="0.88", lw=6, label="point-mass envelope (-l_down*varpi .. l_up*varpi)"))
    fig.legend(handles=handles, loc="outside lower center", ncol=min(len(handles), 6), fontsize=7)
    axs[-1].set_xlabel(TIME_LABEL)
    return fig


def compare_accels_figure(six: Any) -> Figure | None:
    """Commanded vs achieved specific force of follower U1 on JSBSim (None without 6-DOF telemetry)."""
    ach = six.result.extra.get("accel_achieved_mps2")
    if ach is None:
        return None
    fig = new_figure(9, 8.5)
    axs = fig.subplots(3, 1, sharex=True)
    uav = 1 if six.result.n_uav > 1 else 0
    for k, a in enumerate(AXES):
        axs[k].plot(six.result.t_s, six.result.u_cmd_mps2[:, uav, k], "-", color="tab:blue", lw=1.2,
                    alpha=SOLID_ALPHA, label="commanded", zorder=2)
        axs[k].plot(six.result.t_s, ach[:, uav, k], "--", color="tab:red", lw=1.0, label="achieved (JSBSim)", zorder=3)
        axs[k].set_ylabel(f"a_{a} [m/s^2]")
        axs[k].grid(alpha=0.3)
    axs[0].set_title(f"{uav_name(uav)}: commanded vs achieved specific force (trajectory frame)")
    axs[0].legend(fontsize=7)
    axs[-1].set_xlabel(TIME_LABEL)
    return fig


def comparison_figures(out: Path, pm: Any, six: Any) -> list[str]:
    """Write compare_trajectories.png, compare_errors.png and (with 6-DOF telemetry) compare_accels.png."""
    names = [
        save_figure(compare_trajectories_figure(pm, six), out / "compare_trajectories.png"),
        save_figure(compare_errors_figure(pm, six), out / "compare_errors.png"),
    ]
    acc = compare_accels_figure(six)
    if acc is not None:
        names.append(save_figure(acc, out / "compare_accels.png"))
    return names
