"""Figure 2 views for evaluated samples: the worst-scoring ones of the full planner plus a spread."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hybridplan.data.cache import SceneCache
from hybridplan.eval.subsets import sample_id


def pick_samples(per_sample: list[dict], n: int, planner: str = "hybrid") -> list[str]:
    """Half the worst EPDMS of `planner` (or of the first planner), half evenly spread."""
    names = [r["planner"] for r in per_sample]
    target = planner if planner in names else names[0]
    mine = [r for r in per_sample if r["planner"] == target]
    worst = [r["sample"] for r in sorted(mine, key=lambda r: (r["EPDMS"], r["sample"]))[: (n + 1) // 2]]
    rest = [r["sample"] for r in mine if r["sample"] not in worst]
    spread = [rest[i] for i in np.unique(np.linspace(0, len(rest) - 1, n - len(worst)).round().astype(int))] \
        if rest and n > len(worst) else []
    return worst + spread


def save_eval_figures(cache: SceneCache, per_sample: list[dict], n: int, out: Path,
                      planner_config: str | None = None) -> list[Path]:
    from hybridplan.planner import HybridPlanner
    from hybridplan.planner_viz import save_plan_figure

    planner = HybridPlanner.from_config(planner_config)
    epdms = {r["sample"]: r["EPDMS"] for r in per_sample if r["planner"] == "hybrid"}
    rows = {sample_id(r): r for r in cache.rows}
    paths = []
    for k, sample in enumerate(pick_samples(per_sample, n)):
        row = rows[sample]
        scene = cache.scene(row)
        result = planner.plan(scene)
        tag = f"{k:02d}_{row.stem}_{row.ego_id}_{row.t0_step}"
        if sample in epdms:
            tag += f"_epdms{epdms[sample]:.2f}"
        paths.append(save_plan_figure(scene, result, out / f"{tag}.png", planner.static_anchors_xyh))
    return paths
