"""Time to build the dataset cache of the shared CommonRoad and SinD folders; scene rebuild time; memory.

Usage: python benchmarks/bench_data.py [--source DIR [DIR ...]] [--workers 2]
Prints the build summary (samples per family and split) and, as its last line, one JSON object of
the figures.
"""

from __future__ import annotations

import argparse
import json
import resource
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from hybridplan.config import default_data_dir  # noqa: E402
from hybridplan.data.cache import SceneCache, build_cache, format_summary  # noqa: E402


def _peak_rss_mb() -> float:
    own = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    children = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    return max(own, children) / 1024.0


def _default_sources() -> list[str]:
    cr = default_data_dir()
    return [str(p) for p in (cr, cr.parent / "sind") if p.is_dir()]


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--source", nargs="+", default=_default_sources())
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--every", type=int, default=20, help="rebuild every n-th sample of each family for the timing")
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        summary = build_cache(args.source, tmp, workers=args.workers, progress=False)
        build_s = time.perf_counter() - t0
        size_mb = sum(f.stat().st_size for f in Path(tmp).rglob("*") if f.is_file()) / 2**20
        cache = SceneCache(tmp, max_records=10_000)
        scene_ms = {}
        for family in summary["samples_per_family"]:
            rows = [r for r in cache.split("all") if r.family == family][:: args.every]
            for row in rows:  # records loaded and their lookups derived first: the figure is the rebuild
                cache.scene(row)
            t1 = time.perf_counter()
            for row in rows:
                cache.scene(row)
            scene_ms[family] = round((time.perf_counter() - t1) / max(1, len(rows)) * 1e3, 2)
    print(format_summary(summary))
    figures = {
        "build_s": round(build_s, 1), "samples": summary["samples"], "workers": args.workers,
        "samples_per_family": {f: c["all"] for f, c in summary["samples_per_family"].items()},
        "red_or_yellow_ahead": {f: c["all"] for f, c in summary["red_or_yellow_ahead_per_family"].items()},
        "cache_mb": round(size_mb, 1), "scene_build_ms": scene_ms, "peak_rss_mb": round(_peak_rss_mb(), 1),
        "files_read": summary["report"]["files_read"], "records": summary["report"]["records"],
    }
    print(f"{'figure':<22}value")
    for key, value in figures.items():
        print(f"{key:<22}{value}")
    print(json.dumps(figures))
    return 0


if __name__ == "__main__":
    sys.exit(main())
