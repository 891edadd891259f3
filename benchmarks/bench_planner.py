"""Latency of `HybridPlanner.plan()` per scene and per stage on real scenes.

Usage: python benchmarks/bench_planner.py [--scenes 200] [--data DIR] [--config FILE]
Prints a table and, as its last line, one JSON object of the figures. Target: median ≤ 20 ms.
"""

from __future__ import annotations

import argparse
import json
import sys

import torch

from hybridplan.config import default_data_dir
from hybridplan.data.commonroad import spread_scenes
from hybridplan.eval.latency import stage_latency
from hybridplan.planner import HybridPlanner


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenes", type=int, default=200)
    p.add_argument("--data", default=str(default_data_dir()))
    p.add_argument("--config", default=None)
    p.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's choice)")
    args = p.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    scenes = spread_scenes(args.data, args.scenes)
    planner = HybridPlanner.from_config(args.config)
    stats = stage_latency(planner, scenes)
    print(f"{len(scenes)} real scenes, torch threads {torch.get_num_threads()}")
    print(f"{'stage':<12}{'median ms':>10}{'p95 ms':>10}")
    for stage, v in stats.items():
        print(f"{stage:<12}{v['median_ms']:>10.2f}{v['p95_ms']:>10.2f}")
    out = {"scenes": len(scenes), "plan_ms_median": round(stats["plan"]["median_ms"], 2),
           "plan_ms_p95": round(stats["plan"]["p95_ms"], 2),
           "stages": {k: {m: round(x, 2) for m, x in v.items()} for k, v in stats.items() if k != "plan"}}
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
