"""Figures of a run in the paper's style (Figs. 11-24); presentation only, never used by the models.

Each figure has a builder returning a :class:`matplotlib.figure.Figure` (``*_figure``, what the tests inspect)
and a ``plot_*`` function writing it to a PNG. Orientation, names and colours follow
:mod:`sim.output.plot_style`: top views north up / east right, UAVs L and U1..Un, formations F1, F2.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from sim.output.plot_style import (
    TERRAIN_CMAP,
    TIME_LABEL,
    controller_colour,
    draw_terrain_top,
    new_figure,
    record,
    save_figure,
    style_3d_view,
    style_top_view,
    top_view_window,
    top_view_xy,
    uav_colour,
    uav_label,
    uav_name,
    up_limits,
)
from sim.state import PSI, THETA, V

AXES = ("x", "y", "z")
UPPER_BOUND_LABEL = "upper bound l_up*varpi"
LOWER_BOUND_LABEL = "lower bound -l_down*varpi"


def _run_title(run: Any) -> str:
    return f"{str(record(run.summary, 'controller')).upper()} on {record(run.summary, 'model')}"


def trajectories_3d_figure(run: Any, *, terrain: Any = None, plan_xyz: Any = None) -> Figure:
    """3-D trajectories of every UAV over the terrain (paper Fig. 11): east, north, up; nothing clipped."""
    res = run.result
    terrain = terrain if terrain is not None else run.scenario.terrain_map()
    x = res.x
    pad = 150.0
    x_lim, z_lim = top_view_window(
        (float(np.nanmin(x[..., 0])) - pad, float(np.nanmax(x[..., 0])) + pad),
        (float(np.nanmin(x[..., 2])) - pad, float(np.nanmax(x[..., 2])) + pad),
        min_ratio=0.5,
    )
    gx = np.linspace(*x_lim, 100)
    gz = np.linspace(*z_lim, 100)
    X, Z = np.meshgrid(gx, gz, indexing="ij")
    H = terrain.height_m(X, Z)
    fig = new_figure(8.5, 7.0)
    ax: Any = fig.add_subplot(projection="3d")
    ax.computed_zorder = False  # draw the tracks over the surface (mplot3d's depth sort hides them otherwise)
    hor, ver = top_view_xy(X, Z)
    ax.plot_surface(hor, ver, H, cmap=TERRAIN_CMAP, alpha=0.45, linewidth=0, antialiased=False, zorder=1)
    for i in range(res.n_uav):
        e, n = top_view_xy(x[:, i, 0], x[:, i, 2])
        ax.plot(e, n, x[:, i, 1], color=uav_colour(i), lw=1.8 if i == 0 else 1.3, label=uav_label(i), zorder=10)
    k_marks = np.linspace(0, len(res.t_s) - 1, 5).astype(int)
    for k in k_marks:
        e, n = top_view_xy(x[k, :, 0], x[k, :, 2])
        ax.scatter(e, n, x[k, :, 1], color="k", s=6, zorder=11)
    heights = [H, x[..., 1]]
    if plan_xyz is not None:
        p = np.asarray(plan_xyz)
        e, n = top_view_xy(p[:, 0], p[:, 2])
        ax.plot(e, n, p[:, 1], color="red", ls="--", lw=1.2, label="plan", zorder=12)
        heights.append(p[:, 1])
    style_3d_view(ax, x_north_m=x_lim, z_east_m=z_lim, y_up_m=up_limits(*heights))
    ax.set_title(f"{run.scenario.name}: {_run_title(run)}")
    ax.legend(loc="upper left", fontsize=7, title="UAV", title_fontsize=7)
    return fig


def plot_trajectories_3d(path: Path, run: Any, *, terrain: Any = None, plan_xyz: Any = None) -> str:
    """Write :func:`trajectories_3d_figure` to ``path``; returns the file name."""
    return save_figure(trajectories_3d_figure(run, terrain=terrain, plan_xyz=plan_xyz), path)


def _event_index(t_s: float, t: np.ndarray) -> int:
    if len(t) < 2:
        return 0
    return min(int(round(t_s / max(float(t[1] - t[0]), 1e-9))), len(t) - 1)


def trajectories_top_figure(run: Any, *, terrain: Any = None) -> Figure:
    """Top view (north up, east right) of every UAV over the terrain contours, with the formation commands."""
    res = run.result
    terrain = terrain if terrain is not None else run.scenario.terrain_map()
    x = res.x
    pad = 120.0
    x_lim, z_lim = top_view_window(
        (float(np.nanmin(x[..., 0])) - pad, float(np.nanmax(x[..., 0])) + pad),
        (float(np.nanmin(x[..., 2])) - pad, float(np.nanmax(x[..., 2])) + pad),
    )
    X, Z = np.meshgrid(np.linspace(*x_lim, 240), np.linspace(*z_lim, 240), indexing="ij")
    fig = new_figure(7.5, 7.0, constrained=False)
    ax = fig.add_subplot()
    flat = draw_terrain_top(ax, X, Z, terrain.height_m(X, Z), alpha=0.8)
    for i in range(res.n_uav):
        e, n = top_view_xy(x[:, i, 0], x[:, i, 2])
        ax.plot(e, n, color=uav_colour(i), lw=1.8 if i == 0 else 1.2, label=uav_label(i), zorder=3 if i == 0 else 2)
    first = res.formation_names[0] if res.formation_names else None
    for ev in res.events:
        t_ev, name = float(record(ev, "t_s")), str(record(ev, "formation"))
        k = _event_index(t_ev, res.t_s)
        e, n = top_view_xy(x[k, 0, 0], x[k, 0, 2])
        ax.plot(e, n, "^", color="k" if name == first else "r", ms=9, mec="white", zorder=5)
        ax.annotate(f"{name} @ {t_ev:.0f} s", (e, n), fontsize=8, xytext=(6, 6), textcoords="offset points", zorder=6)
    h_lim, v_lim = top_view_xy(x_lim, z_lim)
    ax.set_xlim(*h_lim)
    ax.set_ylim(*v_lim)
    style_top_view(ax)
    ax.set_title(f"{run.scenario.name}: top view ({_run_title(run)})")
    handles, _ = ax.get_legend_handles_labels()
    handles += [Line2D([], [], color="k", marker="^", ls="", label="formation command (F1, F2, ...)")]
    if flat is not None:
        handles.append(flat)
    ax.legend(handles=handles, fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.09), ncol=4)  # off the map
    return fig


def plot_trajectories_top(path: Path, run: Any, *, terrain: Any = None) -> str:
    """Write :func:`trajectories_top_figure` to ``path``; returns the file name."""
    return save_figure(trajectories_top_figure(run, terrain=terrain), path)


def _has_values(a: np.ndarray) -> bool:
    return bool(np.isfinite(a).any())


def errors_figure(run: Any) -> Figure:
    """Each follower's error per axis with its prescribed envelope (paper Figs. 12-14, 21-22), one row per UAV."""
    res = run.result
    nf = res.err_m.shape[1]
    age = res.extra.get("leader_msg_age_s")  # only with a [datalink] or [navigation]: a fourth column
    link = getattr(run.scenario, "datalink", None)
    timeout_s = None if link is None else link.timeout_ms / 1000.0
    fig = new_figure(11 if age is None else 14, 1.8 * max(nf, 1) + 1.4)
    axs = fig.subplots(max(nf, 1), 3 if age is None else 4, sharex=True, squeeze=False)
    t = res.t_s
    for f in range(nf):
        for a in range(3):
            ax = axs[f][a]
            ax.plot(t, res.err_m[:, f, a], color=uav_colour(f + 1), lw=1.3, label=uav_label(f + 1) if a == 0 else None)
            if _has_values(res.bound_up_m[:, f, a]):
                ax.plot(t, res.bound_up_m[:, f, a], "k--", lw=0.8)
            if _has_values(res.bound_lo_m[:, f, a]):
                ax.plot(t, res.bound_lo_m[:, f, a], "k:", lw=0.8)
            ax.axhline(0.0, color="0.6", lw=0.5)
            ax.grid(alpha=0.3)
            if f == 0:
                ax.set_title(f"e_{AXES[a]} (leader trajectory frame)")
            if a == 0:
                ax.set_ylabel(f"{uav_name(f + 1)}: e [m]")
            finite = np.abs(res.err_m[:, f, a])
            finite = finite[np.isfinite(finite)]
            span = max(1.0, float(finite.max()) * 1.3) if finite.size else 1.0
            ax.set_ylim(-span, span)
    if age is not None:
        for f in range(nf):
            _message_age_panel(axs[f][3], t, age[:, f + 1], timeout_s, uav_colour(f + 1), first=f == 0)
    for a in range(len(axs[-1])):
        axs[-1][a].set_xlabel(TIME_LABEL)
    handles = [Line2D([], [], color=uav_colour(f + 1), lw=1.3, label=uav_label(f + 1)) for f in range(nf)]
    handles += [
        Line2D([], [], color="k", ls="--", lw=0.8, label=UPPER_BOUND_LABEL),
        Line2D([], [], color="k", ls=":", lw=0.8, label=LOWER_BOUND_LABEL),
    ]
    if age is not None and timeout_s is not None:
        from matplotlib.patches import Patch

        extra: list[Any] = [
            Patch(color="tab:red", alpha=0.2, label="outage: message older than the timeout (fallback)"),
            Line2D([], [], color="tab:red", ls="-.", lw=0.8, label="timeout"),
        ]
        handles = [*handles, *extra]
    fig.legend(handles=handles, loc="outside lower center", ncol=min(len(handles), 8), fontsize=7)
    fig.suptitle(f"Formation errors and envelopes ({_run_title(run)})")
    return fig


