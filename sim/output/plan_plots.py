"""Plan figures (paper Figs. 25-26): top view (north up, east right) and 3-D view over the terrain.

Legs the search flies in formation F1 are black, legs only F2 can fly are red; the smoothed (flown) B-spline is
dashed on top of them. Orientation and terrain drawing follow :mod:`sim.output.plot_style`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from planner.plan import Plan
from planner.terrain import TerrainMap
from sim.output.plot_style import (
    TERRAIN_CMAP,
    draw_terrain_top,
    new_figure,
    save_figure,
    style_3d_view,
    style_top_view,
    top_view_xy,
    up_limits,
)

LEG_COLOURS = {1: "black", 2: "red"}
SPLINE_COLOUR = "tab:cyan"


def _terrain_grid(terrain: TerrainMap, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    x = np.linspace(*terrain.x_range_m, n)
    z = np.linspace(*terrain.z_range_m, n)
    xx, zz = np.meshgrid(x, z, indexing="ij")
    return xx, zz, terrain.height_m(xx, zz)


def _curve(plan: Plan, n: int = 800) -> np.ndarray:
    t = np.linspace(0.0, plan.reference.duration_s, n)
    return plan.reference.sample_many(t)[0]


def _title(plan: Plan) -> str:
    cmds = ", ".join(f"F{f} @ {t:.1f} s" for t, f in plan.formation_commands) or "no switch"
    return (
        f"c = {plan.cost_c_m:g} m: {plan.length_m:.0f} m polyline, {plan.smoothed_length_m:.0f} m smoothed, "
        f"{plan.n_f2_legs} F2 leg(s); {cmds}"
    )


def plan_top_figure(plan: Plan, terrain: TerrainMap, *, grid_n: int = 300) -> Figure:
    """Top view (north up, east right) of the legs and the smoothed path over terrain height contours."""
    xx, zz, hh = _terrain_grid(terrain, grid_n)
    fig = new_figure(7.5, 7.0, constrained=False)
    ax = fig.add_subplot()
    flat = draw_terrain_top(ax, xx, zz, hh, levels=24)
    for leg in plan.legs:
        e, n = top_view_xy(np.array([leg.start_m[0], leg.end_m[0]]), np.array([leg.start_m[2], leg.end_m[2]]))
        ax.plot(e, n, color=LEG_COLOURS[leg.raw_formation], lw=2.6, zorder=3)
    curve = _curve(plan)
    e, n = top_view_xy(curve[:, 0], curve[:, 2])
    ax.plot(e, n, color=SPLINE_COLOUR, lw=1.4, ls="--", zorder=4)  # dashed over the solid legs, never hidden
    w = plan.waypoints_m
    e, n = top_view_xy(w[:, 0], w[:, 2])
    ax.plot(e, n, "o", color="white", mec="black", ms=4, zorder=5)
    for t_s, f in plan.formation_commands:
        p = plan.reference.sample(t_s).p_m
        e, n = top_view_xy(p[0], p[2])
        ax.plot(e, n, marker="^", color=LEG_COLOURS[f], ms=9, mec="white", zorder=6)
        ax.annotate(f"F{f} @ {t_s:.1f} s", (e, n), textcoords="offset points", xytext=(8, -10), fontsize=8, zorder=7)
    h_lim, v_lim = top_view_xy(terrain.x_range_m, terrain.z_range_m)
    ax.set_xlim(*h_lim)
    ax.set_ylim(*v_lim)
    style_top_view(ax)
    ax.set_title(_title(plan), fontsize=9)
    handles: list[Any] = [
        Line2D([], [], color="black", lw=2.6, label="leg flown in formation F1"),
        Line2D([], [], color="red", lw=2.6, label="leg only formation F2 can fly"),
        Line2D([], [], color=SPLINE_COLOUR, lw=1.4, ls="--", label="smoothed path (flown)"),
        Line2D([], [], color="grey", marker="^", ls="", label="formation command"),
    ]
    if flat is not None:
        handles.append(flat)
    ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.09), ncol=2, fontsize=8)  # off the map
    return fig


def plot_plan_top(plan: Plan, terrain: TerrainMap, path: Path, *, grid_n: int = 300) -> Path:
    """Write :func:`plan_top_figure` to ``path``; returns ``path``."""
    save_figure(plan_top_figure(plan, terrain, grid_n=grid_n), path, dpi=120)
    return path


def plan_3d_figure(plan: Plan, terrain: TerrainMap, *, grid_n: int = 120) -> Figure:
    """3-D view (east, north, up, to scale): the whole terrain, unclipped, and the legs over it."""
    xx, zz, hh = _terrain_grid(terrain, grid_n)
    fig = new_figure(8.5, 7.0)
    ax: Any = fig.add_subplot(projection="3d")
    ax.computed_zorder = False  # draw the path over the surface (mplot3d's depth sort hides it otherwise)
    e, n = top_view_xy(xx, zz)
    ax.plot_surface(e, n, hh, cmap=TERRAIN_CMAP, linewidth=0, antialiased=False, alpha=0.5, zorder=1)
    for leg in plan.legs:
        e, n = top_view_xy(np.array([leg.start_m[0], leg.end_m[0]]), np.array([leg.start_m[2], leg.end_m[2]]))
        ax.plot(e, n, [leg.start_m[1], leg.end_m[1]], color=LEG_COLOURS[leg.raw_formation], lw=2.5, zorder=10)
    curve = _curve(plan)
    e, n = top_view_xy(curve[:, 0], curve[:, 2])
    ax.plot(e, n, curve[:, 1], color=SPLINE_COLOUR, lw=1.2, ls="--", zorder=11)
    style_3d_view(
        ax,
        x_north_m=terrain.x_range_m,
        z_east_m=terrain.z_range_m,
        y_up_m=up_limits(hh, plan.waypoints_m[:, 1], curve[:, 1]),
    )
    ax.view_init(elev=30, azim=-60)
    ax.set_title(_title(plan), fontsize=9)
    ax.legend(
        handles=[
            Line2D([], [], color="black", lw=2.5, label="leg flown in formation F1"),
            Line2D([], [], color="red", lw=2.5, label="leg only formation F2 can fly"),
            Line2D([], [], color=SPLINE_COLOUR, lw=1.2, ls="--", label="smoothed path (flown)"),
        ],
        loc="upper left",
        fontsize=7,
    )
    return fig


def plot_plan_3d(plan: Plan, terrain: TerrainMap, path: Path, *, grid_n: int = 120) -> Path:
    """Write :func:`plan_3d_figure` to ``path``; returns ``path``."""
    save_figure(plan_3d_figure(plan, terrain, grid_n=grid_n), path, dpi=120)
    return path


def write_plan_figures(plan: Plan, terrain: TerrainMap, out_dir: Path) -> list[Path]:
    """plan_top.png and plan_3d.png in ``out_dir``."""
    out_dir = Path(out_dir)
    return [
        plot_plan_top(plan, terrain, out_dir / "plan_top.png"),
        plot_plan_3d(plan, terrain, out_dir / "plan_3d.png"),
    ]
