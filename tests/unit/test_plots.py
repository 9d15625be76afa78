"""Figures: one geographic top view (north up, east right), U1..Un names, correct bound names, clean terrain.

Small runs on the point-mass model; the figures are inspected as matplotlib objects, never as pixels.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import to_rgba
from matplotlib.figure import Figure

from sim.mission import plan_for
from sim.output.compare_plots import compare_errors_figure, compare_trajectories_figure
from sim.output.plan_plots import plan_3d_figure, plan_top_figure
from sim.output.plot_style import CONTROLLER_COLOURS, top_view_xy
from sim.output.plots import (
    accels_figure,
    controller_comparison_figure,
    errors_figure,
    states_figure,
    trajectories_3d_figure,
    trajectories_top_figure,
)
from sim.runner import RunOutput, run_scenario
from sim.scenario import load_scenario, with_overrides


def _short(name: str, **changes: object) -> RunOutput:
    scn = with_overrides(load_scenario(name), **{"scenario.duration_s": 5.0, **changes})
    return run_scenario(scn)


@pytest.fixture(scope="module")
def mission() -> RunOutput:
    """The paper mission (past terrain with 800 m peaks, 6 followers; about 0.3 s on the point-mass model)."""
    return run_scenario(load_scenario("paper_mission"))


@pytest.fixture(scope="module")
def flat_ppfc() -> RunOutput:
    """5 s of the paper's scenario 1 (flat terrain) under PPFC."""
    return _short("paper_scenario1")


@pytest.fixture(scope="module")
def flat_dsfc() -> RunOutput:
    """5 s of the paper's scenario 1 under DSFC."""
    return _short("paper_scenario1", **{"controller.type": "dsfc"})


def _legend_texts(fig: Figure) -> list[str]:
    legends: list[Any] = list(fig.legends) + [ax.get_legend() for ax in fig.axes]
    return [t.get_text() for leg in legends if leg is not None for t in leg.get_texts()]


def _drawn(fig: Figure) -> Figure:
    FigureCanvasAgg(fig).draw()
    return fig


def test_top_view_helper_puts_north_vertical_and_east_horizontal() -> None:
    hor, ver = top_view_xy(np.array([100.0, 200.0]), np.array([-5.0, 7.0]))  # (x north, z east)
    np.testing.assert_array_equal(hor, [-5.0, 7.0])
    np.testing.assert_array_equal(ver, [100.0, 200.0])


def _assert_geographic(ax: object, x_north: np.ndarray, z_east: np.ndarray) -> None:
    """Axis labels say east / north, north grows upwards, and the leader's line is drawn at (z, x)."""
    assert "east" in ax.get_xlabel() and "[m]" in ax.get_xlabel()  # type: ignore[attr-defined]
    assert "north" in ax.get_ylabel() and "[m]" in ax.get_ylabel()  # type: ignore[attr-defined]
    y0, y1 = ax.get_ylim()  # type: ignore[attr-defined]
    x0, x1 = ax.get_xlim()  # type: ignore[attr-defined]
    assert y0 < y1 and x0 < x1, "north must point up and east right (no inverted axis)"
    assert ax.get_aspect() == 1.0  # type: ignore[attr-defined]
    matches = [
        ln for ln in ax.get_lines()  # type: ignore[attr-defined]
        if len(ln.get_xdata()) == len(z_east)
        and np.allclose(ln.get_xdata(), z_east) and np.allclose(ln.get_ydata(), x_north)
    ]
    assert matches, "no line drawn with east horizontal and north vertical"


def test_run_top_view_is_north_up_east_right(mission: RunOutput) -> None:
    fig = trajectories_top_figure(mission)
    x = mission.result.x
    _assert_geographic(fig.axes[0], x[:, 0, 0], x[:, 0, 2])


def test_plan_top_view_is_north_up_east_right() -> None:
    scn = load_scenario("paper_mission")
    plan = plan_for(scn)
    terrain = scn.terrain.build()
    fig = plan_top_figure(plan, terrain, grid_n=40)
    ax = fig.axes[0]
    leg = plan.legs[0]
    _assert_geographic(ax, np.array([leg.start_m[0], leg.end_m[0]]), np.array([leg.start_m[2], leg.end_m[2]]))
    assert ax.get_xlim() == pytest.approx(terrain.z_range_m)
    assert ax.get_ylim() == pytest.approx(terrain.x_range_m)


def test_compare_top_view_is_north_up_east_right_with_dashed_on_top(mission: RunOutput) -> None:
    fig = compare_trajectories_figure(mission, mission)
    ax = fig.axes[0]
    x = mission.result.x
    _assert_geographic(ax, x[:, 0, 0], x[:, 0, 2])
    solid = [ln.get_zorder() for ln in ax.get_lines() if ln.get_linestyle() == "-"]
    dashed = [ln.get_zorder() for ln in ax.get_lines() if ln.get_linestyle() == "--"]
    assert solid and dashed and min(dashed) > max(solid), "dashed overlay lines must be drawn over the solid ones"
    texts = _legend_texts(fig)
    assert {"L (leader)", "U1", "U6"} <= set(texts)