def _message_age_panel(ax: Any, t: np.ndarray, age_s: np.ndarray, timeout_s: float | None, colour: Any,
                       *, first: bool) -> None:
    """Age of the leader information a follower used, its timeout and its outages (shaded), on one axis."""
    ax.plot(t, age_s, color=colour, lw=1.0)
    if timeout_s is not None:
        ax.axhline(timeout_s, color="tab:red", ls="-.", lw=0.8)
        out = np.concatenate(([False], age_s > timeout_s + 1e-9, [False])).astype(np.int8)
        d = np.diff(out)
        last = t.size - 1
        spans = [(float(t[k0]), float(t[min(int(k1), last)]))
                 for k0, k1 in zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1), strict=True)]
        for a, b in spans:
            ax.axvspan(a, b, color="tab:red", alpha=0.2, lw=0)
        for row in ax.figure.axes:  # the same spans on the error panels of this follower's row
            if row is not ax and row.get_subplotspec().rowspan == ax.get_subplotspec().rowspan:
                for a, b in spans:
                    row.axvspan(a, b, color="tab:red", alpha=0.12, lw=0)
    ax.set_ylim(bottom=0.0)
    ax.grid(alpha=0.3)
    if first:
        ax.set_title("leader message age [s]")


def plot_errors(path: Path, run: Any) -> str:
    """Write :func:`errors_figure` to ``path``; returns the file name."""
    return save_figure(errors_figure(run), path)


