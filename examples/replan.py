"""Replan along one recorded drive at 2 Hz, handing each plan to the next call.

    python examples/replan.py [--scenario FILE] [--steps 8]

Each call gets the plan made 0.5 s earlier (`previous_xyh`, moved into the new ego frame with
`Scene.from_frame_of`), so the ranking scores EC (consistency between frames) against it and the
previous plan's continuations join the candidates. Prints, for each step, the winner's source, its
rank-mode EC and EPDMS, and whether it was smoothed.
"""

import argparse
from collections import Counter

from hybridplan import HybridPlanner
from hybridplan.config import default_data_dir
from hybridplan.data import load_commonroad
from hybridplan.scene import DT_S

REPLAN_S = 0.5


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenario", default=str(default_data_dir() / "USA_US101-22_1_T-1.xml"))
    p.add_argument("--steps", type=int, default=8)
    args = p.parse_args()

    scenes = load_commonroad(args.scenario, {"stride_s": REPLAN_S})
    ego = Counter(s.ego_track_id for s in scenes).most_common(1)[0][0]   # the longest recorded drive
    drive = sorted((s for s in scenes if s.ego_track_id == ego), key=lambda s: s.t0_step)[:args.steps]
    planner = HybridPlanner.from_config("configs/planner.yaml")
    before, plan = None, None
    for scene in drive:
        follows = before is not None and scene.t0_step - before.t0_step == round(REPLAN_S / DT_S)
        previous = scene.from_frame_of(before, plan) if follows else None
        result = planner.plan(scene, previous_xyh=previous)   # the planner sees scene.observation()
        k = result.chosen_index
        print(f"ego {ego} t0 step {scene.t0_step:4d}: chose {result.anchor_source[k]:<10} "
              f"EC {result.sub_scores['EC'][k]:.0f} EPDMS {result.sub_scores['EPDMS'][k]:.2f} "
              f"smoothed {result.smoothed}" + ("" if follows else "  (no previous plan)"))
        before, plan = scene, result.trajectory_xyh


if __name__ == "__main__":
    main()
