"""Figures of a run in the paper's style (Figs. 11-24); presentation only, never used by the models."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from sim.state import PSI, THETA, V  # noqa: E402

AXES = ("x", "y", "z")
COLORS = plt.get_cmap("tab10").colors  # type: ignore[attr-defined]


def _save(fig: Any, path: Path) -> str:
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path.name


def plot_trajectories_3d(path: Path, run: Any, *, terrain: Any = None, plan_xyz: Any = None) -> str:
    """3-D trajectories of every UAV over the terrain (paper Fig. 11): x, z horizontal, y up."""
    res = run.result
    terrain = terrain if terrain is not None else run.scenario.terrain.build()
    x = res.x
    fig = plt.figure(figsize=(8, 6.5))
    ax = fig.add_subplot(111, projection="3d")
    pad = 150.0
    x_lo, x_hi = x[..., 0].min() - pad, x[..., 0].max() + pad
    z_lo, z_hi = x[..., 2].min() - pad, x[..., 2].max() + pad
    gx = np.linspace(x_lo, x_hi, 70)
    gz = np.linspace(z_lo, z_hi, 70)
    X, Z = np.meshgrid(gx, gz)
    H = terrain.height_m(X, Z)
    top = x[..., 1].max() + 50.0
    ax.plot_surface(X, Z, np.minimum(H, top), cmap="terrain", alpha=0.45, linewidth=0, antialiased=False)
    for i in range(res.n_uav):
        lab = "leader" if i == 0 else f"follower {i}"
        ax.plot(x[:, i, 0], x[:, i, 2], x[:, i, 1], color="k" if i == 0 else COLORS[i % 10], lw=1.4, label=lab)
    k_marks = np.linspace(0, len(res.t_s) - 1, 5).astype(int)
    for k in k_marks:
        ax.scatter(x[k, :, 0], x[k, :, 2], x[k, :, 1], color="k", s=6)
    if plan_xyz is not None:
        p = np.asarray(plan_xyz)
        ax.plot(p[:, 0], p[:, 2], p[:, 1], "r--", lw=1, label="plan")
    ax.set_xlabel("x / m")
    ax.set_ylabel("z / m")
    ax.set_zlabel("y / m")
    ax.set_title(f"{run.scenario.name}: {run.summary['controller'].upper()} on {run.summary['model']}")
    ax.legend(loc="upper left", fontsize=7)
    return _save(fig, path)


def plot_trajectories_top(path: Path, run: Any, *, terrain: Any = None) -> str:
    """Top view (x north up the page is the paper's x; z east) of every UAV over the terrain contours."""
    res = run.result
    terrain = terrain if terrain is not None else run.scenario.terrain.build()
    x = res.x
    pad = 120.0
    x_lo, x_hi = x[..., 0].min() - pad, x[..., 0].max() + pad
    z_lo, z_hi = x[..., 2].min() - pad, x[..., 2].max() + pad
    gx = np.linspace(x_lo, x_hi, 240)
    gz = np.linspace(z_lo, z_hi, 240)
    X, Z = np.meshgrid(gx, gz)
    H = terrain.height_m(X, Z)
    fig, ax = plt.subplots(figsize=(7.5, 6.5))
    cs = ax.contourf(X, Z, H, levels=20, cmap="terrain", alpha=0.8)
    fig.colorbar(cs, ax=ax, label="terrain height / m")
    for i in range(res.n_uav):
        ax.plot(x[:, i, 0], x[:, i, 2], color="k" if i == 0 else COLORS[i % 10], lw=1.2 if i else 1.8,
                label="leader" if i == 0 else f"F{i}")
    for ev in res.events:
        k = min(int(round(ev["t_s"] / max(res.t_s[1] - res.t_s[0], 1e-9))), len(res.t_s) - 1) if len(res.t_s) > 1 else 0
        ax.plot(x[k, 0, 0], x[k, 0, 2], "^", color="r" if ev["formation"] != res.formation_names[0] else "k", ms=9)
        ax.annotate(f"{ev['formation']} @ {ev['t_s']:.0f} s", (x[k, 0, 0], x[k, 0, 2]), fontsize=8,
                    xytext=(6, 6), textcoords="offset points")
    ax.set_xlabel("x / m")
    ax.set_ylabel("z / m")
    ax.set_aspect("equal")
    ax.set_title(f"{run.scenario.name}: top view ({run.summary['controller'].upper()}, {run.summary['model']})")
    ax.legend(fontsize=7, loc="best")
    return _save(fig, path)


def plot_errors(path: Path, run: Any) -> str:
    """Each follower's error per axis with its prescribed envelope (paper Figs. 12-14, 21-22)."""
    res = run.result
    nf = res.err_m.shape[1]
    fig, axs = plt.subplots(nf, 3, figsize=(11, 1.8 * nf + 1), sharex=True, squeeze=False)
    t = res.t_s
    for f in range(nf):
        for a in range(3):
            ax = axs[f][a]
            ax.plot(t, res.err_m[:, f, a], color=COLORS[(f + 1) % 10], lw=1.3, label=f"e_{AXES[a]}")
            ax.plot(t, res.bound_up_m[:, f, a], "k--", lw=0.8, label="l_up varpi")
            ax.plot(t, res.bound_lo_m[:, f, a], "k:", lw=0.8, label="-l_down varpi")
            ax.grid(alpha=0.3)
            if f == 0:
                ax.set_title(f"e_{AXES[a]} / m")
            if a == 0:
                ax.set_ylabel(f"F{f + 1}")
            span = max(1.0, float(np.abs(res.err_m[:, f, a]).max()) * 1.3)
            ax.set_ylim(-span, span)
    for a in range(3):
        axs[-1][a].set_xlabel("t / s")
    axs[0][0].legend(fontsize=6, loc="upper right")
    fig.suptitle(f"Formation errors and envelopes ({run.summary['controller'].upper()})")
    return _save(fig, path)


def plot_states(path: Path, run: Any) -> str:
    """Speed, flight-path angle and heading of every UAV (paper Figs. 15-17)."""
    res = run.result
    t = res.t_s
    fig, axs = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    for i in range(res.n_uav):
        c = "k" if i == 0 else COLORS[i % 10]
        lab = "leader" if i == 0 else f"F{i}"
        axs[0].plot(t, res.x[:, i, V], color=c, lw=1, label=lab)
        axs[1].plot(t, np.degrees(res.x[:, i, THETA]), color=c, lw=1)
        axs[2].plot(t, np.degrees(res.x[:, i, PSI]), color=c, lw=1)
    axs[0].set_ylabel("V / (m/s)")
    axs[1].set_ylabel("theta / deg")
    axs[2].set_ylabel("psi / deg")
    axs[2].set_xlabel("t / s")
    axs[0].legend(fontsize=7, ncol=4)
    for ax in axs:
        ax.grid(alpha=0.3)
    return _save(fig, path)


def plot_accels(path: Path, run: Any) -> str:
    """Commanded specific forces of every UAV against the overload limits (paper Figs. 18-20)."""
    res = run.result
    lim = run.scenario.overload_limits()
    t = res.t_s
    fig, axs = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    box = lim.box_mps2
    th = res.x[:, 1:, THETA].mean(axis=1) if res.n_uav > 1 else res.x[:, 0, THETA]
    centre = np.zeros((len(t), 3))
    if lim.saturation == "manoeuvre":
        centre[:, 0] = lim.g_mps2 * np.sin(th)
        centre[:, 1] = lim.g_mps2 * np.cos(th)
    for a in range(3):
        for i in range(res.n_uav):
            axs[a].plot(t, res.u_cmd_mps2[:, i, a], color="k" if i == 0 else COLORS[i % 10], lw=1)
        axs[a].plot(t, centre[:, a] + box[a], "r--", lw=0.9)
        axs[a].plot(t, centre[:, a] - box[a], "r--", lw=0.9)
        axs[a].set_ylabel(f"a_{AXES[a]} / (m/s^2)")
        axs[a].grid(alpha=0.3)
    axs[0].set_title(f"Applied commands and overload limits (saturation '{lim.saturation}')")
    axs[2].set_xlabel("t / s")
    return _save(fig, path)


def plot_controller_comparison(path: Path, run: Any, other: Any) -> str:
    """One follower's largest-error channel under both controllers, with the PPFC envelope (paper Fig. 24)."""
    a, b = run.result, other.result
    e0 = np.abs(a.err_m[0]) if a.err_m.size else np.zeros((0, 3))
    f, ax_i = np.unravel_index(int(np.argmax(e0)), e0.shape)
    fig, ax = plt.subplots(figsize=(8, 4))
    for res, out in ((a, run), (b, other)):
        ax.plot(res.t_s, res.err_m[:, f, ax_i], lw=1.5, label=out.summary["controller"].upper())
    env = a if run.summary["controller"] == "ppfc" else b
    ax.plot(env.t_s, env.bound_up_m[:, f, ax_i], "k--", lw=0.8, label="envelope")
    ax.plot(env.t_s, env.bound_lo_m[:, f, ax_i], "k:", lw=0.8)
    ax.axhline(0, color="grey", lw=0.5)
    ax.set_xlabel("t / s")
    ax.set_ylabel(f"e_{AXES[ax_i]} of F{f + 1} / m")
    ax.set_title("PPFC vs DSFC")
    ax.grid(alpha=0.3)
    ax.legend()
    return _save(fig, path)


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
    return names
