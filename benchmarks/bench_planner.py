"""Latency of `HybridPlanner.plan()` per scene and per stage on real scenes, beside `pdm_closed` planning
the same scenes in the same run (interleaved scene by scene).

Usage: python benchmarks/bench_planner.py [--scenes 200] [--data DIR] [--config FILE]
Prints a table and, as its last line, one JSON object (plan_ms_median, plan_ms_p95, pdm_closed_ms_median,
stages, smoothing_skipped: plans whose raw winner needed no smoothing). These plans get no previous plan,
so EC passes and more winners skip the smoother than in closed-loop replanning (`hybridplan eval` counts
them). Each scene is then planned again as when replanning, with a previous plan (its own first plan moved
0.5 s back: the t0 pose and its first seven poses), so EC is ranked and the previous plan's continuations
join the pool (plan_with_previous_ms_median / _p95); a deep copy of the scene, so nothing the first plan
built for it is reused.
Target (issue #14): plan() median ≤ 10 ms, p95 ≤ 20 ms on an idle machine, 1 torch thread.
"""

from __future__ import annotations

import argparse
import copy
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from hybridplan.config import default_data_dir
from hybridplan.data.commonroad import spread_scenes
from hybridplan.planner import HybridPlanner
from hybridplan.scoring.pdm import PDMClosedPlanner


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenes", type=int, default=200)
    p.add_argument("--data", default=str(default_data_dir()))
    p.add_argument("--config", default=None)
    args = p.parse_args()
    scenes = [s.observation() for s in spread_scenes(args.data, args.scenes)]
    planner = HybridPlanner.from_config(args.config)          # sets its torch threads (1 by default)
    pdm = PDMClosedPlanner(planner.scorer.config)
    first = planner.plan(scenes[0])
    for _ in range(2):  # traced on the second call of each input shape (a previous plan adds candidates)
        planner.plan(scenes[0], previous_xyh=_moved_back(scenes[0], first.trajectory_xyh))
    pdm.plan(scenes[0])
    rows, pdm_ms, skipped, with_previous_ms = [], [], 0, []
    for scene in scenes:
        t = time.perf_counter()
        res = planner.plan(scene)
        rows.append({**res.timings_ms, "plan": (time.perf_counter() - t) * 1e3})
        skipped += any(f.startswith("smoothing_skipped") for f in res.fallbacks)
        previous, fresh = _moved_back(scene, res.trajectory_xyh), copy.deepcopy(scene)  # no cached context
        t = time.perf_counter()
        planner.plan(fresh, previous_xyh=previous)
        with_previous_ms.append((time.perf_counter() - t) * 1e3)
        t = time.perf_counter()
        pdm.plan(scene)
        pdm_ms.append((time.perf_counter() - t) * 1e3)
    stats = {k: {"median_ms": float(np.median([r[k] for r in rows])),
                 "p95_ms": float(np.percentile([r[k] for r in rows], 95))} for k in rows[0]}
    print(f"{len(scenes)} real scenes, torch threads {torch.get_num_threads()}")
    print(f"{'stage':<12}{'median ms':>10}{'p95 ms':>10}")
    for stage, v in stats.items():
        print(f"{stage:<12}{v['median_ms']:>10.2f}{v['p95_ms']:>10.2f}")
    print(f"{'pdm_closed':<12}{np.median(pdm_ms):>10.2f}{np.percentile(pdm_ms, 95):>10.2f}   (same scenes, interleaved)")
    print(f"{'with previous':<14}{np.median(with_previous_ms):>8.2f}{np.percentile(with_previous_ms, 95):>10.2f}   "
          f"(plan() given a previous plan, as when replanning)")
    print(f"smoothing skipped (the raw winner passes HC and EC; no previous plan is given, so EC passes): "
          f"{skipped} of {len(scenes)}")
    out = {"scenes": len(scenes), "plan_ms_median": round(stats["plan"]["median_ms"], 2),
           "plan_ms_p95": round(stats["plan"]["p95_ms"], 2),
           "plan_with_previous_ms_median": round(float(np.median(with_previous_ms)), 2),
           "plan_with_previous_ms_p95": round(float(np.percentile(with_previous_ms, 95)), 2),
           "pdm_closed_ms_median": round(float(np.median(pdm_ms)), 2),
           "pdm_closed_ms_p95": round(float(np.percentile(pdm_ms, 95)), 2), "smoothing_skipped": skipped,
           "stages": {k: {m: round(x, 2) for m, x in v.items()} for k, v in stats.items() if k != "plan"}}
    print(json.dumps(out))
    return 0


def _moved_back(scene, plan_xyh: np.ndarray) -> np.ndarray:
    """A previous plan for timing: this plan moved 0.5 s back (the t0 pose, then its first seven poses)."""
    t0 = [*scene.ego.history_xy_m[-1], scene.ego.history_heading_rad[-1]]
    return np.vstack([t0, plan_xyh[:-1]])


if __name__ == "__main__":
    sys.exit(main())
