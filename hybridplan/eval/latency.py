"""Latency of each stage of `HybridPlanner.plan()` over real scenes (`hybridplan bench`, benchmarks)."""

from __future__ import annotations

import time
from typing import Sequence

import numpy as np

from hybridplan.planner import HybridPlanner
from hybridplan.scene import Scene


def stage_latency(planner: HybridPlanner, scenes: Sequence[Scene]) -> dict[str, dict[str, float]]:
    """Median and p95 ms of each stage of `plan()` over `scenes` (one warm-up call first)."""
    planner.plan(scenes[0])
    rows = []
    for scene in scenes:
        t = time.perf_counter()
        res = planner.plan(scene)
        rows.append({**res.timings_ms, "plan": (time.perf_counter() - t) * 1e3})
    return {stage: {"median_ms": float(np.median([r[stage] for r in rows])),
                    "p95_ms": float(np.percentile([r[stage] for r in rows], 95))} for stage in rows[0]}


def stage_latency_report(data: str, n_scenes: int = 50, config=None) -> str:
    """A printable table of `stage_latency` over real scenes from `data` (a CommonRoad file or folder)."""
    from hybridplan.data import DataError
    from hybridplan.data.commonroad import spread_scenes

    scenes = spread_scenes(data, n_scenes)
    if not scenes:
        raise DataError(f"{data}: no samples to time")
    stats = stage_latency(HybridPlanner.from_config(config), scenes)
    lines = [f"{'stage':<12}{'median ms':>10}{'p95 ms':>10}   ({len(scenes)} scenes, this machine)"]
    lines += [f"{k:<12}{v['median_ms']:>10.2f}{v['p95_ms']:>10.2f}" for k, v in stats.items()]
    return "\n".join(lines)
