"""Train the ego-status MLP baseline and ship it as checkpoints/ego_mlp.pt.

    python scripts/train_ego_mlp.py [--data CACHE] [--out checkpoints/ego_mlp.pt] [k=v ...]

Without --data a dataset cache is built from the shared CommonRoad data under runs/cache.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from hybridplan.config import default_data_dir  # noqa: E402
from hybridplan.data.cache import build_cache  # noqa: E402
from hybridplan.model import ego_mlp  # noqa: E402
from hybridplan.model.report import write_val_report  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data")
    p.add_argument("--out", default=str(ROOT / "checkpoints" / "ego_mlp.pt"))
    p.add_argument("overrides", nargs="*")
    args = p.parse_args(argv)
    data = Path(args.data) if args.data else ROOT / "runs" / "cache"
    if not (data / "summary.json").is_file():
        build_cache(default_data_dir(), data)
    rc = ego_mlp.main(["--data", str(data), "--out", args.out,
                       "--config", str(ROOT / "configs" / "model" / "ego_mlp.yaml"), *args.overrides])
    if rc == 0:
        write_val_report(Path(args.out).parent)
    return rc


if __name__ == "__main__":
    sys.exit(main())
