"""Plan figures (paper Figs. 25-26): top view and 3-D view over the terrain, F1 legs black, F2 legs red."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402

from planner.plan import Plan  # noqa: E402
from planner.terrain import TerrainMap  # noqa: E402

LEG_COLOURS = {1: "black", 2: "red"}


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


def plot_plan_top(plan: Plan, terrain: TerrainMap, path: Path, *, grid_n: int = 300) -> Path:
    """Top view (looking down +y; x right, z down) over terrain height contours; returns ``path``."""
    xx, zz, hh = _terrain_grid(terrain, grid_n)
    fig, ax = plt.subplots(figsize=(7.5, 7.0))
    cs = ax.contourf(xx, zz, hh, levels=24, cmap="terrain")
    fig.colorbar(cs, ax=ax, label="terrain height h(x, z) [m]", shrink=0.8)
    curve = _curve(plan)
    ax.plot(curve[:, 0], curve[:, 2], color="tab:blue", lw=1.0, ls="--", label="B-spline (flown)")
    for leg in plan.legs:
        ax.plot(
            [leg.start_m[0], leg.end_m[0]], [leg.start_m[2], leg.end_m[2]], color=LEG_COLOURS[leg.raw_formation], lw=2.2
        )
    w = plan.waypoints_m
    ax.plot(w[:, 0], w[:, 2], "o", color="white", mec="black", ms=4, zorder=5)
    for t_s, f in plan.formation_commands:
        p = plan.reference.sample(t_s).p_m
        ax.plot(p[0], p[2], marker="^", color=LEG_COLOURS[f], ms=9, mec="white", zorder=6)
        ax.annotate(f"F{f} @ {t_s:.1f} s", (p[0], p[2]), textcoords="offset points", xytext=(8, -10), fontsize=8)
    ax.set_xlim(*terrain.x_range_m)
    ax.set_ylim(terrain.z_range_m[1], terrain.z_range_m[0])
    ax.set_aspect("equal")
    ax.set_xlabel("x [m] (north)")
    ax.set_ylabel("z [m] (east)")
    ax.set_title(_title(plan), fontsize=9)
    handles = [
        Line2D([], [], color="black", lw=2.2, label="Formation 1 leg"),
        Line2D([], [], color="red", lw=2.2, label="Formation 2 leg"),
        Line2D([], [], color="tab:blue", lw=1.0, ls="--", label="smoothed path"),
        Line2D([], [], color="grey", marker="^", ls="", label="formation command"),
    ]
    ax.legend(handles=handles, loc="lower left", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def plot_plan_3d(plan: Plan, terrain: TerrainMap, path: Path, *, grid_n: int = 120) -> Path:
    """3-D view: terrain surface and the legs (height y up); returns ``path``."""
    xx, zz, hh = _terrain_grid(terrain, grid_n)
    fig = plt.figure(figsize=(8.5, 6.5))
    ax = fig.add_subplot(projection="3d")
    ax.computed_zorder = False  # draw the path over the surface (mplot3d's depth sort hides it otherwise)
    ax.plot_surface(
        xx, zz, hh, cmap="terrain", linewidth=0, antialiased=False, alpha=0.5, rstride=1, cstride=1, zorder=1
    )
    curve = _curve(plan)
    ax.plot(curve[:, 0], curve[:, 2], curve[:, 1], color="tab:blue", lw=1.0, ls="--", zorder=9)
    for leg in plan.legs:
        ax.plot(
            [leg.start_m[0], leg.end_m[0]],
            [leg.start_m[2], leg.end_m[2]],
            [leg.start_m[1], leg.end_m[1]],
            color=LEG_COLOURS[leg.raw_formation],
            lw=2.5,
            zorder=10,
        )
    ax.set_xlabel("x [m]")
    ax.set_ylabel("z [m]")
    ax.set_zlabel("y (height) [m]")
    ax.set_xlim(*terrain.x_range_m)
    ax.set_ylim(*terrain.z_range_m)
    top = max(float(np.max(plan.waypoints_m[:, 1])) * 1.5, 100.0)
    ax.set_zlim(min(0.0, float(hh.min())), max(top, float(min(hh.max(), 2 * top))))
    ax.view_init(elev=35, azim=-120)
    ax.set_title(_title(plan), fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def write_plan_figures(plan: Plan, terrain: TerrainMap, out_dir: Path) -> list[Path]:
    """plan_top.png and plan_3d.png in ``out_dir``."""
    out_dir = Path(out_dir)
    return [
        plot_plan_top(plan, terrain, out_dir / "plan_top.png"),
        plot_plan_3d(plan, terrain, out_dir / "plan_3d.png"),
    ]
