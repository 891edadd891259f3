"""`hybridplan eval`: arguments and the entry that runs an evaluation and writes its tables."""

from __future__ import annotations

import argparse


def add_eval_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--data", required=True, help="dataset cache folder or a folder of CommonRoad XML files")
    p.add_argument("--split", default="test", help="train / val / test / all (a plain XML folder is one split)")
    p.add_argument("--planners", default="hybrid", help="comma-separated planner names")
    p.add_argument("--out", required=True, help="output folder for results.json, results.md, per-sample CSV")
    p.add_argument("--max-samples", type=int, default=None, help="deterministic, evenly spread subset")
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--backend", choices=("local", "ray"), default="local")
    p.add_argument("--ablation", choices=("heads", "steps"), default=None)
    p.add_argument("--figures", type=int, default=0, help="save the Figure 2 view for N samples")
    p.add_argument("--config", default=None, help="planner config YAML for the hybrid planner")


def run_eval(args: argparse.Namespace) -> int:
    from hybridplan.eval.runner import run_from_args

    return run_from_args(args)
