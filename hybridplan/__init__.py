"""hybridplan: AnchDrive proposals, EPDMS scoring and OSQP smoothing for motion planning."""

from pathlib import Path

from solvers.kernel_cache import ensure_kernel_cache

ensure_kernel_cache([Path(__file__).resolve().parent / name / "__pycache__"  # before any kernel is decorated
                     for name in ("", "scoring", "sim")])

from hybridplan.planner import HybridPlanner, PlannerConfig, PlanResult  # noqa: E402
from hybridplan.scene import Command, Scene  # noqa: E402

__all__ = ["Command", "HybridPlanner", "PlanResult", "PlannerConfig", "Scene"]
__version__ = "0.1.0"
