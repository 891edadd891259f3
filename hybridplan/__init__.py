"""hybridplan: AnchDrive proposals, EPDMS scoring and OSQP smoothing for motion planning."""

from hybridplan.kernel_cache import ensure_kernel_cache

ensure_kernel_cache()  # before any module compiles a numba kernel

from hybridplan.planner import HybridPlanner, PlannerConfig, PlanResult  # noqa: E402
from hybridplan.scene import Command, Scene  # noqa: E402

__all__ = ["Command", "HybridPlanner", "PlanResult", "PlannerConfig", "Scene"]
__version__ = "0.1.0"
