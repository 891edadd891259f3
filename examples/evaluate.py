"""A small EPDMS evaluation through the Python API (the `hybridplan eval` command does the same).

    python examples/evaluate.py [--data DIR] [--samples 12] [--planners constant_velocity,pdm_closed,hybrid]
"""

import argparse
import tempfile
from pathlib import Path

from hybridplan.config import default_data_dir
from hybridplan.eval.runner import aggregate, evaluate, evenly_spread, markdown_table, open_data


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data", default=str(default_data_dir() / "DEU_Muc-7_1_T-1.xml"),
                   help="a cache folder, a CommonRoad folder or one file")
    p.add_argument("--samples", type=int, default=12)
    p.add_argument("--planners", default="constant_velocity,pdm_closed,hybrid")
    args = p.parse_args()
    planners = args.planners.split(",")
    with tempfile.TemporaryDirectory() as tmp:
        cache = open_data(args.data, Path(tmp))
        rows = evenly_spread(cache.split("all"), args.samples)
        per_sample = evaluate(cache, rows, planners, workers=1)
    print(markdown_table(aggregate(per_sample, planners)))


if __name__ == "__main__":
    main()
