"""Train the dynamic-head ablation checkpoints of Table 2 (same settings as anchdrive.yaml).

    python scripts/train_ablations.py [--data CACHE] [--runs runs] [--out checkpoints/ablation]
        [--only bev bev_objects bev_objects_map] [--epochs N] [--max-samples N]

The two ends of the table are the shipped checkpoints: no dynamic head = checkpoints/static_anchors.pt,
all four heads = checkpoints/anchdrive.pt. This script trains the three in between
(+BEV, +objects, +map), each from configs/model/anchdrive.yaml with `anchors.dynamic_heads`
overridden, and writes OUT/heads_<name>.pt (without optimizer state) and its CSV log.
`hybridplan eval --ablation heads` reads them from checkpoints/ablation/.
"""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from hybridplan.model import train  # noqa: E402
from hybridplan.model.checkpoint import export_run  # noqa: E402
from train_checkpoints import parse_training_args  # noqa: E402  (this script's folder is on sys.path)

VARIANTS = {"bev": "[bev]", "bev_objects": "[bev, objects]", "bev_objects_map": "[bev, objects, map]"}


def main(argv: list[str] | None = None) -> int:
    args, runs, out, data, extra = parse_training_args(argv, __doc__.splitlines()[0],
                                                       ROOT / "checkpoints" / "ablation", list(VARIANTS))
    out.mkdir(parents=True, exist_ok=True)
    for name in args.only:
        run = runs / f"heads_{name}"
        rc = train.main(["--config", str(ROOT / "configs" / "model" / "anchdrive.yaml"), "--data", str(data),
                         "--out", str(run), "--features", str(runs / "features"), "--no-progress", *extra,
                         f"anchors.dynamic_heads={VARIANTS[name]}", f"name=heads_{name}"])
        if rc != 0:
            return rc
        export_run(run, out / f"heads_{name}.pt")
    return 0


if __name__ == "__main__":
    sys.exit(main())
