"""AnchDrive inference benchmark on CPU: parameters, ms per scene (batch 1 and 64, 1–5 DDIM steps, the
planner's model stage traced and eager), feature extraction ms, peak memory, the inference noise in metres per pose, and with a dataset cache the val figures of the top mode (FDE, jerk
proxy, how often it is the oracle mode) and min-over-modes FDE. Last line: one JSON object.

    python benchmarks/bench_model.py [--checkpoint checkpoints/anchdrive.pt] [--repeats 50]
        [--data CACHE] [--val-samples 1000]

Batch 1 runs on one thread (the planner shares the CPU); batch 64 on --threads (default 1). Scenes come from
two small CommonRoad files of the shared data. Without the checkpoint an untrained model of
configs/model/anchdrive.yaml is timed (same architecture, same cost).
"""

from __future__ import annotations

import argparse
import json
import resource
import sys
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from hybridplan.config import default_data_dir  # noqa: E402
from hybridplan.data import load_commonroad  # noqa: E402
from hybridplan.model import AnchDrivePolicy  # noqa: E402
from hybridplan.model.features import collate  # noqa: E402

FILES = ("DEU_Muc-14_1_T-1.xml", "DEU_Muc-15_1_T-1.xml")


def _ms(fn, repeats: int, warmup: int = 5) -> float:
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return 1e3 * float(np.median(times))


def _ms_interleaved(fns, repeats: int, warmup: int = 3) -> list[float]:
    """Median ms of each callable (given the repeat index), timed in turn so load hits all alike."""
    for i in range(warmup):
        for fn in fns:
            fn(i)
    times = [[] for _ in fns]
    for i in range(repeats):
        for fn, out in zip(fns, times):
            t = time.perf_counter()
            fn(i)
            out.append(time.perf_counter() - t)
    return [1e3 * float(np.median(t)) for t in times]


