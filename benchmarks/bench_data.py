"""Time to build the dataset cache of the shared CommonRoad set; samples per second; peak memory.

Usage: python benchmarks/bench_data.py [--source DIR] [--workers 2]
Prints a table and, as its last line, one JSON object of the figures.
"""

from __future__ import annotations

import argparse
import json
import resource
import sys
import tempfile
import time

from hybridplan.config import default_data_dir
from hybridplan.data.cache import SceneCache, build_cache


def _peak_rss_mb() -> float:
    own = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    children = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    return max(own, children) / 1024.0


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--source", default=str(default_data_dir()))
    p.add_argument("--workers", type=int, default=2)
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        summary = build_cache(args.source, tmp, workers=args.workers, progress=False)
        build_s = time.perf_counter() - t0
        size_mb = sum(f.stat().st_size for f in __import__("pathlib").Path(tmp).rglob("*") if f.is_file()) / 2**20
        cache = SceneCache(tmp)
        rows = cache.split("all")[::20]
        t1 = time.perf_counter()
        for row in rows:
            cache.scene(row)
        scene_ms = (time.perf_counter() - t1) / len(rows) * 1e3
    figures = {
        "build_s": round(build_s, 2), "samples": summary["samples"], "workers": args.workers,
        "samples_per_s": round(summary["samples"] / build_s, 1), "cache_mb": round(size_mb, 1),
        "scene_build_ms": round(scene_ms, 2), "peak_rss_mb": round(_peak_rss_mb(), 1),
        "files_read": summary["report"]["files_read"],
    }
    print(f"{'figure':<18}value")
    for key, value in figures.items():
        print(f"{key:<18}{value}")
    print(json.dumps(figures))
    return 0


if __name__ == "__main__":
    sys.exit(main())
