"""Matplotlib views of a scene and of a plan (the paper's Figure 2 layout), in the ego frame.

Figures are `matplotlib.figure.Figure` objects drawn on an Agg canvas (`new_figure`), not pyplot
figures: they save without a display, and importing or using this module never changes the
backend a user has chosen.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Polygon as MplPolygon

from hybridplan.geometry import box_corners
from hybridplan.lanegraph import lane_start_heading
from hybridplan.scene import AgentType, LightState, Scene

HEAD_COLORS = {"bev": "tab:blue", "objects": "tab:orange", "map": "tab:green", "command": "tab:purple"}
_AGENT_COLORS = {AgentType.CAR: "tab:blue", AgentType.TRUCK: "navy", AgentType.BUS: "navy",
                 AgentType.BICYCLE: "tab:cyan", AgentType.PEDESTRIAN: "tab:pink", AgentType.MOTORCYCLE: "tab:cyan",
                 AgentType.STATIC_OBJECT: "dimgray", AgentType.UNKNOWN: "gray"}
_LIGHT_COLORS = {LightState.RED: "red", LightState.YELLOW: "gold", LightState.GREEN: "green",
                 LightState.UNKNOWN: "gray"}


def draw_scene(ax, scene: Scene, *, show_truth: bool = True, view_m: tuple[float, float, float, float] | None = None):
    """Map with stop lines coloured by their light's state at t0, the entry lanes where road users were
    seen entering (a triangle at the lane's start), agents at t0 by class, the ego box and history, and
    (if present) the recorded futures and the objects the planner does not see at t0."""
    for lane in scene.map.lanes:
        inter = lane.id in scene.map.intersection_lane_ids
        ax.add_patch(MplPolygon(lane.polygon_xy_m, closed=True, facecolor="#f2e6d9" if inter else "#e9e9e9",
                                edgecolor="none", zorder=0))
        ax.plot(*lane.left_xy_m.T, color="#9a9a9a", lw=0.6, zorder=1)
        ax.plot(*lane.right_xy_m.T, color="#9a9a9a", lw=0.6, zorder=1)
        ax.plot(*lane.center_xy_m.T, color="#c8c8c8", lw=0.5, ls="--", zorder=1)
    drawn = set()
    for light in scene.map.traffic_lights:
        label = None if light.state in drawn else f"light {light.state.name.lower()} at t0"
        drawn.add(light.state)
        ax.plot(*light.stop_line_xy_m.T, color=_LIGHT_COLORS[light.state], lw=3, zorder=2, label=label)
    for k, stop in enumerate(scene.map.stop_lines_xy_m):
        ax.plot(*stop.T, color="black", lw=2, zorder=2, label=None if k else "stop line")
    entries = [lane for lane in scene.map.lanes if lane.id in scene.map.entry_lane_ids]
    for k, lane in enumerate(entries):
        heading = np.degrees(lane_start_heading(lane.center_xy_m))
        ax.plot(*lane.center_xy_m[0], marker=(3, 0, heading - 90.0), ms=8, color="tab:cyan", ls="none", zorder=2,
                label=None if k else "entry lane (road users enter)")
    agents = scene.agents
    if len(agents):
        corners = box_corners(agents.xy_m, agents.heading_rad, agents.length_m, agents.width_m)
        for k in range(len(agents)):
            color = _AGENT_COLORS[AgentType(int(agents.type[k]))]
            ax.add_patch(MplPolygon(corners[k], closed=True, facecolor=color, alpha=0.5, edgecolor=color, zorder=3))
            ax.arrow(*agents.xy_m[k], *(agents.velocity_mps[k] * 0.5), head_width=0.6, color=color, lw=0.6, zorder=3)
    ego = scene.ego
    ego_c = box_corners(np.zeros(2), 0.0, ego.length_m, ego.width_m)
    ax.add_patch(MplPolygon(ego_c, closed=True, facecolor="tab:red", alpha=0.7, edgecolor="darkred", zorder=5))
    ax.plot(*ego.history_xy_m.T, "o-", color="darkred", ms=2, lw=1, zorder=5, label="ego history")
    if show_truth and scene.truth is not None:
        fut = scene.truth.ego_future_xyh
        ax.plot(*np.vstack([[0, 0], fut[:, :2]]).T, "o-", color="black", ms=3, lw=1.5, zorder=8,
                label="human future")
        af = scene.truth.agent_futures
        for k in range(len(af.valid)):
            pts = af.xy_m[k][af.valid[k]]
            ax.plot(*pts.T, color="tab:blue", lw=0.5, alpha=0.5, zorder=2)
        others = scene.truth.other_agents
        if len(others):
            corners = box_corners(others.xy_m, others.heading_rad, others.length_m, others.width_m)
            for k in range(len(others)):
                color = _AGENT_COLORS[AgentType(int(others.type[k]))]
                ax.add_patch(MplPolygon(corners[k], closed=True, fill=False, edgecolor=color, ls="--", lw=0.6,
                                        zorder=3, label=None if k else "unobserved at t0 (truth)"))
    if view_m is None:
        view_m = (-20.0, 60.0, -32.0, 32.0)
    ax.set_xlim(view_m[0], view_m[1])
    ax.set_ylim(view_m[2], view_m[3])
    ax.set_aspect("equal")
    ax.set_xlabel("x (m, ego frame)")
    ax.set_ylabel("y (m)")


def draw_trajectories(ax, trajectories_xyh: np.ndarray, *, color="gray", lw=0.8, alpha=0.6, label=None, zorder=4,
                      marker=None):
    for k, traj in enumerate(np.atleast_3d(trajectories_xyh)):
        pts = np.vstack([[0.0, 0.0], traj[:, :2]])
        ax.plot(*pts.T, color=color, lw=lw, alpha=alpha, zorder=zorder, marker=marker, ms=2,
                label=label if k == 0 else None)


def new_figure(**figure_kw: Any) -> Figure:
    """A figure on its own Agg canvas (`Figure` keywords: figsize, dpi, ...), outside pyplot."""
    fig = Figure(**figure_kw)
    FigureCanvasAgg(fig)
    return fig


def save_scene_figure(scene: Scene, out: str | Path, title: str | None = None) -> Path:
    fig = new_figure(figsize=(9, 7.5))
    ax = fig.subplots()
    draw_scene(ax, scene, view_m=auto_view(scene))
    ax.set_title(title or scene.scene_id, fontsize=9)
    ax.legend(loc="upper right", fontsize=7)
    return save_figure(fig, out, dpi=120)


def save_figure(fig: Figure, out: str | Path, dpi: int = 110) -> Path:
    """Lay out and write a figure (creating the folder); the format follows the file's suffix."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(out, dpi=dpi)
    return out


def auto_view(scene: Scene, extra_xy: Sequence[np.ndarray] = ()) -> tuple[float, float, float, float]:
    """A square-ish window holding the ego, its history and future, with margin."""
    pts = [np.zeros((1, 2)), scene.ego.history_xy_m]
    if scene.truth is not None:
        pts.append(scene.truth.ego_future_xyh[:, :2])
    pts.extend(np.asarray(p).reshape(-1, 2) for p in extra_xy)
    allp = np.vstack(pts)
    lo, hi = allp.min(axis=0) - 15.0, allp.max(axis=0) + 15.0
    span = max(hi[0] - lo[0], (hi[1] - lo[1]) * 1.2, 50.0)
    cx, cy = (lo + hi) / 2
    return (cx - span / 2, cx + span / 2, cy - span / 2.4, cy + span / 2.4)