def test_three_d_views_show_whole_peaks_east_north_up(mission: RunOutput) -> None:
    scn = load_scenario("paper_mission")
    terrain = scn.terrain.build()
    for fig in (trajectories_3d_figure(mission), plan_3d_figure(plan_for(scn), terrain, grid_n=40)):
        ax: Any = fig.axes[0]
        assert "east" in ax.get_xlabel() and "north" in ax.get_ylabel() and "up" in ax.get_zlabel()
        (n0, n1), (e0, e1) = ax.get_ylim(), ax.get_xlim()
        xs, ys = np.meshgrid(np.linspace(n0, n1, 60), np.linspace(e0, e1, 60), indexing="ij")
        peak_m = float(terrain.height_m(xs, ys).max())
        assert peak_m > 700.0
        assert ax.get_zlim()[1] >= peak_m, f"z-limit {ax.get_zlim()} clips the {peak_m:.0f} m peak"
        box = ax.get_box_aspect()  # proportional: vertical / horizontal as in the data (no exaggeration here)
        z_span = ax.get_zlim()[1] - ax.get_zlim()[0]
        assert box[2] / box[0] == pytest.approx(z_span / (ax.get_xlim()[1] - ax.get_xlim()[0]), rel=1e-6)
    assert {"L (leader)", "U1", "U6"} <= set(_legend_texts(trajectories_3d_figure(mission)))


def test_error_legend_names_uavs_and_the_right_bounds(mission: RunOutput) -> None:
    fig = errors_figure(mission)
    texts = _legend_texts(fig)
    assert {"U1", "U6", "upper bound l_up*varpi", "lower bound -l_down*varpi"} <= set(texts)
    assert not any(t.startswith("F") for t in texts), "F1/F2 name formations, never UAVs"
    ax = fig.axes[0]  # U1, e_x
    lower = [ln for ln in ax.get_lines() if ln.get_linestyle() == ":"]
    upper = [ln for ln in ax.get_lines() if ln.get_linestyle() == "--"]
    lo_y, up_y = np.asarray(lower[0].get_ydata(), float), np.asarray(upper[0].get_ydata(), float)
    np.testing.assert_allclose(lo_y, mission.result.bound_lo_m[:, 0, 0])
    np.testing.assert_allclose(up_y, mission.result.bound_up_m[:, 0, 0])
    assert (lo_y < 0).all() and (up_y > 0).all()
    assert [a.get_ylabel() for a in fig.axes[::3]] == [f"U{i}: e [m]" for i in range(1, 7)]


def test_multi_uav_plots_have_a_per_uav_legend_and_units(mission: RunOutput) -> None:
    for fig in (states_figure(mission), accels_figure(mission), compare_errors_figure(mission, mission)):
        assert {"U1", "U6"} <= set(_legend_texts(fig))
        for ax in fig.axes:
            assert "[" in ax.get_ylabel(), f"no unit on {ax.get_ylabel()!r}"
        assert "[s]" in fig.axes[-1].get_xlabel()


def _colour_bars(fig: Figure) -> list[object]:
    return [a for ax in fig.axes for a in [ax, *ax.child_axes] if a.get_label() == "<colorbar>"]


def test_no_colour_bar_on_flat_terrain(mission: RunOutput) -> None:
    flat_run = _short("paper_scenario1", **{"terrain.map": "flat"})
    flat = trajectories_top_figure(flat_run)
    assert _colour_bars(flat) == [], "flat terrain must not get a colour bar"
    assert any("flat terrain" in t for t in _legend_texts(flat))
    scn = with_overrides(load_scenario("paper_mission"), **{"terrain.map": "flat"})
    assert _colour_bars(plan_top_figure(plan_for(scn), scn.terrain.build(), grid_n=40)) == []
    hilly = _drawn(trajectories_top_figure(mission))
    (cbar,) = _colour_bars(hilly)
    main_box = hilly.axes[0].get_window_extent()
    cbar_box = cbar.get_window_extent()  # type: ignore[attr-defined]
    assert cbar_box.height == pytest.approx(main_box.height, rel=0.02), "colour bar as tall as the map, not taller"
    assert main_box.width > 10 * cbar_box.width, "the map must not be a thin strip beside its colour bar"


def test_controller_colours_fixed_whichever_run_comes_first(flat_ppfc: RunOutput, flat_dsfc: RunOutput) -> None:
    for a, b in ((flat_ppfc, flat_dsfc), (flat_dsfc, flat_ppfc)):
        fig = controller_comparison_figure(a, b)
        colours = {ln.get_label(): to_rgba(ln.get_color()) for ln in fig.axes[0].get_lines()}
        assert colours["PPFC"] == to_rgba(CONTROLLER_COLOURS["ppfc"])
        assert colours["DSFC"] == to_rgba(CONTROLLER_COLOURS["dsfc"])
        texts = _legend_texts(fig)
        assert "upper bound l_up*varpi (PPFC)" in texts and "lower bound -l_down*varpi (PPFC)" in texts
        assert "U" in fig.axes[0].get_ylabel() and "[m]" in fig.axes[0].get_ylabel()


def test_controller_comparison_marks_a_run_that_ended_early(flat_ppfc: RunOutput, flat_dsfc: RunOutput) -> None:
    """A comparison run that ended in a collision is labelled with its outcome and time and its end marked, not a
    curve that just stops."""
    import dataclasses

    from sim.state import Outcome

    crashed = dataclasses.replace(flat_dsfc, summary=dataclasses.replace(flat_dsfc.summary, outcome=Outcome.COLLISION))
    fig = controller_comparison_figure(flat_ppfc, crashed)
    texts = _legend_texts(fig)
    t_end = flat_dsfc.result.t_s[-1]
    assert f"DSFC (collision at {t_end:.1f} s)" in texts and "PPFC" in texts
    assert any(ln.get_marker() == "x" for ln in fig.axes[0].get_lines())
