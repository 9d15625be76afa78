"""Conventions shared by every figure: the geographic top view, UAV and controller names and colours, terrain.

Paper frame: x forward/north, y up, z right/east. Every top view is drawn north up, east right (horizontal axis
= z, vertical axis = x, equal aspect) through :func:`top_view_xy`; every 3-D view has east, north and up on
its three axes through :func:`style_3d_view`. UAVs are named L (leader) and U1..Un (followers) with one colour
each; formations keep their names F1, F2. Figures are :class:`matplotlib.figure.Figure` objects (no pyplot, so
no backend is selected and nothing global is touched). Presentation only, never used by the models.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from matplotlib import colormaps
from matplotlib.axes import Axes
from matplotlib.colors import Colormap
from matplotlib.figure import Figure
from matplotlib.patches import Patch

from sim.results import uav_name
from sim.state import FloatArray

EAST_LABEL = "east z [m]"
NORTH_LABEL = "north x [m]"
UP_LABEL = "up y [m]"
TIME_LABEL = "t [s]"

TERRAIN_CMAP: Colormap = colormaps["terrain"]
_TAB10 = colormaps["tab10"].colors  # type: ignore[attr-defined]
LEADER_COLOUR = "black"
# One colour per controller in every figure that compares controllers (PPFC is always blue, DSFC always red).
CONTROLLER_COLOURS = {"ppfc": "tab:blue", "dsfc": "tab:red"}
FLAT_TERRAIN_SPAN_M = 0.01
"""Terrain whose height varies by less than this over the drawn window is drawn as flat: no colour bar."""


def top_view_xy(x_north_m: Any, z_east_m: Any) -> tuple[Any, Any]:
    """Map paper-frame (x north, z east) to a top view's (horizontal, vertical) plot coordinates: (z, x).

    The one place the geographic orientation (north up, east right) is decided; scalars or arrays alike.
    """
    return z_east_m, x_north_m


def style_top_view(ax: Axes) -> None:
    """Label a top view's axes (east right, north up, metres) and give it an equal aspect."""
    ax.set_xlabel(EAST_LABEL)
    ax.set_ylabel(NORTH_LABEL)
    ax.set_aspect("equal", adjustable="box")


def top_view_window(
    x_range_m: tuple[float, float], z_range_m: tuple[float, float], *, min_ratio: float = 0.6
) -> tuple[tuple[float, float], tuple[float, float]]:
    """Grow the shorter side of an (x, z) window so the drawn box is not a thin strip (ratio >= ``min_ratio``)."""
    (x0, x1), (z0, z1) = x_range_m, z_range_m
    dx, dz = x1 - x0, z1 - z0
    big = max(dx, dz, 1.0)
    if dx < min_ratio * big:
        grow = (min_ratio * big - dx) / 2
        x0, x1 = x0 - grow, x1 + grow
    if dz < min_ratio * big:
        grow = (min_ratio * big - dz) / 2
        z0, z1 = z0 - grow, z1 + grow
    return (x0, x1), (z0, z1)


def terrain_is_flat(h_m: FloatArray) -> bool:
    """True when the terrain heights vary by less than :data:`FLAT_TERRAIN_SPAN_M` (a colour bar would be noise)."""
    h = np.asarray(h_m, dtype=float)
    return bool(h.size == 0 or float(np.nanmax(h) - np.nanmin(h)) < FLAT_TERRAIN_SPAN_M)


