"""The paper's Figure 2 view of a plan: (a) the scene with dynamic anchors, refined candidates and
the chosen and smoothed plan; (b) the static anchor vocabulary with the refined candidates."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hybridplan.planner import PlanResult
from hybridplan.scene import Scene
from hybridplan.viz import HEAD_COLORS, auto_view, draw_scene, draw_trajectories, new_figure, save_figure


def save_plan_figure(scene: Scene, result: PlanResult, out: str | Path,
                     static_anchors_xyh: np.ndarray | None = None) -> Path:
    fig = new_figure(figsize=(15, 6.5))
    ax, bx = fig.subplots(1, 2, gridspec_kw={"width_ratios": [1.6, 1]})
    view = auto_view(scene, [result.trajectory_xyh[:, :2], result.candidates_xyh[:, :, :2]])
    draw_scene(ax, scene, view_m=view)
    labels = np.array(result.anchor_source)
    static = labels == "static"
    if static.any():
        draw_trajectories(ax, result.anchors_xyh[static], color="silver", lw=0.7, alpha=0.8, label="static anchors")
    for head, color in HEAD_COLORS.items():
        sel = labels == head
        if sel.any():
            draw_trajectories(ax, result.anchors_xyh[sel], color=color, lw=1.6, alpha=0.9, label=f"dynamic: {head}",
                              marker="x", zorder=6)
    draw_trajectories(ax, result.candidates_xyh, color="tab:olive", lw=0.8, alpha=0.5, label="refined candidates")
    draw_trajectories(ax, result.raw_trajectory_xyh[None], color="magenta", lw=2.0, alpha=0.9, label="chosen",
                      zorder=9)
    if result.smoothed:
        draw_trajectories(ax, result.trajectory_xyh[None], color="purple", lw=2.2, alpha=1.0, label="smoothed plan",
                          zorder=10, marker="o")
    sub = result.sub_scores
    epdms = f", EPDMS(rank) {sub['EPDMS'][result.chosen_index]:.2f}" if "EPDMS" in sub else ""
    fb = "; fallbacks: " + "; ".join(f.split(":")[0] for f in result.fallbacks) if result.fallbacks else ""
    ax.set_title(f"(a) {scene.scene_id}  command={scene.command.name}{epdms}{fb}", fontsize=9)
    ax.legend(loc="upper left", fontsize=7, ncol=2)

    anchors = static_anchors_xyh if static_anchors_xyh is not None else result.anchors_xyh[static]
    if anchors is not None and len(anchors):
        draw_trajectories(bx, anchors, color="gray", lw=1.0, alpha=0.8, label="static anchor set", marker=".")
    draw_trajectories(bx, result.candidates_xyh, color="tab:olive", lw=0.8, alpha=0.6, label="refined candidates")
    if scene.truth is not None:
        fut = np.vstack([[0, 0], scene.truth.ego_future_xyh[:, :2]])
        bx.plot(*fut.T, "o-", color="black", ms=3, label="human future")
    bx.set_aspect("equal")
    bx.set_title("(b) static anchors (k-means of human futures)", fontsize=9)
    bx.set_xlabel("x (m)")
    bx.legend(loc="upper left", fontsize=7)
    return save_figure(fig, out, dpi=110)