def states_figure(run: Any) -> Figure:
    """Speed, flight-path angle and heading of every UAV (paper Figs. 15-17)."""
    res = run.result
    t = res.t_s
    fig = new_figure(8, 7.5)
    axs = fig.subplots(3, 1, sharex=True)
    for i in range(res.n_uav):
        c = uav_colour(i)
        axs[0].plot(t, res.x[:, i, V], color=c, lw=1, label=uav_label(i))
        axs[1].plot(t, np.degrees(res.x[:, i, THETA]), color=c, lw=1)
        axs[2].plot(t, np.degrees(res.x[:, i, PSI]), color=c, lw=1)
    axs[0].set_ylabel("speed V [m/s]")
    axs[1].set_ylabel("flight-path angle theta [deg]")
    axs[2].set_ylabel("heading psi [deg]")
    axs[2].set_xlabel(TIME_LABEL)
    axs[0].legend(fontsize=7, ncol=4)
    axs[0].set_title(f"UAV states ({_run_title(run)})")
    for ax in axs:
        ax.grid(alpha=0.3)
    return fig


def plot_states(path: Path, run: Any) -> str:
    """Write :func:`states_figure` to ``path``; returns the file name."""
    return save_figure(states_figure(run), path)


def accels_figure(run: Any) -> Figure:
    """Applied specific forces of every UAV against the overload limits (paper Figs. 18-20)."""
    res = run.result
    lim = run.scenario.overload_limits()
    t = res.t_s
    fig = new_figure(8, 7.5)
    axs = fig.subplots(3, 1, sharex=True)
    box = lim.box_mps2
    th = res.x[:, 1:, THETA].mean(axis=1) if res.n_uav > 1 else res.x[:, 0, THETA]
    centre = np.zeros((len(t), 3))
    if lim.saturation == "manoeuvre":
        centre[:, 0] = lim.g_mps2 * np.sin(th)
        centre[:, 1] = lim.g_mps2 * np.cos(th)
    for a in range(3):
        for i in range(res.n_uav):
            axs[a].plot(t, res.u_cmd_mps2[:, i, a], color=uav_colour(i), lw=1, label=uav_label(i) if a == 0 else None)
        axs[a].plot(t, centre[:, a] + box[a], "r--", lw=0.9, label="overload limit" if a == 0 else None, zorder=5)
        axs[a].plot(t, centre[:, a] - box[a], "r--", lw=0.9, zorder=5)
        axs[a].set_ylabel(f"a_{AXES[a]} [m/s^2]")
        axs[a].grid(alpha=0.3)
    axs[0].set_title(f"Applied commands and overload limits (saturation '{lim.saturation}'; {_run_title(run)})")
    axs[0].legend(fontsize=7, ncol=4)
    axs[2].set_xlabel(TIME_LABEL)
    return fig


