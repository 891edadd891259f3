"""`hybridplan eval`: arguments and the entry that runs an evaluation and writes its tables."""

from __future__ import annotations

import argparse


def count(minimum: int):
    """An argparse type: an integer >= `minimum` (the error names the bound)."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"must be >= {minimum}, got {value}")
        return value

    parse.__name__ = f"integer >= {minimum}"
    return parse


def add_eval_arguments(p: argparse.ArgumentParser) -> None:
    from hybridplan.eval.subsets import SPLIT_NAMES

    p.add_argument("--data", required=True, help="dataset cache folder or a folder of CommonRoad XML files")
    p.add_argument("--split", default=None, choices=SPLIT_NAMES, metavar="SPLIT",
                   help="train / val / test / all, each also as NAME-hard (NAVSIM-style hard subset); default: "
                        "test of a cache, all of a plain XML folder (one split)")
    p.add_argument("--planners", default="hybrid", help="comma-separated planner names")
    p.add_argument("--out", required=True, help="output folder for run.json, results.json, results.md, per-sample CSV")
    p.add_argument("--max-samples", type=count(1), default=None, help="deterministic, evenly spread subset")
    p.add_argument("--workers", type=count(1), default=1)
    p.add_argument("--backend", choices=("local", "ray"), default="local")
    p.add_argument("--ablation", choices=("heads", "steps"), default=None)
    p.add_argument("--seed-dirs", nargs="+", default=(), metavar="DIR",
                   help="with --ablation heads: more checkpoint folders of the same layout (other training seeds, "
                        "`scripts/train_checkpoints.py --seed N --out DIR`); rows get mean and spread over seeds")
    p.add_argument("--by-family", action="store_true", help="add a table per scenario family to results.md")
    p.add_argument("--figures", type=count(0), default=0, help="save the Figure 2 view for N samples")
    p.add_argument("--config", default=None, help="planner config YAML for the hybrid planner")


def run_eval(args: argparse.Namespace) -> int:
    from hybridplan.eval.runner import run_from_args

    return run_from_args(args)
