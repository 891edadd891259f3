"""hybridplan: AnchDrive proposals, EPDMS scoring and OSQP smoothing for motion planning."""

from hybridplan.planner import HybridPlanner, PlannerConfig, PlanResult
from hybridplan.scene import Command, Scene

__all__ = ["Command", "HybridPlanner", "PlanResult", "PlannerConfig", "Scene"]
__version__ = "0.1.0"
