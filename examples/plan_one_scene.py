"""Plan one real CommonRoad scene with the full planner and draw it.

    python examples/plan_one_scene.py [--scenario FILE] [--index K] [--out plan.png]
"""

import argparse

from hybridplan import HybridPlanner
from hybridplan.config import default_data_dir
from hybridplan.data import load_commonroad
from hybridplan.planner import format_score_table
from hybridplan.planner_viz import save_plan_figure


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenario", default=str(default_data_dir() / "USA_US101-22_1_T-1.xml"))
    p.add_argument("--index", type=int, default=10)
    p.add_argument("--out", default="plan_one_scene.png")
    args = p.parse_args()

    scene = load_commonroad(args.scenario)[args.index]
    planner = HybridPlanner.from_config("configs/planner.yaml")
    result = planner.plan(scene)            # the planner sees scene.observation(): no ground truth
    print(format_score_table(result))
    print("plan (x m, y m, heading rad) at 0.5 s .. 4 s:")
    print(result.trajectory_xyh.round(2))
    print("wrote", save_plan_figure(scene, result, args.out, planner.static_anchors_xyh))


if __name__ == "__main__":
    main()