def _with_steps(policy: AnchDrivePolicy, steps: int, fn):
    """`fn` run with the policy at `steps` DDIM steps (restored after)."""
    def run(i):
        default, policy.denoising_steps = policy.denoising_steps, steps
        try:
            return fn(i)
        finally:
            policy.denoising_steps = default
    return run


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--checkpoint", default=str(ROOT / "checkpoints" / "anchdrive.pt"))
    p.add_argument("--repeats", type=int, default=50)
    p.add_argument("--threads", type=int, default=1, help="threads for the batch-64 runs (1: on a shared CPU more threads oversubscribe)")
    p.add_argument("--data", help="dataset cache (hybridplan data build) for the val figures; without it they are null")
    p.add_argument("--val-samples", type=int, default=1000, help="val samples, evenly spread over the split")
    args = p.parse_args(argv)
    ck = Path(args.checkpoint)
    if ck.is_file():
        policy = AnchDrivePolicy.from_checkpoint(ck)
        source = ck.name
    else:
        policy = AnchDrivePolicy.from_config(ROOT / "configs" / "model" / "anchdrive.yaml")
        source = "untrained anchdrive.yaml"
    scenes = [s.observation() for f in FILES for s in load_commonroad(default_data_dir() / f)]
    scenes = (scenes * (64 // len(scenes) + 1))[:64]
    params = sum(p.numel() for p in policy.net.parameters())
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss

    torch.set_num_threads(1)
    it = iter(range(10 ** 9))
    feat_ms = _ms(lambda: policy.features(scenes[next(it) % 64]), args.repeats * 4)
    rule_ms = _ms(lambda: policy.features.rule_forecasts(scenes[next(it) % 64]), args.repeats * 4)
    batch1 = policy._batch(scenes[:1])
    rows = []
    default_steps = policy.denoising_steps
    with torch.inference_mode():
        noise1 = policy.noise(scenes[:1])
        for steps in range(1, 6):
            net_ms = _ms(lambda: policy._call("sample", batch1, steps, noise1, max(steps, policy.inference_t)),
                         args.repeats)
            policy.denoising_steps = steps
            policy.inference_t = max(steps, policy.inference_t)
            total_ms = _ms(lambda: policy.propose(scenes[next(it) % 64]), args.repeats)
            rows.append((steps, net_ms, total_ms))
        policy.denoising_steps, policy.inference_t = default_steps, policy.config.diffusion.inference_t
        extra = policy.static_anchors_xyh      # 16 other candidates, as the planner's 15 PDM + brake
        # the planner's rank context forecasts every agent with the model's rule before the model stage
        rule = [policy.features.rule.forecast(s.agents, map_data=s.map) for s in scenes]
        eager = AnchDrivePolicy(policy.net, denoising_steps=policy.denoising_steps, trace=False)
        b1, b1_no_fc, plan_now, plan_eager = _ms_interleaved([
            lambda i: policy.propose(scenes[i % 64]),
            lambda i: policy.run([scenes[i % 64]], forecasts=False),
            _with_steps(policy, 1, lambda i: policy.run([scenes[i % 64]], forecasts=False, extra_xyh=[extra],
                                                        rule_tracks=[rule[i % 64]])),
            _with_steps(eager, 1, lambda i: eager.run([scenes[i % 64]], forecasts=False, extra_xyh=[extra],
                                                      rule_tracks=[rule[i % 64]]))],
            args.repeats)
        torch.set_num_threads(args.threads)
        batch64 = policy._batch(scenes)
        noise64 = policy.noise(scenes)
        net64 = _ms(lambda: policy._call("sample", batch64, default_steps, noise64, policy.inference_t),
                    max(5, args.repeats // 5), warmup=2)
        total64 = _ms(lambda: policy.propose_batch(scenes), max(5, args.repeats // 5), warmup=2)
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    val = _val_figures(policy, args.data, args.val_samples) if args.data else {}

    print(f"AnchDrive inference on CPU ({source}; {params} parameters; torch {torch.__version__})")
    print(f"feature extraction (raster + tokens), 1 thread: {feat_ms:.2f} ms per scene; the agents' "
          f"lane-following rule forecasts (the forecast head's base): {rule_ms:.2f} ms per scene")
    print(f"{'steps':>5} | {'network ms (b1)':>15} | {'propose ms incl. features (b1)':>30}")
    for steps, net_ms, total_ms in rows:
        print(f"{steps:>5} | {net_ms:>15.2f} | {total_ms:>30.2f}")
    print(f"batch 64, 2 steps, {args.threads} threads: network {net64 / 64:.2f} ms per scene, "
          f"propose incl. features {total64 / 64:.2f} ms per scene")
    print(f"peak RSS {peak_mb:.0f} MB (at start of timing {rss0 / 1024:.0f} MB)")
    print(f"default ({default_steps} steps from t = {policy.inference_t}): {b1:.2f} ms per scene at batch 1; "
          f"{b1_no_fc:.2f} ms without the forecasts' conversion to agent tracks (the planner's default, "
          "learned.forecasts: false), interleaved")
    print(f"the planner's model stage (1 step, no forecast conversion, 16 other candidates' learned sub-scores "
          f"in the pass, the rule forecasts from the rank context): {plan_now:.2f} ms traced (shipped), {plan_eager:.2f} ms eager, interleaved")
    noise_m = {str(t): round(policy.net.inference_noise_m(t), 3) for t in (0, 2, 4, 8, 16, 50)}
    print(f"inference noise, RMS m per pose about the anchor, by t: {noise_m}")
    if val:
        print(f"val ({val['val_samples']} samples): top-mode FDE {val['val_top_fde_m']:.2f} m, min FDE "
              f"{val['val_min_fde_m']:.2f} m, top mode = oracle {100 * val['top_is_oracle_fraction']:.1f} %, "
              f"jerk proxy {val['jerk_proxy_top']:.2f} m/s³ (human futures {val['jerk_proxy_human']:.2f})")
    print(json.dumps({"params": params, "ms_batch1": round(b1, 3), "ms_batch1_without_forecasts": round(b1_no_fc, 3),
                      "ms_planner_model_stage": round(plan_now, 3), "ms_planner_model_stage_eager": round(plan_eager, 3),
                      "ms_batch1_network": round(rows[default_steps - 1][1], 3),
                      "ms_per_scene_batch64": round(total64 / 64, 3),
                      "ms_per_scene_batch64_network": round(net64 / 64, 3), "ms_features": round(feat_ms, 3),
                      "ms_rule_forecasts": round(rule_ms, 3),
                      "ms_batch1_by_steps": {str(s): round(t, 3) for s, _, t in rows},
                      "peak_rss_mb": round(peak_mb, 1), "checkpoint": source,
                      "inference_t": policy.inference_t, "inference_noise_m_by_t": noise_m,
                      **{k: val.get(k) for k in ("jerk_proxy_top", "jerk_proxy_human", "val_top_fde_m",
                                                 "val_min_fde_m",
                                                 "top_is_oracle_fraction", "val_samples")}}))
    return 0


def _val_figures(policy: AnchDrivePolicy, data: str, n: int) -> dict:
    """Top-mode FDE, min FDE, oracle fraction and jerk proxy on evenly spread val samples (one thread)."""
    from hybridplan.data.cache import SceneCache
    from hybridplan.model.metrics import jerk_proxy
    from hybridplan.model.train import evaluate

    cache = SceneCache(data)
    rows = cache.split("val")
    rows = rows[:: max(1, len(rows) // n)][:n]
    scenes = [cache.scene(r) for r in rows]
    fx = policy.features
    batch = {**collate([fx(s.observation()) for s in scenes], [fx.targets(s) for s in scenes]),
             **policy._batch(scenes)}
    m = evaluate(policy.net, batch, policy.device, policy.denoising_steps, policy.seed)
    human = float(jerk_proxy(batch["future_xyh"][..., :2].float()))
    return {"jerk_proxy_top": round(m["jerk_proxy_top"], 3), "jerk_proxy_human": round(human, 3),
            "val_top_fde_m": round(m["fde_m"], 3),
            "val_min_fde_m": round(m["min_fde_m"], 3), "top_is_oracle_fraction": round(m["top_is_oracle"], 4),
            "val_samples": len(rows)}


if __name__ == "__main__":
    sys.exit(main())
