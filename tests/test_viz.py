"""Figures: importing and using the plotting modules leaves the user's matplotlib backend alone, and
figures still save without a display."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

CODE = """
import sys
import matplotlib
matplotlib.use("svg")                     # a backend the user chose (not Agg, not the default)
import hybridplan.viz, hybridplan.planner_viz
from hybridplan.data.synthetic import junction_crossing
from hybridplan.viz import draw_trajectories, new_figure, save_figure, save_scene_figure

scene = junction_crossing()
save_scene_figure(scene, sys.argv[1] + "/scene.png")
fig = new_figure(figsize=(4, 3))
draw_trajectories(fig.subplots(), scene.truth.ego_future_xyh[None])
save_figure(fig, sys.argv[1] + "/sub/future.pdf")
print(matplotlib.get_backend(), "matplotlib.pyplot" in sys.modules)
"""


def test_plotting_keeps_the_chosen_backend_and_saves_headless(tmp_path):
    headless = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY", "MPLBACKEND")}
    out = subprocess.run([sys.executable, "-c", CODE, str(tmp_path)], cwd=REPO, env=headless, capture_output=True,
                         text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.split() == ["svg", "False"]      # backend unchanged, pyplot never imported
    png = (tmp_path / "scene.png").read_bytes()
    assert png.startswith(b"\x89PNG") and len(png) > 10_000
    assert (tmp_path / "sub" / "future.pdf").read_bytes().startswith(b"%PDF")


def test_the_scene_view_marks_the_entry_lanes_at_their_start():
    import numpy as np

    from hybridplan.data.synthetic import entry_crossing
    from hybridplan.viz import draw_scene, new_figure

    for entry_ids, marked in ((frozenset({2}), [(20.0, -25.0)]), (frozenset(), [])):
        ax = new_figure().subplots()
        draw_scene(ax, entry_crossing(entry_ids=entry_ids))
        lines = [ln for ln in ax.get_lines() if ln.get_label() == "entry lane (road users enter)"]
        assert [tuple(np.ravel(ln.get_xydata())) for ln in lines] == marked
