"""Where recorded human futures fail NC or DAC on the test split, and why: plots and counts.

Each human future is scored tracked by the spec's LQR and replayed untracked
(`hybridplan.scoring.audit.HumanAudit`): a sample that fails only when tracked is a tracking
failure, one that fails replayed too a map or box failure. Prints counts by data origin and cause, and writes one figure per cause
with up to four examples from different maps (the ego box drawn at the first failing state).

    .venv/bin/python scripts/plot_human_failures.py --cache /tmp/cache [--out docs/figures]
"""

from __future__ import annotations

import argparse
from collections import Counter

import numpy as np
from matplotlib.patches import Polygon as MplPolygon

from hybridplan.data.cache import SceneCache
from hybridplan.scoring.audit import HumanAudit
from hybridplan.geometry import box_corners
from hybridplan.viz import auto_view, draw_scene, new_figure, save_figure


def _first_failure(table) -> int:
    bad = table.non_drivable[0].copy()
    step = table.collisions.first_step[0]
    if table.nc[0] < 1 and (step >= 0).any():
        bad[int(step[step >= 0].min())] = True
    return int(np.argmax(bad)) if bad.any() else 0


def _draw(ax, scene, tracked, replayed):
    draw_scene(ax, scene, view_m=auto_view(scene, [tracked.states.xy_m[0]]))
    ax.plot(*replayed.states.xy_m[0].T, color="tab:green", lw=1.2, zorder=9, label="replayed")
    ax.plot(*tracked.states.xy_m[0].T, color="tab:red", lw=1.2, zorder=9, label="LQR-tracked")
    for table, color in ((tracked, "tab:red"), (replayed, "tab:green")):
        if table.nc[0] * table.dac[0] < 1:
            k = _first_failure(table)
            c = box_corners(table.states.xy_m[0, k], table.states.heading_rad[0, k], scene.ego.length_m,
                            scene.ego.width_m)
            ax.add_patch(MplPolygon(c, closed=True, fill=False, edgecolor=color, lw=1.5, zorder=10))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cache", required=True, help="dataset cache folder (hybridplan data build)")
    ap.add_argument("--split", default="test")
    ap.add_argument("--out", default="docs/figures")
    args = ap.parse_args()
    cache = SceneCache(args.cache)
    audit = HumanAudit()
    counts: Counter = Counter()
    examples: dict[str, list] = {"tracking": [], "map_or_box": []}
    rows = cache.split(args.split)
    for row in rows:
        scene = cache.scene(row)
        check = audit.check(scene)
        tracked, replayed = check.tracked, check.replayed
        origin = row.stem.split("-")[0]
        counts[(origin, "samples")] += 1
        if check.tracked_ok:
            continue
        cause = "tracking" if check.replayed_ok else "map_or_box"
        counts[(origin, cause)] += 1
        seen = {e[0].map_name for e in examples[cause]}
        if len(examples[cause]) < 4 and row.map_name not in seen:
            examples[cause].append((row, scene, tracked, replayed))
    origins = sorted({o for o, _ in counts})
    print(f"{'origin':12s} {'samples':>8s} {'ok':>7s} {'tracking':>9s} {'map/box':>8s}")
    for o in origins + ["all"]:
        pick = origins if o == "all" else [o]
        n = sum(counts[(p, "samples")] for p in pick)
        tr = sum(counts[(p, "tracking")] for p in pick)
        mb = sum(counts[(p, "map_or_box")] for p in pick)
        print(f"{o:12s} {n:8d} {1 - (tr + mb) / n:7.3f} {tr / n:9.3f} {mb / n:8.3f}")
    for cause, picks in examples.items():
        if not picks:
            continue
        fig = new_figure(figsize=(12, 10))
        axes = fig.subplots(2, 2)
        for ax, (row, scene, tracked, replayed) in zip(axes.flat, picks):
            _draw(ax, scene, tracked, replayed)
            ax.set_title(f"{row.stem} t0 step {row.t0_step}: NC {tracked.nc[0]:g} DAC {tracked.dac[0]:g} tracked, "
                         f"NC {replayed.nc[0]:g} DAC {replayed.dac[0]:g} replayed", fontsize=8)
        for ax in list(axes.flat)[len(picks):]:
            ax.axis("off")
        axes.flat[0].legend(loc="upper right", fontsize=7)
        print("wrote", save_figure(fig, f"{args.out}/human_failures_{cause}.png"))


if __name__ == "__main__":
    main()
