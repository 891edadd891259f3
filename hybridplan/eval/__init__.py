"""Evaluation: planner registry, runner (local pool or Ray), tables and figures."""

from hybridplan.eval.planners import PLANNER_NAMES, make_planner
from hybridplan.eval.runner import aggregate, evaluate, markdown_table

__all__ = ["PLANNER_NAMES", "aggregate", "evaluate", "make_planner", "markdown_table"]
