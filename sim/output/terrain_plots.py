"""Hillshade top view of the terrain (a DEM, or any map) with the planned legs and the flown trajectories.

North up, east right (:func:`sim.output.plot_style.top_view_xy`); relief from matplotlib's LightSource (sun from
the north-west, the cartographic convention) blended with the terrain colour map, height contours every
``contour_m`` metres, heights labelled in metres AMSL (origin.alt_m + h) so they read like a map of the site.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.cm import ScalarMappable
from matplotlib.colors import LightSource, Normalize
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from planner.plan import Plan
from planner.terrain import TerrainMap
from sim.output.plot_style import (
    TERRAIN_CMAP,
    new_figure,
    save_figure,
    style_top_view,
    top_view_window,
    top_view_xy,
    uav_colour,
    uav_label,
)
from sim.state import FloatArray

#: planned-leg colours by the formation the search guaranteed on the leg (1 = wide, 2 = narrow)
LEG_COLOURS = {1: "black", 2: "red"}


def terrain_top_figure(
    terrain: TerrainMap,
    *,
    alt0_m: float = 0.0,
    plan: Plan | None = None,
    tracks_m: FloatArray | None = None,
    title: str = "",
    grid_n: int = 400,
    contour_m: float = 50.0,
) -> Figure:
    """Hillshaded terrain over the map box (or the tracks' extent if wider), legs and trajectories on top.

    ``tracks_m`` (K, n_uav, >= 3) paper-frame positions (row 0 the leader); ``alt0_m`` the origin's altitude.
    """
    x_rng, z_rng = terrain.x_range_m, terrain.z_range_m
    if tracks_m is not None:
        x_rng = (min(x_rng[0], float(np.nanmin(tracks_m[..., 0]))), max(x_rng[1], float(np.nanmax(tracks_m[..., 0]))))
        z_rng = (min(z_rng[0], float(np.nanmin(tracks_m[..., 2]))), max(z_rng[1], float(np.nanmax(tracks_m[..., 2]))))
    pad = 0.04 * max(x_rng[1] - x_rng[0], z_rng[1] - z_rng[0])
    x_lim, z_lim = top_view_window((x_rng[0] - pad, x_rng[1] + pad), (z_rng[0] - pad, z_rng[1] + pad))
    xs = np.linspace(*x_lim, grid_n)
    zs = np.linspace(*z_lim, grid_n)
    h = terrain.height_m(xs[:, None], zs[None, :]) + alt0_m  # (x, z): rows north, columns east
    dx, dz = xs[1] - xs[0], zs[1] - zs[0]
    norm = Normalize(float(h.min()), float(max(h.max(), h.min() + 1.0)))
    # image rows top = north: flip x; LightSource wants (rows, cols) = (north to south, west to east)
    img = h[::-1, :]
    shade = LightSource(azdeg=315.0, altdeg=45.0).shade(img, cmap=TERRAIN_CMAP, norm=norm, blend_mode="soft",
                                                        vert_exag=1.0, dx=dz, dy=dx)
    fig = new_figure(7.6, 7.0)
    ax = fig.add_subplot()
    (e0, e1), (n0, n1) = top_view_xy(x_lim, z_lim)
    ax.imshow(shade, extent=(e0, e1, n0, n1), origin="upper", interpolation="bilinear", zorder=0)
    levels = np.arange(np.ceil(h.min() / contour_m) * contour_m, h.max() + 1e-9, contour_m)
    if levels.size:
        ee, nn = top_view_xy(*np.meshgrid(xs, zs, indexing="ij"))
        cs = ax.contour(ee, nn, h, levels=levels, colors="0.25", linewidths=0.4, alpha=0.6, zorder=1)
        ax.clabel(cs, levels[:: max(1, levels.size // 8)], fontsize=6, fmt="%.0f")
    handles: list[Any] = []
    if tracks_m is not None:
        for i in range(tracks_m.shape[1]):
            e, n = top_view_xy(tracks_m[:, i, 0], tracks_m[:, i, 2])
            ax.plot(e, n, color=uav_colour(i), lw=1.6 if i == 0 else 0.9, zorder=3 if i == 0 else 2,
                    label=uav_label(i))
        handles, _ = ax.get_legend_handles_labels()
    if plan is not None:
        for leg in plan.legs:
            e, n = top_view_xy(np.array([leg.start_m[0], leg.end_m[0]]), np.array([leg.start_m[2], leg.end_m[2]]))
            ax.plot(e, n, color=LEG_COLOURS.get(leg.raw_formation, "k"), lw=2.6, ls="--", zorder=4)
            ax.plot(e[:1], n[:1], "o", color="white", mec="k", ms=4, zorder=5)
        handles += [
            Line2D([], [], color="black", lw=2.6, ls="--", label="planned leg, Formation 1 safe"),
            Line2D([], [], color="red", lw=2.6, ls="--", label="planned leg, only Formation 2 safe"),
        ]
    mappable = ax.figure.colorbar(ScalarMappable(norm=norm, cmap=TERRAIN_CMAP), ax=ax, fraction=0.046, pad=0.03)
    mappable.set_label("terrain height [m AMSL]")
    ax.set_xlim(e0, e1)
    ax.set_ylim(n0, n1)
    style_top_view(ax)
    ax.set_title(title or "terrain (hillshade, north up)")
    if handles:
        ax.legend(handles=handles, fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.08), ncol=4)
    return fig


def plot_terrain_top(path: Path, run: Any) -> str:
    """Write the hillshade top view of a run (its terrain, plan and trajectories) to ``path``; the file name."""
    scn = run.scenario
    plan = run.mission.plan if run.mission is not None else None
    fig = terrain_top_figure(
        scn.terrain_map(), alt0_m=scn.origin.alt_m, plan=plan, tracks_m=run.result.x[..., :3],
        title=f"{scn.name}: terrain, plan and trajectories (north up)",
    )
    return save_figure(fig, path)
