"""Benchmark of the EPDMS scorer: 20 candidates per scene on 200 real scenes, and the planner's rank-mode calls.

Times, per scene:
- cold: the full scorer with FCL collision checks (fresh per-scene context every time, so map and
  agent geometry and the reference proposals and their EP normaliser are built inside the timing),
  and the same scorer with the shapely oracle;
- warm: a second call on the same scene and candidates (context already built: what a planner pays
  for a re-check), in eval mode and in rank mode (on `scene.observation()`, as the planner calls it);
- the collision stage alone, FCL versus the oracle, on identical inputs (the decisions must agree);
- the planner's rank mode (`HybridPlanner.plan`): building the rank context (route, forecasts, the
  15 PDM proposals), scoring 35 candidates on it (the 20 above and the 15 proposals; the first call
  also scores the proposals for the EP normaliser), and re-checking one plan; with the robust rule's
  braking lead (the default) and without it (one future per agent: the scores of the scorer before
  the robust rule). With `--baseline DIR` (another checkout, e.g. `git worktree add /tmp/base main`)
  these planner figures are measured for both checkouts in the same run, in child processes that
  alternate round by round (`--rounds`), so that a shared machine's load falls on both alike.
Also the fraction of recorded human futures with NC = DAC = 1 (on the 200 scenes, and on the
whole test split with --human-split: by data origin, tracked by the spec's LQR and replayed
untracked, and over the futures whose recorded lateral acceleration stays within the HC bound). The last line printed is one JSON object.

    .venv/bin/python benchmarks/bench_scorer.py [--cache /tmp/cache] [--scenes 200] [--human-split]
                                                [--baseline DIR [--rounds 3]]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent


def _code_root(argv: list[str]) -> str:
    """The checkout whose `hybridplan` is imported: `--code DIR` (a baseline's child run), else this one."""
    return argv[argv.index("--code") + 1] if "--code" in argv else str(ROOT)


sys.path.insert(0, _code_root(sys.argv))   # the checkout's code, not whatever hybridplan is installed

from hybridplan.config import default_data_dir  # noqa: E402
from hybridplan.scoring import EPDMScorer, load_scoring_config  # noqa: E402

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


def clear(scorer) -> None:
    """Drop the scorer's scene contexts (a baseline checkout may predate `clear_cache`)."""
    (scorer.clear_cache if hasattr(scorer, "clear_cache") else scorer._cache.clear)()


def planner_rank_times(scenes, plans, overrides: list[str]) -> dict[str, float]:
    """Median ms per scene of what `HybridPlanner.plan` asks of the rank scorer: the context, the first
    score of 35 candidates (with the EP normaliser), a one-plan re-check."""
    config = load_scoring_config(overrides=overrides) if overrides else None
    rank = EPDMScorer(config, mode="rank", cache_size=1)
    obs = [s.observation() for s in scenes]
    rank.score(obs[0], np.concatenate([plans[0], rank.context(obs[0]).proposals.poses_xyh]))   # compile, warm
    t_ctx, t_score, t_check = [], [], []
    for o, p in zip(obs, plans):
        clear(rank)
        ctx, ms = timed(rank.context, o)
        t_ctx.append(ms)
        cands = np.concatenate([p, ctx.proposals.poses_xyh])
        _, ms = timed(rank.score, o, cands)
        t_score.append(ms)
        _, ms = timed(rank.score, o, cands[:1])
        t_check.append(ms)
    return {"context_ms": float(np.median(t_ctx)), "score35_ms": float(np.median(t_score)),
            "recheck_ms": float(np.median(t_check)),
            "total_ms": float(np.median(np.add(np.add(t_ctx, t_score), t_check)))}


PLANNER_VARIANTS = {"robust": [], "one_future": ["robust.brake_lead.enabled=false"]}
"""The planner figures measured: the default rule, and one future per agent (the old scorer's scores)."""


def planner_comparison(args) -> dict:
    """This checkout's and the baseline's planner figures, in child runs alternating round by round;
    per side and variant the round with the least total (the least contended) and every round."""
    sides = {"baseline": args.baseline, "this": str(ROOT)}
    rounds = {side: [] for side in sides}
    for _ in range(args.rounds):
        for side, code in sides.items():
            cmd = [sys.executable, str(Path(__file__).resolve()), "--planner-only", "--code", code,
                   "--scenes", str(args.scenes)] + (["--cache", args.cache] if args.cache else [])
            if side == "baseline":
                cmd.append("--baseline-child")
            out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout.strip().splitlines()[-1]
            rounds[side].append(json.loads(out))
    best = {side: {v: min((r[v] for r in rs), key=lambda f: f["total_ms"]) for v in rs[0]}
            for side, rs in rounds.items()}
    return {"best": best, "rounds": rounds}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--cache", default=None, help="dataset cache folder (default: load files from the data folder)")
    ap.add_argument("--scenes", type=int, default=200)
    ap.add_argument("--human-split", action="store_true", help="also score every human future of the test split")
    ap.add_argument("--baseline", default=None, help="another checkout: its planner figures, measured interleaved")
    ap.add_argument("--rounds", type=int, default=3, help="rounds of the interleaved planner comparison")
    ap.add_argument("--planner-only", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--baseline-child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--code", default=str(ROOT), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.planner_only:
        rng = np.random.default_rng(0)
        scenes, _ = load_scenes(args.cache, args.scenes, rng)
        plans = [candidates(s, rng) for s in scenes]
        # a baseline from before the robust rule knows no `robust` key: one future per agent
        variants = {"one_future": []} if args.baseline_child else PLANNER_VARIANTS
        print(json.dumps({v: planner_rank_times(scenes, plans, ov) for v, ov in variants.items()}))
        return
    rng = np.random.default_rng(0)
    scenes, cache = load_scenes(args.cache, args.scenes, rng)
    plans = [candidates(s, rng) for s in scenes]

    from hybridplan.scoring.audit import HumanAudit
    from hybridplan.scoring.oracle import ShapelyCollisionChecker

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
    if args.baseline:
        comparison = planner_comparison(args)
        planner = comparison["best"]["this"]
    else:
        comparison = None
        planner = {v: planner_rank_times(scenes, plans, ov) for v, ov in PLANNER_VARIANTS.items()}
    print(f"planner's rank mode, median ms per scene ({len(scenes)} scenes, 35 candidates)"
          + (f", best of {args.rounds} interleaved rounds against {args.baseline}" if comparison else ""))
    print(f"{'':34s} {'context':>8s} {'score 35':>9s} {'re-check':>9s} {'total':>8s}")
    rows = [(f"this: {v}", f) for v, f in planner.items()]
    if comparison:
        rows += [(f"baseline: {v}", f) for v, f in comparison["best"]["baseline"].items()]
    for label, f in rows:
        print(f"{label:34s} {f['context_ms']:8.2f} {f['score35_ms']:9.2f} {f['recheck_ms']:9.2f} {f['total_ms']:8.2f}")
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
        "planner_rank_ms": {v: {k: round(x, 3) for k, x in f.items()} for v, f in planner.items()},
        "baseline_planner_rank_ms": ({v: {k: round(x, 3) for k, x in f.items()}
                                      for v, f in comparison["best"]["baseline"].items()} if comparison else None),
        "planner_rank_rounds": comparison["rounds"] if comparison else None,
    }
    print(json.dumps(result))


if __name__ == "__main__":
    main()
