"""Reproduce the shipped checkpoints: AnchDrive, the static-anchors-only baseline and the ego MLP.

    python scripts/train_checkpoints.py [--data CACHE] [--runs runs] [--out checkpoints]
        [--only anchdrive static_anchors ego_mlp] [--epochs N] [--max-samples N]

Without --data a dataset cache is built from the shared CommonRoad data under RUNS/cache.
Each model trains in RUNS/<name>; its checkpoint (without optimizer state), config and CSV log
are copied to OUT, and OUT/VAL_METRICS.md is rewritten from the stored val metrics.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import torch
import yaml

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from hybridplan.config import default_data_dir  # noqa: E402
from hybridplan.data.cache import build_cache  # noqa: E402
from hybridplan.model import train  # noqa: E402
from hybridplan.model.checkpoint import export_run  # noqa: E402
from hybridplan.model.report import write_val_report  # noqa: E402

VARIANTS = ("anchdrive", "static_anchors")


def ship(run_dir: Path, out: Path, name: str) -> None:
    path = export_run(run_dir, out / f"{name}.pt")
    ck = torch.load(path, map_location="cpu", weights_only=True)
    (out / f"{name}.yaml").write_text(yaml.safe_dump(json.loads(ck["config_json"]), sort_keys=False))


def parse_training_args(argv, description: str, default_out: Path, variants: list[str]):
    """The arguments both training scripts take: (args, runs dir, out dir, dataset cache, extra `train` args).
    The cache is built from the shared data under RUNS/cache when --data is not given."""
    p = argparse.ArgumentParser(description=description)
    p.add_argument("--data", help="dataset cache folder (built under RUNS/cache when absent)")
    p.add_argument("--runs", default=str(ROOT / "runs"))
    p.add_argument("--out", default=str(default_out))
    p.add_argument("--only", nargs="+", choices=variants, default=list(variants))
    p.add_argument("--epochs", type=int)
    p.add_argument("--max-samples", type=int)
    args = p.parse_args(argv)
    runs, out = Path(args.runs), Path(args.out)
    data = Path(args.data) if args.data else runs / "cache"
    if not (data / "summary.json").is_file():
        build_cache(default_data_dir(), data)
    extra = []
    if args.epochs:
        extra += ["--epochs", str(args.epochs)]
    if args.max_samples:
        extra += ["--max-samples", str(args.max_samples)]
    return args, runs, out, data, extra


def main(argv: list[str] | None = None) -> int:
    args, runs, out, data, extra = parse_training_args(argv, __doc__.splitlines()[0], ROOT / "checkpoints",
                                                       [*VARIANTS, "ego_mlp"])
    for name in args.only:
        if name == "ego_mlp":
            from hybridplan.model import ego_mlp
            rc = ego_mlp.main(["--data", str(data), "--out", str(out / "ego_mlp.pt"),
                               "--config", str(ROOT / "configs" / "model" / "ego_mlp.yaml")])
        else:
            rc = train.main(["--config", str(ROOT / "configs" / "model" / f"{name}.yaml"), "--data", str(data),
                             "--out", str(runs / name), "--features", str(runs / "features"), *extra])
            if rc == 0:
                ship(runs / name, out, name)
        if rc != 0:
            return rc
        write_val_report(out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