def plot_accels(path: Path, run: Any) -> str:
    """Write :func:`accels_figure` to ``path``; returns the file name."""
    return save_figure(accels_figure(run), path)


def controller_comparison_figure(run: Any, other: Any) -> Figure:
    """One follower's largest-error channel under both controllers, with the PPFC envelope (paper Fig. 24)."""
    a, b = run.result, other.result
    e0 = np.abs(np.nan_to_num(a.err_m[0])) if a.err_m.size else np.zeros((1, 3))
    which = "largest initial error"
    if a.err_m.size and not e0.any():  # started in formation: the channel that strays furthest during the run
        e0, which = np.abs(np.nan_to_num(a.err_m)).max(axis=0), "largest error"
    f, ax_i = (int(v) for v in np.unravel_index(int(np.argmax(e0)), e0.shape))
    fig = new_figure(8, 4.2)
    ax = fig.add_subplot()
    for res, out in ((a, run), (b, other)):
        name = str(record(out.summary, "controller"))
        outcome = str(getattr(record(out.summary, "outcome"), "value", record(out.summary, "outcome")))
        label = name.upper() if outcome == "completed" else f"{name.upper()} ({outcome} at {res.t_s[-1]:.1f} s)"
        ax.plot(res.t_s, res.err_m[:, f, ax_i], lw=1.5, color=controller_colour(name), label=label, zorder=3)
        if outcome != "completed":  # where the run ended, not a curve that just stops
            ax.plot(res.t_s[-1], res.err_m[-1, f, ax_i], "x", ms=8, mew=2, color=controller_colour(name), zorder=4)
    env = a if str(record(run.summary, "controller")) == "ppfc" else b
    ax.plot(env.t_s, env.bound_up_m[:, f, ax_i], "k--", lw=0.8, label=f"{UPPER_BOUND_LABEL} (PPFC)", zorder=2)
    ax.plot(env.t_s, env.bound_lo_m[:, f, ax_i], "k:", lw=0.8, label=f"{LOWER_BOUND_LABEL} (PPFC)", zorder=2)
    ax.axhline(0, color="grey", lw=0.5)
    ax.set_xlabel(TIME_LABEL)
    ax.set_ylabel(f"e_{AXES[ax_i]} of {uav_name(f + 1)} [m]")
    ax.set_title(f"PPFC vs DSFC: {uav_name(f + 1)}, e_{AXES[ax_i]} ({which})")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return fig


def plot_controller_comparison(path: Path, run: Any, other: Any) -> str:
    """Write :func:`controller_comparison_figure` to ``path``; returns the file name."""
    return save_figure(controller_comparison_figure(run, other), path)


def run_figures(out: Path, run: Any, companion: Any = None) -> list[str]:
    """Every figure of a run; returns the file names written."""
    names = [
        plot_trajectories_3d(out / "trajectories_3d.png", run),
        plot_trajectories_top(out / "trajectories_top.png", run),
        plot_errors(out / "errors.png", run),
        plot_states(out / "states.png", run),
        plot_accels(out / "accels.png", run),
    ]
    if companion is not None and run.result.err_m.shape[1] and not math.isnan(run.result.err_m[0].sum()):
        names.append(plot_controller_comparison(out / "ppfc_vs_dsfc.png", run, companion))
    if run.scenario.terrain.map == "dem":  # the site as a map: hillshade, plan and tracks
        from sim.output.terrain_plots import plot_terrain_top

        names.append(plot_terrain_top(out / "terrain_top.png", run))
    return names
