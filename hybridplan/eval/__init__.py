"""Evaluation: planner registry, runner (local pool or Ray), subsets, tables and figures.

The names below load their module on first use, so `hybridplan --help` and the argument parser
do not import the scorer.
"""

from importlib import import_module

_HOME = {"PLANNER_NAMES": "planners", "make_planner": "planners", "aggregate": "runner", "evaluate": "runner",
         "markdown_table": "runner"}
__all__ = sorted(_HOME)


def __getattr__(name: str):
    if name in _HOME:
        return getattr(import_module(f"hybridplan.eval.{_HOME[name]}"), name)
    raise AttributeError(f"module 'hybridplan.eval' has no attribute {name!r}")
