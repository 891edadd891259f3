"""Benchmark of the EPDMS scorer: 20 candidates per scene on 200 real scenes.

Times, per scene:
- cold: the full scorer with FCL collision checks (fresh per-scene context every time, so map and
  agent geometry and the reference proposals and their EP normaliser are built inside the timing),
  and the same scorer with the shapely oracle;
- warm: a second call on the same scene and candidates (context already built: what a planner pays
  for a re-check), in eval mode and in rank mode (on `scene.observation()`, as the planner calls it);
- the collision stage alone, FCL versus the oracle, on identical inputs (the decisions must agree).
Also the fraction of recorded human futures with NC = DAC = 1 (on the 200 scenes, and on the
whole test split with --human-split: by data origin, tracked by the spec's LQR and replayed
untracked, and over the futures whose recorded lateral acceleration stays within the HC bound). The last line printed is one JSON object.

    .venv/bin/python benchmarks/bench_scorer.py [--cache /tmp/cache] [--scenes 200] [--human-split]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))   # the checkout's code, not whatever hybridplan is installed

from hybridplan.config import default_data_dir  # noqa: E402
from hybridplan.scoring import EPDMScorer  # noqa: E402
from hybridplan.scoring.audit import HumanAudit  # noqa: E402
from hybridplan.scoring.oracle import ShapelyCollisionChecker  # noqa: E402

CANDIDATES = 20


def load_scenes(cache: str | None, n: int, rng) -> tuple[list, object | None]:
    if cache and (Path(cache) / "summary.json").is_file():
        from hybridplan.data.cache import SceneCache
        sc = SceneCache(cache)
        rows = sc.split("test")
        pick = rng.choice(len(rows), size=min(n, len(rows)), replace=False)
        return [sc.scene(rows[i]) for i in sorted(pick)], sc
    from hybridplan.data import load_commonroad
    files = sorted(default_data_dir().glob("*.xml"))
    scenes = []
    for f in rng.permutation(files):
        scenes.extend(load_commonroad(f)[::10])
        if len(scenes) >= n:
            break
    return scenes[:n], None


def candidates(scene, rng) -> np.ndarray:
    """The human future and perturbed copies (speed scaled, shifted sideways, rotated)."""
    human = scene.truth.ego_future_xyh
    out = [human]
    for _ in range(CANDIDATES - 1):
        p = human.copy()
        p[:, :2] *= rng.uniform(0.5, 1.3)
        p[:, 1] += rng.uniform(-2.0, 2.0) * np.linspace(0.2, 1.0, 8)
        p[:, 2] += rng.normal(0.0, 0.03)
        out.append(p)
    return np.stack(out)


def timed(fn, *args):
    t = time.perf_counter()
    out = fn(*args)
    return out, (time.perf_counter() - t) * 1e3


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--cache", default=None, help="dataset cache folder (default: load files from the data folder)")
    ap.add_argument("--scenes", type=int, default=200)
    ap.add_argument("--human-split", action="store_true", help="also score every human future of the test split")
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    scenes, cache = load_scenes(args.cache, args.scenes, rng)
    plans = [candidates(s, rng) for s in scenes]

    fcl_scorer = EPDMScorer(mode="eval", cache_size=1)
    rank_scorer = EPDMScorer(fcl_scorer.config, mode="rank", cache_size=1)
    oracle = ShapelyCollisionChecker(fcl_scorer.config.collision, fcl_scorer.config.ttc)
    oracle_scorer = EPDMScorer(fcl_scorer.config, mode="eval", collision_checker=oracle, cache_size=1)
    fcl_scorer.score(scenes[0], plans[0])  # warm caches of filter matrices
    rank_scorer.score(scenes[0].observation(), plans[0])
    t_fcl, t_oracle, t_col_fcl, t_col_oracle = [], [], [], []
    t_warm, t_rank, t_rank_warm = [], [], []
    agree = decisions = collisions = 0
    human_ok = []
    for scene, p in zip(scenes, plans):
        fcl_scorer.clear_cache()
        table, ms = timed(fcl_scorer.score, scene, p)
        t_fcl.append(ms)
        again, ms = timed(fcl_scorer.score, scene, p)
        t_warm.append(ms)
        obs = scene.observation()
        rank_scorer.clear_cache()
        _, ms = timed(rank_scorer.score, obs, p)
        t_rank.append(ms)
        _, ms = timed(rank_scorer.score, obs, p)
        t_rank_warm.append(ms)
        oracle_scorer.clear_cache()
        table_o, ms = timed(oracle_scorer.score, scene, p)
        t_oracle.append(ms)
        inp = fcl_scorer.collision_inputs(scene, p)
        ctx = fcl_scorer.context(scene)
        a, ms = timed(fcl_scorer.checker.check, inp, ctx.agent_objects)
        t_col_fcl.append(ms)
        b, ms = timed(oracle.check, inp)
        t_col_oracle.append(ms)
        same = (np.array_equal(a.first_step, b.first_step) and np.array_equal(a.kind, b.kind)
                and np.array_equal(a.nc, b.nc) and np.array_equal(a.ttc_step, b.ttc_step)
                and np.array_equal(table.epdms, table_o.epdms) and np.array_equal(table.epdms, again.epdms))
        agree += same
        decisions += 1
        collisions += int((a.first_step >= 0).sum())
        human_ok.append(table.nc[0] == 1 and table.dac[0] == 1)

    split_fraction = None
    by_origin: dict[str, list[tuple[bool, bool, bool]]] = {}
    if args.human_split and cache is not None:
        audit = HumanAudit(fcl_scorer.config)
        for r in cache.split("test"):
            c = audit.check(cache.scene(r))
            by_origin.setdefault(r.stem.split("-")[0], []).append((c.tracked_ok, c.replayed_ok, c.plausible))
        every = np.array([p for v in by_origin.values() for p in v], dtype=float)
        split_fraction, replay_fraction, split_n = float(every[:, 0].mean()), float(every[:, 1].mean()), len(every)
        plaus = every[every[:, 2] == 1]

    med = {k: float(np.median(v)) for k, v in (("fcl", t_fcl), ("oracle", t_oracle), ("col_fcl", t_col_fcl),
                                                ("col_oracle", t_col_oracle), ("warm", t_warm), ("rank", t_rank),
                                                ("rank_warm", t_rank_warm))}
    print(f"scenes: {len(scenes)}   candidates per scene: {CANDIDATES}   collisions found: {collisions}")
    print(f"{'stage':40s} {'median ms':>10s} {'p90 ms':>8s}")
    for label, key, v in (("full scorer, FCL (cold)", "fcl", t_fcl),
                          ("full scorer, FCL, warm (context built)", "warm", t_warm),
                          ("rank mode, FCL (cold)", "rank", t_rank), ("rank mode, FCL, warm", "rank_warm", t_rank_warm),
                          ("full scorer, shapely oracle", "oracle", t_oracle),
                          ("collision checks, FCL", "col_fcl", t_col_fcl),
                          ("collision checks, shapely oracle", "col_oracle", t_col_oracle)):
        print(f"{label:40s} {med[key]:10.2f} {np.percentile(v, 90):8.2f}")
    print(f"collision-check speedup (oracle / FCL): {med['col_oracle'] / med['col_fcl']:.1f}x;"
          f" full-scorer speedup: {med['oracle'] / med['fcl']:.2f}x")
    print(f"scenes where FCL and oracle agree on every decision and score: {agree}/{decisions}")
    print(f"human futures with NC = DAC = 1: {np.mean(human_ok):.3f} of {len(human_ok)} benchmark scenes"
          + (f"; {split_fraction:.3f} of {split_n} test-split samples" if split_fraction is not None else ""))
    if by_origin:
        print(f"{'test split, by origin':24s} {'samples':>8s} {'tracked':>8s} {'replayed':>9s}")
        for name, v in sorted(by_origin.items()):
            v = np.array(v, dtype=float)
            print(f"{name:24s} {len(v):8d} {v[:, 0].mean():8.3f} {v[:, 1].mean():9.3f}")
        print(f"{'all':24s} {split_n:8d} {split_fraction:8.3f} {replay_fraction:9.3f}")
        print(f"{'all, plausible futures':24s} {len(plaus):8d} {plaus[:, 0].mean():8.3f} {plaus[:, 1].mean():9.3f}"
              "   (recorded lateral acceleration within the HC bound)")
    result = {
        "fcl_ms_per_scene": round(med["fcl"], 3),
        "shapely_ms_per_scene": round(med["oracle"], 3),
        "warm_ms_per_scene": round(med["warm"], 3),
        "rank_ms_per_scene": round(med["rank"], 3),
        "rank_warm_ms_per_scene": round(med["rank_warm"], 3),
        "speedup": round(med["col_oracle"] / med["col_fcl"], 2),
        "collision_fcl_ms_per_scene": round(med["col_fcl"], 3),
        "collision_shapely_ms_per_scene": round(med["col_oracle"], 3),
        "full_scorer_speedup": round(med["oracle"] / med["fcl"], 3),
        "decisions_agree_fraction": agree / decisions,
        "human_nc_dac_ok_fraction": round(float(split_fraction if split_fraction is not None else np.mean(human_ok)), 4),
        "human_nc_dac_ok_fraction_bench_scenes": round(float(np.mean(human_ok)), 4),
        "human_nc_dac_ok_fraction_replayed": round(replay_fraction, 4) if split_fraction is not None else None,
        "human_nc_dac_ok_fraction_plausible": (round(float(plaus[:, 0].mean()), 4)
                                               if split_fraction is not None else None),
        "human_nc_dac_ok_fraction_plausible_replayed": (round(float(plaus[:, 1].mean()), 4)
                                                        if split_fraction is not None else None),
        "human_nc_dac_ok_fraction_by_origin": {k: round(float(np.mean([p[0] for p in v])), 4)
                                               for k, v in sorted(by_origin.items())} or None,
        "scenes": len(scenes),
        "candidates": CANDIDATES,
    }
    print(json.dumps(result))


if __name__ == "__main__":
    main()