def draw_terrain_top(
    ax: Axes, xx_north_m: FloatArray, zz_east_m: FloatArray, h_m: FloatArray, *, levels: int = 20, alpha: float = 1.0
) -> Patch | None:
    """Terrain height contours in a top view, with a colour bar exactly as tall as the axes.

    On flat terrain nothing varies: no contours and no colour bar, the axes get the terrain's colour and the
    returned legend handle says the height (``None`` otherwise).
    """
    if terrain_is_flat(h_m):
        h0 = float(np.nanmean(h_m)) if np.size(h_m) else 0.0
        colour = TERRAIN_CMAP(0.25)
        ax.set_facecolor((*colour[:3], 0.35))
        return Patch(facecolor=(*colour[:3], 0.35), edgecolor="0.5", label=f"flat terrain, h = {h0:.0f} m")
    hor, ver = top_view_xy(xx_north_m, zz_east_m)
    cs = ax.contourf(hor, ver, h_m, levels=levels, cmap=TERRAIN_CMAP, alpha=alpha, zorder=0)
    cax = ax.inset_axes((1.03, 0.0, 0.035, 1.0), label="<colorbar>")  # follows the axes' own (aspect-adjusted) box
    ax.figure.colorbar(cs, cax=cax, label="terrain height h [m]")
    return None


def uav_label(i: int) -> str:
    """Legend label of UAV ``i`` (the leader is spelled out once)."""
    return "L (leader)" if i == 0 else uav_name(i)


def uav_colour(i: int) -> Any:
    """UAV ``i``'s colour in every figure: black for the leader, tab10 colour ``i`` for follower U``i``."""
    return LEADER_COLOUR if i == 0 else _TAB10[i % 10]


def controller_colour(name: str) -> str:
    """The colour of a controller (``ppfc`` / ``dsfc``) in every figure."""
    return CONTROLLER_COLOURS.get(name.lower(), "tab:gray")


def style_3d_view(
    ax: Any,
    *,
    x_north_m: tuple[float, float],
    z_east_m: tuple[float, float],
    y_up_m: tuple[float, float],
    min_up_ratio: float = 0.25,
) -> float:
    """Set a 3-D view's axes (east, north, up), limits and a proportional box; returns the vertical exaggeration.

    The box is to scale, except that the vertical side is stretched to at least ``min_up_ratio`` of the longer
    horizontal side (flat scenes would otherwise be a sheet); the factor is stated in the vertical label.
    """
    (x0, x1), (z0, z1), (y0, y1) = x_north_m, z_east_m, y_up_m
    ax.set_xlim(z0, z1)
    ax.set_ylim(x0, x1)
    ax.set_zlim(y0, y1)
    dx, dz, dy = max(x1 - x0, 1.0), max(z1 - z0, 1.0), max(y1 - y0, 1.0)
    shown_dy = max(dy, min_up_ratio * max(dx, dz))
    exaggeration = shown_dy / dy
    ax.set_box_aspect((dz, dx, shown_dy))
    ax.set_xlabel(EAST_LABEL)
    ax.set_ylabel(NORTH_LABEL)
    ax.set_zlabel(UP_LABEL if exaggeration < 1.05 else f"{UP_LABEL} (x{exaggeration:.1f} vertical)")
    return exaggeration


def up_limits(*heights_m: Any, margin: float = 0.05) -> tuple[float, float]:
    """Vertical limits [m] that hold every given height (terrain and trajectories), with a small margin."""
    finite = [np.asarray(h, dtype=float)[np.isfinite(np.asarray(h, dtype=float))] for h in heights_m]
    vals = np.concatenate([f.ravel() for f in finite if f.size]) if any(f.size for f in finite) else np.zeros(1)
    lo, hi = min(0.0, float(vals.min())), float(vals.max())
    pad = margin * max(hi - lo, 1.0)
    return lo, hi + pad


def new_figure(width_in: float, height_in: float, *, constrained: bool = True) -> Figure:
    """A stand-alone figure (no pyplot state); constrained layout unless the caller places things itself."""
    return Figure(figsize=(width_in, height_in), layout="constrained" if constrained else None)


def save_figure(fig: Figure, path: Path, *, dpi: int = 110) -> str:
    """Write ``fig`` as a PNG at ``path`` (tight box, so inset colour bars are kept); returns the file name."""
    fig.savefig(path, dpi=dpi, bbox_inches="tight")
    return Path(path).name


def record(obj: Any, key: str) -> Any:
    """``obj[key]`` for a dict (JSON-shaped summary or event), else ``obj.key`` (a typed record)."""
    return obj[key] if isinstance(obj, dict) else getattr(obj, key)
