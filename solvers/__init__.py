"""Pure numeric optimisation for the planner's last stage: arrays in, arrays out.

- `KinematicSmoother`: constant-matrix comfort QP on a planned trajectory, never infeasible
  (OSQP or DAQP, persistent and warm; or any qpsolvers back end), `SmoothResult`.
- `BicycleRefiner`: kinematic-bicycle tracking NLP (CasADi Opti + IPOPT), `RefineResult`;
  CasADi is imported only when a refiner is built.
- `comfort_metrics`, `within_comfort`, `ComfortBounds`: the EPDMS history-comfort quantities
  and the one definition of their bounds.
- `solvers.qp`: typed QP helpers (`solve_qp_osqp`, `solve_qp_qpsolvers`, `OsqpWorkspace`).

The smoother's per-call arithmetic is compiled by numba (`solvers.kernels`, cached on disk,
`solvers.kernel_cache`). Nothing here imports the planner (`hybridplan`).
"""

from pathlib import Path

from solvers.kernel_cache import ensure_kernel_cache

ensure_kernel_cache([Path(__file__).resolve().parent / "__pycache__"])  # before any kernel is decorated

from solvers.bicycle import BicycleRefiner, RefineResult  # noqa: E402
from solvers.comfort import (  # noqa: E402
    ComfortBounds,
    comfort_metrics,
    comfort_operators,
    comfort_series,
    comfort_violations,
    within_comfort,
)
from solvers.config import (DaqpSettings, OsqpSettings, RefinerConfig, SmootherConfig, SolverConfig,  # noqa: E402
                            SolverConfigError)
from solvers.qp import QP, QPResult, QPStatus, solve_qp, solve_qp_osqp, solve_qp_qpsolvers  # noqa: E402
from solvers.smoother import KinematicSmoother, SmoothResult  # noqa: E402
from solvers.trajectory import InitialState  # noqa: E402

__all__ = [
    "BicycleRefiner",
    "ComfortBounds",
    "DaqpSettings",
    "InitialState",
    "KinematicSmoother",
    "OsqpSettings",
    "QP",
    "QPResult",
    "QPStatus",
    "RefineResult",
    "RefinerConfig",
    "SmoothResult",
    "SmootherConfig",
    "SolverConfig",
    "SolverConfigError",
    "comfort_metrics",
    "comfort_operators",
    "comfort_series",
    "comfort_violations",
    "solve_qp",
    "solve_qp_osqp",
    "solve_qp_qpsolvers",
    "within_comfort",
]
