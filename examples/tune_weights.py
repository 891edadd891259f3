"""Change a ranking weight of the planner and compare what it chooses on a few real scenes.

    python examples/tune_weights.py [--key ranking.EP] [--value 0.0] [--scenes 6]

The outcome is judged by the evaluation scorer (recorded futures), so a weight change shows up
as a different choice and a different EPDMS.
"""

import argparse

import numpy as np

from hybridplan import HybridPlanner
from hybridplan.config import CONFIG_DIR, default_data_dir, load_config
from hybridplan.data import load_commonroad
from hybridplan.scoring import EPDMScorer, ScoringConfig


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--key", default="ranking.EP")
    p.add_argument("--value", default="0.0")
    p.add_argument("--scenes", type=int, default=6)
    p.add_argument("--scenario", default=str(default_data_dir() / "DEU_Muc-7_1_T-1.xml"))
    args = p.parse_args()

    scenes = load_commonroad(args.scenario)
    if not scenes:
        raise SystemExit(f"{args.scenario}: no samples ({scenes.report})")
    scenes = [scenes[i] for i in np.linspace(0, len(scenes) - 1, args.scenes).astype(int)]
    base = HybridPlanner.from_config(CONFIG_DIR / "planner.yaml")
    tuned = HybridPlanner.from_config(CONFIG_DIR / "planner.yaml", overrides=[f"{args.key}={args.value}"])
    judge = EPDMScorer(load_config(ScoringConfig, CONFIG_DIR / "scoring.yaml"), mode="eval")
    print(f"{'scene':<28}{'chosen base':>12}{'chosen tuned':>13}{'EPDMS base':>11}{'EPDMS tuned':>12}")
    totals = np.zeros(2)
    for scene in scenes:
        a, b = base.plan(scene), tuned.plan(scene)
        epdms = judge.score(scene, np.stack([a.trajectory_xyh, b.trajectory_xyh])).epdms
        totals += epdms
        print(f"{scene.scene_id:<28}{a.chosen_index:>12}{b.chosen_index:>13}{epdms[0]:>11.3f}{epdms[1]:>12.3f}")
    print(f"mean EPDMS: base {totals[0] / len(scenes):.3f}, {args.key}={args.value}: {totals[1] / len(scenes):.3f}")


if __name__ == "__main__":
    main()
