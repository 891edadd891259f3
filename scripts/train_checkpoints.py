"""Reproduce the shipped checkpoints: AnchDrive, the static-anchors baseline and the ego-status MLP
(`make train`), and the dynamic-head ablations of Table 2 (`--only ablations`, `make train-ablations`).

    python scripts/train_checkpoints.py [--data CACHE] [--source DIR ...] [--runs runs] [--out checkpoints]
        [--only anchdrive static_anchors ego_mlp | ablations | heads_bev heads_bev_objects heads_bev_objects_map
         heads_all]
        [--seed N] [--epochs N] [--max-samples N] [key=value ...]

Without --data a dataset cache is built under RUNS/cache from --source (default: the shared CommonRoad
and SinD folders). Features and the sub-score targets are computed once under RUNS/features and shared
by every model. Each model trains in RUNS/<name>[-seed<N>]; its best checkpoint (without optimizer state),
config and CSV log go to OUT (the ablations to OUT/ablation), and OUT/VAL_METRICS.md is rewritten.
`--seed N` (N != 0) trains another seed of the same recipe (Table 2's spread) into OUT as given.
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
from hybridplan.model import ego_mlp, train  # noqa: E402
from hybridplan.model.checkpoint import export_run  # noqa: E402
from hybridplan.model.report import write_val_report  # noqa: E402

CONFIGS = ROOT / "configs" / "model"
ABLATIONS = ("heads_bev", "heads_bev_objects", "heads_bev_objects_map", "heads_all")
"""Table 2's rows after the static anchors: the dynamic heads of HEADS added one at a time."""
HEADS = ("bev", "objects", "map", "command")
MODELS = {
    "anchdrive": ("anchdrive.yaml", [], ""),
    "static_anchors": ("static_anchors.yaml", [], ""),
    **{name: ("static_anchors.yaml", [f"anchors.dynamic_heads=[{', '.join(HEADS[:k])}]", f"name={name}"], "ablation")
       for k, name in enumerate(ABLATIONS, 1)},
}
"""name → (config, overrides, sub-folder of OUT). Table 2's rows add dynamic heads cumulatively to the
static anchors with every other setting of static_anchors.yaml (one protocol for the five rows: the
constant-velocity forecast base, no forecast stage), so a row differs from the next by its heads alone."""
SHIPPED = ("anchdrive", "static_anchors", "ego_mlp")
"""What `make train` trains (Table 1); `make train-ablations` trains ABLATIONS (Table 2)."""


def default_sources() -> list[Path]:
    """The shared CommonRoad folder and, where it exists, the SinD folder beside it."""
    cr = default_data_dir()
    return [cr] + ([cr.parent / "sind"] if (cr.parent / "sind").is_dir() else [])


def parse_args(argv):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data", help="dataset cache folder (built under RUNS/cache when absent)")
    p.add_argument("--source", nargs="+", help="data folders for the cache (default: shared CommonRoad and SinD)")
    p.add_argument("--runs", default=str(ROOT / "runs"))
    p.add_argument("--out", default=str(ROOT / "checkpoints"))
    p.add_argument("--only", nargs="+", choices=[*MODELS, "ego_mlp", "ablations"], default=list(SHIPPED),
                   help=f"models to train (default: {' '.join(SHIPPED)}; 'ablations' = {' '.join(ABLATIONS)})")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--epochs", type=int)
    p.add_argument("--max-samples", type=int)
    p.add_argument("overrides", nargs="*", help="model config overrides for every AnchDrive model, key=value")
    return p.parse_args(argv)


def ship(run_dir: Path, path: Path) -> None:
    export_run(run_dir, path)
    ck = torch.load(path, map_location="cpu", weights_only=True)
    path.with_suffix(".yaml").write_text(yaml.safe_dump(json.loads(ck["config_json"]), sort_keys=False))


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    runs, out = Path(args.runs), Path(args.out)
    data = Path(args.data) if args.data else runs / "cache"
    if not (data / "summary.json").is_file():
        build_cache([Path(s) for s in args.source] if args.source else default_sources(), data)
    extra = [f"train.seed={args.seed}", *args.overrides]
    if args.epochs:
        extra.append(f"train.epochs={args.epochs}")
    if args.max_samples:
        extra.append(f"train.max_samples={args.max_samples}")
    tag = "" if args.seed == 0 else f"-seed{args.seed}"
    names = [n for name in args.only for n in (ABLATIONS if name == "ablations" else (name,))]
    for name in names:
        if name == "ego_mlp":
            rc = ego_mlp.main(["--data", str(data), "--out", str(out / "ego_mlp.pt"),
                               "--config", str(CONFIGS / "ego_mlp.yaml")])
        else:
            config, overrides, sub = MODELS[name]
            run = runs / f"{name}{tag}"
            rc = train.main(["--config", str(CONFIGS / config), "--data", str(data), "--out", str(run),
                             "--features", str(runs / "features"), "--no-progress", *overrides, *extra])
            if rc == 0:
                target = out / sub / f"{name}.pt"
                target.parent.mkdir(parents=True, exist_ok=True)
                ship(run, target)
        if rc != 0:
            return rc
    write_val_report(out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
