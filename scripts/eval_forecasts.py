"""Agent forecasts on a split: the model's forecast head against constant velocity and the lane-following rule.

    python scripts/eval_forecasts.py --data CACHE [--checkpoint checkpoints/anchdrive.pt] [--split val]
        [--max-samples N] [--out runs/forecasts.json]

For every sample, the agents in the model's object slots (the nearest `max_objects`) with a recorded future
are compared at the 8 pose times (0.5 .. 4 s, recorded poses only): ADE / FDE of the single forecast (k = 1:
mode 0, trained as the conditional median) and minADE / minFDE over the k = 6 modes of the learned forecast,
and the single future of constant velocity, of the rank scorer's lane-following forecaster
(`scoring.forecast.LaneFollowingForecaster` as `configs/scoring.yaml` sets it: the braking seen at t0 kept
for 2 s) and of the same rule at the t0 speed (`lane_following_t0_speed`). FDE is at the last recorded pose.
Results per agent type; the last line printed is one JSON object.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from hybridplan.data.cache import SceneCache  # noqa: E402
from hybridplan.model import AnchDrivePolicy  # noqa: E402
from hybridplan.scene import AgentType  # noqa: E402
from hybridplan.scoring import load_scoring_config  # noqa: E402
from hybridplan.scoring.forecast import ConstantVelocityForecaster  # noqa: E402
from hybridplan.scoring.forecast import LaneFollowingForecaster  # noqa: E402

POSE_STEPS = np.arange(5, 41, 5)


def _errors(pred_xy: np.ndarray, gt_xy: np.ndarray, valid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """ADE and FDE (K,) of K futures (K, 8, 2) against one recorded future (8, 2) with a validity mask (8,)."""
    err = np.linalg.norm(pred_xy - gt_xy[None], axis=-1)
    last = int(np.nonzero(valid)[0][-1])
    return err[:, valid].mean(axis=1), err[:, last]


def evaluate(policy: AnchDrivePolicy, cache: SceneCache, rows, batch: int = 32) -> dict:
    cv = ConstantVelocityForecaster()
    lane = LaneFollowingForecaster.from_config(load_scoring_config().forecast)
    lane_t0 = LaneFollowingForecaster.from_config(load_scoring_config(overrides=["forecast.accel_gain=0"]).forecast)
    sums: dict[str, dict[str, float]] = defaultdict(lambda: defaultdict(float))
    for i in range(0, len(rows), batch):
        scenes = [cache.scene(r) for r in rows[i:i + batch]]
        with torch.inference_mode():
            proposals = policy.propose_batch([s.observation() for s in scenes])
        for scene, props in zip(scenes, proposals):
            fc = props.forecast
            if fc is None or not len(fc.agent_rows):
                continue
            truth = scene.require_truth().agent_futures
            obs = scene.observation()
            rule = {"constant_velocity": cv.forecast(obs.agents),
                    "lane_following": lane.forecast(obs.agents, map_data=obs.map),
                    "lane_following_t0_speed": lane_t0.forecast(obs.agents, map_data=obs.map)}
            for slot, row in enumerate(fc.agent_rows):
                valid = truth.valid[row, POSE_STEPS]
                if not valid.any():
                    continue
                gt = truth.xy_m[row, POSE_STEPS]
                kind = AgentType(int(scene.agents.type[row])).name.lower()
                modes = fc.xy_m[slot][:, POSE_STEPS]
                ade, fde = _errors(modes, gt, valid)
                out = {"learned_k1": (ade[0], fde[0]), "learned_k6": (ade.min(), fde.min())}
                for name, tracks in rule.items():
                    a, f = _errors(tracks.xy_m[row, POSE_STEPS][None], gt, valid)
                    out[name] = (a[0], f[0])
                for key in (kind, "all"):
                    sums[key]["count"] += 1
                    for name, (a, f) in out.items():
                        sums[key][f"{name}_ade_m"] += a
                        sums[key][f"{name}_fde_m"] += f
    return {kind: {k: (round(v / s["count"], 3) if k != "count" else int(v)) for k, v in s.items()}
            for kind, s in sums.items()}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data", required=True, help="dataset cache folder")
    p.add_argument("--checkpoint", default=str(ROOT / "checkpoints" / "anchdrive.pt"))
    p.add_argument("--split", default="val")
    p.add_argument("--max-samples", type=int, default=2000)
    p.add_argument("--out", help="write the JSON here too")
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    cache = SceneCache(args.data)
    rows = cache.split(args.split)
    step = max(1, len(rows) // args.max_samples)
    rows = rows[::step][: args.max_samples]
    result = evaluate(AnchDrivePolicy.from_checkpoint(args.checkpoint), cache, rows)
    names = ("learned_k1", "learned_k6", "constant_velocity", "lane_following", "lane_following_t0_speed")
    print(f"{'type':<12}{'agents':>8}" + "".join(f"{n + ' ADE/FDE':>34}" for n in names))
    for kind, m in sorted(result.items(), key=lambda kv: -kv[1]["count"]):
        print(f"{kind:<12}{m['count']:>8}" + "".join(f"{m[n + '_ade_m']:>17.2f}{m[n + '_fde_m']:>17.2f}"
                                                   for n in names))
    summary = {"split": args.split, "samples": len(rows), "checkpoint": Path(args.checkpoint).name, "by_type": result}
    if args.out:
        Path(args.out).write_text(json.dumps(summary, indent=1))
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
